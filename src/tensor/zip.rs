//! Elementwise combination of two tensors under NumPy/PyTorch broadcasting, and its adjoint:
//! summing a broadcast gradient back to the shape of an operand.

use super::parallel::for_each_row;
use super::shape::{broadcast_shapes, broadcast_strides};
use super::{reduce, Float, Tensor};

/// `out[idx] = f(a[idx], b[idx])` over the broadcast shape of `a` and `b`.
pub fn broadcast_zip<T: Float>(
    op: &str,
    a: &Tensor<T>,
    b: &Tensor<T>,
    f: impl Fn(T, T) -> T + Sync,
) -> Tensor<T> {
    if a.shape() == b.shape() {
        return a.zip_same(b, op, f);
    }
    let shape = broadcast_shapes(op, a.shape(), b.shape());
    let (sa, sb) = (
        broadcast_strides(a.shape(), &shape),
        broadcast_strides(b.shape(), &shape),
    );
    let mut out = Tensor::zeros(&shape);
    let Some((&last, outer_dims)) = shape.split_last() else {
        out.data_mut()[0] = f(a.data()[0], b.data()[0]);
        return out;
    };
    let rank = outer_dims.len();
    let (step_a, step_b) = (sa[rank], sb[rank]);
    for_each_row(out.data_mut(), last, |row, out_row| {
        let (mut off_a, mut off_b, mut rest) = (0, 0, row);
        for axis in (0..rank).rev() {
            let i = rest % outer_dims[axis];
            rest /= outer_dims[axis];
            off_a += i * sa[axis];
            off_b += i * sb[axis];
        }
        for (j, o) in out_row.iter_mut().enumerate() {
            *o = f(a.data()[off_a + j * step_a], b.data()[off_b + j * step_b]);
        }
    });
    out
}

/// Sums `grad` (of a broadcast result) down to `shape`, the shape of one operand: leading axes that
/// the operand lacks and axes where it has size 1 are summed out.
pub fn sum_to_shape<T: Float>(grad: &Tensor<T>, shape: &[usize]) -> Tensor<T> {
    if grad.shape() == shape {
        return grad.clone();
    }
    let offset = grad.ndim() - shape.len();
    let axes: Vec<usize> = (0..grad.ndim())
        .filter(|&a| a < offset || (shape[a - offset] == 1 && grad.shape()[a] != 1))
        .collect();
    reduce::sum_axes(grad, &axes).reshaped(shape)
}

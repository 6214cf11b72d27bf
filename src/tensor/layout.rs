//! Kernels that move elements without arithmetic: strided copies (permute, narrow, broadcast),
//! concatenation, constant padding, index-select and gather with their scatter-add adjoints.

use super::parallel::for_each_row;
use super::shape::{numel, strides};
use super::{Float, Tensor};

/// Copies the strided view (`offset`, `view_strides`) of `src` into a new contiguous tensor of
/// shape `shape`. Element `idx` of the result is `src[offset + Σ idx[a]·view_strides[a]]`.
/// Permutes, slices and broadcasts are all this one loop.
pub fn strided_copy<T: Float>(
    src: &[T],
    offset: usize,
    shape: &[usize],
    view_strides: &[usize],
) -> Tensor<T> {
    let mut out = Tensor::zeros(shape);
    let Some((&last, outer_dims)) = shape.split_last() else {
        out.data_mut()[0] = src[offset];
        return out;
    };
    let last_stride = view_strides[shape.len() - 1];
    for_each_row(out.data_mut(), last, |row_index, row| {
        let base = offset + row_offset(row_index, outer_dims, &view_strides[..outer_dims.len()]);
        for (j, o) in row.iter_mut().enumerate() {
            *o = src[base + j * last_stride];
        }
    });
    out
}

/// Offset of row `row_index` (a flat index over `dims`) under `view_strides`.
fn row_offset(mut row_index: usize, dims: &[usize], view_strides: &[usize]) -> usize {
    let mut offset = 0;
    for (&dim, &stride) in dims.iter().zip(view_strides).rev() {
        offset += (row_index % dim) * stride;
        row_index /= dim;
    }
    offset
}

/// Reorders axes: result axis `a` is input axis `perm[a]`.
pub fn permute<T: Float>(x: &Tensor<T>, perm: &[usize]) -> Tensor<T> {
    let mut seen = vec![false; x.ndim()];
    if perm.len() != x.ndim()
        || perm
            .iter()
            .any(|&p| p >= x.ndim() || std::mem::replace(&mut seen[p], true))
    {
        panic!(
            "permute: {perm:?} is not a permutation of the axes of shape {:?}",
            x.shape()
        );
    }
    let own = strides(x.shape());
    let shape: Vec<usize> = perm.iter().map(|&p| x.shape()[p]).collect();
    let view: Vec<usize> = perm.iter().map(|&p| own[p]).collect();
    strided_copy(x.data(), 0, &shape, &view)
}

/// The inverse permutation: `inverse_permutation(p)[p[a]] = a`.
pub fn inverse_permutation(perm: &[usize]) -> Vec<usize> {
    let mut inv = vec![0; perm.len()];
    for (a, &p) in perm.iter().enumerate() {
        inv[p] = a;
    }
    inv
}

/// Elements `start..start + len` along `axis`.
pub fn narrow<T: Float>(x: &Tensor<T>, axis: usize, start: usize, len: usize) -> Tensor<T> {
    if axis >= x.ndim() || start + len > x.shape()[axis] {
        panic!(
            "narrow: range {start}..{} on axis {axis} is outside shape {:?}",
            start + len,
            x.shape()
        );
    }
    let own = strides(x.shape());
    let mut shape = x.shape().to_vec();
    shape[axis] = len;
    strided_copy(x.data(), start * own[axis], &shape, &own)
}

/// Expands `x` to `shape` by NumPy broadcasting (a copy).
pub fn broadcast_to<T: Float>(x: &Tensor<T>, shape: &[usize]) -> Tensor<T> {
    let target = super::shape::broadcast_shapes("broadcast_to", x.shape(), shape);
    if target != shape {
        panic!(
            "broadcast_to: shape {:?} cannot be expanded to {shape:?}",
            x.shape()
        );
    }
    strided_copy(
        x.data(),
        0,
        shape,
        &super::shape::broadcast_strides(x.shape(), shape),
    )
}

/// `(outer, axis, inner)` sizes of a shape around one axis.
pub fn split_at_axis(shape: &[usize], axis: usize) -> (usize, usize, usize) {
    (
        numel(&shape[..axis]),
        shape[axis],
        numel(&shape[axis + 1..]),
    )
}

/// Joins tensors along `axis`; all other dimensions must agree.
pub fn concat<T: Float>(parts: &[&Tensor<T>], axis: usize) -> Tensor<T> {
    let first = parts
        .first()
        .expect("concat: needs at least one tensor")
        .shape();
    for p in parts {
        let same = p.ndim() == first.len()
            && axis < first.len()
            && (0..first.len()).all(|a| a == axis || p.shape()[a] == first[a]);
        if !same {
            panic!(
                "concat: shape {:?} does not fit {first:?} along axis {axis}",
                p.shape()
            );
        }
    }
    let mut shape = first.to_vec();
    shape[axis] = parts.iter().map(|p| p.shape()[axis]).sum();
    let (outer, _, inner) = split_at_axis(&shape, axis);
    let mut data = Vec::with_capacity(numel(&shape));
    for o in 0..outer {
        for p in parts {
            let block = p.shape()[axis] * inner;
            data.extend_from_slice(&p.data()[o * block..(o + 1) * block]);
        }
    }
    Tensor::new(&shape, data)
}

/// Pads every axis `a` with `pads[a].0` elements before and `pads[a].1` after, all `value`.
pub fn pad<T: Float>(x: &Tensor<T>, pads: &[(usize, usize)], value: T) -> Tensor<T> {
    if pads.len() != x.ndim() {
        panic!(
            "pad: {} (before, after) pairs given for shape {:?}",
            pads.len(),
            x.shape()
        );
    }
    let shape: Vec<usize> = x
        .shape()
        .iter()
        .zip(pads)
        .map(|(&d, &(b, a))| d + b + a)
        .collect();
    let mut out = Tensor::full(&shape, value);
    let out_strides = strides(&shape);
    let interior: usize = pads
        .iter()
        .zip(&out_strides)
        .map(|(&(b, _), &s)| b * s)
        .sum();
    let Some((&last, outer_dims)) = x.shape().split_last() else {
        return x.clone();
    };
    let src = x.data();
    let dst = out.data_mut();
    for row in 0..numel(outer_dims) {
        let at = interior + row_offset(row, outer_dims, &out_strides[..outer_dims.len()]);
        dst[at..at + last].copy_from_slice(&src[row * last..(row + 1) * last]);
    }
    out
}

/// The inverse of [`pad`]: the interior of a padded tensor.
pub fn unpad<T: Float>(padded: &Tensor<T>, pads: &[(usize, usize)]) -> Tensor<T> {
    let own = strides(padded.shape());
    let shape: Vec<usize> = padded
        .shape()
        .iter()
        .zip(pads)
        .map(|(&d, &(b, a))| d - b - a)
        .collect();
    let offset = pads.iter().zip(&own).map(|(&(b, _), &s)| b * s).sum();
    strided_copy(padded.data(), offset, &shape, &own)
}

/// Slices `indices` of `axis` out of `x`, in the order given (`torch.index_select`).
pub fn index_select<T: Float>(x: &Tensor<T>, axis: usize, indices: &[usize]) -> Tensor<T> {
    let (outer, n, inner) = split_at_axis(x.shape(), axis);
    if let Some(&bad) = indices.iter().find(|&&i| i >= n) {
        panic!(
            "index_select: index {bad} out of range for axis {axis} of shape {:?}",
            x.shape()
        );
    }
    let mut shape = x.shape().to_vec();
    shape[axis] = indices.len();
    let mut data = Vec::with_capacity(outer * indices.len() * inner);
    for o in 0..outer {
        for &i in indices {
            let at = (o * n + i) * inner;
            data.extend_from_slice(&x.data()[at..at + inner]);
        }
    }
    Tensor::new(&shape, data)
}

/// Adjoint of [`index_select`]: adds the slices of `grad` into a zero tensor of `shape` at
/// `indices` along `axis`, in index order (repeated indices accumulate).
pub fn index_add<T: Float>(
    grad: &Tensor<T>,
    shape: &[usize],
    axis: usize,
    indices: &[usize],
) -> Tensor<T> {
    let (outer, n, inner) = split_at_axis(shape, axis);
    let mut out = Tensor::zeros(shape);
    let dst = out.data_mut();
    for o in 0..outer {
        for (k, &i) in indices.iter().enumerate() {
            let from = (o * indices.len() + k) * inner;
            let to = (o * n + i) * inner;
            for j in 0..inner {
                dst[to + j] += grad.data()[from + j];
            }
        }
    }
    out
}

/// `torch.gather`: `out[..., j, ...] = x[..., index[..., j, ...], ...]` along `axis`, where
/// `index` has the shape of the output and agrees with `x` on every other axis.
pub fn gather<T: Float>(
    x: &Tensor<T>,
    axis: usize,
    index: &[usize],
    index_shape: &[usize],
) -> Tensor<T> {
    check_gather_shapes("gather", x.shape(), axis, index, index_shape);
    let (_, n, inner) = split_at_axis(x.shape(), axis);
    let k = index_shape[axis];
    Tensor::from_fn(index_shape, |flat| {
        let (o, i) = (flat / (k * inner), flat % inner);
        x.data()[(o * n + index[flat]) * inner + i]
    })
}

/// Adjoint of [`gather`]: `out[..., index[..., j, ...], ...] += grad[..., j, ...]`, sequential in
/// flat order so repeated indices accumulate deterministically.
pub fn scatter_add<T: Float>(
    grad: &Tensor<T>,
    shape: &[usize],
    axis: usize,
    index: &[usize],
) -> Tensor<T> {
    let (_, n, inner) = split_at_axis(shape, axis);
    let k = grad.shape()[axis];
    let mut out = Tensor::zeros(shape);
    let dst = out.data_mut();
    for (flat, &g) in grad.data().iter().enumerate() {
        let (o, i) = (flat / (k * inner), flat % inner);
        dst[(o * n + index[flat]) * inner + i] += g;
    }
    out
}

fn check_gather_shapes(
    op: &str,
    shape: &[usize],
    axis: usize,
    index: &[usize],
    index_shape: &[usize],
) {
    let fits = index_shape.len() == shape.len()
        && axis < shape.len()
        && (0..shape.len()).all(|a| a == axis || index_shape[a] == shape[a])
        && numel(index_shape) == index.len();
    if !fits {
        panic!("{op}: index of shape {index_shape:?} does not fit input {shape:?} on axis {axis}");
    }
    if let Some(&bad) = index.iter().find(|&&i| i >= shape[axis]) {
        panic!("{op}: index {bad} out of range for axis {axis} of shape {shape:?}");
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn iota(shape: &[usize]) -> Tensor<f64> {
        Tensor::from_fn(shape, |i| i as f64)
    }

    #[test]
    fn permute_moves_axes() {
        let x = iota(&[2, 3]);
        assert_eq!(permute(&x, &[1, 0]).data(), &[0., 3., 1., 4., 2., 5.]);
    }

    #[test]
    fn narrow_takes_a_slab() {
        let x = iota(&[2, 3]);
        assert_eq!(narrow(&x, 1, 1, 2).data(), &[1., 2., 4., 5.]);
    }

    #[test]
    fn concat_and_pad_place_blocks() {
        let (a, b) = (iota(&[2, 1]), iota(&[2, 2]));
        assert_eq!(concat(&[&a, &b], 1).data(), &[0., 0., 1., 1., 2., 3.]);
        let p = pad(&iota(&[1, 2]), &[(0, 1), (1, 0)], -1.0);
        assert_eq!(p.data(), &[-1., 0., 1., -1., -1., -1.]);
        assert_eq!(unpad(&p, &[(0, 1), (1, 0)]).data(), &[0., 1.]);
    }

    #[test]
    fn gather_picks_along_axis() {
        let x = iota(&[2, 3]);
        let g = gather(&x, 1, &[2, 0, 1, 1], &[2, 2]);
        assert_eq!(g.data(), &[2., 0., 4., 4.]);
        let s = scatter_add(&Tensor::<f64>::ones(&[2, 2]), &[2, 3], 1, &[2, 0, 1, 1]);
        assert_eq!(s.data(), &[1., 0., 1., 0., 2., 0.]);
    }
}

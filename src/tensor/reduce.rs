//! Reductions over sets of axes, with a fixed summation order, and softmax along one axis.
//!
//! A reduction first brings the reduced axes to the end (a copy unless they already are), so that
//! every output owns one contiguous run of inputs. Runs are summed by [`parallel::sum`], whose
//! association depends only on the run length.

use super::layout::{permute, split_at_axis};
use super::parallel::{self, for_each_row};
use super::shape::numel;
use super::{Float, Tensor};
use rayon::prelude::*;

/// Shape after reducing `axes` (sorted, distinct): those axes become 1 (`keepdim`) or vanish.
pub fn reduced_shape(shape: &[usize], axes: &[usize], keepdim: bool) -> Vec<usize> {
    shape
        .iter()
        .enumerate()
        .filter_map(|(a, &d)| match (axes.contains(&a), keepdim) {
            (false, _) => Some(d),
            (true, true) => Some(1),
            (true, false) => None,
        })
        .collect()
}

/// The input rearranged as `[kept…, reduced…]`, with the number of reduced elements per output.
fn runs<T: Float>(x: &Tensor<T>, axes: &[usize]) -> (Tensor<T>, usize) {
    let kept = (0..x.ndim()).filter(|a| !axes.contains(a));
    let perm: Vec<usize> = kept.chain(axes.iter().copied()).collect();
    let run = axes.iter().map(|&a| x.shape()[a]).product();
    let trailing = perm.iter().enumerate().all(|(i, &p)| i == p);
    (
        if trailing {
            x.clone()
        } else {
            permute(x, &perm)
        },
        run,
    )
}

/// Applies `reduce_run` to the run of every output; result has the `keepdim = true` shape.
fn reduce_runs<T: Float>(
    x: &Tensor<T>,
    axes: &[usize],
    reduce_run: impl Fn(&[T]) -> T + Sync,
) -> Tensor<T> {
    let (arranged, run) = runs(x, axes);
    let shape = reduced_shape(x.shape(), axes, true);
    let data: Vec<T> = if run == 0 {
        vec![reduce_run(&[]); numel(&shape)]
    } else {
        arranged.data().par_chunks(run).map(&reduce_run).collect()
    };
    Tensor::new(&shape, data)
}

/// Sum over `axes` (sorted, distinct), keeping them as size-1 dimensions.
pub fn sum_axes<T: Float>(x: &Tensor<T>, axes: &[usize]) -> Tensor<T> {
    reduce_runs(x, axes, parallel::sum)
}

/// Maximum over `axes` (keepdim shape) and, for each output, the flat index into `x` of the first
/// maximal element (where the gradient goes).
pub fn max_axes<T: Float>(x: &Tensor<T>, axes: &[usize]) -> (Tensor<T>, Vec<usize>) {
    if axes.iter().any(|&a| x.shape()[a] == 0) {
        panic!("max: cannot reduce an empty axis of shape {:?}", x.shape());
    }
    // Reduce a tensor of flat indices alongside, so each output learns where its maximum was.
    let positions = Tensor::<f64>::from_fn(x.shape(), |i| i as f64);
    let (values, run) = runs(x, axes);
    let (positions, _) = runs(&positions, axes);
    let (maxima, argmax): (Vec<T>, Vec<usize>) = values
        .data()
        .par_chunks(run)
        .zip(positions.data().par_chunks(run))
        .map(|(vals, pos)| {
            // A NaN wins (torch's max propagates it); otherwise the first maximum.
            let better =
                |j: usize, b: usize| vals[j] > vals[b] || (vals[j].is_nan() && !vals[b].is_nan());
            let best = (1..run).fold(0, |b, j| if better(j, b) { j } else { b });
            (vals[best], pos[best] as usize)
        })
        .unzip();
    (
        Tensor::new(&reduced_shape(x.shape(), axes, true), maxima),
        argmax,
    )
}

/// Softmax along `axis`: `exp(x - max) / Σ exp(x - max)`.
pub fn softmax<T: Float>(x: &Tensor<T>, axis: usize) -> Tensor<T> {
    along_axis(x, axis, |lane| {
        let max = lane.iter().fold(T::neg_infinity(), |m, &v| m.max(v));
        lane.iter_mut().for_each(|v| *v = (*v - max).exp());
        let total = lane.iter().fold(T::zero(), |s, &v| s + v);
        lane.iter_mut().for_each(|v| *v /= total);
    })
}

/// Log-softmax along `axis`: `x - max - ln Σ exp(x - max)`.
pub fn log_softmax<T: Float>(x: &Tensor<T>, axis: usize) -> Tensor<T> {
    along_axis(x, axis, |lane| {
        let max = lane.iter().fold(T::neg_infinity(), |m, &v| m.max(v));
        let log_total = lane
            .iter()
            .fold(T::zero(), |s, &v| s + (v - max).exp())
            .ln();
        lane.iter_mut().for_each(|v| *v = *v - max - log_total);
    })
}

/// Copies `x` and rewrites every lane along `axis` in place with `f` (a lane is gathered into a
/// small buffer, so `f` sees contiguous values). Each outer block belongs to one task.
pub fn along_axis<T: Float>(x: &Tensor<T>, axis: usize, f: impl Fn(&mut [T]) + Sync) -> Tensor<T> {
    let (_, n, inner) = split_at_axis(x.shape(), axis);
    let mut out = x.clone();
    for_each_row(out.data_mut(), n * inner, |_, block| {
        let mut lane = vec![T::zero(); n];
        for i in 0..inner {
            (0..n).for_each(|j| lane[j] = block[j * inner + i]);
            f(&mut lane);
            (0..n).for_each(|j| block[j * inner + i] = lane[j]);
        }
    });
    out
}

/// Combines two same-shaped tensors lane by lane along `axis`: `f(lane_a, lane_b, out_lane)`.
pub fn along_axis_zip<T: Float>(
    a: &Tensor<T>,
    b: &Tensor<T>,
    axis: usize,
    f: impl Fn(&[T], &[T], &mut [T]) + Sync,
) -> Tensor<T> {
    assert_eq!(a.shape(), b.shape(), "along_axis_zip: shapes differ");
    let (_, n, inner) = split_at_axis(a.shape(), axis);
    let mut out = Tensor::zeros(a.shape());
    for_each_row(out.data_mut(), n * inner, |o, block| {
        let base = o * n * inner;
        let (mut la, mut lb, mut lo) = (vec![T::zero(); n], vec![T::zero(); n], vec![T::zero(); n]);
        for i in 0..inner {
            for j in 0..n {
                la[j] = a.data()[base + j * inner + i];
                lb[j] = b.data()[base + j * inner + i];
            }
            f(&la, &lb, &mut lo);
            (0..n).for_each(|j| block[j * inner + i] = lo[j]);
        }
    });
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sums_over_middle_and_outer_axes() {
        let x = Tensor::<f64>::from_fn(&[2, 3, 2], |i| i as f64);
        assert_eq!(sum_axes(&x, &[1]).data(), &[6., 9., 24., 27.]);
        assert_eq!(sum_axes(&x, &[0, 2]).data(), &[14., 22., 30.]);
        assert_eq!(sum_axes(&x, &[0, 1, 2]).item(), 66.);
    }

    #[test]
    fn max_reports_first_maximum() {
        let x = Tensor::<f64>::new(&[2, 3], vec![1., 5., 5., 7., 0., 2.]);
        let (m, arg) = max_axes(&x, &[1]);
        assert_eq!(m.data(), &[5., 7.]);
        assert_eq!(arg, vec![1, 3]);
    }

    #[test]
    fn softmax_lanes_sum_to_one() {
        let x = Tensor::<f64>::from_fn(&[2, 3, 4], |i| (i as f64 * 0.37).sin() * 3.0);
        let s = sum_axes(&softmax(&x, 1), &[1]);
        assert!(s.data().iter().all(|v| (v - 1.0).abs() < 1e-15));
    }
}

//! Ops that rearrange elements: `reshape`, `permute`, `transpose`, `concat`, `split`, `narrow`,
//! `pad` (constant), `index_select` and `gather`. Each backward is the adjoint rearrangement.

use crate::autograd::Var;
use crate::tensor::layout::{self, inverse_permutation};
use crate::tensor::shape::{normalize_axis, numel};
use crate::tensor::{Float, Tensor};

impl<T: Float> Var<T> {
    /// The same elements under `shape` (same count). Backward: reshape back.
    pub fn reshape(&self, shape: &[usize]) -> Var<T> {
        if numel(shape) != numel(self.shape()) {
            panic!("reshape: cannot view shape {:?} as {shape:?}", self.shape());
        }
        let in_shape = self.shape().to_vec();
        let value = self.value().clone().reshaped(shape);
        Var::from_op(value, &[self], move |g, _| {
            vec![Some(g.clone().reshaped(&in_shape))]
        })
    }

    /// Reorders axes: output axis `a` is input axis `perm[a]`. Backward: the inverse permutation.
    pub fn permute(&self, perm: &[usize]) -> Var<T> {
        let inverse = inverse_permutation(perm);
        let value = layout::permute(self.value(), perm);
        Var::from_op(value, &[self], move |g, _| {
            vec![Some(layout::permute(g, &inverse))]
        })
    }

    /// Swaps two axes (negative counts from the end).
    pub fn transpose(&self, a: isize, b: isize) -> Var<T> {
        let ndim = self.shape().len();
        let (a, b) = (
            normalize_axis("transpose", a, ndim),
            normalize_axis("transpose", b, ndim),
        );
        let mut perm: Vec<usize> = (0..ndim).collect();
        perm.swap(a, b);
        self.permute(&perm)
    }

    /// Joins `parts` along `axis`. Backward: each part gets its slab of the gradient.
    pub fn concat(parts: &[&Var<T>], axis: isize) -> Var<T> {
        let first = parts.first().expect("concat: needs at least one tensor");
        let axis = normalize_axis("concat", axis, first.shape().len());
        let values: Vec<&Tensor<T>> = parts.iter().map(|p| p.value()).collect();
        let sizes: Vec<usize> = parts.iter().map(|p| p.shape()[axis]).collect();
        Var::from_op(layout::concat(&values, axis), parts, move |g, need| {
            let starts = sizes
                .iter()
                .scan(0, |at, &len| Some(std::mem::replace(at, *at + len)));
            starts
                .zip(&sizes)
                .zip(need)
                .map(|((s, &len), &n)| n.then(|| layout::narrow(g, axis, s, len)))
                .collect()
        })
    }

    /// Elements `start..start + len` along `axis`. Backward: the gradient padded with zeros.
    pub fn narrow(&self, axis: isize, start: usize, len: usize) -> Var<T> {
        let axis = normalize_axis("narrow", axis, self.shape().len());
        let full = self.shape()[axis];
        let value = layout::narrow(self.value(), axis, start, len);
        let ndim = self.shape().len();
        Var::from_op(value, &[self], move |g, _| {
            let pads: Vec<(usize, usize)> = (0..ndim)
                .map(|a| {
                    if a == axis {
                        (start, full - start - len)
                    } else {
                        (0, 0)
                    }
                })
                .collect();
            vec![Some(layout::pad(g, &pads, T::zero()))]
        })
    }

    /// Splits along `axis` into consecutive pieces of the given sizes (which must add up).
    pub fn split(&self, sizes: &[usize], axis: isize) -> Vec<Var<T>> {
        let resolved = normalize_axis("split", axis, self.shape().len());
        if sizes.iter().sum::<usize>() != self.shape()[resolved] {
            panic!(
                "split: sizes {sizes:?} do not add up to axis {resolved} of shape {:?}",
                self.shape()
            );
        }
        let mut start = 0;
        sizes
            .iter()
            .map(|&len| {
                start += len;
                self.narrow(axis, start - len, len)
            })
            .collect()
    }

    /// Pads axis `a` with `pads[a].0` elements before and `pads[a].1` after, all equal to
    /// `value` (`F.pad` with mode `"constant"`). Backward: the interior of the gradient.
    pub fn pad(&self, pads: &[(usize, usize)], value: T) -> Var<T> {
        let out = layout::pad(self.value(), pads, value);
        let pads = pads.to_vec();
        Var::from_op(out, &[self], move |g, _| {
            vec![Some(layout::unpad(g, &pads))]
        })
    }

    /// Slices `indices` of `axis`, in order (`torch.index_select`). Backward: index-add.
    pub fn index_select(&self, axis: isize, indices: &[usize]) -> Var<T> {
        let axis = normalize_axis("index_select", axis, self.shape().len());
        let value = layout::index_select(self.value(), axis, indices);
        let (in_shape, indices) = (self.shape().to_vec(), indices.to_vec());
        Var::from_op(value, &[self], move |g, _| {
            vec![Some(layout::index_add(g, &in_shape, axis, &indices))]
        })
    }

    /// `torch.gather` along `axis` with an index of shape `index_shape` (row-major `index`).
    /// Backward: scatter-add.
    pub fn gather(&self, axis: isize, index: &[usize], index_shape: &[usize]) -> Var<T> {
        let axis = normalize_axis("gather", axis, self.shape().len());
        let value = layout::gather(self.value(), axis, index, index_shape);
        let (in_shape, index) = (self.shape().to_vec(), index.to_vec());
        Var::from_op(value, &[self], move |g, _| {
            vec![Some(layout::scatter_add(g, &in_shape, axis, &index))]
        })
    }
}

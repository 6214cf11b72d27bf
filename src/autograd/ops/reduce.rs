//! Reductions over a set of axes: `sum`, `mean`, `max` (each with `keepdim`).
//!
//! Backward of a reduction spreads the output gradient back over the reduced axes: `sum` copies it
//! to every element, `mean` divides by the count, `max` sends it to the first maximal element (the
//! element `torch.max(dim)` returns; ties have measure zero for continuous data).

use crate::autograd::Var;
use crate::tensor::layout::broadcast_to;
use crate::tensor::reduce::{max_axes, reduced_shape, sum_axes};
use crate::tensor::shape::normalize_axes;
use crate::tensor::{Float, Tensor};

impl<T: Float> Var<T> {
    /// Sum over `axes` (negative counts from the end); reduced axes kept as 1 if `keepdim`.
    pub fn sum(&self, axes: &[isize], keepdim: bool) -> Var<T> {
        let axes = normalize_axes("sum", axes, self.shape().len());
        let in_shape = self.shape().to_vec();
        let kept = reduced_shape(&in_shape, &axes, true);
        let value =
            sum_axes(self.value(), &axes).reshaped(&reduced_shape(&in_shape, &axes, keepdim));
        Var::from_op(value, &[self], move |g, _| {
            vec![Some(broadcast_to(&g.clone().reshaped(&kept), &in_shape))]
        })
    }

    /// Mean over `axes`: the sum divided by the number of reduced elements.
    pub fn mean(&self, axes: &[isize], keepdim: bool) -> Var<T> {
        let normalized = normalize_axes("mean", axes, self.shape().len());
        let count: usize = normalized.iter().map(|&a| self.shape()[a]).product();
        self.sum(axes, keepdim).mul_scalar(
            T::from_usize(count)
                .expect("count fits the float type")
                .recip(),
        )
    }

    /// Sum of all elements, as a 0-d tensor.
    pub fn sum_all(&self) -> Var<T> {
        let axes: Vec<isize> = (0..self.shape().len() as isize).collect();
        self.sum(&axes, false)
    }

    /// Mean of all elements, as a 0-d tensor.
    pub fn mean_all(&self) -> Var<T> {
        let axes: Vec<isize> = (0..self.shape().len() as isize).collect();
        self.mean(&axes, false)
    }

    /// Maximum over `axes`; the gradient goes to the first maximal element of each output.
    pub fn max(&self, axes: &[isize], keepdim: bool) -> Var<T> {
        let axes = normalize_axes("max", axes, self.shape().len());
        let in_shape = self.shape().to_vec();
        let (maxima, argmax) = max_axes(self.value(), &axes);
        let value = maxima.reshaped(&reduced_shape(&in_shape, &axes, keepdim));
        Var::from_op(value, &[self], move |g, _| {
            let mut grad = Tensor::zeros(&in_shape);
            for (&at, &gv) in argmax.iter().zip(g.data()) {
                grad.data_mut()[at] += gv;
            }
            vec![Some(grad)]
        })
    }
}

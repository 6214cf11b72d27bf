//! `softmax` and `log_softmax` along one axis, computed stably (the lane maximum is subtracted).
//!
//! With `y = softmax(x)` along the axis: `gx = y ⊙ (g - Σ g⊙y)`.
//! With `y = log_softmax(x)`: `gx = g - softmax(x) · Σ g`.

use crate::autograd::Var;
use crate::tensor::reduce::{along_axis_zip, log_softmax, softmax};
use crate::tensor::shape::normalize_axis;
use crate::tensor::Float;
use std::rc::Rc;

impl<T: Float> Var<T> {
    /// Softmax along `axis` (negative counts from the end).
    pub fn softmax(&self, axis: isize) -> Var<T> {
        let axis = normalize_axis("softmax", axis, self.shape().len());
        let y = Rc::new(softmax(self.value(), axis));
        let saved = Rc::clone(&y);
        Var::from_op(y, &[self], move |g, _| {
            let gx = along_axis_zip(g, &saved, axis, |g, y, out| {
                let dot = g.iter().zip(y).fold(T::zero(), |s, (&g, &y)| s + g * y);
                out.iter_mut()
                    .zip(g.iter().zip(y))
                    .for_each(|(o, (&g, &y))| *o = y * (g - dot));
            });
            vec![Some(gx)]
        })
    }

    /// Log-softmax along `axis` (negative counts from the end).
    pub fn log_softmax(&self, axis: isize) -> Var<T> {
        let axis = normalize_axis("log_softmax", axis, self.shape().len());
        let y = Rc::new(log_softmax(self.value(), axis));
        let saved = Rc::clone(&y);
        Var::from_op(y, &[self], move |g, _| {
            let gx = along_axis_zip(g, &saved, axis, |g, y, out| {
                let total = g.iter().fold(T::zero(), |s, &g| s + g);
                out.iter_mut()
                    .zip(g.iter().zip(y))
                    .for_each(|(o, (&g, &y))| *o = g - y.exp() * total);
            });
            vec![Some(gx)]
        })
    }
}

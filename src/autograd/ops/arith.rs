//! Arithmetic with NumPy/PyTorch broadcasting: `add`, `sub`, `mul`, `div`, and the scalar forms.
//!
//! For `z = op(a, b)` over the broadcast shape, the gradient of each operand is the elementwise rule
//! below, summed back to the operand's own shape (`sum_to_shape`), because a broadcast operand is
//! reused along every stretched axis.

use crate::autograd::Var;
use crate::tensor::zip::{broadcast_zip, sum_to_shape};
use crate::tensor::Float;

impl<T: Float> Var<T> {
    /// `a + b`. Backward: `ga = g`, `gb = g` (each summed to its shape).
    pub fn add(&self, other: &Var<T>) -> Var<T> {
        let value = broadcast_zip("add", self.value(), other.value(), |a, b| a + b);
        let (sa, sb) = (self.shape().to_vec(), other.shape().to_vec());
        Var::from_op(value, &[self, other], move |g, need| {
            vec![
                need[0].then(|| sum_to_shape(g, &sa)),
                need[1].then(|| sum_to_shape(g, &sb)),
            ]
        })
    }

    /// `a - b`. Backward: `ga = g`, `gb = -g`.
    pub fn sub(&self, other: &Var<T>) -> Var<T> {
        let value = broadcast_zip("sub", self.value(), other.value(), |a, b| a - b);
        let (sa, sb) = (self.shape().to_vec(), other.shape().to_vec());
        Var::from_op(value, &[self, other], move |g, need| {
            vec![
                need[0].then(|| sum_to_shape(g, &sa)),
                need[1].then(|| sum_to_shape(&g.map(|v| -v), &sb)),
            ]
        })
    }

    /// `a * b`. Backward: `ga = g·b`, `gb = g·a`.
    pub fn mul(&self, other: &Var<T>) -> Var<T> {
        let value = broadcast_zip("mul", self.value(), other.value(), |a, b| a * b);
        let (a, b) = (self.shared(), other.shared());
        Var::from_op(value, &[self, other], move |g, need| {
            vec![
                need[0]
                    .then(|| sum_to_shape(&broadcast_zip("mul", g, &b, |g, b| g * b), a.shape())),
                need[1]
                    .then(|| sum_to_shape(&broadcast_zip("mul", g, &a, |g, a| g * a), b.shape())),
            ]
        })
    }

    /// `a / b`. Backward: `ga = g / b`, `gb = -g·a / b²`.
    pub fn div(&self, other: &Var<T>) -> Var<T> {
        let value = broadcast_zip("div", self.value(), other.value(), |a, b| a / b);
        let (a, b) = (self.shared(), other.shared());
        Var::from_op(value, &[self, other], move |g, need| {
            let ga = need[0]
                .then(|| sum_to_shape(&broadcast_zip("div", g, &b, |g, b| g / b), a.shape()));
            let gb = need[1].then(|| {
                let a_over_b2 = broadcast_zip("div", &a, &b, |a, b| a / (b * b));
                sum_to_shape(
                    &broadcast_zip("div", g, &a_over_b2, |g, q| -g * q),
                    b.shape(),
                )
            });
            vec![ga, gb]
        })
    }

    /// `-x`. Backward: `-g`.
    pub fn neg(&self) -> Var<T> {
        let value = self.value().map(|v| -v);
        Var::from_op(value, &[self], |g, _| vec![Some(g.map(|v| -v))])
    }

    /// `x + c` for a constant `c`. Backward: `g`.
    pub fn add_scalar(&self, c: T) -> Var<T> {
        let value = self.value().map(|v| v + c);
        Var::from_op(value, &[self], |g, _| vec![Some(g.clone())])
    }

    /// `x · c` for a constant `c`. Backward: `g · c`.
    pub fn mul_scalar(&self, c: T) -> Var<T> {
        let value = self.value().map(|v| v * c);
        Var::from_op(value, &[self], move |g, _| vec![Some(g.map(|v| v * c))])
    }
}

/// Operator sugar for the broadcasting ops on references: `&a + &b`, `&a * &b`, ...
macro_rules! impl_operator {
    ($trait:ident, $method:ident, $op:ident) => {
        impl<T: Float> std::ops::$trait<&Var<T>> for &Var<T> {
            type Output = Var<T>;
            fn $method(self, rhs: &Var<T>) -> Var<T> {
                self.$op(rhs)
            }
        }
    };
}

impl_operator!(Add, add, add);
impl_operator!(Sub, sub, sub);
impl_operator!(Mul, mul, mul);
impl_operator!(Div, div, div);

impl<T: Float> std::ops::Neg for &Var<T> {
    type Output = Var<T>;
    fn neg(self) -> Var<T> {
        Var::neg(self)
    }
}

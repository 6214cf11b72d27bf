//! Pointwise maths: `exp`, `log`, `sqrt`, `powf`, `abs`, `clamp`, and the two helpers every
//! pointwise op (here and in `activation.rs`) is written with.

use crate::autograd::Var;
use crate::tensor::Float;
use std::rc::Rc;

impl<T: Float> Var<T> {
    /// `y = f(x)` elementwise, with `dy/dx = df(x)`: the backward saves the input.
    pub fn pointwise_from_input(
        &self,
        f: impl Fn(T) -> T + Sync,
        df: impl Fn(T) -> T + Sync + 'static,
    ) -> Var<T> {
        let x = self.shared();
        Var::from_op(self.value().map(f), &[self], move |g, _| {
            vec![Some(g.zip_same(&x, "pointwise", |g, x| g * df(x)))]
        })
    }

    /// `y = f(x)` elementwise, with `dy/dx = df(y)`: the backward saves the output.
    pub fn pointwise_from_output(
        &self,
        f: impl Fn(T) -> T + Sync,
        df: impl Fn(T) -> T + Sync + 'static,
    ) -> Var<T> {
        let y = Rc::new(self.value().map(f));
        let saved = Rc::clone(&y);
        Var::from_op(y, &[self], move |g, _| {
            vec![Some(g.zip_same(&saved, "pointwise", |g, y| g * df(y)))]
        })
    }

    /// `eˣ`; `dy/dx = y`.
    pub fn exp(&self) -> Var<T> {
        self.pointwise_from_output(T::exp, |y| y)
    }

    /// Natural logarithm; `dy/dx = 1/x`.
    pub fn log(&self) -> Var<T> {
        self.pointwise_from_input(T::ln, |x| x.recip())
    }

    /// `√x`; `dy/dx = 1/(2y)`.
    pub fn sqrt(&self) -> Var<T> {
        self.pointwise_from_output(T::sqrt, |y| (y + y).recip())
    }

    /// `xᵖ` for a constant exponent; `dy/dx = p·xᵖ⁻¹`.
    pub fn powf(&self, p: T) -> Var<T> {
        self.pointwise_from_input(move |x| x.powf(p), move |x| p * x.powf(p - T::one()))
    }

    /// `|x|`; `dy/dx = sign(x)`, 0 at 0 (as PyTorch).
    pub fn abs(&self) -> Var<T> {
        self.pointwise_from_input(T::abs, sign)
    }

    /// `min(max(x, lo), hi)` (NaN stays NaN, as in torch); the gradient passes where `lo ≤ x ≤ hi` (as PyTorch).
    pub fn clamp(&self, lo: T, hi: T) -> Var<T> {
        assert!(lo <= hi, "clamp: lower bound {lo} exceeds upper bound {hi}");
        let inside = move |x: T| {
            if x >= lo && x <= hi {
                T::one()
            } else {
                T::zero()
            }
        };
        let clamp = move |x: T| if x.is_nan() { x } else { x.max(lo).min(hi) };
        self.pointwise_from_input(clamp, inside)
    }
}

/// -1, 0 or 1.
fn sign<T: Float>(x: T) -> T {
    if x > T::zero() {
        T::one()
    } else if x < T::zero() {
        -T::one()
    } else {
        T::zero()
    }
}

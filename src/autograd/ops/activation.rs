//! Activations: `relu`, `leaky_relu`, `sigmoid`, `tanh`, `gelu` (erf form), `softplus`, and SMISH
//! (paper Eq. 6). Each is one forward formula and one derivative formula, in PyTorch's conventions.

use crate::autograd::Var;
use crate::tensor::{lit, Float};

impl<T: Float> Var<T> {
    /// `max(x, 0)`; the gradient passes where `y > 0`.
    pub fn relu(&self) -> Var<T> {
        self.pointwise_from_output(
            |x| if x.is_nan() { x } else { x.max(T::zero()) },
            |y| if y > T::zero() { T::one() } else { T::zero() },
        )
    }

    /// `x` for `x > 0`, else `slope·x` (PyTorch's default slope is 0.01).
    pub fn leaky_relu(&self, slope: T) -> Var<T> {
        let f = move |x: T| if x > T::zero() { x } else { x * slope };
        self.pointwise_from_input(f, move |x| if x > T::zero() { T::one() } else { slope })
    }

    /// `σ(x) = 1 / (1 + e⁻ˣ)`; `dy/dx = y(1 - y)`.
    pub fn sigmoid(&self) -> Var<T> {
        self.pointwise_from_output(sigmoid, |y| y * (T::one() - y))
    }

    /// `tanh x`; `dy/dx = 1 - y²`.
    pub fn tanh(&self) -> Var<T> {
        self.pointwise_from_output(T::tanh, |y| T::one() - y * y)
    }

    /// Exact GELU `x·Φ(x) = x/2·(1 + erf(x/√2))`; `dy/dx = Φ(x) + x·φ(x)`.
    pub fn gelu(&self) -> Var<T> {
        let inv_sqrt2: T = lit(std::f64::consts::FRAC_1_SQRT_2);
        let inv_sqrt_2pi: T =
            lit(0.5 * std::f64::consts::FRAC_2_SQRT_PI * std::f64::consts::FRAC_1_SQRT_2);
        let half: T = lit(0.5);
        let cdf = move |x: T| half * (T::one() + (x * inv_sqrt2).erf());
        self.pointwise_from_input(
            move |x| x * cdf(x),
            move |x| cdf(x) + x * inv_sqrt_2pi * (-half * x * x).exp(),
        )
    }

    /// `ln(1 + eˣ)`, linear above PyTorch's threshold 20; `dy/dx = σ(x)`.
    pub fn softplus(&self) -> Var<T> {
        let threshold: T = lit(20.0);
        let f = move |x: T| if x > threshold { x } else { x.exp().ln_1p() };
        self.pointwise_from_input(
            f,
            move |x| if x > threshold { T::one() } else { sigmoid(x) },
        )
    }

    /// Eq. (6), SMISH: `x·tanh(ln(1 + σ(x)))`.
    /// With `s = σ(x)` and `t = tanh(ln(1 + s))`: `dy/dx = t + x·(1 - t²)·s(1 - s)/(1 + s)`.
    pub fn smish(&self) -> Var<T> {
        let inner = |x: T| (T::one() + sigmoid(x)).ln().tanh();
        let df = move |x: T| {
            let (s, t) = (sigmoid(x), inner(x));
            t + x * (T::one() - t * t) * s * (T::one() - s) / (T::one() + s)
        };
        self.pointwise_from_input(move |x| x * inner(x), df)
    }
}

/// The logistic function, evaluated without overflow for large `|x|`.
pub(crate) fn sigmoid<T: Float>(x: T) -> T {
    if x >= T::zero() {
        (T::one() + (-x).exp()).recip()
    } else {
        let e = x.exp();
        e / (T::one() + e)
    }
}

//! The element types a tensor can hold: `f32` for speed, `f64` for gradient checks.

use std::fmt::{Debug, Display};

/// A floating-point element type. Every kernel and op in the crate is generic over it, so that the
/// same code runs in `f32` for training and in `f64` for finite-difference gradient checks.
pub trait Float:
    num_traits::Float
    + num_traits::FromPrimitive
    + num_traits::NumAssign
    + std::iter::Sum
    + crate::tensor::gemm::Gemm
    + Default
    + Debug
    + Display
    + Send
    + Sync
    + 'static
{
    /// The safetensors dtype of this element type.
    const DTYPE: safetensors::Dtype;
    /// A short name, `"f32"` or `"f64"`, used in fixture keys and messages.
    const NAME: &'static str;

    /// The Gauss error function (needed by the exact GELU).
    fn erf(self) -> Self;

    /// Converts from `f64`, rounding to nearest.
    fn from_f64_lossy(v: f64) -> Self;

    /// Widens to `f64` (exact for both element types).
    fn to_f64_exact(self) -> f64;

    /// Reads little-endian bytes (as stored by safetensors) into values.
    fn from_le_bytes_slice(bytes: &[u8]) -> Vec<Self>;

    /// Writes values as little-endian bytes.
    fn to_le_bytes_vec(values: &[Self]) -> Vec<u8>;
}

macro_rules! impl_float {
    ($t:ty, $dtype:ident, $name:literal, $erf:path) => {
        impl Float for $t {
            const DTYPE: safetensors::Dtype = safetensors::Dtype::$dtype;
            const NAME: &'static str = $name;

            fn erf(self) -> Self {
                $erf(self)
            }

            fn from_f64_lossy(v: f64) -> Self {
                v as $t
            }

            fn to_f64_exact(self) -> f64 {
                self as f64
            }

            fn from_le_bytes_slice(bytes: &[u8]) -> Vec<Self> {
                const SIZE: usize = std::mem::size_of::<$t>();
                bytes
                    .chunks_exact(SIZE)
                    .map(|b| <$t>::from_le_bytes(b.try_into().expect("chunk of element size")))
                    .collect()
            }

            fn to_le_bytes_vec(values: &[Self]) -> Vec<u8> {
                values.iter().flat_map(|v| v.to_le_bytes()).collect()
            }
        }
    };
}

impl_float!(f32, F32, "f32", libm::erff);
impl_float!(f64, F64, "f64", libm::erf);

/// Shorthand for converting an `f64` constant into the element type.
pub fn lit<T: Float>(v: f64) -> T {
    T::from_f64_lossy(v)
}

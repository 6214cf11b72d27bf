//! Cases for the norm_pool ops (issue 3).

use super::OpCase;
use crate::tensor::Float;

/// The cases of this family, in a fixed order.
pub fn cases<T: Float>() -> Vec<OpCase<T>> {
    Vec::new()
}

//! Layer cases: blocks (placeholder, filled by its family's work).

use super::LayerCase;
use crate::tensor::Float;

/// The cases of this family, in a fixed order.
pub fn cases<T: Float>() -> Vec<LayerCase<T>> {
    Vec::new()
}

//! Batches of training pairs. A source gives the batch of any step as a pure function of its seed
//! and the step, so the step count is the whole data cursor and a resumed run sees the same data.

use super::TrainError;
use crate::tensor::Tensor;

/// A batch of training pairs: `left`, `right` `[B, 3, H, W]` in `[0, 255]`; `gt` `[B, 1, H, W]`
/// left-view disparity in pixels; `valid` `[B, 1, H, W]`, 1 where the ground truth is known.
#[derive(Clone, Debug, PartialEq)]
pub struct Batch {
    pub left: Tensor<f32>,
    pub right: Tensor<f32>,
    pub gt: Tensor<f32>,
    pub valid: Tensor<f32>,
}

/// Where the batches of a run come from.
pub trait BatchSource: Sync {
    /// The batch of optimiser step `step` (0-based); the same for the same step, whatever else
    /// has been asked before and however many threads build it.
    fn batch(&self, step: u64) -> Result<Batch, TrainError>;
}

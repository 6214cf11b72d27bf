//! Inference stage by stage, so that a progress bar can follow it: [`Dmio::infer_observed`] (the
//! computation of [`Dmio::infer`], spec §4 padding, §15.4 iterations) with a callback before and
//! after each stage.

use crate::dmio::model::{Dmio, Stage as ModelStage};
use crate::tensor::{Float, Tensor};

/// A stage of one inference.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Stage {
    /// Features, cost volumes, context (spec §2 stages 1–9).
    Encode,
    /// Update iteration `k` of `n` (1-based).
    Iteration(usize, usize),
    /// The final upsampling to full resolution and the crop.
    Upsample,
}

impl Stage {
    /// The steps of one inference with `iters` iterations (encode, each iteration, upsample).
    pub fn count(iters: usize) -> u64 {
        iters as u64 + 2
    }

    /// A short label ("iteration 3/8").
    pub fn label(&self) -> String {
        match self {
            Self::Encode => "encoding".into(),
            Self::Iteration(k, n) => format!("iteration {k}/{n}"),
            Self::Upsample => "upsampling".into(),
        }
    }
}

/// The disparity `[B, 1, H, W]` of images `[B, 3, H, W]` in `[0, 255]` of any size after `iters`
/// iterations ([`Dmio::infer_observed`]); `on_stage` is called before each stage and once more
/// (with the finished stage) after it. Call `set_training(false)` first.
pub fn infer_staged<T: Float>(
    net: &Dmio<T>,
    left: &Tensor<T>,
    right: &Tensor<T>,
    iters: usize,
    on_stage: &mut dyn FnMut(Stage, bool),
) -> Tensor<T> {
    on_stage(Stage::Encode, false);
    let out = net.infer_observed(left, right, iters, &mut |stage| match stage {
        ModelStage::Encoded(_) => {
            on_stage(Stage::Encode, true);
            on_stage(Stage::Iteration(1, iters), false);
        }
        ModelStage::Iteration { k, .. } => {
            on_stage(Stage::Iteration(k + 1, iters), true);
            match k + 1 < iters {
                true => on_stage(Stage::Iteration(k + 2, iters), false),
                false => on_stage(Stage::Upsample, false),
            }
        }
    });
    on_stage(Stage::Upsample, true);
    out
}

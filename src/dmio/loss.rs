//! The training loss of spec §17 (paper Eq. (17)–(19)): `L = λ1·L_init + L_pixel + λ2·L_diff`
//! with `λ1 = 1`, `λ2 = 0.5`, on full-resolution predictions.

use super::bridge::sequence_weights;
use crate::autograd::Var;
use crate::layers::loss::{l1_masked, smooth_l1_masked, ssim_loss_masked};
use crate::tensor::{lit, Float, Tensor};

/// Weight of the init loss.
pub const LAMBDA_INIT: f64 = 1.0;
/// Weight of the SSIM (diffusion) loss.
pub const LAMBDA_SSIM: f64 = 0.5;

/// The three terms and their weighted sum.
pub struct LossTerms<T: Float> {
    pub init: Var<T>,
    pub sequence: Var<T>,
    pub ssim: Var<T>,
    pub total: Var<T>,
}

/// Spec §17.1: valid where `valid ≥ 0.5`, `|gt| < max_disp` and `gt` is finite (1/0).
pub fn valid_mask<T: Float>(gt: &Tensor<T>, valid: &Tensor<T>, max_disp: usize) -> Tensor<T> {
    let limit: T = lit(max_disp as f64);
    gt.zip_same(valid, "valid_mask", |g, v| {
        match v >= lit(0.5) && g.is_finite() && g.abs() < limit {
            true => T::one(),
            false => T::zero(),
        }
    })
}

/// Eq. (17)–(19) with IGEV's normalised `γ'` (spec A8): `d0_full` and the predictions
/// `[B, 1, H, W]`; SSIM on the last prediction with data range `max_disp` (192 for the full
/// model, spec §17.4).
pub fn total_loss<T: Float>(
    d0_full: &Var<T>,
    predictions: &[Var<T>],
    gt: &Tensor<T>,
    valid: &Tensor<T>,
    max_disp: usize,
) -> LossTerms<T> {
    total_loss_filled(d0_full, predictions, gt, valid, (gt, valid), max_disp)
}

/// [`total_loss`] for sparse ground truth (spec §18.6): the init and sequence terms over the
/// sparse `gt`/`valid`, the SSIM term over the nearest-filled ground truth `filled` (map and
/// validity; a sample with no valid pixel has validity 0 and drops out of the SSIM mean).
pub fn total_loss_filled<T: Float>(
    d0_full: &Var<T>,
    predictions: &[Var<T>],
    gt: &Tensor<T>,
    valid: &Tensor<T>,
    filled: (&Tensor<T>, &Tensor<T>),
    max_disp: usize,
) -> LossTerms<T> {
    let mask = valid_mask(gt, valid, max_disp);
    let init = smooth_l1_masked(d0_full, gt, &mask);
    let weights = sequence_weights(predictions.len());
    let sequence = predictions
        .iter()
        .zip(weights)
        .map(|(p, w)| l1_masked(p, gt, &mask).mul_scalar(lit(w)))
        .reduce(|a, b| a.add(&b))
        .expect("at least one prediction");
    let last = predictions.last().expect("at least one prediction");
    let ssim_mask = valid_mask(filled.0, filled.1, max_disp);
    let ssim = ssim_loss_masked(last, filled.0, &ssim_mask, max_disp as f64);
    let total = init
        .mul_scalar(lit(LAMBDA_INIT))
        .add(&sequence)
        .add(&ssim.mul_scalar(lit(LAMBDA_SSIM)));
    LossTerms {
        init,
        sequence,
        ssim,
        total,
    }
}

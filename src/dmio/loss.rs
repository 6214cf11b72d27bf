//! The training loss of spec §17 (paper Eq. (17)–(19)): `L = λ1·L_init + L_pixel + λ2·L_diff`
//! with `λ1 = 1`, `λ2 = 0.5`, on full-resolution predictions; and an optional matching loss on
//! the all-pairs correlation, which is not the paper's.

use super::bridge::sequence_weights;
use crate::autograd::Var;
use crate::layers::loss::{
    l1_masked, smooth_l1_masked, soft_cross_entropy_masked, ssim_loss_masked,
};
use crate::tensor::{lit, Float, Tensor};

/// Weight of the init loss.
pub const LAMBDA_INIT: f64 = 1.0;
/// Weight of the SSIM (diffusion) loss.
pub const LAMBDA_SSIM: f64 = 0.5;

/// The three terms and their weighted sum.
pub struct LossTerms<T: Float> {
    /// `L_init`, Eq. (17): smooth L1 of `d0_full` over the valid pixels (a scalar).
    pub init: Var<T>,
    /// `L_pixel`, Eq. (18): the `γ'`-weighted sum of every prediction's masked L1.
    pub sequence: Var<T>,
    /// `L_diff`: `1 − SSIM` of the last prediction against the (filled) ground truth (spec §17.4).
    pub ssim: Var<T>,
    /// `λ1·L_init + L_pixel + λ2·L_diff`, Eq. (19).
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

/// The loss of the full-resolution refinement (`refinement::Refinement`; not the paper's): the
/// masked L1 of the refined disparity `[B, 1, H, W]` over the valid pixels (spec §17.1), with
/// weight 1, added to Eq. (19).
pub fn refinement_loss<T: Float>(
    refined: &Var<T>,
    gt: &Tensor<T>,
    valid: &Tensor<T>,
    max_disp: usize,
) -> Var<T> {
    l1_masked(refined, gt, &valid_mask(gt, valid, max_disp))
}

/// The classes and targets of [`matching_loss`] at 1/4 resolution, per left pixel
/// `m = (b·h + y)·w + x` (rows) and right-image column `x'` (classes): `[B·h·w, w]` each, with
/// the row validity `[B·h·w]`.
pub struct MatchingTargets<T: Float> {
    /// 1 on the columns of the disparity range, `x' ∈ [x − (D − 1), x] ∩ [0, w)` for
    /// `D = max_disp/4` levels: the columns the cost volume compares (spec §7).
    pub allowed: Tensor<T>,
    /// The true match `x − d` split linearly between its two neighbouring columns.
    pub target: Tensor<T>,
    /// 1 where the ground truth is valid (spec §17.1) and its match `x − d` lies in the range
    /// and in the image.
    pub valid: Tensor<T>,
}

/// [`MatchingTargets`] from full-resolution `gt`, `valid` `[B, 1, H, W]` (sides multiples of 4),
/// sampled as spec A2 samples the bridge's target: `d = gt[4y, 4x]/4`.
pub fn matching_targets<T: Float>(
    gt: &Tensor<T>,
    valid: &Tensor<T>,
    max_disp: usize,
) -> MatchingTargets<T> {
    let [b, _, hh, ww] = gt.shape().try_into().expect("gt is [B, 1, H, W]");
    let (h, w, levels) = (hh / 4, ww / 4, max_disp / 4);
    let mask = valid_mask(gt, valid, max_disp);
    // The match column `x − d` of pixel m, where it counts.
    let matches: Vec<Option<f64>> = (0..b * h * w)
        .map(|m| {
            let (n, y, x) = (m / (h * w), (m / w) % h, m % w);
            let j = (n * hh + 4 * y) * ww + 4 * x;
            let d = gt.data()[j].to_f64().unwrap_or(f64::NAN) / 4.0;
            let column = x as f64 - d;
            let counts = mask.data()[j] > T::zero() && d >= 0.0;
            (counts && d <= (levels - 1) as f64 && column >= 0.0).then_some(column)
        })
        .collect();
    let allowed = Tensor::from_fn(&[b * h * w, w], |i| {
        let (x, column) = ((i / w) % w, i % w);
        lit((column + levels > x && column <= x) as u8 as f64)
    });
    let target = Tensor::from_fn(&[b * h * w, w], |i| {
        let Some(c) = matches[i / w] else {
            return T::zero();
        };
        // Hat of width one column: weight 1 − |x' − c| on the two columns around c.
        lit((1.0 - ((i % w) as f64 - c).abs()).max(0.0))
    });
    let valid = Tensor::from_fn(&[b * h * w], |m| lit(matches[m].is_some() as u8 as f64));
    MatchingTargets {
        allowed,
        target,
        valid,
    }
}

/// The optional matching loss, a departure from the paper and from IGEV (off unless a run asks
/// for it): the cross-entropy of the softmax of the all-pairs correlation `C_A` (Eq. (4), level
/// 0, `[B·h·w, w]`) over each left pixel's disparity range, against its true match (see
/// [`MatchingTargets`]), pooled over the pixels that have one. It asks the matching descriptors
/// to match on their own, which the losses of Eq. (17)–(19) ask only through the update block's
/// lookup.
pub fn matching_loss<T: Float>(
    correlation: &Var<T>,
    gt: &Tensor<T>,
    valid: &Tensor<T>,
    max_disp: usize,
) -> Var<T> {
    let t = matching_targets(gt, valid, max_disp);
    soft_cross_entropy_masked(correlation, &t.allowed, &t.target, &t.valid)
}

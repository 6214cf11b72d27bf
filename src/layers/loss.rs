//! Masked losses (spec §17): smooth-L1, L1 and SSIM, each averaged over the valid pixels of a
//! 0/1 mask; and a soft cross-entropy over rows of classes (the optional matching loss,
//! `dmio::loss::matching_loss`), averaged over the valid rows.
//!
//! Every loss is the **pooled** mean over the valid pixels of the whole batch (IGEV's
//! `sequence_loss`, spec §17.1), written as `Σ mask·ℓ / max(Σ mask, 1)`: an empty mask gives a
//! loss of exactly 0 and zero gradients, never `0/0`. Ground truth and masks are data (plain
//! tensors); only the prediction carries a gradient. Values of the ground truth at invalid
//! pixels never reach the result (they may be `inf` or NaN, as in sparse KITTI maps).

use crate::autograd::Var;
use crate::tensor::{lit, Float, Tensor};

/// Side of the SSIM Gaussian window.
pub const SSIM_WINDOW: usize = 11;
/// Standard deviation of the SSIM Gaussian window, in pixels.
pub const SSIM_SIGMA: f64 = 1.5;
/// SSIM's stabilisers `C1 = (0.01·L)²`, `C2 = (0.03·L)²` for a data range `L = 1`: the maps are
/// divided by the caller's data range first (spec §17.4: 192 disparity pixels).
pub const SSIM_C1: f64 = 0.01 * 0.01;
/// SSIM's `C2 = (0.03·L)²` for a data range `L = 1` (see [`SSIM_C1`]).
pub const SSIM_C2: f64 = 0.03 * 0.03;

/// `(Σ mask ⊙ per_pixel) / max(Σ mask, 1)`.
fn masked_mean<T: Float>(per_pixel: &Var<T>, mask: &Tensor<T>) -> Var<T> {
    assert_eq!(
        per_pixel.shape(),
        mask.shape(),
        "masked loss: prediction {:?} and mask {:?} differ in shape",
        per_pixel.shape(),
        mask.shape()
    );
    let count: T = mask.data().iter().fold(T::zero(), |s, &m| s + m);
    let total = per_pixel.mul(&Var::constant(mask.clone())).sum_all();
    total.mul_scalar(count.max(T::one()).recip())
}

/// `pred − gt` with the invalid pixels' ground truth replaced by 0, so that `inf`/NaN there
/// cannot reach the loss through `0·inf`.
fn masked_error<T: Float>(pred: &Var<T>, gt: &Tensor<T>, mask: &Tensor<T>) -> Var<T> {
    assert_eq!(
        gt.shape(),
        mask.shape(),
        "masked loss: ground truth {:?} and mask {:?} differ in shape",
        gt.shape(),
        mask.shape()
    );
    let clean = gt.zip_same(mask, "masked loss", |g, m| {
        if m > T::zero() {
            g
        } else {
            T::zero()
        }
    });
    pred.sub(&Var::constant(clean))
}

/// PyTorch's `smooth_l1_loss` with `β = 1` over the valid pixels (spec §17.2, Eq. (17)):
/// `ℓ(e) = 0.5·e²` for `|e| < 1`, `|e| − 0.5` otherwise. Written as `0.5·q² + (|e| − q)` with
/// `q = min(|e|, 1)`, which is both branches at once.
pub fn smooth_l1_masked<T: Float>(pred: &Var<T>, gt: &Tensor<T>, mask: &Tensor<T>) -> Var<T> {
    let abs = masked_error(pred, gt, mask).abs();
    let q = abs.clamp(T::zero(), T::one());
    let per_pixel = q.mul(&q).mul_scalar(lit(0.5)).add(&abs.sub(&q));
    masked_mean(&per_pixel, mask)
}

/// Mean absolute error over the valid pixels (the terms of the sequence loss, spec §17.3).
pub fn l1_masked<T: Float>(pred: &Var<T>, gt: &Tensor<T>, mask: &Tensor<T>) -> Var<T> {
    masked_mean(&masked_error(pred, gt, mask).abs(), mask)
}

/// The normalised 1-D Gaussian `g(i) ∝ exp(−(i − 5)²/(2σ²))`, `i = 0..11`.
fn gaussian_1d() -> Vec<f64> {
    let centre = (SSIM_WINDOW / 2) as f64;
    let g: Vec<f64> = (0..SSIM_WINDOW)
        .map(|i| (-((i as f64 - centre).powi(2)) / (2.0 * SSIM_SIGMA * SSIM_SIGMA)).exp())
        .collect();
    let total: f64 = g.iter().sum();
    g.into_iter().map(|v| v / total).collect()
}

/// The 11×11 window `w(y, x) = g(y)·g(x)`, one copy per channel of a depthwise convolution:
/// `[channels, 1, 11, 11]`.
fn gaussian_window<T: Float>(channels: usize) -> Tensor<T> {
    let g = gaussian_1d();
    let n = SSIM_WINDOW;
    Tensor::from_fn(&[channels, 1, n, n], |i| {
        let (y, x) = ((i / n) % n, i % n);
        lit(g[y] * g[x])
    })
}

/// `1 − SSIM` over the valid pixels (the diffusion term of spec §17.4), for `pred`, `gt`
/// `[B, 1, H, W]` and a 0/1 `mask` of the same shape.
///
/// Both maps are divided by `data_range` (192 in DMIO's loss). Where the ground truth is invalid
/// the (stop-gradient) prediction is substituted into it, so that the holes of a sparse map do
/// not distort the windows around them. With local Gaussian-weighted means `μ`, variances `σ²`
/// and covariance `σ_pg` (11×11 window, σ = 1.5, zero-padded "same" filtering):
/// `SSIM = ((2μ_pμ_g + C1)(2σ_pg + C2)) / ((μ_p² + μ_g² + C1)(σ_p² + σ_g² + C2))`,
/// and the loss is the masked mean of `1 − SSIM`: `1 − mean SSIM` when any pixel is valid, 0
/// when none is.
pub fn ssim_loss_masked<T: Float>(
    pred: &Var<T>,
    gt: &Tensor<T>,
    mask: &Tensor<T>,
    data_range: f64,
) -> Var<T> {
    let shape = pred.shape().to_vec();
    assert!(
        shape.len() == 4 && shape[1] == 1 && gt.shape() == shape,
        "ssim_loss_masked: prediction {shape:?} and ground truth {:?} must both be [B, 1, H, W]",
        gt.shape()
    );
    let scale: T = lit(1.0 / data_range);
    let p = pred.mul_scalar(scale);
    let (p_data, gt_data, valid) = (p.value().data(), gt.data(), mask.data());
    let filled = Tensor::from_fn(&shape, |i| match valid[i] > T::zero() {
        true => gt_data[i] * scale,
        false => p_data[i],
    });
    let g = Var::constant(filled);
    let ssim = ssim_map(&p, &g);
    masked_mean(&ssim.neg().add_scalar(T::one()), mask)
}

/// The SSIM map of two `[B, 1, H, W]` maps (same shape), from the five local moments filtered
/// together by one depthwise convolution.
fn ssim_map<T: Float>(p: &Var<T>, g: &Var<T>) -> Var<T> {
    use crate::tensor::conv::ConvArgs;
    let stacked = Var::concat(&[p, g, &p.mul(p), &g.mul(g), &p.mul(g)], 1);
    let window = Var::constant(gaussian_window::<T>(5));
    let args = ConvArgs::new().padding(SSIM_WINDOW / 2).groups(5);
    let local = stacked.conv2d(&window, None, args);
    let m = local.split(&[1, 1, 1, 1, 1], 1);
    let (mu_p, mu_g) = (&m[0], &m[1]);
    let (mu_pp, mu_gg, mu_pg) = (mu_p.mul(mu_p), mu_g.mul(mu_g), mu_p.mul(mu_g));
    let var_p = m[2].sub(&mu_pp);
    let var_g = m[3].sub(&mu_gg);
    let cov = m[4].sub(&mu_pg);
    let (c1, c2): (T, T) = (lit(SSIM_C1), lit(SSIM_C2));
    let two: T = lit(2.0);
    let numerator = mu_pg
        .mul_scalar(two)
        .add_scalar(c1)
        .mul(&cov.mul_scalar(two).add_scalar(c2));
    let denominator = mu_pp
        .add(&mu_gg)
        .add_scalar(c1)
        .mul(&var_p.add(&var_g).add_scalar(c2));
    numerator.div(&denominator)
}

/// What the disallowed classes' logits are shifted by in [`soft_cross_entropy_masked`]: far
/// enough below any logit that `exp` of the difference is exactly 0 in f32 and f64, finite so
/// that `0·shifted` stays 0.
const DISALLOWED: f64 = -1e30;

/// The cross-entropy of soft targets over the allowed classes of each row, pooled over the valid
/// rows: for `logits [M, K]`, a 0/1 `allowed [M, K]`, targets `target [M, K]` (probabilities over
/// the allowed classes of a row) and a 0/1 row `mask [M]`,
/// `ℓ_m = −Σ_k target[m, k] · log softmax_{allowed}(logits[m])_k`, where the softmax runs over the
/// row's allowed classes only, and the loss is `Σ mask·ℓ / max(Σ mask, 1)`. Targets of invalid rows
/// and of disallowed classes never reach the result.
pub fn soft_cross_entropy_masked<T: Float>(
    logits: &Var<T>,
    allowed: &Tensor<T>,
    target: &Tensor<T>,
    mask: &Tensor<T>,
) -> Var<T> {
    let shape = logits.shape().to_vec();
    assert!(
        shape.len() == 2 && allowed.shape() == shape && target.shape() == shape,
        "soft_cross_entropy_masked: logits {shape:?}, allowed {:?} and targets {:?} must all be \
         [M, K]",
        allowed.shape(),
        target.shape()
    );
    let classes = shape[1];
    let (on, row_valid) = (allowed.data(), mask.data());
    let shift = Tensor::from_fn(&shape, |i| match on[i] > T::zero() {
        true => T::zero(),
        false => lit(DISALLOWED),
    });
    let kept = Tensor::from_fn(&shape, |i| {
        match on[i] > T::zero() && row_valid[i / classes] > T::zero() {
            true => target.data()[i],
            false => T::zero(),
        }
    });
    let log_p = logits.add(&Var::constant(shift)).log_softmax(-1);
    // ℓ_m [M]
    let per_row = log_p.mul(&Var::constant(kept)).sum(&[-1], false).neg();
    masked_mean(&per_row, mask)
}

//! Upsampling of 1/4-resolution disparities to full resolution (spec §9, §14.1; IGEV
//! `context_upsample`; the paper's "spatial upsampling module", resolution A18).

use crate::autograd::Var;

/// Spec §14.1 step 3: `ContextUpsample(d, W)` for `disp [B, 1, h, w]` (already scaled to
/// full-resolution units, i.e. `4δ`) and softmax weights `[B, 9, 4h, 4w]`: pixel `(Y, X)` is
/// `Σ_k W_k(Y, X) · U_k(⌊Y/4⌋, ⌊X/4⌋)` where `U` is the zero-padded 3×3 unfold of `disp`
/// (channel `k = 3(dy+1) + (dx+1)`). Result `[B, 1, 4h, 4w]`.
pub fn context_upsample<T: crate::tensor::Float>(disp: &Var<T>, weights: &Var<T>) -> Var<T> {
    let [b, one, h, w] = disp.shape().try_into().unwrap_or_else(|_| {
        panic!(
            "context_upsample: disparity {:?} is not [B, 1, h, w]",
            disp.shape()
        )
    });
    assert_eq!(one, 1, "context_upsample: disparity has {one} channels");
    assert_eq!(
        weights.shape(),
        [b, 9, 4 * h, 4 * w],
        "context_upsample: weights for disparity {:?}",
        disp.shape()
    );
    let neighbourhoods = disp.unfold3x3().upsample_nearest(4);
    neighbourhoods.mul(weights).sum(&[1], true)
}

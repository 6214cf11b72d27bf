//! Inference on images of any size (spec §4): edge-replicate padding to a multiple of 32 (IGEV's
//! `InputPadder`, "sintel" mode), the network, and the crop back.

use super::model::{Dmio, Stage};
use crate::tensor::{Float, Tensor};

/// Padding `(top, bottom, left, right)` of an `h × w` image to multiples of 32: the odd pixel
/// goes to the bottom / right.
pub fn padding(h: usize, w: usize) -> (usize, usize, usize, usize) {
    let (ph, pw) = ((32 - h % 32) % 32, (32 - w % 32) % 32);
    (ph / 2, ph - ph / 2, pw / 2, pw - pw / 2)
}

/// `[B, C, H, W]` padded by edge replication.
pub fn pad_replicate<T: Float>(x: &Tensor<T>, pad: (usize, usize, usize, usize)) -> Tensor<T> {
    let [b, c, h, w] = x.shape().try_into().expect("pad_replicate: [B, C, H, W]");
    let (top, bottom, left, right) = pad;
    let (oh, ow) = (h + top + bottom, w + left + right);
    let data = x.data();
    Tensor::from_fn(&[b, c, oh, ow], |i| {
        let (plane, y, xx) = (i / (oh * ow), (i / ow) % oh, i % ow);
        let sy = y.saturating_sub(top).min(h - 1);
        let sx = xx.saturating_sub(left).min(w - 1);
        data[(plane * h + sy) * w + sx]
    })
}

/// `[B, C, H, W]` with `pad` removed again.
pub fn crop<T: Float>(x: &Tensor<T>, pad: (usize, usize, usize, usize)) -> Tensor<T> {
    let [b, c, oh, ow] = x.shape().try_into().expect("crop: [B, C, H, W]");
    let (top, bottom, left, right) = pad;
    let (h, w) = (oh - top - bottom, ow - left - right);
    let data = x.data();
    Tensor::from_fn(&[b, c, h, w], |i| {
        let (plane, y, xx) = (i / (h * w), (i / w) % h, i % w);
        data[(plane * oh + y + top) * ow + xx + left]
    })
}

impl<T: Float> Dmio<T> {
    /// The final full-resolution disparity `[B, 1, H, W]` for images `[B, 3, H, W]` in
    /// `[0, 255]` of any size, after `iters` iterations (spec §4, §15.4). Records nothing.
    pub fn infer(&self, left: &Tensor<T>, right: &Tensor<T>, iters: usize) -> Tensor<T> {
        self.infer_observed(left, right, iters, &mut |_| {})
    }

    /// [`Dmio::infer`], showing `observe` each stage of the padded computation as it completes.
    pub fn infer_observed(
        &self,
        left: &Tensor<T>,
        right: &Tensor<T>,
        iters: usize,
        observe: &mut dyn FnMut(Stage<'_, T>),
    ) -> Tensor<T> {
        assert_eq!(
            left.shape(),
            right.shape(),
            "infer: the two views differ in shape"
        );
        let pad = padding(left.shape()[2], left.shape()[3]);
        let (l, r) = (pad_replicate(left, pad), pad_replicate(right, pad));
        crop(&self.infer_aligned_observed(&l, &r, iters, observe), pad)
    }
}

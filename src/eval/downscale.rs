//! Running the network at a fraction of an image's size: images reduced by box filtering, ground
//! truth by sampling each block's centre (how `dmio infer/eval --downscale` and the training
//! validation on quarter-size Aloe see a large pair).

use crate::data::resize;
use crate::tensor::Tensor;

/// `[B, C, H, W]` reduced by `factor` in both directions by averaging `factor × factor` blocks
/// (the last partial row and column of blocks are dropped; [`resize::box_downscale`]).
pub fn box_downscale(image: &Tensor<f32>, factor: usize) -> Tensor<f32> {
    let [b, c, h, w] = image
        .shape()
        .try_into()
        .expect("box_downscale: [B, C, H, W]");
    let reduced = resize::box_downscale(&image.clone().reshaped(&[b * c, h, w]), factor);
    let (oh, ow) = (reduced.shape()[1], reduced.shape()[2]);
    reduced.reshaped(&[b, c, oh, ow])
}

/// A one-channel map `[1, 1, H, W]` reduced by `factor`: each block takes the value of its centre
/// pixel `(f·y + f/2, f·x + f/2)` (the last partial row and column of blocks are dropped).
pub fn centre_samples(map: &Tensor<f32>, factor: usize) -> Tensor<f32> {
    let [_, _, h, w] = map
        .shape()
        .try_into()
        .expect("centre_samples: [1, 1, H, W]");
    let (oh, ow) = (h / factor, w / factor);
    let centre = |y: usize, x: usize| (y * factor + factor / 2) * w + x * factor + factor / 2;
    Tensor::from_fn(&[1, 1, oh, ow], |i| map.data()[centre(i / ow, i % ow)])
}

/// Ground truth `[1, 1, H, W]` (with its validity) reduced by `factor`: each block takes the
/// disparity of its centre pixel divided by `f` (the value a disparity has at the reduced
/// width), valid where that pixel is ([`centre_samples`]).
pub fn downscale_ground_truth(
    disp: &Tensor<f32>,
    valid: &Tensor<f32>,
    factor: usize,
) -> (Tensor<f32>, Tensor<f32>) {
    let scale = 1.0 / factor as f32;
    let disp = centre_samples(disp, factor).map(|d| d * scale);
    (disp, centre_samples(valid, factor))
}

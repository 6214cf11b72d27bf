//! The small photographs of `examples/autoscale.rs` and `examples/windows.rs`: procedural scenes
//! reduced twice, as a photograph is, and the bad-2 count both measure them by.

use dmio::data::{Batch, Photos, SceneGenerator, SceneParams};
use dmio::eval::downscale::{box_downscale, downscale_ground_truth};
use dmio::tensor::Tensor;
use std::error::Error;

/// The largest disparities `D` of the small photographs before their reduction, one set of
/// scenes per value.
pub const RANGES: [f64; 6] = [60.0, 80.0, 100.0, 120.0, 140.0, 160.0];

/// The generator of the small photographs with disparities up to `d` before their reduction:
/// default-layout scenes rendered at 256×512 (reduce them with [`reduced`]).
pub fn generator(d: f64) -> Result<SceneGenerator, Box<dyn Error>> {
    let params = SceneParams {
        height: 256,
        width: 512,
        disparity: (1.0, d),
        ..SceneParams::default()
    };
    Ok(SceneGenerator::new(params, Photos::bundled()?)?)
}

/// Bad-2 pixels and valid pixels of a prediction against the pair's ground truth.
pub fn bad2(pred: &Tensor<f32>, pair: &Batch) -> (usize, usize) {
    let pixels = pred
        .data()
        .iter()
        .zip(pair.disparity.data())
        .zip(pair.valid.data());
    pixels
        .filter(|&((_, &g), &v)| v > 0.5 && g.is_finite())
        .fold((0, 0), |(bad, n), ((&p, &g), _)| {
            (bad + usize::from((p - g).abs() > 2.0), n + 1)
        })
}

/// `[B, C, H, W]` scene reduced twice, as a photograph is (the ground truth takes each block's
/// centre, halved).
pub fn reduced(pair: Batch) -> Batch {
    let (disparity, valid) = downscale_ground_truth(&pair.disparity, &pair.valid, 2);
    Batch {
        left: box_downscale(&pair.left, 2),
        right: box_downscale(&pair.right, 2),
        disparity,
        valid,
        filled: None,
    }
}

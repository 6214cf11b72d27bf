//! The fixed sets a run is measured on: procedural scenes from a seed no run trains on, and the
//! real Aloe pair (`assets/aloe`) at reduced size when it is present.

use super::run::ValidationSet;
use super::TrainError;
use crate::data::{Batch, SceneGenerator};
use crate::io::disparity::{read_disparity, GtFormat};
use crate::io::read_image;
use crate::tensor::Tensor;
use std::path::Path;

/// The seed of the held-aside procedural scenes. Training runs may not use it.
pub const VALIDATION_SEED: u64 = u64::MAX;

/// `count` procedural scenes of the validation seed, one pair each.
pub fn procedural_set(generator: &SceneGenerator, count: usize) -> ValidationSet {
    ValidationSet {
        name: "procedural".into(),
        pairs: (0..count as u64)
            .map(|i| generator.batch(VALIDATION_SEED, i, 1))
            .collect(),
    }
}

/// `[1, C, H, W]` reduced by `factor` in both directions by averaging `factor × factor` blocks
/// (the last partial row and column of blocks are dropped).
pub fn box_downscale(image: &Tensor<f32>, factor: usize) -> Tensor<f32> {
    let [b, c, h, w] = image
        .shape()
        .try_into()
        .expect("box_downscale: [B, C, H, W]");
    let (oh, ow) = (h / factor, w / factor);
    let data = image.data();
    let area = (factor * factor) as f64;
    Tensor::from_fn(&[b, c, oh, ow], |i| {
        let (plane, y, x) = (i / (oh * ow), (i / ow) % oh, i % ow);
        let mut sum = 0.0f64;
        for dy in 0..factor {
            let row = (plane * h + y * factor + dy) * w + x * factor;
            sum += data[row..row + factor]
                .iter()
                .map(|&v| v as f64)
                .sum::<f64>();
        }
        (sum / area) as f32
    })
}

/// Ground truth `[1, 1, H, W]` (with its validity) reduced by `factor`: each block takes the
/// disparity of its centre pixel `(f·y + f/2, f·x + f/2)` divided by `f` (the value a
/// disparity has at the reduced width), valid where that pixel is.
pub fn downscale_ground_truth(
    disp: &Tensor<f32>,
    valid: &Tensor<f32>,
    factor: usize,
) -> (Tensor<f32>, Tensor<f32>) {
    let [_, _, h, w] = disp
        .shape()
        .try_into()
        .expect("downscale_ground_truth: [1, 1, H, W]");
    let (oh, ow) = (h / factor, w / factor);
    let centre = |y: usize, x: usize| (y * factor + factor / 2) * w + x * factor + factor / 2;
    let pick = |t: &Tensor<f32>, scale: f32| {
        Tensor::from_fn(&[1, 1, oh, ow], |i| {
            t.data()[centre(i / ow, i % ow)] * scale
        })
    };
    (pick(disp, 1.0 / factor as f32), pick(valid, 1.0))
}

/// The Aloe pair of `dir` (aloeL.jpg, aloeR.jpg, aloeGT.png: 8-bit disparity, 0 = unknown)
/// reduced by `factor`, as a validation set named `aloe/<factor>`.
pub fn aloe_set(dir: &Path, factor: usize) -> Result<ValidationSet, TrainError> {
    let data = |e: crate::io::IoError| TrainError::Data(e.to_string());
    let left = read_image(&dir.join("aloeL.jpg")).map_err(data)?;
    let right = read_image(&dir.join("aloeR.jpg")).map_err(data)?;
    let gt = read_disparity(&dir.join("aloeGT.png"), GtFormat::Png8).map_err(data)?;
    let (disparity, valid) = downscale_ground_truth(&gt.disp, &gt.valid, factor);
    Ok(ValidationSet {
        name: format!("aloe/{factor}"),
        pairs: vec![Batch {
            left: box_downscale(&left, factor),
            right: box_downscale(&right, factor),
            disparity,
            valid,
            filled: None,
        }],
    })
}

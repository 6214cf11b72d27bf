//! The fixed sets a run is measured on: procedural scenes from a seed no run trains on, and the
//! real Aloe pair (`assets/aloe`) at reduced size when it is present.

use super::run::ValidationSet;
use super::TrainError;
use crate::data::{Batch, SceneGenerator};
use crate::dmio::model::Dmio;
use crate::eval::downscale::{box_downscale, downscale_ground_truth};
use crate::io::disparity::{read_disparity, GtFormat};
use crate::io::read_image;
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

/// EPE and bad-2 (%) of `net`'s inference with `iters` updates on `set`, pooled over all valid
/// pixels (call `set_training(false)` first for the running statistics).
pub fn score(net: &Dmio<f32>, set: &ValidationSet, iters: usize) -> (f64, f64) {
    let (mut sum, mut bad, mut count) = (0.0f64, 0usize, 0usize);
    for pair in &set.pairs {
        let pred = net.infer(&pair.left, &pair.right, iters);
        let it = pred
            .data()
            .iter()
            .zip(pair.disparity.data())
            .zip(pair.valid.data());
        for ((&p, &g), &v) in it {
            if v > 0.5 && g.is_finite() {
                let e = (p as f64 - g as f64).abs();
                sum += e;
                bad += usize::from(e > 2.0);
                count += 1;
            }
        }
    }
    let n = count.max(1) as f64;
    (sum / n, 100.0 * bad as f64 / n)
}

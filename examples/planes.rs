//! Sub-cell precision (issue 8): a model on the simplest scenes there are — one textured,
//! fronto-parallel plane filling the view at a constant disparity `d` — for `d` swept in steps of
//! 0.5 px across one cell of the 1/4-resolution grid the network matches on (4 px), at two
//! depths. A model whose answer is as precise between the grid's levels as on them shows the same
//! error for every `d`; one whose initial disparity `D0` (Eq. 3, the soft-argmax over the levels)
//! is drawn towards the nearest level shows a sawtooth of period 4 px in the signed error
//! ("pixel-locking"), and then its errors scale with the grid, not with the image.
//!
//! ```sh
//! cargo run --release --example planes -- weights/dmio-tiny.safetensors
//! ```
//!
//! For each `d`: 8 scenes of the validation seed at 128×256 (noise and photograph textures, the
//! default photometric effects), pixels with `x ≥ d + 8` (seen by both cameras, away from the left
//! border); the median signed error of `D0` (×4, at 1/4 resolution) and of the answer after
//! `N = 8` updates, the median absolute error and bad-2 of the answer, in pixels.

#[path = "common/model.rs"]
mod model;

use dmio::data::{Photos, SceneGenerator, SceneParams};
use dmio::dmio::model::{Dmio, Stage};
use dmio::tensor::Tensor;
use dmio::train::validation::VALIDATION_SEED;
use model::model_from_args;
use std::error::Error;

/// Updates at inference.
const ITERS: usize = 8;
/// Scenes per disparity.
const SCENES: u64 = 8;
/// The disparities: one grid cell (4 px) in steps of 0.5 px, starting at two levels.
const STARTS: [f64; 2] = [16.0, 40.0];

fn main() -> Result<(), Box<dyn Error>> {
    dmio::cli::memory::keep_freed_memory();
    let net = model_from_args("planes")?;
    println!("    d | D0 signed median | answer signed median | answer |e| median | bad-2 %");
    for start in STARTS {
        for step in 0..=8 {
            let d = start + 0.5 * step as f64;
            let errors = plane_errors(&net, d)?;
            println!(
                "{d:5.1} | {:+16.3} | {:+20.3} | {:18.3} | {:7.1}",
                median(errors.d0.clone()),
                median(errors.answer.clone()),
                median(errors.answer.iter().map(|e| e.abs()).collect()),
                100.0 * share(&errors.answer, |e| e.abs() > 2.0),
            );
        }
    }
    Ok(())
}

/// Signed errors (prediction − `d`, pixels) of `D0` (at 1/4 resolution, ×4) and of the answer.
struct Errors {
    d0: Vec<f64>,
    answer: Vec<f64>,
}

/// The errors of `net` on the plane scenes at disparity `d`.
fn plane_errors(net: &Dmio<f32>, d: f64) -> Result<Errors, Box<dyn Error>> {
    let params = SceneParams {
        shapes: (0, 0),
        background_slant: (0.0, 0.0),
        disparity: (d, d),
        ..SceneParams::default()
    };
    let generator = SceneGenerator::new(params, Photos::bundled()?)?;
    let mut errors = Errors {
        d0: Vec::new(),
        answer: Vec::new(),
    };
    for index in 0..SCENES {
        let pair = generator.batch(VALIDATION_SEED, index, 1);
        let answer = net.infer_aligned_observed(&pair.left, &pair.right, ITERS, &mut |stage| {
            if let Stage::Encoded(enc) = stage {
                // D0 [1, 1, H/4, W/4] in 1/4 units; its pixel x sees the full-size columns 4x…4x+3.
                errors
                    .d0
                    .extend(seen_errors(enc.volumes.d0.value(), 4.0, d));
            }
        });
        errors.answer.extend(seen_errors(&answer, 1.0, d));
    }
    Ok(errors)
}

/// `scale · map − d` at the pixels of `map` ([1, 1, h, w]) whose full-size column is at least
/// `d + 8`.
fn seen_errors(map: &Tensor<f32>, scale: f64, d: f64) -> Vec<f64> {
    let w = map.shape()[3];
    map.data()
        .iter()
        .enumerate()
        .filter(|(i, _)| scale * (i % w) as f64 >= d + 8.0)
        .map(|(_, &v)| scale * f64::from(v) - d)
        .collect()
}

fn median(mut values: Vec<f64>) -> f64 {
    values.sort_by(f64::total_cmp);
    values[values.len() / 2]
}

fn share(values: &[f64], keep: impl Fn(f64) -> bool) -> f64 {
    values.iter().filter(|&&v| keep(v)).count() as f64 / values.len() as f64
}

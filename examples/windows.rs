//! A measurement, not a feature (issue 8): does a larger test-time enlargement help once the cost
//! volume is slid along the disparity axis so that the enlarged disparities fit it?
//!
//! `--upscale auto` stops at the largest `U` whose enlarged disparities fit the volume's depth
//! `M`. At `U + 1` they no longer fit, but a volume that starts at `s` instead of 0 holds the
//! disparities `s … s + M`: the right view shifted `s` pixels to the right (its first column
//! repeated) turns a disparity `d` into `d − s`. Each window's answer plus `s` is a full answer
//! that is right where the pixel's disparity lies inside the window; the windows are fused per
//! pixel by the auto answer (enlarged, times `U + 1`): each pixel takes the window whose centre
//! `s + M/2` is nearest to it. The windows start at `0, step, 2·step, …` up to the auto answer's
//! largest value.
//!
//! On the small photographs of `examples/autoscale.rs` (validation-seed scenes rendered at
//! 256×512, reduced twice), it prints the pooled bad-2 of the auto answer and of the fused
//! answers at `U + 1` for a few steps.
//!
//! ```sh
//! cargo run --release --example windows -- weights/dmio-tiny.safetensors
//! ```

#[path = "common/aloe_quarter.rs"]
mod aloe_quarter;
#[path = "common/counts.rs"]
mod counts;
#[path = "common/model.rs"]
mod model;
#[path = "common/small_photos.rs"]
mod small_photos;

use aloe_quarter::aloe_quarter;
use counts::{add, percentages};
use dmio::cli::common::AUTO_SCALE;
use dmio::data::Batch;
use dmio::dmio::model::Dmio;
use dmio::dmio::rescale::{resize_map, shrink_disparity, MAX_UPSCALE};
use dmio::tensor::Tensor;
use dmio::train::validation::VALIDATION_SEED;
use model::model_from_args;
use small_photos::{bad2, generator, reduced, RANGES};
use std::error::Error;

/// Scenes per disparity range.
const SCENES: u64 = 4;
/// Update iterations at inference.
const ITERS: usize = 8;
/// The window steps compared, as shares of the depth `M`.
const STEPS: [f64; 3] = [0.33, 0.42, 0.5];

/// `[1, 3, H, W]` shifted `s` columns to the right, the first column repeated.
fn shifted_right(view: &Tensor<f32>, s: usize) -> Tensor<f32> {
    let w = view.shape()[3];
    Tensor::from_fn(view.shape(), |i| {
        let x = i % w;
        view.data()[i - x + x.saturating_sub(s)]
    })
}

/// The fused answer at enlargement `u` with windows `step` pixels apart, chosen by `guide` (an
/// answer at the pair's size).
fn windowed(
    net: &Dmio<f32>,
    pair: &Batch,
    u: usize,
    step: usize,
    guide: &Tensor<f32>,
) -> Tensor<f32> {
    let depth = net.config.max_disp as f32;
    let big_guide = resize_map(guide, u as f64).map(|d| d * u as f32);
    let top = big_guide.data().iter().fold(0.0f32, |a, &b| a.max(b));
    let (left, right) = (
        resize_map(&pair.left, u as f64),
        resize_map(&pair.right, u as f64),
    );
    let mut fused = big_guide.data().to_vec();
    let mut best = vec![f32::INFINITY; fused.len()];
    let mut start = 0;
    while start as f32 <= top {
        let answer = net.infer(&left, &shifted_right(&right, start), ITERS);
        let centre = start as f32 + depth / 2.0;
        for (i, (&a, &g)) in answer.data().iter().zip(big_guide.data()).enumerate() {
            if (g - centre).abs() < best[i] {
                best[i] = (g - centre).abs();
                fused[i] = a + start as f32;
            }
        }
        start += step;
    }
    shrink_disparity(&Tensor::new(big_guide.shape(), fused), u)
}

/// Bad-2 counts of the auto answer and of the fused answers at `U + 1`, one per step, and the
/// auto `U`.
fn measure(net: &Dmio<f32>, pair: &Batch) -> (usize, Vec<(usize, usize)>) {
    let depth = net.config.max_disp;
    let first = net.infer(&pair.left, &pair.right, ITERS);
    let u = AUTO_SCALE.enlargement(&first, depth);
    let auto = net.infer_upscaled(&pair.left, &pair.right, ITERS, u);
    let mut counts = vec![bad2(&auto, pair)];
    for &share in &STEPS {
        let step = (share * depth as f64).round() as usize;
        let fused = match u < MAX_UPSCALE {
            true => windowed(net, pair, u + 1, step, &auto),
            false => auto.clone(),
        };
        counts.push(bad2(&fused, pair));
    }
    (u, counts)
}

fn main() -> Result<(), Box<dyn Error>> {
    dmio::cli::memory::keep_freed_memory();
    let net = model_from_args("windows")?;
    let aloe = aloe_quarter()?;
    let (u, counts) = measure(&net, &aloe);
    println!(
        "Aloe, quarter size: U = {u}, bad-2 auto / steps {STEPS:?}: {}",
        percentages(&counts, " / ")
    );
    // Pooled (bad, valid) for: auto, then each step at U + 1.
    let mut pooled = vec![(0usize, 0usize); 1 + STEPS.len()];
    for &d in &RANGES {
        let generator = generator(d)?;
        for i in 0..SCENES {
            let pair = reduced(generator.batch(VALIDATION_SEED, i, 1));
            let (u, counts) = measure(&net, &pair);
            println!(
                "D = {d}, scene {i}: U = {u}: {}",
                percentages(&counts, " / ")
            );
            add(&mut pooled, &counts);
        }
    }
    println!(
        "small photographs, pooled bad-2 (%), auto / windows at U + 1, steps {STEPS:?}: {}",
        percentages(&pooled, " / ")
    );
    Ok(())
}

//! Checking `--downscale auto` on procedural scenes (issue 8): does the reduction its rule picks
//! from a coarse run match the reduction that is best in the pair's own pixels?
//!
//! Validation-seed scenes rendered at 288×576 (every reduction 1 … 4 leaves whole blocks) with
//! disparities up to `D` = 60, 120, 180, 240 px, against a cost volume of the config's depth
//! (96 px for the bundle): the first range fits at full size, the others do not. For each scene
//! the network runs at 1/K of the size for K = 1 … 4, each answer is enlarged back (bilinear)
//! and multiplied by K, and bad-2 and EPE are measured in full-size pixels. The rule is the one
//! `dmio infer --downscale auto` uses ([`AUTO_SCALE`] from a run at [`coarse_factor`]), here with
//! the reductions bounded by 4 (the command allows up to 16).
//!
//! ```sh
//! cargo run --release --example autoreduce -- weights/dmio-tiny.safetensors
//! ```

#[path = "common/model.rs"]
mod model;

use dmio::cli::common::{AUTO_SCALE, COARSE_PIXELS};
use dmio::data::{Batch, Photos, SceneGenerator, SceneParams};
use dmio::dmio::rescale::{coarse_factor, enlarge_disparity};
use dmio::eval::downscale::box_downscale;
use dmio::train::validation::VALIDATION_SEED;
use model::model_from_args;
use std::error::Error;

/// Scenes per disparity range.
const SCENES: u64 = 8;
/// Update iterations at inference.
const ITERS: usize = 8;
/// The largest disparities `D` of the scenes, in full-size pixels.
const RANGES: [f64; 4] = [60.0, 120.0, 180.0, 240.0];
/// The reductions measured.
const MAX_K: usize = 4;
/// The scenes' size, divisible by every reduction measured.
const SIZE: (usize, usize) = (288, 576);

/// One scene's bad-2 pixels and absolute-error sum at each reduction, and its pixel count.
struct Scene {
    bad: [usize; MAX_K],
    error: [f64; MAX_K],
    pixels: usize,
    picked: usize,
}

/// The network's answer at 1/k of the pair's size, in full-size pixels.
fn answer_at(
    net: &dmio::dmio::model::Dmio<f32>,
    pair: &Batch,
    k: usize,
) -> dmio::tensor::Tensor<f32> {
    if k == 1 {
        return net.infer(&pair.left, &pair.right, ITERS);
    }
    let (l, r) = (box_downscale(&pair.left, k), box_downscale(&pair.right, k));
    enlarge_disparity(&net.infer(&l, &r, ITERS), k, SIZE)
}

/// A scene measured at every reduction, with the reduction the rule picks.
fn measure(net: &dmio::dmio::model::Dmio<f32>, pair: &Batch) -> Scene {
    let (h, w) = SIZE;
    let mut scene = Scene {
        bad: [0; MAX_K],
        error: [0.0; MAX_K],
        pixels: h * w,
        picked: 0,
    };
    let k0 = coarse_factor(h, w, COARSE_PIXELS, MAX_K);
    let coarse = {
        let (l, r) = (
            box_downscale(&pair.left, k0),
            box_downscale(&pair.right, k0),
        );
        net.infer(&l, &r, ITERS)
    };
    scene.picked = AUTO_SCALE.reduction(&coarse, k0, h * w, net.config.max_disp, MAX_K);
    for k in 1..=MAX_K {
        let pred = answer_at(net, pair, k);
        for (&p, &g) in pred.data().iter().zip(pair.disparity.data()) {
            let e = (p - g).abs();
            scene.bad[k - 1] += usize::from(e > 2.0);
            scene.error[k - 1] += e as f64;
        }
    }
    scene
}

/// Pooled bad-2 (%) and EPE (px) of the reduction `pick` chooses for each scene.
fn pooled(scenes: &[Scene], pick: impl Fn(&Scene) -> usize) -> (f64, f64) {
    let (bad, error, n) = scenes.iter().fold((0, 0.0, 0), |(b, e, n), s| {
        let k = pick(s);
        (b + s.bad[k - 1], e + s.error[k - 1], n + s.pixels)
    });
    (100.0 * bad as f64 / n as f64, error / n as f64)
}

fn main() -> Result<(), Box<dyn Error>> {
    dmio::cli::memory::keep_freed_memory();
    let net = model_from_args("autoreduce")?;
    println!(
        "cost volume {} px deep; D: bad-2 % / EPE px in full-size pixels",
        net.config.max_disp
    );
    for &d in &RANGES {
        let params = SceneParams {
            height: SIZE.0,
            width: SIZE.1,
            disparity: (1.0, d),
            ..SceneParams::default()
        };
        let generator = SceneGenerator::new(params, Photos::bundled()?)?;
        let scenes: Vec<Scene> = (0..SCENES)
            .map(|i| measure(&net, &generator.batch(VALIDATION_SEED, i, 1)))
            .collect();
        let fixed: Vec<String> = (1..=MAX_K)
            .map(|k| {
                let (bad, epe) = pooled(&scenes, |_| k);
                format!("K={k} {bad:.2}/{epe:.2}")
            })
            .collect();
        let (best, best_epe) = pooled(&scenes, |s| {
            (1..=MAX_K).min_by_key(|&k| s.bad[k - 1]).unwrap()
        });
        let (rule, rule_epe) = pooled(&scenes, |s| s.picked);
        let picked: String = scenes.iter().map(|s| s.picked.to_string()).collect();
        println!(
            "D = {d}: {} | best K per scene {best:.2}/{best_epe:.2} | rule {rule:.2}/{rule_epe:.2} (K: {picked})",
            fixed.join(", ")
        );
    }
    Ok(())
}

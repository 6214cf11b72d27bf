//! Choosing `--upscale auto`'s rule on procedural scenes, not on Aloe (issue 8): how much a test-time
//! enlargement `U` helps a pair whose disparities fill only part of the cost volume, and which
//! rule ([`AutoScale`]: a quantile of the first answer, a share of the depth) picks it best.
//!
//! Two sets of validation-seed scenes. **Small photographs**: rendered at 256×512 with
//! disparities up to `D` (60 … 160 px), then reduced twice (box filter; the ground truth takes
//! each block's centre, halved), so that 128×256 pairs with disparities up to `D / 2` (30 … 80
//! px) show finer detail than the network's cells, as a photograph reduced to a quarter does.
//! **Native**: the default layout at 128×256 (disparities up to 80 px), where no enlargement
//! should be chosen. For each scene the network runs at `U` = 1 … 4 (the cost volume as deep as
//! configured, in enlarged pixels); each rule's bad-2 is then that of the `U` it picks.
//! `--upscale auto` uses the rule with the lowest bad-2 on the small photographs among those
//! that enlarge none of the native scenes (the output with the bundle: `docs/runs/autoscale/`).
//!
//! ```sh
//! cargo run --release --example autoscale -- weights/dmio-tiny.safetensors
//! ```

#[path = "common/model.rs"]
mod model;
#[path = "common/small_photos.rs"]
mod small_photos;

use dmio::data::{Batch, Photos, SceneGenerator, SceneParams};
use dmio::dmio::rescale::{quantile, AutoScale, MAX_UPSCALE};
use dmio::tensor::Tensor;
use dmio::train::validation::VALIDATION_SEED;
use model::model_from_args;
use small_photos::{bad2, generator, reduced, RANGES};
use std::error::Error;

/// Scenes per disparity range.
const SCENES: u64 = 8;
/// Update iterations at inference.
const ITERS: usize = 8;
/// The quantiles and fills of the rules compared.
const QUANTILES: [f64; 4] = [0.95, 0.98, 0.99, 1.0];
const FILLS: [f64; 5] = [0.6, 0.7, 0.8, 0.9, 1.0];

/// One scene's measurements: the first answer's quantiles and the bad-2 pixel counts at each `U`.
struct Scene {
    quantiles: Vec<f64>,
    bad: [usize; MAX_UPSCALE],
    valid: usize,
}

/// The measurements of one pair.
fn measure(net: &dmio::dmio::model::Dmio<f32>, pair: &Batch) -> Scene {
    let mut bad = [0; MAX_UPSCALE];
    let mut quantiles = Vec::new();
    let mut valid = 0;
    for (i, slot) in bad.iter_mut().enumerate() {
        let pred = net.infer_upscaled(&pair.left, &pair.right, ITERS, i + 1);
        if i == 0 {
            quantiles = QUANTILES
                .iter()
                .map(|&p| quantile(pred.data(), p))
                .collect();
        }
        (*slot, valid) = bad2(&pred, pair);
    }
    Scene {
        quantiles,
        bad,
        valid,
    }
}

/// Pooled bad-2 (%) of the `U` that `pick` chooses for each scene.
fn pooled(scenes: &[Scene], pick: impl Fn(&Scene) -> usize) -> f64 {
    let (bad, n) = scenes.iter().fold((0, 0), |(bad, n), s| {
        (bad + s.bad[pick(s) - 1], n + s.valid)
    });
    100.0 * bad as f64 / n.max(1) as f64
}

/// The `U` a rule picks from a scene's first-answer quantile (index `qi`).
fn rule_pick(s: &Scene, qi: usize, fill: f64, max_disp: usize) -> usize {
    let rule = AutoScale {
        quantile: QUANTILES[qi],
        fill,
        max_pixels: usize::MAX,
    };
    rule.enlargement(&Tensor::new(&[1], vec![s.quantiles[qi] as f32]), max_disp)
}

fn main() -> Result<(), Box<dyn Error>> {
    dmio::cli::memory::keep_freed_memory();
    let net = model_from_args("autoscale")?;
    let max_disp = net.config.max_disp;
    let mut small = Vec::new();
    for &d in &RANGES {
        let generator = generator(d)?;
        for i in 0..SCENES {
            small.push(measure(
                &net,
                &reduced(generator.batch(VALIDATION_SEED, i, 1)),
            ));
        }
        eprintln!("small photographs, D = {d}: done");
    }
    let generator = SceneGenerator::new(SceneParams::default(), Photos::bundled()?)?;
    let native: Vec<Scene> = (0..SCENES)
        .map(|i| measure(&net, &generator.batch(VALIDATION_SEED, i, 1)))
        .collect();
    for (name, set) in [("small photographs", &small), ("native", &native)] {
        let fixed: Vec<String> = (1..=MAX_UPSCALE)
            .map(|u| format!("U={u} {:.2} %", pooled(set, |_| u)))
            .collect();
        let best = pooled(set, |s| {
            (1..=MAX_UPSCALE).min_by_key(|&u| s.bad[u - 1]).unwrap()
        });
        println!(
            "{name}: {} | best U per scene {best:.2} %",
            fixed.join(", ")
        );
    }
    println!("rule (quantile, fill): bad-2 small photographs / native, U picked (small)");
    for (qi, &p) in QUANTILES.iter().enumerate() {
        for &fill in &FILLS {
            let pick = |s: &Scene| rule_pick(s, qi, fill, max_disp);
            let picked: Vec<String> = small.iter().map(|s| pick(s).to_string()).collect();
            println!(
                "q{p:.2} fill {fill:.1}: {:.2} / {:.2} %  {}",
                pooled(&small, pick),
                pooled(&native, pick),
                picked.concat()
            );
        }
    }
    Ok(())
}

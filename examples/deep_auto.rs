//! `--upscale auto` with cost volumes deeper than the trained one (issue 8): for a network trained
//! with `dmio train --volume-depths`, is it better to enlarge a pair further and deepen the volume
//! to hold the enlarged disparities, than to stop at the largest `U` the trained depth holds?
//!
//! The sets on which `--upscale auto`'s rule was chosen (`examples/autoscale.rs`): 48 small
//! photographs (procedural scenes reduced twice, 128×256) and 8 native default-layout scenes
//! (128×256), and then quarter-size Aloe. For each pair, the first answer (`U = 1`, the trained
//! depth `M`) gives `q`, its 0.95 quantile. The rule with depth up to `M_max` picks the largest
//! `U` with `U · q ≤ 0.9 · M_max` (as `--upscale auto` does for `M_max = M`) and runs it with the
//! shallowest volume that holds `U · q / 0.9`, a multiple of 32 between `M` and `M_max` (enlarged
//! pixels). Printed: pooled bad-2 for each `M_max`, and the `(U, depth)` each picks on Aloe.
//!
//! ```sh
//! cargo run --release --example deep_auto -- MODEL.safetensors
//! ```

#[path = "common/aloe_quarter.rs"]
mod aloe_quarter;
#[path = "common/model.rs"]
mod model;
#[path = "common/small_photos.rs"]
mod small_photos;

use aloe_quarter::aloe_quarter;
use dmio::cli::common::AUTO_SCALE;
use dmio::data::{Batch, Photos, SceneGenerator, SceneParams};
use dmio::dmio::model::Dmio;
use dmio::train::validation::VALIDATION_SEED;
use model::model_from_args;
use small_photos::{bad2, generator, reduced, RANGES};
use std::collections::BTreeMap;
use std::error::Error;

/// Scenes per disparity range of the small photographs, and native scenes.
const SCENES: u64 = 8;
/// Update iterations at inference.
const ITERS: usize = 8;
/// The deepest volumes (enlarged pixels) the rules may use; the first is the trained depth.
const MAX_DEPTHS: [usize; 5] = [96, 128, 160, 192, 256];

/// What one rule did on one pair: the `(U, depth)` it picked and the bad-2 counts `(bad, valid)`.
type Pick = ((usize, usize), (usize, usize));

/// Bad-2 counts of one pair under each rule of [`MAX_DEPTHS`], each `(U, depth)` run once.
fn measure(net: &Dmio<f32>, pair: &Batch, trained: usize) -> Vec<Pick> {
    let first = net.infer(&pair.left, &pair.right, ITERS);
    let mut runs = BTreeMap::new();
    runs.insert((1, trained), bad2(&first, pair));
    MAX_DEPTHS
        .iter()
        .map(|&max_depth| {
            let (u, depth) = AUTO_SCALE.deepened(&first, trained, max_depth);
            let counts = *runs.entry((u, depth)).or_insert_with(|| {
                let pred = net.with_volume_depth(depth, || {
                    net.infer_upscaled(&pair.left, &pair.right, ITERS, u)
                });
                bad2(&pred, pair)
            });
            ((u, depth), counts)
        })
        .collect()
}

/// Pooled bad-2 (%) of each rule over `scenes`.
fn pooled(scenes: &[Vec<Pick>]) -> String {
    let shown: Vec<String> = (0..MAX_DEPTHS.len())
        .map(|r| {
            let (bad, n) = scenes
                .iter()
                .fold((0, 0), |(b, n), s| (b + s[r].1 .0, n + s[r].1 .1));
            format!("{:.2}", 100.0 * bad as f64 / n.max(1) as f64)
        })
        .collect();
    shown.join(" / ")
}

fn main() -> Result<(), Box<dyn Error>> {
    dmio::cli::memory::keep_freed_memory();
    let net = model_from_args("deep_auto")?;
    let trained = net.config.max_disp;
    let mut small = Vec::new();
    for &d in &RANGES {
        let generator = generator(d)?;
        for i in 0..SCENES {
            let pair = reduced(generator.batch(VALIDATION_SEED, i, 1));
            small.push(measure(&net, &pair, trained));
        }
        eprintln!("small photographs, D = {d}: done");
    }
    let generator = SceneGenerator::new(SceneParams::default(), Photos::bundled()?)?;
    let native: Vec<_> = (0..SCENES)
        .map(|i| measure(&net, &generator.batch(VALIDATION_SEED, i, 1), trained))
        .collect();
    let aloe = measure(&net, &aloe_quarter()?, trained);
    println!("bad-2 (%) with volumes up to {MAX_DEPTHS:?} px deep (enlarged pixels):");
    println!("small photographs: {}", pooled(&small));
    println!("native: {}", pooled(&native));
    println!("quarter-size Aloe: {}", pooled(std::slice::from_ref(&aloe)));
    let picked: Vec<String> = aloe
        .iter()
        .map(|((u, m), _)| format!("U={u} M={m}"))
        .collect();
    println!("Aloe picks: {}", picked.join(", "));
    for (name, set) in [("small photographs", &small), ("native", &native)] {
        let enlarged: Vec<String> = (0..MAX_DEPTHS.len())
            .map(|r| set.iter().filter(|s| s[r].0 .0 > 1).count().to_string())
            .collect();
        println!("{name}: pairs enlarged {}", enlarged.join(" / "));
    }
    Ok(())
}

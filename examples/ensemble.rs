//! The test-time ensemble of `--ensemble` (`src/dmio/ensemble.rs`), measured: bad-2 of each
//! member alone and of the median of the first 1, 2, 4 and 8 members, at the enlargement
//! `--upscale auto` picks, on quarter-size Aloe, the 48 small photographs of
//! `examples/autoscale.rs` (procedural scenes reduced twice) and 8 native default-layout scenes.
//!
//! ```sh
//! cargo run --release --example ensemble -- weights/dmio-tiny.safetensors
//! ```
//! (35 minutes on 2 cores shared with other runs; output in `docs/runs/ensemble/output.txt`).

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
use dmio::data::{Batch, Photos, SceneGenerator, SceneParams};
use dmio::dmio::ensemble::{median, MEMBERS, SIZES};
use dmio::dmio::model::Dmio;
use dmio::tensor::Tensor;
use dmio::train::validation::VALIDATION_SEED;
use model::model_from_args;
use small_photos::{bad2, generator, reduced, RANGES};
use std::error::Error;

const SCENES: u64 = 8;
const ITERS: usize = 8;

/// The bad-2 counts of each member alone and of the ensembles of each size in [`SIZES`], at the
/// enlargement `--upscale auto` picks.
type Counts = (usize, Vec<(usize, usize)>, Vec<(usize, usize)>);

fn measure(net: &Dmio<f32>, pair: &Batch) -> Counts {
    let first = net.infer(&pair.left, &pair.right, ITERS);
    let u = AUTO_SCALE.enlargement(&first, net.config.max_disp);
    let answers: Vec<Tensor<f32>> = MEMBERS
        .iter()
        .map(|m| {
            let (l, r) = (m.view(&pair.left), m.view(&pair.right));
            m.restore(&net.infer_upscaled(&l, &r, ITERS, u))
        })
        .collect();
    let alone = answers.iter().map(|a| bad2(a, pair)).collect();
    let fused = SIZES
        .iter()
        .map(|&n| bad2(&median(&answers[..n]), pair))
        .collect();
    (u, alone, fused)
}

fn main() -> Result<(), Box<dyn Error>> {
    dmio::cli::memory::keep_freed_memory();
    let net = model_from_args("ensemble")?;
    let aloe = aloe_quarter()?;
    let (u, single, fused) = measure(&net, &aloe);
    println!(
        "Aloe quarter U={u}: members {} | median of 1/2/4/8: {}",
        percentages(&single, " "),
        percentages(&fused, " ")
    );
    let mut sets: Vec<(String, Vec<Batch>)> = Vec::new();
    let mut small = Vec::new();
    for &d in &RANGES {
        let generator = generator(d)?;
        for i in 0..SCENES {
            small.push(reduced(generator.batch(VALIDATION_SEED, i, 1)));
        }
    }
    sets.push(("small photographs".into(), small));
    let native = SceneGenerator::new(SceneParams::default(), Photos::bundled()?)?;
    sets.push((
        "native".into(),
        (0..SCENES)
            .map(|i| native.batch(VALIDATION_SEED, i, 1))
            .collect(),
    ));
    for (name, pairs) in sets {
        let (mut ps, mut pf) = (vec![(0, 0); MEMBERS.len()], vec![(0, 0); SIZES.len()]);
        for (i, pair) in pairs.iter().enumerate() {
            let (u, single, fused) = measure(&net, pair);
            println!(
                "{name} {i} U={u}: members {} | median {}",
                percentages(&single, " "),
                percentages(&fused, " ")
            );
            add(&mut ps, &single);
            add(&mut pf, &fused);
        }
        println!(
            "{name} pooled: members {} | median of 1/2/4/8: {}",
            percentages(&ps, " "),
            percentages(&pf, " ")
        );
    }
    Ok(())
}

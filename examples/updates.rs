//! What the update iterations of a model contribute (issue 8): on Aloe at quarter size, cropped
//! to 256×320 (a multiple of 32, so no padding), at the 1/4 feature resolution where the updates
//! work, against the ground truth taken at each 4×4 block's centre.
//!
//! ```sh
//! cargo run --release --example updates -- weights/dmio-tiny.safetensors
//! ```
//!
//! Prints, in quarter-size pixels:
//! - EPE and bad-2 of the initial disparity `D0` (Eq. 3) and after each of the `N = 8` updates,
//!   with the mean change each update makes;
//! - how `D0`'s errors split between those within 2 px, those an update can see (within the
//!   finest level of the geometry lookup: radius 4 cells at 1/4 resolution, 16 px; the coarser
//!   level reaches 32) and those beyond it, and the EPE and bad-2 of the winner-take-all
//!   disparity of the all-pairs correlation `C_A` (Eq. 4) that the lookup samples: how well its
//!   matching descriptors match on their own (also by cosine similarity; against the
//!   normalised cross-correlation of the images' 4×4 blocks, which learns nothing; and at the end
//!   on 4 procedural validation scenes);
//! - the first update's answer when its disparity input is `D0` shifted by −8 … +8 px: an update
//!   that reads its geometry lookup moves its output against the shift (the bridge rule's
//!   `D0 + v` stays put only if `v` ignores the state);
//! - the state of the update block at `D0`: the share of live (positive) units after the
//!   disparity head's first ReLU, the share of saturated (`|h| > 0.99`) hidden units before and
//!   after the update, and the mean size of the context network's gate biases `cz, cr, cq`
//!   (spec §12; a bias of 20 holds a sigmoid gate at 0 or 1 whatever the GRU's input).

#[path = "common/aloe_crop.rs"]
mod aloe_crop;
#[path = "common/matching.rs"]
mod matching;
#[path = "common/model.rs"]
mod model;

use aloe_crop::aloe_crop;
use dmio::autograd::{Tape, Var};
use dmio::data::{Photos, SceneGenerator, SceneParams};
use dmio::dmio::bridge::inference_time;
use dmio::dmio::model::{Dmio, Encoded, Stage};
use dmio::eval::downscale::downscale_ground_truth;
use dmio::tensor::Tensor;
use dmio::train::validation::procedural_set;
use matching::{block_descriptors, unit_columns};
use model::model_from_args;
use std::error::Error;

/// Updates at inference.
const ITERS: usize = 8;
/// Procedural validation scenes for the matching measure.
const SCENES: usize = 4;
/// Shifts of the first update's disparity input, in 1/4-resolution units (4 px each).
const SHIFTS: [f32; 7] = [-2.0, -1.0, -0.5, 0.0, 0.5, 1.0, 2.0];

fn main() -> Result<(), Box<dyn Error>> {
    dmio::cli::memory::keep_freed_memory();
    let net = model_from_args("updates")?;
    let crop = aloe_crop()?;
    let (left, right) = (crop.left, crop.right);
    let (gt, valid) = downscale_ground_truth(&crop.disparity, &crop.valid, 4);
    let truth = Truth { gt, valid };

    let mut previous: Option<Tensor<f32>> = None;
    net.infer_aligned_observed(&left, &right, ITERS, &mut |stage| {
        let (label, disp) = match stage {
            Stage::Encoded(enc) => {
                let names = ["C_A", "cosine", "4×4 NCC"];
                for (name, wta) in names.into_iter().zip(winners(&net, enc, &left, &right)) {
                    let (epe, bad2) = truth.score(&wta);
                    println!("{name} winner-take-all: EPE {epe:.3} px, bad-2 {bad2:5.2} %");
                }
                ("D0".to_string(), enc.volumes.d0.value().clone())
            }
            Stage::Iteration { k, disp, .. } => (format!("update {}", k + 1), disp.clone()),
        };
        let change = previous
            .as_ref()
            .map_or(0.0, |p| mean_abs_diff(p, &disp) * 4.0);
        let (epe, bad2) = truth.score(&disp);
        println!("{label:9}: EPE {epe:.3} px, bad-2 {bad2:5.2} %, mean change {change:.3} px");
        if previous.is_none() {
            let [near, seen, beyond] = truth.reach(&disp);
            println!(
                "  D0 errors: {near:.1} % within 2 px, {seen:.1} % 2-16 px, {beyond:.1} % beyond"
            );
        }
        previous = Some(disp);
    });
    probe_first_update(&net, &left, &right, &truth);
    procedural_matching(&net)
}

/// Bad-2 of the winner-take-all matches and of `D0` on `SCENES` procedural validation scenes
/// (default layout, 128×256, pooled by scene): how the descriptors match on the kind of data the
/// models are trained on.
fn procedural_matching(net: &Dmio<f32>) -> Result<(), Box<dyn Error>> {
    let generator = SceneGenerator::new(SceneParams::default(), Photos::bundled()?)?;
    let mut sums = [0.0; 4];
    for pair in &procedural_set(&generator, SCENES).pairs {
        let (gt, valid) = downscale_ground_truth(&pair.disparity, &pair.valid, 4);
        let truth = Truth { gt, valid };
        net.infer_aligned_observed(&pair.left, &pair.right, 1, &mut |stage| {
            if let Stage::Encoded(enc) = stage {
                let [raw, cosine, ncc] = winners(net, enc, &pair.left, &pair.right);
                let found = [&raw, &cosine, &ncc, enc.volumes.d0.value()];
                for (sum, disp) in sums.iter_mut().zip(found) {
                    *sum += truth.score(disp).1 / SCENES as f64;
                }
            }
        });
    }
    let [raw, cosine, ncc, d0] = sums;
    println!(
        "{SCENES} procedural scenes, bad-2: C_A winner-take-all {raw:.2} %, cosine {cosine:.2} %, \
         4×4 NCC {ncc:.2} %, D0 {d0:.2} %"
    );
    Ok(())
}

/// The winner-take-all disparities of the encoded pair's matching descriptors, by their all-pairs
/// correlation `C_A` and by cosine similarity, and, as a reference that learns nothing, of the
/// images' 4×4 blocks by normalised cross-correlation.
fn winners(
    net: &Dmio<f32>,
    enc: &Encoded<f32>,
    left_image: &Tensor<f32>,
    right_image: &Tensor<f32>,
) -> [Tensor<f32>; 3] {
    let levels = net.config.disparity_levels();
    let [left, right] = &enc.descriptors;
    let unit = |f: &Tensor<f32>| Var::constant(unit_columns(f));
    let blocks = |image: &Tensor<f32>| Var::constant(block_descriptors(image));
    [
        correlation_winners(left, right, levels),
        correlation_winners(&unit(left.value()), &unit(right.value()), levels),
        correlation_winners(&blocks(left_image), &blocks(right_image), levels),
    ]
}

/// The ground truth at 1/4 resolution (in 1/4 units) and its validity.
struct Truth {
    gt: Tensor<f32>,
    valid: Tensor<f32>,
}

impl Truth {
    /// EPE and bad-2 (%) of a 1/4-resolution disparity, in quarter-size pixels.
    fn score(&self, disp: &Tensor<f32>) -> (f64, f64) {
        let (mut sum, mut bad, mut count) = (0.0, 0usize, 0usize);
        let it = disp
            .data()
            .iter()
            .zip(self.gt.data())
            .zip(self.valid.data());
        for ((&d, &g), &v) in it {
            if v > 0.5 && g.is_finite() {
                let e = 4.0 * (d as f64 - g as f64).abs();
                sum += e;
                bad += usize::from(e > 2.0);
                count += 1;
            }
        }
        (sum / count as f64, 100.0 * bad as f64 / count as f64)
    }

    /// Shares (%) of the valid pixels whose error is at most 2 px, 2–16 px (the lookup's reach:
    /// its finest level, radius 4 at 1/4 resolution) and more than 16 px, in quarter-size pixels.
    fn reach(&self, disp: &Tensor<f32>) -> [f64; 3] {
        let mut counts = [0usize; 3];
        let it = disp
            .data()
            .iter()
            .zip(self.gt.data())
            .zip(self.valid.data());
        for ((&d, &g), &v) in it {
            if v > 0.5 && g.is_finite() {
                let e = 4.0 * (d - g).abs();
                counts[usize::from(e > 2.0) + usize::from(e > 16.0)] += 1;
            }
        }
        let total = counts.iter().sum::<usize>() as f64;
        counts.map(|c| 100.0 * c as f64 / total)
    }
}

/// Per pixel of `left, right [1, C, h, w]`, the disparity `x − x'` (1/4 units) of the
/// right-image column `x'` in `x − levels < x' ≤ x` whose all-pairs correlation is largest:
/// `[1, 1, h, w]`.
fn correlation_winners(left: &Var<f32>, right: &Var<f32>, levels: usize) -> Tensor<f32> {
    let corr = left.all_pairs_correlation(right);
    let &[_, h, w, _] = corr.shape() else {
        unreachable!("C_A is [B, h, w, w]")
    };
    let rows = corr.value().data();
    Tensor::from_fn(&[1, 1, h, w], |i| {
        let (row, x) = (&rows[i * w..(i + 1) * w], i % w);
        let best = (x.saturating_sub(levels - 1)..=x)
            .max_by(|&a, &b| row[a].total_cmp(&row[b]))
            .expect("a column");
        (x - best) as f32
    })
}

/// The first update from shifted states, and the update block's saturation at `D0`.
fn probe_first_update(net: &Dmio<f32>, left: &Tensor<f32>, right: &Tensor<f32>, truth: &Truth) {
    let tape = Tape::inference();
    let enc = net.encode(&tape, left, right, false);
    let d0 = enc.volumes.d0.value().clone();
    let block = &net.update_block;
    let t_e = block.time_embedding(&tape, &[inference_time(0, ITERS)]);
    for shift in SHIFTS {
        let state = d0.map(|d| d + shift);
        let lookup = enc.geometry.lookup(&state);
        let mut hidden = enc.context.hidden.clone();
        let gates = &enc.context.gates;
        let out = block.forward(&tape, &mut hidden, gates, &lookup, &state, t_e.as_ref());
        let v = out.delta.value();
        let answer = v.zip_same(&d0, "updates", |a, b| a + b);
        let (epe, bad2) = truth.score(&answer);
        let mean_v = v.data().iter().map(|&x| x as f64).sum::<f64>() / v.len() as f64 * 4.0;
        println!(
            "input D0{:+5.1} px: mean v {mean_v:+.3} px, D0 + v: EPE {epe:.3} px, bad-2 {bad2:5.2} %",
            4.0 * shift
        );
        if shift == 0.0 {
            let head = block.disp_head.0.forward(&tape, &hidden[0]).value().clone();
            println!(
                "  disparity head: {:.1} % of its units live",
                100.0 * share(&head, |x| x > 0.0)
            );
            for (level, (before, after)) in enc.context.hidden.iter().zip(&hidden).enumerate() {
                let saturated = |h: &Var<f32>| 100.0 * share(h.value(), |x| x.abs() > 0.99);
                println!(
                    "  hidden 1/{}: {:.1} % saturated before the update, {:.1} % after",
                    4 << level,
                    saturated(before),
                    saturated(after)
                );
            }
            for (level, biases) in gates.iter().enumerate() {
                let sizes: Vec<String> = biases
                    .iter()
                    .map(|b| format!("{:.1}", mean_abs(b.value())))
                    .collect();
                println!(
                    "  gate biases cz, cr, cq at 1/{}: mean |.| {}",
                    4 << level,
                    sizes.join(", ")
                );
            }
        }
    }
}

fn share(x: &Tensor<f32>, keep: impl Fn(f32) -> bool) -> f64 {
    x.data().iter().filter(|&&v| keep(v)).count() as f64 / x.len() as f64
}

fn mean_abs(x: &Tensor<f32>) -> f64 {
    x.data().iter().map(|&v| v.abs() as f64).sum::<f64>() / x.len() as f64
}

fn mean_abs_diff(a: &Tensor<f32>, b: &Tensor<f32>) -> f64 {
    let sum: f64 = a
        .data()
        .iter()
        .zip(b.data())
        .map(|(x, y)| (x - y).abs() as f64)
        .sum();
    sum / a.len() as f64
}

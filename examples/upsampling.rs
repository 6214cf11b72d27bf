//! How much of a model's error is its upsampler's (issue 8). The network predicts at 1/4
//! resolution and upsamples the last prediction by a convex combination of each cell's 3×3
//! neighbourhood, with weights from the update block's mask feature and the left `stem_2x`
//! (spec §14.1). Measured against the full-resolution ground truth at `N = 8`, bad-2 (%) of:
//!
//! - the answer (the learned upsampling);
//! - the same 1/4-resolution prediction upsampled by repeating each cell 4×4 (no mask at all);
//! - an oracle upsampler: the ground truth clamped into the range of the 3×3 neighbourhood's
//!   predictions inside the image (×4), the best any convex combination of them can do;
//!
//! for all pixels and for those whose neighbourhood spans more than 4 px (edges, thin parts),
//! on the Aloe pair at quarter size (cropped to 256×320) and on 16 procedural validation scenes
//! of the near layout at 128×256 (the bundled model's last training stage).
//!
//! ```sh
//! cargo run --release --example upsampling -- weights/dmio-tiny.safetensors
//! ```

#[path = "common/aloe_crop.rs"]
mod aloe_crop;
#[path = "common/model.rs"]
mod model;

use aloe_crop::aloe_crop;
use dmio::data::{Batch, Photos, SceneGenerator, SceneParams};
use dmio::dmio::model::{Dmio, Stage};
use dmio::tensor::Tensor;
use dmio::train::validation::procedural_set;
use model::model_from_args;
use std::error::Error;

/// Updates at inference.
const ITERS: usize = 8;
/// Procedural validation scenes.
const SCENES: usize = 16;
/// A neighbourhood whose predictions span more than this (px) counts as an edge.
const EDGE_SPAN: f32 = 4.0;

fn main() -> Result<(), Box<dyn Error>> {
    dmio::cli::memory::keep_freed_memory();
    let net = model_from_args("upsampling")?;
    println!("set        | pixels | answer | cells repeated | oracle | edges: share, answer, repeated, oracle");
    report("aloe/4", &measure(&net, &[aloe_crop()?]));
    let near = SceneParams {
        background_depth: 1.0,
        shape_radius: (0.06, 0.7),
        ..SceneParams::default()
    };
    let generator = SceneGenerator::new(near, Photos::bundled()?)?;
    report(
        "procedural",
        &measure(&net, &procedural_set(&generator, SCENES).pairs),
    );
    Ok(())
}

/// Bad-2 counts over the valid pixels, all and at edges.
#[derive(Default)]
struct Counts {
    pixels: usize,
    edges: usize,
    /// Bad-2 pixels of the answer, the repeated cells and the oracle: `[all, at edges]` each.
    bad: [[usize; 2]; 3],
}

/// The counts of `net` at `N = ITERS` over `pairs` (sides multiples of 32).
fn measure(net: &Dmio<f32>, pairs: &[Batch]) -> Counts {
    let mut counts = Counts::default();
    for pair in pairs {
        let mut quarter = None;
        let answer = net.infer_aligned_observed(&pair.left, &pair.right, ITERS, &mut |stage| {
            if let Stage::Iteration { k, disp, .. } = stage {
                if k + 1 == ITERS {
                    quarter = Some(disp.clone());
                }
            }
        });
        let quarter = quarter.expect("ITERS > 0 iterations");
        count_pair(&mut counts, &answer, &quarter, pair);
    }
    counts
}

/// Adds one pair: `answer [1, 1, H, W]`, `quarter [1, 1, H/4, W/4]` (1/4 units).
fn count_pair(counts: &mut Counts, answer: &Tensor<f32>, quarter: &Tensor<f32>, pair: &Batch) {
    let &[_, _, h, w] = answer.shape() else {
        unreachable!("the answer is [1, 1, H, W]")
    };
    let (qh, qw) = (h / 4, w / 4);
    let q = quarter.data();
    let cell = |y: usize, x: usize| 4.0 * q[y * qw + x];
    for y in 0..h {
        for x in 0..w {
            let i = y * w + x;
            let g = pair.disparity.data()[i];
            if pair.valid.data()[i] <= 0.5 || !g.is_finite() {
                continue;
            }
            let (cy, cx) = (y / 4, x / 4);
            let (mut lo, mut hi) = (f32::INFINITY, f32::NEG_INFINITY);
            for ny in cy.saturating_sub(1)..(cy + 2).min(qh) {
                for nx in cx.saturating_sub(1)..(cx + 2).min(qw) {
                    lo = lo.min(cell(ny, nx));
                    hi = hi.max(cell(ny, nx));
                }
            }
            let edge = usize::from(hi - lo > EDGE_SPAN);
            counts.pixels += 1;
            counts.edges += edge;
            let candidates = [answer.data()[i], cell(cy, cx), g.clamp(lo, hi)];
            for (bad, p) in counts.bad.iter_mut().zip(candidates) {
                let wrong = usize::from((p - g).abs() > 2.0);
                bad[0] += wrong;
                bad[1] += wrong * edge;
            }
        }
    }
}

/// Prints one row of the table.
fn report(name: &str, c: &Counts) {
    let pct = |n: usize, of: usize| 100.0 * n as f64 / of.max(1) as f64;
    let [answer, repeated, oracle] = c.bad;
    println!(
        "{name:10} | {:6} | {:5.1} % | {:13.1} % | {:5.1} % | {:.1} %, {:.1} %, {:.1} %, {:.1} %",
        c.pixels,
        pct(answer[0], c.pixels),
        pct(repeated[0], c.pixels),
        pct(oracle[0], c.pixels),
        pct(c.edges, c.pixels),
        pct(answer[1], c.edges),
        pct(repeated[1], c.edges),
        pct(oracle[1], c.edges),
    );
}

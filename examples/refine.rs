//! Can the update block learn to refine? (issue 8: the bundled model's update iterations
//! contribute nothing.) The encoder of a model is kept fixed and the update block is trained
//! alone, on procedural scenes, to remove an error from its starting disparity, then measured on
//! held-out scenes. Each switch removes one source of information, to find which the block uses:
//!
//! ```sh
//! cargo run --release --example refine -- weights/dmio-tiny.safetensors --fresh-block \
//!     --size 32 64 --max-disp 20 --batch 2 --iters 2 --steps 200 --lr 5e-4 --hide-state
//! ```
//!
//! - `--start noise` (default): `δ_0 = Dgt4 + e`, `e ~ U(±amplitude)` (1/4 units) per pixel, fresh
//!   every step; `smooth`: `e` interpolated from a grid of 4-pixel cells; `d0`: the encoder's own
//!   `D0` (Eq. 3).
//! - `--hide-state`: the block's disparity input is zero, so it can neither smooth `e` away nor use
//!   a prior on the disparity range: the geometry lookup is its only clue.
//! - `--no-lookup`: the lookup is zero (the control).
//! - `--ncc-correlation`: the lookup's all-pairs correlation built from the images' 4×4 blocks
//!   (their normalised cross-correlation, which learns nothing) instead of the model's matching
//!   descriptors, the geometry taps unchanged: would the block read a correlation that matches?
//!   `--oracle-correlation`: one built from the ground truth instead, which peaks (a hat of width
//!   one column) exactly at the true match: the best a correlation could offer.
//! - `--rule bridge`: the bridge update (spec §15.3 teacher-forced in training, §15.4 at
//!   inference) instead of IGEV's residual rule (§15.1, no time embedding); `bridge-self-fed`:
//!   each training iteration fed the previous prediction, as the bundled model was trained.
//! - `--freeze-context-bn`: a fresh context network's BatchNorms at their initial statistics, as
//!   `dmio train` runs them (IGEV's `freeze_bn`); without it they use batch statistics.
//! - `--context fixed|trained|fresh|fresh-but-attention`: the encoder's context (detached), the
//!   file's context network trained with the block, one drawn anew and trained, or one drawn anew
//!   but with the file's context attention.
//! - `--ssim`: add the SSIM term (spec §17.4, weight 0.5) on the last prediction, at 1/4.
//! - `--stream`: a new batch every step instead of a pool of 8; `--probe`: only print where the
//!   lookup at `Dgt4 + s` peaks.
//!
//! Prints, on the held-out scenes, the EPE (1/4 units) and the share of errors above 0.5 of `δ_0`
//! and of every iteration, the context gate bias `|c_z|` and the share of saturated (`|h| > 0.99`)
//! initial hidden units per level, and the disparity head's live share.

#[path = "common/matching.rs"]
mod matching;

use clap::{Parser, ValueEnum};
use dmio::autograd::{Tape, Var};
use dmio::data::{Photos, SceneGenerator, SceneParams};
use dmio::dmio::bridge::{
    bridge_state, inference_time, sequence_weights, training_times, BridgeForm, Schedule,
};
use dmio::dmio::context::{Context, ContextNetwork};
use dmio::dmio::geometry::GeometryVolume;
use dmio::dmio::model::{ground_truth_quarter, normalise, Dmio, Encoded};
use dmio::dmio::update::UpdateBlock;
use dmio::layers::loss::ssim_loss_masked;
use dmio::layers::optim::{clip_grad_norm, AdamW, AdamWConfig};
use dmio::layers::{Entry, Module};
use dmio::tensor::random::{rng, SeededRng};
use dmio::tensor::Tensor;
use matching::block_descriptors;
use rand::Rng;
use std::error::Error;

#[derive(Parser)]
struct Settings {
    /// The model whose encoder is used (and whose update block, without `--fresh-block`).
    model: String,
    /// Train an update block drawn anew (seed 7) instead of the file's.
    #[arg(long)]
    fresh_block: bool,
    #[arg(long, value_enum, default_value = "fixed")]
    context: ContextMode,
    /// With `--context fresh…`: its BatchNorms in evaluation mode at their initial statistics (as
    /// `dmio train` runs them, IGEV's `freeze_bn`) instead of batch statistics.
    #[arg(long)]
    freeze_context_bn: bool,
    #[arg(long, value_enum, default_value = "residual")]
    rule: RuleName,
    #[arg(long, value_enum, default_value = "noise")]
    start: Start,
    #[arg(long, default_value_t = 2.0)]
    amplitude: f32,
    #[arg(long)]
    hide_state: bool,
    #[arg(long)]
    no_lookup: bool,
    #[arg(long)]
    ncc_correlation: bool,
    #[arg(long, conflicts_with = "ncc_correlation")]
    oracle_correlation: bool,
    #[arg(long, num_args = 2, default_values_t = [64, 128])]
    size: Vec<usize>,
    #[arg(long, default_value_t = 80.0)]
    max_disp: f64,
    #[arg(long, default_value_t = 4)]
    batch: usize,
    #[arg(long, default_value_t = 4)]
    iters: usize,
    #[arg(long, default_value_t = 300)]
    steps: usize,
    #[arg(long, default_value_t = 2e-4)]
    lr: f64,
    /// Held-out batches.
    #[arg(long, default_value_t = 2)]
    held_out: u64,
    #[arg(long)]
    stream: bool,
    /// Add the SSIM term of spec §17.4 (weight 0.5) on the last prediction, here at 1/4 with data
    /// range `max_disp / 4` of the model.
    #[arg(long)]
    ssim: bool,
    #[arg(long)]
    probe: bool,
}

#[derive(Clone, Copy, PartialEq, ValueEnum)]
enum ContextMode {
    Fixed,
    Trained,
    Fresh,
    /// Drawn anew but with the file's context attention (what `--reinit cnet context_zqr_convs`
    /// starts a stage with).
    FreshButAttention,
}

#[derive(Clone, Copy, PartialEq, ValueEnum)]
enum RuleName {
    Residual,
    /// Teacher-forced bridge states in training (spec §15.3).
    Bridge,
    /// The bridge fed its own previous prediction in training, as the bundled model was trained.
    BridgeSelfFed,
}

#[derive(Clone, Copy, PartialEq, ValueEnum)]
enum Start {
    Noise,
    Smooth,
    D0,
}

/// Training pool size in batches (without `--stream`).
const POOL: u64 = 8;

/// A batch through the fixed encoder: its outputs, the normalised left image (for a context
/// network in training) and the ground truth at 1/4 (in 1/4 units).
struct Fixed {
    enc: Encoded<f32>,
    left: Var<f32>,
    gt4: Tensor<f32>,
}

/// How the iterations run: IGEV's residual rule, or the bridge with given training times per
/// iteration (teacher-forced or self-fed states) or at inference.
enum Rule {
    Residual,
    BridgeTrain {
        times: Vec<Vec<f64>>,
        teacher_forced: bool,
    },
    BridgeInfer,
}

/// What the block is trained and run with.
struct Harness<'a> {
    s: &'a Settings,
    /// The model's maximum disparity (full-size pixels).
    max_disp: usize,
    block: &'a UpdateBlock<f32>,
    context: Option<&'a ContextNetwork<f32>>,
}

fn main() -> Result<(), Box<dyn Error>> {
    dmio::cli::memory::keep_freed_memory();
    let s = Settings::parse();
    let net = Dmio::<f32>::load(&s.model, None)?;
    net.set_training(false);
    let redrawn = Dmio::<f32>::new(net.config.clone(), 7);
    if s.freeze_context_bn {
        redrawn.freeze_batch_norms_2d();
    }
    let block = match s.fresh_block {
        true => &redrawn.update_block,
        false => &net.update_block,
    };
    let context = match s.context {
        ContextMode::Fixed => None,
        ContextMode::Trained => Some(&net.context),
        ContextMode::Fresh => Some(&redrawn.context),
        ContextMode::FreshButAttention => {
            let file = net.context.context_att.state_dict();
            redrawn.context.context_att.visit(&mut |e| {
                if let Entry::Param(p) = e {
                    p.set_value(file[p.name()].clone())
                }
            });
            Some(&redrawn.context)
        }
    };
    let scenes = SceneParams {
        height: s.size[0],
        width: s.size[1],
        disparity: (1.0, s.max_disp),
        ..SceneParams::default()
    };
    let generator = SceneGenerator::new(scenes, Photos::bundled()?)?;
    let encode = |seed: u64, index: u64| {
        let batch = generator.batch(seed, index * s.batch as u64, s.batch);
        let mut enc = net.encode(&Tape::inference(), &batch.left, &batch.right, false);
        if s.ncc_correlation {
            let blocks = |images: &Tensor<f32>| Var::constant(block_descriptors(images));
            let (left, right) = (blocks(&batch.left), blocks(&batch.right));
            enc.geometry = GeometryVolume::new(&enc.volumes.geometry, &left, &right);
        }
        let d0 = enc.volumes.d0.value().clone();
        let gt4 = ground_truth_quarter(&batch.disparity, &batch.valid, &d0, net.config.max_disp);
        if s.oracle_correlation {
            let (left, right) = oracle_descriptors(&gt4);
            enc.geometry = GeometryVolume::new(&enc.volumes.geometry, &left, &right);
        }
        let left = Var::constant(normalise(&batch.left));
        Fixed { enc, left, gt4 }
    };
    let held_out: Vec<Fixed> = (0..s.held_out).map(|i| encode(2, i)).collect();
    lookup_sizes(&held_out[0]);
    if s.probe {
        for shift in [-2.0, -1.0, -0.5, 0.0, 0.5, 1.0, 2.0] {
            lookup_peaks(&held_out[0], shift);
        }
        return Ok(());
    }
    let pool: Vec<Fixed> = match s.stream {
        true => Vec::new(),
        false => (0..POOL).map(|i| encode(1, i)).collect(),
    };
    let h = Harness {
        s: &s,
        max_disp: net.config.max_disp,
        block,
        context,
    };
    let mut trained = block.parameters();
    trained.extend(context.map_or(Vec::new(), |c| c.parameters()));
    let mut optimizer = AdamW::new(trained, AdamWConfig::default());
    let mut noise = rng(11);
    h.report(&held_out, 0);
    for step in 0..s.steps {
        let streamed;
        let b = match s.stream {
            true => {
                streamed = encode(1, 1000 + step as u64);
                &streamed
            }
            false => &pool[step % pool.len()],
        };
        let loss = h.loss(b, &mut noise);
        loss.backward();
        clip_grad_norm(optimizer.params(), 1.0);
        optimizer.step(s.lr);
        optimizer.params().iter().for_each(|p| p.zero_grad());
        if (step + 1) % 25 == 0 {
            eprint!("loss {:.4}  ", loss.value().item());
            h.report(&held_out, step + 1);
        }
    }
    Ok(())
}

/// Descriptors whose all-pairs correlation is, per left pixel `x`, a hat of width one column at
/// the true match `x − Dgt4` (`gt4 [B, 1, h, w]`, 1/4 units): the left descriptor holds the
/// linear-interpolation weights of that column, the right one is the one-hot of its own column.
fn oracle_descriptors(gt4: &Tensor<f32>) -> (Var<f32>, Var<f32>) {
    let &[b, _, h, w] = gt4.shape() else {
        unreachable!("Dgt4 is [B, 1, h, w]")
    };
    let gt = gt4.data();
    let left = Tensor::from_fn(&[b, w, h, w], |i| {
        let (n, column, cell) = (i / (w * h * w), (i / (h * w)) % w, i % (h * w));
        let target = (cell % w) as f32 - gt[n * h * w + cell];
        (1.0 - (column as f32 - target).abs()).max(0.0)
    });
    let right = Tensor::from_fn(&[b, w, h, w], |i| {
        let (column, cell) = ((i / (h * w)) % w, i % (h * w));
        f32::from(u8::from(cell % w == column))
    });
    (Var::constant(left), Var::constant(right))
}

impl Harness<'_> {
    /// The sequence loss (IGEV's weights, L1 at 1/4) of one training step on `b`.
    fn loss(&self, b: &Fixed, noise: &mut SeededRng) -> Var<f32> {
        let n = self.s.iters;
        let start = self.starting_point(b, noise);
        let rule = match self.s.rule {
            RuleName::Residual => Rule::Residual,
            bridge => Rule::BridgeTrain {
                times: (0..n)
                    .map(|k| training_times(k, n, self.s.batch, noise))
                    .collect(),
                teacher_forced: bridge == RuleName::Bridge,
            },
        };
        let tape = Tape::new();
        let truth = Var::constant(b.gt4.clone());
        let predictions = self.unroll(&tape, b, &start, &rule);
        let sequence = predictions
            .iter()
            .zip(sequence_weights(n))
            .map(|(p, w)| p.sub(&truth).abs().mean_all().mul_scalar(w as f32))
            .reduce(|a, b| a.add(&b))
            .expect("iterations");
        if !self.s.ssim {
            return sequence;
        }
        let last = predictions.last().expect("iterations");
        let everywhere = Tensor::ones(b.gt4.shape());
        let range = self.max_disp as f64 / 4.0;
        let ssim = ssim_loss_masked(last, &b.gt4, &everywhere, range);
        sequence.add(&ssim.mul_scalar(0.5))
    }

    /// `δ_0` of batch `b` (see `--start`).
    fn starting_point(&self, b: &Fixed, r: &mut SeededRng) -> Tensor<f32> {
        let (gt4, a) = (&b.gt4, self.s.amplitude);
        let e = match self.s.start {
            Start::D0 => return b.enc.volumes.d0.value().clone(),
            Start::Smooth => smooth_field(gt4.shape(), a, r),
            Start::Noise => {
                let e: Vec<f32> = (0..gt4.len()).map(|_| r.gen_range(-a..a)).collect();
                Tensor::from_fn(gt4.shape(), |i| e[i])
            }
        };
        gt4.zip_same(&e, "start", |g, e| g + e)
    }

    /// The context of batch `b`: the encoder's, detached, or that of the network in training.
    fn context(&self, tape: &Tape<f32>, b: &Fixed) -> Context<f32> {
        let detach = |v: &Var<f32>| Var::constant(v.value().clone());
        match self.context {
            Some(net) => net.forward(tape, &b.left),
            None => Context {
                hidden: b.enc.context.hidden.clone().map(|h| detach(&h)),
                context: b.enc.context.context.clone().map(|h| detach(&h)),
                gates: b.enc.context.gates.clone().map(|g| g.map(|x| detach(&x))),
            },
        }
    }

    /// The iterations from `start`: the predictions `δ_1 … δ_N` (1/4, with gradient).
    fn unroll(
        &self,
        tape: &Tape<f32>,
        b: &Fixed,
        start: &Tensor<f32>,
        rule: &Rule,
    ) -> Vec<Var<f32>> {
        let context = self.context(tape, b);
        let (mut hidden, gates) = (context.hidden.clone(), &context.gates);
        let (n, batch) = (self.s.iters, start.shape()[0]);
        let mut state = start.clone();
        let mut out = Vec::new();
        for k in 0..n {
            let times = match rule {
                Rule::Residual => None,
                Rule::BridgeTrain { times, .. } => Some(times[k].clone()),
                Rule::BridgeInfer => Some(vec![inference_time(k, n); batch]),
            };
            if let (
                Rule::BridgeTrain {
                    teacher_forced: true,
                    ..
                },
                Some(t),
            ) = (rule, &times)
            {
                state = bridge_state(&b.gt4, start, t, Schedule::default(), BridgeForm::Linear);
            }
            let t_e = times.and_then(|t| self.block.time_embedding(tape, &t));
            let lookup = match self.s.no_lookup {
                true => Var::constant(Tensor::zeros(&[
                    batch,
                    162,
                    state.shape()[2],
                    state.shape()[3],
                ])),
                false => Var::constant(b.enc.geometry.lookup(&state).value().clone()),
            };
            let shown = match self.s.hide_state {
                true => Tensor::zeros(state.shape()),
                false => state.clone(),
            };
            let o = self
                .block
                .forward(tape, &mut hidden, gates, &lookup, &shown, t_e.as_ref());
            let base = match rule {
                Rule::Residual => &state,
                _ => start,
            };
            let d = o.delta.add(&Var::constant(base.clone()));
            state = d.value().clone();
            out.push(d);
        }
        out
    }

    /// EPE and bad share of the start and every iteration on `held_out`, with the state of the
    /// block and the context.
    fn report(&self, held_out: &[Fixed], step: usize) {
        let rule = match self.s.rule {
            RuleName::Residual => Rule::Residual,
            _ => Rule::BridgeInfer,
        };
        let mut r = rng(99);
        let mut sums = vec![(0.0, 0.0); self.s.iters + 1];
        let tape = Tape::inference();
        for b in held_out {
            let start = self.starting_point(b, &mut r);
            add(&mut sums[0], errors(&start, &b.gt4));
            for (k, d) in self.unroll(&tape, b, &start, &rule).iter().enumerate() {
                add(&mut sums[k + 1], errors(d.value(), &b.gt4));
            }
        }
        let n = held_out.len() as f64;
        let shown: Vec<String> = sums
            .iter()
            .map(|s| format!("{:.3} ({:.1} %)", s.0 / n, s.1 / n))
            .collect();
        let context = self.context(&tape, &held_out[0]);
        let sizes: Vec<String> = context
            .gates
            .iter()
            .map(|g| format!("{:.1}", mean_abs(g[0].value())))
            .collect();
        let head = self.block.disp_head.0.forward(&tape, &context.hidden[0]);
        let live = head.value().data().iter().filter(|&&x| x > 0.0).count();
        let saturated: Vec<String> = context
            .hidden
            .iter()
            .map(|h| {
                let n = h.value().data().iter().filter(|x| x.abs() > 0.99).count();
                format!("{:.0}", 100.0 * n as f64 / h.value().len() as f64)
            })
            .collect();
        println!(
            "step {step:4}: EPE start, iterations: {}  |cz| {}  saturated h0 {} %  head live {:.0} %",
            shown.join(" "),
            sizes.join("/"),
            saturated.join("/"),
            100.0 * live as f64 / head.value().len() as f64
        );
    }
}

/// A random field `[B, 1, h, w]`: values `U(±a)` on a grid of 4-pixel cells, interpolated
/// bilinearly in between.
fn smooth_field(shape: &[usize], a: f32, r: &mut SeededRng) -> Tensor<f32> {
    const CELL: usize = 4;
    let (n, h, w) = (shape[0], shape[2], shape[3]);
    let (gh, gw) = (h / CELL + 2, w / CELL + 2);
    let grid: Vec<f32> = (0..n * gh * gw).map(|_| r.gen_range(-a..a)).collect();
    Tensor::from_fn(shape, |i| {
        let (b, y, x) = (i / (h * w), (i / w) % h, i % w);
        let (fy, fx) = (y as f32 / CELL as f32, x as f32 / CELL as f32);
        let (y0, x0) = (fy as usize, fx as usize);
        let (ty, tx) = (fy - y0 as f32, fx - x0 as f32);
        let at = |yy: usize, xx: usize| grid[(b * gh + yy) * gw + xx];
        let top = at(y0, x0) * (1.0 - tx) + at(y0, x0 + 1) * tx;
        let bottom = at(y0 + 1, x0) * (1.0 - tx) + at(y0 + 1, x0 + 1) * tx;
        top * (1.0 - ty) + bottom * ty
    })
}

/// EPE (1/4 units) and the share (%) of errors above 0.5 (2 px at full size).
fn errors(d: &Tensor<f32>, gt: &Tensor<f32>) -> (f64, f64) {
    let e: Vec<f64> = d
        .data()
        .iter()
        .zip(gt.data())
        .map(|(&a, &b)| (a as f64 - b as f64).abs())
        .collect();
    let n = e.len() as f64;
    let bad = e.iter().filter(|&&x| x > 0.5).count() as f64;
    (e.iter().sum::<f64>() / n, 100.0 * bad / n)
}

fn add(total: &mut (f64, f64), x: (f64, f64)) {
    total.0 += x.0;
    total.1 += x.1;
}

fn mean_abs(x: &Tensor<f32>) -> f64 {
    x.data().iter().map(|&v| v.abs() as f64).sum::<f64>() / x.len() as f64
}

/// Mean `|.|` of the lookup's geometry and correlation channels per level at `D0`.
fn lookup_sizes(b: &Fixed) {
    let lookup = b.enc.geometry.lookup(b.enc.volumes.d0.value());
    let parts = [(0, 72), (72, 81), (81, 153), (153, 162)];
    let sizes: Vec<String> = parts
        .iter()
        .map(|&(lo, hi)| {
            format!(
                "{:.2}",
                mean_abs(&lookup.narrow(1, lo, hi - lo).value().clone())
            )
        })
        .collect();
    println!(
        "lookup mean |.|: geometry, correlation at level 0; geometry, correlation at level 1: {}",
        sizes.join(" ")
    );
}

/// Where the lookup at `Dgt4 + shift` peaks: the mean tap (0..8, centre 4) of the largest
/// level-0 geometry tap (summed over the 8 groups) and of the largest level-0 correlation tap.
/// A lookup read at the right place peaks at `4 − shift` along the disparity axis and at
/// `4 + shift` along the right image's columns.
fn lookup_peaks(b: &Fixed, shift: f32) {
    let state = b.gt4.map(|g| g + shift);
    let lookup = b.enc.geometry.lookup(&state);
    let v = lookup.value();
    let [n, c, h, w]: [usize; 4] = v.shape().try_into().expect("[B, C, h, w]");
    let at = |i: usize, ch: usize, p: usize| v.data()[(i * c + ch) * h * w + p];
    let argmax = |vals: &[f32]| {
        let best = vals
            .iter()
            .enumerate()
            .fold((0, f32::MIN), |b, (k, &x)| if x > b.1 { (k, x) } else { b });
        best.0 as f64
    };
    let (mut geometry, mut correlation) = (0.0, 0.0);
    for i in 0..n {
        for p in 0..h * w {
            let g: Vec<f32> = (0..9)
                .map(|k| (0..8).map(|group| at(i, 9 * group + k, p)).sum())
                .collect();
            let a: Vec<f32> = (0..9).map(|k| at(i, 72 + k, p)).collect();
            geometry += argmax(&g);
            correlation += argmax(&a);
        }
    }
    let count = (n * h * w) as f64;
    println!(
        "state Dgt4 {shift:+.1}: mean peak tap along the disparity axis {:.2}, along the columns {:.2}",
        geometry / count,
        correlation / count
    );
}

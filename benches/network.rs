//! Whole-network benchmarks (issue 5, item 7), one case per process so that the peak resident
//! set is the case's own:
//!
//! - `infer`: the `dmio` preset (full size) on one 256×512 pair, N = 8 iterations, no tape;
//! - `train`: one training step of the `tiny` preset (forward, backward, clipping, AdamW) on a
//!   batch of two 128×256 crops with the preset's 8 iterations;
//! - `train4`: the same step on a batch of four (issue 7's throughput case).
//!
//! `cargo bench --bench network -- infer` (or `train`, `train4`) prints `<case> <seconds> <peak RSS MiB>`
//! and a per-stage breakdown of the timed run; `benches/torch_network.py` runs both cases here
//! and in the PyTorch mirror and prints the ratios.

use dmio::autograd::{zero_grad, Tape, Var};
use dmio::dmio::config::Config;
use dmio::dmio::geometry::GeometryVolume;
use dmio::dmio::loss::total_loss;
use dmio::dmio::model::{normalise, Dmio};
use dmio::layers::optim::{clip_grad_norm, AdamW, AdamWConfig};
use dmio::layers::Module;
use dmio::tensor::random::{rng, uniform};
use dmio::tensor::Tensor;
use std::time::Instant;

/// Peak resident set size of this process in MiB (`VmHWM`).
fn peak_rss_mib() -> f64 {
    let status = std::fs::read_to_string("/proc/self/status").unwrap_or_default();
    let kib = status
        .lines()
        .find_map(|l| l.strip_prefix("VmHWM:"))
        .and_then(|v| v.trim().trim_end_matches("kB").trim().parse::<f64>().ok())
        .unwrap_or(0.0);
    kib / 1024.0
}

/// Wall time of each named stage, in order.
#[derive(Default)]
struct Stages(Vec<(&'static str, f64)>);

impl Stages {
    fn time<R>(&mut self, name: &'static str, f: impl FnOnce() -> R) -> R {
        let start = Instant::now();
        let out = f();
        self.0.push((name, start.elapsed().as_secs_f64()));
        out
    }

    fn print(&self) {
        let total: f64 = self.0.iter().map(|(_, s)| s).sum();
        for (name, s) in &self.0 {
            println!("  {name:<28} {s:>8.3} s  {:>5.1} %", 100.0 * s / total);
        }
    }
}

fn pair(b: usize, h: usize, w: usize) -> (Tensor<f32>, Tensor<f32>) {
    let mut r = rng(1);
    (
        uniform(&[b, 3, h, w], 0.0, 255.0, &mut r),
        uniform(&[b, 3, h, w], 0.0, 255.0, &mut r),
    )
}

/// Inference of the full `dmio` preset, stage by stage (the same computation as
/// `Dmio::infer_aligned`, split so that each stage can be timed).
fn infer() {
    let net = Dmio::<f32>::new(Config::dmio(), 0);
    net.set_training(false);
    let (left, right) = pair(1, 256, 512);
    let iters = 8;
    let mut st = Stages::default();
    let start = Instant::now();
    let tape = Tape::inference();
    let (l, r) = (
        Var::constant(normalise(&left)),
        Var::constant(normalise(&right)),
    );
    let (mut fl, mut fr) = st.time("feature network (2 views)", || {
        (
            net.feature.forward(&tape, &l),
            net.feature.forward(&tape, &r),
        )
    });
    let (s2, s4l, s4r) = st.time("stems (2 views)", || {
        let s2 = net.stem_2.forward(&tape, &l);
        let s4l = net.stem_4.forward(&tape, &s2);
        let s4r = net.stem_4.forward(&tape, &net.stem_2.forward(&tape, &r));
        (s2, s4l, s4r)
    });
    fl[0] = Var::concat(&[&fl[0], &s4l], 1);
    fr[0] = Var::concat(&[&fr[0], &s4r], 1);
    let (dl, dr) = st.time("descriptors", || {
        (
            net.descriptor.forward(&tape, &fl[0]),
            net.descriptor.forward(&tape, &fr[0]),
        )
    });
    let volumes = st.time("gwc volume + hourglass + D0", || {
        net.aggregation.forward(&tape, &dl, &dr, &fl)
    });
    let ctx = st.time("context network", || net.context.forward(&tape, &l));
    let geo = st.time("geometry volume (CGEV)", || {
        GeometryVolume::new(&volumes.geometry, &dl, &dr)
    });
    let d0 = volumes.d0.value().clone();
    let mut hidden = ctx.hidden.clone();
    let mut state = d0.clone();
    let mut last = None;
    for k in 0..iters {
        let lookup = st.time("lookup (all iterations)", || geo.lookup(&state));
        let out = st.time("update block (all iterations)", || {
            let t_e = net
                .update_block
                .time_embedding(&tape, &[k as f64 / iters as f64]);
            net.update_block.forward(
                &tape,
                &mut hidden,
                &ctx.gates,
                &lookup,
                &state,
                t_e.as_ref(),
            )
        });
        state = out.delta.value().zip_same(&d0, "bench", |a, b| a + b);
        last = Some(out.mask_feature);
    }
    let mask = last.expect("iterations");
    let up = st.time("upsampling", || {
        net.upsample(&tape, &Var::constant(state.clone()), &mask, &s2)
    });
    assert_eq!(up.shape(), [1, 1, 256, 512]);
    let total = start.elapsed().as_secs_f64();
    merge_repeated(&mut st);
    println!("infer {total:.3} {:.1}", peak_rss_mib());
    st.print();
}

/// Adds up the stages recorded more than once (the per-iteration ones), keeping first order.
fn merge_repeated(st: &mut Stages) {
    let mut merged: Vec<(&'static str, f64)> = Vec::new();
    for &(name, s) in &st.0 {
        match merged.iter_mut().find(|(n, _)| *n == name) {
            Some(entry) => entry.1 += s,
            None => merged.push((name, s)),
        }
    }
    st.0 = merged;
}

/// One training step of the `tiny` preset on `batch` × 128×256, printed as case `name`.
fn train(name: &str, batch: usize) {
    let config = Config::tiny();
    let net = Dmio::<f32>::new(config.clone(), 0);
    net.set_training(true);
    net.freeze_batch_norms_2d();
    let (left, right) = pair(batch, 128, 256);
    let gt = Tensor::full(&[batch, 1, 128, 256], 20.0);
    let valid = Tensor::ones(&[batch, 1, 128, 256]);
    let mut opt = AdamW::new(net.parameters(), AdamWConfig::default());
    let iters = config.train_iters;
    let times: Vec<Vec<f64>> = (0..iters)
        .map(|k| vec![(k as f64 + 0.5) / iters as f64; batch])
        .collect();
    let mut st = Stages::default();
    let start = Instant::now();
    let tape = Tape::new();
    let loss = st.time("forward + loss", || {
        let out = net.train_forward(&tape, &left, &right, &gt, &valid, iters, &times);
        total_loss(&out.d0_full, &out.disp_full, &gt, &valid, config.max_disp).total
    });
    st.time("backward", || loss.backward());
    st.time("clip + AdamW", || {
        clip_grad_norm(opt.params(), 1.0);
        opt.step(2e-4);
        zero_grad(opt.params());
    });
    let total = start.elapsed().as_secs_f64();
    println!("{name} {total:.3} {:.1}", peak_rss_mib());
    st.print();
}

fn main() {
    let case = std::env::args()
        .skip(1)
        .find(|a| ["infer", "train", "train4"].contains(&a.as_str()));
    match case.as_deref() {
        Some("infer") => infer(),
        Some("train") => train("train", 2),
        Some("train4") => train("train4", 4),
        _ => {
            eprintln!("usage: cargo bench --bench network -- infer|train|train4");
        }
    }
}

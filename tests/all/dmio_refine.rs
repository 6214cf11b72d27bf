//! Can the update block learn to read its geometry lookup? (issue 8: the bundled model's updates
//! contribute nothing, and this separates "the update path cannot carry the information" from
//! "joint training does not find it".)
//!
//! The bundled model's encoder is kept fixed and a freshly drawn update block (seed 7) is trained
//! alone, with IGEV's residual rule (spec §15.1, no time embedding), to remove a known error from
//! its start: `δ_0 = Dgt4 + e`, `e ~ U(−2, 2)` (1/4 units) independently per pixel, fresh every
//! step. The block is **not shown the state** (its disparity input is zero), so it cannot smooth
//! `e` away or use a prior on the disparity range: the geometry lookup at `δ_0` is its only clue to
//! `e`. The independent reference is the arithmetic of the noise: a block that learns nothing
//! about `e` can do no better than `Δ = 0`, i.e. the start's error, `E|e| = 1` (the control of
//! `examples/refine.rs` with the lookup zeroed as well stayed there).

use dmio::autograd::{Tape, Var};
use dmio::data::{Photos, SceneGenerator, SceneParams};
use dmio::dmio::bridge::sequence_weights;
use dmio::dmio::bundled::bundled;
use dmio::dmio::model::{ground_truth_quarter, Dmio, Encoded};
use dmio::dmio::update::UpdateBlock;
use dmio::layers::optim::{clip_grad_norm, AdamW, AdamWConfig};
use dmio::layers::Module;
use dmio::tensor::random::{rng, SeededRng};
use dmio::tensor::Tensor;
use rand::Rng;

const STEPS: usize = 100;
const ITERS: usize = 2;
const BATCH: usize = 2;
const AMPLITUDE: f32 = 2.0;
const LR: f64 = 5e-4;

/// One batch through the fixed encoder, and its ground truth at 1/4 (in 1/4 units).
struct Fixed {
    enc: Encoded<f32>,
    gt4: Tensor<f32>,
}

/// `Dgt4 + e`, `e ~ U(−AMPLITUDE, AMPLITUDE)` per pixel.
fn perturbed(gt4: &Tensor<f32>, r: &mut SeededRng) -> Tensor<f32> {
    let e: Vec<f32> = (0..gt4.len())
        .map(|_| r.gen_range(-AMPLITUDE..AMPLITUDE))
        .collect();
    let g = gt4.data();
    Tensor::from_fn(gt4.shape(), |i| g[i] + e[i])
}

/// `ITERS` residual updates from `start` with the state hidden from the block; `δ_1 … δ_N`.
fn unroll(
    tape: &Tape<f32>,
    block: &UpdateBlock<f32>,
    b: &Fixed,
    start: &Tensor<f32>,
) -> Vec<Var<f32>> {
    let detach = |v: &Var<f32>| Var::constant(v.value().clone());
    let context = &b.enc.context;
    let mut hidden = context.hidden.clone().map(|h| detach(&h));
    let gates = context.gates.clone().map(|g| g.map(|x| detach(&x)));
    let unseen = Tensor::zeros(start.shape());
    let mut state = start.clone();
    let mut out = Vec::new();
    for _ in 0..ITERS {
        let lookup = detach(&b.enc.geometry.lookup(&state));
        let o = block.forward(tape, &mut hidden, &gates, &lookup, &unseen, None);
        let d = o.delta.add(&Var::constant(state.clone()));
        state = d.value().clone();
        out.push(d);
    }
    out
}

fn mean_abs_error(d: &Tensor<f32>, gt: &Tensor<f32>) -> f64 {
    let sum: f64 = d
        .data()
        .iter()
        .zip(gt.data())
        .map(|(&a, &b)| (a as f64 - b as f64).abs())
        .sum();
    sum / d.len() as f64
}

/// Mean error of the start and of the last update on `batches` (a fixed noise draw).
fn held_out_errors(block: &UpdateBlock<f32>, batches: &[Fixed]) -> (f64, f64) {
    let mut r = rng(99);
    let (mut start_error, mut end_error) = (0.0, 0.0);
    for b in batches {
        let start = perturbed(&b.gt4, &mut r);
        let last = unroll(&Tape::inference(), block, b, &start)
            .pop()
            .expect("iterations");
        start_error += mean_abs_error(&start, &b.gt4);
        end_error += mean_abs_error(last.value(), &b.gt4);
    }
    let n = batches.len() as f64;
    (start_error / n, end_error / n)
}

#[test]
fn a_fresh_update_block_learns_to_correct_an_error_it_can_only_see_in_its_lookup() {
    let net = bundled().unwrap();
    net.set_training(false);
    let block = Dmio::<f32>::new(net.config.clone(), 7).update_block;
    let scenes = SceneParams {
        height: 32,
        width: 64,
        disparity: (1.0, 20.0),
        ..SceneParams::default()
    };
    let generator = SceneGenerator::new(scenes, Photos::bundled().unwrap()).unwrap();
    let encode = |seed: u64, start: u64| {
        let batch = generator.batch(seed, start, BATCH);
        let enc = net.encode(&Tape::inference(), &batch.left, &batch.right, false);
        let d0 = enc.volumes.d0.value().clone();
        let gt4 = ground_truth_quarter(&batch.disparity, &batch.valid, &d0, net.config.max_disp);
        Fixed { enc, gt4 }
    };
    let training: Vec<Fixed> = (0..8).map(|i| encode(1, i * BATCH as u64)).collect();
    let held_out: Vec<Fixed> = (0..2).map(|i| encode(2, i * BATCH as u64)).collect();
    let (start_error, untrained) = held_out_errors(&block, &held_out);
    assert!(
        (0.9..1.1).contains(&start_error),
        "E|e| = 1, measured {start_error}"
    );
    assert!(
        untrained > 0.9 * start_error,
        "an untrained block already corrects: {untrained}"
    );

    let mut optimizer = AdamW::new(block.parameters(), AdamWConfig::default());
    let mut noise = rng(11);
    for step in 0..STEPS {
        let b = &training[step % training.len()];
        let start = perturbed(&b.gt4, &mut noise);
        let predictions = unroll(&Tape::new(), &block, b, &start);
        let truth = Var::constant(b.gt4.clone());
        let loss = predictions
            .iter()
            .zip(sequence_weights(ITERS))
            .map(|(p, w)| p.sub(&truth).abs().mean_all().mul_scalar(w as f32))
            .reduce(|a, b| a.add(&b))
            .expect("iterations");
        loss.backward();
        clip_grad_norm(optimizer.params(), 1.0);
        optimizer.step(LR);
        optimizer.params().iter().for_each(|p| p.zero_grad());
    }
    let (_, trained) = held_out_errors(&block, &held_out);
    // Measured 0.46 of the start's error after 100 steps (0.39 after 200); 0.7 leaves room for
    // other platforms' rounding while staying far from the 1.0 of a block that ignores the lookup.
    assert!(
        trained < 0.7 * start_error,
        "after {STEPS} steps the updates leave {trained:.3} of a {start_error:.3} error"
    );
}

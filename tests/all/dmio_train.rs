//! Whole-model behaviour (issue 5, item 6; spec §21 (iv)): the tiny model learns a fixed batch,
//! training is bit-reproducible across runs and thread counts, its gradients agree with finite
//! differences in f64, and DMIO with its additions at their zero initialisation reproduces
//! IGEV's first iteration.

use crate::common;

use common::with_threads;
use dmio::autograd::{zero_grad, Param, Tape};
use dmio::dmio::config::Config;
use dmio::dmio::loss::total_loss;
use dmio::dmio::model::Dmio;
use dmio::layers::optim::{clip_grad_norm, AdamW, AdamWConfig};
use dmio::layers::Module;
use dmio::tensor::random::{rng, uniform};
use dmio::tensor::{Float, Tensor};

/// A random-dot stereo pair `[1, 3, h, w]` in [0, 255] with a constant disparity `d` (the left
/// view at x is the right view at x − d; the first d columns are fresh noise), and its ground
/// truth and validity.
fn random_dot_pair<T: Float>(h: usize, w: usize, d: usize, seed: u64) -> [Tensor<T>; 4] {
    let mut r = rng(seed);
    let right = uniform::<T>(&[1, 3, h, w], 0.0, 255.0, &mut r);
    let spare = uniform::<T>(&[1, 3, h, w], 0.0, 255.0, &mut r);
    let left = Tensor::from_fn(&[1, 3, h, w], |i| match i % w >= d {
        true => right.data()[i - d],
        false => spare.data()[i],
    });
    let gt = Tensor::full(&[1, 1, h, w], T::from_f64_lossy(d as f64));
    [left, right, gt, Tensor::ones(&[1, 1, h, w])]
}

/// The tiny model in training mode (2-D BatchNorms frozen, spec §18.4).
fn tiny<T: Float>(seed: u64) -> Dmio<T> {
    let net = Dmio::new(Config::tiny(), seed);
    net.set_training(true);
    net.freeze_batch_norms_2d();
    net
}

/// One AdamW step (IGEV's clipping to global norm 1) on the batch; returns the loss.
fn train_step(net: &Dmio<f32>, opt: &mut AdamW<f32>, batch: &[Tensor<f32>; 4], lr: f64) -> f64 {
    let [left, right, gt, valid] = batch;
    let iters = 2;
    let times: Vec<Vec<f64>> = (0..iters)
        .map(|k| vec![(k as f64 + 0.5) / iters as f64])
        .collect();
    let tape = Tape::new();
    let out = net.train_forward(&tape, left, right, gt, valid, iters, &times);
    let max_disp = net.config.max_disp;
    let loss = total_loss(&out.d0_full, &out.disp_full, gt, valid, max_disp);
    loss.total.backward();
    clip_grad_norm(opt.params(), 1.0);
    opt.step(lr);
    zero_grad(opt.params());
    loss.total.value().item() as f64
}

fn bits(net: &Dmio<f32>) -> Vec<(String, Vec<u32>)> {
    let state = net.state_dict();
    state
        .into_iter()
        .map(|(k, v)| (k, v.data().iter().map(|x| x.to_bits()).collect()))
        .collect()
}

/// A few dozen AdamW steps on one random-dot pair drive the loss down at least 5×.
#[test]
fn the_tiny_model_overfits_one_batch() {
    let batch = random_dot_pair::<f32>(32, 64, 8, 1);
    let net = tiny::<f32>(7);
    let mut opt = AdamW::new(net.parameters(), AdamWConfig::default());
    let losses: Vec<f64> = (0..40)
        .map(|_| train_step(&net, &mut opt, &batch, 2e-3))
        .collect();
    let curve: Vec<String> = losses.iter().map(|l| format!("{l:.3}")).collect();
    eprintln!("overfit loss curve: {}", curve.join(" "));
    let (first, last) = (losses[0], losses[losses.len() - 1]);
    assert!(last * 5.0 <= first, "loss {first} → {last} did not fall 5x");
}

/// Training gives the same weights bit for bit on a second run and with 1 instead of 2 threads.
#[test]
fn training_is_bit_reproducible_across_runs_and_threads() {
    let batch = random_dot_pair::<f32>(32, 64, 8, 2);
    let run = || {
        let net = tiny::<f32>(3);
        let mut opt = AdamW::new(net.parameters(), AdamWConfig::default());
        for _ in 0..6 {
            train_step(&net, &mut opt, &batch, 1e-3);
        }
        bits(&net)
    };
    let two = with_threads(2, run);
    assert!(two == with_threads(2, run), "a second run differs");
    assert!(two == with_threads(1, run), "1 and 2 threads differ");
}

/// Finite-difference step of the whole-model check. The op checks use 1e-6, but a whole network
/// has so many ReLU6 / LeakyReLU units that a step of 1e-6 on an early weight crosses some of
/// their kinks (measured: at `feature.conv_stem.weight[431]` the differences are −0.7037,
/// −0.7202, −0.7599, −0.76909 for h = 1e-4 … 1e-7, converging to the tape's −0.76909); at 1e-7
/// the rounding error is about `ε·|L|/h ≈ 2e-8`, well below the tolerance.
const STEP: f64 = 1e-7;

/// `∂L/∂θ` by central differences in f64 for a few elements of one parameter per module,
/// against the tape. `loss_of` evaluates the loss (recording nothing) at the current weights.
fn check_elements(
    net: &Dmio<f64>,
    names: &[&str],
    loss_of: &dyn Fn(&Tape<f64>) -> dmio::autograd::Var<f64>,
) {
    let params: Vec<Param<f64>> = net.parameters();
    zero_grad(&params);
    loss_of(&Tape::new()).backward();
    for name in names {
        let p = params
            .iter()
            .find(|p| p.name() == *name)
            .unwrap_or_else(|| panic!("no parameter {name}"));
        let analytic = p.grad().unwrap_or_else(|| panic!("{name} has no gradient"));
        let value = Tensor::clone(&p.value());
        for j in [0, value.len() / 2, value.len() - 1] {
            let probe = |delta: f64| {
                let mut v = value.clone();
                v.data_mut()[j] += delta;
                p.set_value(v);
                loss_of(&Tape::inference()).value().item()
            };
            let numeric = (probe(STEP) - probe(-STEP)) / (2.0 * STEP);
            p.set_value(value.clone());
            let a = analytic.data()[j];
            // Relative to the derivative, floored at 1e-2 so that near-zero derivatives are judged
            // against the ~2e-8 rounding of the differences rather than against themselves.
            let err = (a - numeric).abs() / numeric.abs().max(1e-2);
            assert!(
                err < 1e-4,
                "{name}[{j}]: tape {a:e}, differences {numeric:e}"
            );
        }
    }
}

/// Spec §21 item 6 of issue 5: the whole model against finite differences in f64. Detached
/// quantities (`D̄0`, bridge states, lookup coordinates, the SSIM substitution) are data to the
/// tape but not to finite differences, so each check uses a loss in which the sampled
/// parameters cannot move them: the init loss for the modules before `D0`, and the one-iteration
/// total loss (all pixels valid) for the modules after it.
#[test]
fn whole_model_gradients_match_finite_differences() {
    let [left, right, gt, valid] = random_dot_pair::<f64>(32, 64, 8, 4);
    let net = tiny::<f64>(5);
    let before_d0 = [
        "feature.conv_stem.weight",
        "feature.block2.0.1.conv_dw.weight",
        "feature.deconv16_8.conv1.conv.weight",
        "stem_4.1.weight",
        "desc.weight",
        "cost_agg.agg_0.1.conv.weight",
        "cost_agg.feature_att_16.feat_att.1.bias",
        "classifier.weight",
        "spx_4.0.conv.weight",
        "spx.0.bias",
    ];
    check_elements(&net, &before_d0, &|tape| {
        let out = net.train_forward(tape, &left, &right, &gt, &valid, 1, &[vec![0.3]]);
        total_loss(&out.d0_full, &out.disp_full, &gt, &valid, 96).init
    });
    let after_d0 = [
        "cnet.layer2.0.conv1.weight",
        "cnet.outputs08.1.1.bias",
        "context_att.0.attn.qkv.weight",
        "context_zqr_convs.0.weight",
        "update_block.encoder.convd1.weight",
        "update_block.gru04.convq.weight",
        "update_block.gru16.convz.bias",
        "update_block.agent_att.kv.weight",
        "update_block.time_encoder.mlp.0.weight",
        "update_block.disp_head.conv2.weight",
        "spx_2_gru.conv2.bn.weight",
        "spx_gru.0.weight",
    ];
    check_elements(&net, &after_d0, &|tape| {
        let out = net.train_forward(tape, &left, &right, &gt, &valid, 1, &[vec![0.3]]);
        total_loss(&out.d0_full, &out.disp_full, &gt, &valid, 96).total
    });
}

/// Freezing modules (`Param::set_requires_grad(false)`, what `dmio train --freeze` does) leaves
/// them out of the tape, and the trained modules' gradients are bit for bit those of a tape that
/// records everything: the refinement alone (the frozen network is not recorded at all), and the
/// update block with the refinement (the gradients pass through frozen ops).
#[test]
fn frozen_modules_are_not_recorded_and_change_no_trained_gradient() {
    use dmio::dmio::loss::refinement_loss;
    let [left, right, gt, valid] = random_dot_pair::<f32>(32, 64, 8, 7);
    let mut config = Config::tiny();
    config.refinement = 8;
    config.refinement_passes = 2;
    let net = tiny_with(config, 13);
    net.set_training(true);
    net.freeze_batch_norms_2d();
    let params = net.parameters();
    // Draw the refinement's zero head afresh, so that every refinement weight has a gradient.
    let head = params.iter().find(|p| p.name() == "refinement.head.weight");
    let head = head.unwrap();
    let shape = head.value().shape().to_vec();
    head.set_value(uniform(&shape, -0.1, 0.1, &mut rng(14)));
    // The gradients of `params` after one backward, and the tape's length.
    let gradients = || {
        let tape = Tape::new();
        let times = [vec![0.3], vec![0.7]];
        let out = net.train_forward(&tape, &left, &right, &gt, &valid, 2, &times);
        let refined = out.refined.as_ref().unwrap();
        let loss = total_loss(&out.d0_full, &out.disp_full, &gt, &valid, 96).total;
        let loss = loss.add(&refinement_loss(refined, &gt, &valid, 96));
        let recorded = tape.len();
        loss.backward();
        let grads: Vec<Option<Vec<u32>>> = params
            .iter()
            .map(|p| {
                p.grad()
                    .map(|g| g.data().iter().map(|v| v.to_bits()).collect())
            })
            .collect();
        zero_grad(&params);
        (grads, recorded)
    };
    let (everything, all_recorded) = gradients();
    for trained in [&["refinement."][..], &["refinement.", "update_block."]] {
        let is_trained = |p: &Param<f32>| trained.iter().any(|m| p.name().starts_with(m));
        params
            .iter()
            .for_each(|p| p.set_requires_grad(is_trained(p)));
        let (grads, recorded) = gradients();
        assert!(
            recorded < all_recorded,
            "{trained:?}: {recorded} of {all_recorded}"
        );
        for ((p, got), want) in params.iter().zip(&grads).zip(&everything) {
            match is_trained(p) {
                true => assert!(got.is_some() && got == want, "{} differs", p.name()),
                false => assert!(got.is_none(), "{} has a gradient", p.name()),
            }
        }
    }
}

/// Spec §21 (iv): DMIO with channel attention and SMISH off and its additions at their zero
/// initialisation, holding IGEV's weights, gives exactly IGEV's first-iteration prediction (its
/// bridge state at t = 0 is `D0`, `t_e = 0`, the agent attention is the identity, and `D0 + v`
/// is `δ0 + Δ`).
#[test]
fn dmio_with_zero_additions_reproduces_igev_first_iteration() {
    let mut config = Config::tiny();
    config.channel_attention = false;
    config.smish = false;
    let mut igev_config = Config::igev();
    igev_config.widths = config.widths.clone();
    igev_config.max_disp = config.max_disp;
    let igev = tiny_with(igev_config, 11);
    let dmio = tiny_with(config, 12);
    let weights = igev.state_dict();
    dmio.visit(&mut |e| {
        if let dmio::layers::Entry::Param(p) = e {
            if let Some(v) = weights.get(p.name()) {
                p.set_value(v.clone());
            }
        }
    });
    for b in dmio.buffers() {
        if let Some(v) = weights.get(b.name()) {
            b.set_value(v.clone());
        }
    }
    let [left, right, gt, valid] = random_dot_pair::<f32>(32, 64, 8, 6);
    let first = |net: &Dmio<f32>, times: &[Vec<f64>]| {
        net.set_training(false);
        let tape = Tape::inference();
        let out = net.train_forward(&tape, &left, &right, &gt, &valid, 1, times);
        out.disp[0]
            .value()
            .data()
            .iter()
            .map(|v| v.to_bits())
            .collect::<Vec<u32>>()
    };
    assert!(first(&igev, &[]) == first(&dmio, &[vec![0.0]]));
}

fn tiny_with(config: Config, seed: u64) -> Dmio<f32> {
    Dmio::new(config, seed)
}

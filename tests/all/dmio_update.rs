//! The update operator (spec §12): names, shapes and parameter counts against spec §20.5–20.6,
//! and the shapes of one iteration.

use dmio::autograd::{Tape, Var};
use dmio::dmio::config::Config;
use dmio::dmio::update::UpdateBlock;
use dmio::layers::{Init, Module};
use dmio::tensor::random::{normal, rng};
use dmio::tensor::Tensor;

fn block(config: &Config) -> UpdateBlock<f32> {
    UpdateBlock::new(&Init::new(0).sub("update_block"), config, 162)
}

fn shapes(m: &dyn Module<f32>) -> Vec<(String, Vec<usize>)> {
    m.state_dict()
        .into_iter()
        .map(|(k, v)| (k, v.shape().to_vec()))
        .collect()
}

/// §20.1: IGEV's update block has 4,108,384 trainable parameters; §20.6 adds 131,712 (time
/// encoder), 16,512 (time projections) and 86,792 (agent attention) in DMIO.
#[test]
fn parameter_counts_match_the_spec() {
    assert_eq!(block(&Config::igev()).parameter_count(), 4_108_384);
    let dmio = block(&Config::dmio()).parameter_count();
    assert_eq!(dmio, 4_108_384 + 131_712 + 16_512 + 86_792);
}

#[test]
fn igev_names_and_shapes_match_spec_20_5() {
    let table: &[(&str, &[usize])] = &[
        ("update_block.encoder.convc1.weight", &[64, 162, 1, 1]),
        ("update_block.encoder.convd1.weight", &[64, 1, 7, 7]),
        ("update_block.encoder.conv.weight", &[127, 128, 3, 3]),
        ("update_block.encoder.conv.bias", &[127]),
        ("update_block.gru04.convz.weight", &[128, 384, 3, 3]),
        ("update_block.gru08.convq.weight", &[128, 384, 3, 3]),
        ("update_block.gru16.convr.weight", &[128, 256, 3, 3]),
        ("update_block.disp_head.conv1.weight", &[256, 128, 3, 3]),
        ("update_block.disp_head.conv2.weight", &[1, 256, 3, 3]),
        ("update_block.mask_feat_4.0.weight", &[32, 128, 3, 3]),
        ("update_block.mask_feat_4.0.bias", &[32]),
    ];
    let ours = shapes(&block(&Config::igev()));
    assert_eq!(ours.len(), 34, "IGEV's update block has 34 tensors");
    for (name, shape) in table {
        let found = ours.iter().find(|(n, _)| n == name);
        assert_eq!(found.map(|(_, s)| s.as_slice()), Some(*shape), "{name}");
    }
    let dmio = shapes(&block(&Config::dmio()));
    for (name, shape) in [
        ("update_block.encoder.time_proj_c.weight", vec![64, 128]),
        ("update_block.time_encoder.mlp.2.weight", vec![128, 512]),
        ("update_block.agent_att.an_bias", vec![4, 49, 7, 7]),
    ] {
        assert!(dmio.contains(&(name.to_string(), shape)), "{name}");
    }
}

/// One DMIO iteration at the tiny widths: the hidden states keep their shapes, the heads give
/// `[B, 1, h, w]` and `[B, mask, h, w]`, and everything upstream receives a gradient.
#[test]
fn one_iteration_has_the_right_shapes_and_gradients() {
    let config = Config::tiny();
    let ub = UpdateBlock::<f64>::new(&Init::new(1).sub("update_block"), &config, 162);
    let (b, h, w, hd) = (2, 8, 12, 64);
    let mut r = rng(2);
    let tape = Tape::new();
    let leaf = |s: &[usize], r: &mut _| tape.leaf(normal::<f64>(s, r));
    let mut hidden = [
        leaf(&[b, hd, h, w], &mut r),
        leaf(&[b, hd, h / 2, w / 2], &mut r),
        leaf(&[b, hd, h / 4, w / 4], &mut r),
    ];
    let h04 = hidden[0].clone();
    let level = |s: usize, r: &mut _| {
        [0, 1, 2].map(|_| Var::constant(normal::<f64>(&[b, hd, h / s, w / s], r)))
    };
    let gates = [level(1, &mut r), level(2, &mut r), level(4, &mut r)];
    let geo = leaf(&[b, 162, h, w], &mut r);
    let disp = Tensor::full(&[b, 1, h, w], 3.0);
    let t_e = ub.time_embedding(&tape, &[0.2, 0.7]);
    let out = ub.forward(&tape, &mut hidden, &gates, &geo, &disp, t_e.as_ref());
    assert_eq!(out.delta.shape(), [b, 1, h, w]);
    assert_eq!(out.mask_feature.shape(), [b, 16, h, w]);
    assert_eq!(hidden[2].shape(), [b, hd, h / 4, w / 4]);
    let grads = out
        .delta
        .sum_all()
        .add(&out.mask_feature.sum_all())
        .backward();
    assert!(grads.get(&geo).is_some() && grads.get(&h04).is_some());
}

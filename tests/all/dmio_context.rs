//! The context network (spec §10): parameter counts against spec §20.1/§20.6, names of §20.4
//! (including the `norm3` = `downsample.1` aliases), and the shapes of its outputs.

use dmio::autograd::Tape;
use dmio::dmio::config::Config;
use dmio::dmio::context::{ContextNetwork, MultiBasicEncoder};
use dmio::layers::{Init, Module};
use dmio::tensor::random::{rng, uniform};

#[test]
fn parameter_counts_match_the_spec() {
    let cnet = MultiBasicEncoder::<f32>::new(&Init::new(0).sub("cnet"), [64, 96, 128]);
    assert_eq!(cnet.parameter_count(), 4_321_184, "§20.1 context encoder");
    let igev = ContextNetwork::<f32>::new(&Init::new(0), &Config::igev());
    assert_eq!(
        igev.parameter_count(),
        4_321_184 + 1_328_256,
        "+ context_zqr_convs"
    );
    let dmio = ContextNetwork::<f32>::new(&Init::new(0), &Config::dmio());
    assert_eq!(
        dmio.parameter_count(),
        4_321_184 + 1_328_256 + 207_756,
        "+ context_att (§20.6)"
    );
}

#[test]
fn names_follow_spec_20_4() {
    let net = ContextNetwork::<f32>::new(&Init::new(0), &Config::igev());
    let state = net.state_dict();
    for (name, shape) in [
        ("cnet.conv1.weight", vec![64, 3, 7, 7]),
        ("cnet.norm1.running_var", vec![64]),
        ("cnet.layer2.0.downsample.0.weight", vec![96, 64, 1, 1]),
        ("cnet.layer2.0.downsample.1.running_mean", vec![96]),
        ("cnet.layer2.0.norm3.weight", vec![96]),
        ("cnet.layer5.1.norm2.bias", vec![128]),
        ("cnet.outputs04.0.0.conv1.weight", vec![128, 128, 3, 3]),
        ("cnet.outputs08.1.1.bias", vec![128]),
        ("cnet.outputs16.1.weight", vec![128, 128, 3, 3]),
        ("context_zqr_convs.2.weight", vec![384, 128, 3, 3]),
    ] {
        assert_eq!(
            state.get(name).map(|t| t.shape().to_vec()),
            Some(shape),
            "{name}"
        );
    }
    assert!(
        !state.contains_key("cnet.layer1.0.norm3.weight"),
        "no shortcut at stride 1"
    );
}

#[test]
fn outputs_have_the_level_shapes() {
    let config = Config::tiny();
    let net = ContextNetwork::<f32>::new(&Init::new(1), &config);
    let tape = Tape::inference();
    let image = tape.leaf(uniform(&[2, 3, 32, 64], -1.0, 1.0, &mut rng(1)));
    let ctx = net.forward(&tape, &image);
    for l in 0..3 {
        let (h, w) = (8 >> l, 16 >> l);
        assert_eq!(ctx.hidden[l].shape(), [2, 64, h, w], "hidden {l}");
        for g in &ctx.gates[l] {
            assert_eq!(g.shape(), [2, 64, h, w], "gates {l}");
        }
        assert!(
            ctx.hidden[l].value().data().iter().all(|v| v.abs() <= 1.0),
            "tanh range"
        );
    }
}

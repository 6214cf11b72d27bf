//! The IGEV / RAFT-Stereo blocks and the MobileNetV2 trunk (`check::layer_cases::blocks`): each
//! case against finite differences (inputs and parameters), against the torch module with the
//! same weights, and on 1 and 2 threads; plus the state_dict names of the full-width trunk
//! against torch's, the names and shapes the spec's checkpoint tables give, the twice-registered
//! norm of a residual block, and BatchNorm's running statistics in train and eval mode.

use crate::common;

use dmio::autograd::Tape;
use dmio::check::default_fixture_dir;
use dmio::check::fixtures::tolerances;
use dmio::check::layer_cases::blocks::trunk_case;
use dmio::check::layer_cases::randomize;
use dmio::check::layer_check::compare_layer_fixture;
use dmio::layers::blocks::{
    BasicConv, BasicConv2d, BasicConv3d, BlockInit, Conv2xIn, FeatureAtt, NormFn, ResidualBlock,
};
use dmio::layers::checkpoint::load_state_dict;
use dmio::layers::mobilenet::{MobileNetConfig, MobileNetV2};
use dmio::layers::{ConvSpec, Entry, Init, Module};
use dmio::tensor::random::{normal, rng, uniform};
use dmio::tensor::{Float, Tensor};
use std::collections::BTreeMap;

layer_case_tests!(dmio::check::layer_cases::blocks::cases;
    basic_conv2d_bn_train, basic_conv3d_bn_eval, basic_conv3d_deconv_train,
    basic_conv3d_deconv_no_bn, basic_conv_in, conv2x_deconv, conv2x_in_resize,
    residual_block_identity, residual_block_downsample, residual_block_no_norm,
    bottleneck_block_downsample, bottleneck_block_identity, feature_att,
    mobilenet_ds_block, mobilenet_ir_block_residual, mobilenet_ir_block_stride2,
    disparity_refinement,
);

/// The narrow trunk (`trunk_case`, outside the gradient-checked family: see its docs) against
/// torch in f32 and f64: output, input gradient and every parameter gradient. Tolerances as for
/// every layer case (`check::fixtures::tolerances`: f32 1e-5 / 1e-4, f64 1e-10).
#[test]
fn mobilenet_trunk_torch_fixture() {
    fn compare<T: Float>() {
        let r = compare_layer_fixture(&trunk_case::<T>(), &default_fixture_dir())
            .unwrap_or_else(|e| panic!("mobilenet_trunk ({}): {e}", T::NAME));
        let (fwd_tol, grad_tol) = tolerances::<T>();
        assert!(
            r.forward_error <= fwd_tol && r.grad_error <= grad_tol,
            "mobilenet_trunk ({}) vs torch {}: forward error {:.3e} (tol {fwd_tol:e}), gradient error {:.3e} (tol {grad_tol:e})",
            T::NAME,
            r.torch_version,
            r.forward_error,
            r.grad_error
        );
    }
    compare::<f32>();
    compare::<f64>();
}

/// The narrow trunk gives the same bits (output, input and parameter gradients) with 1 and 2
/// threads.
#[test]
fn mobilenet_trunk_deterministic() {
    let bits = || {
        let case = trunk_case::<f32>();
        let built = (case.build)(&Init::new(5));
        let mut r = rng(5);
        randomize(&*built.module, &mut r);
        let tape = Tape::new();
        let x = tape.leaf(case.inputs[0].domain.sample(&case.inputs[0].shape, &mut r));
        let out = (built.forward)(&tape, std::slice::from_ref(&x));
        let to_bits = |t: &Tensor<f32>| t.data().iter().map(|v| v.to_bits()).collect::<Vec<_>>();
        let mut all = vec![to_bits(out.value())];
        let grads = out.backward_with(normal(out.shape(), &mut r));
        all.push(to_bits(grads.get(&x).expect("input gradient")));
        all.extend(
            built
                .module
                .parameters()
                .iter()
                .map(|p| to_bits(&p.grad().expect("grad"))),
        );
        all
    };
    let one = common::with_threads(1, bits);
    let two = common::with_threads(2, bits);
    assert!(
        one == two,
        "mobilenet_trunk: results differ between 1 and 2 threads"
    );
}

/// The names of the parameters and buffers (aliases included) in visit order.
fn visited_names(m: &dyn Module<f64>) -> Vec<String> {
    let mut names = Vec::new();
    m.visit(&mut |e| names.extend(e.named_value().map(|(n, _)| n)));
    names
}

/// name → shape of a module's state_dict.
fn shapes(m: &dyn Module<f64>) -> BTreeMap<String, Vec<usize>> {
    m.state_dict()
        .into_iter()
        .map(|(n, t)| (n, t.shape().to_vec()))
        .collect()
}

/// The full-width trunk has exactly the state_dict of the torch mirror (names, order and
/// shapes, written by `tests/reference/layers_blocks.py` from its own full-size trunk), and its
/// parameter count is the spec's: feature network 2,116,544 (§20.1) minus the decoder of §20.2
/// (160·96·16 + 192·192·9 + 192·32·16 + 64·64·9 + 64·24·16 + 48·48·9 + 48·48·9 = 778,752).
#[test]
fn full_trunk_state_dict_equals_torch() {
    let path = default_fixture_dir().join("layers/mobilenet_trunk_names.json");
    let text = std::fs::read_to_string(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    let doc: serde_json::Value = serde_json::from_str(&text).expect("valid JSON");
    let torch_shapes: BTreeMap<String, Vec<usize>> =
        serde_json::from_value(doc["state_dict"].clone()).expect("state_dict: name → shape");
    let torch_order: Vec<String> =
        serde_json::from_value(doc["order"].clone()).expect("order: names");
    let torch_count = doc["parameter_count"].as_u64().expect("parameter_count") as usize;

    let trunk = MobileNetV2::<f64>::new(&Init::new(0), MobileNetConfig::full());
    let ours = shapes(&trunk);
    let missing: Vec<_> = torch_shapes
        .keys()
        .filter(|k| !ours.contains_key(*k))
        .collect();
    let extra: Vec<_> = ours
        .keys()
        .filter(|k| !torch_shapes.contains_key(*k))
        .collect();
    assert!(
        missing.is_empty() && extra.is_empty(),
        "missing {missing:?}, extra {extra:?}"
    );
    for (name, shape) in &torch_shapes {
        assert_eq!(&ours[name], shape, "{name}");
    }
    assert_eq!(visited_names(&trunk), torch_order, "state_dict order");
    assert_eq!(trunk.parameter_count(), torch_count);
    assert_eq!(trunk.parameter_count(), 2_116_544 - 778_752);
    assert_eq!(trunk.channels, [16, 24, 32, 96, 160]);
    // The examples spelled out in spec §5.1.
    for (name, shape) in [
        ("conv_stem.weight", &[32, 3, 3, 3][..]),
        ("block0.0.0.conv_dw.weight", &[32, 1, 3, 3]),
        ("block1.0.1.conv_pwl.weight", &[24, 144, 1, 1]),
        ("block3.1.0.conv_pw.weight", &[384, 64, 1, 1]),
        ("block4.0.2.bn3.running_var", &[160]),
    ] {
        assert_eq!(ours[name], shape, "{name}");
    }
}

/// The five trunk outputs have the widths and resolutions of spec §5.1.
#[test]
fn full_trunk_output_shapes() {
    let trunk = MobileNetV2::<f32>::new(&Init::new(3), MobileNetConfig::full());
    trunk.set_training(false);
    let tape = Tape::inference();
    let x = tape.leaf(uniform(&[1, 3, 64, 64], -1.0, 1.0, &mut rng(3)));
    let shapes: Vec<Vec<usize>> = trunk
        .forward(&tape, &x)
        .iter()
        .map(|o| o.shape().to_vec())
        .collect();
    let expected = [
        [1, 16, 32, 32],
        [1, 24, 16, 16],
        [1, 32, 8, 8],
        [1, 96, 4, 4],
        [1, 160, 2, 2],
    ];
    assert_eq!(shapes, expected.map(|s| s.to_vec()).to_vec());
}

/// timm's initialisation (spec §18.5): conv weights `N(0, 2/(k·k·Cout/groups))`, BatchNorm
/// weight 1 and bias 0. The sample standard deviation of a large weight is within 5 % of it.
#[test]
fn trunk_initialisation_is_timms() {
    let trunk = MobileNetV2::<f64>::new(&Init::new(11), MobileNetConfig::full());
    let state = trunk.state_dict();
    let std = |t: &Tensor<f64>| {
        let n = t.len() as f64;
        let mean = t.data().iter().sum::<f64>() / n;
        (t.data().iter().map(|v| (v - mean).powi(2)).sum::<f64>() / n).sqrt()
    };
    // [960,1,3,3] depthwise (groups 960): fan-out 9; [160,960,1,1]: fan-out 160.
    let dw = &state["block4.0.2.conv_dw.weight"];
    let pwl = &state["block4.0.2.conv_pwl.weight"];
    for (t, expected) in [
        (dw, (2.0_f64 / 9.0).sqrt()),
        (pwl, (2.0_f64 / 160.0).sqrt()),
    ] {
        assert!(
            (std(t) / expected - 1.0).abs() < 0.05,
            "std {} vs {expected}",
            std(t)
        );
    }
    assert!(state["block2.0.1.bn2.weight"]
        .data()
        .iter()
        .all(|&v| v == 1.0));
    assert!(state["block2.0.1.bn2.bias"]
        .data()
        .iter()
        .all(|&v| v == 0.0));
}

/// The blocks built with the spec's widths in the spec's scopes give the checkpoint names and
/// shapes of §20.2–§20.4.
#[test]
fn spec_checkpoint_names_and_shapes() {
    let root = Init::new(0);
    let decoder = Conv2xIn::<f64>::new(&root.sub("feature").sub("deconv32_16"), 160, 96, true);
    let att = FeatureAtt::<f64>::new(&root.sub("corr_feature_att"), 8, 96);
    let spec = ConvSpec::new(48, 32, 4).stride(2).padding(1).transposed();
    let up: BasicConv3d<f64> = BasicConv::new(&root.sub("cost_agg").sub("conv3_up"), spec);
    let layer = root.sub("cnet").sub("layer2").sub(0);
    let res = ResidualBlock::<f64>::new(&layer, 64, 96, 2, NormFn::Batch, BlockInit::KaimingFanOut);
    let mut all = shapes(&decoder);
    all.extend(shapes(&att));
    all.extend(shapes(&up));
    all.extend(shapes(&res));
    let bn = |p: &str, c: usize| {
        ["weight", "bias", "running_mean", "running_var"].map(|l| (format!("{p}.{l}"), vec![c]))
    };
    let mut expected: BTreeMap<String, Vec<usize>> = [
        ("feature.deconv32_16.conv1.conv.weight", vec![160, 96, 4, 4]),
        (
            "feature.deconv32_16.conv2.conv.weight",
            vec![192, 192, 3, 3],
        ),
        (
            "corr_feature_att.feat_att.0.conv.weight",
            vec![48, 96, 1, 1],
        ),
        ("corr_feature_att.feat_att.1.weight", vec![8, 48, 1, 1]),
        ("corr_feature_att.feat_att.1.bias", vec![8]),
        ("cost_agg.conv3_up.conv.weight", vec![48, 32, 4, 4, 4]),
        ("cnet.layer2.0.conv1.weight", vec![96, 64, 3, 3]),
        ("cnet.layer2.0.conv1.bias", vec![96]),
        ("cnet.layer2.0.conv2.weight", vec![96, 96, 3, 3]),
        ("cnet.layer2.0.conv2.bias", vec![96]),
        ("cnet.layer2.0.downsample.0.weight", vec![96, 64, 1, 1]),
        ("cnet.layer2.0.downsample.0.bias", vec![96]),
    ]
    .into_iter()
    .map(|(n, s)| (n.to_string(), s))
    .collect();
    expected.extend(bn("corr_feature_att.feat_att.0.bn", 48));
    expected.extend(bn("cost_agg.conv3_up.bn", 32));
    for norm in ["norm1", "norm2", "norm3", "downsample.1"] {
        expected.extend(bn(&format!("cnet.layer2.0.{norm}"), 96));
    }
    assert_eq!(all, expected);
    // Kaiming fan-out of the context encoder: conv1 std √(2/(96·9)) (§18.5), within 5 %.
    let w = &res.state_dict()["cnet.layer2.0.conv1.weight"];
    let rms = (w.data().iter().map(|v| v * v).sum::<f64>() / w.len() as f64).sqrt();
    assert!(
        (rms / (2.0_f64 / 864.0).sqrt() - 1.0).abs() < 0.05,
        "rms {rms}"
    );
}

/// `norm3` and `downsample.1` are one BatchNorm registered twice (spec §3.4): listed in torch's
/// state_dict order (`norm3.*` before `downsample.0.*`, then `downsample.1.*`), saved under both
/// names with equal values, learnt once (`parameters()` holds `norm3` only, as torch's
/// `named_parameters()`); loading takes either name.
#[test]
fn residual_block_shared_norm_under_two_names() {
    let build = |seed| {
        let m = ResidualBlock::<f64>::new(
            &Init::new(seed),
            3,
            4,
            2,
            NormFn::Batch,
            BlockInit::TorchDefault,
        );
        randomize(&m, &mut rng(seed));
        m
    };
    let block = build(1);
    let bn_names =
        |p: &str| ["weight", "bias", "running_mean", "running_var"].map(|l| format!("{p}.{l}"));
    let mut order: Vec<String> = ["conv1.weight", "conv1.bias", "conv2.weight", "conv2.bias"]
        .map(String::from)
        .to_vec();
    for p in ["norm1", "norm2", "norm3"] {
        order.extend(bn_names(p));
    }
    order.extend(["downsample.0.weight", "downsample.0.bias"].map(String::from));
    order.extend(bn_names("downsample.1"));
    assert_eq!(visited_names(&block), order);

    let state = block.state_dict();
    for (a, b) in bn_names("norm3").iter().zip(bn_names("downsample.1")) {
        assert_eq!(state[a].data(), state[&b].data(), "{a} vs {b}");
    }
    let params: Vec<String> = block
        .parameters()
        .iter()
        .map(|p| p.name().to_string())
        .collect();
    assert!(params.contains(&"norm3.weight".to_string()));
    assert!(
        !params.iter().any(|p| p.starts_with("downsample.1")),
        "{params:?}"
    );

    // Both names, only the primary or only the alias (spec §3.4: "load either one"): accepted,
    // and every value arrives.
    let alias_only: BTreeMap<_, _> = state
        .iter()
        .filter(|(k, _)| !k.starts_with("norm3."))
        .map(|(k, v)| (k.clone(), v.clone()))
        .collect();
    let without_alias: BTreeMap<_, _> = state
        .iter()
        .filter(|(k, _)| !k.starts_with("downsample.1."))
        .map(|(k, v)| (k.clone(), v.clone()))
        .collect();
    for source in [&state, &without_alias, &alias_only] {
        let other = build(2);
        assert_ne!(
            other.state_dict()["norm3.weight"].data(),
            state["norm3.weight"].data()
        );
        load_state_dict(&other, source).expect("loads");
        for (name, value) in &state {
            assert_eq!(other.state_dict()[name].data(), value.data(), "{name}");
        }
    }
    // Neither name: missing, reported under the primary name.
    let neither: BTreeMap<_, _> = alias_only
        .iter()
        .filter(|(k, _)| !k.starts_with("downsample.1."))
        .map(|(k, v)| (k.clone(), v.clone()))
        .collect();
    let err = load_state_dict(&build(2), &neither).expect_err("norm3 is required");
    assert!(
        err.to_string().contains("missing tensor \"norm3.weight\""),
        "{err}"
    );
}

/// BatchNorm inside BasicConv updates its running statistics in training mode (momentum 0.1,
/// unbiased batch variance, spec §1.2) and leaves them alone in evaluation mode.
#[test]
fn basic_conv_running_stats_train_and_eval() {
    let m: BasicConv2d<f64> = BasicConv::new(&Init::new(4), ConvSpec::new(2, 3, 3).padding(1));
    let x = uniform(&[2, 2, 4, 5], -2.0, 2.0, &mut rng(4));
    let tape = Tape::new();
    let conv_out = m.conv.forward(&tape, &tape.leaf(x.clone())).value().clone();
    let (b, c, h, w) = (2, 3, 4, 5);
    let n = (b * h * w) as f64;
    let mut mean = [0.0; 3];
    let mut var = [0.0; 3];
    for (ch, (mean, var)) in mean.iter_mut().zip(var.iter_mut()).enumerate() {
        let vals: Vec<f64> = (0..b)
            .flat_map(|i| (0..h * w).map(move |j| (i, j)))
            .map(|(i, j)| conv_out.data()[(i * c + ch) * h * w + j])
            .collect();
        *mean = vals.iter().sum::<f64>() / n;
        *var = vals.iter().map(|v| (v - *mean).powi(2)).sum::<f64>() / (n - 1.0);
    }

    let train_tape = Tape::new();
    m.forward(&train_tape, &train_tape.leaf(x.clone()));
    let rm = m.bn.running_mean.value().clone();
    let rv = m.bn.running_var.value().clone();
    for ch in 0..c {
        assert!(
            (rm.data()[ch] - 0.1 * mean[ch]).abs() < 1e-12,
            "running_mean[{ch}]"
        );
        assert!(
            (rv.data()[ch] - (0.9 + 0.1 * var[ch])).abs() < 1e-12,
            "running_var[{ch}]"
        );
    }

    m.set_training(false);
    let eval_tape = Tape::inference();
    let y = m.forward(&eval_tape, &eval_tape.leaf(x));
    assert_eq!(m.bn.running_mean.value().data(), rm.data());
    assert_eq!(m.bn.running_var.value().data(), rv.data());
    // Evaluation mode normalises with the running statistics (weight 1, bias 0), then LeakyReLU.
    let y0 = y.value().data()[0];
    let z = (conv_out.data()[0] - rm.data()[0]) / (rv.data()[0] + 1e-5).sqrt();
    let expected = if z > 0.0 { z } else { 0.01 * z };
    assert!((y0 - expected).abs() < 1e-12, "{y0} vs {expected}");
}

/// `freeze_batch_norms_2d` (spec §18.4) stops the 2-D BatchNorm of a FeatureAtt and leaves a
/// 3-D BasicConv's in training mode.
#[test]
fn freezing_2d_norms_spares_3d_ones() {
    let att = FeatureAtt::<f64>::new(&Init::new(0), 3, 4);
    let conv3: BasicConv3d<f64> = BasicConv::new(&Init::new(0), ConvSpec::new(2, 3, 3));
    att.freeze_batch_norms_2d();
    conv3.freeze_batch_norms_2d();
    let mut modes = Vec::new();
    att.visit(&mut |e| {
        if let Entry::Mode(m) = e {
            modes.push(m.training())
        }
    });
    conv3.visit(&mut |e| {
        if let Entry::Mode(m) = e {
            modes.push(m.training())
        }
    });
    assert_eq!(modes, [false, true]);
}

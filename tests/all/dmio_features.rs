//! The feature network and cost aggregation (spec §5–§8): parameter counts against spec §20.1,
//! names of §20.2–20.3, and output shapes at the tiny widths.

use dmio::autograd::{Tape, Var};
use dmio::dmio::config::Config;
use dmio::dmio::cost_volume::{CostAggregation, Hourglass};
use dmio::dmio::feature::{Descriptor, FeatureNetwork, Stem};
use dmio::layers::{Init, Module};
use dmio::tensor::random::{rng, uniform};

#[test]
fn parameter_counts_match_the_spec() {
    let feature = FeatureNetwork::<f32>::new(&Init::new(0).sub("feature"), &Config::igev());
    assert_eq!(
        feature.parameter_count(),
        2_116_544,
        "§20.1 feature network"
    );
    assert_eq!(feature.channels(), [48, 64, 192, 160]);
    let hourglass = Hourglass::<f32>::new(&Init::new(0).sub("cost_agg"), 8, [96, 64, 192, 160]);
    assert_eq!(hourglass.parameter_count(), 432_832, "§20.1 hourglass");
}

#[test]
fn names_follow_spec_20_2_and_20_3() {
    let init = Init::new(0);
    let feature = FeatureNetwork::<f32>::new(&init.sub("feature"), &Config::igev()).state_dict();
    for (name, shape) in [
        ("feature.deconv32_16.conv1.conv.weight", vec![160, 96, 4, 4]),
        ("feature.deconv16_8.conv2.conv.weight", vec![64, 64, 3, 3]),
        ("feature.conv4.conv.weight", vec![48, 48, 3, 3]),
        ("feature.block4.0.2.bn3.running_var", vec![160]),
    ] {
        assert_eq!(
            feature.get(name).map(|t| t.shape().to_vec()),
            Some(shape),
            "{name}"
        );
    }
    let agg = CostAggregation::<f32>::new(&init, 8, 48, [96, 64, 192, 160]).state_dict();
    for (name, shape) in [
        ("corr_stem.conv.weight", vec![8, 8, 3, 3, 3]),
        (
            "corr_feature_att.feat_att.0.conv.weight",
            vec![48, 96, 1, 1],
        ),
        ("cost_agg.conv3_up.conv.weight", vec![48, 32, 4, 4, 4]),
        ("cost_agg.conv1_up.bn.running_mean", vec![8]),
        ("cost_agg.agg_0.0.conv.weight", vec![32, 64, 1, 1, 1]),
        ("cost_agg.feature_att_32.feat_att.1.bias", vec![48]),
        ("classifier.weight", vec![1, 8, 3, 3, 3]),
    ] {
        assert_eq!(
            agg.get(name).map(|t| t.shape().to_vec()),
            Some(shape),
            "{name}"
        );
    }
    let stem = Stem::<f32>::new(&init.sub("stem_4"), 32, 48, 2).state_dict();
    assert_eq!(stem["stem_4.1.weight"].shape(), [48, 48, 3, 3]);
    let desc = Descriptor::<f32>::new(&init, 96).state_dict();
    assert_eq!(desc["desc.bias"].shape(), [96]);
}

/// The tiny widths from the image to `D0`: shapes, and `D0` inside `[0, D − 1]` (a softmax
/// average of the levels).
#[test]
fn tiny_pipeline_shapes() {
    let config = Config::tiny();
    let init = Init::new(3);
    let feature = FeatureNetwork::<f32>::new(&init.sub("feature"), &config);
    let stem2 = Stem::<f32>::new(&init.sub("stem_2"), 3, 16, 2);
    let stem4 = Stem::<f32>::new(&init.sub("stem_4"), 16, 16, 2);
    let [c4, c8, c16, c32] = feature.channels();
    let f4 = c4 + 16;
    let desc = Descriptor::<f32>::new(&init, f4);
    let agg = CostAggregation::<f32>::new(&init, 8, 24, [f4, c8, c16, c32]);
    let tape = Tape::inference();
    let mut r = rng(4);
    let (left, right) = (
        uniform(&[1, 3, 64, 128], -1.0, 1.0, &mut r),
        uniform(&[1, 3, 64, 128], -1.0, 1.0, &mut r),
    );
    let prepare = |image: &Var<f32>| {
        let mut list = feature.forward(&tape, image);
        let s4 = stem4.forward(&tape, &stem2.forward(&tape, image));
        list[0] = Var::concat(&[&list[0], &s4], 1);
        list
    };
    let (fl, fr) = (prepare(&tape.leaf(left)), prepare(&tape.leaf(right)));
    assert_eq!(fl[0].shape(), [1, f4, 16, 32]);
    let (dl, dr) = (desc.forward(&tape, &fl[0]), desc.forward(&tape, &fr[0]));
    let v = agg.forward(&tape, &dl, &dr, &fl);
    assert_eq!(v.gwc.shape(), [1, 8, 24, 16, 32]);
    assert_eq!(v.geometry.shape(), [1, 8, 24, 16, 32]);
    assert_eq!(v.d0.shape(), [1, 1, 16, 32]);
    assert!(v
        .d0
        .value()
        .data()
        .iter()
        .all(|&d| (0.0..=23.0).contains(&d)));
}

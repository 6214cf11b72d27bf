//! The full-resolution refinement (`dmio::refinement`, ours, not the paper's): its guide's
//! photometric error against pairs whose true match is known, a new refinement is the identity,
//! and it is in the config (JSON) only when on. The layer itself is checked by finite
//! differences and against torch as the layer case `disparity_refinement`
//! (`tests/all/layers_blocks.rs`).

use dmio::autograd::{Tape, Var};
use dmio::dmio::config::Config;
use dmio::dmio::model::{normalise, Dmio};
use dmio::dmio::refinement::{candidates, guide, widened, Refinement};
use dmio::layers::Init;
use dmio::layers::Module;
use dmio::tensor::random::{rng, uniform};
use dmio::tensor::Tensor;

/// `[1, 3, h, w]` whose pixel `(c, y, x)` is `f(c, y, x)`.
fn image(h: usize, w: usize, f: impl Fn(usize, usize, usize) -> f64 + Sync) -> Tensor<f64> {
    Tensor::from_fn(&[1, 3, h, w], |i| f(i / (h * w), (i / w) % h, i % w))
}

/// The guide of `disp` with its own candidates.
fn guide_of(left: &Tensor<f64>, right: &Tensor<f64>, disp: &Tensor<f64>) -> Tensor<f64> {
    guide(left, right, disp, &candidates(disp, 4))
}

/// A right image that is the left one moved `d` whole pixels to the left (`right(x − d) =
/// left(x)`), at a constant disparity (so both candidates are `d` too): every error channel is
/// exactly 0 where the match is in view, and also 0 (by definition) where `x − d < 0`; the first
/// three channels are the left image, the offsets 0. At the wrong sign of the disparity the
/// error is not 0, so the test tells the directions apart.
#[test]
fn the_photometric_error_vanishes_at_the_true_integer_match() {
    let (h, w, d) = (3, 12, 4);
    let mut r = rng(3);
    let left = uniform::<f64>(&[1, 3, h, w], -1.0, 1.0, &mut r);
    let beyond = uniform::<f64>(&[1, 3, h, w], -1.0, 1.0, &mut r);
    // right(x') = left(x' + d) where that is in the image, noise past it.
    let right = image(h, w, |c, y, x| match x + d < w {
        true => left.data()[(c * h + y) * w + x + d],
        false => beyond.data()[(c * h + y) * w + x],
    });
    let disp = Tensor::full(&[1, 1, h, w], d as f64);
    let g = guide_of(&left, &right, &disp);
    assert_eq!(g.shape(), [1, 14, h, w]);
    assert_eq!(&g.data()[..3 * h * w], left.data());
    assert!(g.data()[3 * h * w..].iter().all(|&e| e == 0.0));
    let wrong = guide_of(&left, &right, &Tensor::full(&[1, 1, h, w], -(d as f64)));
    assert!(wrong.data()[3 * h * w..].iter().any(|&e| e > 0.1));
}

/// On images linear along the row, `left(x) = a·x + b`, `right(x) = a·(x + d) + b`, the linear
/// interpolation of the right image is exact: at a fractional `d` the error is 0 to rounding
/// where `x − d` lies in the image, and the pixels whose match falls left of it (`x < d`) are 0.
#[test]
fn the_photometric_error_interpolates_the_right_image_linearly() {
    let (h, w, d) = (2, 9, 2.75);
    let slope = |c: usize| 0.1 + 0.05 * c as f64;
    let left = image(h, w, |c, _, x| slope(c) * x as f64 - 0.4);
    let right = image(h, w, |c, _, x| slope(c) * (x as f64 + d) - 0.4);
    let g = guide_of(&left, &right, &Tensor::full(&[1, 1, h, w], d));
    for c in 0..11 {
        for y in 0..h {
            for x in 0..w {
                let e = g.data()[((3 + c) * h + y) * w + x];
                assert!(e.abs() < 1e-12, "channel {c}, pixel ({y}, {x}): error {e}");
            }
        }
    }
    // A wrong disparity leaves the error `slope · |Δd|` in view.
    let g = guide_of(&left, &right, &Tensor::full(&[1, 1, h, w], d - 0.5));
    let e = g.data()[(3 * h + 1) * w + 6];
    assert!((e - 0.5 * slope(0)).abs() < 1e-12, "{e}");
}

/// A network with a refinement answers exactly as the same seed's network without one (its head
/// starts at zero), and the other modules' initial weights do not depend on it.
#[test]
fn a_new_refinement_is_the_identity() {
    let plain = Dmio::<f32>::new(Config::tiny(), 4);
    let refined = Dmio::<f32>::new(
        Config {
            refinement: 8,
            ..Config::tiny()
        },
        4,
    );
    let extra: Vec<String> = refined
        .state_dict()
        .into_keys()
        .filter(|k| !plain.state_dict().contains_key(k))
        .collect();
    assert!(!extra.is_empty() && extra.iter().all(|k| k.starts_with("refinement.")));
    for (name, value) in plain.state_dict() {
        assert_eq!(value.data(), refined.state_dict()[&name].data(), "{name}");
    }
    let mut r = rng(5);
    let left = uniform::<f32>(&[1, 3, 64, 96], 0.0, 255.0, &mut r);
    let right = uniform::<f32>(&[1, 3, 64, 96], 0.0, 255.0, &mut r);
    plain.set_training(false);
    refined.set_training(false);
    let a = plain.infer(&left, &right, 2);
    let b = refined.infer(&left, &right, 2);
    assert_eq!(a.data(), b.data());
}

/// The config carries `refinement` only when it is on, so the files written before it existed
/// read as they did and the presets' JSON is unchanged; a bad value names the field.
#[test]
fn the_refinement_is_in_the_config_only_when_on() {
    let plain = Config::tiny().to_json();
    assert!(plain.get("refinement").is_none());
    let on = Config {
        refinement: 16,
        ..Config::tiny()
    };
    let text = on.to_json().to_string();
    assert!(text.contains("\"refinement\":16"));
    assert_eq!(Config::from_json(&text).unwrap(), on);
    let mut bad = on.to_json();
    bad["refinement"] = serde_json::json!("wide");
    let err = Config::from_json(&bad.to_string()).unwrap_err();
    assert_eq!(err.field, "refinement");
}

/// The candidate window is in the config only when it is not the default 4 (so every file
/// written before it existed reads as a window of 4), reads back, and cannot be empty.
#[test]
fn the_candidate_window_is_in_the_config_only_when_not_the_default() {
    let on = Config {
        refinement: 16,
        ..Config::tiny()
    };
    assert_eq!(on.refinement_radius, 4);
    assert!(on.to_json().get("refinement_radius").is_none());
    let wide = Config {
        refinement_radius: 8,
        ..on
    };
    let text = wide.to_json().to_string();
    assert!(text.contains("\"refinement_radius\":8"), "{text}");
    assert_eq!(Config::from_json(&text).unwrap(), wide);
    let mut bad = wide.to_json();
    bad["refinement_radius"] = serde_json::json!(0);
    let err = Config::from_json(&bad.to_string()).unwrap_err();
    assert_eq!(err.field, "refinement_radius");
}

/// The passes are in the config only when not the default 1, read back, and cannot be 0.
#[test]
fn the_passes_are_in_the_config_only_when_not_the_default() {
    let on = Config {
        refinement: 16,
        ..Config::tiny()
    };
    assert_eq!(on.refinement_passes, 1);
    assert!(on.to_json().get("refinement_passes").is_none());
    let repeated = Config {
        refinement_passes: 3,
        ..on
    };
    let text = repeated.to_json().to_string();
    assert!(text.contains("\"refinement_passes\":3"), "{text}");
    assert_eq!(Config::from_json(&text).unwrap(), repeated);
    let mut bad = repeated.to_json();
    bad["refinement_passes"] = serde_json::json!(0);
    let err = Config::from_json(&bad.to_string()).unwrap_err();
    assert_eq!(err.field, "refinement_passes");
}

/// Two passes are the refinement applied to its own answer, with candidates and guide drawn
/// afresh from it: a network whose refinement head is random answers with passes = 2 as the
/// same refinement, applied twice by hand (through the public `candidates`, `guide` and
/// `Refinement::forward`) to the answer of the network whose head is zero (the identity, so
/// its answer is the unrefined upsampling), does; and differently from one pass.
#[test]
fn two_passes_refine_the_first_pass_answer() {
    let config = |passes| Config {
        refinement: 8,
        refinement_radius: 3,
        refinement_passes: passes,
        ..Config::tiny()
    };
    let mut r = rng(9);
    let (h, w) = (64, 96);
    let left = uniform::<f64>(&[1, 3, h, w], 0.0, 255.0, &mut r);
    let right = uniform::<f64>(&[1, 3, h, w], 0.0, 255.0, &mut r);
    let unrefined = {
        let net = Dmio::<f64>::new(config(1), 4);
        net.set_training(false);
        net.infer(&left, &right, 2)
    };
    let nets: Vec<Dmio<f64>> = [1, 2].map(|p| Dmio::<f64>::new(config(p), 4)).into();
    let head = uniform::<f64>(&[1, 8, 3, 3], -0.05, 0.05, &mut r);
    for net in &nets {
        let refinement = net.refinement.as_ref().unwrap();
        refinement.head.weight.set_value(head.clone());
        net.set_training(false);
    }
    let by_hand = |disp: &Tensor<f64>| {
        let tape = Tape::new();
        let refinement = nets[0].refinement.as_ref().unwrap();
        let choices = candidates(disp, 3);
        let (l, rt) = (normalise(&left), normalise(&right));
        let g = guide(&l, &rt, disp, &choices);
        let out = refinement.forward(
            &tape,
            &Var::constant(disp.clone()),
            &Var::constant(g),
            &Var::constant(choices),
        );
        out.value().clone()
    };
    let once = nets[0].infer(&left, &right, 2);
    let twice = nets[1].infer(&left, &right, 2);
    assert_eq!(once.data(), by_hand(&unrefined).data());
    assert_eq!(twice.data(), by_hand(&by_hand(&unrefined)).data());
    let moved = once
        .data()
        .iter()
        .zip(twice.data())
        .filter(|(a, b)| a != b)
        .count();
    assert!(moved > 0, "a second pass changed nothing");
}

/// The candidates are the extremes of the `(2r + 1)²` window: on a map that is 1 but for one
/// peak of 9 and one pit of 0, `hi` is 9 exactly where the peak is within `r` pixels in both
/// directions (Chebyshev distance at most `r`) and `lo` is 0 exactly near the pit, for the
/// default radius and a wider one.
#[test]
fn the_candidates_come_from_a_window_of_the_given_radius() {
    let (h, w) = (30, 40);
    let (peak, pit) = ((12, 15), (20, 33));
    let disp = Tensor::<f64>::from_fn(&[1, 1, h, w], |i| match (i / w, i % w) {
        yx if yx == peak => 9.0,
        yx if yx == pit => 0.0,
        _ => 1.0,
    });
    let near = |(y, x): (usize, usize), (py, px): (usize, usize), r: usize| {
        y.abs_diff(py) <= r && x.abs_diff(px) <= r
    };
    for r in [4, 8] {
        let pair = candidates(&disp, r);
        for i in 0..h * w {
            let yx = (i / w, i % w);
            let lo = if near(yx, pit, r) { 0.0 } else { 1.0 };
            let hi = if near(yx, peak, r) { 9.0 } else { 1.0 };
            assert_eq!(pair.data()[i], lo, "lo at {yx:?}, r = {r}");
            assert_eq!(pair.data()[h * w + i], hi, "hi at {yx:?}, r = {r}");
        }
    }
}

/// The candidates are the lowest and highest disparity within 4 pixels (clipped at the image's
/// border), and each has its own error: on a pair whose true disparity steps from 3 to 7 at
/// column 10, with the disparity map a ramp across the step (a blend, as upsampling makes it),
/// a pixel near the step sees `lo = 3`, `hi = 7` and the error of the side it lies on is 0.
#[test]
fn the_candidates_are_the_window_extremes_and_the_side_that_matches_has_no_error() {
    let (h, w) = (1, 24);
    let truth = |x: usize| if x < 10 { 3.0 } else { 7.0 };
    let mut r = rng(7);
    let right = uniform::<f64>(&[1, 3, h, w], -1.0, 1.0, &mut r);
    // left(x) = right(x − truth(x)), in view for x ≥ 7.
    let left = image(h, w, |c, _, x| match x >= truth(x) as usize {
        true => right.data()[c * w + x - truth(x) as usize],
        false => 0.0,
    });
    let ramp = |x: usize| (3.0 + (x as f64 - 8.0).clamp(0.0, 4.0)).min(7.0);
    let disp = Tensor::from_fn(&[1, 1, h, w], ramp);
    let g = guide_of(&left, &right, &disp);
    let at = |ch: usize, x: usize| g.data()[ch * w + x];
    for x in [9, 10, 11] {
        assert_eq!(at(12, x), (3.0 - ramp(x)) / 4.0, "lo offset at {x}");
        assert_eq!(at(13, x), (7.0 - ramp(x)) / 4.0, "hi offset at {x}");
    }
    // Column 9 is on the far side (3 px), 11 on the near side (7 px).
    for c in 0..3 {
        assert_eq!(at(6 + c, 9), 0.0, "lo error on the far side, colour {c}");
        assert_eq!(at(9 + c, 11), 0.0, "hi error on the near side, colour {c}");
    }
    assert!(
        (0..3).any(|c| at(9 + c, 9) > 0.05),
        "hi does not match the far side"
    );
    assert!(
        (0..3).any(|c| at(6 + c, 11) > 0.05),
        "lo does not match the near side"
    );
    // Far from the step the window holds one value: both offsets 0.
    assert_eq!((at(12, 2), at(13, 2)), (0.0, 0.0));
    assert_eq!((at(12, 20), at(13, 20)), (0.0, 0.0));
}

/// The answer slides from the disparity towards one candidate: with the head's output fixed at
/// `atanh(±0.5)` (its weight 0, its bias set), a refinement of any body answers
/// `d + 0.5·(hi − d)` or `d − 0.5·(d − lo)` at every pixel, computed here from the inputs alone.
#[test]
fn the_answer_slides_between_the_candidates() {
    let mut r = rng(9);
    let shape = [1, 1, 6, 8];
    let disp = uniform::<f64>(&shape, 10.0, 20.0, &mut r);
    let lo = disp.map(|d| d - 3.0);
    let hi = disp.map(|d| d + 1.5);
    let pair = Tensor::from_fn(&[1, 2, 6, 8], |i| match i < 48 {
        true => lo.data()[i],
        false => hi.data()[i - 48],
    });
    let guide = uniform::<f64>(&[1, 14, 6, 8], -1.0, 1.0, &mut r);
    let refinement = Refinement::<f64>::new(&Init::new(3), 8);
    for (t, expected) in [(0.5, disp.map(|d| d + 0.75)), (-0.5, disp.map(|d| d - 1.5))] {
        let bias = refinement.head.bias.as_ref().unwrap();
        bias.set_value(Tensor::full(&[1], f64::atanh(t)));
        let tape = Tape::inference();
        let (d, g, c) = (
            Var::constant(disp.clone()),
            Var::constant(guide.clone()),
            Var::constant(pair.clone()),
        );
        let out = refinement.forward(&tape, &d, &g, &c);
        for (got, want) in out.value().data().iter().zip(expected.data()) {
            assert!((got - want).abs() < 1e-12, "t = {t}: {got} against {want}");
        }
    }
}

/// A refinement 4 channels wide set into one 6 wide (`widened`) answers what it did, on random
/// inputs, to rounding (the wider convolutions add zero terms to sums split differently: 1e-12
/// in f64); the new channels' incoming weights are the wide one's as drawn, the weights that
/// read them zero. A tensor that does not fit is refused.
#[test]
fn a_widened_refinement_answers_what_the_narrow_one_did() {
    let narrow = Refinement::<f64>::new(&Init::new(4), 4);
    let wide = Refinement::<f64>::new(&Init::new(5), 6);
    let drawn = wide.state_dict();
    let mut state = drawn.clone();
    for (name, tensor) in narrow.state_dict() {
        state.insert(name.clone(), widened(&tensor, &drawn[&name]).unwrap());
    }
    dmio::layers::checkpoint::load_state_dict(&wide, &state).unwrap();
    let w = wide.blocks[0].weight.value();
    let at = |o: usize, i: usize| w.data()[(o * 6 + i) * 9 + 4];
    assert_eq!(
        at(5, 1),
        drawn["blocks.0.weight"].data()[(5 * 6 + 1) * 9 + 4]
    );
    assert_eq!(at(1, 5), 0.0);
    assert_eq!(
        at(1, 2),
        narrow.blocks[0].weight.value().data()[(4 + 2) * 9 + 4]
    );

    // A head that is not zero, so that the answer depends on the body.
    let mut r = rng(11);
    narrow
        .head
        .weight
        .set_value(uniform(&[1, 4, 3, 3], -0.3, 0.3, &mut r));
    let mut head = drawn["head.weight"].clone();
    head = widened(&narrow.head.weight.value(), &head).unwrap();
    wide.head.weight.set_value(head);
    let disp = uniform::<f64>(&[1, 1, 6, 8], 10.0, 20.0, &mut r);
    let pair = Tensor::from_fn(&[1, 2, 6, 8], |i| disp.data()[i % 48] + [-3.0, 2.0][i / 48]);
    let guide = uniform::<f64>(&[1, 14, 6, 8], -1.0, 1.0, &mut r);
    let answer = |refinement: &Refinement<f64>| {
        let tape = Tape::inference();
        let (d, g, c) = (
            Var::constant(disp.clone()),
            Var::constant(guide.clone()),
            Var::constant(pair.clone()),
        );
        refinement.forward(&tape, &d, &g, &c).value().clone()
    };
    let (before, after) = (answer(&narrow), answer(&wide));
    assert!(before
        .data()
        .iter()
        .zip(disp.data())
        .any(|(a, d)| (a - d).abs() > 1e-3));
    for (got, want) in after.data().iter().zip(before.data()) {
        assert!((got - want).abs() < 1e-12, "{got} against {want}");
    }
    let err = widened(&wide.stem.weight.value(), &narrow.stem.weight.value()).unwrap_err();
    assert!(err.contains("does not fit"), "{err}");
}

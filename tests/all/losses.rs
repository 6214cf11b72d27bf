//! The masked losses (`layers::loss`): against finite differences and torch (op cases in
//! `check::cases::loss`), and their edge cases: an empty mask, non-finite ground truth at invalid
//! pixels, identical maps.

use crate::common;

use common::assert_deterministic;
use dmio::autograd::Tape;
use dmio::check::cases::loss::{loss_mask, loss_target};
use dmio::layers::loss::{l1_masked, smooth_l1_masked, ssim_loss_masked};
use dmio::tensor::random::{rng, uniform};
use dmio::tensor::Tensor;

op_case_tests!(dmio::check::cases::loss::cases; smooth_l1_masked, l1_masked, ssim_masked, soft_cross_entropy_masked);

type Loss = fn(&dmio::autograd::Var<f64>, &Tensor<f64>, &Tensor<f64>) -> dmio::autograd::Var<f64>;

fn ssim_192(
    p: &dmio::autograd::Var<f64>,
    g: &Tensor<f64>,
    m: &Tensor<f64>,
) -> dmio::autograd::Var<f64> {
    ssim_loss_masked(p, g, m, 192.0)
}

const LOSSES: [(&str, Loss); 3] = [
    ("smooth_l1", smooth_l1_masked),
    ("l1", l1_masked),
    ("ssim", ssim_192),
];

/// An empty mask gives a loss of exactly 0 and a gradient of exactly 0 (no 0/0 NaN), even when the
/// ground truth is NaN and infinite everywhere.
#[test]
fn an_empty_mask_gives_zero_loss_and_zero_gradient() {
    let shape = [1, 1, 6, 7];
    let mut r = rng(3);
    let pred = uniform::<f64>(&shape, 0.0, 50.0, &mut r);
    let gt = Tensor::from_fn(
        &shape,
        |i| if i % 2 == 0 { f64::NAN } else { f64::INFINITY },
    );
    for (name, loss) in LOSSES {
        let tape = Tape::new();
        let p = tape.leaf(pred.clone());
        let l = loss(&p, &gt, &Tensor::zeros(&shape));
        assert_eq!(l.value().item(), 0.0, "{name}: loss");
        let grads = l.backward();
        let g = grads.get(&p).expect("gradient");
        assert!(g.data().iter().all(|&v| v == 0.0), "{name}: gradient {g:?}");
    }
}

/// Non-finite ground truth at invalid pixels does not reach the loss: the result equals the one
/// with zeros there.
#[test]
fn invalid_ground_truth_values_never_reach_the_loss() {
    let shape = [2, 1, 12, 13];
    let mut r = rng(4);
    let pred = uniform::<f64>(&shape, 0.0, 100.0, &mut r);
    let gt = uniform::<f64>(&shape, 0.0, 100.0, &mut r);
    let mask = loss_mask::<f64>(&shape);
    let poisoned = gt.zip_same(&mask, "poison", |g, m| if m > 0.0 { g } else { f64::NAN });
    for (name, loss) in LOSSES {
        let tape = Tape::inference();
        let p = tape.leaf(pred.clone());
        let clean = loss(&p, &gt, &mask).value().item();
        let dirty = loss(&p, &poisoned, &mask).value().item();
        assert!(clean.is_finite() && clean > 0.0, "{name}: {clean}");
        assert_eq!(
            clean.to_bits(),
            dirty.to_bits(),
            "{name}: {clean} vs {dirty}"
        );
    }
}

/// SSIM of a map with itself is 1 at every pixel, so the loss is 0 (to rounding); L1 and smooth-L1
/// of a perfect prediction are exactly 0.
#[test]
fn a_perfect_prediction_has_zero_loss() {
    let shape = [1, 1, 14, 15];
    let mut r = rng(5);
    let gt = uniform::<f64>(&shape, 0.0, 150.0, &mut r);
    let mask = Tensor::ones(&shape);
    for (name, loss) in LOSSES {
        let p = Tape::inference().leaf(gt.clone());
        let l = loss(&p, &gt, &mask).value().item();
        // SSIM: each pixel's ratio is 1 up to rounding of the local moments (~1e-16 relative).
        assert!(l.abs() < 1e-12, "{name}: {l}");
    }
}

#[test]
fn losses_are_deterministic_across_thread_counts() {
    let shape: &[usize] = &[2, 1, 64, 80];
    let (gt, mask) = (loss_target::<f32>(shape), loss_mask::<f32>(shape));
    assert_deterministic("ssim", &[shape], |x| {
        ssim_loss_masked(&x[0], &gt, &mask, 4.0)
    });
    assert_deterministic("smooth_l1", &[shape], |x| {
        smooth_l1_masked(&x[0], &gt, &mask)
    });
}

/// Spec §18.6: with sparse ground truth the init and sequence terms keep the sparse mask and only
/// the SSIM term reads the filled map. Filled = sparse gives `total_loss` bit for bit; a filled
/// map with other values at the invalid pixels changes the SSIM term alone.
#[test]
fn the_filled_ground_truth_reaches_only_the_ssim_term() {
    use dmio::autograd::Var;
    use dmio::dmio::loss::{total_loss, total_loss_filled};
    let mut r = rng(4);
    let shape = [2, 1, 16, 24];
    let tape = Tape::<f64>::new();
    let d0 = tape.leaf(uniform(&shape, 5.0, 30.0, &mut r));
    let preds: Vec<Var<f64>> = (0..3)
        .map(|_| tape.leaf(uniform(&shape, 5.0, 30.0, &mut r)))
        .collect();
    let gt = uniform::<f64>(&shape, 5.0, 30.0, &mut r);
    let valid = Tensor::from_fn(&shape, |i| if i % 3 == 0 { 1.0 } else { 0.0 });
    let plain = total_loss(&d0, &preds, &gt, &valid, 96);
    let same = total_loss_filled(&d0, &preds, &gt, &valid, (&gt, &valid), 96);
    assert_eq!(plain.total.value().item(), same.total.value().item());
    let filled = Tensor::from_fn(&shape, |i| if i % 3 == 0 { gt.data()[i] } else { 17.0 });
    let dense = Tensor::ones(&shape);
    let other = total_loss_filled(&d0, &preds, &gt, &valid, (&filled, &dense), 96);
    assert_eq!(plain.init.value().item(), other.init.value().item());
    assert_eq!(plain.sequence.value().item(), other.sequence.value().item());
    let (a, b) = (plain.ssim.value().item(), other.ssim.value().item());
    assert!((a - b).abs() > 1e-3, "SSIM term did not change: {a} vs {b}");
}

/// The matching targets of one row of eight 1/4-resolution pixels (max_disp 32: 8 levels), each
/// case worked out by hand: the match `x − gt/4` split between its two columns, pixels whose
/// match leaves the image or the range, or whose ground truth is invalid, left out.
#[test]
fn matching_targets_put_the_true_match_between_its_two_columns() {
    use dmio::dmio::loss::matching_targets;
    // gt[0, 4x] per x: match −0.5 (outside), 1, NaN, 1.75, d < 0, masked, d = 7.5 > 7, 0.
    let row = [2.0, 0.0, f64::NAN, 5.0, -4.0, 20.0, 30.0, 28.0];
    let (gt, valid) = (
        Tensor::from_fn(&[1, 1, 4, 32], |i| match i % 4 {
            0 if i < 32 => row[i / 4],
            _ => 1.0,
        }),
        Tensor::from_fn(&[1, 1, 4, 32], |i| if i == 20 { 0.0 } else { 1.0 }),
    );
    let t = matching_targets(&gt, &valid, 32);
    assert_eq!(t.valid.data(), [0., 1., 0., 1., 0., 0., 0., 1.]);
    let row_of = |x: &Tensor<f64>, m: usize| x.data()[8 * m..8 * m + 8].to_vec();
    assert_eq!(row_of(&t.target, 1), [0., 1., 0., 0., 0., 0., 0., 0.]);
    assert_eq!(row_of(&t.target, 3), [0., 0.25, 0.75, 0., 0., 0., 0., 0.]);
    assert_eq!(row_of(&t.target, 7), [1., 0., 0., 0., 0., 0., 0., 0.]);
    assert_eq!(row_of(&t.allowed, 0), [1., 0., 0., 0., 0., 0., 0., 0.]);
    assert_eq!(row_of(&t.allowed, 3), [1., 1., 1., 1., 0., 0., 0., 0.]);
    assert_eq!(row_of(&t.allowed, 7), [1.; 8]);
}

/// With a constant correlation every allowed column is equally likely, so each counted pixel's
/// cross-entropy is `ln(columns in its range)`: pixels 1, 3, 7 of the row above have 2, 4 and 8,
/// so the loss is `(ln 2 + ln 4 + ln 8)/3 = 2 ln 2`; the gradient vanishes outside the ranges.
#[test]
fn a_constant_correlation_costs_the_log_of_the_range() {
    use dmio::dmio::loss::matching_loss;
    let row = [2.0, 0.0, f64::NAN, 5.0, -4.0, 20.0, 30.0, 28.0];
    let gt = Tensor::from_fn(&[1, 1, 4, 32], |i| if i < 32 { row[i / 4] } else { 1.0 });
    let valid = Tensor::from_fn(&[1, 1, 4, 32], |i| if i == 20 { 0.0 } else { 1.0 });
    let tape = Tape::new();
    let correlation = tape.leaf(Tensor::from_fn(&[8, 8], |_| 3.5));
    let loss = matching_loss(&correlation, &gt, &valid, 32);
    let want = 2.0 * std::f64::consts::LN_2;
    let got = loss.value().item();
    assert!((got - want).abs() < 1e-14, "{got} vs {want}");
    let grads = loss.backward();
    let g = grads.get(&correlation).expect("gradient");
    // Row 3: softmax 1/4 on columns 0..4, target (0, 0.25, 0.75, 0); gradient (p − t)/3.
    let row3 = &g.data()[24..32];
    let want3 = [0.25, 0.0, -0.5, 0.25, 0.0, 0.0, 0.0, 0.0].map(|v: f64| v / 3.0);
    for (got, want) in row3.iter().zip(want3) {
        assert!((got - want).abs() < 1e-15, "{row3:?}");
    }
    assert!(
        g.data()[16..24].iter().all(|&v| v == 0.0),
        "row 2 is not counted"
    );
}

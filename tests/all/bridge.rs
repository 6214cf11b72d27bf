//! The bridge schedules and states against the spec's sanity numbers (§21, computed there from
//! Algorithm 1 and IGEV's loss weights, not by this code).

use dmio::dmio::bridge::{
    bridge_state, inference_time, sequence_weights, training_times, BridgeForm, Schedule, BETA_MIN,
};
use dmio::tensor::random::rng;
use dmio::tensor::Tensor;

/// Spec §21 gives β to 6 decimals, so the tolerance is half a unit of the last place.
fn assert_table(schedule: Schedule, table: &[(f64, f64)]) {
    for &(t, expected) in table {
        let beta = schedule.beta(t);
        assert!(
            (beta - expected).abs() <= 5e-7,
            "{schedule:?}: beta({t}) = {beta}, spec says {expected}"
        );
    }
}

#[test]
fn sigmoid_schedules_match_the_spec_table() {
    let sig = |start, end, tau| Schedule::Sigmoid { start, end, tau };
    assert_table(
        sig(-3.0, 3.0, 1.0),
        &[
            (0.0, 1.0),
            (0.1, 0.960507),
            (0.25, 0.850854),
            (0.5, 0.5),
            (0.75, 0.149146),
            (0.9, 0.039493),
        ],
    );
    assert_table(
        sig(-3.0, 3.0, 1.1),
        &[
            (0.0, 1.0),
            (0.1, 0.954388),
            (0.25, 0.837823),
            (0.5, 0.5),
            (0.75, 0.162177),
            (0.9, 0.045612),
        ],
    );
    assert_table(
        sig(0.0, 3.0, 0.3),
        &[
            (0.0, 1.0),
            (0.1, 0.537841),
            (0.25, 0.151639),
            (0.5, 0.013296),
            (0.75, 0.001015),
        ],
    );
    // At t = 1 the clip holds β at its minimum.
    assert_eq!(sig(-3.0, 3.0, 1.1).beta(1.0), BETA_MIN);
    assert_eq!(Schedule::default(), sig(-3.0, 3.0, 1.1));
    assert_eq!(Schedule::Linear.beta(0.25), 0.75);
}

#[test]
fn sequence_weights_match_igev_for_22_iterations() {
    let spec = [
        0.205891, 0.221984, 0.239335, 0.258041, 0.278210, 0.299956, 0.323401, 0.348678, 0.375932,
        0.405315, 0.436995, 0.471152, 0.507978, 0.547682, 0.590490, 0.636644, 0.686405, 0.740056,
        0.797900, 0.860265, 0.927505, 1.0,
    ];
    let ours = sequence_weights(22);
    assert_eq!(ours.len(), 22);
    for (i, (a, b)) in ours.iter().zip(spec).enumerate() {
        assert!((a - b).abs() <= 5e-7, "weight {}: {a} vs spec {b}", i + 1);
    }
    // The first weight is 0.9^15 for any N > 1.
    for n in [2, 8, 32] {
        assert!(
            (sequence_weights(n)[0] - 0.9_f64.powi(15)).abs() < 1e-12,
            "N = {n}"
        );
    }
    assert_eq!(sequence_weights(1), vec![1.0]);
}

#[test]
fn bridge_states_run_from_d0_to_the_ground_truth() {
    let gt = Tensor::new(&[2, 1, 1, 2], vec![10.0_f64, 20.0, 30.0, 40.0]);
    let d0 = Tensor::new(&[2, 1, 1, 2], vec![2.0_f64, 4.0, 6.0, 8.0]);
    let lin = |t: [f64; 2]| bridge_state(&gt, &d0, &t, Schedule::Linear, BridgeForm::Linear);
    assert_eq!(lin([0.0, 1.0]).data(), &[2.0, 4.0, 30.0, 40.0]);
    // Rectified flow: t·gt + (1 − t)·d0, one t per sample.
    assert_eq!(lin([0.25, 0.5]).data(), &[4.0, 8.0, 18.0, 24.0]);
    // The square-root form at β = 1/2 weighs both endpoints by √½ (so it overshoots).
    let sq = bridge_state(
        &gt,
        &d0,
        &[0.5, 0.5],
        Schedule::Linear,
        BridgeForm::SquareRoot,
    );
    let h = 0.5_f64.sqrt();
    assert!((sq.data()[0] - h * 12.0).abs() < 1e-12);
}

#[test]
fn training_times_fall_in_their_iteration_slot_and_depend_only_on_the_seed() {
    let mut r = rng(11);
    for k in 0..22 {
        for t in training_times(k, 22, 4, &mut r) {
            assert!(
                t >= k as f64 / 22.0 && t < (k + 1) as f64 / 22.0,
                "k {k}: {t}"
            );
        }
    }
    let a = training_times(3, 22, 8, &mut rng(5));
    let b = training_times(3, 22, 8, &mut rng(5));
    assert_eq!(a, b);
    assert!(
        a.windows(2).any(|w| w[0] != w[1]),
        "per-sample draws differ"
    );
    assert_eq!(inference_time(0, 8), 0.0);
    assert_eq!(inference_time(4, 8), 0.5);
}

//! The normalisation and pooling ops (`check::cases::norm_pool`): each against finite differences
//! and against torch; BatchNorm's running-statistics update against torch; bit-identical results
//! on 1 and 2 threads.

use crate::common;

use dmio::autograd::{Tape, Var};
use dmio::check::default_fixture_dir;
use dmio::check::fixtures::{relative_error, tolerances};
use dmio::tensor::io::SafetensorsFile;
use dmio::tensor::norm_pool::norm::RunningStats;
use dmio::tensor::{Float, Tensor};

op_case_tests!(dmio::check::cases::norm_pool::cases;
    batch_norm2d_train, batch_norm3d_train, batch_norm2d_eval,
    instance_norm2d, instance_norm2d_affine, layer_norm_with_bias, layer_norm_bias_free,
    avg_pool2d_3x3_s2_p1, avg_pool2d_1x2, avg_pool3d_2x2x2,
    max_pool2d_2x2_s2, max_pool2d_3x3_s2_p1, adaptive_avg_pool2d,
);

/// One training step of BatchNorm from torch's starting statistics gives torch's output and
/// updated `running_mean` / `running_var` (momentum 0.1, unbiased variance). Fixture written by
/// `.venv/bin/python tests/reference/norm_pool_cases.py`. Tolerances as for op fixtures' forward.
fn check_running_update<T: Float>() {
    let path = default_fixture_dir()
        .join("norm")
        .join("batchnorm_running.safetensors");
    let file = SafetensorsFile::open(&path).unwrap_or_else(|e| panic!("{e}"));
    let (tol, _) = tolerances::<T>();
    for case in ["bn2d", "bn3d"] {
        let get = |name: &str| {
            file.tensor::<T>(&format!("{}.{case}.{name}", T::NAME))
                .unwrap_or_else(|e| panic!("{e}"))
        };
        let mut running = RunningStats {
            mean: get("running_mean0"),
            var: get("running_var0"),
        };
        let out = Var::constant(get("x")).batch_norm_train(None, None, &mut running);
        for (what, ours, torch) in [
            ("out", out.value(), &get("out")),
            ("running_mean", &running.mean, &get("running_mean")),
            ("running_var", &running.var, &get("running_var")),
        ] {
            let err = relative_error(ours, torch);
            assert!(
                err <= tol,
                "{case} ({}): {what} differs from torch by {err:.3e} (tol {tol:e}); ours {ours:?}, torch {torch:?}",
                T::NAME
            );
        }
    }
}

#[test]
fn batch_norm_running_stats_match_torch() {
    check_running_update::<f32>();
    check_running_update::<f64>();
}

/// Ties in a max pool send the gradient to the first maximum of the window in scan order.
#[test]
fn max_pool_ties_go_to_the_first_maximum() {
    let tape = Tape::<f64>::new();
    let x = tape.leaf(Tensor::ones(&[1, 1, 2, 4]));
    let grads = x.max_pool2d([2, 2], [2, 2], [0, 0]).sum_all().backward();
    let expected = [1., 0., 1., 0., 0., 0., 0., 0.];
    assert_eq!(grads.get(&x).expect("gradient").data(), &expected);
}

/// Forward and backward on inputs large enough for every parallel path (planes and pixel spans of
/// more than one chunk) give the same bits on 1 and 2 threads.
#[test]
fn deterministic_across_thread_counts() {
    type Build = fn(&[Var<f32>]) -> Var<f32>;
    let map2d: &[usize] = &[2, 4, 96, 96];
    let vol: &[usize] = &[2, 4, 8, 40, 40];
    let pool: &[usize] = &[2, 8, 96, 96];
    let ln: &[usize] = &[2, 16, 64, 72];
    let cases: Vec<(&str, Vec<&[usize]>, Build)> = vec![
        ("batch_norm2d_train", vec![map2d, &[4], &[4]], |x| {
            x[0].batch_norm_train(Some(&x[1]), Some(&x[2]), &mut RunningStats::new(4))
        }),
        ("batch_norm3d_train", vec![vol, &[4], &[4]], |x| {
            x[0].batch_norm_train(Some(&x[1]), Some(&x[2]), &mut RunningStats::new(4))
        }),
        ("batch_norm2d_eval", vec![map2d, &[4], &[4]], |x| {
            x[0].batch_norm_eval(Some(&x[1]), Some(&x[2]), &RunningStats::new(4))
        }),
        ("instance_norm2d", vec![map2d], |x| {
            x[0].instance_norm2d(None, None)
        }),
        ("instance_norm2d_affine", vec![map2d, &[4], &[4]], |x| {
            x[0].instance_norm2d(Some(&x[1]), Some(&x[2]))
        }),
        ("layer_norm_with_bias", vec![ln, &[16], &[16]], |x| {
            x[0].channel_layer_norm(&x[1], &x[2])
        }),
        ("layer_norm_bias_free", vec![ln, &[16]], |x| {
            x[0].channel_layer_norm_bias_free(&x[1])
        }),
        ("avg_pool2d_3x3_s2_p1", vec![pool], |x| {
            x[0].avg_pool2d([3, 3], [2, 2], [1, 1])
        }),
        ("avg_pool2d_1x2", vec![pool], |x| {
            x[0].avg_pool2d([1, 2], [1, 2], [0, 0])
        }),
        ("avg_pool3d_2x2x2", vec![vol], |x| {
            x[0].avg_pool3d([2, 2, 2], [2, 2, 2], [0, 0, 0])
        }),
        ("max_pool2d_2x2_s2", vec![pool], |x| {
            x[0].max_pool2d([2, 2], [2, 2], [0, 0])
        }),
        ("max_pool2d_3x3_s2_p1", vec![pool], |x| {
            x[0].max_pool2d([3, 3], [2, 2], [1, 1])
        }),
        ("adaptive_avg_pool2d", vec![pool], |x| {
            x[0].adaptive_avg_pool2d([7, 7])
        }),
    ];
    for (name, shapes, build) in cases {
        common::assert_deterministic(name, &shapes, build);
    }
}

#[test]
#[should_panic(expected = "avg_pool2d")]
fn pool_rejects_padding_above_half_the_kernel() {
    Var::constant(Tensor::<f64>::zeros(&[1, 1, 4, 4])).avg_pool2d([2, 2], [2, 2], [2, 2]);
}

#[test]
#[should_panic(expected = "batch_norm_train")]
fn batch_norm_rejects_a_weight_of_the_wrong_size() {
    let w = Var::constant(Tensor::<f64>::ones(&[2]));
    let x = Var::constant(Tensor::<f64>::zeros(&[2, 3, 4]));
    x.batch_norm_train(Some(&w), None, &mut RunningStats::new(3));
}

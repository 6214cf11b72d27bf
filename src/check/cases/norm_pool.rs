//! Cases for the normalisation and pooling ops (issue 3; spec §1.2, §3, §10.2).
//!
//! The training BatchNorm cases create fresh running statistics on every call, so the in-place
//! update is invisible to finite differences; its values are checked separately against torch
//! (tests/all/ops_norm_pool.rs, fixture `tests/fixtures/norm/batchnorm_running.safetensors`).

use super::{case, input, Domain, OpCase};
use crate::tensor::norm_pool::norm::RunningStats;
use crate::tensor::{lit, Float, Tensor};

/// The fixed running statistics of the `batch_norm2d_eval` case (same values in
/// `tests/reference/norm_pool_cases.py`).
pub fn eval_running_stats<T: Float>() -> RunningStats<T> {
    let t = |v: [f64; 3]| Tensor::new(&[3], v.iter().map(|&x| lit(x)).collect());
    RunningStats {
        mean: t([0.25, -0.5, 0.125]),
        var: t([0.5, 1.5, 2.25]),
    }
}

/// The cases of this family, in a fixed order.
pub fn cases<T: Float>() -> Vec<OpCase<T>> {
    let any = |s: &[usize]| input(Domain::Any, s);
    vec![
        // Normalisation.
        case(
            "batch_norm2d_train",
            vec![any(&[2, 3, 4, 5]), any(&[3]), any(&[3])],
            |x| x[0].batch_norm_train(Some(&x[1]), Some(&x[2]), &mut RunningStats::new(3)),
        ),
        case(
            "batch_norm3d_train",
            vec![any(&[2, 3, 2, 3, 4]), any(&[3]), any(&[3])],
            |x| x[0].batch_norm_train(Some(&x[1]), Some(&x[2]), &mut RunningStats::new(3)),
        ),
        case(
            "batch_norm2d_eval",
            vec![any(&[2, 3, 4, 5]), any(&[3]), any(&[3])],
            |x| x[0].batch_norm_eval(Some(&x[1]), Some(&x[2]), &eval_running_stats()),
        ),
        case("instance_norm2d", vec![any(&[2, 3, 4, 5])], |x| {
            x[0].instance_norm2d(None, None)
        }),
        case(
            "instance_norm2d_affine",
            vec![any(&[2, 3, 4, 5]), any(&[3]), any(&[3])],
            |x| x[0].instance_norm2d(Some(&x[1]), Some(&x[2])),
        ),
        case(
            "layer_norm_with_bias",
            vec![any(&[2, 4, 3, 5]), any(&[4]), any(&[4])],
            |x| x[0].channel_layer_norm(&x[1], &x[2]),
        ),
        case(
            "layer_norm_bias_free",
            vec![any(&[2, 4, 3, 5]), any(&[4])],
            |x| x[0].channel_layer_norm_bias_free(&x[1]),
        ),
        // Pooling.
        case("avg_pool2d_3x3_s2_p1", vec![any(&[2, 3, 7, 6])], |x| {
            x[0].avg_pool2d([3, 3], [2, 2], [1, 1])
        }),
        case("avg_pool2d_1x2", vec![any(&[2, 3, 4, 7])], |x| {
            x[0].avg_pool2d([1, 2], [1, 2], [0, 0])
        }),
        case("avg_pool3d_2x2x2", vec![any(&[1, 2, 4, 5, 6])], |x| {
            x[0].avg_pool3d([2, 2, 2], [2, 2, 2], [0, 0, 0])
        }),
        case("max_pool2d_2x2_s2", vec![any(&[2, 3, 6, 7])], |x| {
            x[0].max_pool2d([2, 2], [2, 2], [0, 0])
        }),
        case("max_pool2d_3x3_s2_p1", vec![any(&[2, 3, 7, 6])], |x| {
            x[0].max_pool2d([3, 3], [2, 2], [1, 1])
        }),
        case("adaptive_avg_pool2d", vec![any(&[2, 2, 7, 10])], |x| {
            x[0].adaptive_avg_pool2d([3, 4])
        }),
    ]
}

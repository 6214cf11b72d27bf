//! Cases for the sampling ops (issue 3): bilinear and nearest resizing, the 1-D linear sampler,
//! the 3×3 unfold, ReLU6, the softmax over the disparity axis and the two stereo cost volumes.
//!
//! Ops with kinks at integers (the sampler's coordinates, ReLU6's input) take an `Any` input `x`
//! and use `base + 0.5 + 0.4·tanh(x)` (`fractional`): a fixed integer `base` per element plus a
//! fractional part in `(0.114, 0.886)`, so finite differences never cross a kink.
//! `tests/reference/sampling_cases.py` applies the same transform to the same inputs.

use super::{case, input, Domain, OpCase};
use crate::autograd::Var;
use crate::tensor::{lit, Float, Tensor};

/// `base + 0.5 + 0.4·tanh(x)`, computed as `((tanh(x)·0.4) + 0.5) + base` (the torch mirror
/// uses the same order), with `bases[i]` the integer part of element `i`.
fn fractional<T: Float>(x: &Var<T>, bases: &Tensor<T>) -> Var<T> {
    x.tanh()
        .mul_scalar(lit(0.4))
        .add_scalar(lit(0.5))
        .add(&Var::constant(bases.clone()))
}

/// Integer bases `(i·step mod modulus) + offset` for `n` elements, as a tensor of `shape`.
fn bases<T: Float>(shape: &[usize], step: usize, modulus: usize, offset: i64) -> Tensor<T> {
    Tensor::from_fn(
        shape,
        |i| lit(((i * step % modulus) as i64 + offset) as f64),
    )
}

/// The cases of the sampling family, in a fixed order (mirrored by `sampling_cases.py`).
pub fn cases<T: Float>() -> Vec<OpCase<T>> {
    let any = |s: &[usize]| input(Domain::Any, s);
    // Sampler coordinates: bases in -2..=6 on lanes of length L = 6 (-2..=8 for L = 7) reach
    // both zero-padded ends (-2 and L: no tap inside; -1 and L-1: one tap inside).
    let lane_bases = bases::<T>(&[3, 5], 5, 9, -2);
    let flat_bases = bases::<T>(&[4, 3], 4, 11, -2);
    // ReLU6 inputs: bases in -3..=8, so values spread over (-3, 9) and stay away from 0 and 6.
    let relu6_bases = bases::<T>(&[4, 6], 7, 12, -3);
    vec![
        case("bilinear_align_up", vec![any(&[1, 2, 3, 4])], |x| {
            x[0].interpolate_bilinear(5, 7, true)
        }),
        case("bilinear_align_down", vec![any(&[1, 2, 7, 9])], |x| {
            x[0].interpolate_bilinear(4, 5, true)
        }),
        case("bilinear_up", vec![any(&[1, 2, 3, 4])], |x| {
            x[0].interpolate_bilinear(7, 6, false)
        }),
        case("bilinear_down", vec![any(&[2, 1, 8, 9])], |x| {
            x[0].interpolate_bilinear(3, 4, false)
        }),
        case("bilinear_x2", vec![any(&[1, 2, 3, 4])], |x| {
            x[0].upsample_bilinear(2, false)
        }),
        case("nearest_x2", vec![any(&[1, 2, 3, 4])], |x| {
            x[0].upsample_nearest(2)
        }),
        case("nearest_resize", vec![any(&[1, 2, 5, 4])], |x| {
            x[0].interpolate_nearest(3, 7)
        }),
        case(
            "linear_sample_1d",
            vec![any(&[3, 2, 6]), any(&[3, 5])],
            move |x| x[0].linear_sample_1d(&fractional(&x[1], &lane_bases)),
        ),
        case(
            "linear_sample_1d_flat",
            vec![any(&[4, 7]), any(&[4, 3])],
            move |x| x[0].linear_sample_1d(&fractional(&x[1], &flat_bases)),
        ),
        case("unfold3x3", vec![any(&[2, 2, 3, 4])], |x| x[0].unfold3x3()),
        case("relu6", vec![any(&[4, 6])], move |x| {
            fractional(&x[0], &relu6_bases).relu6()
        }),
        case("softmax_disparity", vec![any(&[1, 2, 5, 3, 4])], |x| {
            x[0].softmax(2)
        }),
        case("softmax_strided", vec![any(&[1, 2, 5, 3, 4])], |x| {
            x[0].softmax_strided(2)
        }),
        case(
            "gwc_volume",
            vec![any(&[2, 8, 3, 7]), any(&[2, 8, 3, 7])],
            |x| x[0].gwc_volume(&x[1], 4, 5),
        ),
        case(
            "all_pairs_correlation",
            vec![any(&[2, 6, 3, 5]), any(&[2, 6, 3, 4])],
            |x| x[0].all_pairs_correlation(&x[1]),
        ),
    ]
}

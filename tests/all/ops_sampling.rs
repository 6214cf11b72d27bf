//! The sampling ops (`check::cases::sampling`): each against finite differences and against
//! torch, plus bit-identical results for one and two threads on instances large enough to take
//! the parallel paths.

use crate::common;

use common::{assert_deterministic, forward_backward_bits};

op_case_tests!(dmio::check::cases::sampling::cases;
    bilinear_align_up, bilinear_align_down, bilinear_up, bilinear_down, bilinear_x2,
    nearest_x2, nearest_resize, linear_sample_1d, linear_sample_1d_flat, unfold3x3, relu6,
    softmax_disparity, softmax_strided, gwc_volume, all_pairs_correlation,
);

#[test]
fn bilinear_is_deterministic_across_thread_counts() {
    for align in [true, false] {
        assert_deterministic("bilinear up", &[&[2, 8, 40, 48]], |x| {
            x[0].interpolate_bilinear(97, 131, align)
        });
        assert_deterministic("bilinear down", &[&[1, 4, 160, 200]], |x| {
            x[0].interpolate_bilinear(61, 77, align)
        });
    }
}

#[test]
fn nearest_unfold_and_relu6_are_deterministic_across_thread_counts() {
    assert_deterministic("nearest", &[&[2, 9, 40, 48]], |x| {
        x[0].interpolate_nearest(97, 131)
    });
    assert_deterministic("unfold3x3", &[&[2, 8, 40, 56]], |x| x[0].unfold3x3());
    assert_deterministic("relu6", &[&[2, 8, 40, 56]], |x| {
        x[0].mul_scalar(4.0).relu6()
    });
}

#[test]
fn linear_sampler_is_deterministic_across_thread_counts() {
    // 2000 pixels × 8 channels of 48 disparities, 9 taps each; coordinates spread over [-3, 51).
    assert_deterministic("linear_sample_1d", &[&[2000, 8, 48], &[2000, 9]], |x| {
        let p = x[1].mul_scalar(13.5).add_scalar(24.0);
        x[0].linear_sample_1d(&p)
    });
}

#[test]
fn volumes_are_deterministic_across_thread_counts() {
    assert_deterministic("gwc_volume", &[&[2, 16, 20, 64], &[2, 16, 20, 64]], |x| {
        x[0].gwc_volume(&x[1], 4, 24)
    });
    assert_deterministic(
        "all_pairs_correlation",
        &[&[2, 32, 20, 64], &[2, 32, 20, 64]],
        |x| x[0].all_pairs_correlation(&x[1]),
    );
}

#[test]
fn strided_softmax_is_deterministic_and_matches_the_generic_softmax() {
    let shape: &[usize] = &[1, 1, 48, 40, 92];
    assert_deterministic("softmax_strided", &[shape], |x| x[0].softmax_strided(2));
    let strided = forward_backward_bits(&[shape], &|x| x[0].softmax_strided(2));
    let generic = forward_backward_bits(&[shape], &|x| x[0].softmax(2));
    assert!(
        strided == generic,
        "softmax_strided differs from softmax in some bit"
    );
}

//! Cases for the masked losses of `layers::loss` (issue 4; spec §17). The prediction is the only
//! input: the ground truth is data (no gradient), so it and the mask are fixed patterns,
//! [`loss_target`] and [`loss_mask`], mirrored in `tests/reference/loss_cases.py`.

use super::{case, input, Domain, OpCase};
use crate::autograd::Var;
use crate::layers::loss::{
    l1_masked, smooth_l1_masked, soft_cross_entropy_masked, ssim_loss_masked,
};
use crate::tensor::{lit, Float, Tensor};

/// The validity pattern of the loss cases: pixel `i` (flat index) is valid unless
/// `(7·i + 3) mod 5 = 0`, so a fifth of the pixels, spread over the map, are invalid.
pub fn loss_mask<T: Float>(shape: &[usize]) -> Tensor<T> {
    Tensor::from_fn(shape, |i| match (7 * i + 3) % 5 {
        0 => T::zero(),
        _ => T::one(),
    })
}

/// The ground truth of the loss cases: `((37·i) mod 101)/25 − 2` at flat index `i`, in `[-2, 2)`.
pub fn loss_target<T: Float>(shape: &[usize]) -> Tensor<T> {
    Tensor::from_fn(shape, |i| lit(((37 * i) % 101) as f64 / 25.0 - 2.0))
}

/// The allowed classes of the cross-entropy case: flat index `i` is allowed unless
/// `(3·i + 1) mod 4 = 0`, so every row of at least 4 classes keeps three of each four.
pub fn allowed_classes<T: Float>(shape: &[usize]) -> Tensor<T> {
    Tensor::from_fn(shape, |i| match (3 * i + 1) % 4 {
        0 => T::zero(),
        _ => T::one(),
    })
}

/// The target weights of the cross-entropy case: `((5·i) mod 7 + 1)/8` at flat index `i`
/// (also at disallowed classes, which must not reach the loss).
pub fn class_targets<T: Float>(shape: &[usize]) -> Tensor<T> {
    Tensor::from_fn(shape, |i| lit(((5 * i) % 7 + 1) as f64 / 8.0))
}

/// The cases of this family, in a fixed order.
pub fn cases<T: Float>() -> Vec<OpCase<T>> {
    let any = |s: &[usize]| input(Domain::Any, s);
    let map: &[usize] = &[2, 1, 5, 6];
    let big: &[usize] = &[2, 1, 12, 13];
    let rows: &[usize] = &[7, 6];
    vec![
        case("smooth_l1_masked", vec![any(map)], |x| {
            smooth_l1_masked(&x[0], &loss_target(x[0].shape()), &loss_mask(x[0].shape()))
        }),
        case("l1_masked", vec![any(map)], |x| {
            l1_masked(&x[0], &loss_target(x[0].shape()), &loss_mask(x[0].shape()))
        }),
        // The stop-gradient substitution of the prediction into the invalid ground truth is a
        // dependence finite differences would see and the tape (by design) does not; so the
        // prediction at invalid pixels is held fixed (`0.5·target`) and only valid pixels vary.
        case("ssim_masked", vec![any(big)], |x| {
            let (gt, mask) = (loss_target(x[0].shape()), loss_mask(x[0].shape()));
            let held = gt.zip_same(&mask, "ssim_masked", |g, m| (T::one() - m) * g * lit(0.5));
            let pred = x[0]
                .mul(&Var::constant(mask.clone()))
                .add(&Var::constant(held));
            ssim_loss_masked(&pred, &gt, &mask, 4.0)
        }),
        case(
            "soft_cross_entropy_masked",
            vec![input(Domain::Wide, rows)],
            |x| {
                let shape = x[0].shape();
                let (allowed, target) = (allowed_classes(shape), class_targets(shape));
                soft_cross_entropy_masked(&x[0], &allowed, &target, &loss_mask(&shape[..1]))
            },
        ),
    ]
}

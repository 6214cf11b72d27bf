//! The foundation ops (`check::cases::basic`): each against finite differences and against torch.

use dmio::autograd::Tape;
use dmio::tensor::Tensor;

op_case_tests!(dmio::check::cases::basic::cases;
    add, add_broadcast, sub_broadcast, mul_broadcast, mul_scalar_tensor, div_broadcast,
    mul_self, neg, add_scalar, mul_scalar, exp, log, sqrt, pow, abs, clamp,
    matmul_2d, matmul_batched, matmul_broadcast, matmul_vector_like,
    sum_axis, sum_axes_keepdim, sum_all, mean_axes, mean_keepdim, max_axis, max_axes_keepdim,
    softmax_last, softmax_middle, log_softmax_last, log_softmax_first,
    reshape, permute, transpose, concat, split, narrow, pad, index_select, gather,
    relu, leaky_relu, sigmoid, tanh, gelu, softplus, softplus_wide, sigmoid_wide,
    smish, smish_wide,
);

/// NaN propagates through the activations that clamp and through `max`, as in torch
/// (`torch.relu(nan)`, `F.relu6(nan)`, `clamp(nan)` and `max` of a row with a NaN are NaN), so a
/// NaN input shows in the loss instead of being silently turned into a number.
#[test]
fn nan_propagates_through_relu_relu6_clamp_and_max() {
    let tape = Tape::<f32>::new();
    let x = tape.leaf(Tensor::new(&[1, 3], vec![1.0, f32::NAN, 2.0]));
    for (name, y) in [
        ("relu", x.relu()),
        ("relu6", x.relu6()),
        ("clamp", x.clamp(0.0, 1.5)),
    ] {
        assert!(y.value().data()[1].is_nan(), "{name}(NaN) is not NaN");
        assert!(!y.value().data()[0].is_nan(), "{name}(1) is NaN");
    }
    assert!(x.max(&[1], false).value().data()[0].is_nan());
}

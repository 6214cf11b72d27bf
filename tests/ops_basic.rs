//! The foundation ops (`check::cases::basic`): each against finite differences and against torch.

mod common;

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

//! Cases for the foundation ops (issue 2): arithmetic, pointwise maths, matmul, reductions,
//! softmax, rearrangements and activations.

use super::{case, input, Domain, OpCase};
use crate::autograd::Var;
use crate::tensor::{lit, Float};

/// The cases of the foundation ops: arithmetic, pointwise maths, matmul, reductions, softmax,
/// rearrangements and activations.
pub fn cases<T: Float>() -> Vec<OpCase<T>> {
    use Domain::*;
    let any = |s: &[usize]| input(Any, s);
    let pos = |s: &[usize]| input(Positive, s);
    let half: T = lit(0.5);
    vec![
        // Broadcasting arithmetic (fixed shapes; proptest draws more in tests/).
        case("add", vec![any(&[2, 3, 4]), any(&[2, 3, 4])], |x| {
            x[0].add(&x[1])
        }),
        case("add_broadcast", vec![any(&[2, 1, 4]), any(&[3, 1])], |x| {
            x[0].add(&x[1])
        }),
        case("sub_broadcast", vec![any(&[3]), any(&[2, 1, 3])], |x| {
            x[0].sub(&x[1])
        }),
        case(
            "mul_broadcast",
            vec![any(&[4, 1, 5]), any(&[1, 3, 1])],
            |x| x[0].mul(&x[1]),
        ),
        case("mul_scalar_tensor", vec![any(&[2, 3]), any(&[])], |x| {
            x[0].mul(&x[1])
        }),
        case("div_broadcast", vec![any(&[2, 3, 4]), pos(&[3, 1])], |x| {
            x[0].div(&x[1])
        }),
        case("mul_self", vec![any(&[3, 4])], |x| x[0].mul(&x[0])),
        case("neg", vec![any(&[2, 5])], |x| x[0].neg()),
        case("add_scalar", vec![any(&[2, 5])], |x| {
            x[0].add_scalar(lit(1.5))
        }),
        case("mul_scalar", vec![any(&[2, 5])], |x| {
            x[0].mul_scalar(lit(-0.75))
        }),
        // Pointwise maths.
        case("exp", vec![any(&[3, 4])], |x| x[0].exp()),
        case("log", vec![pos(&[3, 4])], |x| x[0].log()),
        case("sqrt", vec![pos(&[3, 4])], |x| x[0].sqrt()),
        case("pow", vec![pos(&[3, 4])], |x| x[0].powf(lit(2.5))),
        case("abs", vec![input(AwayFromZero, &[3, 4])], |x| x[0].abs()),
        case("clamp", vec![input(AwayFromHalf, &[4, 5])], move |x| {
            x[0].clamp(-half, half)
        }),
        // Matrix products.
        case("matmul_2d", vec![any(&[5, 7]), any(&[7, 3])], |x| {
            x[0].matmul(&x[1])
        }),
        case(
            "matmul_batched",
            vec![any(&[2, 4, 3]), any(&[2, 3, 5])],
            |x| x[0].matmul(&x[1]),
        ),
        case(
            "matmul_broadcast",
            vec![any(&[3, 1, 4, 2]), any(&[2, 2, 3])],
            |x| x[0].matmul(&x[1]),
        ),
        case(
            "matmul_vector_like",
            vec![any(&[1, 6]), any(&[6, 1])],
            |x| x[0].matmul(&x[1]),
        ),
        // Reductions.
        case("sum_axis", vec![any(&[3, 4, 5])], |x| x[0].sum(&[1], false)),
        case("sum_axes_keepdim", vec![any(&[2, 3, 4, 5])], |x| {
            x[0].sum(&[0, 2], true)
        }),
        case("sum_all", vec![any(&[3, 4])], |x| x[0].sum_all()),
        case("mean_axes", vec![any(&[2, 3, 4])], |x| {
            x[0].mean(&[-1, 0], false)
        }),
        case("mean_keepdim", vec![any(&[2, 3, 4])], |x| {
            x[0].mean(&[1], true)
        }),
        case("max_axis", vec![any(&[3, 5, 4])], |x| x[0].max(&[1], false)),
        case("max_axes_keepdim", vec![any(&[2, 3, 4])], |x| {
            x[0].max(&[0, 2], true)
        }),
        // Softmax.
        case("softmax_last", vec![any(&[3, 5])], |x| x[0].softmax(-1)),
        case("softmax_middle", vec![any(&[2, 4, 3])], |x| x[0].softmax(1)),
        case("log_softmax_last", vec![any(&[3, 5])], |x| {
            x[0].log_softmax(-1)
        }),
        case("log_softmax_first", vec![any(&[4, 3])], |x| {
            x[0].log_softmax(0)
        }),
        // Rearrangements.
        case("reshape", vec![any(&[2, 3, 4])], |x| {
            x[0].reshape(&[4, 6]).mul(&x[0].reshape(&[4, 6]))
        }),
        case("permute", vec![any(&[2, 3, 4])], |x| {
            x[0].permute(&[2, 0, 1])
        }),
        case("transpose", vec![any(&[3, 5])], |x| x[0].transpose(0, 1)),
        case(
            "concat",
            vec![any(&[2, 3]), any(&[2, 1]), any(&[2, 4])],
            |x| Var::concat(&[&x[0], &x[1], &x[2]], 1),
        ),
        case("split", vec![any(&[5, 3])], |x| {
            let parts = x[0].split(&[2, 3], 0);
            parts[0].sum(&[0], false).mul(&parts[1].sum(&[0], false))
        }),
        case("narrow", vec![any(&[4, 6])], |x| x[0].narrow(1, 2, 3)),
        case("pad", vec![any(&[2, 3, 4])], |x| {
            x[0].pad(&[(0, 0), (1, 2), (2, 1)], lit(0.25))
        }),
        case("index_select", vec![any(&[4, 3])], |x| {
            x[0].index_select(0, &[3, 0, 3, 1])
        }),
        case("gather", vec![any(&[3, 4])], |x| {
            x[0].gather(1, &[0, 3, 3, 1, 2, 2, 0, 0, 1], &[3, 3])
        }),
        // Activations.
        case("relu", vec![input(AwayFromZero, &[3, 4])], |x| x[0].relu()),
        case("leaky_relu", vec![input(AwayFromZero, &[3, 4])], |x| {
            x[0].leaky_relu(lit(0.01))
        }),
        case("sigmoid", vec![any(&[3, 4])], |x| x[0].sigmoid()),
        case("tanh", vec![any(&[3, 4])], |x| x[0].tanh()),
        case("gelu", vec![any(&[3, 4])], |x| x[0].gelu()),
        case("softplus", vec![any(&[3, 4])], |x| x[0].softplus()),
        case("softplus_wide", vec![input(Wide, &[4, 5])], |x| {
            x[0].softplus()
        }),
        case("sigmoid_wide", vec![input(Wide, &[4, 5])], |x| {
            x[0].sigmoid()
        }),
        case("smish", vec![any(&[3, 4])], |x| x[0].smish()),
        case("smish_wide", vec![input(Wide, &[4, 5])], |x| x[0].smish()),
    ]
}

//! Cases for the convolution ops (issue 3): `conv2d`, `conv3d`, `conv_transpose2d`,
//! `conv_transpose3d` over strides, padding, dilation, groups and output padding (spec §1.2).
//! Inputs are `x`, `weight` and, where present, `bias`; the arguments are baked into each case.

use super::{case, input, Domain, OpCase};
use crate::autograd::Var;
use crate::tensor::conv::ConvArgs;
use crate::tensor::Float;

/// The bias input of `x`, if the case has one.
fn bias<T: Float>(x: &[Var<T>]) -> Option<&Var<T>> {
    x.get(2)
}

/// The cases of the convolution ops, in a fixed order.
pub fn cases<T: Float>() -> Vec<OpCase<T>> {
    let any = |s: &[usize]| input(Domain::Any, s);
    let a2 = ConvArgs::<2>::new;
    let a3 = ConvArgs::<3>::new;
    vec![
        case(
            "conv2d_3x3_pad1_bias",
            vec![any(&[2, 3, 5, 6]), any(&[4, 3, 3, 3]), any(&[4])],
            move |x| x[0].conv2d(&x[1], bias(x), a2().padding(1)),
        ),
        case(
            "conv2d_stride2",
            vec![any(&[1, 3, 7, 6]), any(&[4, 3, 3, 3])],
            move |x| x[0].conv2d(&x[1], None, a2().stride(2).padding(1)),
        ),
        case(
            "conv2d_dilation2",
            vec![any(&[1, 2, 7, 8]), any(&[3, 2, 3, 3]), any(&[3])],
            move |x| x[0].conv2d(&x[1], bias(x), a2().padding(1).dilation(2)),
        ),
        case(
            "conv2d_groups2",
            vec![any(&[2, 4, 5, 6]), any(&[4, 2, 3, 2]), any(&[4])],
            move |x| x[0].conv2d(&x[1], bias(x), a2().padding(1).groups(2)),
        ),
        case(
            "conv2d_depthwise",
            vec![any(&[1, 4, 6, 5]), any(&[4, 1, 3, 3]), any(&[4])],
            move |x| x[0].conv2d(&x[1], bias(x), a2().padding(1).groups(4)),
        ),
        case(
            "conv2d_1x1",
            vec![any(&[2, 3, 5, 6]), any(&[4, 3, 1, 1]), any(&[4])],
            move |x| x[0].conv2d(&x[1], bias(x), a2()),
        ),
        case(
            "conv3d_3x3x3_pad1",
            vec![any(&[1, 2, 4, 5, 6]), any(&[3, 2, 3, 3, 3]), any(&[3])],
            move |x| x[0].conv3d(&x[1], bias(x), a3().padding(1)),
        ),
        case(
            "conv3d_stride2",
            vec![any(&[1, 2, 5, 5, 6]), any(&[2, 2, 3, 3, 3])],
            move |x| x[0].conv3d(&x[1], None, a3().stride(2).padding(1)),
        ),
        case(
            "conv_transpose2d_4x4_s2_p1",
            vec![any(&[2, 3, 3, 4]), any(&[3, 2, 4, 4]), any(&[2])],
            move |x| x[0].conv_transpose2d(&x[1], bias(x), a2().stride(2).padding(1)),
        ),
        case(
            "conv_transpose2d_output_padding",
            vec![any(&[1, 2, 3, 4]), any(&[2, 3, 3, 3]), any(&[3])],
            move |x| {
                x[0].conv_transpose2d(&x[1], bias(x), a2().stride(2).padding(1).output_padding(1))
            },
        ),
        case(
            "conv_transpose3d_4x4x4_s2_p1",
            vec![any(&[1, 2, 2, 3, 3]), any(&[2, 2, 4, 4, 4]), any(&[2])],
            move |x| x[0].conv_transpose3d(&x[1], bias(x), a3().stride(2).padding(1)),
        ),
        // 64 channels in and out: the Winograd path (`tensor::conv::winograd`), with partial
        // 2×2 tiles at the bottom and right edges.
        case(
            "conv2d_3x3_winograd",
            vec![any(&[1, 64, 3, 5]), any(&[64, 64, 3, 3]), any(&[64])],
            move |x| x[0].conv2d(&x[1], bias(x), a2().padding(1)),
        ),
    ]
}

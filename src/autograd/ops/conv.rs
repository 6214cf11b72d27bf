//! Convolutions, normal and transposed, in 2-D and 3-D (spec §1.1–1.2; IGEV `BasicConv`,
//! `Conv2x`, the hourglass of §8.2). All four ops are one N-d op: a 2-D convolution runs as the
//! depth-1 case of the 3-D kernels in `tensor::conv`, viewing `[B, C, H, W]` as `[B, C, 1, H, W]`.
//!
//! For `y = conv(x, w) + b` with upstream gradient `g`:
//! `gx = conv_backward_input(g, w)`, `gw = conv_backward_weight(x, g)`, `gb = Σ_{batch, space} g`.
//! A transposed convolution is the adjoint of the convolution of `ConvGeom::transposed`:
//! `y = conv_backward_input(x, w) + b`, so `gx = conv_forward(g, w)`,
//! `gw = conv_backward_weight(g, x)` (the convolution's input is `g`, its output gradient `x`).

use crate::autograd::Var;
use crate::tensor::conv::{
    add_channel_bias, channel_sums, conv_backward_input, conv_backward_weight, conv_forward,
    ConvArgs, ConvGeom,
};
use crate::tensor::{Float, Tensor};
use std::rc::Rc;

/// Normal or transposed.
#[derive(Clone, Copy, PartialEq, Eq)]
enum Kind {
    Conv,
    Transposed,
}

/// A shape with `4 - ndim + 1` axes of size 1 inserted after the channel axis (a 4-D `[B, C, H,
/// W]` becomes `[B, C, 1, H, W]`), after checking it has `ndim` axes.
fn as_5d(op: &str, what: &str, shape: &[usize], ndim: usize) -> Vec<usize> {
    if shape.len() != ndim {
        panic!("{op}: {what} of shape {shape:?} should have {ndim} dimensions");
    }
    let mut out = shape[..2].to_vec();
    out.extend(std::iter::repeat_n(1, 5 - ndim));
    out.extend(&shape[2..]);
    out
}

impl<T: Float> Var<T> {
    /// The convolution over the last `N` axes (`N` = 2: [`Var::conv2d`], `N` = 3:
    /// [`Var::conv3d`]), for code that is generic over the number of spatial axes.
    pub fn conv_nd<const N: usize>(
        &self,
        weight: &Var<T>,
        bias: Option<&Var<T>>,
        args: ConvArgs<N>,
    ) -> Var<T> {
        let op = format!("conv{N}d");
        convolution(&op, Kind::Conv, N + 2, self, weight, bias, &args.to_3d())
    }

    /// The transposed convolution over the last `N` axes ([`Var::conv_transpose2d`],
    /// [`Var::conv_transpose3d`]).
    pub fn conv_transpose_nd<const N: usize>(
        &self,
        weight: &Var<T>,
        bias: Option<&Var<T>>,
        args: ConvArgs<N>,
    ) -> Var<T> {
        let op = format!("conv_transpose{N}d");
        convolution(
            &op,
            Kind::Transposed,
            N + 2,
            self,
            weight,
            bias,
            &args.to_3d(),
        )
    }

    /// 2-D convolution, `F.conv2d(x, weight, bias, stride, padding, dilation, groups)`:
    /// `x [B, Cin, H, W]`, `weight [Cout, Cin/groups, kH, kW]`, `bias [Cout]` →
    /// `[B, Cout, oH, oW]`, `o = floor((n + 2p − d(k−1) − 1)/s) + 1`.
    pub fn conv2d(&self, weight: &Var<T>, bias: Option<&Var<T>>, args: ConvArgs<2>) -> Var<T> {
        convolution("conv2d", Kind::Conv, 4, self, weight, bias, &args.to_3d())
    }

    /// 3-D convolution, `F.conv3d`: `x [B, Cin, D, H, W]`, `weight [Cout, Cin/groups, kD, kH,
    /// kW]`, `bias [Cout]` → `[B, Cout, oD, oH, oW]`.
    pub fn conv3d(&self, weight: &Var<T>, bias: Option<&Var<T>>, args: ConvArgs<3>) -> Var<T> {
        convolution("conv3d", Kind::Conv, 5, self, weight, bias, &args.to_3d())
    }

    /// 2-D transposed convolution, `F.conv_transpose2d(x, weight, bias, stride, padding,
    /// output_padding, groups, dilation)`: `x [B, Cin, H, W]`, `weight [Cin, Cout/groups, kH,
    /// kW]`, `bias [Cout]` → `[B, Cout, oH, oW]`, `o = (n−1)s − 2p + d(k−1) + output_padding + 1`
    /// (IGEV's k = 4, s = 2, p = 1 doubles the size).
    pub fn conv_transpose2d(
        &self,
        weight: &Var<T>,
        bias: Option<&Var<T>>,
        args: ConvArgs<2>,
    ) -> Var<T> {
        convolution(
            "conv_transpose2d",
            Kind::Transposed,
            4,
            self,
            weight,
            bias,
            &args.to_3d(),
        )
    }

    /// 3-D transposed convolution, `F.conv_transpose3d`: `x [B, Cin, D, H, W]`, `weight [Cin,
    /// Cout/groups, kD, kH, kW]`, `bias [Cout]` → `[B, Cout, oD, oH, oW]`.
    pub fn conv_transpose3d(
        &self,
        weight: &Var<T>,
        bias: Option<&Var<T>>,
        args: ConvArgs<3>,
    ) -> Var<T> {
        convolution(
            "conv_transpose3d",
            Kind::Transposed,
            5,
            self,
            weight,
            bias,
            &args.to_3d(),
        )
    }
}

/// The one convolution op behind the four public ones; `ndim` is the rank of `x` and `w`.
fn convolution<T: Float>(
    op: &str,
    kind: Kind,
    ndim: usize,
    x: &Var<T>,
    w: &Var<T>,
    bias: Option<&Var<T>>,
    args: &ConvArgs<3>,
) -> Var<T> {
    let x5 = as_5d(op, "input", x.shape(), ndim);
    let w5 = as_5d(op, "weight", w.shape(), ndim);
    let geom = match kind {
        Kind::Conv => ConvGeom::conv(op, &x5, &w5, args),
        Kind::Transposed => ConvGeom::transposed(op, &x5, &w5, args),
    };
    // The channels of the result, and its shape with the depth axis dropped again for 2-D.
    let (channels, out5) = match kind {
        Kind::Conv => (geom.cout, geom.y_shape()),
        Kind::Transposed => (geom.cin, geom.x_shape()),
    };
    if let Some(b) = bias {
        if b.shape() != [channels] {
            panic!("{op}: bias of shape {:?} should be [{channels}]", b.shape());
        }
    }
    let out_shape: Vec<usize> = [&out5[..2], &out5[5 - (ndim - 2)..]].concat();
    let (xv, wv) = (x.shared(), w.shared());
    let value = match kind {
        Kind::Conv => conv_forward(&xv, &wv, bias.map(|b| b.value()), &geom),
        Kind::Transposed => {
            let mut y = conv_backward_input(&xv, &wv, &geom);
            if let Some(b) = bias {
                add_channel_bias(&mut y, b.value());
            }
            y
        }
    };
    // Keep only what the backward will read: x for the weight gradient, w for the input's.
    let saved_x: Option<Rc<Tensor<T>>> = w.requires_grad().then_some(xv);
    let saved_w: Option<Rc<Tensor<T>>> = x.requires_grad().then_some(wv);
    let (x_shape, w_shape) = (x.shape().to_vec(), w.shape().to_vec());
    let mut parents = vec![x, w];
    parents.extend(bias);
    Var::from_op(value.reshaped(&out_shape), &parents, move |g, need| {
        let saved = |s: &Option<Rc<Tensor<T>>>| Rc::clone(s.as_ref().expect("saved for backward"));
        let gx = need[0].then(|| {
            let w = saved(&saved_w);
            match kind {
                Kind::Conv => conv_backward_input(g, &w, &geom),
                Kind::Transposed => conv_forward(g, &w, None, &geom),
            }
            .reshaped(&x_shape)
        });
        let gw = need[1].then(|| {
            let x = saved(&saved_x);
            match kind {
                Kind::Conv => conv_backward_weight(&x, g, &geom),
                Kind::Transposed => conv_backward_weight(g, &x, &geom),
            }
            .reshaped(&w_shape)
        });
        let mut grads = vec![gx, gw];
        if need.len() == 3 {
            grads.push(need[2].then(|| channel_sums(g, channels)));
        }
        grads
    })
}

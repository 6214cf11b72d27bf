//! Direct convolution loops: slow, obviously correct, and the reference the property tests hold
//! the im2col + GEMM kernels to. Every function is the one tap loop [`for_each_tap`] with a
//! different multiply-add in its body.

use super::ConvGeom;
use crate::tensor::{Float, Tensor};

/// Calls `f(y_index, x_index, w_index)` for every term of the convolution, in a fixed order:
/// `y[b, co, o] += x[b, ci, i] · w[co, ci − g·Cin/g, t]` for `co` in group `g`, `ci` in the same
/// group, and `i = o·stride − padding + t·dilation` per axis, skipping `i` outside the input
/// (zero padding). Indices are flat row-major offsets into `y`, `x` and `w`.
pub fn for_each_tap(geom: &ConvGeom, mut f: impl FnMut(usize, usize, usize)) {
    let (cig, cog) = (geom.cin_g(), geom.cout_g());
    let [od, oh, ow] = geom.output;
    let [kd, kh, kw] = geom.kernel;
    let [id, ih, iw] = geom.input;
    // The input index along axis `a` read by output `o` and tap `t`, if inside the input.
    let at = |a: usize, o: usize, t: usize| -> Option<usize> {
        let i = (o * geom.stride[a] + t * geom.dilation[a]) as isize - geom.padding[a] as isize;
        (0..geom.input[a] as isize)
            .contains(&i)
            .then_some(i as usize)
    };
    for b in 0..geom.batch {
        for co in 0..geom.cout {
            let g = co / cog;
            for (o0, o1, o2) in grid([od, oh, ow]) {
                let y_index = ((((b * geom.cout + co) * od + o0) * oh + o1) * ow) + o2;
                for cl in 0..cig {
                    let ci = g * cig + cl;
                    for (t0, t1, t2) in grid([kd, kh, kw]) {
                        let (Some(i0), Some(i1), Some(i2)) =
                            (at(0, o0, t0), at(1, o1, t1), at(2, o2, t2))
                        else {
                            continue;
                        };
                        let x_index = ((((b * geom.cin + ci) * id + i0) * ih + i1) * iw) + i2;
                        let w_index = ((((co * cig + cl) * kd + t0) * kh + t1) * kw) + t2;
                        f(y_index, x_index, w_index);
                    }
                }
            }
        }
    }
}

/// All `(i, j, k)` with `i < n[0]`, `j < n[1]`, `k < n[2]`, in row-major order.
fn grid(n: [usize; 3]) -> impl Iterator<Item = (usize, usize, usize)> {
    (0..n[0]).flat_map(move |i| (0..n[1]).flat_map(move |j| (0..n[2]).map(move |k| (i, j, k))))
}

/// `y = conv(x, w) + bias` by direct summation; `y` has shape `geom.y_shape()`.
pub fn conv<T: Float>(
    x: &Tensor<T>,
    w: &Tensor<T>,
    bias: Option<&Tensor<T>>,
    geom: &ConvGeom,
) -> Tensor<T> {
    let mut y = Tensor::zeros(&geom.y_shape());
    let (xd, wd, yd) = (x.data(), w.data(), y.data_mut());
    for_each_tap(geom, |yi, xi, wi| yd[yi] += xd[xi] * wd[wi]);
    if let Some(b) = bias {
        add_bias(&mut y, b);
    }
    y
}

/// `gx = ∂(Σ gy ⊙ conv(x, w))/∂x`: every term sends `gy · w` back to the input it read.
pub fn conv_backward_input<T: Float>(gy: &Tensor<T>, w: &Tensor<T>, geom: &ConvGeom) -> Tensor<T> {
    let mut gx = Tensor::zeros(&geom.x_shape());
    let (gyd, wd, gxd) = (gy.data(), w.data(), gx.data_mut());
    for_each_tap(geom, |yi, xi, wi| gxd[xi] += gyd[yi] * wd[wi]);
    gx
}

/// `gw = ∂(Σ gy ⊙ conv(x, w))/∂w`: every term sends `gy · x` to the weight it used.
pub fn conv_backward_weight<T: Float>(x: &Tensor<T>, gy: &Tensor<T>, geom: &ConvGeom) -> Tensor<T> {
    let mut gw = Tensor::zeros(&geom.w_shape());
    let (xd, gyd, gwd) = (x.data(), gy.data(), gw.data_mut());
    for_each_tap(geom, |yi, xi, wi| gwd[wi] += gyd[yi] * xd[xi]);
    gw
}

/// The transposed convolution of spec §1.2, for the geometry `ConvGeom::transposed`: for every
/// input position `i` (the geometry's output side) and tap `t`, output position
/// `o = i·s − p + t·d` (the geometry's input side) receives `x[i] · W[t]`, summed over input
/// channels, plus `bias`. `w [Cin_T, Cout_T/g, k…]`; the result has shape `geom.x_shape()`.
pub fn conv_transpose<T: Float>(
    x: &Tensor<T>,
    w: &Tensor<T>,
    bias: Option<&Tensor<T>>,
    geom: &ConvGeom,
) -> Tensor<T> {
    let mut out = Tensor::zeros(&geom.x_shape());
    let (xd, wd, od) = (x.data(), w.data(), out.data_mut());
    // The tap loop's `y` side is this op's input and its `x` side this op's output.
    for_each_tap(geom, |in_i, out_o, wi| od[out_o] += xd[in_i] * wd[wi]);
    if let Some(b) = bias {
        add_bias(&mut out, b);
    }
    out
}

/// `y[b, c, …] += bias[c]`.
fn add_bias<T: Float>(y: &mut Tensor<T>, bias: &Tensor<T>) {
    let channels = bias.len();
    let len = y.len() / (y.shape()[0] * channels).max(1);
    for (i, v) in y.data_mut().iter_mut().enumerate() {
        *v += bias.data()[(i / len) % channels];
    }
}

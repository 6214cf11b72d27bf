//! The forward convolution `y[b, g] = W_g · X_col[b, g] + bias`, tile by tile.

use super::im2col::{im2col, TileMap};
use super::{
    check_len, for_each_block, for_each_item, items, tile_len, weight_block, window, winograd,
    ConvGeom,
};
use crate::tensor::gemm::{gemm, MatRef};
use crate::tensor::{Float, Tensor};

/// `y [B, Cout, oD, oH, oW] = conv(x, w) + bias`, `x [B, Cin, D, H, W]`, `w [Cout, Cin/g, k…]`,
/// `bias [Cout]`. The element data must match the geometry (the tensors' own shapes may be the
/// 4-D ones of a 2-D convolution); the result has the 5-D shape `geom.y_shape()`.
///
/// Work items are (sample, group, tile of output positions); each lowers its tile with im2col
/// into its own scratch and multiplies, and the output tiles are copied into `y` in order.
pub fn conv_forward<T: Float>(
    x: &Tensor<T>,
    w: &Tensor<T>,
    bias: Option<&Tensor<T>>,
    geom: &ConvGeom,
) -> Tensor<T> {
    check_len("conv", "input", x, &geom.x_shape());
    check_len("conv", "weight", w, &geom.w_shape());
    if let Some(b) = bias {
        check_len("conv", "bias", b, &[geom.cout]);
    }
    if winograd::applies(geom) {
        return winograd::forward(x, w, bias, geom);
    }
    if window::applies(geom) {
        return window::forward(x, w, bias, geom);
    }
    let (cig, cog, rows) = (geom.cin_g(), geom.cout_g(), geom.col_rows());
    let (nin, nout) = (geom.in_len(), geom.out_len());
    let x_block = |blk: usize| &x.data()[blk * cig * nin..][..cig * nin];
    let bias_of = |blk: usize, co: usize| {
        bias.map_or(T::zero(), |b| b.data()[(blk % geom.groups) * cog + co])
    };
    let mut y = Tensor::zeros(&geom.y_shape());
    if geom.is_pointwise() {
        // X_col is x itself: one GEMM per block, straight into y.
        for_each_block(y.data_mut(), cog * nout, |blk, y_blk, _| {
            let w_g = weight_block(w.data(), geom, blk % geom.groups);
            gemm(
                w_g,
                MatRef::row_major(x_block(blk), cig, nout),
                y_blk,
                false,
            );
            for (co, row) in y_blk.chunks_exact_mut(nout).enumerate() {
                let bv = bias_of(blk, co);
                row.iter_mut().for_each(|v| *v += bv);
            }
        });
        return y;
    }
    let t = tile_len(geom);
    let work = items(geom, 0..geom.batch * geom.groups);
    let y_data = y.data_mut();
    for_each_item(
        &work,
        rows * t,
        cog * t,
        |item, cols, out| {
            let map = TileMap::new(geom, item.p0, item.p1);
            let n = map.n;
            im2col(x_block(item.blk), geom, &map, cols, false);
            let w_g = weight_block(w.data(), geom, item.blk % geom.groups);
            let cols = MatRef::row_major(&cols[..rows * n], rows, n);
            gemm(w_g, cols, &mut out[..cog * n], false);
        },
        |wave, outs| {
            for (item, out) in wave.iter().zip(outs.chunks(cog * t)) {
                let n = item.p1 - item.p0;
                let y_blk = &mut y_data[item.blk * cog * nout..][..cog * nout];
                for (co, (dst, src)) in y_blk
                    .chunks_exact_mut(nout)
                    .zip(out.chunks_exact(n))
                    .enumerate()
                {
                    let bv = bias_of(item.blk, co);
                    let dst = &mut dst[item.p0..item.p1];
                    dst.iter_mut().zip(src).for_each(|(d, &s)| *d = s + bv);
                }
            }
        },
    );
    y
}

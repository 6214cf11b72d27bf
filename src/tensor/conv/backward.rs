//! The two gradients of a convolution that need the im2col lowering: input (also the forward
//! of a transposed convolution) and weight.

use super::im2col::{col2im, im2col, TileMap};
use super::{
    add_partials, check_len, columns, conv_forward, for_each_block, for_each_item, items, tile_len,
    tiles, weight_block, window, ConvGeom,
};
use crate::tensor::gemm::{gemm, MatRef};
use crate::tensor::{Float, Tensor};

/// `gx [B, Cin, D, H, W]`, the gradient of `Σ gy ⊙ conv(x, w)` with respect to `x` for
/// `gy [B, Cout, oD, oH, oW]` (also the forward of the transposed convolution).
///
/// At stride 1 with `p ≤ d(k − 1)` this is the convolution of `gy` by the weight with its taps
/// flipped and its channel axes exchanged, padded by `d(k − 1) − p`: a gather, parallel over
/// output tiles like the forward. Otherwise, per (sample, group) block, `W_gᵀ · gy` tile by tile
/// followed by `col2im` into that block.
pub fn conv_backward_input<T: Float>(gy: &Tensor<T>, w: &Tensor<T>, geom: &ConvGeom) -> Tensor<T> {
    check_len(
        "conv backward_input",
        "output gradient",
        gy,
        &geom.y_shape(),
    );
    check_len("conv backward_input", "weight", w, &geom.w_shape());
    if let Some(adjoint) = adjoint_geom(geom) {
        let y = conv_forward(gy, &flipped_weight(w, geom), None, &adjoint);
        return y.reshaped(&geom.x_shape());
    }
    let (cig, cog, rows) = (geom.cin_g(), geom.cout_g(), geom.col_rows());
    let (nin, nout) = (geom.in_len(), geom.out_len());
    let mut gx = Tensor::zeros(&geom.x_shape());
    for_each_block(gx.data_mut(), cig * nin, |blk, gx_blk, alone| {
        let gy_blk = &gy.data()[blk * cog * nout..][..cog * nout];
        let w_gt = weight_block(w.data(), geom, blk % geom.groups).t();
        if geom.is_pointwise() {
            gemm(w_gt, MatRef::row_major(gy_blk, cog, nout), gx_blk, false);
            return;
        }
        let mut cols = vec![T::zero(); rows * tile_len(geom)];
        for (p0, p1) in tiles(geom) {
            let map = TileMap::new(geom, p0, p1);
            let cols = &mut cols[..rows * map.n];
            gemm(w_gt, columns(gy_blk, cog, nout, p0, p1), cols, false);
            col2im(cols, geom, &map, gx_blk, alone);
        }
    });
    gx
}

/// The convolution `gy → gx` of a stride-1 convolution, if it is one: channels exchanged, the
/// same kernel and dilation, padding `d(k − 1) − p` (which must not be negative).
fn adjoint_geom(geom: &ConvGeom) -> Option<ConvGeom> {
    if geom.stride != [1; 3] || geom.is_pointwise() {
        return None;
    }
    let mut padding = [0; 3];
    for (a, pad) in padding.iter_mut().enumerate() {
        let span = geom.dilation[a] * (geom.kernel[a] - 1);
        *pad = span.checked_sub(geom.padding[a])?;
    }
    Some(ConvGeom {
        cin: geom.cout,
        cout: geom.cin,
        input: geom.output,
        output: geom.input,
        padding,
        ..geom.clone()
    })
}

/// `w'[g·Cin/g + ci, co, t] = w[g·Cout/g + co, ci, taps − 1 − t]`: the weight of
/// [`adjoint_geom`], `[Cin, Cout/g, k…]` (reversing the flat tap index flips every axis).
fn flipped_weight<T: Float>(w: &Tensor<T>, geom: &ConvGeom) -> Tensor<T> {
    let (cig, cog, taps) = (geom.cin_g(), geom.cout_g(), geom.taps());
    let shape = [
        geom.cin,
        cog,
        geom.kernel[0],
        geom.kernel[1],
        geom.kernel[2],
    ];
    let src = w.data();
    Tensor::from_fn(&shape, |i| {
        let (t, co, row) = (i % taps, (i / taps) % cog, i / (taps * cog));
        let (g, ci) = (row / cig, row % cig);
        src[((g * cog + co) * cig + ci) * taps + taps - 1 - t]
    })
}

/// `gw [Cout, Cin/g, kD, kH, kW] = Σ_b gy[b, g] · X_col[b, g]ᵀ`, the gradient of
/// `Σ gy ⊙ conv(x, w)` with respect to `w`. Each work item (group, sample, tile) computes its
/// partial product in parallel; the partials of a group are added into its block of `gw` in
/// item order (samples, then tiles).
pub fn conv_backward_weight<T: Float>(x: &Tensor<T>, gy: &Tensor<T>, geom: &ConvGeom) -> Tensor<T> {
    check_len("conv backward_weight", "input", x, &geom.x_shape());
    check_len(
        "conv backward_weight",
        "output gradient",
        gy,
        &geom.y_shape(),
    );
    if window::applies(geom) {
        return window::backward_weight(x, gy, geom);
    }
    let (cig, cog, rows) = (geom.cin_g(), geom.cout_g(), geom.col_rows());
    let (nin, nout) = (geom.in_len(), geom.out_len());
    let x_block = |blk: usize| &x.data()[blk * cig * nin..][..cig * nin];
    let gy_block = |blk: usize| &gy.data()[blk * cog * nout..][..cog * nout];
    let mut gw = Tensor::zeros(&geom.w_shape());
    if geom.is_pointwise() {
        for_each_block(gw.data_mut(), cog * rows, |gi, gw_g, _| {
            for b in 0..geom.batch {
                let blk = b * geom.groups + gi;
                let x_t = MatRef::row_major(x_block(blk), cig, nin).t();
                gemm(MatRef::row_major(gy_block(blk), cog, nout), x_t, gw_g, true);
            }
        });
        return gw;
    }
    // Group-major, so that each group's partials arrive together and in order.
    let blocks = (0..geom.groups).flat_map(|gi| (0..geom.batch).map(move |b| b * geom.groups + gi));
    let work = items(geom, blocks);
    // The tiles' partial products are summed in f64 (rounded once at the end): a weight gradient
    // is a sum over every output position, often with much cancellation.
    let mut total = vec![0.0_f64; gw.len()];
    for_each_item(
        &work,
        rows * tile_len(geom),
        cog * rows,
        |item, cols, partial| {
            let map = TileMap::new(geom, item.p0, item.p1);
            im2col(x_block(item.blk), geom, &map, cols, false);
            let cols_t = MatRef::row_major(&cols[..rows * map.n], rows, map.n).t();
            let gy_tile = columns(gy_block(item.blk), cog, nout, item.p0, item.p1);
            gemm(gy_tile, cols_t, partial, false);
        },
        |wave, partials| {
            let parts: Vec<_> = wave
                .iter()
                .zip(partials.chunks(cog * rows))
                .map(|(item, partial)| ((item.blk % geom.groups) * cog * rows, partial))
                .collect();
            add_partials(&mut total, &parts);
        },
    );
    gw.data_mut()
        .iter_mut()
        .zip(&total)
        .for_each(|(w, &t)| *w = T::from_f64_lossy(t));
    gw
}

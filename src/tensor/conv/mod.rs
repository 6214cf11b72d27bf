//! Convolution kernels (spec §1.1–1.2, §3, §8): one N-d im2col + GEMM path for 2-D and 3-D,
//! normal and transposed convolutions, with a 2-D convolution as the depth-1 case of a 3-D one.
//!
//! Everything is in terms of a [`ConvGeom`] `y = conv(x, w)`. Per sample `b` and group `g`, with
//! `X_col` the im2col matrix `[Cin/g · taps × positions]` of `x[b, g]` and `W_g` the weight
//! block `[Cout/g × Cin/g · taps]`:
//!
//! * forward ([`conv_forward`]): `y[b, g] = W_g · X_col (+ bias)`;
//! * input gradient ([`conv_backward_input`]): `gx[b, g] = col2im(W_gᵀ · gy[b, g])`;
//! * weight gradient ([`conv_backward_weight`]): `gW_g = Σ_b gy[b, g] · X_colᵀ`;
//! * bias gradient ([`channel_sums`]): `gb[c] = Σ_{b, o} gy[b, c, o]`.
//!
//! **Stride 1** ([`window`]): the im2col matrix is read in place. Each tile of output positions
//! copies the input region it reads into a small zero-padded window, in which every im2col row is
//! a shifted window of the window; forward and weight gradient run on the window directly
//! (`gemm_rows`, `gemm_rows_t`), and the input gradient is again a stride-1 convolution (below).
//! This is most of DMIO's convolutions and spares the `kD·kH·kW`-fold copy; the im2col tiles
//! below serve every other stride.
//!
//! **3×3, stride 1, ≥ 64 channels** ([`winograd`]): the forward (and with it the input gradient,
//! which is again such a convolution) runs Winograd's F(2×2, 3×3), 16 matrix products per 2×2
//! output tile where the window path does 36; the weight gradient stays on the window path.
//!
//! A transposed convolution is the adjoint of a convolution, so its forward is
//! [`conv_backward_input`], its input gradient is [`conv_forward`] and its weight gradient is
//! [`conv_backward_weight`] with the roles of `x` and `gy` exchanged (see `autograd::ops::conv`).
//!
//! **Scratch memory.** `X_col` is never built whole (for the window path's bound see [`window`]). Output positions are cut into tiles of
//! [`tile_len`] positions, `tile = max(TILE_ELEMS / rows, 8·Cout/g, MIN_TILE)` (capped at the
//! output size) with `rows = Cin/g · kD·kH·kW`, and the work items (sample, group, tile) run
//! [`WAVE`] at a time in parallel. One running item holds `rows × tile` column elements
//! (≈ `TILE_ELEMS` = 2^18, 1 MiB in f32, for most layers), one buffer per rayon worker (plus one
//! for any item a worker picks up while waiting inside a nested parallel GEMM). A wave also keeps
//! its `WAVE` results (`Cout/g × tile` output tiles, or `Cout/g × rows` weight-gradient
//! partials) until they are copied out in order. None of this grows with the image. These
//! buffers are per-thread scratch kept between calls (`tensor::scratch`), so a thread holds the
//! largest of each it has needed so far, and repeated calls take no fresh pages. A 1×1×1
//! kernel at stride 1 with no padding needs no columns at all: `X_col` is `x` itself.
//!
//! **Determinism.** Each task writes only its own output tile, partial or block; partials of the
//! weight gradient are added in item order (samples, then tiles) into each element, in `f64`; tile length and
//! wave size depend only on the shapes, never on the thread count. The input gradient of a
//! stride-1 convolution is itself a convolution (of `gy` with the flipped, transposed weight), a
//! gather; otherwise `col2im` adds each tile into the input, one task per input-channel plane —
//! never a parallel scatter. [`naive`] holds the direct loops the property tests compare against.

mod backward;
mod forward;
mod geom;
mod im2col;
pub mod naive;
pub mod window;
pub mod winograd;

pub use backward::{conv_backward_input, conv_backward_weight};
pub use forward::conv_forward;
pub use geom::{Conv2dArgs, Conv3dArgs, ConvArgs, ConvGeom};

use super::gemm::MatRef;
use super::parallel::CHUNK;
use super::scratch::{ScratchVec, Slot};
use super::{Float, Tensor};
use rayon::prelude::*;

/// Budget of im2col elements per tile (columns × rows).
pub const TILE_ELEMS: usize = 1 << 18;
/// Fewest output positions per tile, however many rows the im2col matrix has.
pub const MIN_TILE: usize = 256;
/// Work items run in parallel per wave (a constant: never the thread count).
pub const WAVE: usize = 16;

/// Output positions per im2col tile: a function of the shapes only. At least `8·Cout/g`, so
/// that packing the weight for each tile's GEMM stays a small part of the work.
pub fn tile_len(geom: &ConvGeom) -> usize {
    let t = (TILE_ELEMS / geom.col_rows())
        .max(8 * geom.cout_g())
        .max(MIN_TILE);
    // Whole GEMM panels (32 columns) unless the output is smaller.
    (t / 32 * 32).min(geom.out_len())
}

/// One unit of parallel work: output positions `p0..p1` of block `blk = sample · groups + group`.
#[derive(Clone, Copy, Debug)]
struct Item {
    blk: usize,
    p0: usize,
    p1: usize,
}

/// The tiles `p0..p1` of the output positions of one block, in order.
fn tiles(geom: &ConvGeom) -> impl Iterator<Item = (usize, usize)> {
    let (n, t) = (geom.out_len(), tile_len(geom));
    (0..n).step_by(t).map(move |p0| (p0, (p0 + t).min(n)))
}

/// The work items of the blocks `blocks`, each block's tiles in order.
fn items(geom: &ConvGeom, blocks: impl Iterator<Item = usize>) -> Vec<Item> {
    blocks
        .flat_map(|blk| tiles(geom).map(move |(p0, p1)| Item { blk, p0, p1 }))
        .collect()
}

/// Runs `f(block_index, block)` over consecutive blocks of `len` elements of `out`, in parallel
/// when there is more than one. The flag passed to `f` says whether the block runs alone (and
/// may therefore parallelise inside).
fn for_each_block<T: Float>(out: &mut [T], len: usize, f: impl Fn(usize, &mut [T], bool) + Sync) {
    if len == 0 {
        return;
    }
    if out.len() > len {
        out.par_chunks_mut(len)
            .enumerate()
            .for_each(|(i, blk)| f(i, blk, false));
    } else {
        f(0, out, true);
    }
}

/// Runs `f(item, cols, result)` for every item, [`WAVE`] items at a time in parallel, each with
/// a `cols` scratch of `col_len` elements and its own `result` buffer of `result_len` elements
/// (both per-thread scratch whose contents are left over from earlier calls: `f` must overwrite
/// what it reads of `cols`, and every element of `result` that `collect` reads); then
/// `collect(wave, results)` on the calling thread, waves in order, with the wave's results one
/// after the other in item order.
fn for_each_item<T: Float, I: Sync>(
    items: &[I],
    col_len: usize,
    result_len: usize,
    f: impl Fn(&I, &mut [T], &mut [T]) + Sync,
    mut collect: impl FnMut(&[I], &[T]),
) {
    let mut results = ScratchVec::take(Slot::Results, WAVE.min(items.len()) * result_len);
    for wave in items.chunks(WAVE) {
        let results = results.slice(wave.len() * result_len);
        results
            .par_chunks_mut(result_len)
            .zip(wave)
            .for_each(|(res, item)| with_tile_scratch(col_len, |cols| f(item, cols, res)));
        collect(wave, results);
    }
}

/// Adds each `part` into `total[offset..]`, in `f64`, parts in the given order for every element
/// (so the sums never depend on the thread count); parallel over chunks of `total`.
fn add_partials<T: Float>(total: &mut [f64], parts: &[(usize, &[T])]) {
    total
        .par_chunks_mut(CHUNK)
        .enumerate()
        .for_each(|(c, chunk)| {
            let (lo, hi) = (c * CHUNK, c * CHUNK + chunk.len());
            for &(offset, part) in parts {
                let (a, b) = (offset.max(lo), (offset + part.len()).min(hi));
                for i in a..b {
                    chunk[i - lo] += part[i - offset].to_f64_exact();
                }
            }
        });
}

/// Runs `f` with this thread's tile scratch of `len` elements (see [`ScratchVec`]: the contents
/// are left over from earlier tiles, so `f` must overwrite what it reads, and which buffer a tile
/// gets never affects a result).
fn with_tile_scratch<T: Float>(len: usize, f: impl FnOnce(&mut [T])) {
    f(ScratchVec::take(Slot::Tile, len).slice(len))
}

fn check_len<T: Float>(op: &str, what: &str, t: &Tensor<T>, expected: &[usize]) {
    if t.len() != expected.iter().product::<usize>() {
        panic!(
            "{op}: {what} has shape {:?} but the convolution needs {expected:?}",
            t.shape()
        );
    }
}

/// The weight block of group `gi` as a `Cout/g × Cin/g·taps` matrix.
fn weight_block<'a, T>(w: &'a [T], geom: &ConvGeom, gi: usize) -> MatRef<'a, T> {
    let (cog, rows) = (geom.cout_g(), geom.col_rows());
    MatRef::row_major(&w[gi * cog * rows..][..cog * rows], cog, rows)
}

/// Columns `p0..p1` of a row-major `rows × ld` matrix, without copying.
fn columns<T>(data: &[T], rows: usize, ld: usize, p0: usize, p1: usize) -> MatRef<'_, T> {
    MatRef {
        data: &data[p0..],
        rows,
        cols: p1 - p0,
        row_stride: ld,
        col_stride: 1,
    }
}

/// `s[c] = Σ_b Σ_o g[b, c, o]` for `g [B, C, …]` with `channels = C`: the bias gradient. One task
/// per channel, each adding its samples' `lane_sum`s in order, in `f64` (rounded once).
pub fn channel_sums<T: Float>(g: &Tensor<T>, channels: usize) -> Tensor<T> {
    let batch = g.shape().first().copied().unwrap_or(0);
    if g.ndim() < 2 || g.shape()[1] != channels {
        panic!(
            "channel_sums: gradient of shape {:?} does not have {channels} channels",
            g.shape()
        );
    }
    let len = g.len() / (batch * channels).max(1);
    let sums = (0..channels)
        .into_par_iter()
        .map(|c| {
            let total = (0..batch).fold(0.0, |acc, b| {
                acc + lane_sum(&g.data()[(b * channels + c) * len..][..len])
            });
            T::from_f64_lossy(total)
        })
        .collect();
    Tensor::new(&[channels], sums)
}

/// `Σ v` in `f64` over 8 interleaved lanes (lane `l` sums the `v[i]` with `i ≡ l mod 8` in
/// order), then the lanes in order and the remainder: a fixed association that vectorises,
/// where one running sum would wait on every addition.
fn lane_sum<T: Float>(values: &[T]) -> f64 {
    let mut lanes = [0.0_f64; 8];
    let mut chunks = values.chunks_exact(8);
    for chunk in &mut chunks {
        for (lane, &v) in lanes.iter_mut().zip(chunk) {
            *lane += v.to_f64_exact();
        }
    }
    let rest = chunks
        .remainder()
        .iter()
        .fold(0.0, |a, &v| a + v.to_f64_exact());
    lanes.iter().fold(0.0, |a, &l| a + l) + rest
}

/// Adds `bias[c]` to every element of channel `c` of `y [B, C, …]`.
pub fn add_channel_bias<T: Float>(y: &mut Tensor<T>, bias: &Tensor<T>) {
    let channels = bias.len();
    if y.ndim() < 2 || y.shape()[1] != channels {
        panic!(
            "add_channel_bias: bias {:?} does not match output {:?}",
            bias.shape(),
            y.shape()
        );
    }
    let len = y.len() / (y.shape()[0] * channels).max(1);
    if len == 0 {
        return;
    }
    y.data_mut()
        .par_chunks_mut(len)
        .enumerate()
        .for_each(|(i, row)| {
            let bv = bias.data()[i % channels];
            row.iter_mut().for_each(|v| *v += bv);
        });
}

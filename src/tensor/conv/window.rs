//! Stride-1 convolutions with the im2col matrix read in place.
//!
//! At stride 1 an im2col row needs no copy. Cut the output into tiles of `planes × rows × cols`
//! positions, and lay the part of the input a tile reads out as a zero-padded *window*
//! `[Cin/g, planes_in, rows_in, row_len]` (`planes_in = planes + dD(kD − 1)`, `rows_in = rows +
//! dH(kH − 1)`, `row_len = cols + dW(kW − 1)`). Number the positions of one output plane `pl` of
//! the tile in the window's layout, `q = r·row_len + c`; then the im2col entry of row
//! `(ci, kd, kh, kw)` at position `q` is `window[pl·plane_len + offset(ci, kd, kh, kw) + q]`
//! with `plane_len = rows_in·row_len` and `offset = ci·planes_in·plane_len + kd·dD·plane_len +
//! kh·dH·row_len + kw·dW`: every im2col row is a window of the window, and the products are
//! `gemm_rows` (forward, `W_g · X_col`) and `gemm_rows_t` (weight gradient, `gy · X_colᵀ`), one
//! per output plane of the tile. The positions `c >= cols` of each row (`dW(kW − 1)` of them)
//! are computed and dropped (forward) or multiplied by zeros (weight gradient). Each input value
//! is copied into about `(planes_in/planes)·(rows_in/rows)` windows, where an im2col matrix
//! would hold it `kD·kH·kW` times.
//!
//! **Scratch memory.** One running tile holds its window, `Cin/g·planes_in·rows_in·row_len`
//! elements, plus `Cout/g · rows·row_len` (one plane of its output, or of `gy`) and, for the
//! weight gradient, its `Cout/g × Cin/g·taps` partial. Tiles are at most [`MAX_TILE_COLS`]
//! columns wide, have as many rows as keep `rows·row_len <= TILE_POSITIONS` and as many planes as
//! keep the window within [`WINDOW_ELEMS`] (at least one row and one plane), so none of it grows
//! with the image: the window is at most `max(WINDOW_ELEMS, Cin/g·(1 + dD(kD − 1))·(1 +
//! dH(kH − 1))·(MAX_TILE_COLS + dW(kW − 1)))` elements.
//!
//! **Determinism.** The tiling depends on the shapes only. Each output element is computed by
//! one tile; the weight-gradient partials of a tile are summed plane by plane, and the tiles'
//! partials added in tile order (group, sample, planes, rows, columns), in `f64`, by one thread.

use super::{weight_block, ConvGeom, Float, Tensor};
use crate::tensor::gemm::{gemm_rows, gemm_rows_t, MatRef, Rows};
use crate::tensor::parallel::SharedOut;
use rayon::prelude::*;

/// Widest tile, in output columns.
pub const MAX_TILE_COLS: usize = 256;
/// Target positions per tile (`rows·row_len`), at least one row.
pub const TILE_POSITIONS: usize = 2048;
/// Budget of window elements per tile, at least one row of output.
pub const WINDOW_ELEMS: usize = 1 << 18;
/// Fewest tiles a convolution is cut into when its output allows (for two threads to share).
const MIN_TILES: usize = 8;

/// Elements per 64-byte cache line in the widest element type (`f32`).
const LINE: usize = 16;

/// `n` rounded up to whole cache lines of `f32` (and so of `f64`).
fn aligned(n: usize) -> usize {
    n.next_multiple_of(LINE)
}

/// Whether a convolution takes this path: stride 1 and not a 1×1×1 product (which needs no
/// lowering at all).
pub fn applies(geom: &ConvGeom) -> bool {
    geom.stride == [1; 3] && !geom.is_pointwise()
}

/// How many tiles this path cuts one convolution's output into, `(planes, rows, columns)` bands
/// per (sample, group) block (for tests and diagnostics).
pub fn tile_bands(geom: &ConvGeom) -> [usize; 3] {
    let lay = Layout::new(geom);
    let [od_n, oh_n, ow_n] = geom.output;
    [
        od_n.div_ceil(lay.planes),
        oh_n.div_ceil(lay.rows),
        ow_n.div_ceil(lay.cols),
    ]
}

/// Output planes `od0..od1`, rows `oh0..oh1`, columns `ow0..ow1` of block `blk =
/// sample·groups + group`.
#[derive(Clone, Copy, Debug)]
struct Tile {
    blk: usize,
    od0: usize,
    od1: usize,
    oh0: usize,
    oh1: usize,
    ow0: usize,
    ow1: usize,
}

/// The tile size and the window layout of one convolution (the same for all its tiles).
struct Layout {
    /// Input channels per group, `Cin/g`.
    channels: usize,
    planes: usize,
    rows: usize,
    cols: usize,
    planes_in: usize,
    rows_in: usize,
    row_len: usize,
    /// `offset(ci, kd, kh, kw)` per im2col row, in the weight's order.
    offsets: Vec<usize>,
}

/// `n` cut into `n.div_ceil(most)` nearly equal bands: the band length.
fn balanced(n: usize, most: usize) -> usize {
    n.div_ceil(n.div_ceil(most.clamp(1, n)))
}

impl Layout {
    fn new(geom: &ConvGeom) -> Self {
        let [kd_n, kh_n, kw_n] = geom.kernel;
        let [od_n, oh_n, ow_n] = geom.output;
        let cig = geom.cin_g();
        let span = |a: usize| geom.dilation[a] * (geom.kernel[a] - 1);
        let cols = balanced(ow_n, MAX_TILE_COLS);
        let row_len = cols + span(2);
        let col_tiles = ow_n.div_ceil(cols);
        // Rows: enough positions per GEMM, the window of one plane within budget, and enough
        // tiles for both threads when the output is small.
        let by_positions = TILE_POSITIONS / row_len;
        let by_window = (WINDOW_ELEMS / (cig * (1 + span(0)) * row_len)).saturating_sub(span(1));
        let blocks = geom.batch * geom.groups;
        let by_count = oh_n.div_ceil(MIN_TILES.div_ceil(blocks * od_n * col_tiles));
        let rows = balanced(oh_n, by_positions.min(by_window).min(by_count));
        let rows_in = rows + span(1);
        // Planes: as many as the window budget allows, keeping enough tiles.
        let by_window = (WINDOW_ELEMS / (cig * rows_in * row_len)).saturating_sub(span(0));
        let row_tiles = oh_n.div_ceil(rows);
        let by_count = od_n.div_ceil(MIN_TILES.div_ceil(blocks * row_tiles * col_tiles));
        let planes = balanced(od_n, by_window.min(by_count));
        let planes_in = planes + span(0);
        let plane_len = rows_in * row_len;
        let offsets = (0..cig)
            .flat_map(|ci| (0..kd_n).map(move |kd| (ci, kd)))
            .flat_map(|(ci, kd)| (0..kh_n).map(move |kh| (ci, kd, kh)))
            .flat_map(|(ci, kd, kh)| {
                let row = (ci * planes_in + kd * geom.dilation[0]) * plane_len
                    + kh * geom.dilation[1] * row_len;
                (0..kw_n).map(move |kw| row + kw * geom.dilation[2])
            })
            .collect();
        Self {
            channels: cig,
            planes,
            rows,
            cols,
            planes_in,
            rows_in,
            row_len,
            offsets,
        }
    }

    /// Elements of one input plane of a window, `rows_in·row_len`.
    fn plane_len(&self) -> usize {
        self.rows_in * self.row_len
    }

    /// Elements of one window, `Cin/g·planes_in·rows_in·row_len`.
    fn window_len(&self) -> usize {
        self.channels * self.planes_in * self.plane_len()
    }

    /// The most positions of one plane of a tile, `rows·row_len`.
    fn positions(&self) -> usize {
        self.rows * self.row_len
    }

    /// The tiles of the blocks `blocks`, each block's plane, row and column bands in order.
    fn tiles(&self, geom: &ConvGeom, blocks: impl Iterator<Item = usize>) -> Vec<Tile> {
        let [od_n, oh_n, ow_n] = geom.output;
        let (planes, rows, cols) = (self.planes, self.rows, self.cols);
        let bands = |n: usize, len: usize| (0..n).step_by(len).map(move |a| (a, (a + len).min(n)));
        blocks
            .flat_map(|blk| bands(od_n, planes).map(move |d| (blk, d)))
            .flat_map(|(blk, d)| bands(oh_n, rows).map(move |h| (blk, d, h)))
            .flat_map(|(blk, (od0, od1), (oh0, oh1))| {
                bands(ow_n, cols).map(move |(ow0, ow1)| Tile {
                    blk,
                    od0,
                    od1,
                    oh0,
                    oh1,
                    ow0,
                    ow1,
                })
            })
            .collect()
    }

    /// The positions `q` one plane of a tile computes: up to its last column of its last row.
    fn tile_positions(&self, tile: &Tile) -> usize {
        (tile.oh1 - tile.oh0 - 1) * self.row_len + (tile.ow1 - tile.ow0)
    }

    /// The im2col matrix of output plane `od` of `tile`, read in place from its filled `window`.
    fn im2col<'a, T>(&'a self, window: &'a [T], tile: &Tile, od: usize) -> Rows<'a, T> {
        Rows {
            src: &window[(od - tile.od0) * self.plane_len()..],
            offsets: &self.offsets,
            cols: self.tile_positions(tile),
        }
    }

    /// Fills `window` with the input region `tile` reads from one group's `x [Cin/g, D, H, W]`,
    /// zero where it lies in the padding (or past the input, for rows and columns of a tile at
    /// the edge that no kept position reads).
    fn fill_window<T: Float>(&self, x: &[T], geom: &ConvGeom, tile: &Tile, window: &mut [T]) {
        let [d_n, h_n, w_n] = geom.input;
        let in_len = geom.in_len();
        // Input index `o − p` on axis `a` (`o` already includes the tap), if inside the input.
        let input_at =
            |a: usize, o: usize, n: usize| o.checked_sub(geom.padding[a]).filter(|&i| i < n);
        let (p_w, ow0) = (geom.padding[2], tile.ow0);
        // Window columns `c_lo..c_hi` hold input columns `ow0 + c − pW` inside `0..W`.
        let c_lo = p_w.saturating_sub(ow0).min(self.row_len);
        let c_hi = (w_n + p_w).saturating_sub(ow0).clamp(c_lo, self.row_len);
        let iw0 = ow0 + c_lo - p_w;
        let planes = window[..self.window_len()].chunks_exact_mut(self.plane_len());
        for (plane_index, plane) in planes.enumerate() {
            let (ci, pl) = (plane_index / self.planes_in, plane_index % self.planes_in);
            let Some(id) = input_at(0, tile.od0 + pl, d_n) else {
                plane.fill(T::zero());
                continue;
            };
            for (j, row) in plane.chunks_exact_mut(self.row_len).enumerate() {
                let Some(ih) = input_at(1, tile.oh0 + j, h_n) else {
                    row.fill(T::zero());
                    continue;
                };
                let src = &x[ci * in_len + (id * h_n + ih) * w_n..][..w_n];
                row[..c_lo].fill(T::zero());
                row[c_hi..].fill(T::zero());
                row[c_lo..c_hi].copy_from_slice(&src[iw0..][..c_hi - c_lo]);
            }
        }
    }
}

/// `y [B, Cout, oD, oH, oW] = conv(x, w) + bias` at stride 1 (see [`applies`]): per tile, fill
/// the window, `W_g · X_col` into the tile's scratch, and the kept positions plus the bias into
/// `y`. Tiles run in parallel, each writing only its own output positions.
pub fn forward<T: Float>(
    x: &Tensor<T>,
    w: &Tensor<T>,
    bias: Option<&Tensor<T>>,
    geom: &ConvGeom,
) -> Tensor<T> {
    let lay = Layout::new(geom);
    let (cig, cog) = (geom.cin_g(), geom.cout_g());
    let (nin, nout, [_, oh_n, ow_n]) = (geom.in_len(), geom.out_len(), geom.output);
    let tiles = lay.tiles(geom, 0..geom.batch * geom.groups);
    let mut y = Tensor::<T>::zeros(&geom.y_shape());
    let out = SharedOut::new(y.data_mut());
    let scratch_len = lay.window_len() + cog * lay.positions();
    let run = |tile: &Tile, scratch: &mut [T]| {
        let (window, prod) = scratch.split_at_mut(lay.window_len());
        let gi = tile.blk % geom.groups;
        lay.fill_window(
            &x.data()[tile.blk * cig * nin..][..cig * nin],
            geom,
            tile,
            window,
        );
        let n = lay.tile_positions(tile);
        let prod = &mut prod[..cog * n];
        for od in tile.od0..tile.od1 {
            gemm_rows(
                weight_block(w.data(), geom, gi),
                lay.im2col(window, tile, od),
                prod,
            );
            for (co, row) in prod.chunks_exact(n).enumerate() {
                let bv = bias.map_or(T::zero(), |b| b.data()[gi * cog + co]);
                let channel = (tile.blk * cog + co) * nout + od * oh_n * ow_n;
                for oh in tile.oh0..tile.oh1 {
                    let src = &row[(oh - tile.oh0) * lay.row_len..][..tile.ow1 - tile.ow0];
                    // SAFETY: `channel + oh·oW + ow0 .. + (ow1 − ow0)` lies inside `y` (channel
                    // `co` of block `blk`, plane `od`, row `oh`), and these positions belong to
                    // this tile alone (tiles partition every block's output); `y` stays borrowed
                    // by `out` until the parallel loop below has joined.
                    let dst = unsafe {
                        let start = out.get().add(channel + oh * ow_n + tile.ow0);
                        std::slice::from_raw_parts_mut(start, src.len())
                    };
                    dst.iter_mut().zip(src).for_each(|(d, &v)| *d = v + bv);
                }
            }
        }
    };
    tiles
        .par_iter()
        .for_each(|tile| super::with_tile_scratch(scratch_len, |scratch| run(tile, scratch)));
    y
}

/// `gw [Cout, Cin/g, kD, kH, kW]`, the weight gradient of a stride-1 convolution (see
/// [`applies`]): per tile, fill the window, then for each output plane lay its `gy` out in the
/// same positions (zero at the dropped ones) and add `gy_plane · X_colᵀ` to the tile's partial;
/// the partials are added in tile order in `f64`.
pub fn backward_weight<T: Float>(x: &Tensor<T>, gy: &Tensor<T>, geom: &ConvGeom) -> Tensor<T> {
    let lay = Layout::new(geom);
    let (cig, cog, k) = (geom.cin_g(), geom.cout_g(), geom.col_rows());
    let (nin, nout, [_, oh_n, ow_n]) = (geom.in_len(), geom.out_len(), geom.output);
    // Group-major, so that each group's partials arrive together and in order.
    let blocks = (0..geom.groups).flat_map(|gi| (0..geom.batch).map(move |b| b * geom.groups + gi));
    let tiles = lay.tiles(geom, blocks);
    let mut total = vec![0.0_f64; cog * k * geom.groups];
    super::for_each_item(
        &tiles,
        lay.window_len() + cog * aligned(lay.positions()) + LINE,
        cog * k,
        |tile, scratch, partial| {
            let (window, gy_tile) = scratch.split_at_mut(lay.window_len());
            lay.fill_window(
                &x.data()[tile.blk * cig * nin..][..cig * nin],
                geom,
                tile,
                window,
            );
            // `gy`'s rows start on cache lines, so that half the kernel's loads are aligned.
            let (n, ld) = (lay.tile_positions(tile), aligned(lay.tile_positions(tile)));
            let start = gy_tile.as_ptr().align_offset(64).min(LINE);
            let gy_tile = &mut gy_tile[start..][..cog * ld];
            for od in tile.od0..tile.od1 {
                for (co, row) in gy_tile.chunks_exact_mut(ld).enumerate() {
                    let channel = (tile.blk * cog + co) * nout + od * oh_n * ow_n;
                    row.fill(T::zero());
                    for oh in tile.oh0..tile.oh1 {
                        let dst = &mut row[(oh - tile.oh0) * lay.row_len..][..tile.ow1 - tile.ow0];
                        let src = &gy.data()[channel + oh * ow_n + tile.ow0..][..dst.len()];
                        dst.copy_from_slice(src);
                    }
                }
                let gy_plane = MatRef {
                    row_stride: ld,
                    ..MatRef::row_major(gy_tile, cog, n)
                };
                let first = od == tile.od0;
                gemm_rows_t(gy_plane, lay.im2col(window, tile, od), partial, !first);
            }
        },
        |wave, partials| {
            let parts: Vec<_> = wave
                .iter()
                .zip(partials.chunks(cog * k))
                .map(|(tile, partial)| ((tile.blk % geom.groups) * cog * k, partial))
                .collect();
            super::add_partials(&mut total, &parts);
        },
    );
    Tensor::from_fn(&geom.w_shape(), |i| T::from_f64_lossy(total[i]))
}

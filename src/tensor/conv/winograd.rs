//! Winograd's minimal filtering F(2×2, 3×3) for 2-D 3×3 stride-1 convolutions with many channels
//! (Lavin & Gray, "Fast Algorithms for Convolutional Neural Networks", CVPR 2016).
//!
//! Cut the output of each plane into 2×2 tiles; tile `(ty, tx)` reads the 4×4 input patch `d`
//! at rows `2ty − pH ..+4`, columns `2tx − pW ..+4` (zero outside the input). With
//!
//! ```text
//!      ⎡1  0 −1  0⎤        ⎡1    0    0 ⎤
//! Bᵀ = ⎢0  1  1  0⎥    G = ⎢½    ½    ½ ⎥    Aᵀ = ⎡1  1  1  0⎤
//!      ⎢0 −1  1  0⎥        ⎢½   −½    ½ ⎥         ⎣0  1 −1 −1⎦
//!      ⎣0  1  0 −1⎦        ⎣0    0    1 ⎦
//! ```
//!
//! the tile of output channel `co` is `Y = Aᵀ [Σ_ci (G g[co, ci] Gᵀ) ⊙ (Bᵀ d[ci] B)] A`, exactly
//! the 3×3 correlation in exact arithmetic. For each of the 16 positions `ξ` of the 4×4
//! transformed domain the sum over `ci` is one matrix product, `M_ξ = U_ξ · V_ξ`
//! (`[Cout × Cin] · [Cin × tiles]`): 16 products of `Cin·Cout` per tile where the direct
//! convolution does 36, and the transforms are additions only (plus the halves of `G`, applied
//! once per weight). In `f32` the result differs from the direct sum by a few rounding errors of
//! the largest partial sums (tests: ≤ 1e-5 of the output's scale).
//!
//! The input gradient of such a convolution is again one (`conv_backward_input` flips the
//! kernel), so it takes this path too; the weight gradient stays on the window path.
//!
//! **Scratch memory.** Work items are bands of 2×2 tiles (at most [`BAND_COLS`] tile columns
//! wide) of one plane, `tiles = clamp(ITEM_ELEMS / (16·(Cin + Cout)), 64, 1024)` of them or
//! fewer ([`ITEM_ELEMS`] = 2^20, [`ITEM_TILES`]). A running item holds `16·Cin·tiles`
//! transformed inputs and `16·Cout·tiles` products, at most `max(2^20, 1024·(Cin + Cout))`
//! elements, plus `10·(BAND_COLS + 1)` for its input rows; the transformed weight,
//! `16·Cout·Cin`, is shared by all items. None of it grows with the image.
//!
//! **Determinism.** The tiling depends on the shapes only; each output element is computed by
//! one item, with one fixed sequence of operations.

use super::{ConvGeom, Float, Tensor};
use crate::tensor::gemm::{gemm_packed, MatRef, PackedA};
use crate::tensor::parallel::SharedOut;
use rayon::prelude::*;

/// Fewest input and output channels for this path. Measured here (f32, 2 threads, 64×128
/// output, forward, minimum of 40): 128 channels 6.2 ms against the window path's 8.7, 64
/// channels 2.1 against 2.3, but 32 channels 0.87 against 0.69: with few channels the products
/// are too short for the GEMM kernel and the transforms weigh more.
pub const MIN_CHANNELS: usize = 64;
/// Budget of scratch elements per work item (transformed inputs and products, `16·(Cin + Cout)`
/// per tile); the more tiles share one product, the smaller the part of packing its operands.
pub const ITEM_ELEMS: usize = 1 << 20;
/// Fewest and most 2×2 tiles per work item, whatever the budget says.
pub const ITEM_TILES: (usize, usize) = (64, 1024);
/// Fewest work items a convolution is cut into when its output allows (for two threads).
const MIN_ITEMS: usize = 8;
/// Most tile columns per work item.
pub const BAND_COLS: usize = 64;
/// Positions of the transformed 4×4 domain.
const XI: usize = 16;

/// Whether a convolution takes this path: a 3×3 kernel in `H, W` (depth 1, no depth padding),
/// stride and dilation 1, one group, and at least [`MIN_CHANNELS`] channels in and out.
pub fn applies(geom: &ConvGeom) -> bool {
    geom.kernel == [1, 3, 3]
        && geom.stride == [1; 3]
        && geom.dilation[1..] == [1, 1]
        && geom.padding[0] == 0
        && geom.groups == 1
        && geom.cin >= MIN_CHANNELS
        && geom.cout >= MIN_CHANNELS
}

/// How many bands of tiles this path cuts each output plane into, `(rows, columns)` (for tests).
pub fn bands(geom: &ConvGeom) -> [usize; 2] {
    let planes = geom.batch * geom.output[0];
    let work = items(geom);
    let columns = work.iter().take_while(|item| item.r0 == 0).count();
    [work.len() / planes.max(1) / columns.max(1), columns]
}

/// Tile rows `r0..r1` and tile columns `c0..c1` of plane `plane = sample·D + d`.
#[derive(Clone, Copy, Debug)]
struct Item {
    plane: usize,
    r0: usize,
    r1: usize,
    c0: usize,
    c1: usize,
}

impl Item {
    fn tiles(&self) -> usize {
        (self.r1 - self.r0) * (self.c1 - self.c0)
    }
}

/// `n` cut into `n.div_ceil(most)` nearly equal bands: the band length.
fn balanced(n: usize, most: usize) -> usize {
    n.div_ceil(n.div_ceil(most.clamp(1, n)))
}

/// Tiles per work item: [`ITEM_ELEMS`] over the scratch of one tile, within [`ITEM_TILES`].
fn item_tiles(geom: &ConvGeom) -> usize {
    (ITEM_ELEMS / (XI * (geom.cin + geom.cout))).clamp(ITEM_TILES.0, ITEM_TILES.1)
}

/// The work items of a convolution, plane by plane, row bands then column bands.
fn items(geom: &ConvGeom) -> Vec<Item> {
    let [depth, oh_n, ow_n] = geom.output;
    let (rows, cols) = (oh_n.div_ceil(2), ow_n.div_ceil(2));
    let band_cols = balanced(cols, BAND_COLS);
    let planes = geom.batch * depth;
    let by_count = rows.div_ceil(MIN_ITEMS.div_ceil(planes * cols.div_ceil(band_cols)));
    let band_rows = balanced(rows, (item_tiles(geom) / band_cols).min(by_count));
    let bands = |n: usize, len: usize| (0..n).step_by(len).map(move |a| (a, (a + len).min(n)));
    (0..planes)
        .flat_map(|plane| bands(rows, band_rows).map(move |r| (plane, r)))
        .flat_map(|(plane, (r0, r1))| {
            bands(cols, band_cols).map(move |(c0, c1)| Item {
                plane,
                r0,
                r1,
                c0,
                c1,
            })
        })
        .collect()
}

/// `U_ξ[co, ci] = (G g[co, ci] Gᵀ)_ξ` for `w [Cout, Cin, 1, 3, 3]`: `[16, Cout, Cin]`. Each
/// kernel is transformed by one task, then each `U_ξ` gathered by one.
fn transform_weight<T: Float>(w: &[T], geom: &ConvGeom) -> Vec<T> {
    let pairs = geom.cout * geom.cin;
    let half = T::from_f64_lossy(0.5);
    // `G v` for a 3-vector `v`.
    let g_times = |a: T, b: T, c: T| [a, (a + b + c) * half, (a - b + c) * half, c];
    let mut per_kernel = vec![T::zero(); XI * pairs];
    per_kernel
        .par_chunks_mut(XI)
        .zip(w.par_chunks_exact(9))
        .for_each(|(u, g)| {
            // Columns of `G g` (4 × 3), then each of its rows times `Gᵀ`.
            let cols: [[T; 4]; 3] = std::array::from_fn(|c| g_times(g[c], g[3 + c], g[6 + c]));
            for (i, u_row) in u.chunks_exact_mut(4).enumerate() {
                u_row.copy_from_slice(&g_times(cols[0][i], cols[1][i], cols[2][i]));
            }
        });
    let mut u = vec![T::zero(); XI * pairs];
    u.par_chunks_mut(pairs).enumerate().for_each(|(xi, u_xi)| {
        for (dst, kernel) in u_xi.iter_mut().zip(per_kernel.chunks_exact(XI)) {
            *dst = kernel[xi];
        }
    });
    u
}

/// `dst[c] = a[c] op b[c]` over the shortest of the three.
fn combine<T: Float>(dst: &mut [T], a: &[T], b: &[T], op: impl Fn(T, T) -> T) {
    for ((d, &x), &y) in dst.iter_mut().zip(a).zip(b) {
        *d = op(x, y);
    }
}

/// Input columns `first − pW ..+ out.len()` of `row` (an input row, `None` in the padding)
/// into `out`, zero outside the input.
fn padded_row<T: Float>(row: Option<&[T]>, first: usize, pad: usize, out: &mut [T]) {
    let Some(row) = row else {
        out.fill(T::zero());
        return;
    };
    let lo = pad.saturating_sub(first).min(out.len());
    let hi = (row.len() + pad).saturating_sub(first).clamp(lo, out.len());
    out[..lo].fill(T::zero());
    out[hi..].fill(T::zero());
    out[lo..hi].copy_from_slice(&row[first + lo - pad..][..hi - lo]);
}

/// The transformed inputs `V_ξ[ci, t] = (Bᵀ d[ci, t] B)_ξ` of `item`'s tiles, numbered
/// `t = (ty − r0)·cols + (tx − c0)`, from one plane of `x`, into `v [16, Cin, tiles]`. `rows` is scratch for the
/// item's four input rows split into even and odd columns, and one whole row (`10·(cols + 1)`
/// elements).
fn transform_input<T: Float>(x: &[T], geom: &ConvGeom, item: &Item, v: &mut [T], rows: &mut [T]) {
    let [depth, h_n, w_n] = geom.input;
    let (b, d) = (item.plane / depth, item.plane % depth);
    let (ph, pw) = (geom.padding[1], geom.padding[2]);
    let (cols, tiles) = (item.c1 - item.c0, item.tiles());
    let len = cols + 1;
    let (even, rest) = rows[..10 * len].split_at_mut(4 * len);
    let (odd, whole) = rest.split_at_mut(4 * len);
    for ci in 0..geom.cin {
        let channel = &x[((b * geom.cin + ci) * depth + d) * h_n * w_n..][..h_n * w_n];
        for ty in item.r0..item.r1 {
            // The four input rows of this tile row, columns `2(c0 + c) − pW` (even) and `+ 1`.
            for k in 0..4 {
                let row = (2 * ty + k)
                    .checked_sub(ph)
                    .filter(|&ih| ih < h_n)
                    .map(|ih| &channel[ih * w_n..][..w_n]);
                padded_row(row, 2 * item.c0, pw, whole);
                for (c, pair) in whole.chunks_exact(2).enumerate() {
                    even[k * len + c] = pair[0];
                    odd[k * len + c] = pair[1];
                }
            }
            // Bᵀ d over the rows, in place: row k becomes (d0 − d2, d1 + d2, d2 − d1, d1 − d3).
            for half in [&mut *even, &mut *odd] {
                let (r0, rest) = half.split_at_mut(len);
                let (r1, rest) = rest.split_at_mut(len);
                let (r2, r3) = rest.split_at_mut(len);
                for c in 0..len {
                    let (d0, d1, d2, d3) = (r0[c], r1[c], r2[c], r3[c]);
                    (r0[c], r1[c], r2[c], r3[c]) = (d0 - d2, d1 + d2, d2 - d1, d1 - d3);
                }
            }
            // (·) B over the columns: the patch of tile c has columns e[c], o[c], e[c+1], o[c+1].
            let t0 = (ty - item.r0) * cols;
            for i in 0..4 {
                let (e, o) = (&even[i * len..][..len], &odd[i * len..][..len]);
                let base = |j: usize| ((i * 4 + j) * geom.cin + ci) * tiles + t0;
                combine(&mut v[base(0)..][..cols], e, &e[1..], |a, b| a - b);
                combine(&mut v[base(1)..][..cols], o, &e[1..], |a, b| a + b);
                combine(&mut v[base(2)..][..cols], &e[1..], o, |a, b| a - b);
                combine(&mut v[base(3)..][..cols], o, &o[1..], |a, b| a - b);
            }
        }
    }
}

/// Writes `Aᵀ M A + bias` of `item`'s tiles from `m [16, Cout, tiles]` into `y`, the output
/// tensor's data shared by the items (each writes only its own tiles' positions). `sums` is
/// scratch for `10·cols` elements.
fn transform_output<T: Float>(
    m: &[T],
    bias: Option<&Tensor<T>>,
    geom: &ConvGeom,
    item: &Item,
    y: SharedOut<T>,
    sums: &mut [T],
) {
    let [depth, oh_n, ow_n] = geom.output;
    let (b, d) = (item.plane / depth, item.plane % depth);
    let (cols, tiles) = (item.c1 - item.c0, item.tiles());
    let (r0_sums, rest) = sums[..10 * cols].split_at_mut(4 * cols);
    let (r1_sums, line) = rest.split_at_mut(4 * cols);
    for co in 0..geom.cout {
        let bv = bias.map_or(T::zero(), |b| b.data()[co]);
        let channel = ((b * geom.cout + co) * depth + d) * oh_n * ow_n;
        for ty in item.r0..item.r1 {
            let t0 = (ty - item.r0) * cols;
            let m_at =
                |i: usize, j: usize| &m[((i * 4 + j) * geom.cout + co) * tiles + t0..][..cols];
            // Aᵀ M: rows (m0 + m1 + m2, m1 − m2 − m3), for each column j.
            for j in 0..4 {
                let (m0, m1, m2, m3) = (m_at(0, j), m_at(1, j), m_at(2, j), m_at(3, j));
                for c in 0..cols {
                    r0_sums[j * cols + c] = m0[c] + m1[c] + m2[c];
                    r1_sums[j * cols + c] = m1[c] - m2[c] - m3[c];
                }
            }
            for (a, s) in [&*r0_sums, &*r1_sums].into_iter().enumerate() {
                let oh = 2 * ty + a;
                if oh >= oh_n {
                    continue;
                }
                let (s0, s1, s2, s3) = (&s[..cols], &s[cols..], &s[2 * cols..], &s[3 * cols..]);
                for (c, pair) in line.chunks_exact_mut(2).enumerate() {
                    pair[0] = s0[c] + s1[c] + s2[c] + bv;
                    pair[1] = s1[c] - s2[c] - s3[c] + bv;
                }
                let ow0 = 2 * item.c0;
                let kept = &line[..(ow_n - ow0).min(2 * cols)];
                // SAFETY: output positions (oh, ow0 ..+ kept.len()) of channel `co` of this
                // item's plane lie inside `y`; they belong to this item's tiles alone, and `y`
                // stays borrowed until the items have joined.
                let dst = unsafe {
                    std::slice::from_raw_parts_mut(
                        y.get().add(channel + oh * ow_n + ow0),
                        kept.len(),
                    )
                };
                dst.copy_from_slice(kept);
            }
        }
    }
}

/// `y [B, Cout, D, oH, oW] = conv(x, w) + bias` for a convolution this path [`applies`] to:
/// the weight transformed once, then per item the input transform, the 16 products
/// `M_ξ = U_ξ · V_ξ` and the output transform straight into `y`. Items run in parallel.
pub fn forward<T: Float>(
    x: &Tensor<T>,
    w: &Tensor<T>,
    bias: Option<&Tensor<T>>,
    geom: &ConvGeom,
) -> Tensor<T> {
    let (cin, cout) = (geom.cin, geom.cout);
    let u = transform_weight(w.data(), geom);
    // Each `U_ξ` is the left operand of one product per item: packed once for all of them.
    let u: Vec<PackedA<T>> = u
        .par_chunks_exact(cout * cin)
        .map(|u_xi| PackedA::new(MatRef::row_major(u_xi, cout, cin)))
        .collect();
    let mut y = Tensor::<T>::zeros(&geom.y_shape());
    let out = SharedOut::new(y.data_mut());
    let work = items(geom);
    let most = work.iter().map(Item::tiles).max().unwrap_or(0);
    let rows_len = 10 * (BAND_COLS + 1);
    let scratch_len = XI * (cin + cout) * most + rows_len;
    work.par_iter().for_each(|item| {
        super::with_tile_scratch(scratch_len, |scratch: &mut [T]| {
            let tiles = item.tiles();
            let (v, rest) = scratch.split_at_mut(XI * cin * tiles);
            let (m, rows) = rest.split_at_mut(XI * cout * tiles);
            transform_input(x.data(), geom, item, v, rows);
            for xi in 0..XI {
                gemm_packed(
                    &u[xi],
                    MatRef::row_major(&v[xi * cin * tiles..][..cin * tiles], cin, tiles),
                    &mut m[xi * cout * tiles..][..cout * tiles],
                    false,
                );
            }
            transform_output(m, bias, geom, item, out, rows);
        })
    });
    y
}

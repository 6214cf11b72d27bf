//! The blocked, parallel GEMM driver around the AVX-512 micro-kernels (see the module doc of
//! `gemm` for the blocking scheme and the determinism argument).

use super::pack::{pack_panel, with_scratch, Slot};
use super::MatRef;
use rayon::prelude::*;
use std::ops::Range;

/// Rows of A packed together and shared by all tasks: 32 panels of 14 rows.
const MC: usize = 448;
/// Depth of A packed together (a multiple of every `KC`); with `MC` it bounds the shared A
/// buffer to 448 × 2048 elements (3.5 MiB in f32).
const KB: usize = 2048;
/// Aim for at least this many tasks per block, so two threads stay balanced.
const MIN_TASKS: usize = 8;
/// Widest and narrowest tile of C one task owns, in `NR`-column panels.
const MAX_TILE_PANELS: usize = 8;
const MIN_TILE_PANELS: usize = 2;
/// Below this many multiply-adds (`m·n·k`) everything runs on the calling thread.
const PAR_MIN_WORK: usize = 1 << 21;

/// An element type with an AVX-512 micro-kernel (`f32` and `f64`; the trait is private to
/// `gemm`, which keeps [`super::pack::AlignedBuf`]'s reinterpretation sound).
pub(super) trait Element: Copy + Default + Send + Sync + 'static {
    /// Rows of A per panel (the tallest tile).
    const MR: usize;
    /// Columns of B per panel (two vectors).
    const NR: usize;
    /// Depth of one block of the K loop: one micro-kernel call sums `KC` products per element.
    const KC: usize;

    /// `c[i * ldc + j] = Σ_p a[p * h + i] · b[p * NR + j]` (or `+=` unless `overwrite`) for
    /// `i < h`, `j < w`, summing `p = 0..kc` in order in registers before touching `c`.
    ///
    /// # Safety
    /// AVX-512F must be available, `1 <= h <= MR`, `w <= NR`; `a` must address `kc * h` values,
    /// `b` `kc * NR` values aligned to 64 bytes, and `c` rows `0..h` of `w` writable values at
    /// stride `ldc` that no other thread accesses during the call.
    #[allow(clippy::too_many_arguments)]
    unsafe fn micro(
        h: usize,
        kc: usize,
        a: *const Self,
        b: *const Self,
        c: *mut Self,
        ldc: usize,
        w: usize,
        overwrite: bool,
    );
}

/// The output pointer, shared by tasks that each write a disjoint tile.
#[derive(Clone, Copy)]
struct SharedOut<T>(*mut T);

// SAFETY: tasks only write through the pointer to disjoint tiles of C (see `tiles`), and the
// `&mut [T]` it came from stays borrowed until all tasks have joined.
unsafe impl<T: Send> Send for SharedOut<T> {}
// SAFETY: as above.
unsafe impl<T: Send> Sync for SharedOut<T> {}

impl<T> SharedOut<T> {
    fn get(&self) -> *mut T {
        self.0
    }
}

/// The part of an `mc`-row block of C that one task owns: A panels `rows` × B panels `cols`.
struct Tile {
    rows: Range<usize>,
    cols: Range<usize>,
}

/// `c = a·b` (or `c += a·b`) with the blocked AVX-512 kernel.
///
/// # Safety
/// The CPU must support AVX-512F.
pub(super) unsafe fn gemm<T: Element>(a: MatRef<T>, b: MatRef<T>, c: &mut [T], accumulate: bool) {
    let (m, k, n) = (a.rows, a.cols, b.cols);
    assert!(a.cols == b.rows && c.len() == m * n, "gemm: operand shapes disagree");
    if k == 0 && !accumulate {
        c.fill(T::default());
    }
    let parallel = m * n * k >= PAR_MIN_WORK;
    let out = SharedOut(c.as_mut_ptr());
    for ic in (0..m).step_by(MC) {
        let mc = MC.min(m - ic);
        let tiles = tiles::<T>(mc, n);
        for pk in (0..k).step_by(KB) {
            let kb = KB.min(k - pk);
            with_scratch(Slot::A, |buf| {
                let a_pack = buf.slice::<T>(mc * kb);
                pack_a(a, ic, pk, mc, a_pack, parallel);
                let block = Block { b, a_pack, ic, mc, pk, kb, n, accumulate, out };
                // SAFETY: AVX-512F is available (our caller's contract); the tiles partition the
                // block's rows × columns of C, so no two tasks write the same element.
                let run = |tile: &Tile| unsafe { block.run(tile) };
                if parallel && tiles.len() > 1 {
                    tiles.par_iter().for_each(run);
                } else {
                    tiles.iter().for_each(run);
                }
            });
        }
    }
}

/// Splits an `mc × n` block of C into at least `MIN_TASKS` tiles where the shape allows, widest
/// first (each task packs its own columns of B). Depends only on the shape, never on threads.
fn tiles<T: Element>(mc: usize, n: usize) -> Vec<Tile> {
    let (m_panels, n_panels) = (mc.div_ceil(T::MR), n.div_ceil(T::NR));
    let col_bands = n_panels
        .div_ceil(MAX_TILE_PANELS)
        .max(MIN_TASKS.min(n_panels.div_ceil(MIN_TILE_PANELS)));
    let row_bands = MIN_TASKS.div_ceil(col_bands).min(m_panels);
    // Band `i` of `count` over `len` panels, sizes differing by at most one.
    let band = |i: usize, count: usize, len: usize| i * len / count..(i + 1) * len / count;
    (0..row_bands)
        .flat_map(|r| (0..col_bands).map(move |c| (r, c)))
        .map(|(r, c)| Tile {
            rows: band(r, row_bands, m_panels),
            cols: band(c, col_bands, n_panels),
        })
        .collect()
}

/// Packs rows `ic..ic + mc`, columns `pk..pk + kb` of A: for each `KC`-deep sub-block in order,
/// its `MR`-row panels in order (the last one possibly shorter, with no padding).
fn pack_a<T: Element>(a: MatRef<T>, ic: usize, pk: usize, mc: usize, dst: &mut [T], par: bool) {
    let pack_sub = |s: usize, sub: &mut [T]| {
        let kc = sub.len() / mc;
        let panel = |(q, dst): (usize, &mut [T])| {
            let (row, h) = (ic + q * T::MR, dst.len() / kc);
            let off = row * a.row_stride + (pk + s * T::KC) * a.col_stride;
            pack_panel(a.data, off, a.col_stride, a.row_stride, kc, h, h, dst);
        };
        if par {
            sub.par_chunks_mut(T::MR * kc).enumerate().for_each(panel);
        } else {
            sub.chunks_mut(T::MR * kc).enumerate().for_each(panel);
        }
    };
    if par {
        dst.par_chunks_mut(T::KC * mc).enumerate().for_each(|(s, sub)| pack_sub(s, sub));
    } else {
        dst.chunks_mut(T::KC * mc).enumerate().for_each(|(s, sub)| pack_sub(s, sub));
    }
}

/// One `mc × n` block of C and `kb`-deep slice of the K loop, with its packed A.
struct Block<'a, T> {
    b: MatRef<'a, T>,
    a_pack: &'a [T],
    ic: usize,
    mc: usize,
    pk: usize,
    kb: usize,
    n: usize,
    accumulate: bool,
    out: SharedOut<T>,
}

impl<T: Element> Block<'_, T> {
    /// Computes one tile over the block's whole K slice, `KC` at a time, in order.
    ///
    /// # Safety
    /// AVX-512F must be available, and no other thread may access the tile's elements of C.
    unsafe fn run(&self, tile: &Tile) {
        let (mr, nr, kcmax) = (T::MR, T::NR, T::KC);
        with_scratch(Slot::B, |buf| {
            for p0 in (0..self.kb).step_by(kcmax) {
                let kc = kcmax.min(self.kb - p0);
                let b_pack = buf.slice::<T>(tile.cols.len() * kc * nr);
                for (r, dst) in b_pack.chunks_exact_mut(kc * nr).enumerate() {
                    let j0 = (tile.cols.start + r) * nr;
                    let off = (self.pk + p0) * self.b.row_stride + j0 * self.b.col_stride;
                    let (s_k, s_x) = (self.b.row_stride, self.b.col_stride);
                    pack_panel(self.b.data, off, s_k, s_x, kc, nr.min(self.n - j0), nr, dst);
                }
                let a_sub = &self.a_pack[p0 * self.mc..][..kc * self.mc];
                let overwrite = !self.accumulate && self.pk + p0 == 0;
                for q in tile.rows.clone() {
                    let h = mr.min(self.mc - q * mr);
                    let a_panel = &a_sub[q * mr * kc..][..h * kc];
                    for (r, b_panel) in b_pack.chunks_exact(kc * nr).enumerate() {
                        let j0 = (tile.cols.start + r) * nr;
                        let w = nr.min(self.n - j0);
                        let c_off = (self.ic + q * mr) * self.n + j0;
                        // SAFETY: AVX-512F is available (our contract); `1 <= h <= MR`, `w <=
                        // NR`; the panels hold `kc * h` and `kc * NR` values, the B panel starts
                        // at a multiple of `kc * NR * size_of::<T>()` (64 bytes) into an aligned
                        // buffer; rows `ic + q·MR ..+h`, columns `j0..j0 + w` lie inside C and in
                        // this task's tile.
                        unsafe {
                            let c = self.out.get().add(c_off);
                            T::micro(h, kc, a_panel.as_ptr(), b_panel.as_ptr(), c, self.n, w, overwrite);
                        }
                    }
                }
            }
        });
    }
}

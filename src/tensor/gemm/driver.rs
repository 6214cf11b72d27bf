//! The blocked, parallel GEMM driver around the micro-kernels — AVX-512 ones, or on CPUs without
//! AVX-512 the AVX2 + FMA ones that give the same bits (see the module doc of `gemm` for the
//! blocking scheme and the determinism argument).

use super::pack::{a_panel, pack_a, pack_b, Scratch, Slot};
use super::{avx2, avx512};
use super::{MatRef, Rows};
use crate::tensor::parallel::SharedOut;
use rayon::prelude::*;
use std::ops::Range;

/// Rows of A packed together: 32 panels of 14 rows.
const MC: usize = 448;
/// Depth of A packed together, a multiple of every `KC` (so the `KC` blocks of the K loop start
/// at the same multiples of `KC` whatever the blocking above them); with `MC` it bounds the
/// packed A block to 448 × 2048 elements (3.5 MiB in f32).
const KB: usize = 2048;
/// Columns of B packed together per `KC` step: 2048 × 256 elements (2 MiB in f32).
const NC: usize = 2048;
/// Aim for at least this many tiles per step, so two threads stay balanced.
const MIN_TASKS: usize = 8;
/// Widest and narrowest tile of C one task owns, in `NR`-column panels.
const MAX_TILE_PANELS: usize = 8;
const MIN_TILE_PANELS: usize = 2;
/// Below this many multiply-adds (`m·n·k`) everything runs on the calling thread.
const PAR_MIN_WORK: usize = 1 << 21;
/// Rows of A and windows of B per dot-product tile of `gemm_rows_t`: 4 × 4 zmm accumulators
/// against 4 + 4 vector loads per step (4 × 6 spilled accumulators to the stack).
pub(super) const DOT_MI: usize = 4;
pub(super) const DOT_NK: usize = 4;
/// Fewest rows of A for which `gemm_rows_t` packs Bᵀ for the GEMM kernel.
const PACKED_MIN_ROWS: usize = 32;
/// Bytes of A's rows `gemm_rows_t` keeps in L1 at a time (half of the 48 KiB L1 here).
const DOT_L1_BYTES: usize = 24 << 10;

/// An element type with micro-kernels (`f32` and `f64`; the trait is private to `gemm`, which
/// keeps `pack::AlignedBuf`'s reinterpretation of bytes as elements sound). Each method runs the
/// AVX-512 kernel if the CPU has AVX-512F, else the AVX2 one; both compute the same bits.
pub(super) trait Element: Copy + Default + Send + Sync + 'static {
    /// Rows of A per panel (the tallest tile).
    const MR: usize;
    /// Columns of B per panel (two vectors).
    const NR: usize;
    /// Depth of one block of the K loop: one micro-kernel call sums `KC` products per element.
    const KC: usize;

    /// `dst[p * width + x] = src[x * ld + p]` for `p < kc`, `x < w`, and `0` for
    /// `w <= x < width` (packing a panel whose source is contiguous along K).
    ///
    /// # Safety
    /// A kernel must be available ([`available`]); `src` must address `kc` values at each of `x * ld`, `x < w`,
    /// and `dst` `kc * width` writable values.
    unsafe fn pack_columns(
        src: *const Self,
        ld: usize,
        kc: usize,
        w: usize,
        width: usize,
        dst: *mut Self,
    );

    /// `dst[p * width + x] = src[offsets[x] + p]` for `p < kc`, `x < w`, and `0` for
    /// `w <= x < width` (packing a panel of B from `w` windows, each contiguous along K).
    ///
    /// # Safety
    /// A kernel must be available ([`available`]), `w >= 1`; `offsets` must hold `w` entries, each window
    /// `src + offsets[x]` address `kc` values, and `dst` `kc * width` writable values.
    unsafe fn pack_windows(
        src: *const Self,
        offsets: *const usize,
        kc: usize,
        w: usize,
        width: usize,
        dst: *mut Self,
    );

    /// `c[i * ldc + j] = Σ_p a[p * h + i] · b[p * NR + j]` (or `+=` unless `overwrite`) for
    /// `i < h`, `j < w`, summing `p = 0..kc` in order in registers before touching `c`.
    ///
    /// # Safety
    /// A kernel must be available ([`available`]), `1 <= h <= MR`, `w <= NR`; `a` must address `kc * h` values,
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

    /// [`Element::micro`] with row `p` of B at `src + offsets[p]` instead of in a packed panel.
    ///
    /// # Safety
    /// As for `micro`, except that `offsets` must hold `kc` entries and each row
    /// `src + offsets[p]` must address `w` readable values (it needs no alignment).
    #[allow(clippy::too_many_arguments)]
    unsafe fn micro_rows(
        h: usize,
        kc: usize,
        a: *const Self,
        src: *const Self,
        offsets: *const usize,
        c: *mut Self,
        ldc: usize,
        w: usize,
        overwrite: bool,
    );

    /// `c[i * ldc + k] (+)= Σ_{j < n} a[i * lda + j] · src[offsets[k] + j]` for `i < mi`,
    /// `k < nk` (`+=` if `accumulate`).
    ///
    /// # Safety
    /// A kernel must be available ([`available`]), `1 <= mi <= DOT_MI`, `nk <= DOT_NK`; rows `0..mi` of `a`
    /// and every window `src + offsets[k]` must address `n` readable values, and `c` rows
    /// `0..mi` of `nk` writable values at stride `ldc`.
    #[allow(clippy::too_many_arguments)]
    unsafe fn dot(
        mi: usize,
        n: usize,
        a: *const Self,
        lda: usize,
        src: *const Self,
        offsets: &[usize; DOT_NK],
        c: *mut Self,
        ldc: usize,
        nk: usize,
        accumulate: bool,
    );
}

/// Whether this CPU has one of the kernels: AVX-512F, or AVX2 with FMA.
pub(super) fn available() -> bool {
    is_x86_feature_detected!("avx512f")
        || (is_x86_feature_detected!("avx2") && is_x86_feature_detected!("fma"))
}

/// Whether the AVX-512 kernels run (else the AVX2 ones): on CPUs with AVX-512F, unless a test
/// asked this thread for the AVX2 ones (`tests::AVX2_ONLY`).
fn use_avx512() -> bool {
    #[cfg(test)]
    if super::tests::AVX2_ONLY.with(std::cell::Cell::get) {
        return false;
    }
    is_x86_feature_detected!("avx512f")
}

/// `kernels::f(args)` of the AVX-512 kernel module, or on CPUs without AVX-512 of the AVX2 one.
macro_rules! on_kernel {
    ($kernels:ident :: $f:ident ($($arg:expr),*)) => {
        if use_avx512() {
            avx512::$kernels::$f($($arg),*)
        } else {
            avx2::$kernels::$f($($arg),*)
        }
    };
}

/// `Element` for one type: its blocking constants, and each kernel call sent to the AVX-512 or
/// the AVX2 kernel module.
macro_rules! element {
    ($t:ty, kc = $kc:expr, zmm_lanes = $z:expr, $kernels:ident) => {
        impl Element for $t {
            const MR: usize = 14;
            const NR: usize = 2 * $z;
            const KC: usize = $kc;

            unsafe fn pack_columns(
                src: *const Self,
                ld: usize,
                kc: usize,
                w: usize,
                width: usize,
                dst: *mut Self,
            ) {
                // SAFETY: forwarded from the caller, on the kernel the CPU has.
                unsafe { on_kernel!($kernels::pack_columns(src, ld, kc, w, width, dst)) }
            }

            unsafe fn pack_windows(
                src: *const Self,
                offsets: *const usize,
                kc: usize,
                w: usize,
                width: usize,
                dst: *mut Self,
            ) {
                // SAFETY: forwarded from the caller, on the kernel the CPU has.
                unsafe { on_kernel!($kernels::pack_windows(src, offsets, kc, w, width, dst)) }
            }

            unsafe fn micro(
                h: usize,
                kc: usize,
                a: *const Self,
                b: *const Self,
                c: *mut Self,
                ldc: usize,
                w: usize,
                overwrite: bool,
            ) {
                // SAFETY: forwarded from the caller, on the kernel the CPU has.
                unsafe { on_kernel!($kernels::micro(h, kc, a, b, c, ldc, w, overwrite)) }
            }

            unsafe fn micro_rows(
                h: usize,
                kc: usize,
                a: *const Self,
                src: *const Self,
                offsets: *const usize,
                c: *mut Self,
                ldc: usize,
                w: usize,
                overwrite: bool,
            ) {
                // SAFETY: forwarded from the caller, on the kernel the CPU has.
                unsafe {
                    on_kernel!($kernels::micro_rows(
                        h, kc, a, src, offsets, c, ldc, w, overwrite
                    ))
                }
            }

            unsafe fn dot(
                mi: usize,
                n: usize,
                a: *const Self,
                lda: usize,
                src: *const Self,
                offsets: &[usize; DOT_NK],
                c: *mut Self,
                ldc: usize,
                nk: usize,
                accumulate: bool,
            ) {
                // SAFETY: forwarded from the caller, on the kernel the CPU has.
                unsafe {
                    on_kernel!($kernels::dot(
                        mi, n, a, lda, src, offsets, c, ldc, nk, accumulate
                    ))
                }
            }
        }
    };
}

element!(f32, kc = 256, zmm_lanes = 16, f32_kernel);
element!(f64, kc = 128, zmm_lanes = 8, f64_kernel);

/// `c = a·b` (or `c += a·b`) with the blocked kernel.
///
/// # Safety
/// A kernel must be available ([`available`]).
pub(super) unsafe fn gemm<T: Element>(a: MatRef<T>, b: MatRef<T>, c: &mut [T], accumulate: bool) {
    // SAFETY: a kernel is available (our contract).
    unsafe { gemm_from(LeftOperand::Matrix(a), b, c, accumulate) }
}

/// `c = a·b` (or `c += a·b`) for an `a` packed beforehand by [`pack_whole_a`].
///
/// # Safety
/// A kernel must be available ([`available`]), and `a` must come from `pack_whole_a` (with this element
/// type's blocking).
pub(super) unsafe fn gemm_packed<T: Element>(
    a: &PackedBlocks<T>,
    b: MatRef<T>,
    c: &mut [T],
    accumulate: bool,
) {
    // SAFETY: a kernel is available and `a` was packed for this blocking (our contract).
    unsafe { gemm_from(LeftOperand::Packed(a), b, c, accumulate) }
}

/// A whole `rows × cols` matrix in the packed layout of the left operand of [`gemm`]: its
/// `MC × KB` blocks, row blocks outer, each as `pack_a` writes it.
pub(super) struct PackedBlocks<T> {
    pub(super) rows: usize,
    pub(super) cols: usize,
    blocks: Vec<Vec<T>>,
}

/// Packs all of `a` once, as [`gemm`] packs it on every call.
///
/// # Safety
/// A kernel must be available ([`available`]).
pub(super) unsafe fn pack_whole_a<T: Element>(a: MatRef<T>) -> PackedBlocks<T> {
    let mut blocks = Vec::new();
    for ic in (0..a.rows).step_by(MC) {
        let mc = MC.min(a.rows - ic);
        for pk in (0..a.cols).step_by(KB) {
            let kb = KB.min(a.cols - pk);
            let mut block = vec![T::default(); mc * kb];
            // SAFETY: a kernel is available (our contract).
            unsafe { pack_a(a, (ic, mc), (pk, kb), &mut block, false) };
            blocks.push(block);
        }
    }
    PackedBlocks {
        rows: a.rows,
        cols: a.cols,
        blocks,
    }
}

/// The left operand of a product: packed per call, or once beforehand.
#[derive(Clone, Copy)]
enum LeftOperand<'a, T> {
    Matrix(MatRef<'a, T>),
    Packed(&'a PackedBlocks<T>),
}

/// The blocked product of [`gemm`] and [`gemm_packed`].
///
/// # Safety
/// A kernel must be available ([`available`]); a packed `a` must come from `pack_whole_a`.
unsafe fn gemm_from<T: Element>(a: LeftOperand<T>, b: MatRef<T>, c: &mut [T], accumulate: bool) {
    let (m, k) = match a {
        LeftOperand::Matrix(a) => (a.rows, a.cols),
        LeftOperand::Packed(a) => (a.rows, a.cols),
    };
    let n = b.cols;
    assert!(
        k == b.rows && c.len() == m * n,
        "gemm: operand shapes disagree"
    );
    if k == 0 && !accumulate {
        c.fill(T::default());
    }
    let par = m * n * k >= PAR_MIN_WORK;
    let out = SharedOut::new(c);
    let (mut a_buf, mut b_buf) = (Scratch::take(Slot::A), Scratch::take(Slot::B));
    let mut packed_blocks = match a {
        LeftOperand::Packed(a) => Some(a.blocks.iter()),
        LeftOperand::Matrix(_) => None,
    };
    for ic in (0..m).step_by(MC) {
        let mc = MC.min(m - ic);
        for pk in (0..k).step_by(KB) {
            let kb = KB.min(k - pk);
            let a_pack: &[T] = match a {
                LeftOperand::Matrix(a) => {
                    let a_pack = a_buf.slice::<T>(mc * kb);
                    // SAFETY: a kernel is available (our contract).
                    unsafe { pack_a(a, (ic, mc), (pk, kb), a_pack, par) };
                    a_pack
                }
                LeftOperand::Packed(_) => packed_blocks
                    .as_mut()
                    .and_then(Iterator::next)
                    .expect("gemm: one packed block per block of A"),
            };
            for jc in (0..n).step_by(NC) {
                let nc = NC.min(n - jc);
                let tiles = tiles::<T>(mc, nc);
                for p0 in (0..kb).step_by(T::KC) {
                    let kc = T::KC.min(kb - p0);
                    let b_pack = b_buf.slice::<T>(nc.div_ceil(T::NR) * T::NR * kc);
                    // SAFETY: a kernel is available (our contract).
                    unsafe { pack_b(b, (pk + p0, kc), (jc, nc), b_pack, par) };
                    let step = Step {
                        a_pack: &a_pack[p0 * mc..][..kc * mc],
                        b_pack,
                        kc,
                        corner: (ic, jc),
                        mc,
                        nc,
                        ldc: n,
                        overwrite: !accumulate && pk + p0 == 0,
                        out,
                    };
                    // SAFETY: a kernel is available (our contract); the tiles partition the
                    // step's `mc × nc` block of C, so no two tasks write the same element.
                    let run = |tile: &Tile| unsafe { step.run(tile) };
                    if par && tiles.len() > 1 {
                        tiles.par_iter().for_each(run);
                    } else {
                        tiles.iter().for_each(run);
                    }
                }
            }
        }
    }
}

/// The part of an `mc × nc` block of C that one task owns: A panels `rows` × B panels `cols`.
struct Tile {
    rows: Range<usize>,
    cols: Range<usize>,
}

/// Splits an `mc × nc` block of C into at least `MIN_TASKS` tiles where the shape allows, widest
/// first. Depends only on the shape, never on the thread count.
fn tiles<T: Element>(mc: usize, nc: usize) -> Vec<Tile> {
    let (m_panels, n_panels) = (mc.div_ceil(T::MR), nc.div_ceil(T::NR));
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

/// One `KC` step of the K loop over an `mc × nc` block of C, with both operands packed.
struct Step<'a, T> {
    a_pack: &'a [T],
    b_pack: &'a [T],
    kc: usize,
    /// Row and column of C where the block starts.
    corner: (usize, usize),
    mc: usize,
    nc: usize,
    ldc: usize,
    /// Store the step's sums instead of adding them to C (the first step of `c = a·b`).
    overwrite: bool,
    out: SharedOut<T>,
}

impl<T: Element> Step<'_, T> {
    /// Runs the micro-kernel over one tile: each B panel (kept in L1) against each A panel.
    ///
    /// # Safety
    /// A kernel must be available ([`available`]), and no other thread may access the tile's elements of C.
    unsafe fn run(&self, tile: &Tile) {
        let (nr, kc) = (T::NR, self.kc);
        for r in tile.cols.clone() {
            let b_panel = &self.b_pack[r * nr * kc..][..nr * kc];
            let w = nr.min(self.nc - r * nr);
            for q in tile.rows.clone() {
                let (first, h) = a_panel::<T>(self.mc, q);
                let a_rows = &self.a_pack[first * kc..][..h * kc];
                let c_off = (self.corner.0 + first) * self.ldc + self.corner.1 + r * nr;
                // SAFETY: a kernel is available (our contract); `1 <= h <= MR`, `w <= NR`; the
                // panels hold `kc * h` and `kc * NR` values, and the B panel starts a multiple of
                // `kc * NR` elements (of 64 bytes) into a 64-byte-aligned buffer; rows
                // `first ..+h`, columns `r·NR ..+w` of the block lie inside C and in this tile.
                unsafe {
                    let c = self.out.get().add(c_off);
                    T::micro(
                        h,
                        kc,
                        a_rows.as_ptr(),
                        b_panel.as_ptr(),
                        c,
                        self.ldc,
                        w,
                        self.overwrite,
                    );
                }
            }
        }
    }
}

/// `c = a·B` with row `k` of B the window `b.src[b.offsets[k]..][..b.cols]`, on the calling
/// thread: A is packed as in [`gemm`] and the kernel reads B's rows in place. The K loop runs
/// in `KC` steps in order, as in `gemm`, so the rounding is the same kind.
///
/// # Safety
/// A kernel must be available ([`available`]), and the shapes must have been checked (`gemm::gemm_rows`):
/// `a.cols == b.offsets.len()`, `c.len() == a.rows * b.cols`, every window inside `b.src`.
pub(super) unsafe fn gemm_rows<T: Element>(a: MatRef<T>, b: Rows<T>, c: &mut [T]) {
    let (m, k, n) = (a.rows, a.cols, b.cols);
    let (mr, nr) = (T::MR, T::NR);
    let mut a_buf = Scratch::take(Slot::A);
    for ic in (0..m).step_by(MC) {
        let mc = MC.min(m - ic);
        for pk in (0..k).step_by(KB) {
            let kb = KB.min(k - pk);
            let a_pack = a_buf.slice::<T>(mc * kb);
            // SAFETY: a kernel is available (our contract).
            unsafe { pack_a(a, (ic, mc), (pk, kb), a_pack, false) };
            for p0 in (0..kb).step_by(T::KC) {
                let kc = T::KC.min(kb - p0);
                let a_step = &a_pack[p0 * mc..][..kc * mc];
                let offsets = &b.offsets[pk + p0..][..kc];
                for r in 0..n.div_ceil(nr) {
                    let w = nr.min(n - r * nr);
                    for q in 0..mc.div_ceil(mr) {
                        let (first, h) = a_panel::<T>(mc, q);
                        let a_rows = &a_step[first * kc..][..h * kc];
                        // SAFETY: a kernel is available; `1 <= h <= MR`, `w <= NR`; each window
                        // holds `b.cols >= r·NR + w` values (checked by the caller), so the
                        // rows start `r·NR` into them address `w` values; C's rows
                        // `ic + first ..+h`, columns `r·NR ..+w` lie inside `c`.
                        unsafe {
                            T::micro_rows(
                                h,
                                kc,
                                a_rows.as_ptr(),
                                b.src.as_ptr().add(r * nr),
                                offsets.as_ptr(),
                                c.as_mut_ptr().add((ic + first) * n + r * nr),
                                n,
                                w,
                                pk + p0 == 0,
                            )
                        };
                    }
                }
            }
        }
    }
}

/// `c = a·Bᵀ` or `c += a·Bᵀ` (`a.rows × b.offsets.len()`) with row `k` of B the window
/// `b.src[b.offsets[k]..][..b.cols]`, on the calling thread. With at least [`PACKED_MIN_ROWS`]
/// rows of A, as [`gemm`]'s kernel with Bᵀ packed from the windows (each panel serves every row
/// of A); with fewer, the packing would cost as much as the product, and `DOT_MI × DOT_NK`
/// dot-product tiles read the windows in place. `a` must be contiguous along its rows
/// (`col_stride == 1`).
///
/// # Safety
/// A kernel must be available ([`available`]), and the shapes must have been checked (`gemm::gemm_rows_t`):
/// `a.cols == b.cols`, `a.col_stride == 1`, `c.len() == a.rows * b.offsets.len()`, every
/// window inside `b.src` and every row of `a` inside `a.data`.
pub(super) unsafe fn gemm_rows_t<T: Element>(
    a: MatRef<T>,
    b: Rows<T>,
    c: &mut [T],
    accumulate: bool,
) {
    // SAFETY (both): forwarded from the caller.
    unsafe {
        if a.rows >= PACKED_MIN_ROWS {
            gemm_rows_t_packed(a, b, c, accumulate)
        } else {
            gemm_rows_t_dot(a, b, c, accumulate)
        }
    }
}

/// [`gemm_rows_t`] through packed panels: the K loop (over `b.cols`) in `KC` steps in order, as
/// in [`gemm`].
///
/// # Safety
/// As for [`gemm_rows_t`].
unsafe fn gemm_rows_t_packed<T: Element>(a: MatRef<T>, b: Rows<T>, c: &mut [T], accumulate: bool) {
    let (m, depth, n) = (a.rows, b.cols, b.offsets.len());
    let (mr, nr) = (T::MR, T::NR);
    let (mut a_buf, mut b_buf) = (Scratch::take(Slot::A), Scratch::take(Slot::B));
    for ic in (0..m).step_by(MC) {
        let mc = MC.min(m - ic);
        for pk in (0..depth).step_by(KB) {
            let kb = KB.min(depth - pk);
            let a_pack = a_buf.slice::<T>(mc * kb);
            // SAFETY: a kernel is available (our contract).
            unsafe { pack_a(a, (ic, mc), (pk, kb), a_pack, false) };
            for p0 in (0..kb).step_by(T::KC) {
                let kc = T::KC.min(kb - p0);
                let a_step = &a_pack[p0 * mc..][..kc * mc];
                let panel = b_buf.slice::<T>(kc * nr);
                for r in 0..n.div_ceil(nr) {
                    let w = nr.min(n - r * nr);
                    // SAFETY: a kernel is available; windows `r·NR ..+w` exist and each holds
                    // `b.cols >= pk + p0 + kc` values (checked by the caller); the panel holds
                    // `kc·NR` values and starts a 64-byte-aligned buffer.
                    unsafe {
                        T::pack_windows(
                            b.src.as_ptr().add(pk + p0),
                            b.offsets[r * nr..].as_ptr(),
                            kc,
                            w,
                            nr,
                            panel.as_mut_ptr(),
                        )
                    };
                    for q in 0..mc.div_ceil(mr) {
                        let (first, h) = a_panel::<T>(mc, q);
                        let a_rows = &a_step[first * kc..][..h * kc];
                        // SAFETY: a kernel is available; `1 <= h <= MR`, `w <= NR`; the panels
                        // hold `kc·h` and `kc·NR` values (B's aligned); C's rows `ic + first ..+h`,
                        // columns `r·NR ..+w` lie inside `c`.
                        unsafe {
                            T::micro(
                                h,
                                kc,
                                a_rows.as_ptr(),
                                panel.as_ptr(),
                                c.as_mut_ptr().add((ic + first) * n + r * nr),
                                n,
                                w,
                                !accumulate && pk + p0 == 0,
                            )
                        };
                    }
                }
            }
        }
    }
}

/// [`gemm_rows_t`] in dot-product tiles.
///
/// # Safety
/// As for [`gemm_rows_t`].
unsafe fn gemm_rows_t_dot<T: Element>(a: MatRef<T>, b: Rows<T>, c: &mut [T], accumulate: bool) {
    let (m, n, k) = (a.rows, b.cols, b.offsets.len());
    // Bands of A's rows small enough to stay in L1 while every window passes by them, each
    // window staying in L1 across the band's tiles. (The blocking never changes a result: each
    // element of C is one `dot` call.)
    let band = (DOT_L1_BYTES / (n * std::mem::size_of::<T>()).max(1) / DOT_MI).max(1) * DOT_MI;
    for band0 in (0..m).step_by(band) {
        let band_end = (band0 + band).min(m);
        for k0 in (0..k).step_by(DOT_NK) {
            let nk = DOT_NK.min(k - k0);
            // Missing windows of the last tile repeat its last one; their sums are not stored.
            let offsets = std::array::from_fn(|j| b.offsets[k0 + j.min(nk - 1)]);
            for i0 in (band0..band_end).step_by(DOT_MI) {
                let mi = DOT_MI.min(band_end - i0);
                // SAFETY: a kernel is available; `1 <= mi <= DOT_MI`, `nk <= DOT_NK`; rows
                // `i0..i0 + mi` of `a` and the windows hold `n` values (checked by the caller);
                // C's rows `i0 ..+mi`, columns `k0 ..+nk` lie inside `c`.
                unsafe {
                    T::dot(
                        mi,
                        n,
                        a.data.as_ptr().add(i0 * a.row_stride),
                        a.row_stride,
                        b.src.as_ptr(),
                        &offsets,
                        c.as_mut_ptr().add(i0 * k + k0),
                        k,
                        nk,
                        accumulate,
                    )
                };
            }
        }
    }
}

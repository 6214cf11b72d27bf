//! AVX2 + FMA kernels for CPUs without AVX-512, with the arithmetic of the AVX-512 ones
//! (`avx512`) element for element, so that both give the same bits.
//!
//! What the AVX-512 kernels compute, and so what these must compute:
//! - **tile** (`micro`, `micro_rows`): each element of C is `s = Σ_p a[p][i]·b[p][j]`, one fused
//!   multiply-add per `p` in order `p = 0, 1, …, kc − 1` into an accumulator that starts at
//!   `+0`; then `c = s`, or `c = c + s`. How the tile is cut into register blocks does not change
//!   that, so here it is cut into blocks of up to [`BLOCK_ROWS`] rows × two ymm vectors (12
//!   accumulators of the 16 ymm registers) while the AVX-512 kernel holds 14 rows × two zmm.
//! - **dot** (`gemm_rows_t`'s dot-product tiles): each element is a dot product over `j < n`
//!   summed lane-wise in one zmm register — lane `l` (of `Z` = 16 `f32` or 8 `f64` lanes) adds
//!   the `j ≡ l (mod Z)` by fused multiply-adds in order, masked-off tail lanes adding `0·0` —
//!   and then across its lanes by a fixed tree: lanes `m` and `m + Z/2` added, then `m` and
//!   `m + Z/4` of those, and so on (`avx512::lane_sums`). Here a zmm register is two ymm ones:
//!   lanes `0..Z/2` in the first, `Z/2..Z` in the second, so the tree's first level is their
//!   vector sum and the rest is summed in that order.
//! - **transposing copy** (`pack_columns`, `pack_windows`): a copy, whatever its order.
//!
//! Lanes past a tile's width are masked off in the loads and the stores, as in `avx512`, so a
//! window may end right after its last column.

use super::driver::DOT_NK;
use super::source::{dispatch, RowSource, Shifted, Strided, Windows};
use std::arch::x86_64::*;

/// Rows of A per register block: `6 × 2` ymm accumulators, two vectors of B, one broadcast.
const BLOCK_ROWS: usize = 6;

/// Generates the kernels of one element type and the entry points `driver::Element` calls.
macro_rules! kernel {
    ($t:ty, lanes = $l:expr, zero = $zero:ident, set1 = $set1:ident,
     fmadd = $fmadd:ident, add = $add:ident, load = $load:ident, store = $store:ident,
     mask_load = $mload:ident, mask_store = $mstore:ident, mask_int = $mi:ty) => {
        /// Columns of B per panel: two zmm vectors of the AVX-512 kernel, four ymm ones here.
        const NR: usize = 4 * $l;

        /// Lane masks for `mask_load` / `mask_store`: the first `n` of `$l` lanes (`n <= $l`).
        #[target_feature(enable = "avx2,fma")]
        #[inline]
        fn mask(n: usize) -> __m256i {
            // `$l` all-ones lanes, then `$l` zero lanes.
            const TABLE: [$mi; 2 * $l] = {
                let mut table = [0; 2 * $l];
                let mut i = 0;
                while i < $l {
                    table[i] = -1;
                    i += 1;
                }
                table
            };
            // SAFETY: `$l - n..2·$l - n` lies inside the table (`n <= $l`).
            unsafe { _mm256_loadu_si256(TABLE.as_ptr().add($l - n).cast()) }
        }

        /// `c[i * ldc + j] (+)= Σ_p a[p * lda + i] · B[p][j]` for `i < R`, `j < w`, with row `p`
        /// of B at `rows.row(p)`; full-width loads and stores if `w == 2·$l`, masked ones else.
        ///
        /// # Safety
        /// AVX2 and FMA must be available, `w <= 2·$l`; `a` must address `kc` steps of `R`
        /// values at stride `lda`, every row `p < kc` of `rows` `w` readable values, and `c`
        /// rows `0..R` of `w` writable values at stride `ldc`.
        #[allow(clippy::too_many_arguments)]
        #[target_feature(enable = "avx2,fma")]
        unsafe fn block<const R: usize>(
            kc: usize,
            a: *const $t,
            lda: usize,
            rows: impl RowSource<$t>,
            c: *mut $t,
            ldc: usize,
            w: usize,
            overwrite: bool,
        ) {
            let full = w == 2 * $l;
            let (m0, m1) = (mask(w.min($l)), mask(w.saturating_sub($l)));
            // SAFETY (the loads and stores): rows and elements the caller vouched for, only
            // their first `w` lanes touched when `w` is short of the block's width.
            let load = |p: *const $t| unsafe {
                if full {
                    ($load(p), $load(p.add($l)))
                } else {
                    ($mload(p, m0), $mload(p.add($l), m1))
                }
            };
            let mut acc = [[$zero(); 2]; R];
            for p in 0..kc {
                // SAFETY: `p < kc`: the B row `p` and the A step `p` are the caller's.
                unsafe {
                    let (b0, b1) = load(rows.row(p));
                    let ap = a.add(p * lda);
                    for (i, row) in acc.iter_mut().enumerate() {
                        let ai = $set1(*ap.add(i));
                        row[0] = $fmadd(ai, b0, row[0]);
                        row[1] = $fmadd(ai, b1, row[1]);
                    }
                }
            }
            for (i, row) in acc.iter().enumerate() {
                // SAFETY: row `i < R` of the caller's C block, its first `w` lanes.
                unsafe {
                    let cp = c.add(i * ldc);
                    let (mut r0, mut r1) = (row[0], row[1]);
                    if !overwrite {
                        let (c0, c1) = load(cp);
                        r0 = $add(c0, r0);
                        r1 = $add(c1, r1);
                    }
                    if full {
                        $store(cp, r0);
                        $store(cp.add($l), r1);
                    } else {
                        $mstore(cp, m0, r0);
                        $mstore(cp.add($l), m1, r1);
                    }
                }
            }
        }

        /// The `h × w` tile of `avx512`'s `tile`, as register blocks: the two column halves of
        /// the panel, each in row blocks of at most [`BLOCK_ROWS`] rows and heights differing
        /// by at most one (14 = 5 + 5 + 4).
        ///
        /// # Safety
        /// AVX2 and FMA must be available, `1 <= h`, `w <= NR`; `a` must address `kc * h`
        /// values, every row `p < kc` of `rows` `w` readable values, and `c` rows `0..h` of `w`
        /// writable values at stride `ldc`.
        #[allow(clippy::too_many_arguments)]
        #[target_feature(enable = "avx2,fma")]
        unsafe fn tile(
            h: usize,
            kc: usize,
            a: *const $t,
            rows: impl RowSource<$t>,
            c: *mut $t,
            ldc: usize,
            w: usize,
            overwrite: bool,
        ) {
            let blocks = h.div_ceil(BLOCK_ROWS);
            for col in (0..w).step_by(2 * $l) {
                let width = (w - col).min(2 * $l);
                let block_rows = Shifted { rows, by: col };
                let mut first = 0;
                for q in 0..blocks {
                    let height = h / blocks + usize::from(q < h % blocks);
                    // SAFETY: rows `first..first + height` and columns `col..col + width` of
                    // the caller's tile, whose A panel holds `h` values per step.
                    unsafe {
                        dispatch!(height, block, (kc, a.add(first), h, block_rows, c.add(first * ldc + col), ldc, width, overwrite), 1 2 3 4 5 6)
                    }
                    first += height;
                }
            }
        }

        /// `driver::Element::pack_columns`: `dst[p * width + x] = src[x * ld + p]`, zero past
        /// `w`.
        ///
        /// # Safety
        /// As for `Element::pack_columns`.
        pub(in super::super) unsafe fn pack_columns(
            src: *const $t,
            ld: usize,
            kc: usize,
            w: usize,
            width: usize,
            dst: *mut $t,
        ) {
            // SAFETY: forwarded from the caller.
            unsafe { transpose_copy(Strided { base: src, stride: ld }, kc, w, width, dst) }
        }

        /// `driver::Element::pack_windows`: `dst[p * width + x] = src[offsets[x] + p]`, zero
        /// past `w`.
        ///
        /// # Safety
        /// As for `Element::pack_windows`.
        pub(in super::super) unsafe fn pack_windows(
            src: *const $t,
            offsets: *const usize,
            kc: usize,
            w: usize,
            width: usize,
            dst: *mut $t,
        ) {
            // SAFETY: forwarded from the caller.
            unsafe { transpose_copy(Windows { src, offsets }, kc, w, width, dst) }
        }

        /// `dst[p * width + x] = rows.row(x)[p]` for `p < kc`, `x < w`, and `0` past `w`.
        ///
        /// # Safety
        /// Each row `x < w` must address `kc` values, and `dst` `kc * width` writable values.
        unsafe fn transpose_copy(rows: impl RowSource<$t>, kc: usize, w: usize, width: usize, dst: *mut $t) {
            // Step by step: each step reads one value of every row (a few dozen streams, all in
            // L1) and writes one contiguous row of the panel.
            let starts: Vec<*const $t> = (0..w).map(|x| {
                // SAFETY: row `x < w`.
                unsafe { rows.row(x) }
            }).collect();
            for p in 0..kc {
                // SAFETY: step `p < kc` of the panel: `width` values.
                let panel_row = unsafe { std::slice::from_raw_parts_mut(dst.add(p * width), width) };
                for (d, &start) in panel_row.iter_mut().zip(&starts) {
                    // SAFETY: `p < kc`, and each row holds `kc` values.
                    *d = unsafe { *start.add(p) };
                }
                panel_row[w..].fill(0.0);
            }
        }

        /// `driver::Element::micro`.
        ///
        /// # Safety
        /// AVX2 and FMA must be available; otherwise as for `Element::micro`.
        #[allow(clippy::too_many_arguments)]
        #[target_feature(enable = "avx2,fma")]
        pub(in super::super) unsafe fn micro(
            h: usize,
            kc: usize,
            a: *const $t,
            b: *const $t,
            c: *mut $t,
            ldc: usize,
            w: usize,
            overwrite: bool,
        ) {
            // SAFETY: forwarded from the caller.
            unsafe { tile(h, kc, a, Strided { base: b, stride: NR }, c, ldc, w, overwrite) }
        }

        /// `driver::Element::micro_rows`.
        ///
        /// # Safety
        /// AVX2 and FMA must be available; otherwise as for `Element::micro_rows`.
        #[allow(clippy::too_many_arguments)]
        #[target_feature(enable = "avx2,fma")]
        pub(in super::super) unsafe fn micro_rows(
            h: usize,
            kc: usize,
            a: *const $t,
            src: *const $t,
            offsets: *const usize,
            c: *mut $t,
            ldc: usize,
            w: usize,
            overwrite: bool,
        ) {
            // SAFETY: forwarded from the caller.
            unsafe { tile(h, kc, a, Windows { src, offsets }, c, ldc, w, overwrite) }
        }

        /// `driver::Element::dot`: row by row, each of the `nk` sums in a pair of ymm registers
        /// standing for the AVX-512 kernel's one zmm register (see the module doc).
        ///
        /// # Safety
        /// AVX2 and FMA must be available; otherwise as for `Element::dot`.
        #[allow(clippy::too_many_arguments)]
        #[target_feature(enable = "avx2,fma")]
        pub(in super::super) unsafe fn dot(
            mi: usize,
            n: usize,
            a: *const $t,
            lda: usize,
            src: *const $t,
            offsets: &[usize; DOT_NK],
            c: *mut $t,
            ldc: usize,
            nk: usize,
            accumulate: bool,
        ) {
            for i in 0..mi {
                let mut acc = [[$zero(); 2]; DOT_NK];
                for j in (0..n).step_by(2 * $l) {
                    let left = n - j;
                    // SAFETY (the loads): lanes `j..min(j + 2·$l, n)` of row `i` of `a` and of
                    // the windows, which the caller vouched for.
                    let load = |p: *const $t| unsafe {
                        if left >= 2 * $l {
                            ($load(p), $load(p.add($l)))
                        } else {
                            let (m0, m1) = (mask(left.min($l)), mask(left.saturating_sub($l)));
                            ($mload(p, m0), $mload(p.add($l), m1))
                        }
                    };
                    // SAFETY: element `j` of row `i < mi`.
                    let (a0, a1) = load(unsafe { a.add(i * lda + j) });
                    for (sum, &off) in acc.iter_mut().zip(offsets) {
                        // SAFETY: element `j` of window `off`.
                        let (b0, b1) = load(unsafe { src.add(off + j) });
                        sum[0] = $fmadd(a0, b0, sum[0]);
                        sum[1] = $fmadd(a1, b1, sum[1]);
                    }
                }
                for (k, sum) in acc.iter().take(nk).enumerate() {
                    // The tree of `avx512::lane_sums`: its first level adds the zmm register's
                    // two halves, lane by lane; then lanes `m` and `m + len` for len = $l/2, …, 1.
                    let mut lanes = [0.0 as $t; $l];
                    // SAFETY: `lanes` holds exactly one vector.
                    unsafe { $store(lanes.as_mut_ptr(), $add(sum[0], sum[1])) };
                    let mut len = $l;
                    while len > 1 {
                        len /= 2;
                        for m in 0..len {
                            lanes[m] += lanes[m + len];
                        }
                    }
                    // SAFETY: element `(i, k)`, `i < mi`, `k < nk`, of the caller's C block.
                    unsafe {
                        let cp = c.add(i * ldc + k);
                        *cp = if accumulate { *cp + lanes[0] } else { lanes[0] };
                    }
                }
            }
        }
    };
}

pub(super) mod f32_kernel {
    use super::*;
    kernel!(
        f32,
        lanes = 8,
        zero = _mm256_setzero_ps,
        set1 = _mm256_set1_ps,
        fmadd = _mm256_fmadd_ps,
        add = _mm256_add_ps,
        load = _mm256_loadu_ps,
        store = _mm256_storeu_ps,
        mask_load = _mm256_maskload_ps,
        mask_store = _mm256_maskstore_ps,
        mask_int = i32
    );
}

pub(super) mod f64_kernel {
    use super::*;
    kernel!(
        f64,
        lanes = 4,
        zero = _mm256_setzero_pd,
        set1 = _mm256_set1_pd,
        fmadd = _mm256_fmadd_pd,
        add = _mm256_add_pd,
        load = _mm256_loadu_pd,
        store = _mm256_storeu_pd,
        mask_load = _mm256_maskload_pd,
        mask_store = _mm256_maskstore_pd,
        mask_int = i64
    );
}

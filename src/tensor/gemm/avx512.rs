//! AVX-512 micro-kernels: one `H × NR` tile of C from an `H × kc` panel of A and `kc` rows of
//! `NR` values of B, with `H <= MR = 14` rows and `NR` = two zmm registers of columns; and the
//! dot-product kernel of `gemm_rows_t`.
//!
//! Each of the `H` rows keeps two accumulators, so a full tile holds 28 zmm accumulators plus two
//! registers for the row of B; each step `p` loads the B row once and broadcasts each A value
//! straight from memory into its two FMAs (`vfmadd231ps zmm, zmm, [a]{1to16}`). The `kc` products
//! of a block are summed in the registers in order `p = 0, 1, ...`, starting from zero, and the
//! block sum is then either stored or added to C, so an element's rounding never depends on which
//! tile or thread computed it. The rows of B come from a packed panel (`Strided`) or straight from
//! the windows of a `Rows` operand (`Windows`); lanes past the tile's width are masked off in the
//! loads as well as the stores, so a window may end right after its last column.

use super::driver::{DOT_MI, DOT_NK};
use super::source::{dispatch, RowSource, Strided, Windows};
use std::arch::x86_64::*;

/// Generates the kernels of one element type: the const-generic tile kernel, the dot-product
/// kernel and the transposing copy, and the entry points `driver::Element` calls (which dispatch
/// a panel height `h` to the tile kernel).
macro_rules! kernel {
    ($t:ty, lanes = $l:expr, mask = $mask:ty, zero = $zero:ident,
     set1 = $set1:ident, fmadd = $fmadd:ident, add = $add:ident, maskz_load = $mload:ident,
     mask_store = $mstore:ident, vector = $v:ty, index = $idx:ty,
     permute2 = $perm:ident,
     stages = [$($d:literal),*], folds = [$($f:literal),*]) => {
        /// One stage of the in-register `$l × $l` transpose: swaps bit `log2(D)` of the row
        /// index with the same bit of the lane index, i.e. rows `i` and `i + D` (bit clear in
        /// `i`) trade their off-diagonal lanes. The stages for `D = 1, 2, 4, ...` together
        /// transpose the block, in any order.
        #[target_feature(enable = "avx512f")]
        #[inline]
        fn swap_stage<const D: usize>(r: &mut [$v; $l]) {
            let lo: [$idx; $l] = std::array::from_fn(|l| (if l & D == 0 { l } else { $l + l - D }) as $idx);
            let hi: [$idx; $l] = std::array::from_fn(|l| (if l & D == 0 { l + D } else { $l + l }) as $idx);
            // SAFETY: each index array is exactly one 64-byte vector.
            let (lo, hi) = unsafe { (_mm512_loadu_si512(lo.as_ptr().cast()), _mm512_loadu_si512(hi.as_ptr().cast())) };
            for i in 0..$l {
                if i & D == 0 {
                    let (a, b) = (r[i], r[i + D]);
                    r[i] = $perm(a, lo, b);
                    r[i + D] = $perm(a, hi, b);
                }
            }
        }

        /// One stage of [`lane_sums`]: the first `D` vectors absorb the next `D`, vector `i`
        /// taking, lane by lane, the pairwise sums that [`swap_stage`] would have left in
        /// vectors `i` and `i + D` (so that lane `l` keeps summing the vector it stood for).
        #[target_feature(enable = "avx512f")]
        #[inline]
        fn fold_stage<const D: usize>(r: &mut [$v; $l]) {
            let lo: [$idx; $l] = std::array::from_fn(|l| (if l & D == 0 { l } else { $l + l - D }) as $idx);
            let hi: [$idx; $l] = std::array::from_fn(|l| (if l & D == 0 { l + D } else { $l + l }) as $idx);
            // SAFETY: each index array is exactly one 64-byte vector.
            let (lo, hi) = unsafe { (_mm512_loadu_si512(lo.as_ptr().cast()), _mm512_loadu_si512(hi.as_ptr().cast())) };
            for i in 0..D {
                let (a, b) = (r[i], r[i + D]);
                r[i] = $add($perm(a, lo, b), $perm(a, hi, b));
            }
        }

        /// Lane `l` of the result is the sum of the lanes of `v[l]`, added in a fixed tree
        /// (`$l − 1` vector additions for all `$l` sums, where one horizontal sum per vector
        /// would take `log2($l)` shuffles and additions each).
        #[target_feature(enable = "avx512f")]
        #[inline]
        fn lane_sums(mut v: [$v; $l]) -> $v {
            $(fold_stage::<$f>(&mut v);)*
            v[0]
        }

        /// `dst[p * width + x] = rows.row(x)[p]` for `p < kc`, `x < w`, and `0` for
        /// `w <= x < width`: a transposing copy, `$l × $l` blocks at a time, each loaded as
        /// `$l` rows, transposed in registers and stored as `$l` rows.
        ///
        /// # Safety
        /// AVX-512F must be available, `w >= 1`; each row `x < w` must address `kc` values, and
        /// `dst` `kc * width` writable values.
        #[target_feature(enable = "avx512f")]
        unsafe fn transpose_pack(rows: impl RowSource<$t>, kc: usize, w: usize, width: usize, dst: *mut $t) {
            let mask = |n: usize| ((1u32 << n) - 1) as $mask;
            for x0 in (0..width).step_by($l) {
                let x_mask = mask($l.min(width - x0));
                for p0 in (0..kc).step_by($l) {
                    let steps = $l.min(kc - p0);
                    // Rows past `w` load as zero (mask 0, from a clamped, valid address), and
                    // steps past `kc` are not stored: fixed trip counts keep `r` in registers.
                    for x in 0..$l.min(w.saturating_sub(x0)) {
                        // Rows are far apart, so fetch each one well ahead (a hint; never faults).
                        // SAFETY: row `x0 + x < w`.
                        let ahead = unsafe { rows.row(x0 + x) }.wrapping_add(p0 + 4 * $l);
                        _mm_prefetch::<_MM_HINT_T0>(ahead.cast());
                    }
                    let r: [$v; $l] = std::array::from_fn(|x| {
                        let row_mask = if x0 + x < w { mask(steps) } else { 0 };
                        // SAFETY: row `min(x0 + x, w - 1) < w`, values `p0..p0 + steps` of it.
                        unsafe { $mload(row_mask, rows.row((x0 + x).min(w - 1)).add(p0)) }
                    });
                    let mut r = r;
                    $(swap_stage::<$d>(&mut r);)*
                    for (q, col) in r.iter().enumerate() {
                        let m = if q < steps { x_mask } else { 0 };
                        // SAFETY: step `min(p0 + q, kc - 1) < kc`, lanes `x0..width` of it.
                        unsafe { $mstore(dst.add((p0 + q).min(kc - 1) * width + x0), m, *col) };
                    }
                }
            }
        }

        /// `c[i * ldc + j] (+)= Σ_p a[p * H + i] · B[p][j]` for `i < H`, `j < w`, with row `p` of
        /// B at `rows.row(p)`.
        ///
        /// # Safety
        /// AVX-512F must be available; `a` must address `kc * H` values, every row `p < kc` of
        /// `rows` `w <= NR` readable values, and `c` rows `0..H` of `w` writable values at stride
        /// `ldc`.
        #[allow(clippy::too_many_arguments)]
        #[target_feature(enable = "avx512f")]
        unsafe fn tile<const H: usize>(
            kc: usize,
            a: *const $t,
            rows: impl RowSource<$t>,
            c: *mut $t,
            ldc: usize,
            w: usize,
            overwrite: bool,
        ) {
            // Lanes past `w` are masked off: masked loads and stores never touch those addresses.
            let m0 = ((1u32 << w.min($l)) - 1) as $mask;
            let m1 = ((1u32 << w.saturating_sub($l)) - 1) as $mask;
            let mut acc = [[$zero(); 2]; H];
            for p in 0..kc {
                // SAFETY: `p < kc`, so the B row `p` and the A column `p` are inside the operands
                // the caller vouched for, and only the first `w` lanes of the row are read.
                unsafe {
                    let bp = rows.row(p);
                    let (b0, b1) = ($mload(m0, bp), $mload(m1, bp.add($l)));
                    let ap = a.add(p * H);
                    for (i, row) in acc.iter_mut().enumerate() {
                        let ai = $set1(*ap.add(i));
                        row[0] = $fmadd(ai, b0, row[0]);
                        row[1] = $fmadd(ai, b1, row[1]);
                    }
                }
            }
            for (i, row) in acc.iter().enumerate() {
                // SAFETY: row `i < H` of the C tile, with only the first `w` lanes enabled.
                unsafe {
                    let cp = c.add(i * ldc);
                    let (mut r0, mut r1) = (row[0], row[1]);
                    if !overwrite {
                        r0 = $add($mload(m0, cp), r0);
                        r1 = $add($mload(m1, cp.add($l)), r1);
                    }
                    $mstore(cp, m0, r0);
                    $mstore(cp.add($l), m1, r1);
                }
            }
        }

        /// `c[i * ldc + k] (+)= Σ_j a[i * lda + j] · src[offsets[k] + j]` for `i < MI`, `k < nk`,
        /// `j < n`: each of the `MI × DOT_NK` sums runs lane-wise over `j` in one zmm register
        /// (lane `l` sums the `j ≡ l` in order), then across its lanes by [`lane_sums`].
        ///
        /// # Safety
        /// AVX-512F must be available; rows `0..MI` of `a` and every window `offsets[k]` must
        /// address `n` readable values, and `c` rows `0..MI` of `nk <= DOT_NK` writable values
        /// at stride `ldc`.
        #[allow(clippy::too_many_arguments)]
        #[target_feature(enable = "avx512f")]
        unsafe fn dot_tile<const MI: usize>(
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
            let mut acc = [[$zero(); DOT_NK]; MI];
            for j in (0..n).step_by($l) {
                let m = ((1u32 << (n - j).min($l)) - 1) as $mask;
                // SAFETY: lanes `j..min(j + L, n)` of rows the caller vouched for.
                let av: [$v; MI] = std::array::from_fn(|i| unsafe { $mload(m, a.add(i * lda + j)) });
                for (k, &off) in offsets.iter().enumerate() {
                    // SAFETY: as above, for window `k`.
                    let bv = unsafe { $mload(m, src.add(off + j)) };
                    for (row, &ai) in acc.iter_mut().zip(&av) {
                        row[k] = $fmadd(ai, bv, row[k]);
                    }
                }
            }
            // Accumulator `i·DOT_NK + k` is summed into `sums[i·DOT_NK + k]`, `$l` at a time.
            let mut sums = [0.0 as $t; DOT_MI * DOT_NK];
            for (g, group) in sums.chunks_exact_mut($l).enumerate() {
                let v = std::array::from_fn(|l| {
                    let (i, k) = ((g * $l + l) / DOT_NK, (g * $l + l) % DOT_NK);
                    if i < MI { acc[i][k] } else { $zero() }
                });
                // SAFETY: `group` holds exactly `$l` values.
                unsafe { $mstore(group.as_mut_ptr(), !0, lane_sums(v)) };
            }
            for (i, row) in sums.chunks_exact(DOT_NK).take(MI).enumerate() {
                for (k, &sum) in row.iter().take(nk).enumerate() {
                    // SAFETY: element `(i, k)`, `i < MI`, `k < nk`, of the caller's C block.
                    unsafe {
                        let cp = c.add(i * ldc + k);
                        *cp = if accumulate { *cp + sum } else { sum };
                    }
                }
            }
        }

        /// Columns of B per panel: two vectors.
        const NR: usize = 2 * $l;

        /// `driver::Element::pack_columns`.
        ///
        /// # Safety
        /// AVX-512F must be available; otherwise as for `Element::pack_columns`.
        #[target_feature(enable = "avx512f")]
        pub(in super::super) unsafe fn pack_columns(
            src: *const $t,
            ld: usize,
            kc: usize,
            w: usize,
            width: usize,
            dst: *mut $t,
        ) {
            let rows = Strided { base: src, stride: ld };
            // SAFETY: forwarded from the caller.
            unsafe { transpose_pack(rows, kc, w, width, dst) }
        }

        /// `driver::Element::pack_windows`.
        ///
        /// # Safety
        /// AVX-512F must be available; otherwise as for `Element::pack_windows`.
        #[target_feature(enable = "avx512f")]
        pub(in super::super) unsafe fn pack_windows(
            src: *const $t,
            offsets: *const usize,
            kc: usize,
            w: usize,
            width: usize,
            dst: *mut $t,
        ) {
            // SAFETY: forwarded from the caller.
            unsafe { transpose_pack(Windows { src, offsets }, kc, w, width, dst) }
        }

        /// `driver::Element::micro`.
        ///
        /// # Safety
        /// AVX-512F must be available; otherwise as for `Element::micro`.
        #[allow(clippy::too_many_arguments)]
        #[target_feature(enable = "avx512f")]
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
            let rows = Strided { base: b, stride: NR };
            // SAFETY: the caller upholds `tile`'s contract for height `h`.
            unsafe {
                dispatch!(h, tile, (kc, a, rows, c, ldc, w, overwrite), 1 2 3 4 5 6 7 8 9 10 11 12 13 14)
            }
        }

        /// `driver::Element::micro_rows`.
        ///
        /// # Safety
        /// AVX-512F must be available; otherwise as for `Element::micro_rows`.
        #[allow(clippy::too_many_arguments)]
        #[target_feature(enable = "avx512f")]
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
            let rows = Windows { src, offsets };
            // SAFETY: as for `micro`.
            unsafe {
                dispatch!(h, tile, (kc, a, rows, c, ldc, w, overwrite), 1 2 3 4 5 6 7 8 9 10 11 12 13 14)
            }
        }

        /// `driver::Element::dot`.
        ///
        /// # Safety
        /// AVX-512F must be available; otherwise as for `Element::dot`.
        #[allow(clippy::too_many_arguments)]
        #[target_feature(enable = "avx512f")]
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
            // SAFETY: the caller upholds `dot_tile`'s contract for `mi` rows.
            unsafe { dispatch!(mi, dot_tile, (n, a, lda, src, offsets, c, ldc, nk, accumulate), 1 2 3 4) }
        }
    };
}

pub(super) mod f32_kernel {
    use super::*;
    kernel!(
        f32,
        lanes = 16,
        mask = __mmask16,
        zero = _mm512_setzero_ps,
        set1 = _mm512_set1_ps,
        fmadd = _mm512_fmadd_ps,
        add = _mm512_add_ps,
        maskz_load = _mm512_maskz_loadu_ps,
        mask_store = _mm512_mask_storeu_ps,
        vector = __m512,
        index = i32,
        permute2 = _mm512_permutex2var_ps,
        stages = [1, 2, 4, 8],
        folds = [8, 4, 2, 1]
    );
}

pub(super) mod f64_kernel {
    use super::*;
    kernel!(
        f64,
        lanes = 8,
        mask = __mmask8,
        zero = _mm512_setzero_pd,
        set1 = _mm512_set1_pd,
        fmadd = _mm512_fmadd_pd,
        add = _mm512_add_pd,
        maskz_load = _mm512_maskz_loadu_pd,
        mask_store = _mm512_mask_storeu_pd,
        vector = __m512d,
        index = i64,
        permute2 = _mm512_permutex2var_pd,
        stages = [1, 2, 4],
        folds = [4, 2, 1]
    );
}

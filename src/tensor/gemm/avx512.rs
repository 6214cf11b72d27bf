//! AVX-512 micro-kernels: one `H × NR` tile of C from an `H × kc` panel of A and a `kc × NR`
//! panel of B, with `H <= MR = 14` rows and `NR` = two zmm registers of columns.
//!
//! Each of the `H` rows keeps two accumulators, so a full tile holds 28 zmm accumulators plus two
//! registers for the row of B; each step `p` loads the B row once and broadcasts each A value
//! straight from memory into its two FMAs (`vfmadd231ps zmm, zmm, [a]{1to16}`). The `kc` products
//! of a block are summed in the registers in order `p = 0, 1, ...`, starting from zero, and the
//! block sum is then either stored or added to C, so an element's rounding never depends on which
//! tile or thread computed it.

use super::driver::Element;
use std::arch::x86_64::*;

/// `f::<h>(args)` for a runtime `h` among the listed constants.
macro_rules! dispatch {
    ($h:expr, $f:ident, $args:tt, $($n:literal)*) => {
        match $h {
            $($n => $f::<$n> $args,)*
            h => unreachable!("gemm: panel height {h} outside the kernel's range"),
        }
    };
}

/// Generates a const-generic tile kernel for one element type, and the `Element` impl that
/// dispatches a panel height `h` to it.
macro_rules! kernel {
    ($t:ty, $kc:expr, lanes = $l:expr, mask = $mask:ty, zero = $zero:ident, load = $load:ident,
     set1 = $set1:ident, fmadd = $fmadd:ident, add = $add:ident, maskz_load = $mload:ident,
     mask_store = $mstore:ident, vector = $v:ty, index = $idx:ty, permute2 = $perm:ident,
     stages = [$($d:literal),*]) => {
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

        /// `dst[p * width + x] = src[x * ld + p]` for `p < kc`, `x < w`, and `0` for
        /// `w <= x < width`: a transposing copy, `$l × $l` blocks at a time, each loaded as
        /// `$l` rows, transposed in registers and stored as `$l` rows.
        ///
        /// # Safety
        /// AVX-512F must be available, `w >= 1`; `src` must address `kc` values at each of
        /// `x * ld`, `x < w`, and `dst` `kc * width` writable values.
        #[target_feature(enable = "avx512f")]
        unsafe fn transpose_pack(src: *const $t, ld: usize, kc: usize, w: usize, width: usize, dst: *mut $t) {
            let mask = |n: usize| ((1u32 << n) - 1) as $mask;
            for x0 in (0..width).step_by($l) {
                let x_mask = mask($l.min(width - x0));
                for p0 in (0..kc).step_by($l) {
                    let steps = $l.min(kc - p0);
                    // Rows past `w` load as zero (mask 0, from a clamped, valid address), and
                    // steps past `kc` are not stored: fixed trip counts keep `r` in registers.
                    for x in 0..$l.min(w.saturating_sub(x0)) {
                        // Rows are far apart, so fetch each one well ahead (a hint; never faults).
                        let ahead = src.wrapping_add((x0 + x) * ld + p0 + 4 * $l);
                        _mm_prefetch::<_MM_HINT_T0>(ahead.cast());
                    }
                    let r: [$v; $l] = std::array::from_fn(|x| {
                        let row_mask = if x0 + x < w { mask(steps) } else { 0 };
                        // SAFETY: row `min(x0 + x, w - 1) < w`, values `p0..p0 + steps` of it.
                        unsafe { $mload(row_mask, src.add((x0 + x).min(w - 1) * ld + p0)) }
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

        /// `c[i * ldc + j] (+)= Σ_p a[p * H + i] · b[p * NR + j]` for `i < H`, `j < w`.
        ///
        /// # Safety
        /// AVX-512F must be available; `a` must address `kc * H` values, `b` `kc * NR` values
        /// aligned to 64 bytes, and `c` rows `0..H` of `w <= NR` writable values at stride `ldc`.
        #[target_feature(enable = "avx512f")]
        unsafe fn tile<const H: usize>(
            kc: usize,
            a: *const $t,
            b: *const $t,
            c: *mut $t,
            ldc: usize,
            w: usize,
            overwrite: bool,
        ) {
            let mut acc = [[$zero(); 2]; H];
            for p in 0..kc {
                // SAFETY: `p < kc`, so the B row `p` and the A column `p` are inside the panels
                // the caller vouched for; B rows start on 64-byte boundaries (NR lanes each).
                unsafe {
                    let bp = b.add(p * 2 * $l);
                    let (b0, b1) = ($load(bp), $load(bp.add($l)));
                    let ap = a.add(p * H);
                    for (i, row) in acc.iter_mut().enumerate() {
                        let ai = $set1(*ap.add(i));
                        row[0] = $fmadd(ai, b0, row[0]);
                        row[1] = $fmadd(ai, b1, row[1]);
                    }
                }
            }
            // Lanes past `w` are masked off: masked loads and stores never touch those addresses.
            let m0 = ((1u32 << w.min($l)) - 1) as $mask;
            let m1 = ((1u32 << w.saturating_sub($l)) - 1) as $mask;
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

        impl Element for $t {
            const MR: usize = 14;
            const NR: usize = 2 * $l;
            const KC: usize = $kc;

            unsafe fn pack_columns(
                src: *const Self,
                ld: usize,
                kc: usize,
                w: usize,
                width: usize,
                dst: *mut Self,
            ) {
                // SAFETY: forwarded from the caller.
                unsafe { transpose_pack(src, ld, kc, w, width, dst) }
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
                // SAFETY: the caller upholds `tile`'s contract for height `h` (and has checked
                // that the CPU has AVX-512F).
                unsafe {
                    dispatch!(h, tile, (kc, a, b, c, ldc, w, overwrite), 1 2 3 4 5 6 7 8 9 10 11 12 13 14)
                }
            }
        }
    };
}

mod f32_kernel {
    use super::*;
    kernel!(
        f32,
        256,
        lanes = 16,
        mask = __mmask16,
        zero = _mm512_setzero_ps,
        load = _mm512_load_ps,
        set1 = _mm512_set1_ps,
        fmadd = _mm512_fmadd_ps,
        add = _mm512_add_ps,
        maskz_load = _mm512_maskz_loadu_ps,
        mask_store = _mm512_mask_storeu_ps,
        vector = __m512,
        index = i32,
        permute2 = _mm512_permutex2var_ps,
        stages = [1, 2, 4, 8]
    );
}

mod f64_kernel {
    use super::*;
    kernel!(
        f64,
        128,
        lanes = 8,
        mask = __mmask8,
        zero = _mm512_setzero_pd,
        load = _mm512_load_pd,
        set1 = _mm512_set1_pd,
        fmadd = _mm512_fmadd_pd,
        add = _mm512_add_pd,
        maskz_load = _mm512_maskz_loadu_pd,
        mask_store = _mm512_mask_storeu_pd,
        vector = __m512d,
        index = i64,
        permute2 = _mm512_permutex2var_pd,
        stages = [1, 2, 4]
    );
}

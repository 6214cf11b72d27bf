//! The portable path for CPUs without AVX-512: matrixmultiply's `sgemm`/`dgemm`.
//!
//! It is deterministic across thread counts too: matrixmultiply blocks with constants fixed per
//! micro-kernel (`kc`, `mc`, `nc` do not depend on its thread count), runs the K loop ("loop 4")
//! sequentially, and parallelises only the `mc` and `nr` loops, whose tiles of C are disjoint; it
//! uses its own thread pool, not rayon's.

use super::MatRef;

macro_rules! fallback {
    ($name:ident, $t:ty, $kernel:path) => {
        /// `c = a·b` (or `c += a·b`) with matrixmultiply; `c` is row-major `a.rows × b.cols`.
        pub(super) fn $name(a: MatRef<$t>, b: MatRef<$t>, c: &mut [$t], accumulate: bool) {
            assert!(
                a.cols == b.rows && c.len() == a.rows * b.cols,
                "gemm: operand shapes disagree"
            );
            let beta = if accumulate { 1.0 } else { 0.0 };
            // SAFETY: the views address only elements inside their slices (checked by the
            // callers' shapes) and `c` holds `a.rows * b.cols` elements with row stride `b.cols`.
            unsafe {
                $kernel(
                    a.rows,
                    a.cols,
                    b.cols,
                    1.0,
                    a.data.as_ptr(),
                    a.row_stride as isize,
                    a.col_stride as isize,
                    b.data.as_ptr(),
                    b.row_stride as isize,
                    b.col_stride as isize,
                    beta,
                    c.as_mut_ptr(),
                    b.cols as isize,
                    1,
                )
            }
        }
    };
}

fallback!(sgemm, f32, matrixmultiply::sgemm);
fallback!(dgemm, f64, matrixmultiply::dgemm);

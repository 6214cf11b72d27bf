//! General matrix multiplication `C = A·B (+ C)` on strided operands.
//!
//! This is the one kernel that dominates the run time of the network (every convolution is an
//! im2col followed by a GEMM), so it is the one place with per-type code.

use super::Float;

#[cfg(target_arch = "x86_64")]
mod avx512;
#[cfg(target_arch = "x86_64")]
mod driver;
mod fallback;
#[cfg(target_arch = "x86_64")]
mod pack;
#[cfg(test)]
mod tests;

/// A read-only strided matrix view: element `(i, j)` is `data[i * row_stride + j * col_stride]`.
/// A transpose is the same data with the strides swapped.
#[derive(Clone, Copy, Debug)]
pub struct MatRef<'a, T> {
    pub data: &'a [T],
    pub rows: usize,
    pub cols: usize,
    pub row_stride: usize,
    pub col_stride: usize,
}

impl<'a, T> MatRef<'a, T> {
    /// A contiguous row-major `rows × cols` matrix.
    pub fn row_major(data: &'a [T], rows: usize, cols: usize) -> Self {
        Self {
            data,
            rows,
            cols,
            row_stride: cols,
            col_stride: 1,
        }
    }

    /// The transposed view (no copy).
    pub fn t(self) -> Self {
        Self {
            data: self.data,
            rows: self.cols,
            cols: self.rows,
            row_stride: self.col_stride,
            col_stride: self.row_stride,
        }
    }
}

/// Element types with a GEMM kernel.
pub trait Gemm: Sized {
    /// `c = a·b`, or `c += a·b` if `accumulate`; `c` is row-major `a.rows × b.cols`.
    fn gemm(a: MatRef<Self>, b: MatRef<Self>, c: &mut [Self], accumulate: bool);
}

/// `c = a·b` (or `c += a·b`), with `c` row-major and contiguous. Panics with both shapes if the
/// inner dimensions or the output length disagree.
pub fn gemm<T: Float>(a: MatRef<T>, b: MatRef<T>, c: &mut [T], accumulate: bool) {
    if a.cols != b.rows || c.len() != a.rows * b.cols {
        panic!(
            "gemm: cannot multiply {}x{} by {}x{} into {} elements",
            a.rows,
            a.cols,
            b.rows,
            b.cols,
            c.len()
        );
    }
    if a.rows == 0 || b.cols == 0 {
        return;
    }
    if a.cols == 0 {
        if !accumulate {
            c.iter_mut().for_each(|v| *v = T::zero());
        }
        return;
    }
    T::gemm(a, b, c, accumulate)
}

macro_rules! impl_gemm {
    ($t:ty, $fallback:path) => {
        impl Gemm for $t {
            fn gemm(a: MatRef<Self>, b: MatRef<Self>, c: &mut [Self], accumulate: bool) {
                #[cfg(target_arch = "x86_64")]
                if is_x86_feature_detected!("avx512f") {
                    // SAFETY: AVX-512F was detected at run time.
                    return unsafe { driver::gemm(a, b, c, accumulate) };
                }
                $fallback(a, b, c, accumulate)
            }
        }
    };
}

impl_gemm!(f32, fallback::sgemm);
impl_gemm!(f64, fallback::dgemm);

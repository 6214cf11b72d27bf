//! General matrix multiplication `C = A·B (+ C)` on strided operands.
//!
//! This is the one kernel that dominates the run time of the network (every convolution is an
//! im2col followed by a GEMM), so it is the one place with per-type code.
//!
//! # Implementation
//! On x86-64 CPUs with AVX-512F (detected at run time) both `f32` and `f64` use our own BLIS-style
//! kernel (`driver`, `pack`, `avx512`). On x86-64 CPUs without it but with AVX2 and FMA the same
//! driver runs AVX2 kernels (`avx2`) that do the same floating-point operations on every element
//! of C in the same order, so that results — a convolution, a training run — are bit-identical
//! on both kinds of CPU. Elsewhere they fall back to matrixmultiply (`fallback`): deterministic
//! too, but rounded differently.
//!
//! **Micro-kernel** (`avx512`): a tile of `h <= MR = 14` rows × `NR` columns of C, `NR` being two
//! zmm vectors (32 `f32` or 16 `f64`). Its 28 accumulators, two B vectors and one broadcast A
//! value fill the 32 zmm registers; each step `p` is 28 FMAs against 2 vector loads and 14
//! broadcasts, so it is FMA-bound (~170 of the ~210 GFLOP/s f32 peak of one core here).
//!
//! **Blocking** (`driver`), loops from the outside in:
//! - `MC = 448` rows of A (32 panels) × `KB = 2048` of K are packed once into `MR`-row panels
//!   (3.5 MiB in f32), shared read-only by all tasks;
//! - `NC = 2048` columns of B × `KC` of K (`KC = 256` in f32, 128 in f64) are packed into
//!   `NR`-column panels (2 MiB), one `KC` step at a time; B's rows are read whole, in strips;
//! - that step's `mc × nc` block of C is split into at least 8 tiles (2 to 8 B panels wide) where
//!   the shape allows, and the tiles run in parallel; in a tile each B panel (32 KiB
//!   in f32) stays in L1 while the A panels (`14 × 256`, 14 KiB each) stream from L2 past it;
//!   with the loops the other way round (A panel outer) the kernel ran ~35 % slower here, as a
//!   14 KiB A panel plus a 32 KiB B panel do not both fit in L1.
//!
//! Products under `m·n·k = 2^21` run entirely on the calling thread.
//!
//! **Packed left operands** ([`PackedA`], [`gemm_packed`]): a matrix that is the left operand of
//! many products (a Winograd convolution's transformed weights, once per tile band) is packed
//! once into the blocks above; the products then only pack B.
//!
//! **Window operands** ([`gemm_rows`], [`gemm_rows_t`]): a B whose row `k` is the window
//! `src[offsets[k]..][..cols]` of one slice — the im2col matrix of a stride-1 convolution, read in
//! place (`conv::window`). `gemm_rows` packs A as above and the micro-kernel loads each B row from
//! its window instead of from a packed panel; `gemm_rows_t` (`A·Bᵀ`, the weight gradient) runs
//! `4 × 6` dot products at a time, each summed lane-wise in one register and then across its
//! lanes. Both run on the calling thread (their callers parallelise over tiles of the image).
//!
//! # Determinism
//! Every element of C is computed by one micro-kernel call per `KC` step, and only one task ever
//! owns a tile of C. Within a step the kernel sums `p = 0..kc` in order into a register that
//! starts at zero, then stores that sum (first step of `c = a·b`) or adds it to C; the steps run
//! in order `0, KC, 2·KC, ...` (the K loop is never split across tasks, and `KB` is a multiple of
//! `KC`). So each element is `((c0 + s_0) + s_1) + ...` with the same `s_i`, rounded the same
//! way, whatever the tiling, the thread count or the scheduling; all block and tile sizes are
//! constants or functions of the shape alone. Tests check bit equality for 1, 2 and 3 threads,
//! and that both kernels give exactly the bits of a scalar evaluation of that order
//! (`f32::mul_add` per product).
//! (The fallback is deterministic for the same reasons; see `fallback`.)

use super::Float;

#[cfg(target_arch = "x86_64")]
mod avx2;
#[cfg(target_arch = "x86_64")]
mod avx512;
#[cfg(target_arch = "x86_64")]
mod driver;
mod fallback;
#[cfg(target_arch = "x86_64")]
mod pack;
#[cfg(target_arch = "x86_64")]
mod source;
#[cfg(test)]
mod tests;

/// A read-only strided matrix view: element `(i, j)` is `data[i * row_stride + j * col_stride]`.
/// A transpose is the same data with the strides swapped.
#[derive(Clone, Copy, Debug)]
pub struct MatRef<'a, T> {
    /// The backing slice; it must hold every element the strides address.
    pub data: &'a [T],
    /// Number of rows.
    pub rows: usize,
    /// Number of columns.
    pub cols: usize,
    /// Distance in `data` between element `(i, j)` and `(i + 1, j)`.
    pub row_stride: usize,
    /// Distance in `data` between element `(i, j)` and `(i, j + 1)`.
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

/// A `offsets.len() × cols` matrix whose row `k` is the window `src[offsets[k]..][..cols]` of
/// one slice (windows may overlap).
#[derive(Clone, Copy, Debug)]
pub struct Rows<'a, T> {
    /// The slice the windows are taken from.
    pub src: &'a [T],
    /// The start in `src` of each row's window; its length is the number of rows.
    pub offsets: &'a [usize],
    /// Number of columns: the length of every window.
    pub cols: usize,
}

impl<T: Copy> Rows<'_, T> {
    /// The matrix written out, row-major.
    fn to_vec(self) -> Vec<T> {
        self.offsets
            .iter()
            .flat_map(|&o| self.src[o..o + self.cols].iter().copied())
            .collect()
    }

    /// Panics, naming `op`, if a window runs past the end of `src`.
    fn check(&self, op: &str) {
        let last = self.offsets.iter().max().map_or(0, |&o| o + self.cols);
        if last > self.src.len() {
            panic!(
                "{op}: a window ends at {last}, past the {} source values",
                self.src.len()
            );
        }
    }
}

/// A matrix packed once as the left operand of many products ([`gemm_packed`]): what [`gemm`]
/// packs again on every call. Products with it are bit-identical to `gemm` with the matrix.
pub struct PackedA<T> {
    rows: usize,
    cols: usize,
    packed: Packed<T>,
}

/// The kernel's packed blocks, or a row-major copy for the fallback.
enum Packed<T> {
    #[cfg(target_arch = "x86_64")]
    Blocks(driver::PackedBlocks<T>),
    RowMajor(Vec<T>),
}

impl<T: Float> PackedA<T> {
    /// Packs `a`.
    pub fn new(a: MatRef<T>) -> Self {
        T::pack_a(a)
    }

    /// Rows and columns of the matrix.
    pub fn shape(&self) -> (usize, usize) {
        (self.rows, self.cols)
    }
}

/// Element types with a GEMM kernel.
pub trait Gemm: Sized {
    /// `a` packed for [`Gemm::gemm_packed`].
    fn pack_a(a: MatRef<Self>) -> PackedA<Self>;
    /// `c = a·b`, or `c += a·b` if `accumulate` (shapes already checked).
    fn gemm_packed(a: &PackedA<Self>, b: MatRef<Self>, c: &mut [Self], accumulate: bool);
    /// `c = a·b`, or `c += a·b` if `accumulate`; `c` is row-major `a.rows × b.cols`.
    fn gemm(a: MatRef<Self>, b: MatRef<Self>, c: &mut [Self], accumulate: bool);
    /// `c = a·b`, `c` row-major `a.rows × b.cols` (shapes already checked).
    fn gemm_rows(a: MatRef<Self>, b: Rows<Self>, c: &mut [Self]);
    /// `c = a·bᵀ` (or `c += a·bᵀ`), `c` row-major `a.rows × b.offsets.len()` (shapes already
    /// checked).
    fn gemm_rows_t(a: MatRef<Self>, b: Rows<Self>, c: &mut [Self], accumulate: bool);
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

/// `c = a·b` (or `c += a·b`) for an `a` packed beforehand, with `c` row-major and contiguous;
/// bit-identical to [`gemm`] with the matrix `a` was packed from. Panics with both shapes if the
/// inner dimensions or the output length disagree.
pub fn gemm_packed<T: Float>(a: &PackedA<T>, b: MatRef<T>, c: &mut [T], accumulate: bool) {
    let (rows, cols) = a.shape();
    if cols != b.rows || c.len() != rows * b.cols {
        panic!(
            "gemm_packed: cannot multiply {rows}x{cols} by {}x{} into {} elements",
            b.rows,
            b.cols,
            c.len()
        );
    }
    if rows == 0 || b.cols == 0 {
        return;
    }
    if cols == 0 {
        if !accumulate {
            c.iter_mut().for_each(|v| *v = T::zero());
        }
        return;
    }
    T::gemm_packed(a, b, c, accumulate)
}

/// `c = a·b` for a window operand `b` (`c` row-major `a.rows × b.cols`), on the calling thread.
/// Panics with both shapes if they disagree or a window runs past `b.src`.
pub fn gemm_rows<T: Float>(a: MatRef<T>, b: Rows<T>, c: &mut [T]) {
    if a.cols != b.offsets.len() || c.len() != a.rows * b.cols {
        panic!(
            "gemm_rows: cannot multiply {}x{} by {}x{} into {} elements",
            a.rows,
            a.cols,
            b.offsets.len(),
            b.cols,
            c.len()
        );
    }
    b.check("gemm_rows");
    if a.rows == 0 || b.cols == 0 {
        return;
    }
    if a.cols == 0 {
        c.fill(T::zero());
        return;
    }
    T::gemm_rows(a, b, c)
}

/// `c = a·bᵀ` (or `c += a·bᵀ` if `accumulate`) for a window operand `b` (`c` row-major
/// `a.rows × b.offsets.len()`), on the calling thread. Panics with both shapes if they disagree
/// or a window runs past `b.src`.
pub fn gemm_rows_t<T: Float>(a: MatRef<T>, b: Rows<T>, c: &mut [T], accumulate: bool) {
    if a.cols != b.cols || c.len() != a.rows * b.offsets.len() {
        panic!(
            "gemm_rows_t: cannot multiply {}x{} by ({}x{})ᵀ into {} elements",
            a.rows,
            a.cols,
            b.offsets.len(),
            b.cols,
            c.len()
        );
    }
    b.check("gemm_rows_t");
    if a.rows == 0 || b.offsets.is_empty() {
        return;
    }
    T::gemm_rows_t(a, b, c, accumulate)
}

/// `a` with contiguous rows (a copy unless it already is), for the dot-product kernel.
#[cfg(target_arch = "x86_64")]
fn contiguous_rows<'a, T: Copy>(a: MatRef<'a, T>, copy: &'a mut Vec<T>) -> MatRef<'a, T> {
    let last_row_end = a
        .rows
        .checked_sub(1)
        .map_or(0, |r| r * a.row_stride + a.cols);
    if a.col_stride == 1 && last_row_end <= a.data.len() {
        return a;
    }
    *copy = (0..a.rows * a.cols)
        .map(|i| a.data[(i / a.cols) * a.row_stride + (i % a.cols) * a.col_stride])
        .collect();
    MatRef::row_major(copy, a.rows, a.cols)
}

macro_rules! impl_gemm {
    ($t:ty, $fallback:path) => {
        impl Gemm for $t {
            fn pack_a(a: MatRef<Self>) -> PackedA<Self> {
                #[cfg(target_arch = "x86_64")]
                if driver::available() {
                    // SAFETY: a kernel was detected at run time.
                    let blocks = unsafe { driver::pack_whole_a(a) };
                    return PackedA {
                        rows: a.rows,
                        cols: a.cols,
                        packed: Packed::Blocks(blocks),
                    };
                }
                let copy = (0..a.rows * a.cols)
                    .map(|i| a.data[(i / a.cols) * a.row_stride + (i % a.cols) * a.col_stride])
                    .collect();
                PackedA {
                    rows: a.rows,
                    cols: a.cols,
                    packed: Packed::RowMajor(copy),
                }
            }

            fn gemm_packed(a: &PackedA<Self>, b: MatRef<Self>, c: &mut [Self], accumulate: bool) {
                match &a.packed {
                    #[cfg(target_arch = "x86_64")]
                    // SAFETY: the blocks were packed by the kernel's path, so a kernel was detected.
                    Packed::Blocks(blocks) => unsafe {
                        driver::gemm_packed(blocks, b, c, accumulate)
                    },
                    Packed::RowMajor(copy) => {
                        let a_mat = MatRef::row_major(copy, a.rows, a.cols);
                        $fallback(a_mat, b, c, accumulate)
                    }
                }
            }

            fn gemm(a: MatRef<Self>, b: MatRef<Self>, c: &mut [Self], accumulate: bool) {
                #[cfg(target_arch = "x86_64")]
                if driver::available() {
                    // SAFETY: a kernel was detected at run time.
                    return unsafe { driver::gemm(a, b, c, accumulate) };
                }
                $fallback(a, b, c, accumulate)
            }

            fn gemm_rows(a: MatRef<Self>, b: Rows<Self>, c: &mut [Self]) {
                #[cfg(target_arch = "x86_64")]
                if driver::available() {
                    // SAFETY: a kernel was detected; `gemm::gemm_rows` checked the shapes.
                    return unsafe { driver::gemm_rows(a, b, c) };
                }
                let b_mat = b.to_vec();
                let k = b.offsets.len();
                $fallback(a, MatRef::row_major(&b_mat, k, b.cols), c, false)
            }

            fn gemm_rows_t(a: MatRef<Self>, b: Rows<Self>, c: &mut [Self], accumulate: bool) {
                #[cfg(target_arch = "x86_64")]
                if driver::available() {
                    let mut copy = Vec::new();
                    let a = contiguous_rows(a, &mut copy);
                    // SAFETY: a kernel was detected; `gemm::gemm_rows_t` checked the shapes and
                    // `a`'s rows are contiguous and inside its data.
                    return unsafe { driver::gemm_rows_t(a, b, c, accumulate) };
                }
                let b_mat = b.to_vec();
                let k = b.offsets.len();
                $fallback(a, MatRef::row_major(&b_mat, k, b.cols).t(), c, accumulate)
            }
        }
    };
}

impl_gemm!(f32, fallback::sgemm);
impl_gemm!(f64, fallback::dgemm);

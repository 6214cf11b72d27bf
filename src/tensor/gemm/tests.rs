//! GEMM against a naive triple loop in f64, over awkward shapes and strides, and bit-for-bit
//! determinism across thread counts.

use super::{gemm, gemm_rows, gemm_rows_t, MatRef, Rows};
use crate::tensor::Float;

/// Values in [-1, 1) with at most 24 significant bits (exact in f32), from a seeded LCG.
fn values<T: Float>(len: usize, seed: u64) -> Vec<T> {
    lcg_values(len, seed, 24)
}

/// Values in [-1, 1) with `bits` significant bits (at most 53; rounded to the element type),
/// from a seeded LCG.
fn lcg_values<T: Float>(len: usize, seed: u64, bits: u32) -> Vec<T> {
    let mut s = seed.wrapping_mul(0x9E37_79B9_7F4A_7C15) | 1;
    (0..len)
        .map(|_| {
            s = s
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            T::from_f64_lossy((s >> (64 - bits)) as f64 / (1u64 << (bits - 1)) as f64 - 1.0)
        })
        .collect()
}

/// How an operand is laid out in memory.
#[derive(Clone, Copy, Debug)]
enum Layout {
    RowMajor,
    /// Stored as its transpose, row-major, and viewed through `.t()` (`row_stride == 1`).
    Transposed,
    /// Row-major inside a wider buffer (row stride = cols + 3).
    Padded,
    /// Both strides above one: every other element of every other row.
    Sparse,
}

const LAYOUTS: [Layout; 4] = [
    Layout::RowMajor,
    Layout::Transposed,
    Layout::Padded,
    Layout::Sparse,
];

/// A `rows × cols` operand's backing data, in the given layout.
struct Operand<T> {
    data: Vec<T>,
    rows: usize,
    cols: usize,
    layout: Layout,
}

impl<T: Float> Operand<T> {
    fn new(rows: usize, cols: usize, layout: Layout, seed: u64) -> Self {
        let len = match layout {
            Layout::RowMajor | Layout::Transposed => rows * cols,
            Layout::Padded => rows * (cols + 3),
            Layout::Sparse => rows * cols * 4,
        };
        Self {
            data: values(len, seed),
            rows,
            cols,
            layout,
        }
    }

    fn view(&self) -> MatRef<'_, T> {
        let (rows, cols, data) = (self.rows, self.cols, &self.data[..]);
        match self.layout {
            Layout::RowMajor => MatRef::row_major(data, rows, cols),
            Layout::Transposed => MatRef::row_major(data, cols, rows).t(),
            Layout::Padded => MatRef {
                data,
                rows,
                cols,
                row_stride: cols + 3,
                col_stride: 1,
            },
            Layout::Sparse => MatRef {
                data,
                rows,
                cols,
                row_stride: 4 * cols,
                col_stride: 2,
            },
        }
    }
}

fn at<T: Float>(m: MatRef<T>, i: usize, j: usize) -> f64 {
    m.data[i * m.row_stride + j * m.col_stride].to_f64_exact()
}

/// `c0 + a·b` (or `a·b`) in f64, one sequential dot product per element.
fn naive<T: Float>(a: MatRef<T>, b: MatRef<T>, c0: &[T], accumulate: bool) -> Vec<f64> {
    let mut c = vec![0.0; a.rows * b.cols];
    for i in 0..a.rows {
        for j in 0..b.cols {
            let dot: f64 = (0..a.cols).map(|p| at(a, i, p) * at(b, p, j)).sum();
            let init = if accumulate {
                c0[i * b.cols + j].to_f64_exact()
            } else {
                0.0
            };
            c[i * b.cols + j] = init + dot;
        }
    }
    c
}

/// The largest |value| of an operand (at least a tiny positive number).
fn max_abs<T: Float>(m: MatRef<T>) -> f64 {
    let mut best = f64::MIN_POSITIVE;
    for i in 0..m.rows {
        for j in 0..m.cols {
            best = best.max(at(m, i, j).abs());
        }
    }
    best
}

/// Runs one product through `gemm` and compares it with `naive`.
///
/// Tolerance: each of the `k` running sums is rounded once (relative error `eps`: 6e-8 in f32,
/// 1.1e-16 in f64). With random signs those errors add like a random walk over partial sums that
/// grow like `sqrt(k)·max|a||b|`, and blocked summation keeps them shorter still, so the expected
/// error is well under `eps·k·max|a||b|`; `tol = 1e-5·sqrt(k)·max|a||b|` (f32, 1e-13 in f64) covers
/// that with a wide margin up to k ≈ 10^4, while a dropped, repeated or misplaced term (an error
/// around `max|a||b|/4`) exceeds it by over a hundred times.
fn check<T: Float>(
    m: usize,
    k: usize,
    n: usize,
    la: Layout,
    lb: Layout,
    accumulate: bool,
    seed: u64,
) {
    let a = Operand::<T>::new(m, k, la, seed);
    let b = Operand::<T>::new(k, n, lb, seed + 1);
    let c0 = values::<T>(m * n, seed + 2);
    let mut c = c0.clone();
    gemm(a.view(), b.view(), &mut c, accumulate);
    let want = naive(a.view(), b.view(), &c0, accumulate);
    let tol = tolerance::<T>(k, a.view(), b.view());
    let label = format!("gemm {m}x{k}x{n} A {la:?} B {lb:?} accumulate {accumulate}");
    assert_close(&label, &c, &want, tol);
}

/// The bound of [`check`] for a product of depth `k`.
fn tolerance<T: Float>(k: usize, a: MatRef<T>, b: MatRef<T>) -> f64 {
    let rel = if T::NAME == "f32" { 1e-5 } else { 1e-13 };
    rel * (k.max(1) as f64).sqrt() * max_abs(a) * max_abs(b)
}

/// Asserts `|got − want| <= tol` everywhere, naming the worst element.
fn assert_close<T: Float>(label: &str, got: &[T], want: &[f64], tol: f64) {
    let (worst, at_index) = got
        .iter()
        .zip(want)
        .map(|(got, want)| (got.to_f64_exact() - want).abs())
        .enumerate()
        .fold(
            (0.0, 0),
            |best, (i, e)| if e > best.0 { (e, i) } else { best },
        );
    assert!(
        worst <= tol,
        "{} {label}: max error {worst:e} > {tol:e} at element {at_index} (got {}, want {}); \
         first values got {:?} want {:?}",
        T::NAME,
        got[at_index],
        want[at_index],
        &got[..got.len().min(4)],
        &want[..want.len().min(4)],
    );
}

/// Degenerate, prime, tile-straddling and block-straddling shapes `(m, k, n)`.
const SHAPES: [(usize, usize, usize); 16] = [
    (1, 1, 1),
    (1, 7, 1),
    (2, 3, 5),
    (13, 1, 17),
    (1, 300, 64),
    (64, 300, 1),
    (14, 256, 32),
    (15, 257, 33),
    (28, 129, 31),
    (29, 31, 37),
    (97, 513, 65),
    (3, 2049, 7),
    (131, 67, 263),
    (449, 20, 3),
    (200, 300, 130),
    (37, 1000, 97),
];

fn check_all<T: Float>() {
    for (s, &(m, k, n)) in SHAPES.iter().enumerate() {
        for (l, (la, lb)) in LAYOUTS
            .iter()
            .flat_map(|&a| LAYOUTS.map(|b| (a, b)))
            .enumerate()
        {
            let accumulate = (s + l) % 2 == 1;
            check::<T>(m, k, n, la, lb, accumulate, (100 * s + l) as u64);
        }
        check::<T>(m, k, n, Layout::RowMajor, Layout::RowMajor, false, s as u64);
        check::<T>(m, k, n, Layout::RowMajor, Layout::RowMajor, true, s as u64);
    }
}

#[test]
fn f32_matches_naive() {
    check_all::<f32>();
}

#[test]
fn f64_matches_naive() {
    check_all::<f64>();
}

/// Products large enough to use several `KC`, `KB`, `MC` and `NC` blocks, and several threads.
#[test]
fn large_products_match_naive() {
    check::<f32>(470, 4100, 70, Layout::RowMajor, Layout::RowMajor, true, 7);
    check::<f32>(
        70,
        2100,
        470,
        Layout::Transposed,
        Layout::Transposed,
        false,
        8,
    );
    check::<f64>(
        300,
        2100,
        90,
        Layout::RowMajor,
        Layout::Transposed,
        false,
        9,
    );
}

#[test]
fn k_zero_overwrites_or_keeps() {
    let (a, b) = (Vec::<f32>::new(), Vec::<f32>::new());
    let mut c = vec![3.0f32; 6];
    gemm(
        MatRef::row_major(&a, 2, 0),
        MatRef::row_major(&b, 0, 3),
        &mut c,
        true,
    );
    assert_eq!(c, [3.0; 6]);
    gemm(
        MatRef::row_major(&a, 2, 0),
        MatRef::row_major(&b, 0, 3),
        &mut c,
        false,
    );
    assert_eq!(c, [0.0; 6]);
}

/// `accumulate = false` must not read C: NaNs already there must not leak into the result.
#[test]
fn overwrite_ignores_old_values() {
    let a = values::<f32>(20 * 30, 1);
    let b = values::<f32>(30 * 40, 2);
    let mut c = vec![f32::NAN; 20 * 40];
    gemm(
        MatRef::row_major(&a, 20, 30),
        MatRef::row_major(&b, 30, 40),
        &mut c,
        false,
    );
    assert!(
        c.iter().all(|v| v.is_finite()),
        "NaN from the old C leaked into c = a·b"
    );
}

/// The portable path (used on CPUs without AVX-512) is tested here on every machine.
#[test]
fn fallback_matches_naive() {
    for &(m, k, n) in &SHAPES[..12] {
        let a = Operand::<f32>::new(m, k, Layout::Transposed, 3);
        let b = Operand::<f64>::new(k, n, Layout::Padded, 4);
        let a64 = Operand::<f64>::new(m, k, Layout::Sparse, 5);
        let mut c32 = vec![0.0f32; m * n];
        let b32 = Operand::<f32>::new(k, n, Layout::RowMajor, 6);
        super::fallback::sgemm(a.view(), b32.view(), &mut c32, false);
        let want = naive(a.view(), b32.view(), &c32, false);
        let tol = 1e-5 * (k as f64).sqrt();
        assert!(
            c32.iter()
                .zip(&want)
                .all(|(g, w)| (*g as f64 - w).abs() <= tol),
            "sgemm {m}x{k}x{n}"
        );
        let mut c64 = values::<f64>(m * n, 7);
        let want = naive(a64.view(), b.view(), &c64, true);
        super::fallback::dgemm(a64.view(), b.view(), &mut c64, true);
        let tol = 1e-13 * (k as f64).sqrt();
        assert!(
            c64.iter().zip(&want).all(|(g, w)| (g - w).abs() <= tol),
            "dgemm {m}x{k}x{n}"
        );
    }
}

/// The result of a large product, computed inside a rayon pool of `threads` threads.
fn product_in_pool<T: Float>(threads: usize, accumulate: bool) -> Vec<T> {
    let (m, k, n) = (301, 2600, 333);
    let a = Operand::<T>::new(m, k, Layout::RowMajor, 11);
    let b = Operand::<T>::new(k, n, Layout::Transposed, 12);
    let mut c = values::<T>(m * n, 13);
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()
        .expect("thread pool");
    pool.install(|| gemm(a.view(), b.view(), &mut c, accumulate));
    c
}

fn assert_deterministic<T: Float>() {
    for accumulate in [false, true] {
        let one = product_in_pool::<T>(1, accumulate);
        for threads in [2, 2, 3] {
            let many = product_in_pool::<T>(threads, accumulate);
            let differing = one
                .iter()
                .zip(&many)
                .filter(|(x, y)| x.to_f64_exact().to_bits() != y.to_f64_exact().to_bits())
                .count();
            assert_eq!(
                differing,
                0,
                "{} gemm: {differing} elements differ between 1 and {threads} threads",
                T::NAME
            );
        }
    }
}

#[test]
fn bit_identical_across_thread_counts() {
    assert_deterministic::<f32>();
    assert_deterministic::<f64>();
}

/// A `k × n` window operand: windows at seeded, overlapping offsets into a source just long
/// enough for the last of them (one window ends exactly at the end of the source).
struct WindowOperand<T> {
    src: Vec<T>,
    offsets: Vec<usize>,
    cols: usize,
}

impl<T: Float> WindowOperand<T> {
    fn new(k: usize, n: usize, seed: u64) -> Self {
        let len = n + 3 * k + 5;
        let mut s = seed | 1;
        let mut offsets: Vec<usize> = (0..k)
            .map(|_| {
                s = s.wrapping_mul(6364136223846793005).wrapping_add(1);
                (s >> 33) as usize % (len - n + 1)
            })
            .collect();
        offsets[k / 2] = len - n;
        Self {
            src: values(len, seed + 7),
            offsets,
            cols: n,
        }
    }

    fn rows(&self) -> Rows<'_, T> {
        Rows {
            src: &self.src,
            offsets: &self.offsets,
            cols: self.cols,
        }
    }

    /// The same matrix, written out row-major.
    fn dense(&self) -> Operand<T> {
        Operand {
            data: self.rows().to_vec(),
            rows: self.offsets.len(),
            cols: self.cols,
            layout: Layout::RowMajor,
        }
    }
}

/// `gemm_rows` (`A·B`) and `gemm_rows_t` (`A·Bᵀ`) against the naive product of the written-out
/// windows, over the shapes of [`SHAPES`] and every layout of A, into an output holding old
/// values (which must be overwritten, or for `gemm_rows_t` on every other shape kept and added
/// to). Same tolerance as [`check`].
fn check_rows<T: Float>() {
    for (s, &(m, k, n)) in SHAPES.iter().enumerate() {
        for (l, &la) in LAYOUTS.iter().enumerate() {
            let seed = (100 * s + l) as u64;
            let b = WindowOperand::<T>::new(k, n, seed);
            let b_dense = b.dense();
            let a = Operand::<T>::new(m, k, la, seed + 1);
            let mut c = values::<T>(m * n, seed + 2);
            gemm_rows(a.view(), b.rows(), &mut c);
            let want = naive(a.view(), b_dense.view(), &[], false);
            let tol = tolerance::<T>(k, a.view(), b_dense.view());
            assert_close(&format!("gemm_rows {m}x{k}x{n} A {la:?}"), &c, &want, tol);

            // A·Bᵀ with B the k × n windows: A is m × n, C is m × k, depth n.
            let a = Operand::<T>::new(m, n, la, seed + 3);
            let c0 = values::<T>(m * k, seed + 4);
            let accumulate = s % 2 == 1;
            let mut c = c0.clone();
            gemm_rows_t(a.view(), b.rows(), &mut c, accumulate);
            let want = naive(a.view(), b_dense.view().t(), &c0, accumulate);
            let tol = tolerance::<T>(n, a.view(), b_dense.view());
            let label = format!("gemm_rows_t {m}x{n}x{k} A {la:?} accumulate {accumulate}");
            assert_close(&label, &c, &want, tol);
        }
    }
}

#[test]
fn window_products_match_naive() {
    check_rows::<f32>();
    check_rows::<f64>();
}

#[test]
#[should_panic(expected = "past the")]
fn a_window_past_the_source_is_refused() {
    let src = [1.0_f32; 10];
    let a = [1.0_f32; 2];
    let mut c = [0.0_f32; 4];
    let b = Rows {
        src: &src,
        offsets: &[0, 7],
        cols: 4,
    };
    gemm_rows(MatRef::row_major(&a, 1, 2), b, &mut c);
}

/// A packed left operand gives the bits `gemm` gives with the matrix it was packed from, over
/// layouts of A, both element types, overwrite and accumulate, and shapes with several `MC` row
/// blocks and several `KB` blocks of K (500 > 448 rows, 2100 > 2048 columns).
fn check_packed<T: Float>() {
    for (m, k, n) in [(1, 1, 1), (13, 37, 70), (500, 2100, 40), (16, 128, 256)] {
        for (i, layout) in LAYOUTS.into_iter().enumerate() {
            let a = Operand::<T>::new(m, k, layout, 11 + i as u64);
            let b = Operand::<T>::new(k, n, Layout::RowMajor, 12);
            let packed = super::PackedA::new(a.view());
            for accumulate in [false, true] {
                let c0 = values::<T>(m * n, 13);
                let (mut want, mut got) = (c0.clone(), c0);
                gemm(a.view(), b.view(), &mut want, accumulate);
                super::gemm_packed(&packed, b.view(), &mut got, accumulate);
                let same = want
                    .iter()
                    .zip(&got)
                    .all(|(w, g)| w.to_f64_exact().to_bits() == g.to_f64_exact().to_bits());
                assert!(
                    same,
                    "{m}x{k}x{n}, A {layout:?}, accumulate {accumulate}: bits differ"
                );
            }
        }
    }
}

#[test]
fn packed_left_operand_gives_the_same_bits() {
    check_packed::<f32>();
    check_packed::<f64>();
}

#[cfg(target_arch = "x86_64")]
thread_local! {
    /// Set by `stated_order::with_avx2`: this thread's kernel calls take the AVX2 kernels even on a CPU with
    /// AVX-512 (`driver::use_avx512`). Only the calling thread's: products that run in
    /// parallel would not see it, so the tests below keep to products that do not.
    pub(super) static AVX2_ONLY: std::cell::Cell<bool> = const { std::cell::Cell::new(false) };
}

/// The kernels against a scalar evaluation of the order the module doc states.
#[cfg(target_arch = "x86_64")]
mod stated_order {
    use super::*;

    /// `f()` with this thread's GEMM calls on the AVX2 kernels.
    fn with_avx2<R>(f: impl FnOnce() -> R) -> R {
        AVX2_ONLY.with(|flag| flag.set(true));
        let result = f();
        AVX2_ONLY.with(|flag| flag.set(false));
        result
    }

    /// Values in [-1, 1) with all 53 bits (rounded to the element type): products and sums
    /// of them round in both element types, so the order of the operations shows.
    fn full_values<T: Float>(len: usize, seed: u64) -> Vec<T> {
        lcg_values(len, seed, 53)
    }

    /// The depth of one block of the K loop (`driver::Element::KC`).
    fn block_depth<T: Float>() -> usize {
        if T::NAME == "f32" {
            256
        } else {
            128
        }
    }

    /// Lanes of one zmm register of `T` (the lane-wise sums of the dot-product kernel).
    fn zmm_lanes<T: Float>() -> usize {
        64 / std::mem::size_of::<T>()
    }

    /// The order the module doc states, evaluated one scalar operation at a time: element `(i, j)`
    /// is `((c0 + s_0) + s_1) + …` (or `(s_0 + s_1) + …` without `accumulate`), each `s_b` the fused
    /// multiply-adds of `KC`-block `b` of K in order from `+0`.
    fn in_block_order<T: Float>(a: MatRef<T>, b: MatRef<T>, c0: &[T], accumulate: bool) -> Vec<T> {
        let get = |m: MatRef<T>, i: usize, j: usize| m.data[i * m.row_stride + j * m.col_stride];
        let mut c = c0.to_vec();
        for i in 0..a.rows {
            for j in 0..b.cols {
                for (blk, p0) in (0..a.cols).step_by(block_depth::<T>()).enumerate() {
                    let end = (p0 + block_depth::<T>()).min(a.cols);
                    let s = (p0..end).fold(T::zero(), |s, p| get(a, i, p).mul_add(get(b, p, j), s));
                    let cij = &mut c[i * b.cols + j];
                    *cij = if blk == 0 && !accumulate { s } else { *cij + s };
                }
            }
        }
        c
    }

    /// The dot-product kernel's order: element `(i, k)` summed over `j` lane-wise in `Z` lanes
    /// (lane `l` fuses the `j ≡ l (mod Z)` in order; past `n` the lanes add `0·0`), then across the
    /// lanes by halving (`m` plus `m + len` for `len = Z/2, …, 1`), then added to `c0` or not.
    fn in_dot_order<T: Float>(a: MatRef<T>, bt: MatRef<T>, c0: &[T], accumulate: bool) -> Vec<T> {
        let get = |m: MatRef<T>, i: usize, j: usize| m.data[i * m.row_stride + j * m.col_stride];
        let z = zmm_lanes::<T>();
        let mut c = c0.to_vec();
        for i in 0..a.rows {
            for k in 0..bt.cols {
                let mut lanes = vec![T::zero(); z];
                for j0 in (0..a.cols).step_by(z) {
                    for (l, lane) in lanes.iter_mut().enumerate() {
                        let j = j0 + l;
                        let (x, y) = if j < a.cols {
                            (get(a, i, j), get(bt, j, k))
                        } else {
                            (T::zero(), T::zero())
                        };
                        *lane = x.mul_add(y, *lane);
                    }
                }
                let mut len = z;
                while len > 1 {
                    len /= 2;
                    for m in 0..len {
                        let upper = lanes[m + len];
                        lanes[m] += upper;
                    }
                }
                let cik = &mut c[i * bt.cols + k];
                *cik = if accumulate {
                    *cik + lanes[0]
                } else {
                    lanes[0]
                };
            }
        }
        c
    }

    /// The plain sum `c0 + a·b` in order, unfused: what a kernel that did not fuse, or summed in
    /// another order, could give. The reference must differ from it somewhere, or the bit test
    /// below could not tell a wrong kernel from a right one.
    fn unfused<T: Float>(a: MatRef<T>, b: MatRef<T>, c0: &[T], accumulate: bool) -> Vec<T> {
        let get = |m: MatRef<T>, i: usize, j: usize| m.data[i * m.row_stride + j * m.col_stride];
        (0..a.rows * b.cols)
            .map(|e| {
                let (i, j) = (e / b.cols, e % b.cols);
                let start = if accumulate { c0[e] } else { T::zero() };
                (0..a.cols).fold(start, |s, p| s + get(a, i, p) * get(b, p, j))
            })
            .collect()
    }

    /// How many elements of `got` and `want` differ in their bits.
    fn differing<T: Float>(got: &[T], want: &[T]) -> usize {
        got.iter()
            .zip(want)
            .filter(|(g, w)| g.to_f64_exact().to_bits() != w.to_f64_exact().to_bits())
            .count()
    }

    /// The products of every kind the kernels serve, against their scalar order, bit for bit:
    /// `gemm` (both overwrite and accumulate; several `KC` blocks, a second `KB` block of K, a
    /// second `MC` block of rows, partial tiles), `gemm_rows` and `gemm_rows_t` with few rows (the
    /// dot-product tiles) and with many (packed panels). All are small enough to run on the calling
    /// thread (see [`with_avx2`]). Returns the products' labels and results.
    fn ordered_products<T: Float>() -> Vec<(String, Vec<T>, Vec<T>)> {
        let mut out = Vec::new();
        let mats = |m: usize, k: usize, n: usize, seed: u64| {
            let a = full_values::<T>(m * k, seed);
            let b = full_values::<T>(k * n, seed + 1);
            let c0 = full_values::<T>(m * n, seed + 2);
            (a, b, c0)
        };
        for (s, &(m, k, n)) in [(17, 300, 37), (5, 2100, 40), (460, 130, 3), (1, 1, 1)]
            .iter()
            .enumerate()
        {
            let (a, b, c0) = mats(m, k, n, 10 * s as u64);
            let (a, b) = (MatRef::row_major(&a, m, k), MatRef::row_major(&b, k, n));
            for accumulate in [false, true] {
                let mut c = c0.clone();
                gemm(a, b, &mut c, accumulate);
                let want = in_block_order(a, b, &c0, accumulate);
                let label = format!("gemm {m}x{k}x{n} accumulate {accumulate}");
                if k > 1 {
                    assert!(
                        differing(&unfused(a, b, &c0, accumulate), &want) > 0,
                        "{label}: the reference cannot tell fused from unfused sums"
                    );
                }
                out.push((label, c, want));
            }
        }
        for (m, k, n) in [(20, 300, 45), (3, 7, 70)] {
            let w = WindowOperand::<T>::new(k, n, 41);
            let a = full_values::<T>(m * k, 42);
            let a = MatRef::row_major(&a, m, k);
            let dense = w.dense();
            let mut c = vec![T::zero(); m * n];
            gemm_rows(a, w.rows(), &mut c);
            let want = in_block_order(a, dense.view(), &c, false);
            out.push((format!("gemm_rows {m}x{k}x{n}"), c, want));
        }
        // A·Bᵀ with B the k × n windows: A is m × n, C is m × k, depth n.
        for (m, n, k) in [(7, 37, 10), (3, 300, 5), (40, 300, 10)] {
            let w = WindowOperand::<T>::new(k, n, 51);
            let a = full_values::<T>(m * n, 52);
            let a = MatRef::row_major(&a, m, n);
            let dense = w.dense();
            for accumulate in [false, true] {
                let c0 = full_values::<T>(m * k, 53);
                let mut c = c0.clone();
                gemm_rows_t(a, w.rows(), &mut c, accumulate);
                let want = if m < 32 {
                    in_dot_order(a, dense.view().t(), &c0, accumulate)
                } else {
                    in_block_order(a, dense.view().t(), &c0, accumulate)
                };
                out.push((
                    format!("gemm_rows_t {m}x{n}x{k} accumulate {accumulate}"),
                    c,
                    want,
                ));
            }
        }
        out
    }

    /// Asserts that every product of [`ordered_products`] has exactly its reference's bits.
    fn assert_in_order<T: Float>(kernel: &str, products: Vec<(String, Vec<T>, Vec<T>)>) {
        for (label, got, want) in products {
            let n = differing(&got, &want);
            assert_eq!(
                n,
                0,
                "{kernel} {} {label}: {n} elements differ from the stated order",
                T::NAME
            );
        }
    }

    /// Both kernels compute the order the module doc states, bit for bit — so they give the same
    /// bits as each other, and a run is the same on a CPU with AVX-512 and on one with only AVX2.
    /// (Each kernel is checked on the CPUs that have it; on a CPU with AVX-512 both are.)
    #[test]
    fn both_kernels_compute_the_stated_order() {
        if is_x86_feature_detected!("avx512f") {
            assert_in_order("avx512", ordered_products::<f32>());
            assert_in_order("avx512", ordered_products::<f64>());
        }
        if is_x86_feature_detected!("avx2") && is_x86_feature_detected!("fma") {
            assert_in_order("avx2", with_avx2(ordered_products::<f32>));
            assert_in_order("avx2", with_avx2(ordered_products::<f64>));
        }
    }
}

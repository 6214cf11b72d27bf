//! Where the rows of a micro-kernel's B operand come from — a packed panel or the windows of a
//! `Rows` operand — shared by the AVX-512 and the AVX2 kernels, and the dispatch of a run-time
//! tile height to their const-generic kernels.

/// Where row `p` of the B operand of a tile starts.
pub(super) trait RowSource<T>: Copy {
    /// # Safety
    /// `p` must be a row the caller of the tile kernel vouched for.
    unsafe fn row(self, p: usize) -> *const T;
}

/// Rows at a fixed stride: row `p` at `base + p·stride` (a packed panel, or a strided operand).
#[derive(Clone, Copy)]
pub(super) struct Strided<T> {
    pub(super) base: *const T,
    pub(super) stride: usize,
}

impl<T: Copy> RowSource<T> for Strided<T> {
    #[inline(always)]
    unsafe fn row(self, p: usize) -> *const T {
        // SAFETY: forwarded from the caller.
        unsafe { self.base.add(p * self.stride) }
    }
}

/// Windows of one slice: row `p` at `src + offsets[p]`.
#[derive(Clone, Copy)]
pub(super) struct Windows<T> {
    pub(super) src: *const T,
    pub(super) offsets: *const usize,
}

impl<T: Copy> RowSource<T> for Windows<T> {
    #[inline(always)]
    unsafe fn row(self, p: usize) -> *const T {
        // SAFETY: forwarded from the caller (`offsets` holds at least `p + 1` entries).
        unsafe { self.src.add(*self.offsets.add(p)) }
    }
}

/// `f::<h>(args)` for a runtime `h` among the listed constants.
macro_rules! dispatch {
    ($h:expr, $f:ident, $args:tt, $($n:literal)*) => {
        match $h {
            $($n => $f::<$n> $args,)*
            h => unreachable!("gemm: panel height {h} outside the kernel's range"),
        }
    };
}

pub(super) use dispatch;

/// Another source's rows, each starting `by` elements further on (a block of columns of a tile).
#[derive(Clone, Copy)]
pub(super) struct Shifted<S> {
    pub(super) rows: S,
    pub(super) by: usize,
}

impl<T, S: RowSource<T>> RowSource<T> for Shifted<S> {
    #[inline(always)]
    unsafe fn row(self, p: usize) -> *const T {
        // SAFETY: forwarded from the caller, who vouched for the shifted row.
        unsafe { self.rows.row(p).add(self.by) }
    }
}

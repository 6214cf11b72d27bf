//! Packing strided operands into the contiguous panels the micro-kernel reads, and the aligned,
//! reusable scratch buffers that hold them.
//!
//! A panel of width `width` and depth `kc` holds element `(p, x)` at `p * width + x`: one
//! micro-kernel step `p` reads `width` consecutive values. Columns past the operand's edge are
//! zero, so the kernel can always run at full width and mask only its stores.

use super::driver::Element;
use std::cell::Cell;

/// Copies `kc × width` values into `dst` as a panel: `dst[p * width + x] = src[off + p * s_k +
/// x * s_x]` for `x < w`, and `0` for `w <= x < width`. The loop order walks whichever source
/// dimension is contiguous, so the common row-major and transposed layouts read memory in order.
#[allow(clippy::too_many_arguments)]
pub(super) fn pack_panel<T: Element>(
    src: &[T],
    off: usize,
    s_k: usize,
    s_x: usize,
    kc: usize,
    w: usize,
    width: usize,
    dst: &mut [T],
) {
    let dst = &mut dst[..kc * width];
    if s_x == 1 {
        // Each step `p` is `w` contiguous source values: a straight copy.
        for (p, row) in dst.chunks_exact_mut(width).enumerate() {
            let start = off + p * s_k;
            row[..w].copy_from_slice(&src[start..start + w]);
            row[w..].fill(T::default());
        }
    } else if s_k == 1 {
        // Each column `x` is `kc` contiguous source values: read them in order, write strided.
        for x in 0..w {
            let start = off + x * s_x;
            let column = &src[start..start + kc];
            for (d, &v) in dst[x..].iter_mut().step_by(width).zip(column) {
                *d = v;
            }
        }
        if w < width {
            for row in dst.chunks_exact_mut(width) {
                row[w..].fill(T::default());
            }
        }
    } else {
        for (p, row) in dst.chunks_exact_mut(width).enumerate() {
            for (x, d) in row.iter_mut().enumerate() {
                *d = if x < w { src[off + p * s_k + x * s_x] } else { T::default() };
            }
        }
    }
}

/// One 64-byte line, so that a buffer made of them starts on a cache-line boundary and every
/// full-width vector load from a panel is aligned.
#[repr(C, align(64))]
#[derive(Clone, Copy)]
struct Line([u8; 64]);

/// A growable scratch buffer of elements, aligned to 64 bytes.
#[derive(Default)]
pub(super) struct AlignedBuf(Vec<Line>);

impl AlignedBuf {
    /// The first `len` elements of the buffer (growing it if needed). Their values are whatever
    /// the last user left; callers overwrite every element they read.
    pub(super) fn slice<T: Element>(&mut self, len: usize) -> &mut [T] {
        let lines = (len * std::mem::size_of::<T>()).div_ceil(64);
        if self.0.len() < lines {
            self.0.resize(lines, Line([0; 64]));
        }
        // SAFETY: the buffer holds at least `len * size_of::<T>()` initialised bytes, its start is
        // 64-byte aligned (more than `T` needs), and `T` is `f32` or `f64` (`Element` is sealed to
        // those), for which every bit pattern is a valid value. The borrow of `self` keeps the
        // memory alive and unaliased for the slice's lifetime.
        unsafe { std::slice::from_raw_parts_mut(self.0.as_mut_ptr().cast::<T>(), len) }
    }
}

thread_local! {
    /// Per-thread scratch for packed panels of B (one slot) and A (another), kept between calls
    /// so that large products do not pay for fresh pages every time.
    static SCRATCH: [Cell<AlignedBuf>; 2] = Default::default();
}

/// Which per-thread scratch slot a buffer comes from.
#[derive(Clone, Copy)]
pub(super) enum Slot {
    A = 0,
    B = 1,
}

/// Runs `f` with this thread's scratch buffer for `slot`. The buffer is moved out while `f` runs,
/// so a nested GEMM on the same thread (rayon may run another task here while this one waits)
/// simply gets a fresh buffer instead of aliasing this one.
pub(super) fn with_scratch<R>(slot: Slot, f: impl FnOnce(&mut AlignedBuf) -> R) -> R {
    let mut buf = SCRATCH.with(|s| s[slot as usize].take());
    let result = f(&mut buf);
    SCRATCH.with(|s| s[slot as usize].set(buf));
    result
}

//! Packing strided operands into the contiguous panels the micro-kernel reads, and the aligned,
//! reusable scratch buffers that hold them.
//!
//! A panel of width `width` and depth `kc` holds element `(p, x)` at `p * width + x`: one
//! micro-kernel step `p` reads `width` consecutive values. B panels are zero past the operand's
//! edge, so the kernel always runs at full width and masks only its stores; A's last panel is
//! simply shorter (the kernel has a variant for every height).

use super::driver::Element;
use super::MatRef;
use rayon::prelude::*;
use std::arch::x86_64::{_mm_prefetch, _MM_HINT_T0};
use std::cell::Cell;

/// Copies `kc × width` values into `dst` as a panel: `dst[p * width + x] = src[off + p * s_k +
/// x * s_x]` for `x < w`, and `0` for `w <= x < width`. The loop order walks whichever source
/// dimension is contiguous, so the common row-major and transposed layouts read memory in order.
///
/// # Safety
/// A kernel must be available (`driver::available`).
#[allow(clippy::too_many_arguments)]
#[inline(always)]
unsafe fn pack_panel<T: Element>(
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
        // (When inlined with a constant `width`, the full-width copy is a few vector moves.)
        for (p, row) in dst.chunks_exact_mut(width).enumerate() {
            let start = off + p * s_k;
            if w == width {
                row.copy_from_slice(&src[start..start + width]);
            } else {
                row[..w].copy_from_slice(&src[start..start + w]);
                row[w..].fill(T::default());
            }
        }
    } else if s_k == 1 {
        // Each column `x` is `kc` contiguous source values: a transpose.
        if w > 0 {
            assert!(
                off + (w - 1) * s_x + kc <= src.len(),
                "gemm: operand slice too short"
            );
        }
        // SAFETY: a kernel is available (our contract); the assertion bounds every source
        // column, and `dst` holds `kc * width` values.
        unsafe { T::pack_columns(src[off..].as_ptr(), s_x, kc, w, width, dst.as_mut_ptr()) };
    } else {
        for (p, row) in dst.chunks_exact_mut(width).enumerate() {
            for (x, d) in row.iter_mut().enumerate() {
                *d = if x < w {
                    src[off + p * s_k + x * s_x]
                } else {
                    T::default()
                };
            }
        }
    }
}

/// How many rows ahead `pack_strip` prefetches: far enough to cover a trip to memory.
const PREFETCH_ROWS: usize = 16;
/// Rows of B per packing task: each task reads whole rows, front to back.
const STRIP_ROWS: usize = 32;

/// Packs rows `k0..k0 + kc`, columns `j0..j0 + nc` of B into `NR`-column panels, in order
/// (panel `r` holds columns `j0 + r·NR ..`, zero past `nc`), in parallel if `par`.
///
/// # Safety
/// A kernel must be available (`driver::available`).
pub(super) unsafe fn pack_b<T: Element>(
    b: MatRef<T>,
    (k0, kc): (usize, usize),
    (j0, nc): (usize, usize),
    dst: &mut [T],
    par: bool,
) {
    let nr = T::NR;
    let (s_k, s_x) = (b.row_stride, b.col_stride);
    let off = k0 * s_k + j0 * s_x;
    let panels = dst[..nc.div_ceil(nr) * nr * kc].chunks_exact_mut(kc * nr);
    if s_x == 1 {
        // Rows are contiguous: task `t` packs rows `t·STRIP_ROWS ..` of every panel, so each
        // source row is read whole (B's rows are far apart; reading a row in one pass touches
        // its page once and lets the prefetcher stream it).
        let mut strips: Vec<Vec<&mut [T]>> =
            (0..kc.div_ceil(STRIP_ROWS)).map(|_| Vec::new()).collect();
        for panel in panels {
            for (t, part) in panel.chunks_mut(STRIP_ROWS * nr).enumerate() {
                strips[t].push(part);
            }
        }
        // SAFETY (both calls): a kernel is available (our contract).
        let strip = |(t, mut parts): (usize, Vec<&mut [T]>)| unsafe {
            pack_strip(b.data, off + t * STRIP_ROWS * s_k, s_k, nc, &mut parts)
        };
        if par {
            strips.into_par_iter().enumerate().for_each(strip);
        } else {
            strips.into_iter().enumerate().for_each(strip);
        }
    } else {
        // SAFETY (both calls): a kernel is available (our contract).
        let panel = |(r, dst): (usize, &mut [T])| unsafe {
            pack_panel(
                b.data,
                off + r * nr * s_x,
                s_k,
                s_x,
                kc,
                nr.min(nc - r * nr),
                nr,
                dst,
            )
        };
        if par {
            panels
                .collect::<Vec<_>>()
                .into_par_iter()
                .enumerate()
                .for_each(panel);
        } else {
            panels.enumerate().for_each(panel);
        }
    }
}

/// Packs source rows `p = 0, 1, ...` (row `p` is `src[off + p * s_k..][..w]`) into the same rows
/// of consecutive panels: `parts[r][p * NR + x]` = column `r·NR + x` of row `p`, zero past `w`.
///
/// # Safety
/// A kernel must be available (`driver::available`).
unsafe fn pack_strip<T: Element>(
    src: &[T],
    off: usize,
    s_k: usize,
    w: usize,
    parts: &mut [&mut [T]],
) {
    let nr = T::NR;
    let line = 64 / std::mem::size_of::<T>();
    for p in 0..parts.first().map_or(0, |part| part.len() / nr) {
        let ahead = src.as_ptr().wrapping_add(off + (p + PREFETCH_ROWS) * s_k);
        for x in (0..w).step_by(line) {
            // (A prefetch is only a hint and never faults, whatever the address.)
            _mm_prefetch::<_MM_HINT_T0>(ahead.wrapping_add(x).cast());
        }
        let row = &src[off + p * s_k..][..w];
        for (part, values) in parts.iter_mut().zip(row.chunks(nr)) {
            let d = &mut part[p * nr..][..nr];
            if values.len() == nr {
                d.copy_from_slice(values);
            } else {
                d[..values.len()].copy_from_slice(values);
                d[values.len()..].fill(T::default());
            }
        }
    }
}

/// Packs rows `ic..ic + mc`, columns `pk..pk + kb` of A: for each `KC`-deep sub-block in order,
/// its panels ([`a_panel`]) in order, with no padding, in parallel if `par`.
///
/// # Safety
/// A kernel must be available (`driver::available`).
pub(super) unsafe fn pack_a<T: Element>(
    a: MatRef<T>,
    (ic, mc): (usize, usize),
    (pk, kb): (usize, usize),
    dst: &mut [T],
    par: bool,
) {
    let mut panels: Vec<(usize, usize, &mut [T])> = Vec::new();
    for (sub, block) in dst[..mc * kb].chunks_mut(T::KC * mc).enumerate() {
        let kc = block.len() / mc;
        let mut rest = block;
        for q in 0..mc.div_ceil(T::MR) {
            let (panel, tail) = rest.split_at_mut(a_panel::<T>(mc, q).1 * kc);
            panels.push((sub, q, panel));
            rest = tail;
        }
    }
    // SAFETY (both calls): a kernel is available (our contract).
    let panel = |(sub, q, dst): (usize, usize, &mut [T])| unsafe {
        pack_a_panel(a, (ic, mc), pk + sub * T::KC, q, dst)
    };
    if par {
        panels.into_par_iter().for_each(panel);
    } else {
        panels.into_iter().for_each(panel);
    }
}

/// Panel `q` of an `mc`-row block of A, as `(first row, height)`: the block is cut into
/// `mc.div_ceil(MR)` panels whose heights differ by at most one (16 rows = 8 + 8, not 14 + 2: a
/// short panel runs the micro-kernel at a fraction of its speed, since its few FMAs per loaded B
/// row cannot hide the loads). The packed panel starts `first row · kc` into its sub-block.
pub(super) fn a_panel<T: Element>(mc: usize, q: usize) -> (usize, usize) {
    let panels = mc.div_ceil(T::MR);
    let (base, extra) = (mc / panels, mc % panels);
    (q * base + q.min(extra), base + usize::from(q < extra))
}

/// Packs panel `q` of the A block of rows `ic..ic + mc`, columns from `k0` (`dst.len() / h` of
/// them).
///
/// # Safety
/// A kernel must be available (`driver::available`).
unsafe fn pack_a_panel<T: Element>(
    a: MatRef<T>,
    (ic, mc): (usize, usize),
    k0: usize,
    q: usize,
    dst: &mut [T],
) {
    let (first, h) = a_panel::<T>(mc, q);
    let kc = dst.len() / h;
    let off = (ic + first) * a.row_stride + k0 * a.col_stride;
    let (s_k, s_x) = (a.col_stride, a.row_stride);
    // SAFETY: a kernel is available (our contract). A full panel gets a constant width.
    unsafe {
        if h == T::MR {
            pack_panel(a.data, off, s_k, s_x, kc, T::MR, T::MR, dst);
        } else {
            pack_panel(a.data, off, s_k, s_x, kc, h, h, dst);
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
struct AlignedBuf(Vec<Line>);

impl AlignedBuf {
    /// The first `len` elements of the buffer (growing it if needed). Their values are whatever
    /// the last user left; callers overwrite every element they read.
    fn slice<T: Element>(&mut self, len: usize) -> &mut [T] {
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

/// This thread's scratch buffer for one slot, moved out of the slot while in use and put back on
/// drop. A nested GEMM on the same thread (rayon may run another task here while this one waits)
/// then simply gets a fresh buffer instead of aliasing this one.
pub(super) struct Scratch {
    slot: Slot,
    buf: AlignedBuf,
}

impl Scratch {
    pub(super) fn take(slot: Slot) -> Self {
        Self {
            slot,
            buf: SCRATCH.with(|s| s[slot as usize].take()),
        }
    }

    /// The first `len` elements (see [`AlignedBuf::slice`]).
    pub(super) fn slice<T: Element>(&mut self, len: usize) -> &mut [T] {
        self.buf.slice(len)
    }
}

impl Drop for Scratch {
    fn drop(&mut self) {
        let buf = std::mem::take(&mut self.buf);
        SCRATCH.with(|s| s[self.slot as usize].set(buf));
    }
}

//! Lowering a tile of output positions to columns (`im2col`) and its adjoint (`col2im`).
//!
//! For one group of one sample, the im2col matrix has a row per (input channel `ci`, tap
//! `(kd, kh, kw)`) and a column per output position `o`; entry `(ci, t), o` is
//! `x[ci, o·s − p + t·d]` (zero in the padding). A tile covers output positions `p0..p1` in
//! row-major order and is cut into [`Segment`]s, runs of consecutive `ow` within one output row,
//! so the inner loops are contiguous copies (strided by `sW`) with the padded ends zero-filled.

use super::ConvGeom;
use crate::tensor::Float;
use rayon::prelude::*;

/// A run of output positions `(od, oh, ow0..ow0 + len)` stored at columns `col..col + len` of a
/// tile.
#[derive(Clone, Copy, Debug)]
struct Segment {
    od: usize,
    oh: usize,
    ow0: usize,
    len: usize,
    col: usize,
}

/// The output positions `p0..p1` of one tile as segments, and for every (tap, segment) pair
/// where its columns read from (computed once per tile, shared by all input channels).
pub(super) struct TileMap {
    /// Number of columns, `p1 − p0`.
    pub(super) n: usize,
    segs: Vec<Segment>,
    /// `runs[t · segs.len() + s]` for tap `t` and segment `s`.
    runs: Vec<TapRun>,
}

impl TileMap {
    pub(super) fn new(geom: &ConvGeom, p0: usize, p1: usize) -> Self {
        let segs = segments(geom, p0, p1);
        let runs = (0..geom.taps())
            .flat_map(|t| {
                let tap = unravel_tap(geom, t);
                segs.iter().map(move |seg| tap_run(geom, seg, tap))
            })
            .collect();
        Self {
            n: p1 - p0,
            segs,
            runs,
        }
    }

    /// The (segment, run) pairs of tap `t`, in segment order.
    fn tap(&self, t: usize) -> impl Iterator<Item = (&Segment, &TapRun)> {
        let k = self.segs.len();
        self.segs.iter().zip(&self.runs[t * k..(t + 1) * k])
    }
}

/// The segments of the output positions `p0..p1`, in order.
fn segments(geom: &ConvGeom, p0: usize, p1: usize) -> Vec<Segment> {
    let [_, oh_n, ow_n] = geom.output;
    let mut segs = Vec::new();
    let mut p = p0;
    while p < p1 {
        let (row, ow0) = (p / ow_n, p % ow_n);
        let len = (ow_n - ow0).min(p1 - p);
        segs.push(Segment {
            od: row / oh_n,
            oh: row % oh_n,
            ow0,
            len,
            col: p - p0,
        });
        p += len;
    }
    segs
}

/// Where the columns of one segment read for one tap: the input row (`None` if it lies in the
/// padding) and the sub-range `lo..hi` of the segment whose `iw` falls inside the row, with `iw`
/// of position `lo` at `iw0`.
struct TapRun {
    row: Option<usize>,
    lo: usize,
    hi: usize,
    iw0: usize,
}

/// `i = o·s + t·d − p` per axis, for the taps `tap` of one segment.
fn tap_run(geom: &ConvGeom, seg: &Segment, tap: [usize; 3]) -> TapRun {
    let axis = |a: usize, o: usize| {
        let i =
            (o * geom.stride[a] + tap[a] * geom.dilation[a]) as isize - geom.padding[a] as isize;
        (0..geom.input[a] as isize)
            .contains(&i)
            .then_some(i as usize)
    };
    let (s, off) = (
        geom.stride[2],
        (tap[2] * geom.dilation[2]) as isize - geom.padding[2] as isize,
    );
    // First `ow` with `ow·s + off >= 0`, first with `ow·s + off >= W`.
    let first_at = |bound: isize| -> usize {
        let need = bound - off;
        if need <= 0 {
            0
        } else {
            (need as usize).div_ceil(s)
        }
    };
    let lo = first_at(0).saturating_sub(seg.ow0).min(seg.len);
    let hi = first_at(geom.input[2] as isize)
        .saturating_sub(seg.ow0)
        .clamp(lo, seg.len);
    let row = match (axis(0, seg.od), axis(1, seg.oh)) {
        (Some(id), Some(ih)) if lo < hi => Some(id * geom.input[1] + ih),
        _ => None,
    };
    let iw0 = ((seg.ow0 + lo) * s) as isize + off;
    TapRun {
        row,
        lo,
        hi,
        iw0: iw0.max(0) as usize,
    }
}

/// The tap `(kd, kh, kw)` with flat index `t`.
fn unravel_tap(geom: &ConvGeom, t: usize) -> [usize; 3] {
    let [_, kh, kw] = geom.kernel;
    [t / (kh * kw), (t / kw) % kh, t % kw]
}

/// Fills `cols [Cin/g · taps × n]` with the im2col matrix of the tile `map` (`n` columns) of one
/// group's input `x [Cin/g, D, H, W]`. With `parallel`, input channels run as separate tasks,
/// each writing only its own rows.
pub(super) fn im2col<T: Float>(
    x: &[T],
    geom: &ConvGeom,
    map: &TileMap,
    cols: &mut [T],
    parallel: bool,
) {
    let (n, in_len, w_len, s) = (map.n, geom.in_len(), geom.input[2], geom.stride[2]);
    let channel = |(ci, rows): (usize, &mut [T])| {
        let plane = &x[ci * in_len..][..in_len];
        for (t, row) in rows.chunks_exact_mut(n).enumerate() {
            for (seg, run) in map.tap(t) {
                let dst = &mut row[seg.col..][..seg.len];
                let Some(r) = run.row else {
                    dst.fill(T::zero());
                    continue;
                };
                let src = &plane[r * w_len..][..w_len];
                dst[..run.lo].fill(T::zero());
                dst[run.hi..].fill(T::zero());
                let dst = &mut dst[run.lo..run.hi];
                if s == 1 {
                    dst.copy_from_slice(&src[run.iw0..][..dst.len()]);
                } else {
                    for (j, d) in dst.iter_mut().enumerate() {
                        *d = src[run.iw0 + j * s];
                    }
                }
            }
        }
    };
    let cols = &mut cols[..geom.col_rows() * n];
    if parallel {
        cols.par_chunks_mut(geom.taps() * n)
            .enumerate()
            .for_each(channel);
    } else {
        cols.chunks_mut(geom.taps() * n)
            .enumerate()
            .for_each(channel);
    }
}

/// The adjoint of [`im2col`]: adds every entry of `cols [Cin/g · taps × n]` into the input
/// position it was read from, `gx [Cin/g, D, H, W]` of one group. Each channel's plane
/// accumulates its own rows in a fixed order (tap, then segment), so with `parallel` the
/// channels run as separate tasks that own disjoint planes — no parallel scatter.
pub(super) fn col2im<T: Float>(
    cols: &[T],
    geom: &ConvGeom,
    map: &TileMap,
    gx: &mut [T],
    parallel: bool,
) {
    let (n, in_len, w_len, s) = (map.n, geom.in_len(), geom.input[2], geom.stride[2]);
    let channel = |(plane, rows): (&mut [T], &[T])| {
        for (t, row) in rows.chunks_exact(n).enumerate() {
            for (seg, run) in map.tap(t) {
                let Some(r) = run.row else { continue };
                let src = &row[seg.col + run.lo..seg.col + run.hi];
                let dst = &mut plane[r * w_len..][..w_len];
                if s == 1 {
                    let dst = &mut dst[run.iw0..][..src.len()];
                    dst.iter_mut().zip(src).for_each(|(d, &v)| *d += v);
                } else {
                    for (j, &v) in src.iter().enumerate() {
                        dst[run.iw0 + j * s] += v;
                    }
                }
            }
        }
    };
    let taps = geom.taps();
    let (gx, cols) = (
        &mut gx[..geom.cin_g() * in_len],
        &cols[..geom.col_rows() * n],
    );
    if parallel {
        gx.par_chunks_mut(in_len)
            .zip(cols.par_chunks(taps * n))
            .for_each(channel);
    } else {
        gx.chunks_mut(in_len)
            .zip(cols.chunks(taps * n))
            .for_each(channel);
    }
}

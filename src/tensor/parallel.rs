//! Deterministic parallel loops.
//!
//! Work is split into chunks of a fixed size that never depends on the number of threads, and each
//! chunk of the output is written by exactly one task. Reductions sum each chunk sequentially and
//! combine the partial results in chunk order, so the bits of a result never depend on scheduling.

use super::Float;
use rayon::prelude::*;

/// Elements per parallel task for elementwise loops and for the partial sums of a reduction.
pub const CHUNK: usize = 4096;

/// Fills `out[i] = f(i)` for every index, in parallel chunks of [`CHUNK`] elements.
pub fn fill_indexed<T: Float>(out: &mut [T], f: impl Fn(usize) -> T + Sync) {
    if out.len() <= CHUNK {
        out.iter_mut().enumerate().for_each(|(i, o)| *o = f(i));
        return;
    }
    out.par_chunks_mut(CHUNK)
        .enumerate()
        .for_each(|(c, chunk)| {
            let base = c * CHUNK;
            chunk
                .iter_mut()
                .enumerate()
                .for_each(|(i, o)| *o = f(base + i));
        });
}

/// Runs `f(row_index, row)` over consecutive rows of `row_len` elements, in parallel when the
/// total is large. Each row is owned by one task.
pub fn for_each_row<T: Float>(out: &mut [T], row_len: usize, f: impl Fn(usize, &mut [T]) + Sync) {
    if row_len == 0 {
        return;
    }
    if out.len() <= CHUNK {
        out.chunks_mut(row_len)
            .enumerate()
            .for_each(|(r, row)| f(r, row));
    } else {
        let rows_per_task = (CHUNK / row_len).max(1);
        out.par_chunks_mut(rows_per_task * row_len)
            .enumerate()
            .for_each(|(t, block)| {
                for (r, row) in block.chunks_mut(row_len).enumerate() {
                    f(t * rows_per_task + r, row);
                }
            });
    }
}

/// Sum of `values` in a fixed association: sequential within chunks of [`CHUNK`], chunks in
/// parallel, partial sums added in chunk order. The accumulator is `f64` whatever `T` is, so an
/// `f32` sum of many terms keeps its precision (cancelling sums, as in a normalisation's
/// backward, would otherwise lose digits that PyTorch's blocked sums keep); the result is rounded
/// once.
pub fn sum<T: Float>(values: &[T]) -> T {
    T::from_f64_lossy(sum_f64(values))
}

/// [`sum`] before the final rounding.
pub fn sum_f64<T: Float>(values: &[T]) -> f64 {
    if values.len() <= CHUNK {
        return sequential_sum(values);
    }
    let partials: Vec<f64> = values.par_chunks(CHUNK).map(sequential_sum).collect();
    partials.iter().sum()
}

/// `Σ v` over `values` in order, accumulated in `f64`.
pub fn sequential_sum<T: Float>(values: &[T]) -> f64 {
    values.iter().fold(0.0, |acc, &v| acc + v.to_f64_exact())
}

/// An output buffer's pointer, shared by parallel tasks that each write a disjoint part of it
/// (tiles of a GEMM's C, tiles of a convolution's output). Whoever creates one must keep the
/// `&mut [T]` it came from borrowed until every task has joined, and give the tasks disjoint
/// parts: that is what makes the `Send`/`Sync` impls below sound.
pub(crate) struct SharedOut<T>(*mut T);

impl<T> Clone for SharedOut<T> {
    fn clone(&self) -> Self {
        *self
    }
}

impl<T> Copy for SharedOut<T> {}

// SAFETY: tasks only write through the pointer to disjoint parts of the buffer, which stays
// borrowed by the creator until all tasks have joined (the contract above).
unsafe impl<T: Send> Send for SharedOut<T> {}
// SAFETY: as above.
unsafe impl<T: Send> Sync for SharedOut<T> {}

impl<T> SharedOut<T> {
    /// Shares `out` (which the caller keeps borrowed while the tasks run).
    pub(crate) fn new(out: &mut [T]) -> Self {
        Self(out.as_mut_ptr())
    }

    pub(crate) fn get(&self) -> *mut T {
        self.0
    }
}

//! Matrix product `C = A·B` over the last two axes, with the leading (batch) axes broadcast as in
//! `torch.matmul`. Both operands must have at least two dimensions.
//!
//! Backward: `gA = g·Bᵀ` and `gB = Aᵀ·g` per batch. Where an operand was broadcast over batches,
//! its gradient is the sum over those batches, accumulated by one task in batch order.

use crate::autograd::Var;
use crate::tensor::gemm::{gemm, MatRef};
use crate::tensor::shape::{broadcast_shapes, broadcast_strides, numel};
use crate::tensor::{Float, Tensor};
use rayon::prelude::*;

/// How the batches of a matmul line up: the broadcast batch shape and, for every output batch,
/// the batch index within each operand.
struct Batches {
    shape: Vec<usize>,
    of_a: Vec<usize>,
    of_b: Vec<usize>,
}

impl Batches {
    fn new(a_batch: &[usize], b_batch: &[usize]) -> Self {
        let shape = broadcast_shapes("matmul", a_batch, b_batch);
        Self {
            of_a: operand_batches(a_batch, &shape),
            of_b: operand_batches(b_batch, &shape),
            shape,
        }
    }
}

/// For each batch of `shape` (row-major), the index of the batch of `operand` it reads.
fn operand_batches(operand: &[usize], shape: &[usize]) -> Vec<usize> {
    let strides = broadcast_strides(operand, shape);
    (0..numel(shape))
        .map(|mut flat| {
            let mut index = 0;
            for (&dim, &stride) in shape.iter().zip(&strides).rev() {
                index += (flat % dim) * stride;
                flat /= dim;
            }
            index
        })
        .collect()
}

/// Splits `[batch…, rows, cols]` into the batch shape and the matrix size.
fn matrix_dims<'s>(op: &str, shape: &'s [usize]) -> (&'s [usize], usize, usize) {
    if shape.len() < 2 {
        panic!("{op}: operand of shape {shape:?} needs at least two dimensions");
    }
    let (batch, mat) = shape.split_at(shape.len() - 2);
    (batch, mat[0], mat[1])
}

impl<T: Float> Var<T> {
    /// `self · other` over the last two axes: `[…, m, k] · […, k, n] → […, m, n]`.
    pub fn matmul(&self, other: &Var<T>) -> Var<T> {
        let (a, b) = (self.shared(), other.shared());
        let (a_batch, m, k) = matrix_dims("matmul", a.shape());
        let (b_batch, k2, n) = matrix_dims("matmul", b.shape());
        if k != k2 {
            panic!(
                "matmul: shapes {:?} and {:?} have inner dimensions {k} and {k2}",
                a.shape(),
                b.shape()
            );
        }
        let batches = Batches::new(a_batch, b_batch);
        let mut shape = batches.shape.clone();
        shape.extend([m, n]);
        let mut out = Tensor::zeros(&shape);
        if m * n > 0 {
            let (a, b) = (a.data(), b.data());
            out.data_mut()
                .par_chunks_mut(m * n)
                .enumerate()
                .for_each(|(i, c)| {
                    let a_i = MatRef::row_major(&a[batches.of_a[i] * m * k..], m, k);
                    let b_i = MatRef::row_major(&b[batches.of_b[i] * k * n..], k, n);
                    gemm(a_i, b_i, c, false);
                });
        }
        Var::from_op(out, &[self, other], move |g, need| {
            let (a_data, b_data) = (a.data(), b.data());
            let ga = need[0].then(|| {
                // gA[ia] = Σ_{i: of_a[i] = ia} g[i] · B[of_b[i]]ᵀ
                accumulate_batches(a.shape(), m * k, &batches.of_a, |i, dst| {
                    let g_i = MatRef::row_major(&g.data()[i * m * n..], m, n);
                    let b_i = MatRef::row_major(&b_data[batches.of_b[i] * k * n..], k, n);
                    gemm(g_i, b_i.t(), dst, true);
                })
            });
            let gb = need[1].then(|| {
                // gB[ib] = Σ_{i: of_b[i] = ib} A[of_a[i]]ᵀ · g[i]
                accumulate_batches(b.shape(), k * n, &batches.of_b, |i, dst| {
                    let a_i = MatRef::row_major(&a_data[batches.of_a[i] * m * k..], m, k);
                    let g_i = MatRef::row_major(&g.data()[i * m * n..], m, n);
                    gemm(a_i.t(), g_i, dst, true);
                })
            });
            vec![ga, gb]
        })
    }
}

/// Builds an operand gradient of `shape`: each operand batch (a block of `block` elements, owned
/// by one task) receives `add(i, block)` for the output batches `i` that read it, in increasing `i`.
fn accumulate_batches<T: Float>(
    shape: &[usize],
    block: usize,
    operand_batch_of: &[usize],
    add: impl Fn(usize, &mut [T]) + Sync,
) -> Tensor<T> {
    let mut grad = Tensor::zeros(shape);
    if block == 0 {
        return grad;
    }
    let mut readers: Vec<Vec<usize>> = vec![Vec::new(); grad.len() / block];
    for (i, &of) in operand_batch_of.iter().enumerate() {
        readers[of].push(i);
    }
    grad.data_mut()
        .par_chunks_mut(block)
        .zip(&readers)
        .for_each(|(dst, batches)| {
            batches.iter().for_each(|&i| add(i, dst));
        });
    grad
}

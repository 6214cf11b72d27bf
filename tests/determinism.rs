//! The parallel ops give the same bits with 1 and 2 threads and on every run. Sizes are chosen so
//! that every parallel path (chunks of `parallel::CHUNK` elements, GEMM blocks) is taken.

mod common;

use common::with_threads;
use dmio::autograd::{Tape, Var};
use dmio::tensor::random::{normal, rng};
use dmio::tensor::Tensor;

fn bits(t: &Tensor<f32>) -> Vec<u32> {
    t.data().iter().map(|v| v.to_bits()).collect()
}

/// Runs `f` on a fresh tape with seeded inputs of the given shapes; returns the bits of the output
/// and of every input gradient (upstream gradient also seeded).
fn forward_backward(shapes: &[&[usize]], f: impl Fn(&[Var<f32>]) -> Var<f32>) -> Vec<Vec<u32>> {
    let mut r = rng(99);
    let tape = Tape::new();
    let inputs: Vec<Var<f32>> = shapes
        .iter()
        .map(|s| tape.leaf(normal(s, &mut r)))
        .collect();
    let out = f(&inputs);
    let mut result = vec![bits(out.value())];
    let grads = out.backward_with(normal(out.shape(), &mut r));
    result.extend(
        inputs
            .iter()
            .map(|x| bits(grads.get(x).expect("every input gets a gradient"))),
    );
    result
}

fn assert_thread_count_invariant(
    name: &str,
    shapes: &[&[usize]],
    f: impl Fn(&[Var<f32>]) -> Var<f32> + Send + Sync,
) {
    let one = with_threads(1, || forward_backward(shapes, &f));
    let two = with_threads(2, || forward_backward(shapes, &f));
    let again = with_threads(2, || forward_backward(shapes, &f));
    assert!(one == two, "{name}: 1 and 2 threads give different bits");
    assert!(two == again, "{name}: two runs give different bits");
}

#[test]
fn matmul_is_bit_identical_across_thread_counts() {
    assert_thread_count_invariant("matmul", &[&[300, 517], &[517, 260]], |x| {
        x[0].matmul(&x[1])
    });
    assert_thread_count_invariant("batched matmul", &[&[6, 1, 40, 70], &[5, 70, 30]], |x| {
        x[0].matmul(&x[1])
    });
}

#[test]
fn reductions_are_bit_identical_across_thread_counts() {
    let shape: &[usize] = &[8, 300, 700];
    assert_thread_count_invariant("sum all", &[shape], |x| x[0].sum_all());
    assert_thread_count_invariant("sum axes", &[shape], |x| x[0].sum(&[0, 2], true));
    assert_thread_count_invariant("mean", &[shape], |x| x[0].mean(&[1], false));
    assert_thread_count_invariant("max", &[shape], |x| x[0].max(&[2], false));
}

#[test]
fn softmax_is_bit_identical_across_thread_counts() {
    let shape: &[usize] = &[4, 48, 64, 40];
    assert_thread_count_invariant("softmax", &[shape], |x| x[0].softmax(1));
    assert_thread_count_invariant("log_softmax", &[shape], |x| x[0].log_softmax(-1));
}

#[test]
fn broadcasting_and_pointwise_ops_are_bit_identical_across_thread_counts() {
    assert_thread_count_invariant("broadcast mul + gelu", &[&[16, 64, 128], &[64, 1]], |x| {
        x[0].mul(&x[1]).gelu()
    });
    assert_thread_count_invariant("smish + permute", &[&[8, 32, 256]], |x| {
        x[0].smish().permute(&[2, 0, 1])
    });
}

//! The parallel ops give the same bits with 1 and 2 threads and on every run. Sizes are chosen so
//! that every parallel path (chunks of `parallel::CHUNK` elements, GEMM blocks) is taken.

use crate::common;

use common::assert_deterministic;

#[test]
fn matmul_is_bit_identical_across_thread_counts() {
    assert_deterministic("matmul", &[&[300, 517], &[517, 260]], |x| {
        x[0].matmul(&x[1])
    });
    assert_deterministic("batched matmul", &[&[6, 1, 40, 70], &[5, 70, 30]], |x| {
        x[0].matmul(&x[1])
    });
}

#[test]
fn reductions_are_bit_identical_across_thread_counts() {
    let shape: &[usize] = &[8, 300, 700];
    assert_deterministic("sum all", &[shape], |x| x[0].sum_all());
    assert_deterministic("sum axes", &[shape], |x| x[0].sum(&[0, 2], true));
    assert_deterministic("mean", &[shape], |x| x[0].mean(&[1], false));
    assert_deterministic("max", &[shape], |x| x[0].max(&[2], false));
}

#[test]
fn softmax_is_bit_identical_across_thread_counts() {
    let shape: &[usize] = &[4, 48, 64, 40];
    assert_deterministic("softmax", &[shape], |x| x[0].softmax(1));
    assert_deterministic("log_softmax", &[shape], |x| x[0].log_softmax(-1));
}

#[test]
fn broadcasting_and_pointwise_ops_are_bit_identical_across_thread_counts() {
    assert_deterministic("broadcast mul + gelu", &[&[16, 64, 128], &[64, 1]], |x| {
        x[0].mul(&x[1]).gelu()
    });
    assert_deterministic("smish + permute", &[&[8, 32, 256]], |x| {
        x[0].smish().permute(&[2, 0, 1])
    });
}

/// An ensemble (`ensembled`: eight members of `Dmio::infer_upscaled` at `U = 2`, the median over
/// them) gives the same bits with 1 and 2 threads, and again on a second run.
#[test]
fn ensembled_inference_is_bit_identical_across_thread_counts() {
    use dmio::dmio::config::Config;
    use dmio::dmio::ensemble::ensembled;
    use dmio::dmio::model::Dmio;
    use dmio::layers::Module;
    use dmio::tensor::random::{rng, uniform};
    use dmio::tensor::Tensor;
    let mut r = rng(31);
    let (left, right) = (
        uniform(&[1, 3, 32, 48], 0.0, 255.0, &mut r),
        uniform(&[1, 3, 32, 48], 0.0, 255.0, &mut r),
    );
    let run = || {
        let net = Dmio::<f32>::new(Config::tiny(), 6);
        net.set_training(false);
        let member = |l: &Tensor<f32>, r: &Tensor<f32>| Ok::<_, ()>(net.infer_upscaled(l, r, 1, 2));
        let answer = ensembled(8, (&left, &right), member).unwrap();
        answer
            .data()
            .iter()
            .map(|v| v.to_bits())
            .collect::<Vec<u32>>()
    };
    let one = common::with_threads(1, run);
    assert_eq!(common::with_threads(2, run), one, "1 and 2 threads differ");
    assert_eq!(common::with_threads(2, run), one, "two runs differ");
}

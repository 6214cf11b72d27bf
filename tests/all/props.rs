//! Property tests: shapes for broadcasting, reductions, matmul and rearrangements drawn by proptest
//! (size-1 and non-square dimensions included), each op checked against central differences in
//! f64 (tolerance `GRADCHECK_TOLERANCE` = 1e-7) and, for the forward, against a naive definition.

use dmio::autograd::Var;
use dmio::check::cases::{Domain, Input, OpCase};
use dmio::check::gradcheck::{gradcheck, GRADCHECK_TOLERANCE};
use dmio::tensor::random::rng;
use dmio::tensor::shape::{numel, strides};
use dmio::tensor::Tensor;
use proptest::prelude::*;

fn any_input(shape: &[usize]) -> Input {
    Input {
        shape: shape.to_vec(),
        domain: Domain::Any,
    }
}

fn assert_gradcheck(
    name: &'static str,
    inputs: Vec<Input>,
    build: impl Fn(&[Var<f64>]) -> Var<f64> + 'static,
) {
    let case = OpCase {
        name,
        inputs,
        build: Box::new(build),
    };
    let result = gradcheck(&case, 11);
    assert!(
        result.max_error <= GRADCHECK_TOLERANCE,
        "{name} {:?}: error {:.3e}",
        case.inputs,
        result.max_error
    );
}

/// A shape of 1–4 dims of size 1–4, and a second shape broadcastable with it: some leading dims
/// dropped and some dims set to 1 (on either side).
fn broadcast_pair() -> impl Strategy<Value = (Vec<usize>, Vec<usize>)> {
    prop::collection::vec(1usize..=4, 1..=4)
        .prop_flat_map(|full| {
            let n = full.len();
            (Just(full), 0..n, prop::collection::vec(0u8..3, n))
        })
        .prop_map(|(full, dropped, kinds)| {
            let mut a = full.clone();
            let mut b = full[dropped..].to_vec();
            for (i, k) in kinds.iter().enumerate() {
                match (k, i >= dropped) {
                    (1, true) => b[i - dropped] = 1,
                    (2, _) => a[i] = 1,
                    _ => {}
                }
            }
            (a, b)
        })
}

/// Naive broadcasting: the element of `x` that output index `idx` (of `shape`) reads.
fn broadcast_read(x: &Tensor<f64>, shape: &[usize], flat: usize) -> f64 {
    let offset = shape.len() - x.ndim();
    let mut rest = flat;
    let mut at = 0;
    let xs = strides(x.shape());
    for axis in (0..shape.len()).rev() {
        let i = rest % shape[axis];
        rest /= shape[axis];
        if axis >= offset && x.shape()[axis - offset] != 1 {
            at += i * xs[axis - offset];
        }
    }
    x.data()[at]
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 48, ..ProptestConfig::default() })]

    #[test]
    fn broadcasting_arithmetic_matches_finite_differences((a, b) in broadcast_pair()) {
        let ins = || vec![any_input(&a), any_input(&b)];
        assert_gradcheck("add", ins(), |x| x[0].add(&x[1]));
        assert_gradcheck("sub", ins(), |x| x[1].sub(&x[0]));
        assert_gradcheck("mul", ins(), |x| x[0].mul(&x[1]));
        let positive = vec![any_input(&a), Input { shape: b.clone(), domain: Domain::Positive }];
        assert_gradcheck("div", positive, |x| x[0].div(&x[1]));
    }

    #[test]
    fn broadcasting_forward_matches_the_naive_rule((a, b) in broadcast_pair(), seed in 0u64..1000) {
        let mut r = rng(seed);
        let (x, y) = (Domain::Any.sample::<f64>(&a, &mut r), Domain::Any.sample::<f64>(&b, &mut r));
        let z = Var::constant(x.clone()).mul(&Var::constant(y.clone()));
        let shape = z.shape().to_vec();
        for flat in 0..numel(&shape) {
            let expected = broadcast_read(&x, &shape, flat) * broadcast_read(&y, &shape, flat);
            prop_assert_eq!(z.value().data()[flat], expected);
        }
    }

    #[test]
    fn reductions_over_any_axes_match_finite_differences(
        shape in prop::collection::vec(1usize..=4, 1..=4),
        mask in prop::collection::vec(any::<bool>(), 4),
        keepdim in any::<bool>(),
    ) {
        let mut axes: Vec<isize> = (0..shape.len()).filter(|&a| mask[a]).map(|a| a as isize).collect();
        if axes.is_empty() {
            axes.push(-1);
        }
        let (s, m, mx) = (axes.clone(), axes.clone(), axes);
        assert_gradcheck("sum", vec![any_input(&shape)], move |x| x[0].sum(&s, keepdim));
        assert_gradcheck("mean", vec![any_input(&shape)], move |x| x[0].mean(&m, keepdim));
        assert_gradcheck("max", vec![any_input(&shape)], move |x| x[0].max(&mx, keepdim));
    }

    #[test]
    fn sum_equals_the_naive_total(shape in prop::collection::vec(1usize..=5, 1..=4), seed in 0u64..1000) {
        let x = Domain::Any.sample::<f64>(&shape, &mut rng(seed));
        let all: Vec<isize> = (0..shape.len() as isize).collect();
        let total = Var::constant(x.clone()).sum(&all, false).value().item();
        let naive: f64 = x.data().iter().sum();
        prop_assert!((total - naive).abs() <= 1e-12 * x.data().iter().map(|v| v.abs()).sum::<f64>());
    }

    #[test]
    fn softmax_over_any_axis_matches_finite_differences(
        shape in prop::collection::vec(1usize..=4, 1..=4),
        axis_seed in 0usize..4,
    ) {
        let axis = (axis_seed % shape.len()) as isize;
        assert_gradcheck("softmax", vec![any_input(&shape)], move |x| x[0].softmax(axis));
        assert_gradcheck("log_softmax", vec![any_input(&shape)], move |x| x[0].log_softmax(axis));
    }

    #[test]
    fn batched_matmul_matches_finite_differences(
        (a_batch, b_batch) in broadcast_pair(),
        (m, k, n) in (1usize..=4, 1usize..=4, 1usize..=4),
    ) {
        // Right-aligned suffixes of a broadcastable pair stay broadcastable: keep ≤ 2 batch dims.
        let suffix = |s: &[usize]| s[s.len().saturating_sub(2)..].to_vec();
        let (mut a, mut b) = (suffix(&a_batch), suffix(&b_batch));
        a.extend([m, k]);
        b.extend([k, n]);
        assert_gradcheck("matmul", vec![any_input(&a), any_input(&b)], |x| x[0].matmul(&x[1]));
    }

    #[test]
    fn rearrangements_match_finite_differences(
        shape in prop::collection::vec(1usize..=4, 2..=4),
        perm_seed in any::<u64>(),
        extra in 1usize..=3,
    ) {
        let ndim = shape.len();
        let mut perm: Vec<usize> = (0..ndim).collect();
        perm.rotate_left((perm_seed % ndim as u64) as usize);
        let p = perm.clone();
        assert_gradcheck("permute", vec![any_input(&shape)], move |x| x[0].permute(&p));
        let mut other = shape.clone();
        other[0] = extra;
        assert_gradcheck("concat", vec![any_input(&shape), any_input(&other)], |x| Var::concat(&[&x[0], &x[1]], 0));
        let pads: Vec<(usize, usize)> = (0..ndim).map(|a| (a % 2, (a + 1) % 3)).collect();
        assert_gradcheck("pad", vec![any_input(&shape)], move |x| x[0].pad(&pads, 0.5));
        let len = shape[ndim - 1];
        assert_gradcheck("narrow", vec![any_input(&shape)], move |x| x[0].narrow(-1, len / 2, len - len / 2));
    }
}

//! Convolution benchmarks, forward + backward (all three gradients) in f32 through the tape
//! (the leaves and the upstream gradient are made, and everything a run made is freed, outside
//! the timed region):
//! a 2-D layer `conv2d 128→128, 3×3, pad 1` on `1×128×64×128` and a 3-D layer
//! `conv3d 16→16, 3×3×3, pad 1` on `1×16×48×64×128`.
//!
//! `cargo bench --bench conv` runs criterion (10 samples). With `DMIO_CONV_MS=1` it instead
//! prints one `<case> <ms>` line per case (median of 15 timed runs) and exits;
//! `benches/torch_conv.py` parses those lines and times the same layers in PyTorch.

use criterion::{criterion_group, BatchSize, Criterion};
use dmio::autograd::{Gradients, Tape, Var};
use dmio::tensor::conv::ConvArgs;
use dmio::tensor::random::{normal, rng};
use dmio::tensor::Tensor;
use std::hint::black_box;
use std::time::{Duration, Instant};

/// A layer under test: `(x, weight, bias) → y`.
type Layer = fn(&Var<f32>, &Var<f32>, &Var<f32>) -> Var<f32>;

/// A case: name, input shape, weight shape, and the op.
struct Case {
    name: &'static str,
    x: Vec<usize>,
    w: Vec<usize>,
    op: Layer,
}

fn cases() -> Vec<Case> {
    vec![
        Case {
            name: "conv2d_128_3x3_1x128x64x128",
            x: vec![1, 128, 64, 128],
            w: vec![128, 128, 3, 3],
            op: |x, w, b| x.conv2d(w, Some(b), ConvArgs::new().padding(1)),
        },
        Case {
            name: "conv3d_16_3x3x3_1x16x48x64x128",
            x: vec![1, 16, 48, 64, 128],
            w: vec![16, 16, 3, 3, 3],
            op: |x, w, b| x.conv3d(w, Some(b), ConvArgs::new().padding(1)),
        },
    ]
}

/// The leaves of one run (fresh copies of the case's fixed random data) and the upstream
/// gradient: made outside the timed region, as `benches/torch_conv.py` makes its tensors once.
type Inputs = (Tensor<f32>, Tensor<f32>, Tensor<f32>, Tensor<f32>);

/// A closure making the inputs of one run of `case`.
fn inputs(case: &Case) -> impl FnMut() -> Inputs {
    let mut r = rng(3);
    let x = normal::<f32>(&case.x, &mut r);
    let w = normal::<f32>(&case.w, &mut r);
    let b = normal::<f32>(&[case.w[0]], &mut r);
    let y_shape = {
        let tape = Tape::new();
        let (xv, wv, bv) = (
            tape.leaf(x.clone()),
            tape.leaf(w.clone()),
            tape.leaf(b.clone()),
        );
        (case.op)(&xv, &wv, &bv).shape().to_vec()
    };
    let upstream = Tensor::full(&y_shape, 1e-3);
    move || (x.clone(), w.clone(), b.clone(), upstream.clone())
}

/// What one run leaves to free: the tape with its leaves, the output and the gradients.
type Leftovers = (Tape<f32>, Var<f32>, Gradients<f32>);

/// One forward + backward of `case` (all three gradients) through the tape. Returns what it
/// made, so that the timed runs free it after the clock stops, as `benches/torch_conv.py` frees
/// its output and gradients outside the timed region.
fn run(case: &Case, (x, w, b, upstream): Inputs) -> Leftovers {
    let tape = Tape::new();
    let (xv, wv, bv) = (tape.leaf(x), tape.leaf(w), tape.leaf(b));
    let y = (case.op)(&xv, &wv, &bv);
    let grads = y.backward_with(upstream);
    black_box((
        grads.get(&xv).map(|t| t.len()),
        grads.get(&wv).map(|t| t.len()),
    ));
    (tape, y, grads)
}

/// Timed runs per case in the `DMIO_CONV_MS` mode (the median is printed): enough that a few
/// runs slowed by the machine's other work do not move it.
const TIMED_RUNS: usize = 15;

fn print_ms() {
    for case in cases() {
        let mut make = inputs(&case);
        run(&case, make()); // warm-up
        let mut times: Vec<f64> = (0..TIMED_RUNS)
            .map(|_| {
                let data = make();
                let start = Instant::now();
                let leftovers = run(&case, data);
                let ms = start.elapsed().as_secs_f64() * 1e3;
                drop(leftovers);
                ms
            })
            .collect();
        times.sort_by(f64::total_cmp);
        println!("{} {:.1}", case.name, times[times.len() / 2]);
    }
}

fn bench_conv(c: &mut Criterion) {
    let mut group = c.benchmark_group("conv_f32_fwd_bwd");
    group
        .sample_size(10)
        .measurement_time(Duration::from_secs(5))
        .warm_up_time(Duration::from_millis(500));
    for case in cases() {
        let mut make = inputs(&case);
        group.bench_function(case.name, |bench| {
            bench.iter_batched(&mut make, |data| run(&case, data), BatchSize::LargeInput)
        });
    }
    group.finish();
}

criterion_group!(benches, bench_conv);

fn main() {
    if std::env::var_os("DMIO_CONV_MS").is_some() {
        print_ms();
        return;
    }
    benches();
    Criterion::default().configure_from_args().final_summary();
}

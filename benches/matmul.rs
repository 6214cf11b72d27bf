//! GEMM benchmarks through `dmio::tensor::gemm::gemm`, with matrixmultiply and faer alongside.
//!
//! `cargo bench --bench matmul` runs criterion; the throughput is set to `2·m·k·n` elements, so
//! criterion's `Gelem/s` reads as GFLOP/s. With `DMIO_GFLOPS=1` it instead prints one
//! `<impl> <dtype> <m>x<k>x<n> <GFLOP/s>` line per case (best of a few timed batches) and exits;
//! `benches/torch_matmul.py` parses those lines.

use criterion::{criterion_group, BenchmarkId, Criterion, Throughput};
use dmio::tensor::gemm::{gemm, MatRef};
use faer::Parallelism;
use std::hint::black_box;
use std::time::{Duration, Instant};

/// `(m, k, n)`: square products, and a wide-K product shaped like the network's largest layer.
const SHAPES: [(usize, usize, usize); 3] = [(256, 256, 256), (512, 512, 512), (128, 4096, 1152)];

/// Deterministic operands in [-1, 1) from a small LCG.
fn operand<T: From<f32>>(len: usize, seed: u64) -> Vec<T> {
    let mut s = seed;
    (0..len)
        .map(|_| {
            s = s
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            T::from((s >> 40) as f32 / (1u64 << 23) as f32 - 1.0)
        })
        .collect()
}

type Run = Box<dyn FnMut()>;

/// The implementations under test for one f32 shape, by name.
fn f32_cases(m: usize, k: usize, n: usize) -> Vec<(&'static str, Run)> {
    let (a, b) = (operand::<f32>(m * k, 1), operand::<f32>(k * n, 2));
    let (a2, b2, a3, b3) = (a.clone(), b.clone(), a.clone(), b.clone());
    let mut c = vec![0f32; m * n];
    let (mut c2, mut c3) = (c.clone(), c.clone());
    vec![
        (
            "ours",
            Box::new(move || {
                gemm(
                    MatRef::row_major(&a, m, k),
                    MatRef::row_major(&b, k, n),
                    &mut c,
                    false,
                );
                black_box(&c);
            }),
        ),
        (
            "matrixmultiply",
            Box::new(move || {
                // SAFETY: row-major operands of the stated shapes.
                unsafe {
                    let (a, b, c) = (a2.as_ptr(), b2.as_ptr(), c2.as_mut_ptr());
                    let (k_, n_) = (k as isize, n as isize);
                    matrixmultiply::sgemm(m, k, n, 1.0, a, k_, 1, b, n_, 1, 0.0, c, n_, 1);
                }
                black_box(&c2);
            }),
        ),
        (
            "faer",
            Box::new(move || {
                let a = faer::mat::from_row_major_slice(&a3, m, k);
                let b = faer::mat::from_row_major_slice(&b3, k, n);
                let c = faer::mat::from_row_major_slice_mut(&mut c3, m, n);
                faer::linalg::matmul::matmul(c, a, b, None, 1.0, Parallelism::Rayon(2));
            }),
        ),
    ]
}

/// Our f64 GEMM for one shape.
fn f64_case(m: usize, k: usize, n: usize) -> Run {
    let (a, b) = (operand::<f64>(m * k, 1), operand::<f64>(k * n, 2));
    let mut c = vec![0f64; m * n];
    Box::new(move || {
        gemm(
            MatRef::row_major(&a, m, k),
            MatRef::row_major(&b, k, n),
            &mut c,
            false,
        );
        black_box(&c);
    })
}

/// Best GFLOP/s over twenty batches of about 30 ms each, after a warm-up (the best batch is the
/// one least disturbed by other processes).
fn gflops(flop: f64, run: &mut Run) -> f64 {
    let start = Instant::now();
    let mut reps = 0u32;
    while start.elapsed() < Duration::from_millis(30) {
        run();
        reps += 1;
    }
    (0..20)
        .map(|_| {
            let t = Instant::now();
            (0..reps).for_each(|_| run());
            flop * reps as f64 / t.elapsed().as_secs_f64() / 1e9
        })
        .fold(0.0, f64::max)
}

fn print_gflops() {
    for (m, k, n) in SHAPES {
        let flop = 2.0 * (m * k * n) as f64;
        for (name, mut run) in f32_cases(m, k, n) {
            println!("{name} f32 {m}x{k}x{n} {:.1}", gflops(flop, &mut run));
        }
        println!(
            "ours f64 {m}x{k}x{n} {:.1}",
            gflops(flop, &mut f64_case(m, k, n))
        );
    }
}

fn bench_matmul(c: &mut Criterion) {
    let mut group = c.benchmark_group("matmul_f32");
    group
        .sample_size(10)
        .measurement_time(Duration::from_secs(2));
    group.warm_up_time(Duration::from_millis(500));
    for (m, k, n) in SHAPES {
        group.throughput(Throughput::Elements(2 * (m * k * n) as u64));
        for (name, mut run) in f32_cases(m, k, n) {
            group.bench_function(BenchmarkId::new(name, format!("{m}x{k}x{n}")), |bench| {
                bench.iter(&mut run)
            });
        }
    }
    group.finish();
}

criterion_group!(benches, bench_matmul);

fn main() {
    if std::env::var_os("DMIO_GFLOPS").is_some() {
        print_gflops();
        return;
    }
    benches();
    Criterion::default().configure_from_args().final_summary();
}

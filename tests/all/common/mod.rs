//! Helpers shared by the integration tests.

use dmio::autograd::{Tape, Var};
use dmio::check::cases::{all_cases, OpCase};
use dmio::check::default_fixture_dir;
use dmio::check::fixtures::{compare_fixture, tolerances, FixtureResult};
use dmio::check::gradcheck::{gradcheck, GradcheckResult, GRADCHECK_TOLERANCE};
use dmio::tensor::random::{normal, rng, uniform};
use dmio::tensor::{Float, Tensor, TensorError};

/// The registered case called `name`; panics if there is none.
pub fn case<T: Float>(name: &str) -> OpCase<T> {
    all_cases::<T>()
        .into_iter()
        .find(|c| c.name == name)
        .unwrap_or_else(|| panic!("no op case named {name:?}"))
}

/// Runs `f` inside a rayon pool with exactly `threads` threads.
pub fn with_threads<R: Send>(threads: usize, f: impl FnOnce() -> R + Send) -> R {
    rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()
        .expect("thread pool")
        .install(f)
}

/// The output and every input gradient of `build`, as raw bits, on seeded f32 inputs of `shapes`
/// (uniform in [-2, 2)) and a seeded standard-normal upstream gradient.
pub fn forward_backward_bits(
    shapes: &[&[usize]],
    build: &(dyn Fn(&[Var<f32>]) -> Var<f32> + Sync),
) -> Vec<Vec<u32>> {
    let mut r = rng(7);
    let tape = Tape::new();
    let leaves: Vec<Var<f32>> = shapes
        .iter()
        .map(|s| tape.leaf(uniform(s, -2.0, 2.0, &mut r)))
        .collect();
    let out = build(&leaves);
    let bits = |t: &Tensor<f32>| t.data().iter().map(|v| v.to_bits()).collect();
    let mut all = vec![bits(out.value())];
    let grads = out.backward_with(normal(out.shape(), &mut r));
    all.extend(
        leaves
            .iter()
            .map(|l| bits(grads.get(l).expect("every input receives a gradient"))),
    );
    all
}

/// Asserts that forward and backward of `build` give the same bits with 1 and 2 threads, and
/// again on a second run. Callers choose shapes large enough that every parallel path is taken.
pub fn assert_deterministic(
    name: &str,
    shapes: &[&[usize]],
    build: impl Fn(&[Var<f32>]) -> Var<f32> + Sync,
) {
    let one = with_threads(1, || forward_backward_bits(shapes, &build));
    let two = with_threads(2, || forward_backward_bits(shapes, &build));
    let again = with_threads(2, || forward_backward_bits(shapes, &build));
    for (i, ((a, b), c)) in one.iter().zip(&two).zip(&again).enumerate() {
        let what = if i == 0 {
            "output".to_string()
        } else {
            format!("gradient of input {}", i - 1)
        };
        assert!(a == b, "{name}: {what} differs between 1 and 2 threads");
        assert!(b == c, "{name}: {what} differs between two runs");
    }
}

/// The case against central finite differences in f64, on two seeds.
/// Tolerance: `GRADCHECK_TOLERANCE` = 1e-7 (error model in `check::gradcheck`).
pub fn check_gradient(name: &str) {
    let case = case::<f64>(name);
    for seed in [1, 2] {
        assert_gradcheck(name, seed, &gradcheck(&case, seed));
    }
}

/// The case against its PyTorch fixture in f32 and f64, on torch's inputs and upstream gradient.
/// Tolerances (`check::fixtures::tolerances`): f32 forward 1e-5 and gradients 1e-4 relative to the
/// largest magnitude; f64 1e-10.
pub fn check_fixture(name: &str) {
    compare_in::<f32>(name);
    compare_in::<f64>(name);
}

fn compare_in<T: Float>(name: &str) {
    let result = compare_fixture(&case::<T>(name), &default_fixture_dir());
    assert_fixture::<T>(name, result);
}

/// Fails unless a gradient check of `name` on `seed` is within `GRADCHECK_TOLERANCE`.
fn assert_gradcheck(name: &str, seed: u64, result: &GradcheckResult) {
    assert!(
        result.max_error <= GRADCHECK_TOLERANCE,
        "{name} (seed {seed}): gradient error {:.3e} over {} elements exceeds {GRADCHECK_TOLERANCE:e}",
        result.max_error,
        result.elements
    );
}

/// Fails unless the comparison of `name` with its PyTorch fixture in `T` succeeded within the
/// tolerances of `check::fixtures::tolerances`.
fn assert_fixture<T: Float>(name: &str, result: Result<FixtureResult, TensorError>) {
    let result = result.unwrap_or_else(|e| panic!("{name} ({}): {e}", T::NAME));
    let (fwd_tol, grad_tol) = tolerances::<T>();
    assert!(
        result.forward_error <= fwd_tol && result.grad_error <= grad_tol,
        "{name} ({}) vs torch {}: forward error {:.3e} (tol {fwd_tol:e}), gradient error {:.3e} (tol {grad_tol:e})",
        T::NAME,
        result.torch_version,
        result.forward_error,
        result.grad_error
    );
}

/// For one family of cases, `op_case_tests!(family_fn; add, sub, ...)` makes a module per name
/// with two tests, `gradcheck` and `torch_fixture`, plus a test that the list is the family.
#[macro_export]
macro_rules! op_case_tests {
    ($family:path; $($name:ident),+ $(,)?) => {
        $(
            mod $name {
                #[test]
                fn gradcheck() {
                    $crate::common::check_gradient(stringify!($name));
                }

                #[test]
                fn torch_fixture() {
                    $crate::common::check_fixture(stringify!($name));
                }
            }
        )+

        #[test]
        fn every_case_of_the_family_has_tests() {
            let listed = [$(stringify!($name)),+];
            let family: fn() -> Vec<dmio::check::cases::OpCase<f64>> = $family;
            let registered: Vec<&str> = family().iter().map(|c| c.name).collect();
            assert_eq!(listed.to_vec(), registered, "the test list and the case family differ");
        }
    };
}

/// The registered layer case called `name`; panics if there is none.
pub fn layer_case<T: Float>(name: &str) -> dmio::check::layer_cases::LayerCase<T> {
    dmio::check::layer_cases::all_layer_cases::<T>()
        .into_iter()
        .find(|c| c.name == name)
        .unwrap_or_else(|| panic!("no layer case named {name:?}"))
}

/// The layer case against central finite differences in f64 over its inputs and parameters, on
/// two seeds. Tolerance: `GRADCHECK_TOLERANCE` = 1e-7 (error model in `check::gradcheck`).
pub fn check_layer_gradient(name: &str) {
    use dmio::check::layer_check::layer_gradcheck;
    let case = layer_case::<f64>(name);
    for seed in [1, 2] {
        assert_gradcheck(name, seed, &layer_gradcheck(&case, seed));
    }
}

/// The layer case against its PyTorch fixture (torch's weights, inputs and upstream gradient) in
/// f32 and f64: output, input gradients and every parameter gradient. Tolerances as for ops.
pub fn check_layer_fixture(name: &str) {
    fn compare<T: Float>(name: &str) {
        use dmio::check::layer_check::compare_layer_fixture;
        let result = compare_layer_fixture(&layer_case::<T>(name), &default_fixture_dir());
        assert_fixture::<T>(name, result);
    }
    compare::<f32>(name);
    compare::<f64>(name);
}

/// Output and parameter gradients of a layer case in f32, as bits, on seeded parameters and inputs.
fn layer_bits(name: &str) -> Vec<Vec<u32>> {
    use dmio::check::layer_cases::randomize;
    use dmio::layers::Init;
    let case = layer_case::<f32>(name);
    let built = (case.build)(&Init::new(5));
    let mut r = rng(5);
    randomize(&*built.module, &mut r);
    let tape = Tape::new();
    let leaves: Vec<Var<f32>> = case
        .inputs
        .iter()
        .map(|i| tape.leaf(i.domain.sample(&i.shape, &mut r)))
        .collect();
    let out = (built.forward)(&tape, &leaves);
    let bits = |t: &Tensor<f32>| t.data().iter().map(|v| v.to_bits()).collect::<Vec<u32>>();
    let mut all = vec![bits(out.value())];
    let grads = out.backward_with(normal(out.shape(), &mut r));
    all.extend(leaves.iter().filter_map(|l| grads.get(l)).map(bits));
    all.extend(
        built
            .module
            .parameters()
            .iter()
            .filter_map(|p| p.grad())
            .map(|g| bits(&g)),
    );
    all
}

/// A layer case gives the same bits (output, input and parameter gradients) with 1 and 2 threads.
pub fn check_layer_deterministic(name: &str) {
    let one = with_threads(1, || layer_bits(name));
    let two = with_threads(2, || layer_bits(name));
    assert!(one == two, "{name}: results differ between 1 and 2 threads");
}

/// For one family of layer cases, `layer_case_tests!(family_fn; name, ...)` makes a module per
/// name with `gradcheck`, `torch_fixture` and `deterministic` tests, plus a test that the list
/// is the family.
#[macro_export]
macro_rules! layer_case_tests {
    ($family:path; $($name:ident),+ $(,)?) => {
        $(
            mod $name {
                #[test]
                fn gradcheck() {
                    $crate::common::check_layer_gradient(stringify!($name));
                }

                #[test]
                fn torch_fixture() {
                    $crate::common::check_layer_fixture(stringify!($name));
                }

                #[test]
                fn deterministic() {
                    $crate::common::check_layer_deterministic(stringify!($name));
                }
            }
        )+

        #[test]
        fn every_case_of_the_family_has_tests() {
            let listed = [$(stringify!($name)),+];
            let family: fn() -> Vec<dmio::check::layer_cases::LayerCase<f64>> = $family;
            let registered: Vec<&str> = family().iter().map(|c| c.name).collect();
            assert_eq!(listed.to_vec(), registered, "the test list and the case family differ");
        }
    };
}

/// A path as the `&str` a command line takes (the tests' paths are UTF-8).
pub fn s(p: &std::path::Path) -> &str {
    p.to_str().unwrap()
}

/// Runs the `dmio` binary with `args` and returns what it did.
pub fn dmio(args: &[&str]) -> std::process::Output {
    std::process::Command::new(env!("CARGO_BIN_EXE_dmio"))
        .args(args)
        .output()
        .unwrap()
}

/// The number just before `unit` that follows `after` in `text`, e.g. `"about 2.61 GiB"`.
pub fn number_after(text: &str, after: &str, unit: &str) -> f64 {
    let start = text
        .find(after)
        .unwrap_or_else(|| panic!("{after:?} not in {text}"))
        + after.len();
    let rest = &text[start..];
    let end = rest
        .find(unit)
        .unwrap_or_else(|| panic!("{unit:?} not after {after:?} in {text}"));
    rest[..end].trim().parse().unwrap()
}

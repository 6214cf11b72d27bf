//! Helpers shared by the integration tests.

use dmio::check::cases::{all_cases, OpCase};
use dmio::tensor::Float;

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

/// Lists one test per registered case: `per_case_tests!(check_fn; add, sub, ...)` expands to a
/// `#[test] fn add() { check_fn("add") }` for each name, and a test that the list is the registry.
#[macro_export]
macro_rules! per_case_tests {
    ($check:path; $($name:ident),+ $(,)?) => {
        $(
            #[test]
            fn $name() {
                $check(stringify!($name));
            }
        )+

        #[test]
        fn every_registered_case_has_a_test() {
            let listed = [$(stringify!($name)),+];
            let registered: Vec<&str> =
                dmio::check::cases::all_cases::<f64>().iter().map(|c| c.name).collect();
            assert_eq!(listed.to_vec(), registered, "the test list and the case registry differ");
        }
    };
}

/// The names of all registered cases, in registry order, for `per_case_tests!`.
#[macro_export]
macro_rules! all_case_names {
    ($mac:ident; $check:path) => {
        $mac!($check;
            add, add_broadcast, sub_broadcast, mul_broadcast, mul_scalar_tensor, div_broadcast,
            mul_self, neg, add_scalar, mul_scalar, exp, log, sqrt, pow, abs, clamp,
            matmul_2d, matmul_batched, matmul_broadcast, matmul_vector_like,
            sum_axis, sum_axes_keepdim, sum_all, mean_axes, mean_keepdim, max_axis, max_axes_keepdim,
            softmax_last, softmax_middle, log_softmax_last, log_softmax_first,
            reshape, permute, transpose, concat, split, narrow, pad, index_select, gather,
            relu, leaky_relu, sigmoid, tanh, gelu, softplus, softplus_wide, sigmoid_wide,
            smish, smish_wide,
        );
    };
}

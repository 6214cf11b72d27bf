//! Refusing a pair, or a training run, too large for the memory before it runs out of it.
//!
//! A phone's 12-megapixel pair needs 19.3 GiB with the bundled model (measured at 4000 × 3000,
//! in 400 s on 2 cores), and a process that asks for more than the machine has is killed without
//! a word. So before the network runs on a large pair, [`check_memory`] estimates what the run
//! will take and refuses with a message that says how much and what to do instead;
//! [`check_training_memory`] does the same for `dmio train` before its first step.
//!
//! The estimate is measured, not modelled: the network runs first on the pair's top
//! [`PROBE_ROWS`] rows, at its full width (the all-pairs correlation grows with the width), and
//! [`CountingAllocator`] (installed by the `dmio` binary) counts the most heap bytes that run
//! held at once. The network's memory grows in proportion to its rows at a fixed width, so that
//! peak (less the convolutions' scratch, which stays the same) times the padded rows over the
//! probe's is the run's heap; the resident memory the operating system sees is that plus the
//! allocator's slack ([`resident_estimate`]: its free lists and per-thread arenas). Measured with
//! the bundled model on full-size Aloe, six crops of it (0.35 to 1.42 megapixels, 280 to 1110
//! rows, 320 to 1282 columns) and Aloe enlarged to 2800 × 2400 and 4000 × 3000 (6.7 and 12
//! megapixels): the estimated heap within −3 … +2 % of the full run's (measured up to 6.7
//! megapixels), the estimated peak resident memory within −1 … +7 % of the `VmHWM` the run
//! reached (12 megapixels: 20.1 against 19.3 GiB).

use super::common::{size_of, CliError, Model};
use super::progress::Progress;
use crate::layers::Module;
use crate::tensor::layout::narrow;
use crate::tensor::Tensor;
use crate::train::source::Batch;
use crate::train::trainer::Trainer;
use std::alloc::{GlobalAlloc, Layout, System};
use std::sync::atomic::{AtomicUsize, Ordering};

/// Rows of the probe run: a multiple of 32 (the network pads to one), past the few rows at which
/// the network's coarsest stages are mostly padding and the peak still grows faster than the rows.
pub const PROBE_ROWS: usize = 64;

/// Pairs of more pixels than this (the network's input, after `--downscale` and `--upscale`) are
/// checked even without `--max-memory`: 2²⁰, about 1024 × 1024 (some 2 GiB with the bundled model).
pub const PROBE_ABOVE: usize = 1 << 20;

/// The allocator's slack at the run's peak, per heap byte: the growth of `VmRSS` over the heap
/// peak, measured with the bundled model on 2 threads, was 16–24 % of the heap up to 1.4
/// megapixels, rounded up here.
pub const SLACK_PER_HEAP: f64 = 0.25;

/// The most slack counted: 1 GiB. It grows more slowly than the heap (0.56 GiB, 5 %, over the
/// 9.9 GiB heap of a 6.7-megapixel pair), whose large tensors are mapped and unmapped whole.
pub const MAX_SLACK: f64 = GIB;

/// The margin on a training step's estimated heap: the heap of a batch of B was 1–10 % more than
/// B times one sample's (four runs: `tiny` at 128×256 and 256×512, `tiny-igev`, `dmio`), and
/// the resident memory 1–3 % more than the heap (a step's tensors are large enough to be mapped
/// and unmapped whole); rounded up, so that all four were over-estimated (by 1–10 %).
pub const TRAINING_MARGIN: f64 = 0.15;

/// Heap bytes per parameter that writing a training checkpoint takes at its peak (the weights
/// and AdamW's moments copied and serialised): 47 for `tiny`, 39 for `dmio`, rounded up. For a
/// run of small crops the checkpoints, not the steps, set the peak.
pub const CHECKPOINT_BYTES_PER_PARAMETER: f64 = 48.0;

/// Heap bytes held now and the most held since the last [`heap_use_during`].
static LIVE: AtomicUsize = AtomicUsize::new(0);
static PEAK: AtomicUsize = AtomicUsize::new(0);

/// The system allocator, counting the bytes it holds for the process (at a cost within the
/// noise: 1–2 % of the network's time on half-size Aloe). The `dmio` binary installs
/// it (`#[global_allocator]`); without it the counts stay zero and [`check_memory`] checks
/// nothing.
pub struct CountingAllocator;

/// Counts an allocation of `size` bytes that succeeded.
fn gained(size: usize) {
    let now = LIVE.fetch_add(size, Ordering::Relaxed) + size;
    PEAK.fetch_max(now, Ordering::Relaxed);
}

/// Counts the release of an allocation of `size` bytes.
fn released(size: usize) {
    LIVE.fetch_sub(size, Ordering::Relaxed);
}

// SAFETY: every call is passed on to `System` unchanged (`alloc_zeroed` and `realloc` too: the
// trait's defaults would write the zeros and copy by hand, where `System` can take fresh zero
// pages and move pages); the counters only observe sizes.
unsafe impl GlobalAlloc for CountingAllocator {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        // SAFETY: the caller's contract for `alloc` is passed on as it is.
        let p = unsafe { System.alloc(layout) };
        if !p.is_null() {
            gained(layout.size());
        }
        p
    }

    unsafe fn alloc_zeroed(&self, layout: Layout) -> *mut u8 {
        // SAFETY: as for `alloc`.
        let p = unsafe { System.alloc_zeroed(layout) };
        if !p.is_null() {
            gained(layout.size());
        }
        p
    }

    unsafe fn dealloc(&self, p: *mut u8, layout: Layout) {
        // SAFETY: `p` came from this allocator with this layout, as the caller guarantees.
        unsafe { System.dealloc(p, layout) };
        released(layout.size());
    }

    unsafe fn realloc(&self, p: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        // SAFETY: as for `dealloc`; `new_size` is valid for `layout`'s alignment by contract.
        let q = unsafe { System.realloc(p, layout, new_size) };
        if !q.is_null() {
            released(layout.size());
            gained(new_size);
        }
        q
    }
}

/// The largest allocation the system allocator is asked to serve from its heap, and the free
/// memory it may keep at the heap's top: 1 GiB ([`keep_freed_memory`]).
pub const KEPT_BYTES: i32 = 1 << 30;

/// Asks the system allocator (glibc's; elsewhere this does nothing) to keep the memory the
/// network frees for its next tensors instead of handing it back to the kernel.
///
/// By default glibc maps every allocation above a threshold (dynamic, at most 32 MiB) afresh and
/// unmaps it when it is freed, and the kernel zeroes each page again on its first touch. The
/// network allocates and frees tensors of tens of MiB in every op, so on quarter-size Aloe with
/// `dmio infer`'s default that was 5.8 million page faults and 10 s of system time in a 17 s run.
/// With both thresholds at [`KEPT_BYTES`] (measured on 2 threads, the same bits out): that run
/// 16.9 → 11.1 s, full-size Aloe 7.7 → 5.6 s, a `tiny` training step of the bundle's recipe
/// 1.95 → 1.6 s, each with the same or a lower peak resident memory (thresholds of 64 and
/// 256 MiB gained less). Called once by the `dmio` binary and the examples before any work.
///
/// It costs memory on large pairs: Aloe enlarged to 2564 × 2220 ran in 109.5 s instead of
/// 145.6 s but peaked at 11.7 instead of 9.1 GiB (the heap's free memory is scattered between
/// live tensors). So a run that [`check_memory`] checks, the one the estimate was measured for,
/// first undoes it ([`return_freed_memory`]).
pub fn keep_freed_memory() {
    set_allocator_thresholds(KEPT_BYTES, KEPT_BYTES);
}

/// Undoes [`keep_freed_memory`]: glibc's thresholds as its defaults settle once large blocks
/// have been freed (32 MiB to map an allocation afresh, 64 MiB of free memory at the heap's top
/// to hand back).
pub fn return_freed_memory() {
    set_allocator_thresholds(32 << 20, 64 << 20);
}

/// Sets glibc's `M_MMAP_THRESHOLD` and `M_TRIM_THRESHOLD` (bytes); elsewhere does nothing.
fn set_allocator_thresholds(mmap: i32, trim: i32) {
    #[cfg(all(target_os = "linux", target_env = "gnu"))]
    // SAFETY: `mallopt` only sets two of the allocator's parameters, and glibc serialises it
    // with allocations.
    unsafe {
        libc::mallopt(libc::M_MMAP_THRESHOLD, mmap);
        libc::mallopt(libc::M_TRIM_THRESHOLD, trim);
    }
    #[cfg(not(all(target_os = "linux", target_env = "gnu")))]
    let _ = (mmap, trim);
}

/// The bytes this process holds (`VmRSS`; 0 where `/proc` does not say), after the allocator has
/// handed back the free memory it kept ([`keep_freed_memory`]): the run would reuse that memory,
/// so it is not counted as held.
fn resident_now() -> f64 {
    #[cfg(all(target_os = "linux", target_env = "gnu"))]
    // SAFETY: `malloc_trim` only returns free pages of the allocator's heaps to the kernel.
    unsafe {
        libc::malloc_trim(0);
    }
    proc_kib("/proc/self/status", "VmRSS:").unwrap_or(0.0)
}

/// Whether [`CountingAllocator`] is the process's allocator (it then holds some bytes already:
/// the embedded weights are read into tensors before any check).
pub fn counting() -> bool {
    LIVE.load(Ordering::Relaxed) > 0
}

/// The heap a computation took, in bytes beyond what was held before it (0 without
/// [`CountingAllocator`]).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct HeapUse {
    /// The most held at once during it.
    pub peak: usize,
    /// What it left held: the convolutions' per-thread scratch (`tensor::scratch`), kept for
    /// the next call, whose size does not grow with the image.
    pub retained: usize,
}

/// Runs `f` and returns its result with the heap it took. Not meant to overlap another call.
pub fn heap_use_during<R>(f: impl FnOnce() -> R) -> (R, HeapUse) {
    let before = LIVE.load(Ordering::Relaxed);
    PEAK.store(before, Ordering::Relaxed);
    let result = f();
    let beyond = |bytes: usize| bytes.saturating_sub(before);
    let (peak, after) = (PEAK.load(Ordering::Relaxed), LIVE.load(Ordering::Relaxed));
    let retained = beyond(after).min(beyond(peak));
    (
        result,
        HeapUse {
            peak: beyond(peak),
            retained,
        },
    )
}

/// The heap bytes a run on `rows` rows will take, from the heap a probe on `probe_rows` rows at
/// the same width took: its retained scratch once, the rest of its peak scaled by the rows (both
/// padded to multiples of 32 as the network pads them).
pub fn scaled_estimate(probe: HeapUse, probe_rows: usize, rows: usize) -> f64 {
    let padded = |r: usize| r.div_ceil(32) * 32;
    let per_rows = (probe.peak - probe.retained) as f64 / padded(probe_rows) as f64;
    probe.retained as f64 + per_rows * padded(rows) as f64
}

/// The resident bytes a run taking `heap` bytes of heap adds: the heap and the allocator's slack,
/// [`SLACK_PER_HEAP`] of it but at most [`MAX_SLACK`].
pub fn resident_estimate(heap: f64) -> f64 {
    heap + (SLACK_PER_HEAP * heap).min(MAX_SLACK)
}

/// A value of `key` in a `/proc` file's `key: N kB` lines, in bytes.
fn proc_kib(file: &str, key: &str) -> Option<f64> {
    let text = std::fs::read_to_string(file).ok()?;
    let value = text.lines().find_map(|l| l.strip_prefix(key))?;
    let kib: f64 = value.trim().trim_end_matches("kB").trim().parse().ok()?;
    Some(kib * 1024.0)
}

/// The most bytes this process may hold at the network's peak: `--max-memory` GiB, or what it
/// holds now (`VmRSS`) plus what the system has available (`MemAvailable`); `None` where `/proc`
/// does not say.
fn memory_limit(max_memory_gib: Option<f64>, resident: f64) -> Option<(f64, &'static str)> {
    match max_memory_gib {
        Some(gib) => Some((gib * GIB, "the --max-memory limit")),
        None => proc_kib("/proc/meminfo", "MemAvailable:").map(|free| {
            (
                resident + free,
                "what this process holds and the memory available",
            )
        }),
    }
}

const GIB: f64 = (1u64 << 30) as f64;

/// Refuses the pair `(left, right)` (`[1, 3, H, W]`, as the network will see it) when its run
/// would take more memory than the limit (`--max-memory`, or what is available). Checked for
/// pairs of more than [`PROBE_ABOVE`] pixels, or any size with `--max-memory`, when they have
/// more rows than [`PROBE_ROWS`] and the binary counts its heap; the probe costs a run on
/// [`PROBE_ROWS`] of the rows (shown as the stage `{prefix}memory check` on `progress`). A pair
/// that fits gets a `memory:` line on stderr with the estimate. `hint(s)` says how to run the
/// pair `s` times smaller (per side), the least that would fit. A checked pair runs with the
/// allocator's default behaviour ([`return_freed_memory`]), which the estimate was measured with.
pub fn check_memory(
    model: &Model,
    (left, right): (&Tensor<f32>, &Tensor<f32>),
    (progress, prefix): (&Progress, &str),
    hint: &dyn Fn(usize) -> String,
) -> Result<(), CliError> {
    let (h, w) = size_of(left);
    let asked = model.max_memory.is_some() || h * w > PROBE_ABOVE;
    if !asked {
        return Ok(());
    }
    return_freed_memory();
    if h <= PROBE_ROWS || !counting() {
        return Ok(());
    }
    let resident = resident_now();
    let Some((limit, what)) = memory_limit(model.max_memory, resident) else {
        return Ok(());
    };
    let (top_left, top_right) = (
        narrow(left, 2, 0, PROBE_ROWS),
        narrow(right, 2, 0, PROBE_ROWS),
    );
    progress.stage(format!("{prefix}memory check"));
    let (_, probe) = heap_use_during(|| model.net.infer(&top_left, &top_right, model.iters));
    let run = resident_estimate(scaled_estimate(probe, PROBE_ROWS, h));
    if resident + run <= limit {
        progress.println(&format!(
            "memory: the network on this {w}×{h} pair needs about {:.2} GiB of the {:.2} allowed",
            (resident + run) / GIB,
            limit / GIB
        ));
        return Ok(());
    }
    let advice = match limit > resident {
        true => hint(shrink_to_fit(run, limit - resident)),
        false => format!(
            "this process already holds {:.2} GiB before the network runs",
            resident / GIB
        ),
    };
    Err(CliError::input(format!(
        "the network on this {w}×{h} pair would need about {:.2} GiB, more than {what} ({:.2} GiB): {advice}",
        (resident + run) / GIB,
        limit / GIB,
    )))
}

/// `--max-memory` is a positive number of GiB, if given.
pub fn check_max_memory(gib: Option<f64>) -> Result<(), CliError> {
    match gib {
        Some(g) if !(g.is_finite() && g > 0.0) => Err(CliError::input(format!(
            "--max-memory {g}: must be a positive number of GiB"
        ))),
        _ => Ok(()),
    }
}

/// Refuses a training run whose steps would take more memory than the limit (`--max-memory`
/// GiB, or what is available), before its first step: a step of this run's settings on one
/// sample of `batch` (the run's next batch; [`Trainer::probe_step`], on a network drawn afresh,
/// so that the run itself is untouched) is counted, its heap beyond the weights, their
/// gradients and AdamW's two moments (four copies of the parameters, counted once) is
/// multiplied by the batch, and [`TRAINING_MARGIN`] is added; the writing of a checkpoint
/// ([`CHECKPOINT_BYTES_PER_PARAMETER`]) is the other candidate for the peak. `resumed`: the
/// batch and crop are the run's own, so the advice is another machine. Returns the `memory:`
/// line of a run that fits; `None` when nothing could be checked (no counting allocator, no
/// `/proc`, or a probe step that failed: the run's own first step will say why).
pub fn check_training_memory(
    trainer: &Trainer,
    batch: &Batch,
    max_memory_gib: Option<f64>,
    resumed: bool,
) -> Result<Option<String>, CliError> {
    if !counting() {
        return Ok(None);
    }
    let resident = resident_now();
    let Some((limit, what)) = memory_limit(max_memory_gib, resident) else {
        return Ok(None);
    };
    let (stepped, probe) = heap_use_during(|| trainer.probe_step(batch));
    if stepped.is_err() {
        return Ok(None);
    }
    let estimate = TrainingEstimate::new(probe, trainer.net.parameter_count(), resident);
    let (b, [_, _, h, w]) = (
        trainer.args.batch,
        batch.left.shape().try_into().unwrap_or([0; 4]),
    );
    let plural = if b == 1 { "" } else { "s" };
    let step = format!("this run ({b} crop{plural} of {w}×{h} per step)");
    let need = estimate.need(b);
    if need <= limit {
        return Ok(Some(format!(
            "memory: {step} needs about {:.2} GiB of the {:.2} allowed",
            need / GIB,
            limit / GIB
        )));
    }
    Err(CliError::input(format!(
        "{step} would need about {:.2} GiB, more than {what} ({:.2} GiB): {}",
        need / GIB,
        limit / GIB,
        estimate.advice(b, limit, resumed)
    )))
}

/// A training run's memory, from a one-sample probe step ([`check_training_memory`]).
struct TrainingEstimate {
    /// What the process holds before the run, in bytes.
    resident: f64,
    /// Heap bytes that do not grow with the batch: scratch, weights, gradients, moments.
    fixed: f64,
    /// Heap bytes per sample of a step.
    per_sample: f64,
    /// Resident bytes at a checkpoint's writing.
    checkpoint: f64,
    /// The network's parameters.
    parameters: usize,
}

impl TrainingEstimate {
    fn new(probe: HeapUse, parameters: usize, resident: f64) -> Self {
        let fixed = probe.retained as f64 + 4.0 * 4.0 * parameters as f64;
        let mut estimate = Self {
            resident,
            fixed,
            per_sample: (probe.peak as f64 - fixed).max(0.0),
            checkpoint: 0.0,
            parameters,
        };
        estimate.checkpoint =
            estimate.with_margin(CHECKPOINT_BYTES_PER_PARAMETER * parameters as f64);
        estimate
    }

    /// Resident bytes for `heap` bytes of heap: the process as it stands plus the heap and
    /// [`TRAINING_MARGIN`].
    fn with_margin(&self, heap: f64) -> f64 {
        self.resident + heap * (1.0 + TRAINING_MARGIN)
    }

    /// The run's peak at `batch` samples per step: its steps' or its checkpoints'.
    fn need(&self, batch: usize) -> f64 {
        let step = self.with_margin(self.fixed + batch as f64 * self.per_sample);
        step.max(self.checkpoint)
    }

    /// How to make a run of `batch` samples per step fit in `limit` bytes.
    fn advice(&self, batch: usize, limit: f64, resumed: bool) -> String {
        let fits = (1..batch).rev().find(|&k| self.need(k) <= limit);
        match (fits, resumed) {
            (_, true) => "resume the run on a machine with more memory".to_string(),
            _ if self.checkpoint > limit => format!(
                "its checkpoints alone need about {:.2} GiB ({} parameters)",
                self.checkpoint / GIB,
                self.parameters
            ),
            (Some(1), false) => "use --batch 1, or a smaller --crop".to_string(),
            (Some(k), false) => format!("use --batch {k} or less, or a smaller --crop"),
            (None, false) => "use a smaller --crop".to_string(),
        }
    }
}

/// The least whole factor `s` for which a run of `run` bytes, `s` times smaller per side (`s²`
/// fewer pixels), fits in `room` bytes (at least 2).
pub fn shrink_to_fit(run: f64, room: f64) -> usize {
    let s = (run / room.max(1.0)).sqrt().ceil();
    (s as usize).max(2)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_estimate_scales_the_probe_by_the_padded_rows() {
        // 1100 rows pad to 1120 = 17.5 × 64; a 110 MiB probe peak of which 10 MiB is scratch
        // kept after it: 10 + 100 × 17.5 MiB of heap.
        let mib = 1 << 20;
        let probe = HeapUse {
            peak: 110 * mib,
            retained: 10 * mib,
        };
        let expected = (10.0 + 100.0 * 17.5) * mib as f64;
        assert_eq!(scaled_estimate(probe, 64, 1100), expected);
        // A probe of 40 rows is padded to 64 like the network pads it.
        assert_eq!(scaled_estimate(probe, 40, 1100), expected);
    }

    #[test]
    fn heap_use_is_zero_without_the_counting_allocator() {
        // The unit-test binary runs on the default allocator: nothing is counted, so the
        // check is off rather than wrong.
        let (v, used) = heap_use_during(|| vec![1u8; 1 << 20]);
        assert_eq!(v.len(), 1 << 20);
        assert!(!counting());
        assert_eq!(
            used,
            HeapUse {
                peak: 0,
                retained: 0
            }
        );
    }

    #[test]
    fn the_slack_is_a_quarter_of_the_heap_up_to_a_gib() {
        assert_eq!(resident_estimate(2.0 * GIB), 2.5 * GIB);
        assert_eq!(resident_estimate(4.0 * GIB), 5.0 * GIB);
        assert_eq!(resident_estimate(10.0 * GIB), 11.0 * GIB);
    }

    #[test]
    fn a_training_step_grows_with_the_batch_and_the_advice_is_the_largest_that_fits() {
        // 2²⁰ parameters: 16 MiB of weights, gradients and moments, 48 MiB at a checkpoint; the
        // probe's peak 116 MiB, so 100 MiB per sample. Resident memory left out (0).
        let mib = (1 << 20) as f64;
        let probe = HeapUse {
            peak: 116 << 20,
            retained: 0,
        };
        let estimate = TrainingEstimate::new(probe, 1 << 20, 0.0);
        let close = |a: f64, b: f64| (a - b).abs() < 1e-6 * b;
        assert!(close(estimate.need(4), (16.0 + 400.0) * 1.15 * mib));
        assert!(close(estimate.need(2), (16.0 + 200.0) * 1.15 * mib));
        // Batch 3 needs 363 MiB, batch 2 248 MiB.
        let advice = |limit_mib: f64, resumed| estimate.advice(4, limit_mib * mib, resumed);
        assert_eq!(
            advice(300.0, false),
            "use --batch 2 or less, or a smaller --crop"
        );
        assert_eq!(advice(140.0, false), "use --batch 1, or a smaller --crop");
        assert_eq!(advice(100.0, false), "use a smaller --crop");
        assert!(advice(50.0, false).starts_with("its checkpoints alone need about 0.05 GiB"));
        assert_eq!(
            advice(300.0, true),
            "resume the run on a machine with more memory"
        );
    }

    #[test]
    fn the_suggested_reduction_is_the_least_that_fits() {
        // 10 GiB into 3: 2 × 2 leaves 2.5 GiB (fits), so 2; into 2.4: 2.5 does not fit, 3 does.
        assert_eq!(shrink_to_fit(10.0 * GIB, 3.0 * GIB), 2);
        assert_eq!(shrink_to_fit(10.0 * GIB, 2.4 * GIB), 3);
        // Barely too large still asks for half the size; no room at all asks for much less.
        assert_eq!(shrink_to_fit(1.01 * GIB, GIB), 2);
        assert!(shrink_to_fit(GIB, -5.0) > 1000);
    }
}

//! The `dmio` command line. Each subcommand's options and logic live in the library
//! (`dmio::cli::<name>`); this file only dispatches.

use clap::{Parser, Subcommand};
use dmio::check::{default_fixture_dir, report};
use dmio::cli::{self, common::exit_with};
use std::path::PathBuf;
use std::process::ExitCode;

/// The system allocator, counting the heap it holds so that `infer` and `eval` can refuse a pair
/// too large for the memory before running out of it (`dmio::cli::memory`).
#[global_allocator]
static ALLOCATOR: cli::memory::CountingAllocator = cli::memory::CountingAllocator;

#[derive(Parser)]
#[command(
    name = "dmio",
    version,
    about = "DMIO stereo matching on a deterministic CPU autograd core"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Run every op and layer case: f64 gradient check and PyTorch fixture comparison; exit 1 if any
    /// fails.
    Selfcheck {
        /// Directory holding the fixtures (default: this source tree's tests/fixtures).
        #[arg(long)]
        fixtures: Option<PathBuf>,
    },
    /// The disparity of a stereo pair, as PFM, KITTI 16-bit PNG and/or a colour-mapped PNG.
    Infer(cli::infer::InferArgs),
    /// EPE, bad-1/2/3 and KITTI D1 of the network against ground truth: one pair, or a whole
    /// benchmark split (--dataset).
    Eval(cli::eval::EvalArgs),
    /// Train a preset on procedural scenes or a dataset, with checkpoints and --resume.
    Train(Box<cli::train::TrainCliArgs>),
    /// Check another backend: run the inference a reference file describes and compare each
    /// intermediate tensor it holds; exit 1 if any differs by more than --tol.
    Verify(cli::verify::VerifyArgs),
    /// Average the weights of checkpoints of one network into a new model file.
    Average(cli::average::AverageArgs),
}

fn selfcheck(fixtures: Option<PathBuf>) -> ExitCode {
    let dir = fixtures.unwrap_or_else(default_fixture_dir);
    let rows = report::run(&dir);
    print!("{}", report::format_table(&rows));
    let failed = rows.iter().filter(|r| !r.ok()).count();
    println!("{} ops and layers, {failed} failed", rows.len());
    if failed == 0 {
        ExitCode::SUCCESS
    } else {
        ExitCode::FAILURE
    }
}

fn main() -> ExitCode {
    cli::memory::keep_freed_memory();
    match Cli::parse().command {
        Command::Selfcheck { fixtures } => selfcheck(fixtures),
        Command::Infer(args) => exit_with(cli::infer::run(&args)),
        Command::Eval(args) => exit_with(cli::eval::run(&args)),
        Command::Train(args) => exit_with(cli::train::run(&args)),
        Command::Average(args) => exit_with(cli::average::run(&args)),
        Command::Verify(args) => match cli::verify::run(&args) {
            Ok(true) => ExitCode::SUCCESS,
            Ok(false) => ExitCode::FAILURE,
            Err(e) => exit_with(Err(e)),
        },
    }
}

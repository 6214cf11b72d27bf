//! The `dmio` command line.

use clap::{Parser, Subcommand};
use dmio::check::{default_fixture_dir, report};
use std::path::PathBuf;
use std::process::ExitCode;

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
}

fn main() -> ExitCode {
    match Cli::parse().command {
        Command::Selfcheck { fixtures } => {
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
    }
}

//! The progress bar on stderr: stages and iterations of a run, drawn only when the run lasts
//! longer than about a second (and stderr is a terminal; indicatif checks that), never with
//! `--quiet`.

use indicatif::{ProgressBar, ProgressDrawTarget, ProgressStyle};
use std::sync::mpsc;
use std::thread::JoinHandle;
use std::time::Duration;

/// How long a run goes before its bar appears.
pub const SHOW_AFTER: Duration = Duration::from_secs(1);

/// A progress bar over `total` steps that stays hidden for the first [`SHOW_AFTER`].
pub struct Progress {
    bar: ProgressBar,
    /// Dropping the sender tells the reveal thread that the run is over.
    stop: Option<mpsc::Sender<()>>,
    reveal: Option<JoinHandle<()>>,
}

impl Progress {
    /// A bar over `total` steps; with `quiet` it never draws.
    pub fn new(total: u64, quiet: bool) -> Self {
        let bar = ProgressBar::with_draw_target(Some(total), ProgressDrawTarget::hidden());
        let style = ProgressStyle::with_template(
            "{spinner} [{elapsed_precise}] {bar:30} {pos}/{len} {wide_msg}",
        )
        .expect("a valid template");
        bar.set_style(style);
        if quiet {
            return Self {
                bar,
                stop: None,
                reveal: None,
            };
        }
        let (stop, wait) = mpsc::channel::<()>();
        let shown = bar.clone();
        let reveal = std::thread::spawn(move || {
            // Woken early (run over) by the sender's drop: then nothing is drawn.
            if let Err(mpsc::RecvTimeoutError::Timeout) = wait.recv_timeout(SHOW_AFTER) {
                shown.set_draw_target(ProgressDrawTarget::stderr());
                shown.enable_steady_tick(Duration::from_millis(120));
            }
        });
        Self {
            bar,
            stop: Some(stop),
            reveal: Some(reveal),
        }
    }

    /// Shows `message` as the current stage.
    pub fn stage(&self, message: impl Into<String>) {
        self.bar.set_message(message.into());
    }

    /// `steps` more steps to go (a run that turned out longer than planned).
    pub fn extend(&self, steps: u64) {
        self.bar.inc_length(steps);
    }

    /// Prints `line` on stderr above the bar (hidden while it prints).
    pub fn println(&self, line: &str) {
        self.bar.suspend(|| eprintln!("{line}"));
    }

    /// `steps` steps done at once (a run whose answer was already there).
    pub fn skip(&self, steps: u64) {
        self.bar.inc(steps);
    }

    /// One step done.
    pub fn step(&self) {
        self.bar.inc(1);
    }

    /// Removes the bar (if drawn) and stops the reveal timer.
    pub fn finish(&mut self) {
        self.stop.take();
        if let Some(t) = self.reveal.take() {
            let _ = t.join();
        }
        self.bar.finish_and_clear();
    }
}

impl Drop for Progress {
    fn drop(&mut self) {
        self.finish();
    }
}

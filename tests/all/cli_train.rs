//! `dmio train` from the command line (issue 7, items 3–4): a run paused and resumed, and a run
//! killed with SIGKILL mid-way and resumed, end with the bytes of the uninterrupted run's weights;
//! misuse of `--resume` and `--out` is refused with exit code 2.

use crate::common::number_after;
use std::path::Path;
use std::process::{Command, Output};
use std::time::{Duration, Instant};

const SETTINGS: &[&str] = &[
    "--preset", "tiny", "--steps", "6", "--batch", "1", "--crop", "32", "64", "--iters", "2",
    "--seed", "3",
];

fn dmio() -> Command {
    let mut c = Command::new(env!("CARGO_BIN_EXE_dmio"));
    c.arg("train")
        .arg("--quiet")
        .arg("--validate-every")
        .arg("0");
    c
}

fn ok(out: Output) -> Output {
    assert!(
        out.status.success(),
        "dmio train failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    out
}

fn weights(dir: &Path) -> Vec<u8> {
    std::fs::read(dir.join("model.safetensors")).unwrap()
}

fn fresh(dir: &Path, extra: &[&str]) -> Output {
    dmio()
        .args(SETTINGS)
        .arg("--out")
        .arg(dir)
        .args(extra)
        .output()
        .unwrap()
}

fn resume(dir: &Path) -> Output {
    dmio().arg("--resume").arg(dir).output().unwrap()
}

#[test]
fn paused_and_killed_runs_resume_to_the_same_weights() {
    let root = tempfile::tempdir().unwrap();
    let straight = root.path().join("straight");
    ok(fresh(&straight, &["--checkpoint-every", "3"]));

    let paused = root.path().join("paused");
    ok(fresh(&paused, &["--stop-at", "2"]));
    ok(resume(&paused));
    assert!(weights(&straight) == weights(&paused), "2 + resume differs");

    // A checkpoint after every step; the run is killed once two steps are checkpointed.
    let killed = root.path().join("killed");
    let mut child = dmio()
        .args(SETTINGS)
        .arg("--out")
        .arg(&killed)
        .args(["--checkpoint-every", "1"])
        .spawn()
        .unwrap();
    let started = Instant::now();
    let rows = |dir: &Path| {
        std::fs::read_to_string(dir.join("train.csv"))
            .map(|t| t.lines().count().saturating_sub(1))
            .unwrap_or(0)
    };
    while rows(&killed) < 2 && started.elapsed() < Duration::from_secs(120) {
        std::thread::sleep(Duration::from_millis(20));
    }
    child.kill().unwrap(); // SIGKILL on Unix
    let status = child.wait().unwrap();
    assert!(rows(&killed) >= 2, "the run did not get going");
    if !status.success() {
        ok(resume(&killed));
    }
    assert!(
        weights(&straight) == weights(&killed),
        "kill + resume differs"
    );
    let curve = std::fs::read_to_string(killed.join("train.csv")).unwrap();
    let steps: Vec<&str> = curve
        .lines()
        .skip(1)
        .map(|l| l.split(',').next().unwrap())
        .collect();
    assert_eq!(
        steps,
        ["0", "1", "2", "3", "4", "5"],
        "each step once in the curve"
    );
}

/// A resumed run checkpoints and validates as the run was started to (its state keeps the
/// options), unless the command line says otherwise.
#[test]
fn a_resumed_run_keeps_its_validation_options_unless_told_otherwise() {
    let root = tempfile::tempdir().unwrap();
    let dir = root.path().join("run");
    let train = |args: &[&str]| {
        let bin = env!("CARGO_BIN_EXE_dmio");
        ok(Command::new(bin)
            .arg("train")
            .arg("--quiet")
            .args(args)
            .output()
            .unwrap())
    };
    let path = dir.to_str().unwrap();
    let mut first = SETTINGS.to_vec();
    first.extend(["--out", path, "--validate-every", "3", "--stop-at", "2"]);
    first.extend(["--validate-scenes", "1", "--validate-iters", "1"]);
    train(&first);
    train(&["--resume", path, "--stop-at", "4"]);
    train(&["--resume", path, "--validate-every", "0"]);
    let curve = std::fs::read_to_string(dir.join("val.csv")).unwrap();
    let mut steps: Vec<&str> = curve
        .lines()
        .skip(1)
        .map(|l| l.split(',').next().unwrap())
        .collect();
    steps.dedup();
    // Validated at the start and at step 3 (kept on the first resume), not at 6 (turned off).
    assert_eq!(steps, ["0", "3"], "{curve}");
}

#[test]
fn misuse_of_resume_and_out_is_refused() {
    let root = tempfile::tempdir().unwrap();
    let dir = root.path().join("run");
    ok(fresh(&dir, &["--stop-at", "1"]));

    let again = fresh(&dir, &[]);
    assert_eq!(again.status.code(), Some(2));
    let msg = String::from_utf8_lossy(&again.stderr);
    assert!(msg.contains("already holds a run"), "{msg}");

    let mixed = dmio()
        .arg("--resume")
        .arg(&dir)
        .args(["--steps", "9"])
        .output()
        .unwrap();
    assert_eq!(mixed.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&mixed.stderr).contains("--steps"));

    let nothing = resume(&root.path().join("absent"));
    assert_eq!(nothing.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&nothing.stderr).contains("no checkpoint to resume"));

    let bad_crop = dmio()
        .arg("--out")
        .arg(root.path().join("b"))
        .args(["--crop", "30", "64"])
        .output()
        .unwrap();
    assert_eq!(bad_crop.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&bad_crop.stderr).contains("multiples of 32"));

    // The options of a fine-tuning stage: checked, and not for a resumed run.
    let refused = |extra: &[&str], needle: &str| {
        let out = fresh(&root.path().join("c"), extra);
        let msg = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{extra:?}: {msg}");
        assert!(msg.contains(needle) && !msg.contains("panicked"), "{msg}");
        assert!(!root.path().join("c/state.safetensors").exists());
    };
    refused(&["--background-depth", "1.5"], "--background-depth 1.5");
    refused(&["--shape-radius", "0.5", "0.2"], "--shape-radius 0.5 0.2");
    refused(&["--shape-aspect", "0", "1"], "--shape-aspect 0 1");
    refused(&["--supersample", "0"], "--supersample 0");
    refused(&["--supersample", "5"], "--supersample 5");
    refused(&["--upscaled", "0"], "--upscaled 0");
    refused(&["--upscaled", "5"], "--upscaled 5");
    refused(&["--upscaled", "3"], "--upscaled 3");
    refused(
        &["--noise-contrast", "0.5", "0.2"],
        "--noise-contrast 0.5 0.2",
    );
    refused(&["--noise-contrast", "0", "1.5"], "--noise-contrast 0 1.5");
    let absent = root.path().join("absent.safetensors");
    refused(&["--init", absent.to_str().unwrap()], "--init");
    refused(&["--reinit", "update_block"], "--reinit: needs --init");
    let model = dir.join("model.safetensors");
    let model = model.to_str().unwrap();
    refused(
        &["--init", model, "--reinit", "nowhere"],
        "--reinit nowhere",
    );
    refused(&["--freeze", "nowhere"], "--freeze nowhere");
    refused(&["--matching-loss", "NaN"], "--matching-loss NaN");
    refused(&["--volume-depths", "96", "40"], "--volume-depths 40");
    refused(&["--volume-depths", "0"], "--volume-depths 0");
    refused(&["--volume-depths", "544"], "--volume-depths 544");
    refused(&["--loss-max-disp", "0"], "--loss-max-disp 0");
    refused(&["--loss-max-disp", "513"], "--loss-max-disp 513");
    refused(&["--scene-disparity", "80", "1"], "--scene-disparity 80 1");
    refused(&["--scene-disparity", "0", "80"], "--scene-disparity 0 80");
    refused(
        &["--scene-disparity", "1", "600"],
        "--scene-disparity 1 600",
    );
    refused(
        &["--scenes-follow-depth"],
        "--scenes-follow-depth: needs --volume-depths",
    );
    // A setting given with --resume: exit 2, naming the option.
    let refused_on_resume = |extra: &[&str], needle: &str| {
        let out = dmio()
            .arg("--resume")
            .arg(&dir)
            .args(extra)
            .output()
            .unwrap();
        let msg = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{extra:?}: {msg}");
        assert!(msg.contains(needle), "{msg}");
    };
    refused_on_resume(&["--init", model], "--init");
    refused_on_resume(
        &["--supersample", "2"],
        "--supersample: a resumed run keeps",
    );
    refused_on_resume(
        &["--shape-aspect", "0.1", "1"],
        "--shape-aspect: a resumed run keeps",
    );
    refused_on_resume(
        &["--noise-contrast", "0", "1"],
        "--noise-contrast: a resumed run keeps",
    );
    refused_on_resume(
        &["--context-batch-stats"],
        "--context-batch-stats: a resumed run keeps",
    );
    refused_on_resume(
        &["--matching-loss", "1"],
        "--matching-loss: a resumed run keeps",
    );
    refused_on_resume(
        &["--volume-depths", "128"],
        "--volume-depths: a resumed run keeps",
    );
    refused_on_resume(
        &["--scene-disparity", "1", "128"],
        "--scene-disparity: a resumed run keeps",
    );
    refused_on_resume(
        &["--loss-max-disp", "192"],
        "--loss-max-disp: a resumed run keeps",
    );
    refused_on_resume(
        &["--scenes-follow-depth"],
        "--scenes-follow-depth: a resumed run keeps",
    );
}

/// The memory check before the first step (`dmio::cli::memory::check_training_memory`): the
/// default `tiny` run (4 crops of 128×256) peaks at 1.80 GiB resident here (`/usr/bin/time`
/// of complete runs), so under `--max-memory 1` it is refused before its folder exists, with a
/// smaller batch as the advice; a run that fits prints its estimate, near the peak it reports;
/// a resumed run that does not fit is refused with its checkpoint left as it was.
#[test]
fn a_run_whose_steps_do_not_fit_is_refused_before_its_first_step() {
    let root = tempfile::tempdir().unwrap();
    let big = root.path().join("big");
    let refused = dmio()
        .args([
            "--preset",
            "tiny",
            "--steps",
            "2",
            "--max-memory",
            "1",
            "--out",
        ])
        .arg(&big)
        .output()
        .unwrap();
    let msg = String::from_utf8_lossy(&refused.stderr);
    assert_eq!(refused.status.code(), Some(2), "{msg}");
    assert!(
        msg.starts_with("error: this run (4 crops of 256×128 per step) would need about"),
        "{msg}"
    );
    assert!(
        msg.contains("more than the --max-memory limit (1.00 GiB): use --batch"),
        "{msg}"
    );
    // Measured 1.86 GiB; the band allows another machine's allocator.
    let need = number_after(&msg, "would need about", "GiB");
    assert!(
        (1.6..=2.4).contains(&need),
        "estimate {need} GiB against 1.80 measured"
    );
    assert!(!big.exists(), "the refused run created its folder");
    let bad = dmio()
        .args(["--preset", "tiny", "--max-memory=-2", "--out"])
        .arg(&big)
        .output()
        .unwrap();
    let msg = String::from_utf8_lossy(&bad.stderr);
    assert_eq!(bad.status.code(), Some(2), "{msg}");
    assert!(
        msg.contains("--max-memory -2: must be a positive number of GiB"),
        "{msg}"
    );
    assert!(!big.exists());

    let small = root.path().join("small");
    let fits = ok(fresh(&small, &["--stop-at", "1", "--max-memory", "8"]));
    let msg = String::from_utf8_lossy(&fits.stderr);
    let need = number_after(&msg, "(1 crop of 64×32 per step) needs about", "GiB") * 1024.0;
    let peak = number_after(&msg, "peak memory", "MiB");
    // At these small crops the checkpoint's writing sets the peak, not the steps: the estimate
    // (the process as it stands and 48 bytes per parameter, plus 15 %) was 348 MiB against a
    // 317 MiB peak (+10 %).
    assert!(
        (0.85..=1.4).contains(&(need / peak)),
        "estimate {need:.0} MiB, peak {peak:.0} MiB"
    );

    let before = weights(&small);
    let resumed = dmio()
        .arg("--resume")
        .arg(&small)
        .args(["--max-memory", "0.01"])
        .output()
        .unwrap();
    let msg = String::from_utf8_lossy(&resumed.stderr);
    assert_eq!(resumed.status.code(), Some(2), "{msg}");
    assert!(
        msg.contains("resume the run on a machine with more memory"),
        "{msg}"
    );
    assert_eq!(weights(&small), before);
}

//! The memory check of `dmio infer` / `dmio eval` (`dmio::cli::memory`): a pair whose run would
//! take more than `--max-memory` (or than the machine has) is refused before anything runs or is
//! written, with the reduction that would fit; a pair that fits runs as it would without the check.
//! With the bundled model on the Aloe pair of `assets/aloe/`.

use crate::common::{dmio, number_after, s};
use std::path::{Path, PathBuf};
use std::process::Output;

fn aloe(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("assets/aloe")
        .join(name)
}

fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

/// Full-size Aloe (1282 × 1110) with the bundled model peaks at 2.4 GiB resident (`VmHWM` of
/// complete runs: 2.38–2.44 GiB on two machines, README). Under `--max-memory 1` it is refused
/// by infer and by eval, before any output exists, with a half-size run as the advice (2.4 GiB in
/// a quarter of the pixels is about 0.6 GiB).
#[test]
fn a_full_size_pair_beyond_the_limit_is_refused_with_the_reduction_that_fits() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("d.pfm");
    let (l, r, gt) = (aloe("aloeL.jpg"), aloe("aloeR.jpg"), aloe("aloeGT.png"));
    let pair = [
        "--left",
        s(&l),
        "--right",
        s(&r),
        "--out",
        s(&out),
        "--quiet",
    ];
    let limit = ["--max-memory", "1"];
    // The network at the pair's own size: infer's default would reduce it, eval's does not.
    for command in [
        vec!["infer", "--downscale", "1"],
        vec!["eval", "--gt", s(&gt)],
    ] {
        let o = dmio(&[&command[..], &pair[..], &limit[..]].concat());
        let err = stderr(&o);
        assert_eq!(o.status.code(), Some(2), "{err}");
        assert_eq!(err.lines().count(), 1, "{err}");
        assert!(
            err.starts_with("error: the network on this 1282×1110 pair"),
            "{err}"
        );
        assert!(
            err.contains("more than the --max-memory limit (1.00 GiB)"),
            "{err}"
        );
        assert!(
            err.contains("(--downscale 2, or --downscale auto)"),
            "{err}"
        );
        // The estimate against the measured peak: the probe's heap scales within a few per cent
        // (the module's measurements); the allocator's slack counted (a quarter of the heap) is
        // more than the most measured (24 %), and another machine's allocator may keep less,
        // hence the band reaching further up (measured: 2.55 GiB).
        let need = number_after(&err, "would need about", "GiB");
        assert!(
            (2.2..=3.1).contains(&need),
            "estimate {need} GiB against 2.4 measured"
        );
        assert_eq!(
            std::fs::read_dir(dir.path()).unwrap().count(),
            0,
            "a file was written"
        );
    }
    // infer's default reduces the pair to half size (0.7 GiB, README); below that, the advice
    // is the next reduction, and no longer the auto that chose this one.
    // Its coarse run, at 1/5 of the size, is checked too and fits: a `memory:` line first.
    let o = dmio(&[&["infer"], &pair[..], &["--max-memory", "0.5"]].concat());
    let err = stderr(&o);
    assert_eq!(o.status.code(), Some(2), "{err}");
    let lines: Vec<&str> = err.lines().collect();
    assert_eq!(lines.len(), 2, "{err}");
    assert!(
        lines[0].starts_with("memory: the network on this 256×222 pair"),
        "{err}"
    );
    assert!(
        lines[1].starts_with("error: the network on this 641×555 pair"),
        "{err}"
    );
    assert!(lines[1].ends_with("(--downscale 4)"), "{err}");
    assert_eq!(std::fs::read_dir(dir.path()).unwrap().count(), 0);
}

/// A pair that fits: quarter-size Aloe under a generous `--max-memory` (which checks any pair
/// taller than the 64-row probe) gives the same disparity, bit for bit, as without it, and the
/// estimate it prints is near the peak resident memory the run reports.
#[test]
fn a_pair_that_fits_runs_unchanged_and_its_estimate_is_near_its_peak() {
    let dir = tempfile::tempdir().unwrap();
    let p = |n: &str| dir.path().join(n);
    let (l, r) = (aloe("aloeL.jpg"), aloe("aloeR.jpg"));
    let pair = [
        "--left",
        s(&l),
        "--right",
        s(&r),
        "--downscale",
        "4",
        "--upscale",
        "1",
        "--quiet",
    ];
    let checked = dmio(
        &[
            &["infer"],
            &pair[..],
            &["--max-memory", "64", "--out", s(&p("a.pfm"))],
        ]
        .concat(),
    );
    let plain = dmio(&[&["infer"], &pair[..], &["--out", s(&p("b.pfm"))]].concat());
    assert!(
        checked.status.success() && plain.status.success(),
        "{checked:?} {plain:?}"
    );
    assert_eq!(
        std::fs::read(p("a.pfm")).unwrap(),
        std::fs::read(p("b.pfm")).unwrap()
    );
    let err = stderr(&checked);
    assert!(
        !stderr(&plain).contains("memory:"),
        "a small pair is not checked unasked"
    );
    let need = number_after(&err, "320×277 pair needs about", "GiB") * 1024.0;
    let peak = number_after(&err, "peak memory", "MiB");
    // Measured: 0.19 GiB against a 212 MiB peak (−8 %; 0.22 GiB, +6 %, before the binary kept
    // freed memory and handed it back before reading what it holds). The band allows the
    // allocator's slack (16–24 % of the heap measured, 25 % counted) to differ on another
    // machine.
    assert!(
        (0.9..=1.35).contains(&(need / peak)),
        "estimate {need:.0} MiB against a peak of {peak:.0} MiB"
    );
}

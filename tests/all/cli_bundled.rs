//! The model dmio ships (issue 8, item 2) and `--downscale`: `dmio infer` with no `--weights`
//! runs the repository's `weights/dmio-tiny.safetensors` (embedded at build time), and
//! `--downscale K` runs the network on the K×K box-filtered pair, with the ground truth taken at
//! each block's centre.

use dmio::dmio::config::UpdateRule;
use dmio::dmio::model::Dmio;
use std::path::{Path, PathBuf};
use std::process::{Command, Output};

fn bundled_path() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("weights/dmio-tiny.safetensors")
}

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

fn dmio(args: &[&str]) -> String {
    let out: Output = Command::new(env!("CARGO_BIN_EXE_dmio"))
        .args(args)
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{args:?}: {stderr}");
    String::from_utf8_lossy(&out.stdout).into_owned()
}

/// A pseudo-random 8-bit RGB image of `w × h` blocks, each `k × k` pixels of one colour (so that
/// the `k × k` box filter gives the block colours exactly), and the same image with one pixel
/// per block.
fn blocky(w: u32, h: u32, k: u32, seed: u32) -> (image::RgbImage, image::RgbImage) {
    let colour = |x: u32, y: u32| {
        let v = (x.wrapping_mul(73856093) ^ y.wrapping_mul(19349663) ^ seed.wrapping_mul(83492791))
            .wrapping_mul(2654435761);
        image::Rgb([(v >> 8) as u8, (v >> 16) as u8, (v >> 24) as u8])
    };
    let full = image::RgbImage::from_fn(w * k, h * k, |x, y| colour(x / k, y / k));
    (full, image::RgbImage::from_fn(w, h, colour))
}

/// The first 8-bit pair shifted by a few blocks, written as full and reduced PNGs.
fn write_pairs(dir: &Path, k: u32) {
    for (name, seed) in [("l", 1), ("r", 2)] {
        let (full, small) = blocky(48, 40, k, seed);
        full.save(dir.join(format!("{name}_full.png"))).unwrap();
        small.save(dir.join(format!("{name}_small.png"))).unwrap();
    }
}

/// A PFM of `f(y, x)` (`y = 0` the top row; PFM stores the rows bottom to top).
fn pfm(path: &Path, w: usize, h: usize, f: impl Fn(usize, usize) -> f32) {
    let mut b = format!("Pf\n{w} {h}\n-1\n").into_bytes();
    b.extend((0..w * h).flat_map(|i| f(h - 1 - i / w, i % w).to_le_bytes()));
    std::fs::write(path, b).unwrap();
}

#[test]
fn infer_without_weights_runs_the_bundled_file() {
    let bytes = std::fs::metadata(bundled_path()).unwrap().len();
    assert!(bytes <= 20_000_000, "the bundled weights are {bytes} bytes");
    let net = Dmio::<f32>::load(bundled_path(), None).unwrap();
    assert_eq!(net.config.update, UpdateRule::Bridge, "a DMIO model");

    let dir = tempfile::tempdir().unwrap();
    write_pairs(dir.path(), 1);
    let (l, r) = (dir.path().join("l_full.png"), dir.path().join("r_full.png"));
    let (a, b) = (dir.path().join("a.pfm"), dir.path().join("b.pfm"));
    let common = ["infer", "--left", s(&l), "--right", s(&r), "--quiet"];
    dmio(&[&common[..], &["--out", s(&a)]].concat());
    dmio(
        &[
            &common[..],
            &["--out", s(&b), "--weights", s(&bundled_path())],
        ]
        .concat(),
    );
    assert_eq!(std::fs::read(&a).unwrap(), std::fs::read(&b).unwrap());
}

#[test]
fn downscale_runs_the_network_on_the_box_filtered_pair() {
    let dir = tempfile::tempdir().unwrap();
    let p = |n: &str| dir.path().join(n);
    write_pairs(dir.path(), 2);
    let (a, b) = (p("a.pfm"), p("b.pfm"));
    let (lf, rf, ls, rs) = (
        p("l_full.png"),
        p("r_full.png"),
        p("l_small.png"),
        p("r_small.png"),
    );
    dmio(&[
        "infer",
        "--left",
        s(&lf),
        "--right",
        s(&rf),
        "--downscale",
        "2",
        "--upscale",
        "1",
        "--out",
        s(&a),
        "--quiet",
    ]);
    dmio(&[
        "infer",
        "--left",
        s(&ls),
        "--right",
        s(&rs),
        "--downscale",
        "1",
        "--upscale",
        "1",
        "--out",
        s(&b),
        "--quiet",
    ]);
    assert_eq!(std::fs::read(&a).unwrap(), std::fs::read(&b).unwrap());
}

/// The full-size ground truth holds `2·d` at each 2×2 block's centre pixel `(2y + 1, 2x + 1)`
/// and 999 (valid, far off) elsewhere; at `--downscale 2` the metrics must be those of the
/// reduced pair against `d`.
#[test]
fn eval_downscale_takes_the_centre_of_each_ground_truth_block() {
    let dir = tempfile::tempdir().unwrap();
    let p = |n: &str| dir.path().join(n);
    write_pairs(dir.path(), 2);
    let d = |y: usize, x: usize| 3.0 + ((x * 7 + y * 3) % 11) as f32;
    pfm(&p("gt_full.pfm"), 96, 80, |y, x| match (y % 2, x % 2) {
        (1, 1) => 2.0 * d(y / 2, x / 2),
        _ => 999.0,
    });
    pfm(&p("gt_small.pfm"), 48, 40, d);
    let metrics = |left: &str, right: &str, gt: &str, k: &str| {
        let out = dmio(&[
            "eval",
            "--left",
            s(&p(left)),
            "--right",
            s(&p(right)),
            "--gt",
            s(&p(gt)),
            "--downscale",
            k,
            "--iters",
            "2",
            "--quiet",
        ]);
        let json: serde_json::Value = serde_json::from_str(out.lines().last().unwrap()).unwrap();
        ["epe", "bad1", "bad2", "bad3", "valid_pixels"].map(|f| json[f].clone())
    };
    let reduced = metrics("l_full.png", "r_full.png", "gt_full.pfm", "2");
    assert_eq!(
        reduced,
        metrics("l_small.png", "r_small.png", "gt_small.pfm", "1")
    );
    assert_eq!(
        reduced[4],
        48 * 40,
        "every reduced pixel has a centre value"
    );
}

/// `dmio infer` on a window `(x, y, w, h)` of full-size Aloe, by default, with the options of the
/// default spelled out, and with the K and U it reports given as fixed factors: all three must
/// write the same bytes (the fixed factors compute afresh the answer that the default may take
/// from its coarse run; a deepened volume, `--max-disp D/U`). Returns K and U, and the default's
/// stdout.
fn default_against_fixed((x, y, w, h): (u32, u32, u32, u32)) -> (usize, usize, String) {
    let dir = tempfile::tempdir().unwrap();
    let p = |n: &str| dir.path().join(n);
    let aloe = Path::new(env!("CARGO_MANIFEST_DIR")).join("assets/aloe");
    for (jpg, png) in [("aloeL.jpg", "l.png"), ("aloeR.jpg", "r.png")] {
        let full = image::open(aloe.join(jpg)).unwrap().to_rgb8();
        image::imageops::crop_imm(&full, x, y, w, h)
            .to_image()
            .save(p(png))
            .unwrap();
    }
    let (l, r) = (p("l.png"), p("r.png"));
    let run = |extra: &[&str], out: &str| {
        let out = p(out);
        let pair = ["infer", "--left", s(&l), "--right", s(&r)];
        let stdout = dmio(&[&pair[..], extra, &["--quiet", "--out", s(&out)]].concat());
        (stdout, std::fs::read(out).unwrap())
    };
    let (stdout, default) = run(&[], "default.pfm");
    let factor = |prefix: &str| -> String {
        let line = stdout.lines().find(|l| l.starts_with(prefix));
        line.unwrap_or_else(|| panic!("no {prefix:?} in {stdout}"))[prefix.len()..].to_string()
    };
    let k = factor("--downscale auto: ran at K = ");
    // `U`, or `U, the volume D px deep`: then the fixed run needs `--max-disp D/U`.
    let enlargement = factor("--upscale auto: ran at U = ");
    let (u, depth) = match enlargement.split_once(", the volume ") {
        Some((u, rest)) => (u.to_string(), rest.trim_end_matches(" px deep").to_string()),
        None => (enlargement.clone(), String::new()),
    };
    assert!(stdout.contains(&format!("disparity {w}x{h}")), "{stdout}");
    let named = ["--downscale", "auto", "--keep-size", "--upscale", "auto"];
    assert_eq!(run(&named, "named.pfm").1, default);
    let mut fixed = vec!["--upscale".to_string(), u.clone()];
    if !depth.is_empty() {
        let (d, n): (usize, usize) = (depth.parse().unwrap(), u.parse().unwrap());
        assert_eq!(d % n, 0, "{stdout}");
        fixed.extend(["--max-disp".to_string(), (d / n).to_string()]);
    }
    let fixed: Vec<&str> = fixed.iter().map(String::as_str).collect();
    let kept = [&["--downscale", &k, "--keep-size"][..], &fixed].concat();
    assert_eq!(run(&kept, "fixed.pfm").1, default);
    // Without --keep-size, an explicit --downscale keeps the reduced size.
    let (reduced, _) = run(&[&["--downscale", &k][..], &fixed].concat(), "reduced.pfm");
    let (k, u): (usize, usize) = (k.parse().unwrap(), u.parse().unwrap());
    let size = format!("disparity {}x{}", w as usize / k, h as usize / k);
    assert!(reduced.contains(&size), "{reduced}");
    (k, u, stdout)
}

/// `dmio infer`'s default is `--downscale auto --keep-size --upscale auto`. A 640×320 window of
/// full-size Aloe (its plant, disparities up to about 200 px, beyond the bundled model's 96) is
/// reduced by the rule, run, and its map comes back at 640×320 in the window's pixels. A
/// 224×224 window of its background (disparities of about 45–60 px) fits as it is: the coarse
/// run is then at the pair's own size, and its answer is the one the enlargement is chosen from.
#[test]
fn infer_s_default_reduces_a_pair_beyond_the_volume_and_keeps_its_size() {
    let (k, _, _) = default_against_fixed((320, 384, 640, 320));
    assert_ne!(k, 1, "a pair beyond the volume was not reduced");
    let (k, _, stdout) = default_against_fixed((0, 0, 224, 224));
    assert_eq!(k, 1, "a pair that fits was reduced: {stdout}");
}

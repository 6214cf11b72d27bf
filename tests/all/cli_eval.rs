//! `dmio eval` on one pair: the Aloe demo (a crop of the half-size pair, made here from the
//! full-size files in `assets/aloe/`, with a `tiny` model from a fixed seed; the test checks
//! plumbing, shapes and the printed metrics against metrics recomputed here) and a
//! hand-computed metrics case.

use dmio::dmio::config::Config;
use dmio::dmio::model::Dmio;
use dmio::eval::{Counts, Metrics};
use dmio::io::{read_disparity, GtFormat};
use std::path::{Path, PathBuf};
use std::process::Command;

fn aloe(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("assets/aloe")
        .join(name)
}

/// The `w × h` window at `(x0, y0)` of the half-size version of an 8-bit RGB image: each pixel
/// the 2×2 box mean `(a + b + c + d + 2) / 4` of the full-size block.
fn half_crop_rgb(full: &image::RgbImage, x0: u32, y0: u32, w: u32, h: u32) -> image::RgbImage {
    image::RgbImage::from_fn(w, h, |x, y| {
        let at = |dx: u32, dy: u32| full.get_pixel(2 * (x0 + x) + dx, 2 * (y0 + y) + dy).0;
        let mut out = [0u8; 3];
        for (c, v) in out.iter_mut().enumerate() {
            let sum: u32 = [at(0, 0), at(1, 0), at(0, 1), at(1, 1)]
                .iter()
                .map(|p| p[c] as u32)
                .sum();
            *v = ((sum + 2) / 4) as u8;
        }
        image::Rgb(out)
    })
}

/// The same window of the half-size ground truth, from the full-size 8-bit GT (value =
/// disparity, 0 = unknown): the 2×2 block's mean, halved, as a KITTI sample
/// `256 · Σ/4 / 2 = 32 · Σ` (exact); 0 (unknown) if any of the four is unknown.
fn half_crop_gt(
    full: &image::GrayImage,
    x0: u32,
    y0: u32,
    w: u32,
    h: u32,
) -> image::ImageBuffer<image::Luma<u16>, Vec<u16>> {
    image::ImageBuffer::from_fn(w, h, |x, y| {
        let at =
            |dx: u32, dy: u32| full.get_pixel(2 * (x0 + x) + dx, 2 * (y0 + y) + dy).0[0] as u16;
        let v = [at(0, 0), at(1, 0), at(0, 1), at(1, 1)];
        image::Luma([if v.iter().all(|&d| d > 0) {
            32 * v.iter().sum::<u16>()
        } else {
            0
        }])
    })
}

/// Writes the half-size Aloe window `(x0, y0, w, h)` as `l.png`, `r.png` and `gt.png` (KITTI
/// 16-bit) into `dir`.
fn write_half_crop(dir: &Path, x0: u32, y0: u32, w: u32, h: u32) {
    for (src, dst) in [("aloeL.jpg", "l.png"), ("aloeR.jpg", "r.png")] {
        let full = image::open(aloe(src)).unwrap().to_rgb8();
        assert_eq!(full.dimensions(), (1282, 1110), "{src}");
        half_crop_rgb(&full, x0, y0, w, h)
            .save(dir.join(dst))
            .unwrap();
    }
    let gt = image::open(aloe("aloeGT.png")).unwrap().to_luma8();
    half_crop_gt(&gt, x0, y0, w, h)
        .save(dir.join("gt.png"))
        .unwrap();
}

// ---- a hand-computed case ----------------------------------------------------------------

/// A 3×4 example; `e = |pred − gt|` over the valid pixels (gt > 0):
///
/// ```text
/// gt    10   20   30   0        pred  10.5  22.5  30    7
///       40   50   60   80             45    50.8  60.2  84
///       100  120  0    150            96.5  120   99    158
/// ```
/// valid: 10 pixels (gt = 0 at (0,3) and (2,2) excluded).
/// e: 0.5, 2.5, 0, 5, 0.8, 0.2, 4, 3.5, 0, 8.
/// Σe = 24.5 → EPE = 2.45. e > 1: 2.5, 5, 4, 3.5, 8 → 5/10 = 50 %. e > 2: the same five
/// → 50 %. e > 3: 5, 4, 3.5, 8 → 40 %. D1 (e > 3 and e > 5 % of gt): 5 > 2 ✓ (gt 40),
/// 4 > 4 ✗ (gt 80: exactly 5 %, not more), 3.5 > 5 ✗ (gt 100), 8 > 7.5 ✓ (gt 150) → 20 %.
fn hand_case() -> (Vec<f32>, Vec<f32>) {
    let gt = [10., 20., 30., 0., 40., 50., 60., 80., 100., 120., 0., 150.];
    let pred = [
        10.5, 22.5, 30., 7., 45., 50.8, 60.2, 84., 96.5, 120., 99., 158.,
    ];
    (pred.to_vec(), gt.to_vec())
}

#[test]
fn metrics_of_the_hand_computed_3x4_case() {
    let (pred, gt) = hand_case();
    let valid: Vec<bool> = gt.iter().map(|&g| g > 0.0).collect();
    let m: Metrics = Counts::of(&pred, &gt, &valid).metrics();
    assert_eq!(m.pixels, 10);
    let close = |a: f64, b: f64| (a - b).abs() < 1e-5;
    assert!(close(m.epe, 2.45), "EPE {}", m.epe);
    assert!(
        close(m.bad[0], 50.0) && close(m.bad[1], 50.0) && close(m.bad[2], 40.0),
        "{m:?}"
    );
    assert!(close(m.d1, 20.0), "D1 {}", m.d1);
}

#[test]
fn eval_prints_the_hand_computed_metrics() {
    // The network's output is not ours to choose; the GT is: eval against "GT = prediction −
    // the hand case's signed errors" on a 32×32 pair (rows 0..3, cols 0..4; NaN = invalid
    // elsewhere) gives the hand case's errors e, hence its EPE and bad-τ. D1 also depends on the
    // GT's magnitude: here every GT value is below 60 (checked), so 5 % of it is below 3 px and
    // D1 equals bad-3 (40 %).
    let dir = tempfile::tempdir().unwrap();
    let ckpt = dir.path().join("tiny.safetensors");
    let net = Dmio::<f32>::new(Config::tiny(), 11);
    net.save(&ckpt).unwrap();
    let (l, r) = (dir.path().join("l.png"), dir.path().join("r.png"));
    write_half_crop(dir.path(), 400, 300, 32, 32);
    let pred_path = dir.path().join("pred.pfm");
    let out = run(&[
        "infer",
        "--left",
        s(&l),
        "--right",
        s(&r),
        "--weights",
        s(&ckpt),
        // eval's defaults (infer's are auto).
        "--downscale",
        "1",
        "--upscale",
        "1",
        "--out",
        s(&pred_path),
        "--quiet",
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let pred = read_pfm_by_hand(&pred_path);
    let (hp, hg) = hand_case();
    // GT = pred − (hand pred − hand gt) where the hand GT is valid, NaN elsewhere.
    let mut gt = vec![f32::NAN; 32 * 32];
    for y in 0..3 {
        for x in 0..4 {
            let k = y * 4 + x;
            if hg[k] > 0.0 {
                let i = y * 32 + x;
                gt[i] = pred[i] - (hp[k] - hg[k]);
                assert!(gt[i].abs() < 60.0, "precondition: GT {} < 60", gt[i]);
            }
        }
    }
    let gt_path = dir.path().join("gt.pfm");
    write_pfm_by_hand(&gt_path, 32, 32, &gt);
    let out = run(&[
        "eval",
        "--left",
        s(&l),
        "--right",
        s(&r),
        "--gt",
        s(&gt_path),
        "--weights",
        s(&ckpt),
        "--quiet",
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let json = last_json(&out.stdout);
    assert_eq!(json["valid_pixels"], 10);
    // Tolerance: the GT is pred − e in f32, so e comes back with f32 rounding (~1e-5).
    for (key, want) in [
        ("epe", 2.45),
        ("bad1", 50.0),
        ("bad2", 50.0),
        ("bad3", 40.0),
        ("d1", 40.0),
    ] {
        let got = json[key].as_f64().unwrap();
        assert!((got - want).abs() < 1e-3, "{key}: {got} vs {want}");
    }
}

// ---- the Aloe demo -----------------------------------------------------------------------

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

fn run(args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_dmio"))
        .args(args)
        .output()
        .unwrap()
}

/// The last stdout line, parsed as JSON.
fn last_json(stdout: &[u8]) -> serde_json::Value {
    let text = String::from_utf8_lossy(stdout);
    let line = text.lines().last().expect("output");
    serde_json::from_str(line).unwrap_or_else(|e| panic!("{e}: {line:?}"))
}

/// A PFM read by the test's own minimal parser (`Pf`, little-endian, bottom-to-top rows).
fn read_pfm_by_hand(path: &Path) -> Vec<f32> {
    let bytes = std::fs::read(path).unwrap();
    let mut lines = 0;
    let start = bytes
        .iter()
        .position(|&b| {
            lines += (b == b'\n') as usize;
            lines == 3
        })
        .unwrap()
        + 1;
    let header = String::from_utf8_lossy(&bytes[..start]).to_string();
    let tok: Vec<&str> = header.split_whitespace().collect();
    assert_eq!(tok[0], "Pf");
    assert!(tok[3].parse::<f64>().unwrap() < 0.0, "little-endian");
    let (w, h): (usize, usize) = (tok[1].parse().unwrap(), tok[2].parse().unwrap());
    let vals: Vec<f32> = bytes[start..]
        .chunks(4)
        .map(|c| f32::from_le_bytes(c.try_into().unwrap()))
        .collect();
    assert_eq!(vals.len(), w * h);
    (0..h)
        .rev()
        .flat_map(|y| vals[y * w..(y + 1) * w].to_vec())
        .collect()
}

fn write_pfm_by_hand(path: &Path, w: usize, h: usize, v: &[f32]) {
    let mut bytes = format!("Pf\n{w} {h}\n-1.0\n").into_bytes();
    for y in (0..h).rev() {
        for x in 0..w {
            bytes.extend(v[y * w + x].to_le_bytes());
        }
    }
    std::fs::write(path, bytes).unwrap();
}

#[test]
fn aloe_demo_on_a_half_size_crop() {
    // A 96×64 crop at (300, 240) of the half-size pair (GT halved: see `half_crop_gt`), tiny model,
    // seed 5, N = 4.
    let dir = tempfile::tempdir().unwrap();
    let p = |n: &str| dir.path().join(n);
    let (x0, y0, w, h) = (300u32, 240u32, 96u32, 64u32);
    write_half_crop(dir.path(), x0, y0, w, h);
    let ckpt = p("tiny.safetensors");
    Dmio::<f32>::new(Config::tiny(), 5).save(&ckpt).unwrap();
    let out = run(&[
        "eval",
        "--left",
        s(&p("l.png")),
        "--right",
        s(&p("r.png")),
        "--gt",
        s(&p("gt.png")),
        "--weights",
        s(&ckpt),
        "--iters",
        "4",
        "--out",
        s(&p("d.pfm")),
        "--png16",
        s(&p("d16.png")),
        "--color",
        s(&p("dc.png")),
    ]);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{stderr}");
    assert!(
        stderr.contains("peak memory") && stderr.contains(" MiB"),
        "{stderr}"
    );
    let stdout = String::from_utf8_lossy(&out.stdout).to_string();
    assert!(
        stdout.contains("EPE (px)") && stdout.contains("D1 %"),
        "{stdout}"
    );
    let json = last_json(&out.stdout);
    assert_eq!(json["gt_format"], "kitti16");
    assert_eq!(json["iters"], 4);

    // Shapes of every output.
    let pred = read_pfm_by_hand(&p("d.pfm"));
    assert_eq!(pred.len(), (w * h) as usize);
    let png16 = image::open(p("d16.png")).unwrap();
    assert_eq!((png16.width(), png16.height()), (w, h));
    let kitti = png16.as_luma16().expect("16-bit gray").as_raw().clone();
    for (d, k) in pred.iter().zip(&kitti) {
        let want = if *d > 0.0 {
            (d * 256.0).round().clamp(1.0, 65535.0) as u16
        } else {
            0
        };
        assert_eq!(*k, want, "KITTI sample of {d}");
    }
    let color = image::open(p("dc.png")).unwrap();
    assert_eq!(
        (color.width(), color.height(), color.color()),
        (w, h, image::ColorType::Rgb8)
    );

    // The metrics again, computed here from the written PFM and the crop of the GT.
    let gt_img = image::open(p("gt.png")).unwrap();
    let gt: Vec<f64> = gt_img
        .as_luma16()
        .unwrap()
        .as_raw()
        .iter()
        .map(|&v| v as f64 / 256.0)
        .collect();
    let (mut n, mut sum, mut over, mut d1) = (0usize, 0f64, [0usize; 3], 0usize);
    for (pd, g) in pred.iter().zip(&gt) {
        if *g > 0.0 {
            let e = (*pd as f64 - g).abs();
            n += 1;
            sum += e;
            for (k, t) in [1.0, 2.0, 3.0].iter().enumerate() {
                over[k] += (e > *t) as usize;
            }
            d1 += (e > 3.0 && e > 0.05 * g) as usize;
        }
    }
    assert!(n > 0);
    assert_eq!(json["valid_pixels"].as_u64().unwrap() as usize, n);
    let pct = |k: usize| 100.0 * k as f64 / n as f64;
    for (key, want) in [
        ("epe", sum / n as f64),
        ("bad1", pct(over[0])),
        ("bad2", pct(over[1])),
        ("bad3", pct(over[2])),
        ("d1", pct(d1)),
    ] {
        let got = json[key].as_f64().unwrap();
        assert!(
            (got - want).abs() <= 1e-9 * want.abs().max(1.0),
            "{key}: printed {got}, recomputed {want}"
        );
    }
    // The library's reader agrees with the test's on the GT crop.
    let lib = read_disparity(&p("gt.png"), GtFormat::Kitti16).unwrap();
    assert_eq!(lib.disp.shape(), &[1, 1, h as usize, w as usize]);
}

/// `dmio eval --upscale auto` reports the rule (`"upscale": "auto"`) and the factor it ran at
/// (`"upscale_used"`), the one `dmio infer --upscale auto` prints for the same pair (the bundled
/// model on Aloe at 1/16 of its size, where an enlargement fits), and writes the same disparity.
#[test]
fn eval_reports_the_enlargement_upscale_auto_picked() {
    let dir = tempfile::tempdir().unwrap();
    let p = |n: &str| dir.path().join(n);
    let (l, r, gt) = (aloe("aloeL.jpg"), aloe("aloeR.jpg"), aloe("aloeGT.png"));
    let pair = ["--left", s(&l), "--right", s(&r), "--downscale", "16"];
    let auto = ["--upscale", "auto", "--quiet"];
    let infer = run(&[&["infer"], &pair[..], &auto, &["--out", s(&p("i.pfm"))]].concat());
    assert!(infer.status.success(), "{infer:?}");
    let stdout = String::from_utf8_lossy(&infer.stdout);
    let prefix = "--upscale auto: ran at U = ";
    let line = stdout.lines().find(|l| l.starts_with(prefix));
    let u: u64 = line.expect(&stdout)[prefix.len()..].parse().unwrap();
    let eval = run(&[
        &["eval"],
        &pair[..],
        &auto,
        &["--gt", s(&gt), "--out", s(&p("e.pfm"))],
    ]
    .concat());
    assert!(eval.status.success(), "{eval:?}");
    let json = last_json(&eval.stdout);
    assert_eq!(json["upscale"], "auto");
    assert_eq!(json["upscale_used"], u);
    assert_eq!(
        (&json["downscale"], &json["downscale_used"]),
        (&16.into(), &16.into())
    );
    assert_eq!(read_pfm_by_hand(&p("e.pfm")), read_pfm_by_hand(&p("i.pfm")));
}

/// `--downscale auto` on full-size Aloe (1282×1110, disparities up to 211 px, more than the
/// bundled model's 96-deep volume holds): the reduction the documented rule picks from a run at
/// the coarse size, printed by `dmio infer` and reported by `dmio eval`, whose disparity is that
/// of `--downscale K` bit for bit.
#[test]
fn downscale_auto_reduces_a_pair_too_large_for_the_volume() {
    let dir = tempfile::tempdir().unwrap();
    let p = |n: &str| dir.path().join(n);
    let (l, r, gt) = (aloe("aloeL.jpg"), aloe("aloeR.jpg"), aloe("aloeGT.png"));
    let pair = ["--left", s(&l), "--right", s(&r), "--quiet"];
    let infer = |extra: &[&str], out: &str| {
        let o = run(&[&["infer"], &pair[..], extra, &["--out", s(&p(out))]].concat());
        assert!(o.status.success(), "{o:?}");
        (
            String::from_utf8_lossy(&o.stdout).into_owned(),
            read_pfm_by_hand(&p(out)),
        )
    };
    // The documented rule, written out again: the coarse run at the smallest K whose reduced
    // pair has at most 2¹⁶ pixels; the 95th percentile (rank ⌊0.95·(n−1)⌋) of its answer in
    // full-size pixels; the smallest K with that at most 0.9 · 96 · K (the cap of 2²¹ pixels
    // lets the full size through).
    let (h, w) = (1110, 1282);
    let k0 = (1..=16).find(|k| (h / k) * (w / k) <= 1 << 16).unwrap();
    let (_, mut coarse) = infer(&["--downscale", &k0.to_string()], "coarse.pfm");
    coarse.sort_by(f32::total_cmp);
    let q = coarse[(0.95 * (coarse.len() - 1) as f64) as usize] as f64 * k0 as f64;
    let k = (1..=16).find(|&k| q <= 0.9 * 96.0 * k as f64).unwrap();
    assert!(
        k > 1,
        "full-size Aloe fits the volume? 95th percentile {q} px"
    );

    let (stdout, auto) = infer(&["--downscale", "auto"], "auto.pfm");
    assert!(
        stdout.contains(&format!("--downscale auto: ran at K = {k}")),
        "{stdout}"
    );
    let (_, fixed) = infer(&["--downscale", &k.to_string()], "fixed.pfm");
    assert_eq!(auto, fixed);
    let eval = run(&[
        &["eval"],
        &pair[..],
        &["--downscale", "auto", "--gt", s(&gt)],
    ]
    .concat());
    assert!(eval.status.success(), "{eval:?}");
    let json = last_json(&eval.stdout);
    assert_eq!(json["downscale"], "auto");
    assert_eq!(json["downscale_used"], k);
}

/// `--keep-size` on a 161 × 139 window of full-size Aloe (odd sides: its last row and column
/// belong to no whole 2 × 2 block). `dmio infer --downscale 2 --keep-size` writes the window's
/// own size, each pixel `(y, x)` twice the bilinear sample of the `--downscale 2` answer at
/// `((y + ½)/2 − ½, (x + ½)/2 − ½)`, clamped to its extent (written out again here); `dmio eval`
/// with the same options writes the same map and measures it against the full-size ground truth
/// (its metrics recomputed here from that map).
#[test]
fn keep_size_brings_the_reduced_answer_back_onto_the_pair_s_pixels() {
    let dir = tempfile::tempdir().unwrap();
    let p = |n: &str| dir.path().join(n);
    let (x0, y0, w, h) = (600u32, 400u32, 161u32, 139u32);
    for (src, dst) in [("aloeL.jpg", "l.png"), ("aloeR.jpg", "r.png")] {
        let full = image::open(aloe(src)).unwrap().to_rgb8();
        image::imageops::crop_imm(&full, x0, y0, w, h)
            .to_image()
            .save(p(dst))
            .unwrap();
    }
    let gt = image::open(aloe("aloeGT.png")).unwrap().to_luma8();
    let gt = image::imageops::crop_imm(&gt, x0, y0, w, h).to_image();
    gt.save(p("gt.png")).unwrap();
    let (l, r) = (p("l.png"), p("r.png"));
    let pair = ["--left", s(&l), "--right", s(&r)];
    let reduced = ["--downscale", "2", "--quiet"];
    let infer = |extra: &[&str], out: &str| {
        let o = run(&[
            &["infer"],
            &pair[..],
            &reduced[..],
            extra,
            &["--out", s(&p(out))],
        ]
        .concat());
        assert!(o.status.success(), "{o:?}");
        dmio::io::read_pfm(&p(out)).unwrap()
    };
    let small = infer(&[], "small.pfm");
    let kept = infer(&["--keep-size"], "kept.pfm");
    let (hs, ws) = (h as usize / 2, w as usize / 2);
    assert_eq!(small.shape(), &[1, 1, hs, ws]);
    assert_eq!(kept.shape(), &[1, 1, h as usize, w as usize]);
    let tap = |d: usize, n: usize| {
        let pos = ((d as f64 + 0.5) / 2.0 - 0.5).clamp(0.0, (n - 1) as f64);
        let i = (pos.floor() as usize).min(n - 2);
        (i, pos - i as f64)
    };
    let at = |y: usize, x: usize| small.data()[y * ws + x] as f64;
    for y in 0..h as usize {
        let (y0, fy) = tap(y, hs);
        for x in 0..w as usize {
            let (x0, fx) = tap(x, ws);
            let top = at(y0, x0) * (1.0 - fx) + at(y0, x0 + 1) * fx;
            let bottom = at(y0 + 1, x0) * (1.0 - fx) + at(y0 + 1, x0 + 1) * fx;
            let expected = 2.0 * (top * (1.0 - fy) + bottom * fy);
            let got = kept.data()[y * w as usize + x] as f64;
            // f32 interpolation against f64 here: a few ulps of disparities below 100 px.
            assert!(
                (got - expected).abs() < 1e-4,
                "({y}, {x}): {got} vs {expected}"
            );
        }
    }

    let o = run(&[
        &["eval"],
        &pair[..],
        &reduced[..],
        &[
            "--keep-size",
            "--gt",
            s(&p("gt.png")),
            "--out",
            s(&p("eval.pfm")),
        ],
    ]
    .concat());
    assert!(o.status.success(), "{o:?}");
    assert_eq!(
        std::fs::read(p("eval.pfm")).unwrap(),
        std::fs::read(p("kept.pfm")).unwrap()
    );
    let json = last_json(&o.stdout);
    assert_eq!(json["keep_size"], true);
    let (valid, bad2) = gt
        .pixels()
        .zip(kept.data())
        .filter(|(g, _)| g.0[0] > 0)
        .fold((0u64, 0u64), |(n, bad), (g, &d)| {
            (n + 1, bad + ((d - g.0[0] as f32).abs() > 2.0) as u64)
        });
    assert_eq!(json["valid_pixels"], valid);
    let reported = json["bad2"].as_f64().unwrap();
    assert!(
        (reported - 100.0 * bad2 as f64 / valid as f64).abs() < 1e-9,
        "{json}"
    );
}

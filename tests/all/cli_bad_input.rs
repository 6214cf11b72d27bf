//! Bad input to `dmio infer` / `dmio eval` (issue 6, item 5): each case gives exit code 2, one
//! line `error: <file or option>: <problem>` on stderr, no panic, and leaves no file behind
//! (the folder holds exactly what the test put there).

use dmio::dmio::config::Config;
use dmio::dmio::model::Dmio;
use dmio::layers::Module;
use dmio::tensor::io::write_safetensors;
use dmio::tensor::Tensor;
use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};
use std::process::Command;
use tempfile::TempDir;

/// A folder with a valid 64×64 pair `l.png`, `r.png`, a matching PFM ground truth `gt.pfm`
/// and a tiny-model checkpoint `w.safetensors`.
struct Case {
    dir: TempDir,
}

impl Case {
    fn new() -> Self {
        let case = Self {
            dir: tempfile::tempdir().unwrap(),
        };
        case.png("l.png", 64, 64);
        case.png("r.png", 64, 64);
        case.pfm("gt.pfm", 64, 64, |i| 10.0 + (i % 7) as f32);
        Dmio::<f32>::new(Config::tiny(), 1)
            .save(case.path("w.safetensors"))
            .unwrap();
        case
    }

    fn path(&self, name: &str) -> PathBuf {
        self.dir.path().join(name)
    }

    fn png(&self, name: &str, w: u32, h: u32) {
        image::RgbImage::from_fn(w, h, |x, y| {
            image::Rgb([(x * 3) as u8, (y * 5) as u8, ((x ^ y) * 7) as u8])
        })
        .save(self.path(name))
        .unwrap();
    }

    fn pfm(&self, name: &str, w: usize, h: usize, f: impl Fn(usize) -> f32) {
        let mut b = format!("Pf\n{w} {h}\n-1\n").into_bytes();
        b.extend((0..w * h).flat_map(|i| f(i).to_le_bytes()));
        std::fs::write(self.path(name), b).unwrap();
    }

    fn files(&self) -> BTreeSet<String> {
        std::fs::read_dir(self.dir.path())
            .unwrap()
            .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
            .collect()
    }

    /// Runs `dmio` with `args` (`@name` is a file of this folder); returns stdout and stderr.
    fn run(&self, args: &[&str]) -> (Option<i32>, String, String) {
        let args: Vec<String> = args
            .iter()
            .map(|a| match a.strip_prefix('@') {
                Some(n) => self.path(n).to_string_lossy().into_owned(),
                None => a.to_string(),
            })
            .collect();
        let out = Command::new(env!("CARGO_BIN_EXE_dmio"))
            .args(&args)
            .output()
            .unwrap();
        let text = |b: &[u8]| String::from_utf8_lossy(b).into_owned();
        (out.status.code(), text(&out.stdout), text(&out.stderr))
    }

    /// Runs and checks a bad-input failure: exit 2, one stderr line with every `needle`, no
    /// panic, no new file. Returns the message.
    fn fails(&self, args: &[&str], needles: &[&str]) -> String {
        let before = self.files();
        let (code, _, stderr) = self.run(args);
        assert!(!stderr.contains("panicked"), "panic: {stderr}");
        assert_eq!(code, Some(2), "exit code; stderr: {stderr}");
        let lines: Vec<&str> = stderr.lines().collect();
        assert_eq!(lines.len(), 1, "one line: {stderr:?}");
        let line = lines[0];
        assert!(line.starts_with("error: "), "{line}");
        for n in needles {
            assert!(line.contains(n), "{n:?} not in {line:?}");
        }
        assert_eq!(self.files(), before, "files left behind");
        line.to_string()
    }
}

/// `infer` on `left`/`right` writing all three outputs, with the case's checkpoint unless
/// `extra` names `--weights`.
fn infer<'a>(left: &'a str, right: &'a str, extra: &[&'a str]) -> Vec<&'a str> {
    let mut a = vec![
        "infer", "--left", left, "--right", right, "--out", "@d.pfm", "--png16", "@d.png",
    ];
    a.extend(["--color", "@c.png", "--quiet"]);
    if !extra.contains(&"--weights") {
        a.extend(["--weights", "@w.safetensors"]);
    }
    a.extend(extra);
    a
}

/// `eval` of the case's pair against `gt`, writing the PFM.
fn eval<'a>(gt: &'a str, extra: &[&'a str]) -> Vec<&'a str> {
    let mut a = vec![
        "eval",
        "--left",
        "@l.png",
        "--right",
        "@r.png",
        "--gt",
        gt,
        "--weights",
        "@w.safetensors",
        "--out",
        "@d.pfm",
        "--quiet",
    ];
    a.extend(extra);
    a
}

#[test]
fn left_and_right_of_different_sizes() {
    let c = Case::new();
    c.png("r96.png", 96, 64);
    c.fails(
        &infer("@l.png", "@r96.png", &[]),
        &[
            "r96.png: the right image is 96x64 but the left image",
            "l.png is 64x64",
        ],
    );
}

#[test]
fn unreadable_images() {
    let c = Case::new();
    c.fails(
        &infer("@none.png", "@r.png", &[]),
        &["none.png: cannot read: No such file or directory"],
    );
    std::fs::write(c.path("text.png"), "not an image").unwrap();
    c.fails(
        &infer("@l.png", "@text.png", &[]),
        &["text.png: not a PNG or JPEG image"],
    );
}

#[test]
fn truncated_images() {
    let c = Case::new();
    let png = std::fs::read(c.path("l.png")).unwrap();
    std::fs::write(c.path("cut.png"), &png[..png.len() / 2]).unwrap();
    c.fails(
        &infer("@cut.png", "@r.png", &[]),
        &["cut.png: cannot decode image:"],
    );
    let jpeg =
        std::fs::read(Path::new(env!("CARGO_MANIFEST_DIR")).join("assets/aloe/aloeR.jpg")).unwrap();
    std::fs::write(c.path("cut.jpg"), &jpeg[..jpeg.len() / 2]).unwrap();
    c.fails(
        &infer("@l.png", "@cut.jpg", &[]),
        &["cut.jpg: truncated JPEG: the file ends before its end-of-image marker"],
    );
}

#[test]
fn image_smaller_than_32_px() {
    let c = Case::new();
    c.png("small_l.png", 64, 31);
    c.png("small_r.png", 64, 31);
    c.fails(
        &infer("@small_l.png", "@small_r.png", &[]),
        &["small_l.png: the image is 64x31; both sides must be at least 32 px"],
    );
}

#[test]
fn ground_truth_or_mask_of_another_size() {
    let c = Case::new();
    c.pfm("gt60.pfm", 64, 60, |_| 1.0);
    c.fails(
        &eval("@gt60.pfm", &[]),
        &["gt60.pfm: the ground truth is 64x60 but the images are 64x64"],
    );
    image::GrayImage::new(32, 64)
        .save(c.path("mask.png"))
        .unwrap();
    c.fails(
        &eval("@gt.pfm", &["--mask", "@mask.png"]),
        &["mask.png: the mask is 32x64 but the images are 64x64"],
    );
}

#[test]
fn malformed_pfm() {
    let c = Case::new();
    std::fs::write(c.path("header.pfm"), b"PF5\n64 64\n-1\n").unwrap();
    c.fails(
        &eval("@header.pfm", &[]),
        &["header.pfm: bad PFM header: the file does not start with \"Pf\" or \"PF\""],
    );
    let good = std::fs::read(c.path("gt.pfm")).unwrap();
    std::fs::write(c.path("short.pfm"), &good[..good.len() - 10]).unwrap();
    c.fails(
        &eval("@short.pfm", &[]),
        &["short.pfm: wrong byte count: a 64x64x1 PFM needs 16384 data bytes, the file has 16374"],
    );
}

#[test]
fn nan_and_inf_in_pfm_ground_truth_are_allowed_and_invalid() {
    let c = Case::new();
    // Every third pixel NaN, every fifth (not third) +inf: 4096 − 1366 − 546 valid.
    c.pfm("holes.pfm", 64, 64, |i| match (i % 3, i % 5) {
        (0, _) => f32::NAN,
        (_, 0) => f32::INFINITY,
        _ => 20.0,
    });
    let (code, stdout, stderr) = c.run(&eval("@holes.pfm", &[]));
    assert_eq!(code, Some(0), "{stderr}");
    let json: serde_json::Value = serde_json::from_str(stdout.lines().last().unwrap()).unwrap();
    let expected = (0..4096).filter(|i| i % 3 != 0 && i % 5 != 0).count();
    assert_eq!(json["valid_pixels"].as_u64().unwrap() as usize, expected);
    assert!(json["epe"].as_f64().unwrap().is_finite());
}

/// The case's checkpoint rewritten with `edit` applied to its state_dict (config kept).
fn edited_checkpoint(c: &Case, name: &str, edit: impl FnOnce(&mut BTreeMap<String, Tensor<f32>>)) {
    let net = Dmio::<f32>::new(Config::tiny(), 1);
    let mut state = net.state_dict();
    edit(&mut state);
    let named: Vec<(&str, &Tensor<f32>)> = state.iter().map(|(k, v)| (k.as_str(), v)).collect();
    let mut meta = BTreeMap::new();
    meta.insert("config".to_string(), Config::tiny().to_json().to_string());
    write_safetensors(c.path(name), &named, &meta).unwrap();
}

#[test]
fn checkpoint_with_a_missing_tensor() {
    let c = Case::new();
    edited_checkpoint(&c, "missing.safetensors", |s| {
        s.remove("classifier.weight");
    });
    c.fails(
        &infer("@l.png", "@r.png", &["--weights", "@missing.safetensors"]),
        &["missing.safetensors: missing tensor \"classifier.weight\" (shape [1, 8, 3, 3, 3])"],
    );
}

#[test]
fn checkpoint_with_an_unexpected_tensor() {
    let c = Case::new();
    edited_checkpoint(&c, "extra.safetensors", |s| {
        s.insert("extra.weight".into(), Tensor::zeros(&[2]));
    });
    c.fails(
        &infer("@l.png", "@r.png", &["--weights", "@extra.safetensors"]),
        &["extra.safetensors: unexpected tensor \"extra.weight\""],
    );
}

#[test]
fn checkpoint_with_a_wrongly_shaped_tensor() {
    let c = Case::new();
    edited_checkpoint(&c, "shape.safetensors", |s| {
        s.insert("classifier.weight".into(), Tensor::zeros(&[1, 8, 3, 3, 2]));
    });
    c.fails(
        &infer("@l.png", "@r.png", &["--weights", "@shape.safetensors"]),
        &["shape.safetensors: tensor \"classifier.weight\" has shape [1, 8, 3, 3, 2], the model needs [1, 8, 3, 3, 3]"],
    );
}

#[test]
fn checkpoint_whose_config_disagrees_with_the_preset() {
    let c = Case::new();
    c.fails(
        &infer("@l.png", "@r.png", &["--preset", "dmio"]),
        &["w.safetensors: the checkpoint's config (preset \"tiny\") disagrees with --preset dmio: widths.context is [32,48,64] in the file, [64,96,128] in the preset"],
    );
    c.fails(
        &infer("@l.png", "@r.png", &["--preset", "big"]),
        &["--preset big: unknown preset \"big\" (igev, dmio, tiny, tiny-igev)"],
    );
}

#[test]
fn unusable_checkpoint_files() {
    let c = Case::new();
    // A bare state_dict needs a preset.
    let net = Dmio::<f32>::new(Config::tiny(), 1);
    let state = net.state_dict();
    let named: Vec<(&str, &Tensor<f32>)> = state.iter().map(|(k, v)| (k.as_str(), v)).collect();
    write_safetensors(c.path("bare.safetensors"), &named, &BTreeMap::new()).unwrap();
    c.fails(
        &infer("@l.png", "@r.png", &["--weights", "@bare.safetensors"]),
        &["bare.safetensors: the checkpoint has no config (a bare state_dict): name its preset with --preset igev|dmio|tiny"],
    );
    std::fs::write(c.path("junk.safetensors"), b"junk").unwrap();
    c.fails(
        &infer("@l.png", "@r.png", &["--weights", "@junk.safetensors"]),
        &["junk.safetensors: not a valid safetensors file"],
    );
    c.fails(
        &infer("@l.png", "@r.png", &["--weights", "@none.safetensors"]),
        &["none.safetensors: cannot read"],
    );
}

#[test]
fn iterations_out_of_range() {
    let c = Case::new();
    c.fails(
        &infer("@l.png", "@r.png", &["--iters", "0"]),
        &["--iters 0: the number of iterations must be between 1 and 32"],
    );
    c.fails(
        &eval("@gt.pfm", &["--iters", "33"]),
        &["--iters 33: the number of iterations must be between 1 and 32"],
    );
    c.fails(
        &infer("@l.png", "@r.png", &["--max-disp", "100"]),
        &["--max-disp 100: must be a positive multiple of 32"],
    );
    c.fails(
        &eval("@gt.pfm", &["--max-disp", "40", "--upscale", "2"]),
        &["--max-disp 40: times --upscale 2 (80) must be a positive multiple of 32"],
    );
}

#[test]
fn output_in_a_folder_that_does_not_exist() {
    let c = Case::new();
    for flag in ["--out", "--png16", "--color"] {
        let mut a = vec![
            "infer",
            "--left",
            "@l.png",
            "--right",
            "@r.png",
            "--weights",
            "@w.safetensors",
        ];
        if flag != "--out" {
            a.extend(["--out", "@d.pfm"]);
        }
        a.extend([flag, "@nowhere/x.out"]);
        c.fails(
            &a,
            &["nowhere/x.out: output folder", "nowhere does not exist"],
        );
    }
    c.fails(
        &eval("@gt.pfm", &["--color", "@nowhere/c.png"]),
        &["nowhere/c.png: output folder"],
    );
    let a = [
        "infer",
        "--left",
        "@l.png",
        "--right",
        "@r.png",
        "--weights",
        "@w.safetensors",
    ];
    c.fails(
        &a,
        &["nothing to write: give --out D.pfm, --png16 D.png and/or --color D_color.png"],
    );
}

#[test]
fn dataset_options_that_do_not_fit() {
    let c = Case::new();
    let base = ["eval", "--weights", "@w.safetensors", "--quiet"];
    let with = |extra: &[&'static str]| -> Vec<&'static str> {
        base.iter().copied().chain(extra.iter().copied()).collect()
    };
    c.fails(
        &with(&["--dataset", "kitti"]),
        &["--dataset: unknown dataset \"kitti\""],
    );
    c.fails(
        &with(&["--dataset", "kitti2015"]),
        &["--dataset needs --root DIR"],
    );
    c.fails(
        &with(&["--dataset", "eth3d", "--root", "@", "--left", "@l.png"]),
        &["--left is for one pair; it cannot be used with --dataset"],
    );
    c.fails(
        &with(&["--dataset", "eth3d", "--root", "@", "--downscale", "auto"]),
        &["--downscale is for one pair; it cannot be used with --dataset"],
    );
    c.fails(
        &with(&["--dataset", "eth3d", "--root", "@", "--keep-size"]),
        &["--keep-size is for one pair; it cannot be used with --dataset"],
    );
    c.fails(
        &with(&[
            "--dataset",
            "middlebury",
            "--root",
            "@",
            "--split",
            "trainingX",
        ]),
        &["--split: middlebury has no split \"trainingX\""],
    );
    c.fails(
        &with(&["--dataset", "eth3d", "--root", "@"]),
        &["two_view_training: no such folder (expected the layout"],
    );
    c.fails(
        &with(&["--left", "@l.png", "--right", "@r.png"]),
        &["--gt is missing"],
    );
    c.fails(&with(&["--root", "@"]), &["--root needs --dataset"]);
    c.fails(
        &eval("@gt.pfm", &["--gt-format", "png"]),
        &["--gt-format: unknown format \"png\" (pfm, png8, kitti16)"],
    );
}

#[test]
fn bad_downscale_factors() {
    let c = Case::new();
    c.fails(
        &infer("@l.png", "@r.png", &["--downscale", "0"]),
        &["--downscale 0: the factor must be between 1 and 16"],
    );
    c.fails(
        &infer("@l.png", "@r.png", &["--downscale", "3"]),
        &["l.png: the image is 64x64, 21x21 at --downscale 3; both sides must be at least 32 px"],
    );
    c.fails(
        &eval("@gt.pfm", &["--downscale", "4"]),
        &["l.png: the image is 64x64, 16x16 at --downscale 4"],
    );
    refused_by_the_parser(
        &c,
        &infer("@l.png", "@r.png", &["--downscale", "half"]),
        "half",
    );
}

/// A factor that is neither a whole number nor `auto` is refused by the argument parser (exit
/// 2), whose message (clap's) has a second line pointing to --help.
fn refused_by_the_parser(c: &Case, args: &[&str], word: &str) {
    let (code, _, stderr) = c.run(args);
    assert_eq!(code, Some(2), "{stderr}");
    assert!(
        stderr.contains(&format!("\"{word}\" is neither a whole factor nor auto")),
        "{stderr}"
    );
}

#[test]
fn bad_upscale_factors() {
    let c = Case::new();
    for u in ["0", "5"] {
        c.fails(
            &infer("@l.png", "@r.png", &["--upscale", u]),
            &[&format!(
                "--upscale {u}: the factor must be between 1 and 4"
            )],
        );
        c.fails(
            &eval("@gt.pfm", &["--upscale", u]),
            &[&format!(
                "--upscale {u}: the factor must be between 1 and 4"
            )],
        );
    }
    refused_by_the_parser(
        &c,
        &infer("@l.png", "@r.png", &["--upscale", "twice"]),
        "twice",
    );
}

#[test]
fn bad_refinement_passes() {
    let c = Case::new();
    for p in ["0", "17"] {
        c.fails(
            &infer("@l.png", "@r.png", &["--refinement-passes", p]),
            &[&format!(
                "--refinement-passes {p}: must be between 1 and 16"
            )],
        );
    }
    // The case's checkpoint is the tiny preset, which has no refinement.
    c.fails(
        &eval("@gt.pfm", &["--refinement-passes", "2"]),
        &[
            "w.safetensors",
            "--refinement-passes 2: ",
            "has no refinement to repeat",
        ],
    );
}

#[test]
fn bad_ensemble_sizes() {
    let c = Case::new();
    for n in ["0", "3", "16"] {
        c.fails(
            &infer("@l.png", "@r.png", &["--ensemble", n]),
            &[&format!("--ensemble {n}: must be 1, 2, 4 or 8")],
        );
        c.fails(
            &eval("@gt.pfm", &["--ensemble", n]),
            &[&format!("--ensemble {n}: must be 1, 2, 4 or 8")],
        );
    }
    let (code, _, stderr) = c.run(&infer("@l.png", "@r.png", &["--ensemble", "four"]));
    assert_eq!(code, Some(2), "{stderr}");
    assert!(
        stderr.contains("invalid value 'four' for '--ensemble <N>'"),
        "{stderr}"
    );
}

#[test]
fn bad_memory_limits() {
    let c = Case::new();
    for bad in ["0", "-1", "nan", "inf"] {
        c.fails(
            &infer("@l.png", "@r.png", &[&format!("--max-memory={bad}")]),
            &["--max-memory ", ": must be a positive number of GiB"],
        );
    }
    // A limit below what the process holds before the network runs (some 60 MiB: the binary,
    // the weights, the images) refuses any pair taller than the probe's 64 rows, and says why.
    c.png("tall_l.png", 64, 96);
    c.png("tall_r.png", 64, 96);
    c.fails(
        &infer("@tall_l.png", "@tall_r.png", &["--max-memory", "0.01"]),
        &[
            "the network on this 64×96 pair would need about",
            "more than the --max-memory limit (0.01 GiB)",
            "this process already holds",
        ],
    );
}

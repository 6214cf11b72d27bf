//! `dmio infer`: the staged pipeline behind the progress bar computes exactly `Dmio::infer`
//! (bit for bit, for the DMIO bridge rule with and without re-projection and hide-free, and for
//! IGEV's residual rule, on sizes that need padding); the binary writes the PFM, KITTI PNG and
//! colour PNG of that prediction, accepts gray and 16-bit inputs and bare state_dicts (with
//! `--preset`, `module.` prefix), and applies `--iters` and `--max-disp`.

use crate::common::{dmio, s};
use dmio::cli::pipeline::{infer_staged, Stage};
use dmio::dmio::config::{Config, TrainingMode, UpdateRule};
use dmio::dmio::model::Dmio;
use dmio::layers::Module;
use dmio::tensor::io::write_safetensors;
use dmio::tensor::random::{rng, uniform};
use dmio::tensor::Tensor;
use std::collections::BTreeMap;
use std::path::Path;
use std::process::Output;

fn bits(t: &Tensor<f32>) -> Vec<u32> {
    t.data().iter().map(|v| v.to_bits()).collect()
}

fn pair(h: usize, w: usize, seed: u64) -> (Tensor<f32>, Tensor<f32>) {
    let mut r = rng(seed);
    (
        uniform(&[1, 3, h, w], 0.0, 255.0, &mut r),
        uniform(&[1, 3, h, w], 0.0, 255.0, &mut r),
    )
}

/// The IGEV switches at the tiny widths.
fn igev_tiny() -> Config {
    Config {
        preset: "igev".into(),
        channel_attention: false,
        smish: false,
        time_encoder: false,
        agent_attention: false,
        update: UpdateRule::Residual,
        training: TrainingMode::SelfFed,
        ..Config::tiny()
    }
}

#[test]
fn staged_inference_equals_dmio_infer_bit_for_bit() {
    let variants = [
        ("tiny", Config::tiny()),
        (
            "tiny reproject + hide_free",
            Config {
                reproject: true,
                hide_free: true,
                ..Config::tiny()
            },
        ),
        ("igev switches, tiny widths", igev_tiny()),
    ];
    // 40×70 needs padding on every side (to 64×96: top 12, bottom 12, left 13, right 13).
    let (l, r) = pair(40, 70, 3);
    for (name, config) in variants {
        config.validate().unwrap();
        let net = Dmio::<f32>::new(config, 7);
        net.set_training(false);
        let want = net.infer(&l, &r, 3);
        let mut stages = Vec::new();
        let got = infer_staged(&net, &l, &r, 3, &mut |s, done| stages.push((s, done)));
        assert_eq!(got.shape(), &[1, 1, 40, 70], "{name}");
        assert_eq!(
            bits(&got),
            bits(&want),
            "{name}: the staged pipeline differs from Dmio::infer"
        );
        let mut expected = vec![(Stage::Encode, false), (Stage::Encode, true)];
        for k in 1..=3 {
            expected.extend([
                (Stage::Iteration(k, 3), false),
                (Stage::Iteration(k, 3), true),
            ]);
        }
        expected.extend([(Stage::Upsample, false), (Stage::Upsample, true)]);
        assert_eq!(stages, expected, "{name}");
        assert_eq!(Stage::count(3), 5);
    }
}

fn ok(out: &Output) -> String {
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(
        out.status.success(),
        "exit {:?}: {stderr}",
        out.status.code()
    );
    String::from_utf8_lossy(&out.stdout).into_owned()
}

/// An 8-bit RGB PNG of the `[1, 3, H, W]` tensor (values already integers in 0..255).
fn save_rgb(t: &Tensor<f32>, path: &Path) {
    let [_, _, h, w] = t.shape().try_into().unwrap();
    let img = image::RgbImage::from_fn(w as u32, h as u32, |x, y| {
        let at = |c: usize| t.data()[(c * h + y as usize) * w + x as usize] as u8;
        image::Rgb([at(0), at(1), at(2)])
    });
    img.save(path).unwrap();
}

/// A pair with integer pixel values (so that PNG storage is exact).
fn integer_pair(h: usize, w: usize, seed: u64) -> (Tensor<f32>, Tensor<f32>) {
    let (l, r) = pair(h, w, seed);
    (l.map(|v| v.floor()), r.map(|v| v.floor()))
}

/// A folder holding an integer `h×w` pair as `l.png`, `r.png`, and the pair.
fn pair_on_disk(h: usize, w: usize, seed: u64) -> (tempfile::TempDir, Tensor<f32>, Tensor<f32>) {
    let dir = tempfile::tempdir().unwrap();
    let (l, r) = integer_pair(h, w, seed);
    save_rgb(&l, &dir.path().join("l.png"));
    save_rgb(&r, &dir.path().join("r.png"));
    (dir, l, r)
}

/// A `tiny` network drawn from `seed`, saved as the folder's `w.safetensors`, in evaluation mode.
fn saved_network(dir: &Path, seed: u64) -> Dmio<f32> {
    let net = Dmio::<f32>::new(Config::tiny(), seed);
    net.save(dir.join("w.safetensors")).unwrap();
    net.set_training(false);
    net
}

/// `dmio infer` on the folder's `l.png`, `r.png` with its `w.safetensors`, quiet, and `extra`.
fn infer_in(dir: &Path, extra: &[&str]) -> String {
    let file = |n: &str| dir.join(n).to_string_lossy().into_owned();
    let (l, r, w) = (file("l.png"), file("r.png"), file("w.safetensors"));
    let common = [
        "infer",
        "--left",
        &l,
        "--right",
        &r,
        "--weights",
        &w,
        "--quiet",
    ];
    ok(&dmio(&[&common[..], extra].concat()))
}

/// Our PFM reader's view of a written file (the format itself is tested in io_formats).
fn read_pfm(path: &Path) -> Tensor<f32> {
    dmio::io::read_pfm(path).unwrap()
}

/// `[1, C, H, W]` enlarged twice by OpenCV's `INTER_LINEAR` rule: output pixel `o` samples the
/// input at `(o + 0.5)/2 − 0.5`, i.e. `0.75·x[o/2] + 0.25·x[o/2 ∓ 1]` with edges replicated.
fn doubled(t: &Tensor<f32>) -> Tensor<f32> {
    let [_, c, h, w] = t.shape().try_into().unwrap();
    let taps = |o: usize, n: usize| {
        let near = o / 2;
        let far = match o % 2 {
            0 => near.saturating_sub(1),
            _ => (near + 1).min(n - 1),
        };
        (near, far)
    };
    Tensor::from_fn(&[1, c, 2 * h, 2 * w], |i| {
        let (ch, y, x) = (i / (4 * h * w), (i / (2 * w)) % (2 * h), i % (2 * w));
        let ((y0, y1), (x0, x1)) = (taps(y, h), taps(x, w));
        let at = |y: usize, x: usize| t.data()[(ch * h + y) * w + x];
        let row = |y: usize| 0.75 * at(y, x0) + 0.25 * at(y, x1);
        0.75 * row(y0) + 0.25 * row(y1)
    })
}

fn largest_difference(a: &Tensor<f32>, b: &Tensor<f32>) -> f32 {
    let pairs = a.data().iter().zip(b.data());
    pairs.map(|(x, y)| (x - y).abs()).fold(0.0, f32::max)
}

#[test]
fn upscale_runs_the_network_on_the_doubled_pair_and_halves_its_answer() {
    let (dir, l, r) = pair_on_disk(32, 64, 22);
    let p = |n: &str| dir.path().join(n);
    Dmio::<f32>::new(Config::tiny(), 4)
        .save(p("w.safetensors"))
        .unwrap();
    // The network of `--upscale 2 --max-disp 48`: the cost volume twice as deep (2 · 48; 48
    // alone would not be a multiple of 32).
    let config = Config {
        max_disp: 96,
        ..Config::tiny()
    };
    let net = Dmio::<f32>::new(config, 4);
    net.set_training(false);
    let big = net.infer(&doubled(&l), &doubled(&r), 2);
    // Back to 32×64: each output pixel samples the doubled map at 2o + 0.5, the mean of a 2×2
    // block; disparities in the pair's pixels.
    let want = Tensor::from_fn(&[1, 1, 32, 64], |i| {
        let (y, x) = (2 * (i / 64), 2 * (i % 64));
        let at = |y: usize, x: usize| big.data()[y * 128 + x];
        (at(y, x) + at(y, x + 1) + at(y + 1, x) + at(y + 1, x + 1)) / 8.0
    });
    let d = p("d.pfm").to_string_lossy().into_owned();
    let upscale = [
        "--iters",
        "2",
        "--max-disp",
        "48",
        "--upscale",
        "2",
        "--out",
        &d,
    ];
    infer_in(dir.path(), &upscale);
    let got = read_pfm(&p("d.pfm"));
    assert_eq!(got.shape(), &[1, 1, 32, 64]);
    // Tolerance: the doubled pair here and in the binary may round differently in the last bit
    // (another order of the same bilinear products), which the network carries to ~1e-5 px.
    let worst = largest_difference(&got, &want);
    assert!(worst < 1e-3, "largest difference {worst} px");
    // And it is not the same network's answer on the pair itself (the maps differ by far more).
    let direct = net.infer(&l, &r, 2);
    let apart = largest_difference(&direct, &want);
    assert!(
        apart > 1e-2,
        "--upscale 2 changed the answer by only {apart} px"
    );
}

/// `[1, C, H, W]` as the test's own reading of `--ensemble`'s members shows it: flipped upside
/// down (`flip`), then moved `down` rows and `right` columns, the first row and column repeated.
fn member_view(t: &Tensor<f32>, flip: bool, down: usize, right: usize) -> Tensor<f32> {
    let [_, c, h, w] = t.shape().try_into().unwrap();
    let flipped = Tensor::from_fn(&[1, c, h, w], |i| {
        let (ch, y, x) = (i / (h * w), (i / w) % h, i % w);
        t.data()[(ch * h + (h - 1 - y)) * w + x]
    });
    let source = if flip { &flipped } else { t };
    Tensor::from_fn(&[1, c, h, w], |i| {
        let (ch, y, x) = (i / (h * w), (i / w) % h, i % w);
        let (y, x) = (y.max(down) - down, x.max(right) - right);
        source.data()[(ch * h + y) * w + x]
    })
}

/// `--ensemble 4` answers the per-pixel median of the network's answers on the pair, the pair
/// flipped upside down, and each of those moved one column right, each answer moved back and
/// flipped back; the last column, which the moved members do not see, takes the mean of the
/// other two. Computed here from `Dmio::infer` on views the test builds itself.
#[test]
fn ensemble_is_the_median_of_the_flipped_and_shifted_runs() {
    let (dir, l, r) = pair_on_disk(32, 64, 23);
    let p = |n: &str| dir.path().join(n);
    let net = saved_network(dir.path(), 5);
    let (h, w) = (32, 64);
    let answers: Vec<Vec<f32>> = [(false, 0), (true, 0), (false, 1), (true, 1)]
        .iter()
        .map(|&(flip, right)| {
            let view = |t: &Tensor<f32>| member_view(t, flip, 0, right);
            let a = net.infer(&view(&l), &view(&r), 2);
            // Pixel (y, x) of the pair is pixel (y, x + right) of the view, flipped back.
            (0..h * w)
                .map(|i| {
                    let (y, x) = (i / w, i % w);
                    let y = if flip { h - 1 - y } else { y };
                    match x + right < w {
                        true => a.data()[y * w + x + right],
                        false => f32::NAN,
                    }
                })
                .collect()
        })
        .collect();
    let want: Vec<f32> = (0..h * w)
        .map(|i| {
            let mut v: Vec<f32> = answers
                .iter()
                .map(|a| a[i])
                .filter(|v| !v.is_nan())
                .collect();
            v.sort_by(f32::total_cmp);
            match v.len() {
                4 => (v[1] + v[2]) * 0.5,
                2 => (v[0] + v[1]) * 0.5,
                n => panic!("{n} answers at pixel {i}"),
            }
        })
        .collect();
    let run = |n: &str, out: &str| {
        let d = p(out).to_string_lossy().into_owned();
        let fixed = ["--downscale", "1", "--upscale", "1"];
        infer_in(
            dir.path(),
            &[&fixed[..], &["--iters", "2", "--ensemble", n, "--out", &d]].concat(),
        );
        read_pfm(&p(out))
    };
    let got = run("4", "e4.pfm");
    assert_eq!(got.shape(), &[1, 1, 32, 64]);
    assert_eq!(bits(&got), bits(&Tensor::new(&[1, 1, h, w], want)));
    // One member is the network alone: bit for bit `Dmio::infer`, and not the ensemble's answer.
    let alone = run("1", "e1.pfm");
    assert_eq!(bits(&alone), bits(&net.infer(&l, &r, 2)));
    let apart = largest_difference(&alone, &got);
    assert!(
        apart > 1e-3,
        "the ensemble changed the answer by only {apart} px"
    );
}

/// `--refinement-passes P` runs the network as its config with `refinement_passes = P` runs
/// it, bit for bit: the binary's answer for a checkpoint that says one pass, with the option,
/// equals `Dmio::infer` of the config that says two, and not that of one pass.
#[test]
fn refinement_passes_override_the_config() {
    let (dir, l, r) = pair_on_disk(32, 64, 23);
    let p = |n: &str| dir.path().join(n);
    let config = |passes| Config {
        refinement: 8,
        refinement_passes: passes,
        ..Config::tiny()
    };
    let nets = [1, 2].map(|passes| Dmio::<f32>::new(config(passes), 4));
    let mut draw = rng(24);
    let head = uniform::<f32>(&[1, 8, 3, 3], -0.05, 0.05, &mut draw);
    for net in &nets {
        net.refinement
            .as_ref()
            .unwrap()
            .head
            .weight
            .set_value(head.clone());
        net.set_training(false);
    }
    nets[0].save(p("w.safetensors")).unwrap();
    let run = |extra: &[&str], out: &str| {
        let d = p(out).to_string_lossy().into_owned();
        infer_in(
            dir.path(),
            &[&["--iters", "2", "--upscale", "1", "--out", &d], extra].concat(),
        );
        read_pfm(&p(out))
    };
    let twice = run(&["--refinement-passes", "2"], "twice.pfm");
    let once = run(&[], "once.pfm");
    assert_eq!(bits(&twice), bits(&nets[1].infer(&l, &r, 2)));
    assert_eq!(bits(&once), bits(&nets[0].infer(&l, &r, 2)));
    assert_ne!(bits(&once), bits(&twice));
}

#[test]
fn binary_writes_the_prediction_in_every_format() {
    let (dir, l, r) = pair_on_disk(64, 96, 21);
    let p = |n: &str| dir.path().join(n);
    let net = saved_network(dir.path(), 4);
    let want = net.infer(&l, &r, 2);

    let stdout = ok(&dmio(&[
        "infer",
        "--left",
        s(&p("l.png")),
        "--right",
        s(&p("r.png")),
        "--weights",
        s(&p("w.safetensors")),
        "--iters",
        "2",
        "--downscale",
        "1",
        "--upscale",
        "1",
        "--out",
        s(&p("d.pfm")),
        "--png16",
        s(&p("d.png")),
        "--color",
        s(&p("c.png")),
        "--quiet",
    ]));
    // PFM: the exact f32 values.
    let got = read_pfm(&p("d.pfm"));
    assert_eq!(got.shape(), &[1, 1, 64, 96]);
    assert_eq!(bits(&got), bits(&want));
    // KITTI: round(256·d), 0 for d ≤ 0.
    let k = image::open(p("d.png")).unwrap();
    let k = k.as_luma16().expect("16-bit gray");
    assert_eq!(k.dimensions(), (96, 64));
    for (v, d) in k.as_raw().iter().zip(want.data()) {
        let e = if *d > 0.0 {
            (f64::from(*d) * 256.0).round().clamp(1.0, 65535.0) as u16
        } else {
            0
        };
        assert_eq!(*v, e);
    }
    // Colour: RGB of the same size; the printed range is the prediction's min and max.
    let c = image::open(p("c.png")).unwrap();
    assert_eq!(
        (c.width(), c.height(), c.color()),
        (96, 64, image::ColorType::Rgb8)
    );
    let lo = want.data().iter().copied().fold(f32::INFINITY, f32::min);
    let hi = want
        .data()
        .iter()
        .copied()
        .fold(f32::NEG_INFINITY, f32::max);
    let range = format!("{lo:.2} px dark blue … {hi:.2} px dark red");
    assert!(stdout.contains(&range), "{stdout:?} lacks {range:?}");
    // No temporary files are left beside the outputs.
    let mut names: Vec<String> = std::fs::read_dir(dir.path())
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    names.sort();
    assert_eq!(
        names,
        ["c.png", "d.pfm", "d.png", "l.png", "r.png", "w.safetensors"]
    );
}

#[test]
fn gray_and_16_bit_inputs_bare_state_dicts_and_overrides() {
    let dir = tempfile::tempdir().unwrap();
    let p = |n: &str| dir.path().join(n);
    let (l, r) = integer_pair(64, 64, 8);
    // Gray: the first channel, replicated to three by the reader.
    let gray = |t: &Tensor<f32>| Tensor::from_fn(&[1, 3, 64, 64], |i| t.data()[i % 4096]);
    let (lg, rg) = (gray(&l), gray(&r));
    for (t, name) in [(&lg, "l8.png"), (&rg, "r8.png")] {
        image::GrayImage::from_fn(64, 64, |x, y| {
            image::Luma([t.data()[(y * 64 + x) as usize] as u8])
        })
        .save(p(name))
        .unwrap();
        // 16-bit gray with v·257 reads back as exactly v (65535 ↔ 255).
        let name16 = name.replace('8', "16");
        image::ImageBuffer::<image::Luma<u16>, Vec<u16>>::from_fn(64, 64, |x, y| {
            image::Luma([t.data()[(y * 64 + x) as usize] as u16 * 257])
        })
        .save(p(&name16))
        .unwrap();
    }
    let net = Dmio::<f32>::new(Config::tiny(), 9);
    net.set_training(false);
    let want = net.infer(&lg, &rg, 1);
    // A bare state_dict (no config) with a DataParallel `module.` prefix.
    let state = net.state_dict();
    let named: Vec<(String, &Tensor<f32>)> = state
        .iter()
        .map(|(k, v)| (format!("module.{k}"), v))
        .collect();
    let refs: Vec<(&str, &Tensor<f32>)> = named.iter().map(|(k, v)| (k.as_str(), *v)).collect();
    write_safetensors(p("bare.safetensors"), &refs, &BTreeMap::new()).unwrap();
    for (left, right) in [("l8.png", "r8.png"), ("l16.png", "r16.png")] {
        ok(&dmio(&[
            "infer",
            "--left",
            s(&p(left)),
            "--right",
            s(&p(right)),
            "--weights",
            s(&p("bare.safetensors")),
            "--preset",
            "tiny",
            "--iters",
            "1",
            "--downscale",
            "1",
            "--upscale",
            "1",
            "--out",
            s(&p("d.pfm")),
        ]));
        assert_eq!(bits(&read_pfm(&p("d.pfm"))), bits(&want), "{left}");
    }
    // --max-disp 128: the same weights with a 32-level cost volume (tiny has 96, 24 levels).
    let wide = Dmio::<f32>::new(
        Config {
            max_disp: 128,
            ..Config::tiny()
        },
        0,
    );
    dmio::layers::checkpoint::load_checkpoint(p("bare.safetensors"), &wide).unwrap();
    wide.set_training(false);
    let want_wide = wide.infer(&lg, &rg, 1);
    ok(&dmio(&[
        "infer",
        "--left",
        s(&p("l8.png")),
        "--right",
        s(&p("r8.png")),
        "--weights",
        s(&p("bare.safetensors")),
        "--preset",
        "tiny",
        "--iters",
        "1",
        "--max-disp",
        "128",
        "--downscale",
        "1",
        "--upscale",
        "1",
        "--out",
        s(&p("d.pfm")),
    ]));
    let got = read_pfm(&p("d.pfm"));
    assert_eq!(bits(&got), bits(&want_wide));
    assert_ne!(bits(&got), bits(&want), "--max-disp changed nothing");
}

/// The rule `--upscale auto` documents, written out again for a volume `max_disp` deep that may
/// be deepened to `deepest` (4/3 of 96 is 128; with `--max-disp`, no deeper): the 95th percentile
/// `q` of the first answer (the element of rank ⌊0.95·(n−1)⌋), the largest `U ≤ 4` with
/// `U · q ≤ 0.9 · deepest` (the cap on the enlarged pixels, 2²¹, is far above these pairs), and
/// the depth `U · q / 0.9` up to a multiple of 32, at least `max_disp`: `(U, depth)`.
fn documented_auto_rule(first: &Tensor<f32>, max_disp: usize, deepest: usize) -> (usize, usize) {
    let mut sorted = first.data().to_vec();
    sorted.sort_by(f32::total_cmp);
    let q = sorted[(0.95 * (sorted.len() - 1) as f64) as usize] as f64;
    match (2..=4)
        .rev()
        .find(|&u| u as f64 * q <= 0.9 * deepest as f64)
    {
        Some(u) => (
            u,
            ((u as f64 * q / 0.9 / 32.0).ceil() as usize * 32).max(max_disp),
        ),
        None => (1, max_disp),
    }
}

/// `dmio infer` with the bundled model on Aloe reduced `k` times (`--downscale k`): the answer,
/// what it prints and the answer's bits.
fn bundled_on_aloe(dir: &Path, k: usize, extra: &[&str], name: &str) -> (String, Tensor<f32>) {
    let aloe = |n: &str| {
        Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("assets/aloe")
            .join(n)
            .to_string_lossy()
            .into_owned()
    };
    let (l, r) = (aloe("aloeL.jpg"), aloe("aloeR.jpg"));
    let k = k.to_string();
    let common = ["infer", "--left", &l, "--right", &r, "--downscale", &k];
    let d = dir.join(name).to_string_lossy().into_owned();
    let stdout = ok(&dmio(
        &[&common[..], &["--quiet", "--out", &d], extra].concat(),
    ));
    (stdout, read_pfm(Path::new(&d)))
}

/// The bundled model's answer on Aloe reduced `k` times, as it is (`--upscale 1`), and the
/// `(U, depth)` the documented rule picks from it for the bundle (96 px deep, deepened to 128).
fn first_answer_and_rule(dir: &Path, k: usize) -> (Tensor<f32>, (usize, usize)) {
    let (_, first) = bundled_on_aloe(dir, k, &["--upscale", "1"], "first.pfm");
    let rule = documented_auto_rule(&first, 96, 128);
    (first, rule)
}

/// `--upscale auto` with the bundled model on Aloe at 1/16 of its size (80×69, disparities up to
/// 13 px, so an enlargement fits): it reports the factor the documented rule picks from the answer
/// at the pair's own size, and writes what `--upscale U --max-disp 96/U` writes (the same network,
/// its volume 96 enlarged pixels deep), bit for bit.
#[test]
fn upscale_auto_enlarges_by_the_rule_s_factor() {
    let dir = tempfile::tempdir().unwrap();
    let run = |extra: &[&str], name: &str| bundled_on_aloe(dir.path(), 16, extra, name);
    let (first, (u, depth)) = first_answer_and_rule(dir.path(), 16);
    assert!(
        u > 1 && depth == 96,
        "the rule picked U = {u}, depth {depth} on a pair with disparities up to 13 px"
    );
    let (stdout, auto) = run(&["--upscale", "auto"], "auto.pfm");
    assert!(
        stdout.contains(&format!("--upscale auto: ran at U = {u}")),
        "{stdout}"
    );
    let max_disp = (96 / u).to_string();
    let (_, fixed) = run(
        &["--upscale", &u.to_string(), "--max-disp", &max_disp],
        "fixed.pfm",
    );
    assert_eq!(bits(&auto), bits(&fixed));
    assert_ne!(bits(&auto), bits(&first));
    // auto is `dmio infer`'s default.
    let (stdout, default) = run(&[], "default.pfm");
    assert!(stdout.contains(&format!("ran at U = {u}")), "{stdout}");
    assert_eq!(bits(&default), bits(&auto));
    // An ensemble runs each member at the U that auto picked from the pair as given.
    let two = ["--ensemble", "2"];
    let (stdout, auto_two) = run(&[&["--upscale", "auto"], &two[..]].concat(), "auto2.pfm");
    assert!(stdout.contains(&format!("ran at U = {u}")), "{stdout}");
    let fixed = ["--upscale", &u.to_string(), "--max-disp", &max_disp];
    let (_, fixed_two) = run(&[&fixed[..], &two[..]].concat(), "fixed2.pfm");
    assert_eq!(bits(&auto_two), bits(&fixed_two));
    assert_ne!(bits(&auto_two), bits(&auto));
}

/// `--upscale auto` deepening the volume: Aloe at 1/5 of its size (256×222), whose first answer
/// (95th percentile about 23 px) fits a third deeper volume at `U = 4` but the trained depth only
/// at 3. It prints the factor and depth of the documented rule and writes what `--upscale 4
/// --max-disp 32` writes (the volume 128 enlarged pixels deep), bit for bit, not what the trained
/// depth gives; with `--max-disp 96` it keeps that depth.
#[test]
fn upscale_auto_deepens_the_volume_by_the_rule() {
    let dir = tempfile::tempdir().unwrap();
    let run = |extra: &[&str], name: &str| bundled_on_aloe(dir.path(), 5, extra, name);
    let (first, (u, depth)) = first_answer_and_rule(dir.path(), 5);
    assert!(
        depth > 96 && depth % u == 0,
        "this pair no longer exercises the deepening (U = {u}, depth {depth})"
    );
    let (stdout, auto) = run(&[], "auto.pfm");
    let said = format!("--upscale auto: ran at U = {u}, the volume {depth} px deep");
    assert!(stdout.contains(&said), "{stdout}");
    let max_disp = (depth / u).to_string();
    let fixed = ["--upscale", &u.to_string(), "--max-disp", &max_disp];
    let (_, fixed) = run(&fixed, "fixed.pfm");
    assert_eq!(bits(&auto), bits(&fixed));
    let (u_kept, _) = documented_auto_rule(&first, 96, 96);
    let (stdout, kept) = run(&["--max-disp", "96"], "kept.pfm");
    assert!(
        stdout.contains(&format!("--upscale auto: ran at U = {u_kept}\n")),
        "{stdout}"
    );
    assert_ne!(bits(&kept), bits(&auto));
}

/// Where the first answer leaves no room (an untrained network's disparities spread over much of
/// the volume; `--max-disp 96`, the network's own depth, so that the volume is not deepened),
/// `--upscale auto` keeps it: the answer of `Dmio::infer`, bit for bit.
#[test]
fn upscale_auto_keeps_the_first_answer_when_nothing_fits() {
    let (dir, l, r) = pair_on_disk(64, 96, 25);
    let net = saved_network(dir.path(), 4);
    let want = net.infer(&l, &r, 2);
    assert_eq!(documented_auto_rule(&want, 96, 96), (1, 96));
    let d = dir.path().join("d.pfm").to_string_lossy().into_owned();
    let stdout = infer_in(
        dir.path(),
        &[
            "--iters",
            "2",
            "--upscale",
            "auto",
            "--max-disp",
            "96",
            "--out",
            &d,
        ],
    );
    assert!(stdout.contains("--upscale auto: ran at U = 1"), "{stdout}");
    assert_eq!(bits(&read_pfm(Path::new(&d))), bits(&want));
    // With `--ensemble 2` the first answer is the first member, and the second is the answer on
    // the pair flipped upside down, flipped back: their mean.
    let flipped = |t: &Tensor<f32>| member_view(t, true, 0, 0);
    let other = flipped(&net.infer(&flipped(&l), &flipped(&r), 2));
    let mean = Tensor::from_fn(want.shape(), |i| {
        let (a, b) = (want.data()[i], other.data()[i]);
        (a.min(b) + a.max(b)) * 0.5
    });
    let stdout = infer_in(
        dir.path(),
        &[
            "--iters",
            "2",
            "--upscale",
            "auto",
            "--max-disp",
            "96",
            "--ensemble",
            "2",
            "--out",
            &d,
        ],
    );
    assert!(stdout.contains("--upscale auto: ran at U = 1"), "{stdout}");
    assert_eq!(bits(&read_pfm(Path::new(&d))), bits(&mean));
}

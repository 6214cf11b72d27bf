//! The network against its independent PyTorch mirror (`tests/reference/mirror/`, fixtures in
//! `tests/fixtures/mirror/`): same config, same weights (the fixture's splitmix64 formula), same
//! inputs and bridge times; every stored activation, the loss terms, every parameter gradient,
//! the BatchNorm3d running statistics after the step, and inference with N = 1 and 4 and with
//! padding. Tolerance: 1e-4 relative to each tensor's largest magnitude (issue 5), in f32.
//! Fixtures: `.venv/bin/python tests/reference/mirror/make_mirror_fixtures.py`. Set
//! `DMIO_MIRROR_REPORT=1` to print every tensor's error.

use dmio::autograd::{Tape, Var};
use dmio::check::default_fixture_dir;
use dmio::check::fixtures::relative_error;
use dmio::check::mirror_weights::{crc32, fill_mirror_weights, mirror_tensor, unit};
use dmio::dmio::config::Config;
use dmio::dmio::loss::total_loss;
use dmio::dmio::model::Dmio;
use dmio::layers::Module;
use dmio::tensor::io::SafetensorsFile;
use dmio::tensor::Tensor;

const TOLERANCE: f64 = 1e-4;

/// The worked example of the mirror README ("Fixture weights"), computed there by the Python
/// generator.
#[test]
fn weight_formula_matches_the_mirror_readme() {
    assert_eq!(crc32(b"feature.conv_stem.weight"), 0x45cd_f3e5);
    assert!((unit("feature.conv_stem.weight", 0) - 0.8654270720833366).abs() < 1e-16);
    let w = mirror_tensor::<f32>("feature.conv_stem.weight", &[16, 3, 3, 3]);
    let bits: Vec<u32> = w.data()[..3].iter().map(|v| v.to_bits()).collect();
    assert_eq!(bits, [0x3e10_0753, 0x3e1c_6b9e, 0x3d8e_8588]);
    let rv = mirror_tensor::<f32>("cnet.layer2.0.norm3.running_var", &[96]);
    assert_eq!(rv.data()[0].to_bits(), 0x3f35_0743);
    let c = mirror_tensor::<f32>("classifier.weight", &[1, 8, 3, 3, 3]);
    assert_eq!(c.data()[0].to_bits(), 0xbda2_d023);
    assert_eq!(c.data()[1].to_bits(), 0xbf59_3947);
}

struct Fixture {
    file: SafetensorsFile,
    config: Config,
}

impl Fixture {
    fn open(name: &str) -> Self {
        let path = default_fixture_dir().join("mirror").join(name);
        let file = SafetensorsFile::open(&path).unwrap_or_else(|e| panic!("{e}"));
        let meta = file.metadata().unwrap();
        let config = Config::from_json(&meta["config"]).unwrap_or_else(|e| panic!("{e}"));
        Self { file, config }
    }

    fn tensor(&self, key: &str) -> Tensor<f32> {
        self.file.tensor(key).unwrap_or_else(|e| panic!("{e}"))
    }

    fn has(&self, key: &str) -> bool {
        self.file
            .tensors()
            .unwrap()
            .names()
            .iter()
            .any(|n| n.as_str() == key)
    }

    fn model(&self) -> Dmio<f32> {
        let net = Dmio::new(self.config.clone(), 0);
        fill_mirror_weights(&net);
        net
    }
}

/// Collects `(key, error)` for every comparison and fails listing all that exceed the tolerance.
#[derive(Default)]
struct Report(Vec<(String, f64)>);

impl Report {
    fn check(&mut self, fixture: &Fixture, key: &str, ours: &Tensor<f32>) {
        let theirs = fixture.tensor(key);
        assert_eq!(ours.shape(), theirs.shape(), "{key}: shape");
        self.0
            .push((key.to_string(), relative_error(ours, &theirs)));
    }

    fn finish(self, what: &str) {
        let worst = self.0.iter().map(|(_, e)| *e).fold(0.0, f64::max);
        if std::env::var("DMIO_MIRROR_REPORT").is_ok() {
            for (k, e) in &self.0 {
                eprintln!("  {k:<48} {e:.2e}");
            }
        }
        let bad: Vec<_> = self.0.iter().filter(|(_, e)| *e > TOLERANCE).collect();
        assert!(
            bad.is_empty(),
            "{what}: {} of {} tensors exceed {TOLERANCE:e}: {bad:?}",
            bad.len(),
            self.0.len()
        );
        eprintln!("{what}: {} tensors, worst error {worst:.2e}", self.0.len());
    }
}

/// Which parameter gradients a training-step comparison includes.
#[derive(Clone, Copy, PartialEq)]
enum Grads {
    None,
    All,
}

fn training_step(fixture: &Fixture, grads: Grads) -> Report {
    let f = fixture;
    let net = f.model();
    net.set_training(true);
    net.freeze_batch_norms_2d();
    let (left, right) = (f.tensor("input.left"), f.tensor("input.right"));
    let (gt, valid) = (f.tensor("input.gt"), f.tensor("input.valid"));
    let iters = 3;
    let times: Vec<Vec<f64>> = match f.has("times") {
        true => {
            let t = f.tensor("times");
            let b = t.shape()[1];
            (0..iters)
                .map(|k| {
                    t.data()[k * b..(k + 1) * b]
                        .iter()
                        .map(|&v| v as f64)
                        .collect()
                })
                .collect()
        }
        false => Vec::new(),
    };
    let tape = Tape::new();
    let out = net.train_forward(&tape, &left, &right, &gt, &valid, iters, &times);
    let loss = total_loss(&out.d0_full, &out.disp_full, &gt, &valid, f.config.max_disp);
    let mut report = Report::default();
    let mut check = |key: &str, v: &Var<f32>| {
        if f.has(key) {
            report.check(f, key, v.value());
        }
    };
    let e = &out.encoded;
    for (i, name) in ["x4", "x8", "x16", "x32"].iter().enumerate() {
        check(&format!("feat.{name}"), &e.features[i]);
    }
    check("stem_2x", &e.stem_2x);
    check("stem_4x", &e.stem_4x);
    check("desc.left", &e.descriptors[0]);
    check("desc.right", &e.descriptors[1]);
    check("gwc", &e.volumes.gwc);
    check("geo_volume", &e.volumes.geometry);
    check("d0", &e.volumes.d0);
    check("d0_full", &out.d0_full);
    for l in 0..3 {
        check(&format!("context.{l}"), &e.context.context[l]);
        check(&format!("hidden.{l}"), &e.context.hidden[l]);
        for (g, name) in ["z", "r", "q"].iter().enumerate() {
            check(&format!("gates.{l}.{name}"), &e.context.gates[l][g]);
        }
    }
    check("lookup.0", &out.lookup0);
    for k in 0..iters {
        check(&format!("disp.{k}"), &out.disp[k]);
        check(&format!("disp_full.{k}"), &out.disp_full[k]);
    }
    check("loss.init", &loss.init);
    check("loss.seq", &loss.sequence);
    check("loss.ssim", &loss.ssim);
    check("loss.total", &loss.total);
    loss.total.backward();
    for p in net.parameters().iter().filter(|_| grads == Grads::All) {
        let key = format!("grad.{}", p.name());
        if f.has(&key) {
            let g = p.grad().unwrap_or_else(|| Tensor::zeros(p.value().shape()));
            report.check(f, &key, &g);
        }
    }
    for b in net.buffers() {
        let key = format!("state_after.{}", b.name());
        if f.has(&key) {
            report.check(f, &key, &b.value());
        }
    }
    report
}

fn inference(fixture: &Fixture) -> Report {
    let net = fixture.model();
    net.set_training(false);
    let mut report = Report::default();
    let (left, right) = (fixture.tensor("input.left"), fixture.tensor("input.right"));
    for n in [1, 4] {
        report.check(
            fixture,
            &format!("infer.n{n}"),
            &net.infer(&left, &right, n),
        );
    }
    let (pl, pr) = (
        fixture.tensor("input.pad_left"),
        fixture.tensor("input.pad_right"),
    );
    report.check(fixture, "infer.pad", &net.infer(&pl, &pr, 4));
    report
}

/// Every activation of the training forward (features, volumes, `D0`, context, gates, the first
/// lookup, each iteration's prediction), the three loss terms and the BatchNorm3d statistics
/// after the step.
#[test]
fn tiny_training_forward_matches_the_mirror() {
    training_step(&Fixture::open("tiny.safetensors"), Grads::None).finish("tiny training");
}

/// Every parameter gradient in f32 against torch's f32. Both are within f32 rounding of the
/// float64 gradient (checked to 2e-12 in the test below) except where the forward passes within
/// rounding of a kink: the derivative of a ReLU-family activation jumps there, and which side each
/// f32 computation lands on is chance. This fixture has such points; the worst is one element of
/// the right view's descriptor BasicConv_IN (sample 0, channel 24), whose InstanceNorm output is
/// −2.5e-6 in f64 and +2.2e-6 in our f32 (that layer's f32 error is 5e-6; torch's f32 lands on the
/// f64 side), so its LeakyReLU slope is 1 instead of 0.01. That one element's gradient reaches the
/// descriptor conv weight (2.3e-2), the right view's stems, decoder and MobileNet trunk, largest
/// at 1/32 where a feature map has 8 positions (1.1e-2). So the tolerance has two parts: the
/// median over all tensors must meet the issue's f32 gradient tolerance 1e-4 (measured 1.3e-5; a
/// wrong rule or a lossy kernel shows up in most tensors), and the worst tensor must be within
/// 5e-2 (the kink flips, measured up to 2.3e-2).
#[test]
fn tiny_parameter_gradients_match_the_mirror() {
    let report = training_step(&Fixture::open("tiny.safetensors"), Grads::All);
    let mut errors: Vec<f64> = report
        .0
        .iter()
        .filter(|(k, _)| k.starts_with("grad."))
        .map(|(_, e)| *e)
        .collect();
    errors.sort_by(f64::total_cmp);
    let (median, worst) = (errors[errors.len() / 2], errors[errors.len() - 1]);
    eprintln!(
        "f32 gradients: {} tensors, median error {median:.2e}, worst {worst:.2e}",
        errors.len()
    );
    assert!(
        errors.len() > 400,
        "only {} gradients compared",
        errors.len()
    );
    assert!(median <= 1e-4, "median f32 gradient error {median:.2e}");
    assert!(worst <= 5e-2, "worst f32 gradient error {worst:.2e}");
}

/// The gradient of every parameter in float64 (the same f32-valued weights, inputs and times,
/// both sides computing in f64): parameters with at most one axis element by element, the others
/// through a fixed random projection `Σ_j g_j·(2u_j − 1)` (`u` the weight formula's uniforms for
/// `"proj." + name`) relative to `Σ_j |g_j|`. Tolerance 1e-9: f64 rounding through the network
/// is ~1e-13; any wrong backward rule shows up far above it.
#[test]
fn tiny_float64_gradients_match_the_mirror() {
    let f = Fixture::open("tiny.safetensors");
    let net: Dmio<f64> = Dmio::new(f.config.clone(), 0);
    fill_mirror_weights(&net);
    net.set_training(true);
    net.freeze_batch_norms_2d();
    let t = |k: &str| f.tensor(k).cast::<f64>();
    let (left, right, gt, valid) = (
        t("input.left"),
        t("input.right"),
        t("input.gt"),
        t("input.valid"),
    );
    let times = t("times");
    let b = times.shape()[1];
    let times: Vec<Vec<f64>> = times.data().chunks(b).map(|c| c.to_vec()).collect();
    let tape = Tape::new();
    let out = net.train_forward(&tape, &left, &right, &gt, &valid, times.len(), &times);
    let loss = total_loss(&out.d0_full, &out.disp_full, &gt, &valid, f.config.max_disp);
    let file64 = |k: &str| -> Tensor<f64> { f.file.tensor(k).unwrap_or_else(|e| panic!("{e}")) };
    let total_err = (loss.total.value().item() - file64("loss64.total").item()).abs();
    assert!(total_err < 1e-10, "float64 loss differs by {total_err:e}");
    loss.total.backward();
    let mut worst = (0.0_f64, String::new());
    for p in net.parameters() {
        let g = p.grad().unwrap_or_else(|| Tensor::zeros(p.value().shape()));
        let err = if g.ndim() <= 1 {
            relative_error(&g, &file64(&format!("grad64.{}", p.name())))
        } else {
            let r = |j: usize| 2.0 * unit(&format!("proj.{}", p.name()), j) - 1.0;
            let ours: f64 = g.data().iter().enumerate().map(|(j, v)| v * r(j)).sum();
            let theirs = file64(&format!("gradproj64.{}", p.name())).item();
            let scale = file64(&format!("gradabs64.{}", p.name())).item();
            (ours - theirs).abs() / scale.max(1e-30)
        };
        if err > worst.0 {
            worst = (err, p.name().to_string());
        }
    }
    eprintln!("float64 gradients: worst {:.2e} at {}", worst.0, worst.1);
    assert!(
        worst.0 < 1e-9,
        "float64 gradient of {} differs by {:.2e}",
        worst.1,
        worst.0
    );
}

#[test]
fn tiny_inference_matches_the_mirror() {
    inference(&Fixture::open("tiny.safetensors")).finish("tiny inference");
}

#[test]
fn igev_loop_at_tiny_widths_matches_the_mirror() {
    let fixture = Fixture::open("igev_tiny.safetensors");
    training_step(&fixture, Grads::None).finish("igev_tiny training");
    inference(&fixture).finish("igev_tiny inference");
}

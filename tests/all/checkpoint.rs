//! Checkpoints of modules (parameters and buffers by state_dict name): round trips, strict
//! loading, a state_dict written by PyTorch reproducing PyTorch's output, and seeded
//! initialisation.

use dmio::autograd::{Param, Tape};
use dmio::check::default_fixture_dir;
use dmio::check::fixtures::relative_error;
use dmio::layers::checkpoint::{load_checkpoint, save_checkpoint};
use dmio::layers::{BatchNorm, Conv2d, ConvSpec, Entry, Init, Linear, Module};
use dmio::tensor::io::SafetensorsFile;
use dmio::tensor::random::{normal, rng};
use dmio::tensor::Tensor;
use std::path::PathBuf;

fn temp_path(name: &str) -> PathBuf {
    std::env::temp_dir().join(format!("dmio-ckpt-{}-{name}", std::process::id()))
}

fn model(seed: u64) -> Vec<Param<f32>> {
    let mut r = rng(seed);
    vec![
        Param::new("feature.conv.weight", normal(&[4, 3, 3, 3], &mut r)),
        Param::new("feature.conv.bias", normal(&[4], &mut r)),
        Param::new("classifier.weight", normal(&[2, 4], &mut r)),
    ]
}

fn bits(t: &Tensor<f32>) -> Vec<u32> {
    t.data().iter().map(|v| v.to_bits()).collect()
}

#[test]
fn save_then_load_gives_identical_bits() {
    let path = temp_path("roundtrip.safetensors");
    let (saved, fresh) = (model(1), model(2));
    save_checkpoint(&path, &saved, &Default::default()).unwrap();
    load_checkpoint(&path, &fresh).unwrap();
    for (a, b) in saved.iter().zip(&fresh) {
        assert_eq!(bits(&a.value()), bits(&b.value()), "{}", a.name());
    }
    std::fs::remove_file(path).unwrap();
}

#[test]
fn strict_loading_names_missing_unexpected_and_misshaped_tensors() {
    let path = temp_path("strict.safetensors");
    let mut saved = model(1);
    saved.remove(2); // classifier.weight goes missing
    saved.push(Param::new("extra.weight", Tensor::zeros(&[1])));
    saved[1] = Param::new("feature.conv.bias", Tensor::zeros(&[5]));
    save_checkpoint(&path, &saved, &Default::default()).unwrap();
    let target = model(2);
    let before: Vec<Vec<u32>> = target.iter().map(|p| bits(&p.value())).collect();
    let err = load_checkpoint(&path, &target).unwrap_err().to_string();
    for needle in [
        "missing tensor \"classifier.weight\" (shape [2, 4])",
        "unexpected tensor \"extra.weight\"",
        "tensor \"feature.conv.bias\" has shape [5], the model needs [4]",
        "strict.safetensors",
    ] {
        assert!(err.contains(needle), "error lacks {needle:?}: {err}");
    }
    let after: Vec<Vec<u32>> = target.iter().map(|p| bits(&p.value())).collect();
    assert_eq!(before, after, "a failed load must assign nothing");
    std::fs::remove_file(path).unwrap();
}

#[test]
fn a_state_dict_saved_by_torch_loads_after_stripping_module_and_skipping_counters() {
    let path = default_fixture_dir().join("checkpoint/torch_state_dict.safetensors");
    let shapes: [(&str, &[usize]); 8] = [
        ("0.weight", &[3, 2, 3, 3]),
        ("0.bias", &[3]),
        ("1.weight", &[3]),
        ("1.bias", &[3]),
        ("1.running_mean", &[3]),
        ("1.running_var", &[3]),
        ("3.weight", &[4, 12]),
        ("3.bias", &[4]),
    ];
    let params: Vec<Param<f32>> = shapes
        .iter()
        .map(|(n, s)| Param::new(*n, Tensor::zeros(s)))
        .collect();
    load_checkpoint(&path, &params).unwrap();
    let file = SafetensorsFile::open(&path).unwrap();
    for p in &params {
        let torch = file.tensor::<f32>(&format!("module.{}", p.name())).unwrap();
        assert_eq!(bits(&p.value()), bits(&torch), "{}", p.name());
    }
    // Without the BatchNorm buffers, strictness reports them.
    let err = load_checkpoint(&path, &params[..4].to_vec())
        .unwrap_err()
        .to_string();
    assert!(
        err.contains("unexpected tensor \"1.running_mean\""),
        "{err}"
    );
    assert!(!err.contains("num_batches_tracked"), "{err}");
}

#[test]
fn a_wrong_element_type_is_an_error() {
    let path = default_fixture_dir().join("checkpoint/torch_state_dict.safetensors");
    let p = Param::new("0.bias", Tensor::<f64>::zeros(&[3]));
    let err = load_checkpoint(&path, &vec![p]).unwrap_err().to_string();
    assert!(err.contains("expected f64"), "{err}");
}

/// The torch script's `Sequential(Conv2d(2, 3, 3), BatchNorm2d(3), Flatten(), Linear(12, 4))`,
/// written as a user of the library would write it.
struct TinyNet {
    conv: Conv2d<f32>,
    bn: BatchNorm<f32>,
    linear: Linear<f32>,
}

impl TinyNet {
    fn new(init: &Init) -> Self {
        Self {
            conv: ConvSpec::new(2, 3, 3).build(&init.sub(0)),
            bn: BatchNorm::new(&init.sub(1), 3, 2),
            linear: Linear::new(&init.sub(3), 12, 4),
        }
    }

    fn forward(&self, tape: &Tape<f32>, x: &dmio::autograd::Var<f32>) -> dmio::autograd::Var<f32> {
        let y = self.bn.forward(tape, &self.conv.forward(tape, x));
        let batch = y.shape()[0];
        self.linear.forward(tape, &y.reshape(&[batch, 12]))
    }
}

impl Module<f32> for TinyNet {
    fn visit<'a>(&'a self, f: &mut dyn FnMut(Entry<'a, f32>)) {
        self.conv.visit(f);
        self.bn.visit(f);
        self.linear.visit(f);
    }
}

/// A state_dict saved by `safetensors.torch.save_file` (with `module.` keys and BatchNorm's
/// counter) loads into the Rust module, which then gives torch's eval-mode output to f32
/// rounding (tolerance 1e-5 relative to the largest output, as for op fixtures).
#[test]
fn a_torch_saved_state_dict_loads_into_a_module_and_reproduces_torch() {
    let dir = default_fixture_dir().join("checkpoint");
    let net = TinyNet::new(&Init::new(0));
    load_checkpoint(dir.join("torch_state_dict.safetensors"), &net).unwrap();
    net.set_training(false);
    let io = SafetensorsFile::open(dir.join("torch_state_dict_io.safetensors")).unwrap();
    let tape = Tape::inference();
    let out = net.forward(&tape, &tape.leaf(io.tensor::<f32>("input").unwrap()));
    let expected = io.tensor::<f32>("output").unwrap();
    let err = relative_error(out.value(), &expected);
    assert!(err <= 1e-5, "output differs from torch by {err:.3e}");
    // The running statistics matter: with fresh ones (0 / 1) the output is far off.
    let fresh = TinyNet::new(&Init::new(0));
    load_checkpoint(dir.join("torch_state_dict.safetensors"), &fresh).unwrap();
    fresh.bn.running_var.set_value(Tensor::ones(&[3]));
    fresh.set_training(false);
    let off = fresh.forward(&tape, &tape.leaf(io.tensor::<f32>("input").unwrap()));
    assert!(relative_error(off.value(), &expected) > 1e-3);
}

/// Parameters and buffers (BatchNorm running statistics after a training step) survive a
/// save/load round trip bit for bit, and so does the model's output.
#[test]
fn a_module_round_trip_keeps_parameters_and_buffers_bit_for_bit() {
    let path = temp_path("module.safetensors");
    let trained = TinyNet::new(&Init::new(1));
    let mut r = rng(9);
    let x = normal::<f32>(&[4, 2, 4, 4], &mut r);
    let tape = Tape::inference();
    trained.forward(&tape, &tape.leaf(x.clone())); // updates the running statistics
    assert_ne!(bits(&trained.bn.running_mean.value()), vec![0; 3]);
    let meta = [("preset".to_string(), "test".to_string())].into();
    save_checkpoint(&path, &trained, &meta).unwrap();
    let loaded = TinyNet::new(&Init::new(2));
    let read_meta = load_checkpoint(&path, &loaded).unwrap();
    assert_eq!(read_meta.get("preset").map(String::as_str), Some("test"));
    let (a, b) = (trained.state_dict(), loaded.state_dict());
    assert_eq!(a.keys().collect::<Vec<_>>(), b.keys().collect::<Vec<_>>());
    for (name, value) in &a {
        assert_eq!(bits(value), bits(&b[name]), "{name}");
    }
    for net in [&trained, &loaded] {
        net.set_training(false);
    }
    let ya = trained.forward(&tape, &tape.leaf(x.clone()));
    let yb = loaded.forward(&tape, &tape.leaf(x));
    assert_eq!(bits(ya.value()), bits(yb.value()));
    std::fs::remove_file(path).unwrap();
}

/// A missing buffer is reported like a missing parameter, by name and shape.
#[test]
fn strict_loading_reports_missing_buffers() {
    let path = temp_path("no-buffers.safetensors");
    let net = TinyNet::new(&Init::new(1));
    let params = net.parameters();
    save_checkpoint(&path, &params, &Default::default()).unwrap();
    let err = load_checkpoint(&path, &net).unwrap_err().to_string();
    for needle in [
        "missing tensor \"1.running_mean\" (shape [3])",
        "missing tensor \"1.running_var\" (shape [3])",
    ] {
        assert!(err.contains(needle), "error lacks {needle:?}: {err}");
    }
    std::fs::remove_file(path).unwrap();
}

/// The same seed gives the same model bit for bit, another seed another model, and the f32
/// model is the f64 one rounded.
#[test]
fn initialisation_is_reproducible_from_the_seed() {
    let build = |seed| TinyNet::new(&Init::new(seed)).state_dict();
    let (a, b, c) = (build(7), build(7), build(8));
    for (name, value) in &a {
        assert_eq!(bits(value), bits(&b[name]), "{name}");
    }
    assert_ne!(bits(&a["0.weight"]), bits(&c["0.weight"]));
    let wide: Conv2d<f64> = ConvSpec::new(2, 3, 3).build(&Init::new(7).sub(0));
    let rounded: Tensor<f32> = wide.weight.value().cast();
    assert_eq!(bits(&rounded), bits(&a["0.weight"]));
}

/// PyTorch's default bounds: weights and biases uniform in `±1/√fan_in`, with fan_in =
/// `weight.size(1)·k²` — for a transposed convolution that is `Cout/groups·k²`. Checked on the
/// extremes and the mean of large tensors (a uniform sample of n values has its max within
/// about bound·(1 − 10/n) of the bound with overwhelming probability).
#[test]
fn default_initialisation_uses_torch_bounds() {
    let init = Init::new(3);
    let check = |what: &str, t: &Tensor<f64>, bound: f64| {
        let max = t.data().iter().fold(0.0_f64, |m, v| m.max(v.abs()));
        let mean = t.data().iter().sum::<f64>() / t.len() as f64;
        assert!(
            max <= bound && max > 0.98 * bound,
            "{what}: max {max} vs {bound}"
        );
        assert!(mean.abs() < 0.05 * bound, "{what}: mean {mean}");
    };
    let conv: Conv2d<f64> = ConvSpec::new(16, 32, 3).build(&init.sub("conv"));
    check(
        "conv weight",
        &conv.weight.value(),
        1.0 / (16.0 * 9.0_f64).sqrt(),
    );
    let deconv: Conv2d<f64> = ConvSpec::new(32, 8, 4)
        .transposed()
        .build(&init.sub("deconv"));
    assert_eq!(deconv.weight.value().shape(), [32, 8, 4, 4]);
    check(
        "deconv weight",
        &deconv.weight.value(),
        1.0 / (8.0 * 16.0_f64).sqrt(),
    );
    let linear = Linear::<f64>::new(&init.sub("fc"), 64, 500);
    check("linear weight", &linear.weight.value(), 1.0 / 8.0);
    check(
        "linear bias",
        &linear.bias.as_ref().unwrap().value(),
        1.0 / 8.0,
    );
    assert_eq!(conv.weight.name(), "conv.weight");
    assert_eq!(linear.bias.as_ref().unwrap().name(), "fc.bias");
}

fn state(entries: &[(&str, &[usize], &[f32])]) -> dmio::layers::StateDict<f32> {
    entries
        .iter()
        .map(|(name, shape, values)| (name.to_string(), Tensor::new(shape, values.to_vec())))
        .collect()
}

#[test]
fn the_average_of_state_dicts_is_their_element_wise_mean() {
    use dmio::layers::checkpoint::average_state_dicts;
    let a = state(&[("w", &[2], &[1.0, -2.0]), ("b", &[1], &[0.5])]);
    let b = state(&[("w", &[2], &[3.0, 5.0]), ("b", &[1], &[0.25])]);
    let c = state(&[("w", &[2], &[2.0, 0.5]), ("b", &[1], &[-0.75])]);
    let mean = average_state_dicts(&[a.clone(), b, c]).unwrap();
    // By hand: w = ((1 + 3 + 2)/3, (−2 + 5 + 0.5)/3), b = (0.5 + 0.25 − 0.75)/3.
    assert_eq!(mean["w"].data(), &[2.0, (3.5f64 / 3.0) as f32]);
    assert_eq!(mean["b"].data(), &[0.0]);
    assert_eq!(average_state_dicts(std::slice::from_ref(&a)).unwrap(), a);
}

#[test]
fn averaging_state_dicts_of_another_layout_is_refused() {
    use dmio::layers::checkpoint::average_state_dicts;
    let a = state(&[("w", &[2], &[1.0, 2.0])]);
    let reshaped = state(&[("w", &[1, 2], &[1.0, 2.0])]);
    let renamed = state(&[("v", &[2], &[1.0, 2.0])]);
    let extra = state(&[("w", &[2], &[1.0, 2.0]), ("v", &[1], &[0.0])]);
    let message = |s: &dmio::layers::StateDict<f32>| {
        average_state_dicts(&[a.clone(), s.clone()]).unwrap_err().0
    };
    assert_eq!(
        message(&reshaped),
        "state 1: w has shape [1, 2], the first state [2]"
    );
    assert_eq!(message(&renamed), "state 1: w is missing");
    assert_eq!(message(&extra), "state 1: v is not in the first state");
    assert_eq!(
        average_state_dicts::<f32>(&[]).unwrap_err().0,
        "nothing to average"
    );
}

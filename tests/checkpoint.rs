//! Strict checkpoint saving and loading of named parameters.

use dmio::autograd::Param;
use dmio::check::default_fixture_dir;
use dmio::layers::checkpoint::{load_checkpoint, save_checkpoint};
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

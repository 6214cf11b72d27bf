//! `dmio verify` from the command line (issue 6, item 3) on the PyTorch mirror's reference: it
//! passes in f32 and f64, with the weights inside the file or given as a checkpoint; a perturbed
//! tensor exits 1 naming the tensor and its first differing index; a broken file exits 2.

use dmio::check::default_fixture_dir;
use dmio::check::mirror_weights::fill_mirror_weights;
use dmio::dmio::config::Config;
use dmio::dmio::model::Dmio;
use dmio::layers::Module;
use dmio::tensor::io::{write_safetensors, SafetensorsFile};
use dmio::tensor::Tensor;
use std::collections::BTreeMap;
use std::path::Path;
use std::process::{Command, Output};

/// Named tensors in file order.
type Named = Vec<(String, Tensor<f32>)>;

/// The mirror's reference (no weights), its tensors and metadata.
fn mirror_reference() -> (Named, BTreeMap<String, String>) {
    let file = SafetensorsFile::open(default_fixture_dir().join("mirror/verify_tiny.safetensors"))
        .unwrap();
    let mut names: Vec<String> = file
        .tensors()
        .unwrap()
        .names()
        .into_iter()
        .cloned()
        .collect();
    names.sort();
    let tensors = names
        .into_iter()
        .map(|n| {
            let t = file.tensor::<f32>(&n).unwrap();
            (n, t)
        })
        .collect();
    (tensors, file.metadata().unwrap())
}

/// The tiny network with the mirror's formula weights.
fn formula_network() -> Dmio<f32> {
    let net = Dmio::<f32>::new(Config::tiny(), 0);
    fill_mirror_weights(&net);
    net
}

fn write(path: &Path, tensors: &Named, meta: &BTreeMap<String, String>) {
    let refs: Vec<(&str, &Tensor<f32>)> = tensors.iter().map(|(n, t)| (n.as_str(), t)).collect();
    write_safetensors(path, &refs, meta).unwrap();
}

/// The mirror's reference with the `model.*` weights added.
fn complete_reference(path: &Path, perturb_d0: bool) {
    let (mut tensors, meta) = mirror_reference();
    for (name, t) in formula_network().state_dict() {
        tensors.push((format!("model.{name}"), t));
    }
    if perturb_d0 {
        let (_, d0) = tensors.iter_mut().find(|(n, _)| n == "d0").unwrap();
        let w = d0.shape()[3];
        let mut data = d0.data().to_vec();
        data[2 * w + 7] -= 1.0;
        *d0 = Tensor::new(d0.shape(), data);
    }
    write(path, &tensors, &meta);
}

fn verify(args: &[&std::ffi::OsStr]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_dmio"))
        .arg("verify")
        .args(args)
        .output()
        .unwrap()
}

fn text(out: &Output) -> String {
    String::from_utf8_lossy(&out.stdout).to_string() + &String::from_utf8_lossy(&out.stderr)
}

#[test]
fn the_mirror_reference_verifies_in_f32_and_f64() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("ref.safetensors");
    complete_reference(&path, false);
    for extra in [None, Some("--f64")] {
        let mut args = vec![std::ffi::OsStr::new("--reference"), path.as_os_str()];
        args.extend(extra.map(std::ffi::OsStr::new));
        let out = verify(&args);
        assert!(out.status.success(), "{extra:?}: {}", text(&out));
        let t = text(&out);
        assert!(
            t.contains("final") && t.contains("lookup.2") && t.contains(": 0 differ"),
            "{t}"
        );
    }
}

#[test]
fn weights_can_come_from_a_checkpoint() {
    let dir = tempfile::tempdir().unwrap();
    let (tensors, meta) = mirror_reference();
    let reference = dir.path().join("ref.safetensors");
    write(&reference, &tensors, &meta);
    let weights = dir.path().join("w.safetensors");
    formula_network().save(&weights).unwrap();
    let without = verify(&["--reference".as_ref(), reference.as_os_str()]);
    assert_eq!(without.status.code(), Some(2), "{}", text(&without));
    assert!(text(&without).contains("no model.* tensors"));
    let with = verify(&[
        "--reference".as_ref(),
        reference.as_os_str(),
        "--weights".as_ref(),
        weights.as_os_str(),
    ]);
    assert!(with.status.success(), "{}", text(&with));
}

#[test]
fn a_perturbed_tensor_fails_with_its_index_and_a_broken_file_is_bad_input() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("ref.safetensors");
    complete_reference(&path, true);
    let out = verify(&["--reference".as_ref(), path.as_os_str()]);
    assert_eq!(out.status.code(), Some(1), "{}", text(&out));
    let d0_line = text(&out)
        .lines()
        .find(|l| l.starts_with("d0 "))
        .map(str::to_string)
        .unwrap();
    assert!(d0_line.ends_with("[0, 0, 2, 7]"), "{d0_line}");
    assert!(text(&out).contains(": 1 differ"));

    let broken = dir.path().join("broken.safetensors");
    std::fs::write(&broken, &std::fs::read(&path).unwrap()[..1000]).unwrap();
    let out = verify(&["--reference".as_ref(), broken.as_os_str()]);
    assert_eq!(out.status.code(), Some(2), "{}", text(&out));
    assert!(text(&out).contains("broken.safetensors"), "{}", text(&out));
}

//! `dmio verify`'s core (issue 6, item 3) against the PyTorch mirror: a reference written by
//! tests/reference/mirror/make_mirror_fixtures.py (the `tiny` preset in eval mode on a 57×113
//! pair that needs padding, N = 3, every intermediate of src/dmio/trace.rs) matches our f32 and
//! f64 inference, and a perturbed element is found at its index.

use dmio::check::default_fixture_dir;
use dmio::check::mirror_weights::fill_mirror_weights;
use dmio::dmio::model::Dmio;
use dmio::dmio::verify::{verify, Reference};
use dmio::layers::Module;
use dmio::tensor::Tensor;
use std::collections::BTreeMap;

/// The mirror's tolerance (tests/all/mirror.rs): max error relative to the tensor's largest
/// magnitude. f32 rounding through ~60 layers stays near 1e-5; 1e-4 leaves room for the geometry
/// lookup's sampling (worst 8.4e-5 in the training fixture).
const TOL: f64 = 1e-4;

fn reference() -> Reference {
    Reference::read(&default_fixture_dir().join("mirror/verify_tiny.safetensors")).unwrap()
}

/// The splitmix64 formula weights the mirror used (the file stores none).
fn formula_weights(reference: &Reference) -> BTreeMap<String, Tensor<f32>> {
    let net = Dmio::<f32>::new(reference.config.clone(), 0);
    fill_mirror_weights(&net);
    net.state_dict().into_iter().collect()
}

#[test]
fn every_intermediate_matches_the_mirror_in_f32_and_f64() {
    let r = reference();
    assert_eq!(r.iters, 3);
    assert!(r.tensors.len() >= 30, "{} tensors", r.tensors.len());
    let weights = formula_weights(&r);
    let f32_rows = verify(&r, &r.network::<f32>(Some(&weights)).unwrap(), TOL).unwrap();
    let f64_rows = verify(&r, &r.network::<f64>(Some(&weights)).unwrap(), TOL).unwrap();
    for row in f32_rows.iter().chain(&f64_rows) {
        assert!(
            row.first_difference.is_none() && row.max_rel <= TOL,
            "{}: max rel {:.2e} at {:?}",
            row.name,
            row.max_rel,
            row.first_difference
        );
    }
    let names: Vec<&str> = f32_rows.iter().map(|r| r.name.as_str()).collect();
    for expected in [
        "d0",
        "gwc",
        "lookup.2",
        "disp.2",
        "disp_full.0",
        "final",
        "gates.1.q",
    ] {
        assert!(names.contains(&expected), "{expected} not compared");
    }
}

#[test]
fn a_perturbed_element_is_reported_at_its_index() {
    let mut r = reference();
    let weights = formula_weights(&r);
    let (_, d0) = r.tensors.iter_mut().find(|(n, _)| n == "d0").unwrap();
    let [_, _, _, w] = d0.shape().try_into().unwrap();
    let mut data = d0.data().to_vec();
    data[3 * w + 5] += 0.5;
    *d0 = Tensor::new(d0.shape(), data);
    let rows = verify(&r, &r.network::<f32>(Some(&weights)).unwrap(), TOL).unwrap();
    let d0_row = rows.iter().find(|r| r.name == "d0").unwrap();
    assert_eq!(d0_row.first_difference, Some(vec![0, 0, 3, 5]));
    assert!((d0_row.max_abs - 0.5).abs() < 1e-3, "{}", d0_row.max_abs);
    let others_fine = rows
        .iter()
        .filter(|r| r.name != "d0")
        .all(|r| r.first_difference.is_none());
    assert!(others_fine);
}

#[test]
fn unknown_names_and_missing_weights_are_errors() {
    let mut r = reference();
    assert!(
        r.network::<f32>(None).is_err(),
        "no model.* weights in the file"
    );
    let weights = formula_weights(&r);
    r.tensors.push(("dispp.0".into(), Tensor::zeros(&[1])));
    let err = verify(&r, &r.network::<f32>(Some(&weights)).unwrap(), TOL).unwrap_err();
    assert!(err.0.contains("dispp.0"), "{err}");
}

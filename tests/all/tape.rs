//! Behaviour of the tape: accumulation, inference mode, release of saved activations, parameters.

use dmio::autograd::{zero_grad, Param, Tape, Var};
use dmio::tensor::Tensor;
use std::rc::Rc;

fn t(shape: &[usize], data: &[f64]) -> Tensor<f64> {
    Tensor::new(shape, data.to_vec())
}

#[test]
fn a_value_used_twice_receives_the_sum_of_its_gradients() {
    let tape = Tape::new();
    let x = tape.leaf(t(&[3], &[1.0, -2.0, 0.5]));
    // f = Σ (x·x + x)  ⇒  ∂f/∂x = 2x + 1
    let f = x.mul(&x).add(&x).sum_all();
    let grads = f.backward();
    assert_eq!(grads.get(&x).unwrap().data(), &[3.0, -3.0, 2.0]);
}

#[test]
fn gradients_flow_through_a_diamond() {
    let tape = Tape::new();
    let x = tape.leaf(t(&[2], &[2.0, 3.0]));
    let a = x.mul_scalar(3.0);
    let b = x.exp();
    // f = Σ (3x · eˣ)  ⇒  ∂f/∂x = 3eˣ(1 + x)
    let grads = a.mul(&b).sum_all().backward();
    let expected: Vec<f64> = [2.0_f64, 3.0]
        .iter()
        .map(|x| 3.0 * x.exp() * (1.0 + x))
        .collect();
    for (g, e) in grads.get(&x).unwrap().data().iter().zip(&expected) {
        assert!((g - e).abs() <= 1e-12 * e.abs(), "{g} vs {e}");
    }
}

#[test]
fn constants_receive_no_gradient_and_record_nothing() {
    let tape = Tape::new();
    let x = tape.leaf(t(&[2], &[1.0, 2.0]));
    let c = Var::constant(t(&[2], &[5.0, 7.0]));
    let only_constants = c.mul(&c);
    assert!(!only_constants.requires_grad());
    assert_eq!(
        tape.len(),
        1,
        "an op on constants alone must not be recorded"
    );
    let grads = x.mul(&c).sum_all().backward();
    assert_eq!(grads.get(&x).unwrap().data(), &[5.0, 7.0]);
    assert!(grads.get(&c).is_none());
}

#[test]
fn inference_mode_records_nothing() {
    let tape = Tape::<f64>::inference();
    let w = Param::new("w", t(&[2], &[1.0, 2.0]));
    let x = tape.leaf(t(&[2], &[3.0, 4.0]));
    let y = tape.param(&w).mul(&x).exp().sum_all();
    assert!(tape.is_empty());
    assert!(!y.requires_grad());
    assert_eq!(y.value().item(), 3.0_f64.exp() + 8.0_f64.exp());
}

#[test]
fn saved_activations_are_released_by_backward() {
    let tape = Tape::new();
    let x = tape.leaf(t(&[4], &[0.1, 0.2, 0.3, 0.4]));
    let y = x.sigmoid(); // saves its output for the backward
    let saved = Rc::downgrade(&y.shared());
    let loss = y.sum_all();
    drop(y);
    assert!(
        saved.upgrade().is_some(),
        "sigmoid's backward keeps its output until it runs"
    );
    loss.backward();
    assert!(
        saved.upgrade().is_none(),
        "backward must drop what the op saved"
    );
    assert!(tape.is_empty(), "backward consumes the tape");
}

#[test]
fn parameters_accumulate_gradients_until_zero_grad() {
    let w = Param::new("layer.weight", t(&[2], &[1.0, -1.0]));
    for _ in 0..2 {
        let tape = Tape::new();
        let x = Var::constant(t(&[2], &[3.0, 4.0]));
        tape.param(&w).mul(&x).sum_all().backward();
    }
    assert_eq!(w.name(), "layer.weight");
    assert_eq!(
        w.grad().unwrap().data(),
        &[6.0, 8.0],
        "two passes accumulate"
    );
    zero_grad(std::slice::from_ref(&w));
    assert!(w.grad().is_none());
}

#[test]
fn a_frozen_parameter_is_a_constant_until_it_is_unfrozen() {
    let w = Param::new("frozen.weight", t(&[2], &[1.0, -1.0]));
    let v = Param::new("trained.weight", t(&[2], &[0.5, 2.0]));
    w.set_requires_grad(false);
    assert!(!w.requires_grad() && v.requires_grad());
    let tape = Tape::new();
    let x = Var::constant(t(&[2], &[3.0, 4.0]));
    // w·x depends on nothing that wants a gradient: neither the leaf nor the product is recorded.
    let frozen_part = tape.param(&w).mul(&x);
    assert!(!frozen_part.requires_grad());
    assert_eq!(tape.len(), 0);
    // f = Σ v·(w·x)  ⇒  ∂f/∂v = w·x = [3, −4]
    tape.param(&v).mul(&frozen_part).sum_all().backward();
    assert_eq!(v.grad().unwrap().data(), &[3.0, -4.0]);
    assert!(w.grad().is_none());
    w.set_requires_grad(true);
    let tape = Tape::new();
    tape.param(&w).mul(&x).sum_all().backward();
    assert_eq!(w.grad().unwrap().data(), &[3.0, 4.0]);
}

#[test]
fn backward_from_a_non_scalar_takes_a_seed() {
    let tape = Tape::new();
    let x = tape.leaf(t(&[2, 2], &[1.0, 2.0, 3.0, 4.0]));
    let grads = x
        .mul_scalar(2.0)
        .backward_with(t(&[2, 2], &[1.0, 0.0, -1.0, 0.5]));
    assert_eq!(grads.get(&x).unwrap().data(), &[2.0, 0.0, -2.0, 1.0]);
}

#[test]
#[should_panic(expected = "already consumed")]
fn backward_twice_panics() {
    let tape = Tape::new();
    let x = tape.leaf(t(&[1], &[1.0]));
    let y = x.exp().sum_all();
    y.backward();
    y.backward();
}

#[test]
#[should_panic(expected = "different tapes")]
fn mixing_tapes_panics() {
    let (a, b) = (Tape::new(), Tape::new());
    let x = a.leaf(t(&[1], &[1.0]));
    let y = b.leaf(t(&[1], &[2.0]));
    let _ = x.add(&y);
}

#[test]
#[should_panic(expected = "matmul: shapes [2, 3] and [2, 3] have inner dimensions 3 and 2")]
fn shape_errors_name_the_op_and_both_shapes() {
    let x = Var::constant(Tensor::<f64>::zeros(&[2, 3]));
    let _ = x.matmul(&x);
}

#[test]
fn user_data_of_the_wrong_length_is_an_error_not_a_panic() {
    let err = Tensor::<f32>::try_new(&[2, 3], vec![0.0; 5]).unwrap_err();
    assert!(
        err.to_string().contains("[2, 3] needs 6 elements but 5"),
        "{err}"
    );
}

#[test]
fn a_corrupt_safetensors_file_is_an_error_naming_the_file() {
    let path =
        std::env::temp_dir().join(format!("dmio-corrupt-{}.safetensors", std::process::id()));
    std::fs::write(&path, b"not a safetensors file").unwrap();
    let file = dmio::tensor::io::SafetensorsFile::open(&path).unwrap();
    let err = file.tensor::<f32>("x").unwrap_err();
    std::fs::remove_file(&path).unwrap();
    assert!(err.to_string().contains("dmio-corrupt"), "{err}");
}

#[test]
fn safetensors_round_trip_is_bit_exact_and_deterministic() {
    use dmio::tensor::io::{write_safetensors, SafetensorsFile};
    let dir = std::env::temp_dir().join(format!("dmio-io-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let (a, b) = (
        Tensor::<f32>::from_fn(&[2, 3], |i| i as f32 / 7.0),
        Tensor::<f32>::scalar(-0.0),
    );
    let meta = [
        ("format".to_string(), "pt".to_string()),
        ("b".into(), "2".into()),
    ]
    .into_iter()
    .collect();
    let (p, q) = (dir.join("x.safetensors"), dir.join("y.safetensors"));
    write_safetensors(&p, &[("w", &a), ("a.b", &b)], &meta).unwrap();
    write_safetensors(&q, &[("a.b", &b), ("w", &a)], &meta).unwrap();
    assert_eq!(
        std::fs::read(&p).unwrap(),
        std::fs::read(&q).unwrap(),
        "order of arguments must not matter"
    );
    let file = SafetensorsFile::open(&p).unwrap();
    let back = file.tensor::<f32>("w").unwrap();
    assert_eq!(back.shape(), a.shape());
    assert!(back
        .data()
        .iter()
        .zip(a.data())
        .all(|(x, y)| x.to_bits() == y.to_bits()));
    assert_eq!(
        file.tensor::<f32>("a.b").unwrap().item().to_bits(),
        (-0.0f32).to_bits()
    );
    assert_eq!(file.metadata().unwrap(), meta);
    let err = file.tensor::<f64>("w").unwrap_err();
    assert!(err.to_string().contains("expected f64"), "{err}");
    let leftovers: Vec<_> = std::fs::read_dir(&dir)
        .unwrap()
        .filter_map(|e| e.ok())
        .filter(|e| e.file_name().to_string_lossy().contains(".tmp-"))
        .collect();
    assert!(leftovers.is_empty(), "temporary files left behind");
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn writing_into_a_missing_directory_is_an_error_and_leaves_nothing() {
    let path = std::env::temp_dir()
        .join("dmio-no-such-dir-xyz")
        .join("w.safetensors");
    let err =
        dmio::tensor::io::write_safetensors::<f32>(&path, &[], &Default::default()).unwrap_err();
    assert!(err.to_string().contains("dmio-no-such-dir-xyz"), "{err}");
    assert!(!path.exists());
}

//! AdamW + global-norm clipping + one-cycle schedule against PyTorch's trajectory
//! (`tests/reference/optim_reference.py`): 20 steps from the same weights and raw gradients.
//! Tolerance: parameters within 1e-6 of the largest magnitude at every step; learning rates
//! within 1e-12 relative (both sides compute them in f64).

use dmio::autograd::{zero_grad, Param, Tape, Var};
use dmio::check::default_fixture_dir;
use dmio::check::fixtures::relative_error;
use dmio::layers::optim::{clip_grad_norm, clip_grad_value, AdamW, AdamWConfig};
use dmio::layers::schedule::OneCycle;
use dmio::tensor::io::SafetensorsFile;
use dmio::tensor::Tensor;

/// Makes `grad` the accumulated gradient of `param`, through the tape: ∂(Σ p·g)/∂p = g.
fn set_grad(param: &Param<f32>, grad: Tensor<f32>) {
    param.zero_grad();
    let tape = Tape::new();
    tape.param(param)
        .mul(&Var::constant(grad))
        .sum_all()
        .backward();
}

#[test]
fn adamw_with_clipping_and_one_cycle_follows_torch() {
    let file =
        SafetensorsFile::open(default_fixture_dir().join("optim/adamw_trajectory.safetensors"))
            .unwrap();
    let names = ["w0", "w1"];
    let params: Vec<Param<f32>> = names
        .iter()
        .map(|n| Param::new(*n, file.tensor(n).unwrap()))
        .collect();
    let mut adamw = AdamW::new(params.clone(), AdamWConfig::default());
    let schedule = OneCycle {
        max_lr: 2e-4,
        total_steps: 250,
        pct_start: 0.01,
    };
    let torch_lrs = file.tensor::<f64>("lr").unwrap();
    let mut worst = 0.0_f64;
    for (step, &torch_lr) in torch_lrs.data().iter().enumerate() {
        for (p, n) in params.iter().zip(names) {
            set_grad(p, file.tensor(&format!("grad.{step}.{n}")).unwrap());
        }
        clip_grad_norm(&params, 1.0);
        let lr = schedule.lr(step as u64);
        assert!(
            (lr - torch_lr).abs() <= 1e-12 * torch_lr,
            "step {step}: lr {lr} vs torch {torch_lr}"
        );
        adamw.step(lr);
        for (p, n) in params.iter().zip(names) {
            let expected = file.tensor::<f32>(&format!("after.{step}.{n}")).unwrap();
            let err = relative_error(&p.value(), &expected);
            assert!(err <= 1e-6, "step {step}, {n}: error {err:.3e} vs torch");
            worst = worst.max(err);
        }
    }
    println!("worst relative parameter error over 20 steps: {worst:.3e}");
}

#[test]
fn igev_schedule_matches_the_spec_formula() {
    let s = OneCycle::igev(200_000);
    let (t, e1) = (200_100.0, 0.01 * 200_100.0 - 1.0);
    assert_eq!(s.lr(0), 8e-6);
    let n = 1000.0;
    assert!((s.lr(1000) - (8e-6 + (2e-4 - 8e-6) * n / e1)).abs() < 1e-18);
    let n = 150_000.0;
    let expected = 2e-4 + (8e-10 - 2e-4) * (n - e1) / (t - 1.0 - e1);
    assert!((s.lr(150_000) - expected).abs() < 1e-18);
    assert!((s.lr(200_099) - 8e-10).abs() < 1e-20);
}

#[test]
fn clipping_by_norm_and_by_value() {
    let p = Param::new("p", Tensor::<f64>::zeros(&[2]));
    set_grad_f64(&p, &[3.0, 4.0]);
    let norm = clip_grad_norm(std::slice::from_ref(&p), 1.0);
    assert_eq!(norm, 5.0);
    let g = p.grad().unwrap();
    assert!((g.data()[0] - 3.0 / (5.0 + 1e-6)).abs() < 1e-15);
    set_grad_f64(&p, &[-3.0, 0.25]);
    clip_grad_value(std::slice::from_ref(&p), 1.0);
    assert_eq!(p.grad().unwrap().data(), &[-1.0, 0.25]);
    zero_grad(std::slice::from_ref(&p));
    assert_eq!(
        clip_grad_norm(std::slice::from_ref(&p), 1.0),
        0.0,
        "no gradients: norm 0, nothing changes"
    );
}

fn set_grad_f64(param: &Param<f64>, grad: &[f64]) {
    param.zero_grad();
    let tape = Tape::new();
    let g = Var::constant(Tensor::new(param.value().shape(), grad.to_vec()));
    tape.param(param).mul(&g).sum_all().backward();
}

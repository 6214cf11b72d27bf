//! The recurrent modules (`check::layer_cases::recurrent`): ConvGRU (spec §12.4), T-GRU (§12.6,
//! Eq. (16)) and the time encoder (§13), each against finite differences (inputs and
//! parameters), against the torch module with the same weights, and on 1 and 2 threads; plus the
//! sinusoid against its formula, the zero-initialised time path, and IGEV's parameter shapes.

use dmio::autograd::{Tape, Var};
use dmio::layers::gru::{ConvGru, GateBiases};
use dmio::layers::time_encoder::{sinusoidal_embedding, TimeEncoder};
use dmio::layers::{Init, Module};
use dmio::tensor::random::{normal, rng, uniform};
use dmio::tensor::Tensor;

layer_case_tests!(dmio::check::layer_cases::recurrent::cases;
    conv_gru_one_input, conv_gru_two_inputs, t_gru, time_encoder, time_encoder_t_gru,
);

/// The embedding of `s = 1000 t` written out from spec §13 independently of the library:
/// frequencies as powers `10000^(−k/(half−1))`, sines in the first half, cosines in the second.
fn expected_embedding(t: f64, dim: usize) -> Vec<f64> {
    let half = dim / 2;
    let s = 1000.0 * t;
    let omega = |k: usize| 10000f64.powf(-(k as f64) / (half as f64 - 1.0));
    let sines = (0..half).map(|k| (s * omega(k)).sin());
    let cosines = (0..half).map(|k| (s * omega(k)).cos());
    sines.chain(cosines).collect()
}

/// Tolerance 1e-11 absolute: arguments reach 1000 rad, where the two ways of forming `ω_k`
/// (`exp` of a product vs. `powf`) may differ by a few ulps of the argument (~1e-13 each).
#[test]
fn sinusoid_matches_its_formula() {
    for dim in [4, 8, 128] {
        let t = [0.0, 0.3, 0.85, 1.0, 0.0123];
        let e = sinusoidal_embedding::<f64>(&t, dim);
        assert_eq!(e.shape(), [t.len(), dim]);
        for (b, &tb) in t.iter().enumerate() {
            let want = expected_embedding(tb, dim);
            let got = &e.data()[b * dim..(b + 1) * dim];
            for (j, (g, w)) in got.iter().zip(&want).enumerate() {
                assert!(
                    (g - w).abs() <= 1e-11,
                    "dim {dim}, t = {tb}, element {j}: ours {g}, formula {w}"
                );
            }
        }
    }
    // The first frequency is 1 and the last 1/10000: at t = 0.3 (s = 300) the first sine is
    // sin(300) and the last cosine cos(0.03).
    let e = sinusoidal_embedding::<f64>(&[0.3], 128);
    assert!((e.data()[0] - 300f64.sin()).abs() <= 1e-12);
    assert!((e.data()[127] - 0.03f64.cos()).abs() <= 1e-12);
}

#[test]
fn sinusoid_at_time_zero_is_sines_zero_cosines_one() {
    for e in [
        sinusoidal_embedding::<f64>(&[0.0, 0.0], 128),
        sinusoidal_embedding::<f32>(&[0.0, 0.0], 128).cast(),
    ] {
        for row in e.data().chunks(128) {
            assert!(
                row[..64].iter().all(|&v| v == 0.0),
                "sines at t = 0: {:?}",
                &row[..64]
            );
            assert!(
                row[64..].iter().all(|&v| v == 1.0),
                "cosines at t = 0: {:?}",
                &row[64..]
            );
        }
    }
}

/// The output and the gradients of `h`, `x`, `cz`, `cr`, `cq` of one GRU step, as f32 bits.
fn gru_bits(
    gru: &ConvGru<f32>,
    values: &[Tensor<f32>],
    t_e: Option<&TimeEncoder<f32>>,
) -> Vec<Vec<u32>> {
    let tape = Tape::new();
    let xs: Vec<Var<f32>> = values.iter().map(|v| tape.leaf(v.clone())).collect();
    let c = GateBiases {
        cz: &xs[2],
        cr: &xs[3],
        cq: &xs[4],
    };
    let time = t_e.map(|enc| enc.forward(&tape, &[0.3, 0.85]));
    let out = gru.forward(&tape, &xs[0], &[&xs[1]], c, time.as_ref());
    let bits = |t: &Tensor<f32>| t.data().iter().map(|v| v.to_bits()).collect::<Vec<u32>>();
    let mut all = vec![bits(out.value())];
    let grads = out.backward_with(normal(out.shape(), &mut rng(3)));
    all.extend(
        xs.iter()
            .map(|x| bits(grads.get(x).expect("every input receives a gradient"))),
    );
    all
}

#[test]
fn zero_initialised_time_encoder_leaves_the_gru_unchanged() {
    let init = Init::new(11);
    let encoder = TimeEncoder::<f32>::new(&init.sub("time_encoder"), 6, 16, true);
    let gru = ConvGru::<f32>::new(&init.sub("gru04"), 6, 4);

    let t_e = encoder.forward(&Tape::inference(), &[0.3, 0.85]);
    assert_eq!(t_e.shape(), [2, 6]);
    assert!(
        t_e.value().data().iter().all(|&v| v == 0.0),
        "t_e = {:?}",
        t_e.value().data()
    );
    // mlp.0 is not zero: the zero comes from mlp.2 alone.
    assert!(encoder.mlp0.weight.value().data().iter().any(|&v| v != 0.0));

    let mut r = rng(12);
    let shapes: [&[usize]; 5] = [
        &[2, 6, 3, 4],
        &[2, 4, 3, 4],
        &[2, 6, 3, 4],
        &[2, 6, 3, 4],
        &[2, 6, 3, 4],
    ];
    let values: Vec<Tensor<f32>> = shapes
        .iter()
        .map(|s| uniform(s, -2.0, 2.0, &mut r))
        .collect();
    let plain = gru_bits(&gru, &values, None);
    let timed = gru_bits(&gru, &values, Some(&encoder));
    assert!(
        plain == timed,
        "T-GRU with t_e = 0 differs from the plain ConvGRU"
    );

    // A non-zero t_e must change the output (so the comparison above can fail).
    let encoder = TimeEncoder::<f32>::new(&init.sub("time_encoder"), 6, 16, false);
    assert!(gru_bits(&gru, &values, Some(&encoder))[0] != plain[0]);
}

/// §20.5: `update_block.gru08` is IGEV's `ConvGRU(128, 256)` (hidden 128; inputs pool2x(h04) and
/// interp(h16), 128 channels each), so every conv weight is `[128, 384, 3, 3]`.
#[test]
fn igev_gru08_names_and_shapes() {
    let gru = ConvGru::<f32>::new(&Init::new(0).sub("update_block").sub("gru08"), 128, 256);
    let got: Vec<(String, Vec<usize>)> = gru
        .parameters()
        .iter()
        .map(|p| (p.name().to_string(), p.value().shape().to_vec()))
        .collect();
    let mut want = Vec::new();
    for conv in ["convz", "convr", "convq"] {
        want.push((
            format!("update_block.gru08.{conv}.weight"),
            vec![128, 384, 3, 3],
        ));
        want.push((format!("update_block.gru08.{conv}.bias"), vec![128]));
    }
    assert_eq!(got, want);
    assert_eq!(gru.parameter_count(), 3 * (128 * 384 * 9 + 128));
}

/// §20.6: the time encoder's names and shapes at the model's widths (128, 512).
#[test]
fn time_encoder_names_and_shapes() {
    let enc = TimeEncoder::<f32>::new(
        &Init::new(0).sub("update_block").sub("time_encoder"),
        128,
        512,
        true,
    );
    let got: Vec<(String, Vec<usize>)> = enc
        .parameters()
        .iter()
        .map(|p| (p.name().to_string(), p.value().shape().to_vec()))
        .collect();
    let name = |s: &str| format!("update_block.time_encoder.{s}");
    let want = vec![
        (name("mlp.0.weight"), vec![512, 128]),
        (name("mlp.0.bias"), vec![512]),
        (name("mlp.2.weight"), vec![128, 512]),
        (name("mlp.2.bias"), vec![128]),
    ];
    assert_eq!(got, want);
    assert_eq!(enc.parameter_count(), 131_712);
}

//! The combined geometry encoding volume and its lookup (spec §11) against the spec's
//! weight-independent checks (§21 (i)), hand-computed tables, and finite differences.

use dmio::autograd::{Tape, Var};
use dmio::check::cases::{Domain, Input, OpCase};
use dmio::check::gradcheck::{gradcheck, GRADCHECK_TOLERANCE};
use dmio::dmio::geometry::GeometryVolume;
use dmio::tensor::random::{normal, rng};
use dmio::tensor::Tensor;

const B: usize = 1;
const C: usize = 6;
const H: usize = 2;
const W: usize = 12;

/// Spec §21 (i): with `f_l(x) = f_r(x − m)`, the level-0 correlation tap `i = 0` (channel 76) at
/// `δ = m` is `‖f_l(x)‖²`, and at `δ = m + 0.25` it interpolates `0.75·A0[x − m] + 0.25·A0[x − m − 1]`.
#[test]
fn correlation_taps_find_a_shifted_copy() {
    let shift = 3;
    let mut r = rng(1);
    let fr = normal::<f64>(&[B, C, H, W], &mut r);
    let fl = Tensor::from_fn(&[B, C, H, W], |i| {
        let x = i % W;
        if x >= shift {
            fr.data()[i - shift]
        } else {
            0.5
        }
    });
    let cost = Tensor::zeros(&[B, 8, 8, H, W]);
    let (l, rt) = (Var::constant(fl.clone()), Var::constant(fr.clone()));
    let volume = GeometryVolume::new(&Var::constant(cost), &l, &rt);
    assert_eq!(volume.channels(), 162);
    let at = |d: f64| {
        volume
            .lookup(&Tensor::full(&[B, 1, H, W], d))
            .value()
            .clone()
    };
    let dot = |y: usize, x: usize, x2: usize| -> f64 {
        (0..C)
            .map(|c| fl.data()[(c * H + y) * W + x] * fr.data()[(c * H + y) * W + x2])
            .sum()
    };
    let (exact, between) = (at(shift as f64), at(shift as f64 + 0.25));
    let tap0 = |t: &Tensor<f64>, y: usize, x: usize| t.data()[(76 * H + y) * W + x];
    for y in 0..H {
        for x in shift + 1..W {
            let norm2: f64 = (0..C).map(|c| fl.data()[(c * H + y) * W + x].powi(2)).sum();
            assert!((tap0(&exact, y, x) - norm2).abs() < 1e-12, "y {y} x {x}");
            let expected = 0.75 * dot(y, x, x - shift) + 0.25 * dot(y, x, x - shift - 1);
            assert!(
                (tap0(&between, y, x) - expected).abs() < 1e-12,
                "y {y} x {x}"
            );
        }
    }
}

/// A geometry table `C_G[c, d] = 100c + d` at every pixel: level-0 taps read `100c + δ + i` inside
/// the table and 0 outside it; level 1 (pairs averaged: `100c + 2j + 0.5`) read at `δ/2 + i`.
#[test]
fn geometry_taps_read_the_disparity_axis_at_both_levels() {
    let (g, d) = (2, 10);
    let cost = Tensor::from_fn(&[B, g, d, H, W], |i| {
        let c = i / (d * H * W);
        let dd = (i / (H * W)) % d;
        (100 * c + dd) as f64
    });
    let zeros = Var::constant(Tensor::zeros(&[B, C, H, W]));
    let volume = GeometryVolume::new(&Var::constant(cost), &zeros, &zeros);
    assert_eq!(volume.channels(), 2 * 9 * 3);
    let delta = 5.5;
    let out = volume.lookup(&Tensor::full(&[B, 1, H, W], delta));
    let value = |ch: usize| out.value().data()[ch * H * W + 7];
    let level1 = 9 * g + 9; // level 0: 9g geometry + 9 correlation channels
    for c in 0..g {
        for i in -4_i32..=4 {
            let p = delta + i as f64;
            let expected = if p <= (d - 1) as f64 {
                100.0 * c as f64 + p
            } else {
                // between the last entry and the zero beyond it
                let frac = p - (d - 1) as f64;
                (1.0 - frac) * (100 * c + d - 1) as f64
            };
            let ch = 9 * c + (i + 4) as usize;
            assert!((value(ch) - expected).abs() < 1e-12, "level 0 c {c} i {i}");
            let q = delta / 2.0 + i as f64;
            let j_max = (d / 2 - 1) as f64;
            let table = |j: f64| 100.0 * c as f64 + 2.0 * j + 0.5;
            let expected1 = if q < -1.0 || q > j_max + 1.0 {
                0.0
            } else if q < 0.0 {
                (1.0 + q) * table(0.0)
            } else if q > j_max {
                (1.0 - (q - j_max)) * table(j_max)
            } else {
                table(q)
            };
            assert!(
                (value(level1 + ch) - expected1).abs() < 1e-12,
                "level 1 c {c} i {i}: {q}"
            );
        }
    }
}

/// Gradients reach the geometry volume and both descriptor maps (the disparity is data),
/// checked by central differences in f64 (tolerance as for op cases, 1e-7) at a disparity map
/// that keeps every tap away from the sampler's kinks at integer coordinates.
#[test]
fn lookup_gradients_match_finite_differences() {
    let (g, d, h, w, c) = (2, 6, 2, 5, 3);
    let disp = Tensor::from_fn(&[1, 1, h, w], |i| 0.3 + 0.37 * i as f64 % 4.1);
    let case = OpCase::<f64> {
        name: "geometry_lookup",
        inputs: vec![
            Input {
                shape: vec![1, g, d, h, w],
                domain: Domain::Any,
            },
            Input {
                shape: vec![1, c, h, w],
                domain: Domain::Any,
            },
            Input {
                shape: vec![1, c, h, w],
                domain: Domain::Any,
            },
        ],
        build: Box::new(move |x| GeometryVolume::new(&x[0], &x[1], &x[2]).lookup(&disp)),
    };
    for seed in [1, 2] {
        let result = gradcheck(&case, seed);
        assert!(
            result.max_error <= GRADCHECK_TOLERANCE,
            "seed {seed}: {:.3e}",
            result.max_error
        );
    }
    // And the volume does receive a gradient on a recording tape.
    let tape = Tape::new();
    let cost = tape.leaf(Tensor::ones(&[1, g, d, h, w]));
    let f = tape.leaf(Tensor::ones(&[1, c, h, w]));
    let out = GeometryVolume::new(&cost, &f, &f).lookup(&Tensor::full(&[1, 1, h, w], 1.5));
    assert!(out.sum_all().backward().get(&cost).is_some());
}

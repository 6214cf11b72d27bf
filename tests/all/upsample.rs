//! Context upsampling (spec §14.1) against the spec's check §21 (iii) and a hand-computed pixel.

use dmio::autograd::{Tape, Var};
use dmio::dmio::upsample::context_upsample;
use dmio::tensor::random::{normal, rng};
use dmio::tensor::Tensor;

fn softmax_weights(b: usize, h: usize, w: usize, seed: u64) -> Var<f64> {
    let logits = normal::<f64>(&[b, 9, h, w], &mut rng(seed));
    Tape::inference().leaf(logits).softmax(1)
}

/// §21 (iii): a constant map `c` comes back as `c` (the weights sum to 1) everywhere except the
/// outer 4-pixel border, where zero-padded taps lower it.
#[test]
fn a_constant_map_is_reproduced_inside_the_border() {
    let (h, w, c) = (3, 5, 7.5);
    let disp = Var::constant(Tensor::full(&[2, 1, h, w], c));
    let out = context_upsample(&disp, &softmax_weights(2, 4 * h, 4 * w, 3));
    let (oh, ow) = (4 * h, 4 * w);
    for (i, &v) in out.value().data().iter().enumerate() {
        let (y, x) = ((i / ow) % oh, i % ow);
        let border = y < 4 || x < 4 || y >= oh - 4 || x >= ow - 4;
        if border {
            assert!(v < c + 1e-12, "border pixel ({y}, {x}) = {v}");
        } else {
            assert!((v - c).abs() < 1e-12, "inner pixel ({y}, {x}) = {v}");
        }
    }
}

/// One pixel by hand: `(Y, X) = (5, 9)` reads the neighbourhood of low-res `(1, 2)`.
#[test]
fn each_output_pixel_weighs_the_neighbourhood_of_its_low_res_pixel() {
    let (h, w) = (3, 4);
    let disp = Tensor::from_fn(&[1, 1, h, w], |i| (i * i) as f64 + 1.0);
    let weights = softmax_weights(1, 4 * h, 4 * w, 4);
    let out = context_upsample(&Var::constant(disp.clone()), &weights);
    let (yy, xx) = (5, 9);
    let mut expected = 0.0;
    for k in 0..9 {
        let (dy, dx) = (k as i64 / 3 - 1, k as i64 % 3 - 1);
        let (y, x) = (1 + dy, 2 + dx);
        let u = if y < 0 || x < 0 || y >= h as i64 || x >= w as i64 {
            0.0
        } else {
            disp.data()[y as usize * w + x as usize]
        };
        expected += weights.value().data()[(k * 4 * h + yy) * 4 * w + xx] * u;
    }
    let got = out.value().data()[yy * 4 * w + xx];
    assert!((got - expected).abs() < 1e-12, "{got} vs {expected}");
}

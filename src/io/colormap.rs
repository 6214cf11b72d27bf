//! A perceptual colour map for looking at disparity maps: Google's Turbo (Anton Mikhailov, 2019,
//! <https://ai.googleblog.com/2019/08/turbo-improved-rainbow-colormap-for.html>), through the
//! fifth-degree polynomial fit by Ruofei Du published with it (GLSL gist linked from the post,
//! Apache-2.0; the coefficients below are that fit's, evaluated here by Horner's rule).
//! Low disparities (far) are dark blue, high ones (near) dark red.

use super::image::write_rgb_png;
use super::IoError;
use crate::tensor::Tensor;
use std::path::Path;

/// Coefficients `c0..c5` of `r(x)`, `g(x)`, `b(x)` in powers of `x`.
const TURBO: [[f64; 6]; 3] = [
    [
        0.13572138,
        4.61539260,
        -42.66032258,
        132.13108234,
        -152.94239396,
        59.28637943,
    ],
    [
        0.09140261,
        2.19418839,
        4.84296658,
        -14.18503333,
        4.27729857,
        2.82956604,
    ],
    [
        0.10667330,
        12.64194608,
        -60.58204836,
        110.36276771,
        -89.90310912,
        27.34824973,
    ],
];

/// Turbo at `x ∈ [0, 1]` (clamped) as 8-bit RGB.
pub fn turbo(x: f64) -> [u8; 3] {
    let x = x.clamp(0.0, 1.0);
    TURBO.map(|c| {
        let v = c.iter().rev().fold(0.0, |acc, &k| acc * x + k);
        (v.clamp(0.0, 1.0) * 255.0).round() as u8
    })
}

/// The range `(lo, hi)` of the finite values of `disp` (`(0, 1)` if there are none; `hi > lo`).
pub fn value_range(disp: &Tensor<f32>) -> (f32, f32) {
    let finite = disp.data().iter().copied().filter(|v| v.is_finite());
    let (lo, hi) = finite.fold((f32::INFINITY, f32::NEG_INFINITY), |(lo, hi), v| {
        (lo.min(v), hi.max(v))
    });
    match (lo.is_finite(), hi > lo) {
        (false, _) => (0.0, 1.0),
        (true, false) => (lo, lo + 1.0),
        (true, true) => (lo, hi),
    }
}

/// The map `[.., H, W]` coloured with [`turbo`] over `range` (`lo` → 0, `hi` → 1); non-finite
/// values are black. Returns RGB bytes, row-major.
pub fn colorize(disp: &Tensor<f32>, range: (f32, f32)) -> Vec<u8> {
    let (lo, hi) = (f64::from(range.0), f64::from(range.1));
    disp.data()
        .iter()
        .flat_map(|&v| match v.is_finite() {
            true => turbo((f64::from(v) - lo) / (hi - lo)),
            false => [0, 0, 0],
        })
        .collect()
}

/// Writes the colour-mapped map as an RGB PNG over its own [`value_range`], atomically; returns
/// the range used.
pub fn write_color_png(path: &Path, disp: &Tensor<f32>) -> Result<(f32, f32), IoError> {
    let shape = disp.shape();
    let (h, w) = (shape[shape.len() - 2], shape[shape.len() - 1]);
    assert_eq!(disp.len(), h * w, "write_color_png: one map, got {shape:?}");
    let range = value_range(disp);
    write_rgb_png(path, w, h, &colorize(disp, range))?;
    Ok(range)
}

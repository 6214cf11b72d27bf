//! Colour jitter as torchvision's `ColorJitter` applies it to PIL images (spec §18.3 step 1):
//! brightness, contrast, saturation and hue, in a uniformly random order, each result clamped to
//! `[0, 255]`.
//!
//! With `gray = 0.299 R + 0.587 G + 0.114 B` (PIL's "L" weights):
//! - brightness `β`: `out = β·in` (PIL blends with black);
//! - contrast `κ`: `out = m + κ·(in − m)` with `m` the mean grey over the whole picture, rounded
//!   to an integer (PIL `ImageEnhance.Contrast`);
//! - saturation `σ`: `out = gray + σ·(in − gray)` per pixel (PIL `ImageEnhance.Color`);
//! - hue `η`: in HSV, `h ← (h + η) mod 1`.
//!
//! Our images are `f32`, so unlike PIL we do not truncate to 8 bits after each operation, the
//! grey values are not rounded before averaging and the hue shift is not quantised to 1/255.

use crate::tensor::Tensor;
use rand::seq::SliceRandom;
use rand::Rng;
use rand_chacha::ChaCha8Rng;

/// The reference code's hue bounds are written `0.5/3.14` and `0.3/3.14` (spec §18.3): 3.14 on
/// purpose, not π.
#[allow(clippy::approx_constant)]
const CODE_PI: f32 = 3.14;

/// The ranges the four factors are drawn from (uniform, `[lo, hi)`).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ColorJitter {
    /// Range of the brightness factor `β`.
    pub brightness: (f32, f32),
    /// Range of the contrast factor `κ`.
    pub contrast: (f32, f32),
    /// Range of the saturation factor `σ`.
    pub saturation: (f32, f32),
    /// Hue shift as a fraction of the hue circle.
    pub hue: (f32, f32),
}

/// One of the four operations.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum JitterOp {
    /// `out = β·in`.
    Brightness,
    /// `out = m + κ·(in − m)`, `m` the rounded mean grey of the picture.
    Contrast,
    /// `out = gray + σ·(in − gray)` per pixel.
    Saturation,
    /// The hue rotated by `η` turns in HSV.
    Hue,
}

/// One drawn parameter set: the order of the operations and their factors.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct JitterDraw {
    /// The order in which the four operations run (a uniform permutation).
    pub order: [JitterOp; 4],
    /// The brightness factor `β` (1: no change).
    pub brightness: f32,
    /// The contrast factor `κ` (1: no change).
    pub contrast: f32,
    /// The saturation factor `σ` (1: no change).
    pub saturation: f32,
    /// The hue shift `η` in turns of the hue circle (0: no change).
    pub hue: f32,
}

impl ColorJitter {
    /// The dense (Scene Flow) augmentor's jitter, spec §18.3: brightness and contrast
    /// `[0.6, 1.4]`, saturation `[0, 1.4]`, hue `±0.5/3.14`.
    pub fn dense() -> Self {
        Self {
            brightness: (0.6, 1.4),
            contrast: (0.6, 1.4),
            saturation: (0.0, 1.4),
            hue: (-0.5 / CODE_PI, 0.5 / CODE_PI),
        }
    }

    /// The sparse (KITTI) augmentor's jitter, spec §18.3: brightness and contrast `[0.7, 1.3]`,
    /// saturation `[0, 1.4]`, hue `±0.3/3.14`.
    pub fn sparse() -> Self {
        Self {
            brightness: (0.7, 1.3),
            contrast: (0.7, 1.3),
            saturation: (0.0, 1.4),
            hue: (-0.3 / CODE_PI, 0.3 / CODE_PI),
        }
    }

    /// The identity (every factor 1, no hue shift).
    pub fn identity() -> Self {
        Self {
            brightness: (1.0, 1.0),
            contrast: (1.0, 1.0),
            saturation: (1.0, 1.0),
            hue: (0.0, 0.0),
        }
    }

    /// Draws an order (a uniform permutation) and then the four factors, in torchvision's order.
    pub fn draw(&self, rng: &mut ChaCha8Rng) -> JitterDraw {
        let mut order = [
            JitterOp::Brightness,
            JitterOp::Contrast,
            JitterOp::Saturation,
            JitterOp::Hue,
        ];
        order.shuffle(rng);
        let mut u = |(lo, hi): (f32, f32)| if hi > lo { rng.gen_range(lo..hi) } else { lo };
        JitterDraw {
            order,
            brightness: u(self.brightness),
            contrast: u(self.contrast),
            saturation: u(self.saturation),
            hue: u(self.hue),
        }
    }
}

impl JitterDraw {
    /// Jitters `images` (each `[3, H, W]`) as one picture: the contrast mean is taken over all of
    /// them together (IGEV's symmetric mode stacks left and right vertically).
    pub fn apply(&self, images: &mut [&mut Tensor<f32>]) {
        for img in images.iter() {
            assert!(
                img.ndim() == 3 && img.shape()[0] == 3,
                "color_jitter: expected an image [3, H, W], got {:?}",
                img.shape()
            );
        }
        for op in self.order {
            // A factor of exactly 1 (or a zero hue shift) is skipped, so the identity is exact.
            let identity = match op {
                JitterOp::Brightness => self.brightness == 1.0,
                JitterOp::Contrast => self.contrast == 1.0,
                JitterOp::Saturation => self.saturation == 1.0,
                JitterOp::Hue => self.hue == 0.0,
            };
            if identity {
                continue;
            }
            match op {
                JitterOp::Brightness => {
                    let b = self.brightness;
                    for img in images.iter_mut() {
                        img.data_mut()
                            .iter_mut()
                            .for_each(|v| *v = (*v * b).clamp(0.0, 255.0));
                    }
                }
                JitterOp::Contrast => {
                    let mean = mean_gray(images);
                    let k = self.contrast;
                    for img in images.iter_mut() {
                        img.data_mut()
                            .iter_mut()
                            .for_each(|v| *v = (mean + k * (*v - mean)).clamp(0.0, 255.0));
                    }
                }
                JitterOp::Saturation => {
                    let s = self.saturation;
                    for img in images.iter_mut() {
                        per_pixel(img, |rgb| {
                            let g = gray(rgb);
                            rgb.map(|v| (g + s * (v - g)).clamp(0.0, 255.0))
                        });
                    }
                }
                JitterOp::Hue => {
                    let shift = self.hue;
                    for img in images.iter_mut() {
                        per_pixel(img, |rgb| shift_hue(rgb, shift));
                    }
                }
            }
        }
    }
}

/// PIL's "L" conversion weights.
fn gray([r, g, b]: [f32; 3]) -> f32 {
    0.299 * r + 0.587 * g + 0.114 * b
}

/// The mean grey value over all images, rounded to an integer as PIL does
/// (`int(mean + 0.5)`); summed in `f64` in a fixed order.
fn mean_gray(images: &[&mut Tensor<f32>]) -> f32 {
    let (mut sum, mut count) = (0f64, 0usize);
    for img in images {
        let plane = img.shape()[1] * img.shape()[2];
        let d = img.data();
        for i in 0..plane {
            sum += f64::from(gray([d[i], d[plane + i], d[2 * plane + i]]));
        }
        count += plane;
    }
    (sum / count.max(1) as f64 + 0.5).floor() as f32
}

/// Replaces every pixel of a planar `[3, H, W]` image by `f(rgb)`.
fn per_pixel(img: &mut Tensor<f32>, f: impl Fn([f32; 3]) -> [f32; 3]) {
    let plane = img.shape()[1] * img.shape()[2];
    let d = img.data_mut();
    for i in 0..plane {
        let out = f([d[i], d[plane + i], d[2 * plane + i]]);
        (0..3).for_each(|c| d[c * plane + i] = out[c]);
    }
}

/// Rotates the hue of one pixel by `shift` turns, keeping its HSV saturation and value.
pub fn shift_hue(rgb: [f32; 3], shift: f32) -> [f32; 3] {
    let [r, g, b] = rgb.map(|v| v / 255.0);
    let max = r.max(g).max(b);
    let min = r.min(g).min(b);
    let delta = max - min;
    if delta <= 0.0 {
        return rgb; // grey: no hue to rotate
    }
    let s = delta / max;
    let h6 = if max == r {
        ((g - b) / delta).rem_euclid(6.0)
    } else if max == g {
        (b - r) / delta + 2.0
    } else {
        (r - g) / delta + 4.0
    };
    let h = (h6 / 6.0 + shift).rem_euclid(1.0);
    hsv_to_rgb(h, s, max).map(|v| (v * 255.0).clamp(0.0, 255.0))
}

/// HSV (each in `[0, 1]`) to RGB in `[0, 1]`.
fn hsv_to_rgb(h: f32, s: f32, v: f32) -> [f32; 3] {
    let h6 = h * 6.0;
    let sector = (h6.floor() as i32).rem_euclid(6);
    let f = h6 - h6.floor();
    let p = v * (1.0 - s);
    let q = v * (1.0 - s * f);
    let t = v * (1.0 - s * (1.0 - f));
    match sector {
        0 => [v, t, p],
        1 => [q, v, p],
        2 => [p, v, t],
        3 => [p, q, v],
        4 => [t, p, v],
        _ => [v, p, q],
    }
}

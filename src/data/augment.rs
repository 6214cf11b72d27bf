//! The dense (Scene Flow) and sparse (KITTI) augmentors of spec §18.3 (IGEV's configuration of
//! the RAFT-Stereo augmentors).
//!
//! Each augmentor first *draws* every random choice from the caller's `ChaCha8Rng`
//! ([`DenseAugmentor::draw`], [`SparseAugmentor::draw`]), in the order the steps run, and then
//! *applies* the draw ([`DenseDraw::apply`], [`SparseDraw::apply`]), which is deterministic. `apply`
//! on the augmentor does both. A draw depends only on the input size and the generator, so it can
//! be logged or replayed.
//!
//! Images are `f32` in `[0, 255]` and stay `f32` (no 8-bit rounding between steps, unlike the
//! uint8 pipeline of the reference; the eraser's colour is still truncated to an integer).

use super::color_jitter::{ColorJitter, JitterDraw};
use super::resize::{crop, resize_bilinear, resize_sparse, scaled_size};
use super::sample::{dense_valid, StereoSample};
use super::DataError;
use crate::tensor::Tensor;
use rand::Rng;
use rand_chacha::ChaCha8Rng;

/// A rectangle of the right image filled by the eraser (clipped at the border when applied).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Rect {
    /// Left column of the rectangle, in pixels of the input image.
    pub x0: usize,
    /// Top row, in pixels of the input image.
    pub y0: usize,
    /// Width in pixels (drawn from `eraser_size`).
    pub width: usize,
    /// Height in pixels (drawn from `eraser_size`).
    pub height: usize,
}

/// The photometric draw: one parameter set for both views, or one each.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum PhotometricDraw {
    /// One draw applied to both views as one picture.
    Symmetric(JitterDraw),
    /// Independent draws for the two views (probability `asymmetric_prob`).
    Asymmetric {
        /// The left view's draw.
        left: JitterDraw,
        /// The right view's draw.
        right: JitterDraw,
    },
}

/// The crop window: left image and disparity at `(y0, x0)`, right image at `(y_right, x0)`.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Window {
    /// Top row of the left image's and the disparity's crop, in pixels of the resized image.
    pub y0: usize,
    /// Left column of every crop, in pixels of the resized image.
    pub x0: usize,
    /// Top row of the right image's crop: `y0` shifted by up to ±2 rows with the dense augmentor's
    /// `y_jitter`, else `y0`.
    pub y_right: usize,
}

/// Spec §18.3, dense augmentor. Defaults ([`DenseAugmentor::new`]) are IGEV's.
#[derive(Clone, Debug, PartialEq)]
pub struct DenseAugmentor {
    /// Output `(height, width)`; IGEV trains at `(320, 736)`.
    pub crop: (usize, usize),
    /// Colour-jitter ranges, [`ColorJitter::dense`].
    pub jitter: ColorJitter,
    /// Probability of independent jitter for the two views. 0.2.
    pub asymmetric_prob: f64,
    /// Probability of erasing rectangles of the right image. 0.5.
    pub eraser_prob: f64,
    /// Eraser rectangle width and height, each uniform in `[lo, hi)`. `(50, 100)`.
    pub eraser_size: (usize, usize),
    /// `log2` of the scale `s`, uniform. `(-0.2, 0.4)`.
    pub scale_log2: (f64, f64),
    /// Probability of stretching `s_x`, `s_y` independently by `2^U(-max, max)`. 0.8.
    pub stretch_prob: f64,
    /// `log2` bound of the stretch. 0.2.
    pub max_stretch_log2: f64,
    /// Vertical jitter of the right crop by `U{-2, …, 2}` rows (IGEV: on). When off, the crop
    /// corner is uniform over every window that fits (`[0, H' − h]`, `[0, W' − w]`).
    pub y_jitter: bool,
}

/// Every random choice of one dense augmentation.
#[derive(Clone, Debug, PartialEq)]
pub struct DenseDraw {
    /// The colour jitter of the two views.
    pub photometric: PhotometricDraw,
    /// The right-image rectangles to erase (none, one or two).
    pub erase: Vec<Rect>,
    /// `(s_y, s_x)`.
    pub scale: (f64, f64),
    /// The resized size `(H', W')`.
    pub resized: (usize, usize),
    /// The crop window in the resized image.
    pub window: Window,
    /// The output `(height, width)`, copied from the augmentor.
    pub crop: (usize, usize),
}

impl DenseAugmentor {
    /// IGEV's dense augmentor with output size `crop = (height, width)`.
    pub fn new(crop: (usize, usize)) -> Self {
        Self {
            crop,
            jitter: ColorJitter::dense(),
            asymmetric_prob: 0.2,
            eraser_prob: 0.5,
            eraser_size: (50, 100),
            scale_log2: (-0.2, 0.4),
            stretch_prob: 0.8,
            max_stretch_log2: 0.2,
            y_jitter: true,
        }
    }

    /// Draws the choices for an input of `h × w` pixels, in the order the steps run:
    /// photometric, eraser, scale (`min_scale = max((h_c + 8)/h, (w_c + 8)/w)` keeps the resized
    /// image at least 8 pixels larger than the crop), crop.
    pub fn draw(&self, h: usize, w: usize, rng: &mut ChaCha8Rng) -> DenseDraw {
        let photometric = if rng.gen::<f64>() < self.asymmetric_prob {
            PhotometricDraw::Asymmetric {
                left: self.jitter.draw(rng),
                right: self.jitter.draw(rng),
            }
        } else {
            PhotometricDraw::Symmetric(self.jitter.draw(rng))
        };
        let erase = draw_eraser(self.eraser_prob, self.eraser_size, h, w, rng);

        let (ch, cw) = self.crop;
        let min_scale = ((ch + 8) as f64 / h as f64).max((cw + 8) as f64 / w as f64);
        let s = 2f64.powf(uniform(rng, self.scale_log2));
        let (mut s_x, mut s_y) = (s, s);
        if rng.gen::<f64>() < self.stretch_prob {
            let m = self.max_stretch_log2;
            s_x *= 2f64.powf(uniform(rng, (-m, m)));
            s_y *= 2f64.powf(uniform(rng, (-m, m)));
        }
        let (s_x, s_y) = (s_x.max(min_scale), s_y.max(min_scale));
        let (h2, w2) = scaled_size(h, w, s_y, s_x);

        let window = if self.y_jitter {
            // y0 ∈ [2, H' − h_c − 2), x0 ∈ [2, W' − w_c − 2), right rows shifted by U{-2..2}.
            let y0 = rng.gen_range(2..(h2 - ch - 2).max(3));
            let x0 = rng.gen_range(2..(w2 - cw - 2).max(3));
            let dy = rng.gen_range(-2i64..=2);
            Window {
                y0,
                x0,
                y_right: (y0 as i64 + dy) as usize,
            }
        } else {
            let y0 = rng.gen_range(0..=h2 - ch);
            let x0 = rng.gen_range(0..=w2 - cw);
            Window {
                y0,
                x0,
                y_right: y0,
            }
        };
        DenseDraw {
            photometric,
            erase,
            scale: (s_y, s_x),
            resized: (h2, w2),
            window,
            crop: self.crop,
        }
    }

    /// Draws and applies one augmentation.
    pub fn apply(&self, sample: &StereoSample, rng: &mut ChaCha8Rng) -> StereoSample {
        let (h, w) = sample.size();
        self.draw(h, w, rng).apply(sample)
    }
}

impl DenseDraw {
    /// Colour jitter, eraser, bilinear resize of both images and of the disparity (multiplied by
    /// `s_x`), crop, and valid = `|d| < 512` (the input's `valid` is not used: dense data).
    pub fn apply(&self, sample: &StereoSample) -> StereoSample {
        let (mut left, mut right) = (sample.left.clone(), sample.right.clone());
        jitter(&self.photometric, &mut left, &mut right);
        erase(&mut right, &self.erase);
        let (s_y, s_x) = self.scale;
        let left = resize_bilinear(&left, s_y, s_x);
        let right = resize_bilinear(&right, s_y, s_x);
        let mut disparity = resize_bilinear(&sample.disparity, s_y, s_x);
        let factor = s_x as f32;
        disparity.data_mut().iter_mut().for_each(|d| *d *= factor);
        let (ch, cw) = self.crop;
        let Window { y0, x0, y_right } = self.window;
        let disparity = crop(&disparity, y0, x0, ch, cw);
        StereoSample {
            left: crop(&left, y0, x0, ch, cw),
            right: crop(&right, y_right, x0, ch, cw),
            valid: dense_valid(&disparity),
            disparity,
        }
    }
}

/// Spec §18.3, sparse augmentor. Defaults ([`SparseAugmentor::new`]) are IGEV's.
#[derive(Clone, Debug, PartialEq)]
pub struct SparseAugmentor {
    /// Output `(height, width)`.
    pub crop: (usize, usize),
    /// Colour-jitter ranges, [`ColorJitter::sparse`]; always symmetric.
    pub jitter: ColorJitter,
    /// Probability of erasing rectangles of the right image. 0.5.
    pub eraser_prob: f64,
    /// Eraser rectangle width and height, each uniform in `[lo, hi)`. `(50, 100)`.
    pub eraser_size: (usize, usize),
    /// `log2` of the scale `s` (no stretch), uniform. `(-0.2, 0.4)`.
    pub scale_log2: (f64, f64),
    /// Probability of resizing at all. 0.8.
    pub spatial_prob: f64,
    /// Crop margins `(rows, columns)`: the corner is drawn from `[0, H' − h + 20)` and
    /// `[−50, W' − w + 50)` and then clamped, favouring the image borders. `(20, 50)`.
    pub margin: (usize, usize),
}

/// Every random choice of one sparse augmentation.
#[derive(Clone, Debug, PartialEq)]
pub struct SparseDraw {
    /// The colour jitter, the same for both views.
    pub photometric: JitterDraw,
    /// The right-image rectangles to erase (none, one or two).
    pub erase: Vec<Rect>,
    /// `Some((s_y, s_x))` (with `s_y = s_x`) when the resize is applied.
    pub scale: Option<(f64, f64)>,
    /// The size `(H', W')` after the resize (the input size when `scale` is `None`).
    pub resized: (usize, usize),
    /// The crop window, the same for both views (`y_right = y0`).
    pub window: Window,
    /// The output `(height, width)`, copied from the augmentor.
    pub crop: (usize, usize),
}

impl SparseAugmentor {
    /// IGEV's sparse augmentor with output size `crop = (height, width)`.
    pub fn new(crop: (usize, usize)) -> Self {
        Self {
            crop,
            jitter: ColorJitter::sparse(),
            eraser_prob: 0.5,
            eraser_size: (50, 100),
            scale_log2: (-0.2, 0.4),
            spatial_prob: 0.8,
            margin: (20, 50),
        }
    }

    /// Draws the choices for an input of `h × w` pixels: photometric, eraser, scale
    /// (`s = max(2^U, min_scale)`, `min_scale = max((h_c + 1)/h, (w_c + 1)/w)`) and whether to
    /// apply it, crop. Fails if the image, not resized, is smaller than the crop.
    pub fn draw(&self, h: usize, w: usize, rng: &mut ChaCha8Rng) -> Result<SparseDraw, DataError> {
        let photometric = self.jitter.draw(rng);
        let erase = draw_eraser(self.eraser_prob, self.eraser_size, h, w, rng);
        let (ch, cw) = self.crop;
        let min_scale = ((ch + 1) as f64 / h as f64).max((cw + 1) as f64 / w as f64);
        let s = 2f64.powf(uniform(rng, self.scale_log2)).max(min_scale);
        let scale = (rng.gen::<f64>() < self.spatial_prob).then_some((s, s));
        let (h2, w2) = match scale {
            Some((s_y, s_x)) => scaled_size(h, w, s_y, s_x),
            None => (h, w),
        };
        if h2 < ch || w2 < cw {
            return Err(DataError(format!(
                "sparse augmentor: image {h}x{w} is smaller than the crop {ch}x{cw}"
            )));
        }
        let (my, mx) = (self.margin.0 as i64, self.margin.1 as i64);
        let (room_y, room_x) = ((h2 - ch) as i64, (w2 - cw) as i64);
        let y0 = rng.gen_range(0..room_y + my).clamp(0, room_y) as usize;
        let x0 = rng.gen_range(-mx..room_x + mx).clamp(0, room_x) as usize;
        Ok(SparseDraw {
            photometric,
            erase,
            scale,
            resized: (h2, w2),
            window: Window {
                y0,
                x0,
                y_right: y0,
            },
            crop: self.crop,
        })
    }

    /// Draws and applies one augmentation.
    pub fn apply(
        &self,
        sample: &StereoSample,
        rng: &mut ChaCha8Rng,
    ) -> Result<StereoSample, DataError> {
        let (h, w) = sample.size();
        Ok(self.draw(h, w, rng)?.apply(sample))
    }
}

impl SparseDraw {
    /// Symmetric colour jitter, eraser, bilinear resize of the images with the sparse
    /// forward-mapping of the ground truth ([`resize_sparse`]), one crop window for everything.
    pub fn apply(&self, sample: &StereoSample) -> StereoSample {
        let (mut left, mut right) = (sample.left.clone(), sample.right.clone());
        jitter(
            &PhotometricDraw::Symmetric(self.photometric),
            &mut left,
            &mut right,
        );
        erase(&mut right, &self.erase);
        let (left, right, disparity, valid) = match self.scale {
            Some((s_y, s_x)) => {
                let (d, v) = resize_sparse(&sample.disparity, &sample.valid, s_y, s_x);
                (
                    resize_bilinear(&left, s_y, s_x),
                    resize_bilinear(&right, s_y, s_x),
                    d,
                    v,
                )
            }
            None => (left, right, sample.disparity.clone(), sample.valid.clone()),
        };
        let (ch, cw) = self.crop;
        let Window { y0, x0, .. } = self.window;
        StereoSample {
            left: crop(&left, y0, x0, ch, cw),
            right: crop(&right, y0, x0, ch, cw),
            disparity: crop(&disparity, y0, x0, ch, cw),
            valid: crop(&valid, y0, x0, ch, cw),
        }
    }
}

/// Applies a photometric draw (symmetric: both images jittered as one picture).
fn jitter(p: &PhotometricDraw, left: &mut Tensor<f32>, right: &mut Tensor<f32>) {
    match p {
        PhotometricDraw::Symmetric(d) => d.apply(&mut [left, right]),
        PhotometricDraw::Asymmetric {
            left: dl,
            right: dr,
        } => {
            dl.apply(&mut [left]);
            dr.apply(&mut [right]);
        }
    }
}

/// With probability `prob`, 1 or 2 rectangles with corner uniform in the image and sides
/// uniform in `[size.0, size.1)`.
fn draw_eraser(
    prob: f64,
    size: (usize, usize),
    h: usize,
    w: usize,
    rng: &mut ChaCha8Rng,
) -> Vec<Rect> {
    if rng.gen::<f64>() >= prob {
        return Vec::new();
    }
    let side = |rng: &mut ChaCha8Rng| {
        if size.1 > size.0 {
            rng.gen_range(size.0..size.1)
        } else {
            size.0
        }
    };
    let n = rng.gen_range(1..3);
    (0..n)
        .map(|_| {
            let x0 = rng.gen_range(0..w);
            let y0 = rng.gen_range(0..h);
            let width = side(rng);
            let height = side(rng);
            Rect {
                x0,
                y0,
                width,
                height,
            }
        })
        .collect()
}

/// Fills `rects` (clipped at the border) of a `[3, H, W]` image with its per-channel mean
/// colour, computed once before any rectangle is drawn and truncated to an integer.
pub fn erase(image: &mut Tensor<f32>, rects: &[Rect]) {
    if rects.is_empty() {
        return;
    }
    let (h, w) = (image.shape()[1], image.shape()[2]);
    let plane = h * w;
    let mean: Vec<f32> = (0..3)
        .map(|c| {
            let sum: f64 = image.data()[c * plane..(c + 1) * plane]
                .iter()
                .map(|&v| f64::from(v))
                .sum();
            (sum / plane as f64).trunc() as f32
        })
        .collect();
    let data = image.data_mut();
    for r in rects {
        for y in r.y0..(r.y0 + r.height).min(h) {
            for x in r.x0..(r.x0 + r.width).min(w) {
                (0..3).for_each(|c| data[c * plane + y * w + x] = mean[c]);
            }
        }
    }
}

/// Uniform in `[lo, hi)` (`lo` when the range is empty).
fn uniform(rng: &mut ChaCha8Rng, (lo, hi): (f64, f64)) -> f64 {
    if hi > lo {
        rng.gen_range(lo..hi)
    } else {
        lo
    }
}

//! The augmentors of spec §18.3 and the ground-truth filling of §18.6: crops stay in bounds and
//! keep the ground truth aligned with the images, the disparity follows the x-scale, the sparse
//! resize moves only valid points, colour jitter stays in its ranges, and everything is
//! reproducible from the seed.

use dmio::data::augment::{erase, DenseDraw, PhotometricDraw, Rect, Window};
use dmio::data::color_jitter::{shift_hue, JitterDraw, JitterOp};
use dmio::data::resize::{resize_bilinear, resize_sparse, scaled_size};
use dmio::data::{fill_nearest, ColorJitter, DenseAugmentor, SparseAugmentor, StereoSample};
use dmio::tensor::random::rng;
use dmio::tensor::Tensor;
use std::f64::consts::TAU;

/// Amplitude and wavenumbers of the synthetic right image.
const A: f64 = 60.0;
const KX: f64 = TAU / 24.0;
const KY: f64 = TAU / 30.0;
/// The synthetic disparity `d(x, y) = D0 + B·x` (left coordinates).
const D0: f64 = 8.0;
const B: f64 = 0.03;

/// The right image as a continuous function: a smooth colour pattern.
fn right_at(x: f64, y: f64, c: usize) -> f64 {
    128.0 + A * (KX * x + c as f64).sin() * (KY * y + 0.5 * c as f64).cos()
}

/// A dense pair whose left view is exactly the right view displaced by `d(x, y) = D0 + B·x`:
/// `L(x, y) = R(x − d(x, y), y)`.
fn synthetic_pair(h: usize, w: usize) -> StereoSample {
    let image = |f: &dyn Fn(f64, f64, usize) -> f64| {
        let data = (0..3 * h * w)
            .map(|i| {
                let (c, y, x) = (i / (h * w), (i / w) % h, i % w);
                f(x as f64, y as f64, c) as f32
            })
            .collect();
        Tensor::new(&[3, h, w], data)
    };
    let left = image(&|x, y, c| right_at(x - (D0 + B * x), y, c));
    let right = image(&right_at);
    let disparity = Tensor::new(
        &[h, w],
        (0..h * w)
            .map(|i| (D0 + B * (i % w) as f64) as f32)
            .collect(),
    );
    StereoSample::dense(left, right, disparity)
}

/// Max and mean over pixels of `|R'(x − d'·gt_scale, y − dy) − L'(x, y)|` (bilinear in x; max
/// over channels), where `dy = y_right − y0` is the right crop's row offset, for pixels whose
/// sample lies inside the right crop.
fn warp_error(s: &StereoSample, dy: i64, gt_scale: f32) -> (f32, f32) {
    let (h, w) = s.size();
    let (l, r, d) = (s.left.data(), s.right.data(), s.disparity.data());
    let (mut max, mut sum, mut n) = (0f32, 0f64, 0usize);
    for y in 0..h {
        // Left row y shows the resized row y0 + y, which is right-crop row y + y0 − y_right.
        let yr = y as i64 - dy;
        if yr < 0 || yr >= h as i64 {
            continue;
        }
        let yr = yr as usize;
        for x in 0..w {
            let xr = x as f32 - d[y * w + x] * gt_scale;
            if xr < 0.0 || xr > (w - 1) as f32 {
                continue;
            }
            let x0 = xr.floor() as usize;
            let x1 = (x0 + 1).min(w - 1);
            let f = xr - x0 as f32;
            let e = (0..3)
                .map(|c| {
                    let p = c * h * w;
                    let warped = (1.0 - f) * r[p + yr * w + x0] + f * r[p + yr * w + x1];
                    (warped - l[p + y * w + x]).abs()
                })
                .fold(0f32, f32::max);
            max = max.max(e);
            sum += f64::from(e);
            n += 1;
        }
    }
    (max, (sum / n as f64) as f32)
}

/// Only geometry: no colour jitter, no eraser.
fn geometric_dense(crop: (usize, usize)) -> DenseAugmentor {
    DenseAugmentor {
        jitter: ColorJitter::identity(),
        asymmetric_prob: 0.0,
        eraser_prob: 0.0,
        ..DenseAugmentor::new(crop)
    }
}

/// After scaling, stretching, cropping and the vertical jitter of the right crop, the right
/// image warped by the augmented ground truth (and shifted back by the recorded row offset)
/// still reproduces the left one. The error is only interpolation: bilinear resampling of `L`
/// and of `R` on their source grids errs by at most `(|f_xx| + |f_yy|)/8` each, i.e.
/// `(A/8)(k_x²(1 + |B|)² + k_y²)` and `(A/8)(k_x² + k_y²)`, and the warp's lerp in output pixels by
/// `(A/8) k_x²/s_x²`; their sum (≈ 3 grey levels) is the tolerance. Using the disparity without
/// the `s_x` factor, or ignoring the row offset, must break it.
#[test]
fn dense_crop_keeps_ground_truth_aligned_with_images() {
    let sample = synthetic_pair(150, 300);
    let aug = geometric_dense((96, 192));
    let (mut stretched, mut shifted) = (0, 0);
    for seed in 0..12 {
        let draw = aug.draw(150, 300, &mut rng(seed));
        let out = draw.apply(&sample);
        assert_eq!(out.size(), (96, 192));
        let (s_y, s_x) = draw.scale;
        let tolerance = (A / 8.0)
            * ((KX * (1.0 + B)).powi(2) + KY * KY + KX * KX + KY * KY + KX * KX / (s_x * s_x))
            + 1e-3;
        let dy = draw.window.y_right as i64 - draw.window.y0 as i64;
        let (max, mean) = warp_error(&out, dy, 1.0);
        let (_, unscaled) = warp_error(&out, dy, 1.0 / s_x as f32);
        let (_, unshifted) = warp_error(&out, 0, 1.0);
        println!(
            "seed {seed}: s = ({s_y:.3}, {s_x:.3}), dy {dy}: max {max:.3} (tol {tolerance:.2}), \
             mean {mean:.3}; without s_x {unscaled:.2}, without dy {unshifted:.2}"
        );
        assert!(
            f64::from(max) <= tolerance,
            "seed {seed}: {max} > {tolerance}"
        );
        if (s_x - 1.0).abs() > 0.1 {
            stretched += 1;
            assert!(
                f64::from(unscaled) > tolerance,
                "seed {seed}: control {unscaled}"
            );
        }
        if dy != 0 {
            shifted += 1;
            assert!(f64::from(unshifted) > 3.0 * f64::from(mean).max(0.3));
        }
        assert!(out.valid.data().iter().all(|&v| v == 1.0));
    }
    assert!(stretched >= 4 && shifted >= 4, "{stretched} {shifted}");
}

/// A constant disparity `d0` comes out as `d0·s_x` everywhere (relative 1e-6: bilinear weights
/// of a constant sum to one up to rounding), the resized size is `round(W·s_x) × round(H·s_y)`,
/// and stretching (`s_x ≠ s_y`) happens with probability 0.8 within its `log2` bounds.
#[test]
fn dense_disparity_is_scaled_by_the_x_stretch() {
    let (h, w) = (120, 200);
    let sample = StereoSample::dense(
        Tensor::full(&[3, h, w], 100.0),
        Tensor::full(&[3, h, w], 100.0),
        Tensor::full(&[h, w], 12.5),
    );
    let aug = geometric_dense((48, 64)); // min_scale = max(56/120, 72/200) < 2^-0.4
    let mut r = rng(3);
    let mut stretch = 0;
    let trials = 400;
    for _ in 0..trials {
        let draw = aug.draw(h, w, &mut r);
        let (s_y, s_x) = draw.scale;
        assert_eq!(draw.resized, scaled_size(h, w, s_y, s_x));
        let log_ratio = (s_x / s_y).log2();
        assert!(log_ratio.abs() <= 0.4 + 1e-12, "stretch {log_ratio}");
        assert!((-0.4 - 1e-12..=0.6 + 1e-12).contains(&s_x.log2()));
        if log_ratio != 0.0 {
            stretch += 1;
        }
    }
    let frac = stretch as f64 / trials as f64;
    assert!((0.72..=0.88).contains(&frac), "stretch fraction {frac}");
    for seed in 0..5 {
        let draw = aug.draw(h, w, &mut rng(seed));
        let out = draw.apply(&sample);
        let expected = 12.5 * draw.scale.1 as f32;
        for &d in out.disparity.data() {
            assert!((d - expected).abs() <= 1e-6 * expected, "{d} vs {expected}");
        }
    }
}

/// The resize follows OpenCV's `INTER_LINEAR`: a 1-D ramp `v = x` doubled samples at
/// `(x' + 0.5)/2 − 0.5`, clamped at the edges; sizes round halves to even.
#[test]
fn bilinear_resize_matches_opencv_conventions() {
    let ramp = Tensor::new(&[1, 4], vec![0.0, 1.0, 2.0, 3.0]);
    let up = resize_bilinear(&ramp, 1.0, 2.0);
    assert_eq!(up.shape(), &[1, 8]);
    assert_eq!(up.data(), &[0.0, 0.25, 0.75, 1.25, 1.75, 2.25, 2.75, 3.0]);
    assert_eq!(scaled_size(5, 5, 0.5, 0.5), (2, 2)); // 2.5 → 2
    assert_eq!(scaled_size(7, 7, 0.5, 0.5), (4, 4)); // 3.5 → 4
}

/// Dense and sparse crops stay inside the (resized) images for many sizes and seeds, with the
/// spec's corner ranges.
#[test]
fn crops_stay_in_bounds() {
    let dense = DenseAugmentor::new((64, 96));
    let sparse = SparseAugmentor::new((64, 96));
    let mut r = rng(17);
    for (h, w) in [(70, 100), (64, 96), (200, 150), (90, 400), (500, 700)] {
        for _ in 0..200 {
            let d = dense.draw(h, w, &mut r);
            let (h2, w2) = d.resized;
            let Window { y0, x0, y_right } = d.window;
            assert!(y0 >= 2 && x0 >= 2 && y0 + 64 + 3 <= h2 && x0 + 96 + 3 <= w2);
            assert!(y_right.abs_diff(y0) <= 2 && y_right + 64 <= h2);
            let s = sparse.draw(h, w, &mut r).expect("fits");
            let (h2, w2) = s.resized;
            assert!(s.window.y0 + 64 <= h2 && s.window.x0 + 96 <= w2);
            assert_eq!(s.window.y_right, s.window.y0);
        }
    }
    let small = StereoSample::dense(
        Tensor::zeros(&[3, 40, 60]),
        Tensor::zeros(&[3, 40, 60]),
        Tensor::zeros(&[40, 60]),
    );
    let never_resize = SparseAugmentor {
        spatial_prob: 0.0,
        ..sparse
    };
    let err = never_resize.apply(&small, &mut rng(0)).unwrap_err();
    assert!(err.0.contains("40x60") && err.0.contains("64x96"), "{err}");
}

/// A KITTI-like sparse map: valid points (about 30 %) with distinct values in [1, 60], and the
/// garbage value 999 at invalid pixels.
fn sparse_map(h: usize, w: usize, seed: u64) -> (Tensor<f32>, Tensor<f32>) {
    use rand::Rng;
    let mut r = rng(seed);
    let mut d = vec![999f32; h * w];
    let mut v = vec![0f32; h * w];
    for i in 0..h * w {
        if r.gen_bool(0.3) {
            d[i] = 1.0 + (i as f32) * 59.0 / (h * w) as f32;
            v[i] = 1.0;
        }
    }
    (Tensor::new(&[h, w], d), Tensor::new(&[h, w], v))
}

/// The sparse resize moves each valid point to `(round(x·s), round(y·s))` with value `d·s`,
/// keeps the last one in scan order, drops points on row or column 0 and outside, and never
/// makes an invalid point valid. Checked against a direct search of the preimages.
#[test]
fn sparse_resize_keeps_only_valid_points() {
    let (h, w) = (23, 37);
    let (d, v) = sparse_map(h, w, 5);
    for s in [0.83, 1.0, 1.37, 2.0] {
        let (d2, v2) = resize_sparse(&d, &v, s, s);
        let (h2, w2) = scaled_size(h, w, s, s);
        assert_eq!(d2.shape(), &[h2, w2]);
        let n_in = v.data().iter().filter(|&&x| x == 1.0).count();
        let n_out = v2.data().iter().filter(|&&x| x == 1.0).count();
        assert!(n_out <= n_in && n_out > 0);
        for y2 in 0..h2 {
            for x2 in 0..w2 {
                let j = y2 * w2 + x2;
                // The last valid source pixel (scan order) that lands here.
                let source = (0..h * w).rev().find(|&i| {
                    let (x, y) = ((i % w) as f64, (i / w) as f64);
                    v.data()[i] == 1.0
                        && (x * s).round_ties_even() as usize == x2
                        && (y * s).round_ties_even() as usize == y2
                });
                match source {
                    Some(i) if x2 > 0 && y2 > 0 => {
                        assert_eq!(v2.data()[j], 1.0, "({y2}, {x2}) at s = {s}");
                        assert_eq!(d2.data()[j], (f64::from(d.data()[i]) * s) as f32);
                    }
                    _ => {
                        assert_eq!(v2.data()[j], 0.0, "({y2}, {x2}) at s = {s}");
                        assert_eq!(d2.data()[j], 0.0);
                    }
                }
            }
        }
    }
}

/// Through the whole sparse augmentor, every valid output value is some valid input value times
/// the drawn scale, garbage from invalid pixels never appears, invalid pixels hold 0 (when the
/// map was resized), and the images are cropped with the same window.
#[test]
fn sparse_augmentor_keeps_sparse_ground_truth_sparse() {
    let (h, w) = (120, 240);
    let (d, v) = sparse_map(h, w, 9);
    let left = Tensor::from_fn(&[3, h, w], |i| (i % w) as f32);
    let sample = StereoSample::new(left.clone(), left, d.clone(), v.clone());
    let inputs: Vec<f64> = d
        .data()
        .iter()
        .zip(v.data())
        .filter(|(_, &v)| v == 1.0)
        .map(|(&d, _)| f64::from(d))
        .collect();
    let aug = SparseAugmentor {
        jitter: ColorJitter::identity(),
        eraser_prob: 0.0,
        ..SparseAugmentor::new((64, 128))
    };
    let mut resized = 0;
    for seed in 0..10 {
        let draw = aug.draw(h, w, &mut rng(seed)).unwrap();
        let out = draw.apply(&sample);
        assert_eq!(out.size(), (64, 128));
        let s = draw.scale.map_or(1.0, |(_, s_x)| s_x);
        resized += usize::from(draw.scale.is_some());
        let mut valid = 0;
        for (&dd, &vv) in out.disparity.data().iter().zip(out.valid.data()) {
            if vv == 1.0 {
                valid += 1;
                let found = inputs.iter().any(|&di| ((di * s) as f32) == dd);
                assert!(found, "seed {seed}: {dd} is no input value times {s}");
            } else {
                assert_eq!(vv, 0.0);
                assert!(
                    draw.scale.is_none() || dd == 0.0,
                    "seed {seed}: {dd} at an invalid pixel"
                );
            }
        }
        assert!(valid > 64 * 128 / 10, "seed {seed}: only {valid} valid");
        // The left image encodes x; after the crop its first column is x0 scaled back.
        let x0 = draw.window.x0 as f64;
        let first = f64::from(out.left.data()[0]);
        let expected = ((x0 + 0.5) / s - 0.5).clamp(0.0, (w - 1) as f64);
        assert!(
            (first - expected).abs() < 1e-3,
            "seed {seed}: {first} vs {expected}"
        );
    }
    assert!(resized > 0 && resized < 10, "resized {resized} of 10");
}

fn output_bits(s: &StereoSample) -> Vec<u32> {
    [&s.left, &s.right, &s.disparity, &s.valid]
        .iter()
        .flat_map(|t| t.data().iter().map(|v| v.to_bits()))
        .collect()
}

/// The same seed gives the same bits; another seed gives another result.
#[test]
fn augmentation_is_reproducible_from_the_seed() {
    let sample = synthetic_pair(120, 240);
    let dense = DenseAugmentor {
        eraser_size: (10, 30),
        ..DenseAugmentor::new((64, 128))
    };
    let a = dense.apply(&sample, &mut rng(42));
    let b = dense.apply(&sample, &mut rng(42));
    let c = dense.apply(&sample, &mut rng(43));
    assert_eq!(output_bits(&a), output_bits(&b));
    assert_ne!(output_bits(&a), output_bits(&c));

    let (d, v) = sparse_map(120, 240, 1);
    let sparse_sample = StereoSample::new(sample.left.clone(), sample.right.clone(), d, v);
    let sparse = SparseAugmentor::new((64, 128));
    let a = sparse.apply(&sparse_sample, &mut rng(42)).unwrap();
    let b = sparse.apply(&sparse_sample, &mut rng(42)).unwrap();
    let c = sparse.apply(&sparse_sample, &mut rng(44)).unwrap();
    assert_eq!(output_bits(&a), output_bits(&b));
    assert_ne!(output_bits(&a), output_bits(&c));
}

/// A draw of `jitter` applied to copies of `images` as one picture.
fn jittered(jitter: &ColorJitter, seed: u64, images: &[Tensor<f32>]) -> Vec<Tensor<f32>> {
    let draw = jitter.draw(&mut rng(seed));
    let mut out = images.to_vec();
    let mut refs: Vec<&mut Tensor<f32>> = out.iter_mut().collect();
    draw.apply(&mut refs);
    out
}

/// Each factor stays in the spec's range and the range is used: brightness scales a grey image
/// by `[0.6, 1.4)`; contrast moves a two-level image about its (integer) mean grey by
/// `[0.6, 1.4)`; saturation keeps the per-pixel grey; hue keeps HSV value and saturation and
/// rotates the hue by at most 0.5/3.14 of a turn.
#[test]
fn color_jitter_stays_in_its_ranges() {
    let dense = ColorJitter::dense();
    let only = |f: &dyn Fn(&mut ColorJitter)| {
        let mut j = ColorJitter::identity();
        f(&mut j);
        j
    };
    // Brightness.
    let grey = Tensor::full(&[3, 2, 2], 100.0);
    let b = only(&|j| j.brightness = dense.brightness);
    let values: Vec<f32> = (0..300)
        .map(|s| jittered(&b, s, std::slice::from_ref(&grey))[0].data()[0])
        .collect();
    let (lo, hi) = min_max(&values);
    assert!(
        lo >= 60.0 - 1e-3 && hi <= 140.0 + 1e-3 && lo < 63.0 && hi > 137.0,
        "[{lo}, {hi}]"
    );
    // Contrast: left all 50, right all 150; mean grey 100 when jittered together.
    let c = only(&|j| j.contrast = dense.contrast);
    let (dark, bright) = (
        Tensor::full(&[3, 2, 2], 50.0),
        Tensor::full(&[3, 2, 2], 150.0),
    );
    for s in 0..100 {
        let out = jittered(&c, s, &[dark.clone(), bright.clone()]);
        let k = (150.0 - out[0].data()[0]) / 50.0 - 1.0;
        assert!((0.6 - 1e-5..1.4 + 1e-5).contains(&k), "contrast factor {k}");
        assert!((out[1].data()[0] - (100.0 + 50.0 * k)).abs() < 1e-3);
        // Alone, an image is its own mean and does not change.
        assert_eq!(jittered(&c, s, std::slice::from_ref(&dark))[0], dark);
    }
    // Saturation keeps the grey value; 0 makes the pixel grey.
    let pixel = Tensor::new(&[3, 1, 1], vec![180.0, 90.0, 60.0]);
    let gray = 0.299 * 180.0 + 0.587 * 90.0 + 0.114 * 60.0;
    let sat = only(&|j| j.saturation = dense.saturation);
    for s in 0..50 {
        let out = jittered(&sat, s, std::slice::from_ref(&pixel));
        let g = 0.299 * out[0].data()[0] + 0.587 * out[0].data()[1] + 0.114 * out[0].data()[2];
        assert!((g - gray).abs() < 1e-3, "{g} vs {gray}");
    }
    let desaturated = only(&|j| j.saturation = (0.0, 0.0));
    let out = jittered(&desaturated, 0, std::slice::from_ref(&pixel));
    assert!(out[0].data().iter().all(|&v| (v - gray).abs() < 1e-3));
    // Hue.
    let hue = |rgb: [f32; 3]| {
        let (max, min) = (
            rgb[0].max(rgb[1]).max(rgb[2]),
            rgb[0].min(rgb[1]).min(rgb[2]),
        );
        let h = if max == rgb[0] {
            ((rgb[1] - rgb[2]) / (max - min)).rem_euclid(6.0)
        } else if max == rgb[1] {
            (rgb[2] - rgb[0]) / (max - min) + 2.0
        } else {
            (rgb[0] - rgb[1]) / (max - min) + 4.0
        };
        (h / 6.0, max, min)
    };
    let h_only = only(&|j| j.hue = dense.hue);
    let mut biggest = 0f32;
    for s in 0..200 {
        let out = jittered(&h_only, s, std::slice::from_ref(&pixel));
        let rgb = [out[0].data()[0], out[0].data()[1], out[0].data()[2]];
        let (h1, max1, min1) = hue(rgb);
        let (h0, max0, min0) = hue([180.0, 90.0, 60.0]);
        assert!(
            (max1 - max0).abs() < 1e-3 && (min1 - min0).abs() < 1e-3,
            "{rgb:?}"
        );
        let turn = (h1 - h0 + 0.5).rem_euclid(1.0) - 0.5;
        assert!(turn.abs() <= 0.159_24 + 1e-4, "hue turned by {turn}");
        biggest = biggest.max(turn.abs());
    }
    assert!(biggest > 0.14, "hue range used: {biggest}");
    assert_eq!(shift_hue([90.0, 90.0, 90.0], 0.1), [90.0, 90.0, 90.0]);
}

fn min_max(v: &[f32]) -> (f32, f32) {
    v.iter()
        .fold((f32::INFINITY, f32::NEG_INFINITY), |(a, b), &x| {
            (a.min(x), b.max(x))
        })
}

/// The probabilities of the dense augmentor: asymmetric jitter 0.2, eraser 0.5 (with 1 or 2
/// rectangles of sides in [50, 100)), every operation first in a quarter of the orders
/// (tolerances ±0.04, about 4 standard deviations at 2,000 draws).
#[test]
fn dense_augmentor_probabilities() {
    let aug = DenseAugmentor::new((320, 736));
    let mut r = rng(8);
    let n = 2000;
    let (mut asym, mut erased) = (0, 0);
    let mut first = [0usize; 4];
    for _ in 0..n {
        let d = aug.draw(540, 960, &mut r);
        let draw = match d.photometric {
            PhotometricDraw::Asymmetric { left, .. } => {
                asym += 1;
                left
            }
            PhotometricDraw::Symmetric(draw) => draw,
        };
        let op = draw.order[0];
        let k = [
            JitterOp::Brightness,
            JitterOp::Contrast,
            JitterOp::Saturation,
            JitterOp::Hue,
        ]
        .iter()
        .position(|&o| o == op)
        .unwrap();
        first[k] += 1;
        if !d.erase.is_empty() {
            erased += 1;
            assert!(d.erase.len() <= 2);
            for rect in &d.erase {
                assert!((50..100).contains(&rect.width) && (50..100).contains(&rect.height));
                assert!(rect.x0 < 960 && rect.y0 < 540);
            }
        }
    }
    let f = |k: usize| k as f64 / n as f64;
    assert!((f(asym) - 0.2).abs() < 0.04, "asymmetric {}", f(asym));
    assert!((f(erased) - 0.5).abs() < 0.04, "eraser {}", f(erased));
    for (k, &c) in first.iter().enumerate() {
        assert!((f(c) - 0.25).abs() < 0.04, "op {k} first in {}", f(c));
    }
}

/// The eraser fills its rectangles, clipped at the border, with the right image's mean colour
/// truncated to an integer, and touches neither the left image nor the ground truth.
#[test]
fn eraser_fills_right_image_with_its_truncated_mean() {
    let (h, w) = (20, 30);
    let right = Tensor::from_fn(&[3, h, w], |i| {
        ((i * 7) % 11) as f32 + 0.3 * (i / (h * w)) as f32
    });
    let left = Tensor::from_fn(&[3, h, w], |i| (i % 13) as f32);
    let sample = StereoSample::dense(left.clone(), right.clone(), Tensor::full(&[h, w], 4.0));
    let rects = vec![
        Rect {
            x0: 25,
            y0: 15,
            width: 50,
            height: 50,
        },
        Rect {
            x0: 2,
            y0: 3,
            width: 4,
            height: 5,
        },
    ];
    let identity = JitterDraw {
        order: [
            JitterOp::Brightness,
            JitterOp::Contrast,
            JitterOp::Saturation,
            JitterOp::Hue,
        ],
        brightness: 1.0,
        contrast: 1.0,
        saturation: 1.0,
        hue: 0.0,
    };
    let draw = DenseDraw {
        photometric: PhotometricDraw::Symmetric(identity),
        erase: rects.clone(),
        scale: (1.0, 1.0),
        resized: (h, w),
        window: Window {
            y0: 0,
            x0: 0,
            y_right: 0,
        },
        crop: (h, w),
    };
    let out = draw.apply(&sample);
    assert_eq!(out.left, left);
    assert!(out.disparity.data().iter().all(|&d| d == 4.0));
    let mut expected = right.clone();
    erase(&mut expected, &rects);
    assert_eq!(out.right, expected);
    let plane = h * w;
    for c in 0..3 {
        let mean: f64 = right.data()[c * plane..(c + 1) * plane]
            .iter()
            .map(|&v| f64::from(v))
            .sum::<f64>()
            / plane as f64;
        for y in 0..h {
            for x in 0..w {
                let inside = (x >= 25 && y >= 15) || ((2..6).contains(&x) && (3..8).contains(&y));
                let v = out.right.data()[c * plane + y * w + x];
                if inside {
                    assert_eq!(v, mean.trunc() as f32, "({c}, {y}, {x})");
                } else {
                    assert_eq!(v, right.data()[c * plane + y * w + x]);
                }
            }
        }
    }
}

/// Spec §18.6 on hand-made cases: each hole takes the Euclidean-nearest valid value, ties go
/// to the first valid pixel in scan order, valid pixels keep their values, no valid pixel gives
/// `None`.
#[test]
fn nearest_fill_on_hand_made_cases() {
    // Valid: (row 0, col 2) = 7 and (row 2, col 0) = 3. (0,0), (1,1), (2,2) are equidistant from
    // both; (0, 2) comes first in scan order.
    let d = Tensor::new(&[3, 3], vec![0.0, 0.0, 7.0, 0.0, 0.0, 0.0, 3.0, 0.0, 0.0]);
    let v = Tensor::new(&[3, 3], vec![0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0]);
    let filled = fill_nearest(&d, &v).unwrap();
    assert_eq!(
        filled.data(),
        &[7.0, 7.0, 7.0, 3.0, 7.0, 7.0, 3.0, 3.0, 7.0]
    );

    // A row with a tie in the middle, and garbage under invalid pixels.
    let d = Tensor::new(&[1, 5], vec![1.0, -5.0, -5.0, -5.0, 2.0]);
    let v = Tensor::new(&[1, 5], vec![1.0, 0.0, 0.0, 0.0, 1.0]);
    assert_eq!(
        fill_nearest(&d, &v).unwrap().data(),
        &[1.0, 1.0, 1.0, 2.0, 2.0]
    );

    // 3×4 with valid (1,1) = 5 and (2,3) = 9: nearest by squared distance, worked by hand.
    let mut d = vec![0.0; 12];
    let mut v = vec![0.0; 12];
    (d[5], v[5], d[11], v[11]) = (5.0, 1.0, 9.0, 1.0);
    let filled = fill_nearest(&Tensor::new(&[3, 4], d), &Tensor::new(&[3, 4], v)).unwrap();
    #[rustfmt::skip]
    let expected = [
        5.0, 5.0, 5.0, 9.0,
        5.0, 5.0, 5.0, 9.0,
        5.0, 5.0, 9.0, 9.0,
    ];
    assert_eq!(filled.data(), &expected);

    assert!(fill_nearest(&Tensor::zeros(&[2, 2]), &Tensor::zeros(&[2, 2])).is_none());
}

/// The fill equals a brute-force search (all valid pixels, first in scan order among the
/// nearest) on random sparse maps, including large holes.
#[test]
fn nearest_fill_matches_brute_force() {
    use rand::Rng;
    for (seed, density) in [(1, 0.05), (2, 0.3), (3, 0.01)] {
        let (h, w) = (17, 29);
        let mut r = rng(seed);
        let v: Vec<f32> = (0..h * w)
            .map(|i| f32::from(u8::from(r.gen_bool(density) || i == 100)))
            .collect();
        let d: Vec<f32> = (0..h * w).map(|i| i as f32).collect();
        let filled = fill_nearest(
            &Tensor::new(&[h, w], d.clone()),
            &Tensor::new(&[h, w], v.clone()),
        )
        .unwrap();
        for i in 0..h * w {
            let (y, x) = (i / w, i % w);
            let mut best = (usize::MAX, 0);
            for (j, &valid) in v.iter().enumerate() {
                if valid == 1.0 {
                    let d2 = (j / w).abs_diff(y).pow(2) + (j % w).abs_diff(x).pow(2);
                    if d2 < best.0 {
                        best = (d2, j);
                    }
                }
            }
            assert_eq!(filled.data()[i], d[best.1], "seed {seed}, pixel ({y}, {x})");
        }
    }
}

//! Procedural stereo scenes (issue 7, item 1): the right view warped by the ground truth
//! reproduces the left view where both cameras see the surface, the visibility is a true
//! z-buffer in both views, a single plane's ground truth is exact, and scene `(s, i)` is a pure
//! function of `(s, i)` for any thread count.

use dmio::data::noise::SECOND_DERIVATIVE_BOUND;
use dmio::data::procedural::{Layer, Scene};
use dmio::data::shapes::Shape;
use dmio::data::texture::{Texture, TextureParams};
use dmio::data::{Photometric, Photos, SceneGenerator, SceneParams};

fn generator(params: SceneParams, photos: Photos) -> SceneGenerator {
    SceneGenerator::new(params, photos).expect("valid parameters")
}

/// Noise textures only, finest noise cell `cell` pixels, no photometric effects.
fn smooth_params(cell: f64) -> SceneParams {
    SceneParams {
        texture: TextureParams {
            photo_fraction: 0.0,
            noise_finest_cell: (cell, cell),
            ..TextureParams::default()
        },
        photometric: Photometric::none(),
        ..SceneParams::default()
    }
}

/// Per left pixel: `Some(|warped right − left|)` (max over channels) where the pixel is visible
/// in both views, else `None`. Visibility uses the generator's layer ids: the left pixel shows
/// layer `L`, its right position `x_r = x − d` lies in the image, and both right pixels that the
/// bilinear warp reads (`floor(x_r)`, `floor(x_r) + 1`, the second only if its weight is not 0)
/// show `L` too. The warp samples the right view at `x − d − shift`.
fn warp_errors(scene: &Scene, shift: f32) -> Vec<Option<f32>> {
    let [_, h, w] = scene.left.shape().try_into().unwrap();
    let (l, r, d) = (
        scene.left.data(),
        scene.right.data(),
        scene.disparity.data(),
    );
    (0..h * w)
        .map(|i| {
            let (x, y) = (i % w, i / w);
            let layer = scene.left_layer[i];
            let xr = x as f32 - d[i] - shift;
            if xr < 0.0 || xr > (w - 1) as f32 {
                return None;
            }
            let x0 = xr.floor() as usize;
            let f = xr - x0 as f32;
            let x1 = if f > 0.0 { x0 + 1 } else { x0 };
            if scene.right_layer[y * w + x0] != layer || scene.right_layer[y * w + x1] != layer {
                return None;
            }
            let err = (0..3)
                .map(|c| {
                    let p = c * h * w + y * w;
                    let warped = (1.0 - f) * r[p + x0] + f * r[p + x1];
                    (warped - l[p + x]).abs()
                })
                .fold(0f32, f32::max);
            Some(err)
        })
        .collect()
}

/// (fraction of pixels in the mask, max error, mean error).
fn summary(errors: &[Option<f32>]) -> (f64, f64, f64) {
    let e: Vec<f64> = errors.iter().flatten().map(|&v| f64::from(v)).collect();
    let max = e.iter().cloned().fold(0.0, f64::max);
    let mean = e.iter().sum::<f64>() / e.len().max(1) as f64;
    (e.len() as f64 / errors.len() as f64, max, mean)
}

/// The warp error bound of a noise-textured layer. Along a right row the right view is
/// `g(s) = T(x_l(s))` with `dx_l/ds = 1/(1 − b)`, so lerping between two neighbouring pixels errs
/// by at most `max|g''|/8 = max|T''| / (8 (1 − |b|)²)`. For `T = c0 + n·(c1 − c0)` the noise
/// module bounds `|n''| ≤ 10.5 · Σ_k (w_k/λ_k²) / Σ_k w_k` (octave weights `w_k`, cells `λ_k`),
/// so `|T''| ≤ max_ch |c1 − c0| · that`. f32 rounding adds < 1e-3 (values ≤ 255).
fn interpolation_bound(layer: &Layer) -> f64 {
    let Texture::Noise { noise, c0, c1 } = &layer.texture else {
        panic!("noise textures only");
    };
    let span = (0..3).map(|c| (c1[c] - c0[c]).abs()).fold(0.0, f64::max);
    let total: f64 = noise.octaves.iter().map(|o| o.weight).sum();
    let curvature: f64 = noise
        .octaves
        .iter()
        .map(|o| o.weight / (o.cell * o.cell))
        .sum::<f64>()
        / total;
    span * SECOND_DERIVATIVE_BOUND * curvature / (8.0 * (1.0 - layer.plane.b.abs()).powi(2)) + 1e-3
}

/// With noise textures (finest cell 4 px) the only error of the warp is that of linear
/// interpolation, so every visible pixel must lie within its layer's [`interpolation_bound`];
/// a ground truth off by one pixel breaks that bound on many pixels (the check can fail).
#[test]
fn warping_right_by_ground_truth_reproduces_left_within_the_interpolation_bound() {
    let gen = generator(smooth_params(4.0), Photos::none());
    for index in 0..6 {
        let scene = gen.scene(11, index);
        let bounds: Vec<f64> = scene.layers.iter().map(interpolation_bound).collect();
        let errors = warp_errors(&scene, 0.0);
        let (coverage, max, mean) = summary(&errors);
        let mut worst: f64 = 0.0;
        for (i, e) in errors.iter().enumerate() {
            if let Some(e) = e {
                let bound = bounds[usize::from(scene.left_layer[i])];
                worst = worst.max(f64::from(*e) / bound);
                assert!(
                    f64::from(*e) <= bound,
                    "scene {index} pixel {i}: {e} > {bound}"
                );
            }
        }
        let shifted = warp_errors(&scene, 1.0);
        let broken = shifted
            .iter()
            .enumerate()
            .filter(|(i, e)| {
                e.is_some_and(|e| f64::from(e) > bounds[usize::from(scene.left_layer[*i])])
            })
            .count();
        let in_mask = shifted.iter().flatten().count();
        println!(
            "scene {index}: {:.1}% visible in both, max err {max:.3}, mean {mean:.4}, \
             worst err/bound {worst:.3}; shifted by 1 px: {broken} of {in_mask} over the bound",
            100.0 * coverage
        );
        assert!(
            coverage > 0.5,
            "scene {index}: only {coverage} of pixels in the mask"
        );
        assert!(
            broken as f64 > 0.05 * in_mask as f64,
            "scene {index}: control"
        );
    }
}

/// With the default (rough) noise and photographs no bound holds pixel by pixel (photographs
/// and 1.5-pixel noise cells have content at the sampling limit), so this checks the average:
/// the mean error over visible pixels stays below 2 grey levels (measured 0.09–0.87), while a
/// ground truth off by half a pixel gives several times more.
#[test]
fn default_scenes_with_photographs_warp_consistently() {
    let params = SceneParams {
        photometric: Photometric::none(),
        ..SceneParams::default()
    };
    let gen = generator(params, Photos::bundled().expect("bundled textures"));
    for index in 0..4 {
        let scene = gen.scene(5, index);
        let (coverage, max, mean) = summary(&warp_errors(&scene, 0.0));
        let (_, _, control) = summary(&warp_errors(&scene, 0.5));
        println!(
            "scene {index}: {:.1}% visible in both, max err {max:.2}, mean {mean:.3}; \
             shifted by 0.5 px: mean {control:.3}",
            100.0 * coverage
        );
        assert!(coverage > 0.4, "scene {index}: only {coverage} in the mask");
        assert!(mean < 2.0, "scene {index}: mean warp error {mean}");
        assert!(control > 2.0 * mean, "scene {index}: control {control}");
    }
}

/// The largest disparity among `layers` containing the point where the right camera's ray at
/// `(x_r, y)` meets each layer, skipping `skip`.
fn nearest_other(layers: &[Layer], x_r: f64, y: f64, skip: usize) -> f64 {
    layers
        .iter()
        .enumerate()
        .filter(|&(k, _)| k != skip)
        .filter_map(|(_, l)| {
            let x_l = (x_r + l.plane.a + l.plane.c * y) / (1.0 - l.plane.b);
            l.shape.contains(x_l, y).then_some(x_l - x_r)
        })
        .fold(f64::NEG_INFINITY, f64::max)
}

/// The layer ids satisfy the definition of visibility: each pixel shows a layer that covers it
/// and no covering layer is nearer (left: at `(x, y)`; right: along the ray). The ground truth
/// is the shown layer's plane, and the non-occlusion mask agrees with the warp mask.
#[test]
fn layer_ids_are_a_z_buffer_in_both_views() {
    let gen = generator(smooth_params(4.0), Photos::none());
    for index in 0..4 {
        let scene = gen.scene(3, index);
        let (h, w) = (scene.disparity.shape()[0], scene.disparity.shape()[1]);
        assert!(scene.layers.len() >= 5, "background plus at least 4 shapes");
        for i in 0..h * w {
            let (x, y) = ((i % w) as f64, (i / w) as f64);
            // Left view.
            let k = usize::from(scene.left_layer[i]);
            let layer = &scene.layers[k];
            assert!(layer.shape.contains(x, y));
            let d = layer.plane.a + layer.plane.b * x + layer.plane.c * y;
            assert_eq!(scene.disparity.data()[i], d as f32, "ground truth at {i}");
            for (j, other) in scene.layers.iter().enumerate() {
                if j != k && other.shape.contains(x, y) {
                    assert!(
                        other.plane.at(x, y) <= d,
                        "left {i}: layer {j} is nearer than {k}"
                    );
                }
            }
            // Right view.
            let k = usize::from(scene.right_layer[i]);
            let p = scene.layers[k].plane;
            let x_l = (x + p.a + p.c * y) / (1.0 - p.b);
            assert!(scene.layers[k].shape.contains(x_l, y), "right {i}");
            assert!(
                nearest_other(&scene.layers, x, y, k) <= x_l - x,
                "right {i}: a layer nearer than {k}"
            );
        }
        // Every warp-mask pixel is non-occluded, except where an occluder thinner than a pixel
        // falls between the two right pixels the warp reads.
        let errors = warp_errors(&scene, 0.0);
        let in_mask = errors.iter().filter(|e| e.is_some()).count();
        let both = errors
            .iter()
            .zip(scene.nonoccluded.data())
            .filter(|(e, &n)| e.is_some() && n == 1.0)
            .count();
        assert!(both as f64 >= 0.995 * in_mask as f64, "{both} of {in_mask}");
        let nonocc = scene
            .nonoccluded
            .data()
            .iter()
            .filter(|&&n| n == 1.0)
            .count();
        assert!(nonocc as f64 <= 1.02 * in_mask as f64 + 0.02 * (h * w) as f64);
    }
}

/// An independent check of the right view's occlusion logic by forward projection: every
/// surface is sampled densely in the *left* image (1/64 pixel steps), each sample is projected
/// to `x_r = x − d` and the nearest sample hitting each right pixel centre (within 1/64 px) is
/// kept. Away from outlines the result must name the layer the generator chose.
#[test]
fn right_view_occlusion_agrees_with_forward_projection() {
    let params = SceneParams {
        width: 96,
        height: 48,
        ..smooth_params(4.0)
    };
    let gen = generator(params, Photos::none());
    let step = 1.0 / 64.0;
    for index in 0..3 {
        let scene = gen.scene(21, index);
        let (h, w) = (48, 96);
        let (mut agree, mut hit) = (0, 0);
        for y in 0..h {
            let yf = y as f64;
            // (disparity, layer) of the nearest sample landing on each right pixel.
            let mut best = vec![(f64::NEG_INFINITY, usize::MAX); w];
            for (k, layer) in scene.layers.iter().enumerate() {
                let mut x = -4.0;
                while x < (w + 90) as f64 {
                    if layer.shape.contains(x, yf) {
                        let d = layer.plane.at(x, yf);
                        let xr = x - d;
                        let px = xr.round();
                        if (xr - px).abs() <= step && (0.0..w as f64).contains(&px) {
                            let slot = &mut best[px as usize];
                            if d > slot.0 {
                                *slot = (d, k);
                            }
                        }
                    }
                    x += step;
                }
            }
            for (x, &(_, k)) in best.iter().enumerate() {
                if k != usize::MAX {
                    hit += 1;
                    agree += usize::from(usize::from(scene.right_layer[y * w + x]) == k);
                }
            }
        }
        println!("scene {index}: {agree} of {hit} right pixels agree");
        assert!(hit as f64 > 0.99 * (h * w) as f64, "{hit} pixels hit");
        assert!(agree as f64 >= 0.99 * hit as f64, "{agree} of {hit} agree");
    }
}

/// One plane, no shapes: the ground truth is `a + b·x + c·y` at every pixel to f32 precision
/// (computed here in another order: `a + (b·x + c·y)`; tolerance one f32 ulp), and a point is
/// seen by both cameras exactly where `x − d ≥ 0`.
#[test]
fn single_plane_ground_truth_is_exact() {
    let params = SceneParams {
        shapes: (0, 0),
        ..SceneParams::default()
    };
    let gen = generator(params, Photos::none());
    for index in 0..8 {
        let scene = gen.scene(99, index);
        assert_eq!(scene.layers.len(), 1);
        let p = scene.layers[0].plane;
        assert!(p.b != 0.0 && p.c != 0.0, "the plane is slanted");
        let w = scene.disparity.shape()[1];
        for (i, &gt) in scene.disparity.data().iter().enumerate() {
            let (x, y) = ((i % w) as f64, (i / w) as f64);
            let d = p.a + (p.b * x + p.c * y);
            let ulp = f32::EPSILON * (d as f32).abs();
            assert!((gt - d as f32).abs() <= ulp, "pixel {i}: {gt} vs {d}");
            if (x - d).abs() > 1e-6 {
                let seen = x - d >= 0.0;
                assert_eq!(scene.nonoccluded.data()[i] == 1.0, seen, "pixel {i}");
            }
        }
        assert!(scene.right_layer.iter().all(|&k| k == 0));
    }
}

fn bits(scene: &Scene) -> Vec<u32> {
    let mut out: Vec<u32> = [
        &scene.left,
        &scene.right,
        &scene.disparity,
        &scene.nonoccluded,
    ]
    .iter()
    .flat_map(|t| t.data().iter().map(|v| v.to_bits()))
    .collect();
    out.extend(scene.left_layer.iter().map(|&k| u32::from(k)));
    out.extend(scene.right_layer.iter().map(|&k| u32::from(k)));
    out
}

fn in_pool<R: Send>(threads: usize, f: impl FnOnce() -> R + Send) -> R {
    rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()
        .expect("thread pool")
        .install(f)
}

/// Scene `(s, i)` is the same bits made twice, alone or inside a batch, with 1 or 2 threads;
/// batches come back in index order.
#[test]
fn scenes_are_pure_functions_of_seed_and_index() {
    let gen = generator(SceneParams::default(), Photos::bundled().expect("textures"));
    let alone = bits(&gen.scene(7, 12));
    assert_eq!(alone, bits(&gen.scene(7, 12)));
    let one = in_pool(1, || gen.scenes(7, 10, 4));
    let two = in_pool(2, || gen.scenes(7, 10, 4));
    assert_eq!(one.len(), 4);
    for (k, (a, b)) in one.iter().zip(&two).enumerate() {
        assert_eq!(
            bits(a),
            bits(b),
            "scene {} differs between 1 and 2 threads",
            10 + k
        );
        assert_eq!(bits(a), bits(&gen.scene(7, 10 + k as u64)), "batch order");
    }
    assert_eq!(bits(&one[2]), alone);
    let batch = in_pool(2, || gen.batch(7, 10, 4));
    assert_eq!(batch.left.shape(), &[4, 3, 128, 256]);
    assert_eq!(batch.disparity.shape(), &[4, 1, 128, 256]);
    let plane = 128 * 256;
    assert_eq!(
        &batch.disparity.data()[2 * plane..3 * plane],
        one[2].disparity.data()
    );
    assert_eq!(
        &batch.right.data()[6 * plane..9 * plane],
        one[2].right.data()
    );
    assert!(batch.valid.data().iter().all(|&v| v == 1.0));
}

/// Different indices and seeds give different scenes.
#[test]
fn different_indices_give_different_scenes() {
    let gen = generator(SceneParams::default(), Photos::none());
    let base = gen.scene(1, 0);
    for other in [gen.scene(1, 1), gen.scene(2, 0), gen.scene(0, 1)] {
        assert_ne!(base.disparity, other.disparity);
        assert_ne!(base.left, other.left);
    }
}

/// Every ground-truth value lies in the configured range (default and a narrow one), the
/// images in [0, 255], and the shape count in its range.
#[test]
fn disparity_range_and_image_range_are_respected() {
    for range in [(1.0, 80.0), (10.0, 20.0)] {
        let params = SceneParams {
            disparity: range,
            ..SceneParams::default()
        };
        let gen = generator(params, Photos::none());
        let (mut lo, mut hi) = (f32::INFINITY, f32::NEG_INFINITY);
        for scene in gen.scenes(4, 0, 12) {
            assert!((5..=15).contains(&scene.layers.len()));
            for &d in scene.disparity.data() {
                assert!(
                    d >= range.0 as f32 && d <= range.1 as f32,
                    "{d} outside {range:?}"
                );
                lo = lo.min(d);
                hi = hi.max(d);
            }
            for &v in scene.left.data().iter().chain(scene.right.data()) {
                assert!((0.0..=255.0).contains(&v), "{v}");
            }
        }
        // The range is used, not just respected.
        let span = (range.1 - range.0) as f32;
        assert!(lo < range.0 as f32 + 0.25 * span && hi > range.1 as f32 - 0.25 * span);
        println!("range {range:?}: observed [{lo}, {hi}]");
    }
}

/// Photometric effects change the pixels, not the geometry: without noise and offsets every
/// view and channel is the clean one times a constant `g·g_{v,ch}` (relative spread < 1e-5 over
/// unclamped pixels), with different constants for the left and right views; noise then makes
/// pixels differ further, and everything stays in [0, 255].
#[test]
fn photometric_effects_leave_geometry_alone() {
    let with = |photometric| {
        let params = SceneParams {
            photometric,
            ..smooth_params(3.0)
        };
        generator(params, Photos::none()).scene(8, 3)
    };
    let clean = with(Photometric::none());
    let gains = with(Photometric {
        asymmetric_bias: 0.0,
        noise_sigma: (0.0, 0.0),
        ..Photometric::default()
    });
    let noisy = with(Photometric::default());
    for s in [&gains, &noisy] {
        assert_eq!(clean.disparity, s.disparity);
        assert_eq!(clean.left_layer, s.left_layer);
        assert_eq!(clean.right_layer, s.right_layer);
        for &v in s.left.data().iter().chain(s.right.data()) {
            assert!((0.0..=255.0).contains(&v));
        }
    }
    let n = clean.disparity.len();
    let factors = |a: &dmio::tensor::Tensor<f32>, b: &dmio::tensor::Tensor<f32>| -> Vec<f64> {
        (0..3)
            .map(|c| {
                let ratios: Vec<f64> = (c * n..(c + 1) * n)
                    .filter(|&i| a.data()[i] > 1.0 && b.data()[i] < 254.0)
                    .map(|i| f64::from(b.data()[i]) / f64::from(a.data()[i]))
                    .collect();
                let lo = ratios.iter().cloned().fold(f64::INFINITY, f64::min);
                let hi = ratios.iter().cloned().fold(0.0, f64::max);
                assert!(
                    ratios.len() > n / 2 && hi - lo < 1e-5 * hi,
                    "channel {c}: [{lo}, {hi}]"
                );
                lo
            })
            .collect()
    };
    let (fl, fr) = (
        factors(&clean.left, &gains.left),
        factors(&clean.right, &gains.right),
    );
    println!("left gains {fl:?}, right gains {fr:?}");
    assert!((0..3).any(|c| (fl[c] - fr[c]).abs() > 1e-3), "asymmetric");
    assert_ne!(noisy.left, gains.left);
}

/// The colour the left camera sees at `(x, y)` of `scene`: the texture of the covering layer
/// with the largest disparity there (the z-buffer of the module documentation, written again).
fn seen_left(scene: &Scene, photos: &Photos, x: f64, y: f64) -> [f64; 3] {
    let nearest = scene
        .layers
        .iter()
        .filter(|l| l.shape.contains(x, y))
        .max_by(|a, b| a.plane.at(x, y).total_cmp(&b.plane.at(x, y)))
        .unwrap();
    nearest.texture.at(x, y, photos)
}

/// The colour the right camera sees at `(x_r, y)`: among the layers containing the point where
/// the ray meets their plane, the nearest one's texture at that point.
fn seen_right(scene: &Scene, photos: &Photos, x_r: f64, y: f64) -> [f64; 3] {
    let (layer, x_l) = scene
        .layers
        .iter()
        .map(|l| (l, l.plane.left_x(x_r, y)))
        .filter(|(l, x_l)| l.shape.contains(*x_l, y))
        .max_by(|a, b| a.0.plane.at(a.1, y).total_cmp(&b.0.plane.at(b.1, y)))
        .unwrap();
    layer.texture.at(x_l, y, photos)
}

/// `supersample = 2`: every pixel of both views is the mean of what the cameras see at its four
/// sub-pixel centres `(x ± ¼, y ± ¼)`, while the ground truth, the masks, the layer ids and the
/// layers are those of the same scene rendered at the pixel centres (`supersample = 1`). The
/// tolerance 1e-3 grey levels covers the f32 rounding of the stored colours (values up to 255,
/// f32 step 1.5e-5) and a different order of the four-term sum.
#[test]
fn supersampling_averages_the_sub_pixel_centres_and_keeps_the_geometry() {
    let centre_params = SceneParams {
        height: 48,
        width: 96,
        ..smooth_params(1.5)
    };
    let params = SceneParams {
        supersample: 2,
        ..centre_params.clone()
    };
    let photos = Photos::none();
    let scene = generator(params, photos.clone()).scene(5, 2);
    let centres = generator(centre_params, photos.clone()).scene(5, 2);
    assert_eq!(scene.layers, centres.layers);
    assert_eq!(scene.disparity, centres.disparity);
    assert_eq!(scene.nonoccluded, centres.nonoccluded);
    assert_eq!(scene.left_layer, centres.left_layer);
    assert_eq!(scene.right_layer, centres.right_layer);

    let (h, w) = (48, 96);
    let mean = |seen: &dyn Fn(f64, f64) -> [f64; 3], x: f64, y: f64| -> [f64; 3] {
        let quarter = [-0.25, 0.25];
        let mut sum = [0.0; 3];
        for dy in quarter {
            for dx in quarter {
                let c = seen(x + dx, y + dy);
                (0..3).for_each(|k| sum[k] += c[k]);
            }
        }
        sum.map(|v| v / 4.0)
    };
    let mut largest_change = 0f64;
    for (view, seen) in [
        (
            &scene.left,
            &(|x, y| seen_left(&scene, &photos, x, y)) as &dyn Fn(f64, f64) -> [f64; 3],
        ),
        (&scene.right, &|x, y| seen_right(&scene, &photos, x, y)),
    ] {
        let data = view.data();
        for i in 0..h * w {
            let (x, y) = ((i % w) as f64, (i / w) as f64);
            let want = mean(seen, x, y);
            let at_centre = seen(x, y);
            for c in 0..3 {
                let got = f64::from(data[c * h * w + i]);
                assert!(
                    (got - want[c]).abs() <= 1e-3,
                    "pixel {i} channel {c}: {got} vs {}",
                    want[c]
                );
                largest_change = largest_change.max((got - at_centre[c]).abs());
            }
        }
    }
    // Edges and the 1.5-pixel noise make the mean differ from the centre's colour.
    assert!(largest_change > 10.0, "largest change {largest_change}");
}

/// The short-over-long ratio of a shape with one (ellipses, rectangles, diamonds), else `None`.
fn aspect(shape: &Shape) -> Option<f64> {
    match *shape {
        Shape::Ellipse { rx, ry, .. } => Some(ry / rx),
        Shape::Rectangle { hx, hy, .. } | Shape::Diamond { hx, hy, .. } => Some(hy / hx),
        Shape::Everywhere | Shape::Polygon { .. } => None,
    }
}

/// `shape_aspect` sets the short side over the long side of the ellipses, rectangles and
/// diamonds: every one of them lies in the range given (a single value: exactly it), by default
/// in 0.35–1; a range outside (0, 1] is refused.
#[test]
fn shape_aspect_sets_how_thin_the_shapes_are() {
    let aspects = |range: (f64, f64)| -> Vec<f64> {
        let params = SceneParams {
            height: 32,
            width: 64,
            shape_aspect: range,
            ..smooth_params(2.0)
        };
        let g = generator(params, Photos::none());
        (0..12)
            .flat_map(|i| g.scene(9, i).layers)
            .filter_map(|layer| aspect(&layer.shape))
            .collect()
    };
    let thin = aspects((0.1, 0.1));
    assert!(thin.len() > 20, "{} shapes", thin.len());
    assert!(thin.iter().all(|a| (a - 0.1).abs() < 1e-12), "{thin:?}");
    let default = aspects(SceneParams::default().shape_aspect);
    assert!(
        default.iter().all(|a| (0.35..=1.0 + 1e-12).contains(a)),
        "{default:?}"
    );
    for bad in [(0.0, 0.5), (0.5, 0.2), (0.5, 1.5)] {
        let params = SceneParams {
            shape_aspect: bad,
            ..SceneParams::default()
        };
        let err = SceneGenerator::new(params, Photos::none()).unwrap_err();
        assert!(err.0.contains("shape_aspect"), "{bad:?}: {err}");
    }
}

/// `noise_contrast` sets how textured a noise surface is: at 0 each surface is one colour (the
/// left image is constant over every layer's pixels), at the default most surfaces vary, and
/// the geometry does not depend on it.
#[test]
fn noise_contrast_sets_how_textured_the_surfaces_are() {
    let layers_that_vary = |range: (f64, f64)| -> (usize, usize) {
        let mut params = SceneParams {
            height: 32,
            width: 64,
            ..smooth_params(2.0)
        };
        params.texture.noise_contrast = range;
        let g = generator(params, Photos::none());
        let (mut varying, mut seen) = (0, 0);
        for i in 0..6 {
            let scene = g.scene(9, i);
            let plane = 32 * 64;
            let left = scene.left.data();
            for id in 0..scene.layers.len() {
                let pixels: Vec<usize> = (0..plane)
                    .filter(|&p| scene.left_layer[p] as usize == id)
                    .collect();
                let Some(&first) = pixels.first() else {
                    continue;
                };
                seen += 1;
                let differs =
                    |p: usize| (0..3).any(|c| left[c * plane + p] != left[c * plane + first]);
                varying += usize::from(pixels.iter().any(|&p| differs(p)));
            }
        }
        (varying, seen)
    };
    let (varying, seen) = layers_that_vary((0.0, 0.0));
    assert!(seen > 20 && varying == 0, "{varying} of {seen} layers vary");
    let (varying, seen) = layers_that_vary(TextureParams::default().noise_contrast);
    assert!(varying * 10 >= seen * 9, "{varying} of {seen} layers vary");

    // Another range (LO < HI) draws as many random numbers: the same geometry, other colours.
    let scenes = |range: (f64, f64)| -> Vec<Scene> {
        let mut params = SceneParams {
            height: 32,
            width: 64,
            ..SceneParams::default()
        };
        params.texture.noise_contrast = range;
        (0..4)
            .map(|i| generator(params.clone(), Photos::none()).scene(9, i))
            .collect()
    };
    for (low, default) in scenes((0.0, 0.5)).iter().zip(&scenes((0.15, 1.0))) {
        assert_eq!(low.disparity, default.disparity);
        assert_eq!(low.left_layer, default.left_layer);
        assert_ne!(low.left, default.left);
    }
}

/// `upscaled = 2`: each view is the view rendered without it, reduced by averaging 2×2 blocks
/// and enlarged back by bilinear interpolation at OpenCV's pixel centres (`(x + ½)/2 − ½` in
/// the reduced image, clamped at the borders), computed here directly in f64; the ground
/// truth, the masks and the layers are unchanged. Tolerance 1e-3 grey levels: f32 rounding of
/// values up to 255 and a different summation order.
#[test]
fn upscaled_scenes_are_reduced_and_enlarged_back_with_the_same_geometry() {
    let plain_params = SceneParams {
        height: 24,
        width: 40,
        ..SceneParams::default()
    };
    let params = SceneParams {
        upscaled: 2,
        ..plain_params.clone()
    };
    let photos = Photos::none();
    let scene = generator(params, photos.clone()).scene(3, 1);
    let plain = generator(plain_params, photos).scene(3, 1);
    assert_eq!(scene.layers, plain.layers);
    assert_eq!(scene.disparity, plain.disparity);
    assert_eq!(scene.nonoccluded, plain.nonoccluded);
    let (h, w) = (24, 40);
    for (got, full) in [(&scene.left, &plain.left), (&scene.right, &plain.right)] {
        let full = full.data();
        let reduced = |c: usize, y: usize, x: usize| -> f64 {
            let at = |dy: usize, dx: usize| f64::from(full[(c * h + 2 * y + dy) * w + 2 * x + dx]);
            (at(0, 0) + at(0, 1) + at(1, 0) + at(1, 1)) / 4.0
        };
        let taps = |i: usize, n: usize| -> (usize, usize, f64) {
            let p = ((i as f64 + 0.5) / 2.0 - 0.5).max(0.0);
            let i0 = (p.floor() as usize).min(n - 1);
            let frac = if i0 + 1 < n { p - i0 as f64 } else { 0.0 };
            (i0, (i0 + 1).min(n - 1), frac)
        };
        let mut changed = 0;
        for c in 0..3 {
            for y in 0..h {
                let (y0, y1, fy) = taps(y, h / 2);
                for x in 0..w {
                    let (x0, x1, fx) = taps(x, w / 2);
                    let top = reduced(c, y0, x0) * (1.0 - fx) + reduced(c, y0, x1) * fx;
                    let bottom = reduced(c, y1, x0) * (1.0 - fx) + reduced(c, y1, x1) * fx;
                    let want = top * (1.0 - fy) + bottom * fy;
                    let i = (c * h + y) * w + x;
                    let value = f64::from(got.data()[i]);
                    assert!(
                        (value - want).abs() <= 1e-3,
                        "{c} {y} {x}: {value} vs {want}"
                    );
                    changed += usize::from((value - f64::from(full[i])).abs() > 1.0);
                }
            }
        }
        assert!(
            changed > h * w / 20,
            "only {changed} values changed by the blur"
        );
    }
    for (upscaled, height) in [(0, 24), (5, 40), (3, 32)] {
        let bad = SceneParams {
            upscaled,
            height,
            width: 48,
            ..SceneParams::default()
        };
        let err = SceneGenerator::new(bad, Photos::none()).unwrap_err();
        assert!(err.0.contains("upscaled"), "{err}");
    }
}

/// Bad parameters are errors that name the field.
#[test]
fn invalid_parameters_are_reported() {
    let bad = SceneParams {
        shape_slant: (1.2, 0.1),
        ..SceneParams::default()
    };
    let err = SceneGenerator::new(bad, Photos::none()).unwrap_err();
    assert!(err.0.contains("shape_slant"), "{err}");
    let bad = SceneParams {
        shapes: (5, 3),
        ..SceneParams::default()
    };
    assert!(SceneGenerator::new(bad, Photos::none()).is_err());
    for supersample in [0, 5] {
        let bad = SceneParams {
            supersample,
            ..SceneParams::default()
        };
        let err = SceneGenerator::new(bad, Photos::none()).unwrap_err();
        assert!(err.0.contains("supersample"), "{err}");
    }
}

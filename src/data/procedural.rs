//! Procedural stereo scenes: an endless, reproducible stream of textured slanted planes with
//! exact ground truth (issue 7, item 1).
//!
//! A scene is a background plane covering everything plus 4–14 shapes (ellipses, rectangles,
//! diamonds, star-shaped polygons), each on its own disparity plane `d(x, y) = a + b·x + c·y`
//! ([`Plane`]) and with its own [`Texture`], a function of left-image coordinates.
//!
//! **Visibility.** Larger disparity means nearer. Each pixel shows the *nearest* surface that
//! covers it, found by comparing the surfaces' disparities *at that pixel* (a z-buffer). This is
//! painting far to near done exactly per pixel: with slanted planes a fixed paint order (e.g. by
//! mean disparity) is wrong wherever two planes cross, while the z-buffer is right everywhere, so
//! shapes may interpenetrate freely.
//! - Left pixel `(x, y)`: among the layers whose shape contains `(x, y)`, the one with the
//!   largest `d_k(x, y)`; the ground truth is that disparity and the colour is `T_k(x, y)`.
//! - Right pixel `(x_r, y)`: the right camera's ray meets layer `k`'s plane at the left column
//!   `x_l^k = (x_r + a_k + c_k·y)/(1 − b_k)` ([`Plane::left_x`]); among the layers whose shape
//!   contains `(x_l^k, y)`, the one with the largest `d_k(x_l^k, y) = x_l^k − x_r` is seen, and
//!   the colour is `T_k(x_l^k, y)`.
//!
//! Ties (equal disparities, a set of measure zero) go to the earlier layer. The ground truth, the
//! layer ids and the occlusion mask are those of the pixel centres, so the ground truth is exact
//! on every pixel.
//!
//! **Supersampling.** With [`SceneParams::supersample`] `S > 1` a pixel's colour is the mean of
//! the colours seen at its `S × S` sub-pixel centres `(x + (i + ½)/S − ½, y + (j + ½)/S − ½)`,
//! each found by the rules above: the scene rendered `S` times larger and box-downscaled, as a
//! camera's pixel integrates light. Edges then carry mixed pixels and fine texture is averaged
//! instead of aliased, as in real photographs (and in Middlebury images downscaled by a box
//! filter). `S = 1` samples the centre alone (no anti-aliasing).
//!
//! **Randomness.** Scene `i` of seed `s` draws its geometry and textures from a ChaCha8 stream
//! keyed by `(s, i, 0)` and its photometric effects from one keyed by `(s, i, 1)`
//! ([`scene_rng`]), so any scene can be made alone, in any order, on any thread, and the same
//! scene with and without photometric effects has identical geometry.

use super::resize::{box_downscale, resize_bilinear};
use super::sample::{Batch, StereoSample};
use super::shapes::{Plane, Shape};
use super::texture::{uniform, Photos, Texture, TextureParams};
use super::DataError;
use crate::tensor::Tensor;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;
use std::sync::Arc;

/// Everything that shapes the random scenes. All ranges are inclusive and sampled uniformly.
#[derive(Clone, Debug, PartialEq)]
pub struct SceneParams {
    /// Image height in pixels. Default 128.
    pub height: usize,
    /// Image width in pixels. Default 256 (the `tiny` training crop is 128×256).
    pub width: usize,
    /// Every ground-truth value lies in this range (pixels). Default `(1.0, 80.0)`: inside the
    /// `tiny` preset's `max_disp = 96` with room for a ×1.2 spatial up-scaling.
    pub disparity: (f64, f64),
    /// The background's centre disparity is drawn from the lowest `background_depth` fraction of
    /// the disparity range (so that the background tends to lie behind the shapes). Default 0.5.
    pub background_depth: f64,
    /// Maximum `|b|` and `|c|` of the background plane (disparity change per pixel in x and y;
    /// reduced if needed to keep the image inside the disparity range). Default `(0.15, 0.3)`.
    pub background_slant: (f64, f64),
    /// Number of shapes in front of the background. Default `(4, 14)`.
    pub shapes: (usize, usize),
    /// Bounding radius of a shape, as a fraction of the image height. Default `(0.06, 0.4)`.
    pub shape_radius: (f64, f64),
    /// Short side over long side of the ellipses, rectangles and diamonds. Default `(0.35, 1.0)`;
    /// a lower bound near 0 makes thin strips, like leaves and poles.
    pub shape_aspect: (f64, f64),
    /// Maximum `|b|` and `|c|` of a shape's plane (reduced if needed to keep the shape inside the
    /// disparity range). Default `(0.2, 0.2)`. Must stay below 1 (`|b| < 1`: a plane cannot
    /// occlude itself).
    pub shape_slant: (f64, f64),
    /// Colour sub-samples per pixel along each axis (1 to 4; see the module documentation).
    /// Default 1.
    pub supersample: usize,
    /// `F`: each view, after the photometric effects, reduced `F` times by box filtering and
    /// enlarged back by bilinear interpolation — a photograph `F` times smaller as `dmio infer
    /// --upscale F` shows it to the network, its fine detail lost and its edges soft. The ground
    /// truth stays that of the full-size pixel centres. 1 to 4, and `height` and `width` must be
    /// multiples of it. Default 1 (off).
    pub upscaled: usize,
    /// Noise and photograph textures.
    pub texture: TextureParams,
    /// Gain, asymmetric colour jitter and sensor noise.
    pub photometric: Photometric,
}

impl Default for SceneParams {
    fn default() -> Self {
        Self {
            height: 128,
            width: 256,
            disparity: (1.0, 80.0),
            background_depth: 0.5,
            background_slant: (0.15, 0.3),
            shapes: (4, 14),
            shape_radius: (0.06, 0.4),
            shape_aspect: (0.35, 1.0),
            shape_slant: (0.2, 0.2),
            supersample: 1,
            upscaled: 1,
            texture: TextureParams::default(),
            photometric: Photometric::default(),
        }
    }
}

/// Photometric effects applied after rendering, per view `v` and channel `ch`:
/// `out = clamp(g · g_{v,ch} · in + β_{v,ch} + σ·n, 0, 255)` with one scene gain `g`, per-view
/// colour factors `g_{v,ch}` and offsets `β_{v,ch}` drawn independently for the left and right
/// views (asymmetric jitter), and independent standard normal noise `n` per value.
#[derive(Clone, Debug, PartialEq)]
pub struct Photometric {
    /// Scene gain `g`, shared by both views. Default `(0.8, 1.2)`.
    pub gain: (f64, f64),
    /// `g_{v,ch} = 1 + U(−asymmetric_gain, asymmetric_gain)`. Default 0.05.
    pub asymmetric_gain: f64,
    /// `β_{v,ch} = U(−asymmetric_bias, asymmetric_bias)` grey levels. Default 4.0.
    pub asymmetric_bias: f64,
    /// Noise standard deviation `σ` (grey levels), one per scene. Default `(0.0, 2.0)`.
    pub noise_sigma: (f64, f64),
}

impl Default for Photometric {
    fn default() -> Self {
        Self {
            gain: (0.8, 1.2),
            asymmetric_gain: 0.05,
            asymmetric_bias: 4.0,
            noise_sigma: (0.0, 2.0),
        }
    }
}

impl Photometric {
    /// No photometric change at all (the rendered textures as they are).
    pub fn none() -> Self {
        Self {
            gain: (1.0, 1.0),
            asymmetric_gain: 0.0,
            asymmetric_bias: 0.0,
            noise_sigma: (0.0, 0.0),
        }
    }
}

/// One surface: its disparity plane, its outline in the left image and its texture.
#[derive(Clone, Debug, PartialEq)]
pub struct Layer {
    /// The surface's disparity plane over the left image.
    pub plane: Plane,
    /// Its outline in the left image (`Shape::Everywhere` for the background).
    pub shape: Shape,
    /// Its colour, a function of left-image coordinates.
    pub texture: Texture,
}

/// A rendered scene.
#[derive(Clone, Debug, PartialEq)]
pub struct Scene {
    /// Left view `[3, H, W]`, values in `[0, 255]`.
    pub left: Tensor<f32>,
    /// Right view `[3, H, W]`.
    pub right: Tensor<f32>,
    /// Exact left-view disparity `[H, W]` of the visible surface.
    pub disparity: Tensor<f32>,
    /// `[H, W]`: 1 where the left pixel's point is seen by the right camera too (its right
    /// column `x − d` lies in `[0, W − 1]` and no other surface is nearer along that ray), else 0.
    pub nonoccluded: Tensor<f32>,
    /// Index into `layers` of the surface each left pixel shows (row-major `H·W`).
    pub left_layer: Vec<u8>,
    /// Index into `layers` of the surface each right pixel shows.
    pub right_layer: Vec<u8>,
    /// The surfaces; layer 0 is the background.
    pub layers: Vec<Layer>,
}

impl Scene {
    /// The scene as a training sample (dense ground truth: valid everywhere).
    pub fn sample(&self) -> StereoSample {
        StereoSample {
            left: self.left.clone(),
            right: self.right.clone(),
            disparity: self.disparity.clone(),
            valid: Tensor::ones(self.disparity.shape()),
        }
    }

    /// [`Self::sample`] without copying the images.
    pub fn into_sample(self) -> StereoSample {
        let valid = Tensor::ones(self.disparity.shape());
        StereoSample {
            left: self.left,
            right: self.right,
            disparity: self.disparity,
            valid,
        }
    }
}

/// The generator of the scene stream: parameters plus the texture photographs.
#[derive(Clone, Debug)]
pub struct SceneGenerator {
    params: SceneParams,
    photos: Arc<Photos>,
}

/// The ChaCha8 stream for `purpose` (0 geometry and textures, 1 photometric effects) of scene
/// `index` of `seed`: the 256-bit key is `(seed, index, purpose, 0)` (little-endian words), a pure
/// function of its arguments.
pub fn scene_rng(seed: u64, index: u64, purpose: u64) -> ChaCha8Rng {
    let mut key = [0u8; 32];
    key[..8].copy_from_slice(&seed.to_le_bytes());
    key[8..16].copy_from_slice(&index.to_le_bytes());
    key[16..24].copy_from_slice(&purpose.to_le_bytes());
    ChaCha8Rng::from_seed(key)
}

impl SceneGenerator {
    /// A generator, or an error naming the first parameter out of range.
    pub fn new(params: SceneParams, photos: Photos) -> Result<Self, DataError> {
        validate(&params)?;
        Ok(Self {
            params,
            photos: Arc::new(photos),
        })
    }

    /// The parameters the scenes are drawn with.
    pub fn params(&self) -> &SceneParams {
        &self.params
    }

    /// The texture photographs.
    pub fn photos(&self) -> &Photos {
        &self.photos
    }

    /// Scene `index` of `seed`.
    pub fn scene(&self, seed: u64, index: u64) -> Scene {
        let layers = self.layers(&mut scene_rng(seed, index, 0));
        let (h, w) = (self.params.height, self.params.width);
        let (mut left, disparity, left_layer) = self.render_left(&layers);
        let (mut right, right_layer) = self.render_right(&layers);
        let nonoccluded = nonoccluded(&layers, &left_layer, w);
        self.photometric(&mut left, &mut right, &mut scene_rng(seed, index, 1));
        let upscaled = |view: Vec<f32>| {
            let f = self.params.upscaled;
            let view = Tensor::new(&[3, h, w], view);
            match f {
                1 => view,
                f => resize_bilinear(&box_downscale(&view, f), f as f64, f as f64),
            }
        };
        Scene {
            left: upscaled(left),
            right: upscaled(right),
            disparity: Tensor::new(&[h, w], disparity),
            nonoccluded: Tensor::new(&[h, w], nonoccluded),
            left_layer,
            right_layer,
            layers,
        }
    }

    /// Scenes `start, start + 1, …, start + count − 1` of `seed`, in that order, made in
    /// parallel (one rayon task per scene), so the result never depends on the thread count.
    pub fn scenes(&self, seed: u64, start: u64, count: usize) -> Vec<Scene> {
        (0..count as u64)
            .into_par_iter()
            .map(|k| self.scene(seed, start + k))
            .collect()
    }

    /// [`Self::scenes`] stacked into a batch.
    pub fn batch(&self, seed: u64, start: u64, count: usize) -> Batch {
        let samples: Vec<StereoSample> = self
            .scenes(seed, start, count)
            .into_iter()
            .map(Scene::into_sample)
            .collect();
        Batch::stack(&samples)
    }

    /// The background and the shapes.
    fn layers(&self, rng: &mut ChaCha8Rng) -> Vec<Layer> {
        let p = &self.params;
        let (w, h) = (p.width as f64, p.height as f64);
        let (lo, hi) = p.disparity;
        let slope = |rng: &mut ChaCha8Rng, max: f64| uniform(rng, (-max, max));

        let d_bg = uniform(rng, (lo, lo + p.background_depth * (hi - lo)));
        let (b, c) = (
            slope(rng, p.background_slant.0),
            slope(rng, p.background_slant.1),
        );
        let mid = ((w - 1.0) / 2.0, (h - 1.0) / 2.0);
        let background = Layer {
            plane: fitted_plane(d_bg, mid, mid, b, c, (lo, hi)),
            shape: Shape::Everywhere,
            texture: Texture::random(&p.texture, &self.photos, rng),
        };
        let n = rng.gen_range(p.shapes.0..=p.shapes.1);
        let mut layers = Vec::with_capacity(n + 1);
        layers.push(background);
        for _ in 0..n {
            let centre = (rng.gen_range(0.0..w), rng.gen_range(0.0..h));
            let radius = uniform(rng, p.shape_radius) * h;
            let shape = Shape::random(centre, radius, p.shape_aspect, rng);
            // In front of the background at its centre.
            let floor = layers[0].plane.at(centre.0, centre.1).clamp(lo, hi);
            let d0 = uniform(rng, (floor, hi));
            let (b, c) = (slope(rng, p.shape_slant.0), slope(rng, p.shape_slant.1));
            layers.push(Layer {
                plane: fitted_plane(d0, centre, (radius, radius), b, c, (lo, hi)),
                shape,
                texture: Texture::random(&p.texture, &self.photos, rng),
            });
        }
        layers
    }

    /// Left view (planar RGB), ground truth and layer ids.
    fn render_left(&self, layers: &[Layer]) -> (Vec<f32>, Vec<f32>, Vec<u8>) {
        let (h, w) = (self.params.height, self.params.width);
        let mut rgb = vec![0f32; 3 * h * w];
        let mut disparity = vec![0f32; h * w];
        let mut ids = vec![0u8; h * w];
        for y in 0..h {
            for x in 0..w {
                let (xf, yf) = (x as f64, y as f64);
                let (k, d) = nearest_at(layers, xf, yf);
                let i = y * w + x;
                let colour = self.pixel_colour(xf, yf, |xs, ys| {
                    let (k, _) = nearest_at(layers, xs, ys);
                    layers[k].texture.at(xs, ys, &self.photos)
                });
                (0..3).for_each(|c| rgb[c * h * w + i] = colour[c] as f32);
                disparity[i] = d as f32;
                ids[i] = k as u8;
            }
        }
        (rgb, disparity, ids)
    }

    /// Right view (planar RGB) and layer ids.
    fn render_right(&self, layers: &[Layer]) -> (Vec<f32>, Vec<u8>) {
        let (h, w) = (self.params.height, self.params.width);
        let mut rgb = vec![0f32; 3 * h * w];
        let mut ids = vec![0u8; h * w];
        for y in 0..h {
            for x in 0..w {
                let (xf, yf) = (x as f64, y as f64);
                let (k, _) = nearest_along_ray(layers, xf, yf);
                let i = y * w + x;
                let colour = self.pixel_colour(xf, yf, |xs, ys| {
                    let (k, x_l) = nearest_along_ray(layers, xs, ys);
                    layers[k].texture.at(x_l, ys, &self.photos)
                });
                (0..3).for_each(|c| rgb[c * h * w + i] = colour[c] as f32);
                ids[i] = k as u8;
            }
        }
        (rgb, ids)
    }

    /// The colour of pixel `(x, y)`: the mean of `seen` at its `S × S` sub-pixel centres
    /// ([`SceneParams::supersample`]; for `S = 1` the centre itself).
    fn pixel_colour(&self, x: f64, y: f64, seen: impl Fn(f64, f64) -> [f64; 3]) -> [f64; 3] {
        let s = self.params.supersample;
        let offset = |i: usize| (i as f64 + 0.5) / s as f64 - 0.5;
        let mut sum = [0.0; 3];
        for j in 0..s {
            for i in 0..s {
                let colour = seen(x + offset(i), y + offset(j));
                (0..3).for_each(|c| sum[c] += colour[c]);
            }
        }
        sum.map(|v| v / (s * s) as f64)
    }

    /// Applies [`Photometric`] to both views in place.
    fn photometric(&self, left: &mut [f32], right: &mut [f32], rng: &mut ChaCha8Rng) {
        let ph = &self.params.photometric;
        let gain = uniform(rng, ph.gain);
        let mut factor = [[0.0; 3]; 2];
        let mut bias = [[0.0; 3]; 2];
        for v in 0..2 {
            for c in 0..3 {
                factor[v][c] =
                    gain * (1.0 + uniform(rng, (-ph.asymmetric_gain, ph.asymmetric_gain)));
                bias[v][c] = uniform(rng, (-ph.asymmetric_bias, ph.asymmetric_bias));
            }
        }
        let sigma = uniform(rng, ph.noise_sigma);
        let plane = self.params.height * self.params.width;
        for (v, view) in [left, right].into_iter().enumerate() {
            for (c, values) in view.chunks_mut(plane).enumerate() {
                for value in values {
                    let noise = if sigma > 0.0 {
                        sigma * standard_normal(rng)
                    } else {
                        0.0
                    };
                    let out = factor[v][c] * f64::from(*value) + bias[v][c] + noise;
                    *value = out.clamp(0.0, 255.0) as f32;
                }
            }
        }
    }
}

/// The layer the left camera sees at `(x, y)` and its disparity there: the largest `d_k(x, y)`
/// among layers containing `(x, y)`.
fn nearest_at(layers: &[Layer], x: f64, y: f64) -> (usize, f64) {
    let mut best = (0, f64::NEG_INFINITY);
    for (k, layer) in layers.iter().enumerate() {
        if layer.shape.contains(x, y) {
            let d = layer.plane.at(x, y);
            if d > best.1 {
                best = (k, d);
            }
        }
    }
    best
}

/// The layer the right camera sees at `(x_r, y)` and the left column where its ray meets that
/// layer: the largest `d_k(x_l^k, y)` among layers containing `(x_l^k, y)`.
fn nearest_along_ray(layers: &[Layer], x_r: f64, y: f64) -> (usize, f64) {
    let mut best = (0, f64::NAN, f64::NEG_INFINITY);
    for (k, layer) in layers.iter().enumerate() {
        let x_l = layer.plane.left_x(x_r, y);
        if layer.shape.contains(x_l, y) {
            let d = layer.plane.at(x_l, y);
            if d > best.2 {
                best = (k, x_l, d);
            }
        }
    }
    (best.0, best.1)
}

/// 1 where left pixel `(x, y)` of layer `L` with disparity `d` is seen by the right camera: its
/// right column `x_r = x − d` is inside the image and no other layer along that ray is nearer.
fn nonoccluded(layers: &[Layer], ids: &[u8], w: usize) -> Vec<f32> {
    ids.iter()
        .enumerate()
        .map(|(i, &l)| {
            let (x, y) = ((i % w) as f64, (i / w) as f64);
            let l = usize::from(l);
            let d = layers[l].plane.at(x, y);
            let x_r = x - d;
            if !(0.0..=(w - 1) as f64).contains(&x_r) {
                return 0.0;
            }
            let hidden = layers.iter().enumerate().any(|(k, layer)| {
                let x_l = layer.plane.left_x(x_r, y);
                k != l && layer.shape.contains(x_l, y) && layer.plane.at(x_l, y) > d
            });
            if hidden {
                0.0
            } else {
                1.0
            }
        })
        .collect()
}

/// The plane through `d0` at `centre` with slopes `(b, c)` scaled down, if needed, so that `d`
/// stays inside `range` over the box `centre ± half` (a plane's extremes over a box are at its
/// corners: `d0 ± (|b|·half_x + |c|·half_y)`).
fn fitted_plane(
    d0: f64,
    centre: (f64, f64),
    half: (f64, f64),
    b: f64,
    c: f64,
    (lo, hi): (f64, f64),
) -> Plane {
    let reach = b.abs() * half.0 + c.abs() * half.1;
    // The small margin keeps rounding at the corners inside the range.
    let room = (d0 - lo).min(hi - d0).max(0.0) * (1.0 - 1e-9);
    let k = if reach > room { room / reach } else { 1.0 };
    Plane::through(d0, centre.0, centre.1, b * k, c * k)
}

/// A standard normal draw (Box–Muller, one of the pair).
fn standard_normal(rng: &mut ChaCha8Rng) -> f64 {
    let u1: f64 = 1.0 - rng.gen::<f64>(); // in (0, 1], so ln is finite
    let u2: f64 = rng.gen();
    (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
}

/// Checks every parameter's range.
fn validate(p: &SceneParams) -> Result<(), DataError> {
    let fail = |what: &str| Err(DataError(format!("SceneParams: {what}")));
    let range = |(lo, hi): (f64, f64)| lo.is_finite() && hi.is_finite() && lo <= hi;
    let t = &p.texture;
    let ph = &p.photometric;
    if p.height < 2 || p.width < 2 {
        return fail("height and width must be at least 2");
    }
    if !range(p.disparity) {
        return fail("disparity must be a finite range lo <= hi");
    }
    if !(0.0..=1.0).contains(&p.background_depth) {
        return fail("background_depth must lie in [0, 1]");
    }
    for (name, (sb, sc)) in [
        ("background_slant", p.background_slant),
        ("shape_slant", p.shape_slant),
    ] {
        if !(0.0..0.9).contains(&sb) || !(0.0..1e3).contains(&sc) {
            return fail(&format!("{name}: |b| must lie in [0, 0.9) and |c| be >= 0"));
        }
    }
    if p.shapes.0 > p.shapes.1 || p.shapes.1 > 254 {
        return fail("shapes must be a range lo <= hi <= 254");
    }
    let (lo, hi) = p.shape_aspect;
    if !(lo > 0.0 && lo <= hi && hi <= 1.0) {
        return fail("shape_aspect must be a range 0 < lo <= hi <= 1");
    }
    if !(1..=4).contains(&p.supersample) {
        return fail("supersample must be 1 to 4");
    }
    let f = p.upscaled;
    if !(1..=4).contains(&f) || !p.height.is_multiple_of(f) || !p.width.is_multiple_of(f) {
        return fail("upscaled must be 1 to 4 and divide height and width");
    }
    if !range(p.shape_radius) || p.shape_radius.0 <= 0.0 {
        return fail("shape_radius must be a range 0 < lo <= hi");
    }
    if !(0.0..=1.0).contains(&t.photo_fraction) {
        return fail("texture.photo_fraction must lie in [0, 1]");
    }
    if t.noise_octaves.0 < 1 || t.noise_octaves.0 > t.noise_octaves.1 || t.noise_octaves.1 > 16 {
        return fail("texture.noise_octaves must be a range 1 <= lo <= hi <= 16");
    }
    let positive = |r: (f64, f64)| range(r) && r.0 > 0.0;
    if !positive(t.noise_finest_cell) || !positive(t.noise_roughness) || !positive(t.photo_zoom) {
        return fail("texture: noise_finest_cell, noise_roughness and photo_zoom must be ranges 0 < lo <= hi");
    }
    if !range(t.noise_contrast) || t.noise_contrast.0 < 0.0 || t.noise_contrast.1 > 1.0 {
        return fail("texture.noise_contrast must be a range within [0, 1]");
    }
    if !range(t.photo_gain) || t.photo_gain.0 < 0.0 || t.photo_gain.1 > 1.0 {
        return fail("texture.photo_gain must be a range within [0, 1]");
    }
    if !positive(ph.gain) {
        return fail("photometric.gain must be a range 0 < lo <= hi");
    }
    if !(0.0..1.0).contains(&ph.asymmetric_gain) || !(0.0..=255.0).contains(&ph.asymmetric_bias) {
        return fail(
            "photometric: asymmetric_gain must lie in [0, 1), asymmetric_bias in [0, 255]",
        );
    }
    if !range(ph.noise_sigma) || ph.noise_sigma.0 < 0.0 {
        return fail("photometric.noise_sigma must be a range 0 <= lo <= hi");
    }
    Ok(())
}

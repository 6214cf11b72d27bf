//! Surface textures for procedural scenes: coloured value noise and transformed photographs.
//!
//! A texture is a colour function `T(x, y)` of the *left* image's pixel coordinates, defined on
//! the whole plane, so that the left view samples it at `(x, y)` and the right view at the left
//! coordinate that maps to its pixel. Every texture's values lie in `[0, 255]`.

use super::noise::FractalNoise;
use super::DataError;
use crate::tensor::Tensor;
use rand::Rng;
use rand_chacha::ChaCha8Rng;
use std::path::{Path, PathBuf};

/// The bundled texture photographs (`assets/textures`, with their licence table in its
/// `README.md`), by the path of the crate's source tree.
pub const BUNDLED_TEXTURE_DIR: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/assets/textures");

/// One photograph, three planes of `h·w` values in `[0, 255]`.
#[derive(Clone, Debug, PartialEq)]
pub struct Photo {
    /// Width in pixels (at least 2).
    pub width: usize,
    /// Height in pixels (at least 2).
    pub height: usize,
    /// Planar RGB, `3·height·width` values in `[0, 255]` (channel, then row, then column).
    pub data: Vec<f32>,
}

/// A set of texture photographs (possibly empty: scenes then use noise textures only).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Photos {
    /// The photographs, in file-name order when loaded from a folder.
    pub photos: Vec<Photo>,
}

impl Photos {
    /// No photographs.
    pub fn none() -> Self {
        Self::default()
    }

    /// Every `.png`, `.jpg` and `.jpeg` file in `dir`, in file-name order.
    pub fn load_dir(dir: &Path) -> Result<Self, DataError> {
        let entries = std::fs::read_dir(dir)
            .map_err(|e| DataError(format!("{}: cannot list textures: {e}", dir.display())))?;
        let mut paths: Vec<PathBuf> = entries
            .filter_map(|e| e.ok().map(|e| e.path()))
            .filter(|p| {
                let ext = p.extension().and_then(|e| e.to_str()).unwrap_or("");
                matches!(ext.to_ascii_lowercase().as_str(), "png" | "jpg" | "jpeg")
            })
            .collect();
        paths.sort();
        if paths.is_empty() {
            return Err(DataError(format!(
                "{}: no PNG or JPEG textures",
                dir.display()
            )));
        }
        let photos = paths
            .iter()
            .map(|p| {
                let image = crate::io::read_image(p).map_err(|e| DataError(e.to_string()))?;
                Ok(Self::photo(image))
            })
            .collect::<Result<_, DataError>>()?;
        Ok(Self { photos })
    }

    /// The bundled photographs of [`BUNDLED_TEXTURE_DIR`].
    pub fn bundled() -> Result<Self, DataError> {
        Self::load_dir(Path::new(BUNDLED_TEXTURE_DIR))
    }

    /// Photographs from images shaped `[3, H, W]` or `[1, 3, H, W]` with values in `[0, 255]`.
    pub fn from_images(images: Vec<Tensor<f32>>) -> Self {
        Self {
            photos: images.into_iter().map(Self::photo).collect(),
        }
    }

    fn photo(image: Tensor<f32>) -> Photo {
        let (h, w) = match image.shape() {
            [3, h, w] | [1, 3, h, w] => (*h, *w),
            s => panic!("Photos: expected an image [3, H, W] or [1, 3, H, W], got {s:?}"),
        };
        assert!(h >= 2 && w >= 2, "Photos: image {h}x{w} is too small");
        Photo {
            width: w,
            height: h,
            data: image.into_data(),
        }
    }

    /// The number of photographs.
    pub fn len(&self) -> usize {
        self.photos.len()
    }

    /// Whether there are none (scenes then use noise textures only).
    pub fn is_empty(&self) -> bool {
        self.photos.is_empty()
    }
}

/// How random textures are drawn (part of [`super::SceneParams`]).
#[derive(Clone, Debug, PartialEq)]
pub struct TextureParams {
    /// Probability that a surface gets a photograph rather than noise (when photographs are
    /// loaded). Default 0.5.
    pub photo_fraction: f64,
    /// Number of noise octaves, inclusive range. Default `(2, 5)`.
    pub noise_octaves: (usize, usize),
    /// Cell size in pixels of the finest noise octave; each coarser octave doubles it.
    /// Default `(1.5, 6.0)`.
    pub noise_finest_cell: (f64, f64),
    /// Weight ratio of each finer octave to the one before. Default `(0.35, 0.8)`.
    pub noise_roughness: (f64, f64),
    /// Contrast of a noise texture: the fraction of the way from its first random colour to its
    /// second that the noise spans. Default `(0.15, 1.0)`.
    pub noise_contrast: (f64, f64),
    /// Photograph pixels per scene pixel (above 1 shrinks the photograph). Default `(0.4, 1.6)`.
    pub photo_zoom: (f64, f64),
    /// Per-channel gain applied to a photograph (the offset is then drawn so that values stay in
    /// `[0, 255]`; unequal channel gains tint grey pictures). Default `(0.5, 1.0)`.
    pub photo_gain: (f64, f64),
}

impl Default for TextureParams {
    fn default() -> Self {
        Self {
            photo_fraction: 0.5,
            noise_octaves: (2, 5),
            noise_finest_cell: (1.5, 6.0),
            noise_roughness: (0.35, 0.8),
            noise_contrast: (0.15, 1.0),
            photo_zoom: (0.4, 1.6),
            photo_gain: (0.5, 1.0),
        }
    }
}

/// A surface texture.
#[derive(Clone, Debug, PartialEq)]
pub enum Texture {
    /// `T = c0 + n(x, y)·(c1 − c0)` for a fractal noise `n ∈ [0, 1)`.
    Noise {
        /// The fractal noise `n`.
        noise: FractalNoise,
        /// The RGB colour at `n = 0`, each channel in `[0, 255)`.
        c0: [f64; 3],
        /// The RGB colour approached as `n → 1`: `noise_contrast` of the way from `c0` to a second
        /// random colour.
        c1: [f64; 3],
    },
    /// `T = offset + gain ⊙ P(u, v)` with `(u, v) = origin + zoom·R(θ)·(x, y)`, sampling the
    /// photograph `P` bilinearly with mirrored borders.
    Photo {
        /// Index of the photograph in `Photos::photos`.
        index: usize,
        /// The photograph coordinates `(u, v)` seen at left-image `(0, 0)`, in photograph pixels.
        origin: (f64, f64),
        /// Photograph pixels per scene pixel.
        zoom: f64,
        /// `cos θ` of the photograph's rotation.
        cos: f64,
        /// `sin θ` of the photograph's rotation.
        sin: f64,
        /// Per-channel gain, drawn from `photo_gain`.
        gain: [f64; 3],
        /// Per-channel offset, grey levels in `[0, 255·(1 − gain)]`: values stay in `[0, 255]`.
        offset: [f64; 3],
    },
}

impl Texture {
    /// A random texture: a photograph with probability `photo_fraction` if any are loaded, else
    /// coloured noise.
    pub fn random(params: &TextureParams, photos: &Photos, rng: &mut ChaCha8Rng) -> Self {
        let photo = !photos.is_empty() && rng.gen_bool(params.photo_fraction.clamp(0.0, 1.0));
        if photo {
            let index = rng.gen_range(0..photos.len());
            let p = &photos.photos[index];
            let theta = rng.gen_range(0.0..std::f64::consts::TAU);
            let origin = (
                rng.gen_range(0.0..p.width as f64),
                rng.gen_range(0.0..p.height as f64),
            );
            let zoom = uniform(rng, params.photo_zoom);
            let mut gain = [0.0; 3];
            let mut offset = [0.0; 3];
            for c in 0..3 {
                gain[c] = uniform(rng, params.photo_gain);
                offset[c] = rng.gen_range(0.0..=255.0 * (1.0 - gain[c]).max(0.0));
            }
            Texture::Photo {
                index,
                origin,
                zoom,
                cos: theta.cos(),
                sin: theta.sin(),
                gain,
                offset,
            }
        } else {
            let octaves = rng.gen_range(params.noise_octaves.0..=params.noise_octaves.1);
            let finest = uniform(rng, params.noise_finest_cell);
            let roughness = uniform(rng, params.noise_roughness);
            let noise = FractalNoise::random(octaves, finest, roughness, rng);
            let contrast = uniform(rng, params.noise_contrast);
            let c0: [f64; 3] = std::array::from_fn(|_| rng.gen_range(0.0..255.0));
            let far: [f64; 3] = std::array::from_fn(|_| rng.gen_range(0.0..255.0));
            let c1 = std::array::from_fn(|c| c0[c] + contrast * (far[c] - c0[c]));
            Texture::Noise { noise, c0, c1 }
        }
    }

    /// The colour at left-image coordinates `(x, y)`.
    pub fn at(&self, x: f64, y: f64, photos: &Photos) -> [f64; 3] {
        match self {
            Texture::Noise { noise, c0, c1 } => {
                let n = noise.at(x, y);
                std::array::from_fn(|c| c0[c] + n * (c1[c] - c0[c]))
            }
            Texture::Photo {
                index,
                origin,
                zoom,
                cos,
                sin,
                gain,
                offset,
            } => {
                let u = origin.0 + zoom * (cos * x + sin * y);
                let v = origin.1 + zoom * (-sin * x + cos * y);
                let rgb = bilinear_mirrored(&photos.photos[*index], u, v);
                std::array::from_fn(|c| offset[c] + gain[c] * rgb[c])
            }
        }
    }
}

/// A uniform draw from the closed range `(lo, hi)` (`lo` itself when the range is empty).
pub(crate) fn uniform(rng: &mut ChaCha8Rng, (lo, hi): (f64, f64)) -> f64 {
    if hi > lo {
        rng.gen_range(lo..=hi)
    } else {
        lo
    }
}

/// The photograph at real pixel coordinates `(u, v)`, bilinear, mirrored at the borders so that
/// the plane is covered without seams.
fn bilinear_mirrored(p: &Photo, u: f64, v: f64) -> [f64; 3] {
    let u = mirror(u, p.width);
    let v = mirror(v, p.height);
    let (x0, y0) = (u.floor() as usize, v.floor() as usize);
    let (x1, y1) = ((x0 + 1).min(p.width - 1), (y0 + 1).min(p.height - 1));
    let (fx, fy) = (u - x0 as f64, v - y0 as f64);
    let plane = p.width * p.height;
    std::array::from_fn(|c| {
        let at = |x: usize, y: usize| f64::from(p.data[c * plane + y * p.width + x]);
        let top = at(x0, y0) + (at(x1, y0) - at(x0, y0)) * fx;
        let bottom = at(x0, y1) + (at(x1, y1) - at(x0, y1)) * fx;
        top + (bottom - top) * fy
    })
}

/// `t` folded into `[0, n − 1]` by mirroring (period `2(n − 1)`).
fn mirror(t: f64, n: usize) -> f64 {
    let last = (n - 1) as f64;
    let t = t.rem_euclid(2.0 * last);
    if t > last {
        2.0 * last - t
    } else {
        t
    }
}

//! Ground-truth disparity maps in the three formats of the benchmarks, with their validity
//! rules (spec §18.2), and the KITTI 16-bit PNG writer (spec §19).
//!
//! | format | file | disparity | invalid |
//! | --- | --- | --- | --- |
//! | `pfm` | float PFM (Middlebury, ETH3D, SceneFlow) | the value | NaN, ±inf |
//! | `png8` | 8-bit gray PNG (Middlebury 2006, e.g. Aloe) | the value | 0 |
//! | `kitti16` | 16-bit gray PNG (KITTI) | value / 256 | 0 |

use super::image::{decode, describe, write_gray16_png};
use super::pfm::read_pfm;
use super::IoError;
use crate::tensor::Tensor;
use ::image::DynamicImage;
use std::fmt;
use std::path::Path;
use std::str::FromStr;

/// A ground-truth file format.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum GtFormat {
    /// Float PFM: the value is the disparity; NaN and ±inf are invalid.
    Pfm,
    /// 8-bit gray PNG: the value is the disparity; 0 is invalid.
    Png8,
    /// 16-bit gray PNG (KITTI): the disparity is value / 256; 0 is invalid.
    Kitti16,
}

impl GtFormat {
    /// The format of the file at `path`: `pfm` for a `.pfm` name, otherwise a PNG's bit depth
    /// decides (`png8` for 8 bits, `kitti16` for 16).
    pub fn detect(path: &Path) -> Result<Self, IoError> {
        let ext = path.extension().map(|e| e.to_string_lossy().to_lowercase());
        if ext.as_deref() == Some("pfm") {
            return Ok(Self::Pfm);
        }
        match decode(path)? {
            DynamicImage::ImageLuma16(_) => Ok(Self::Kitti16),
            DynamicImage::ImageLuma8(_) => Ok(Self::Png8),
            other => Err(IoError::new(
                path,
                format!(
                    "cannot tell the ground-truth format of a {} image (a .pfm, or an 8- or 16-bit gray PNG)",
                    describe(&other)
                ),
            )),
        }
    }
}

impl FromStr for GtFormat {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "pfm" => Ok(Self::Pfm),
            "png8" => Ok(Self::Png8),
            "kitti16" => Ok(Self::Kitti16),
            other => Err(format!("unknown format {other:?} (pfm, png8, kitti16)")),
        }
    }
}

impl fmt::Display for GtFormat {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            Self::Pfm => "pfm",
            Self::Png8 => "png8",
            Self::Kitti16 => "kitti16",
        })
    }
}

/// A ground-truth map and its validity, both `[1, 1, H, W]` (valid = 1, invalid = 0; the
/// disparity of an invalid pixel is whatever the file holds, or 0).
#[derive(Clone, Debug)]
pub struct GroundTruth {
    /// The disparity `[1, 1, H, W]`, in pixels.
    pub disp: Tensor<f32>,
    /// The validity `[1, 1, H, W]`: 1 where the disparity is valid, 0 elsewhere.
    pub valid: Tensor<f32>,
}

impl GroundTruth {
    /// `(H, W)`.
    pub fn size(&self) -> (usize, usize) {
        (self.disp.shape()[2], self.disp.shape()[3])
    }
}

/// The 8- or 16-bit gray samples of a PNG, or an error naming what it is instead.
fn gray_samples(path: &Path, bits: u8) -> Result<(usize, usize, Vec<f32>), IoError> {
    let image = decode(path)?;
    let (w, h) = (image.width() as usize, image.height() as usize);
    let samples: Vec<f32> = match (&image, bits) {
        (DynamicImage::ImageLuma8(b), 8) => b.as_raw().iter().map(|&v| f32::from(v)).collect(),
        (DynamicImage::ImageLuma16(b), 16) => b.as_raw().iter().map(|&v| f32::from(v)).collect(),
        (other, _) => {
            return Err(IoError::new(
                path,
                format!(
                    "expected a {bits}-bit gray PNG for {} ground truth, found {}",
                    if bits == 8 { "png8" } else { "kitti16" },
                    describe(other)
                ),
            ))
        }
    };
    Ok((w, h, samples))
}

/// Reads a ground-truth map in `format` (see the module table).
pub fn read_disparity(path: &Path, format: GtFormat) -> Result<GroundTruth, IoError> {
    let valid_if =
        |disp: &Tensor<f32>, ok: fn(f32) -> bool| disp.map(|v| if ok(v) { 1.0 } else { 0.0 });
    match format {
        GtFormat::Pfm => {
            let disp = read_pfm(path)?;
            let valid = valid_if(&disp, f32::is_finite);
            Ok(GroundTruth { disp, valid })
        }
        GtFormat::Png8 | GtFormat::Kitti16 => {
            let bits = if format == GtFormat::Png8 { 8 } else { 16 };
            let (w, h, samples) = gray_samples(path, bits)?;
            let scale = if bits == 8 { 1.0 } else { 1.0 / 256.0 };
            let disp = Tensor::new(&[1, 1, h, w], samples).map(|v| v * scale);
            let valid = valid_if(&disp, |v| v > 0.0);
            Ok(GroundTruth { disp, valid })
        }
    }
}

/// The KITTI encoding of one disparity: `round(256·d)` clamped to `[1, 65535]` for a finite
/// `d > 0`; 0 (= invalid) for `d ≤ 0` or not finite.
pub fn kitti_sample(d: f32) -> u16 {
    if d.is_finite() && d > 0.0 {
        (f64::from(d) * 256.0).round().clamp(1.0, 65535.0) as u16
    } else {
        0
    }
}

/// Writes a one-channel map `[.., H, W]` as a KITTI 16-bit PNG ([`kitti_sample`]), atomically.
pub fn write_kitti_png(path: &Path, disp: &Tensor<f32>) -> Result<(), IoError> {
    let shape = disp.shape();
    let (h, w) = (shape[shape.len() - 2], shape[shape.len() - 1]);
    assert_eq!(disp.len(), h * w, "write_kitti_png: one map, got {shape:?}");
    let samples: Vec<u16> = disp.data().iter().map(|&d| kitti_sample(d)).collect();
    write_gray16_png(path, w, h, &samples)
}

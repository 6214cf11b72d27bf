//! Reading photographs and masks (PNG or JPEG, 8- or 16-bit, gray, gray+alpha, RGB or RGBA) as
//! float tensors, and writing 8-bit RGB and 16-bit gray PNGs atomically.

use super::{atomic::write_atomic, IoError};
use crate::tensor::Tensor;
use ::image::{DynamicImage, ImageEncoder, ImageFormat, ImageReader};
use std::path::Path;

/// One line: the `image` crate's messages may span several.
fn one_line(e: impl std::fmt::Display) -> String {
    e.to_string()
        .split_whitespace()
        .collect::<Vec<_>>()
        .join(" ")
}

/// The error of a JPEG stream that stops before its end-of-image marker: walks the marker
/// segments from SOI, skipping each scan's entropy-coded data (where `FF` is followed by `00`
/// or a restart marker), until EOI. A decoder would fill a truncated image with grey.
fn jpeg_truncation(bytes: &[u8]) -> Option<String> {
    let end = || Some("truncated JPEG: the file ends before its end-of-image marker".to_string());
    let mut i = 2; // after SOI (FF D8), which the format guess checked
    loop {
        // A marker: FF (fill bytes FF allowed) then its code.
        while bytes.get(i) == Some(&0xFF) && bytes.get(i + 1) == Some(&0xFF) {
            i += 1;
        }
        if bytes.get(i) != Some(&0xFF) {
            return match i >= bytes.len() {
                true => end(),
                false => Some(format!("corrupt JPEG: no marker at byte {i}")),
            };
        }
        let code = *bytes.get(i + 1)?;
        i += 2;
        match code {
            0xD9 => return None,            // EOI
            0x01 | 0xD0..=0xD7 => continue, // no length
            _ => {}
        }
        let len = match bytes.get(i..i + 2) {
            Some(b) => usize::from(u16::from_be_bytes([b[0], b[1]])),
            None => return end(),
        };
        i += len;
        if i > bytes.len() {
            return end();
        }
        if code == 0xDA {
            // Entropy-coded data up to the next marker that is not a stuffed byte or RST.
            loop {
                match (bytes.get(i), bytes.get(i + 1)) {
                    (Some(0xFF), Some(0x00 | 0xD0..=0xD7)) => i += 2,
                    (Some(0xFF), Some(_)) => break,
                    (Some(_), _) => i += 1,
                    (None, _) => return end(),
                }
            }
        }
    }
}

/// Decodes the PNG or JPEG at `path` (the format is taken from the content, not the name). A
/// truncated file is an error (for JPEG too, which decoders would otherwise pad).
pub fn decode(path: &Path) -> Result<DynamicImage, IoError> {
    let bytes = std::fs::read(path)
        .map_err(|e| IoError::new(path, format!("cannot read: {}", one_line(e))))?;
    let reader = ImageReader::new(std::io::Cursor::new(&bytes))
        .with_guessed_format()
        .map_err(|e| IoError::new(path, format!("cannot read: {}", one_line(e))))?;
    match reader.format() {
        Some(ImageFormat::Png) => {}
        Some(ImageFormat::Jpeg) => {
            if let Some(problem) = jpeg_truncation(&bytes) {
                return Err(IoError::new(path, problem));
            }
        }
        _ => return Err(IoError::new(path, "not a PNG or JPEG image")),
    }
    let image = reader
        .decode()
        .map_err(|e| IoError::new(path, format!("cannot decode image: {}", one_line(e))))?;
    if image.width() == 0 || image.height() == 0 {
        return Err(IoError::new(path, "image has no pixels"));
    }
    Ok(image)
}

/// A short description of the pixel type, for error messages ("8-bit RGB").
pub fn describe(image: &DynamicImage) -> String {
    let c = image.color();
    let kind = match (c.has_color(), c.has_alpha()) {
        (false, false) => "gray",
        (false, true) => "gray+alpha",
        (true, false) => "RGB",
        (true, true) => "RGBA",
    };
    let bits = c.bits_per_pixel() / u16::from(c.channel_count());
    format!("{bits}-bit {kind}")
}

/// The image at `path` as `[1, 3, H, W]` with values in `[0, 255]` (spec §4): 16-bit samples are
/// scaled by `255/65535`, gray is replicated to the three channels, alpha is dropped.
pub fn read_image(path: &Path) -> Result<Tensor<f32>, IoError> {
    let image = decode(path)?;
    let (w, h) = (image.width() as usize, image.height() as usize);
    let plane = w * h;
    let mut data = vec![0f32; 3 * plane];
    let mut fill = |channels: usize, sample: &dyn Fn(usize) -> f32| {
        for i in 0..plane {
            for c in 0..3 {
                // Gray (1 or 2 channels): the one intensity for R, G and B.
                let src = if channels < 3 { 0 } else { c };
                data[c * plane + i] = sample(i * channels + src);
            }
        }
    };
    let scale16 = 255.0 / 65535.0;
    match &image {
        DynamicImage::ImageLuma8(b) => fill(1, &|k| f32::from(b.as_raw()[k])),
        DynamicImage::ImageLumaA8(b) => fill(2, &|k| f32::from(b.as_raw()[k])),
        DynamicImage::ImageRgb8(b) => fill(3, &|k| f32::from(b.as_raw()[k])),
        DynamicImage::ImageRgba8(b) => fill(4, &|k| f32::from(b.as_raw()[k])),
        DynamicImage::ImageLuma16(b) => fill(1, &|k| f32::from(b.as_raw()[k]) * scale16),
        DynamicImage::ImageLumaA16(b) => fill(2, &|k| f32::from(b.as_raw()[k]) * scale16),
        DynamicImage::ImageRgb16(b) => fill(3, &|k| f32::from(b.as_raw()[k]) * scale16),
        DynamicImage::ImageRgba16(b) => fill(4, &|k| f32::from(b.as_raw()[k]) * scale16),
        other => {
            return Err(IoError::new(
                path,
                format!("unsupported pixel type {}", describe(other)),
            ))
        }
    }
    Ok(Tensor::new(&[1, 3, h, w], data))
}

/// A mask image at `path` as `[1, 1, H, W]` holding the first channel's values on the 8-bit
/// scale (16-bit samples scaled by `255/65535`), e.g. Middlebury's `mask0nocc.png` where 255
/// marks a non-occluded pixel.
pub fn read_mask(path: &Path) -> Result<Tensor<f32>, IoError> {
    let rgb = read_image(path)?;
    let [_, _, h, w] = rgb.shape().try_into().expect("[1, 3, H, W]");
    let mut data = rgb.into_data();
    data.truncate(h * w);
    Ok(Tensor::new(&[1, 1, h, w], data))
}

/// Writes 8-bit RGB pixels (`3·w·h` bytes, row-major) as a PNG, atomically.
pub fn write_rgb_png(path: &Path, w: usize, h: usize, rgb: &[u8]) -> Result<(), IoError> {
    assert_eq!(
        rgb.len(),
        3 * w * h,
        "write_rgb_png: {w}x{h} needs 3·w·h bytes"
    );
    let mut bytes = Vec::new();
    ::image::codecs::png::PngEncoder::new(&mut bytes)
        .write_image(rgb, w as u32, h as u32, ::image::ExtendedColorType::Rgb8)
        .map_err(|e| IoError::new(path, format!("cannot encode PNG: {}", one_line(e))))?;
    write_atomic(path, &bytes)
}

/// Writes 16-bit gray samples (`w·h`, row-major) as a PNG, atomically.
pub fn write_gray16_png(path: &Path, w: usize, h: usize, samples: &[u16]) -> Result<(), IoError> {
    assert_eq!(
        samples.len(),
        w * h,
        "write_gray16_png: {w}x{h} needs w·h samples"
    );
    // The encoder takes native-endian samples and writes PNG's big-endian order itself.
    let raw: Vec<u8> = samples.iter().flat_map(|v| v.to_ne_bytes()).collect();
    let mut bytes = Vec::new();
    ::image::codecs::png::PngEncoder::new(&mut bytes)
        .write_image(&raw, w as u32, h as u32, ::image::ExtendedColorType::L16)
        .map_err(|e| IoError::new(path, format!("cannot encode PNG: {}", one_line(e))))?;
    write_atomic(path, &bytes)
}

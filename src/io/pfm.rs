//! Portable float maps (PFM), the disparity format of Middlebury, ETH3D and SceneFlow
//! (spec §18.2): a text header `Pf` (one channel) or `PF` (three), `width height`, and a scale
//! whose sign gives the byte order (negative: little-endian), then `f32` rows stored
//! bottom-to-top. NaN and infinities are kept (they mark unknown ground truth).

use super::{atomic::write_atomic, IoError};
use crate::tensor::Tensor;
use std::path::Path;

/// The header fields and where the samples start.
struct Header {
    channels: usize,
    width: usize,
    height: usize,
    little_endian: bool,
    data_start: usize,
}

/// The next whitespace-separated token of `bytes` from `*pos` (at most 32 bytes long).
fn token<'a>(bytes: &'a [u8], pos: &mut usize) -> Option<&'a str> {
    while *pos < bytes.len() && bytes[*pos].is_ascii_whitespace() {
        *pos += 1;
    }
    let start = *pos;
    while *pos < bytes.len() && !bytes[*pos].is_ascii_whitespace() && *pos - start < 32 {
        *pos += 1;
    }
    std::str::from_utf8(&bytes[start..*pos])
        .ok()
        .filter(|t| !t.is_empty())
}

fn parse_header(bytes: &[u8]) -> Result<Header, String> {
    let mut pos = 0;
    let channels = match token(bytes, &mut pos) {
        Some("Pf") => 1,
        Some("PF") => 3,
        _ => return Err("bad PFM header: the file does not start with \"Pf\" or \"PF\"".into()),
    };
    let mut dim = |what: &str| -> Result<usize, String> {
        let t = token(bytes, &mut pos).ok_or(format!("bad PFM header: no {what}"))?;
        match t.parse::<usize>() {
            Ok(v) if v > 0 => Ok(v),
            _ => Err(format!(
                "bad PFM header: {what} {t:?} is not a positive integer"
            )),
        }
    };
    let (width, height) = (dim("width")?, dim("height")?);
    let t = token(bytes, &mut pos).ok_or("bad PFM header: no scale")?;
    let scale: f64 = t
        .parse()
        .map_err(|_| format!("bad PFM header: scale {t:?} is not a number"))?;
    if scale == 0.0 || !scale.is_finite() {
        return Err(format!(
            "bad PFM header: scale {t:?} must be a non-zero number (its sign is the byte order)"
        ));
    }
    // Exactly one whitespace byte (or CR LF) ends the header.
    match bytes.get(pos) {
        Some(b'\r') if bytes.get(pos + 1) == Some(&b'\n') => pos += 2,
        Some(c) if c.is_ascii_whitespace() => pos += 1,
        _ => return Err("bad PFM header: no line break after the scale".into()),
    }
    Ok(Header {
        channels,
        width,
        height,
        little_endian: scale < 0.0,
        data_start: pos,
    })
}

/// Decodes PFM `bytes`: `[1, 1, H, W]` in top-to-bottom row order (for `PF`, channel 0).
/// `path` only names the file in errors.
pub fn decode_pfm(bytes: &[u8], path: &Path) -> Result<Tensor<f32>, IoError> {
    let header = parse_header(bytes).map_err(|e| IoError::new(path, e))?;
    let Header {
        channels,
        width: w,
        height: h,
        ..
    } = header;
    let expected = w
        .checked_mul(h)
        .and_then(|n| n.checked_mul(4 * channels))
        .ok_or_else(|| IoError::new(path, format!("bad PFM header: {w}x{h} is too large")))?;
    let found = bytes.len() - header.data_start;
    if found != expected {
        return Err(IoError::new(
            path,
            format!(
                "wrong byte count: a {w}x{h}x{channels} PFM needs {expected} data bytes, the file has {found}"
            ),
        ));
    }
    let samples = &bytes[header.data_start..];
    let mut out = vec![0f32; w * h];
    for (y, row) in out.chunks_mut(w).enumerate() {
        // Row y from the top is stored (h − 1 − y)-th.
        let stored = (h - 1 - y) * w * channels;
        for (x, v) in row.iter_mut().enumerate() {
            let at = 4 * (stored + x * channels);
            let b: [u8; 4] = samples[at..at + 4].try_into().expect("4 bytes");
            *v = match header.little_endian {
                true => f32::from_le_bytes(b),
                false => f32::from_be_bytes(b),
            };
        }
    }
    Ok(Tensor::new(&[1, 1, h, w], out))
}

/// Reads the PFM at `path` as `[1, 1, H, W]` (see [`decode_pfm`]).
pub fn read_pfm(path: &Path) -> Result<Tensor<f32>, IoError> {
    let bytes = std::fs::read(path).map_err(|e| IoError::new(path, format!("cannot read: {e}")))?;
    decode_pfm(&bytes, path)
}

/// The PFM encoding of a `[.., H, W]` map with one channel: `Pf`, scale `-1` (little-endian),
/// rows bottom-to-top.
pub fn encode_pfm(disp: &Tensor<f32>) -> Vec<u8> {
    let shape = disp.shape();
    let (h, w) = (shape[shape.len() - 2], shape[shape.len() - 1]);
    assert_eq!(
        disp.len(),
        h * w,
        "encode_pfm: one map, got shape {shape:?}"
    );
    let mut bytes = format!("Pf\n{w} {h}\n-1\n").into_bytes();
    bytes.reserve(4 * w * h);
    for row in disp.data().chunks(w).rev() {
        bytes.extend(row.iter().flat_map(|v| v.to_le_bytes()));
    }
    bytes
}

/// Writes a one-channel map as PFM ([`encode_pfm`]), atomically.
pub fn write_pfm(path: &Path, disp: &Tensor<f32>) -> Result<(), IoError> {
    write_atomic(path, &encode_pfm(disp))
}

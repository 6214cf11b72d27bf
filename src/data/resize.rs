//! Resizing and cropping of images and disparity maps for augmentation (spec §18.3 step 3, 5).
//!
//! Maps are `[C, H, W]` or `[H, W]` tensors (a 2-D map is one channel).

use crate::tensor::Tensor;

/// `(H', W') = (round(H·s_y), round(W·s_x))`, halves to even, as OpenCV's `cv::resize` sizes its
/// output when called with scale factors.
pub fn scaled_size(h: usize, w: usize, s_y: f64, s_x: f64) -> (usize, usize) {
    let r = |n: usize, s: f64| (n as f64 * s).round_ties_even().max(0.0) as usize;
    (r(h, s_y), r(w, s_x))
}

/// Splits a `[C, H, W]` or `[H, W]` shape into `(C, H, W)`.
fn chw(shape: &[usize], op: &str) -> (usize, usize, usize) {
    match shape {
        [c, h, w] => (*c, *h, *w),
        [h, w] => (1, *h, *w),
        _ => panic!("{op}: expected a map [C, H, W] or [H, W], got {shape:?}"),
    }
}

/// The same layout as `like` (`[C, H, W]` or `[H, W]`) at a new size.
fn reshaped_like(like: &[usize], c: usize, h: usize, w: usize, data: Vec<f32>) -> Tensor<f32> {
    if like.len() == 3 {
        Tensor::new(&[c, h, w], data)
    } else {
        Tensor::new(&[h, w], data)
    }
}

/// Source index and weight of the next sample for destination `dst` along one axis, as OpenCV's
/// `INTER_LINEAR` computes them: position `(dst + 0.5)/s − 0.5` with the *requested* factor `s`,
/// clamped so that edge pixels replicate.
fn linear_taps(n_src: usize, n_dst: usize, s: f64) -> Vec<(usize, usize, f32)> {
    (0..n_dst)
        .map(|dst| {
            let pos = ((dst as f64 + 0.5) / s - 0.5) as f32;
            let i = pos.floor();
            let (mut i0, mut frac) = (i as i64, pos - i);
            if i0 < 0 {
                i0 = 0;
                frac = 0.0;
            }
            if i0 >= n_src as i64 - 1 {
                i0 = n_src as i64 - 1;
                frac = 0.0;
            }
            let i0 = i0 as usize;
            (i0, (i0 + 1).min(n_src - 1), frac)
        })
        .collect()
}

/// Bilinear resize by factors `(s_y, s_x)` to [`scaled_size`], with OpenCV `INTER_LINEAR`
/// semantics (see `linear_taps`), in `f32`.
pub fn resize_bilinear(map: &Tensor<f32>, s_y: f64, s_x: f64) -> Tensor<f32> {
    let (_, h, w) = chw(map.shape(), "resize_bilinear");
    resize_bilinear_to(map, scaled_size(h, w, s_y, s_x), s_y, s_x)
}

/// [`resize_bilinear`] by factors `(s_y, s_x)` to the size `(h2, w2)` instead of
/// [`scaled_size`]: destination pixel `d` samples source position `(d + 0.5)/s − 0.5` whatever
/// the sizes (not OpenCV's rule for a given size, which derives the factors from the sizes), so
/// that a map reduced by whole `f × f` blocks, its partial last block dropped, is enlarged back
/// onto its own pixels, the dropped rows and columns replicating the last ones.
pub fn resize_bilinear_to(
    map: &Tensor<f32>,
    (h2, w2): (usize, usize),
    s_y: f64,
    s_x: f64,
) -> Tensor<f32> {
    let (c, h, w) = chw(map.shape(), "resize_bilinear");
    assert!(
        h > 0 && w > 0,
        "resize_bilinear: empty map {:?}",
        map.shape()
    );
    let (ty, tx) = (linear_taps(h, h2, s_y), linear_taps(w, w2, s_x));
    let src = map.data();
    let mut out = vec![0f32; c * h2 * w2];
    for ch in 0..c {
        let plane = &src[ch * h * w..(ch + 1) * h * w];
        for (y, &(y0, y1, fy)) in ty.iter().enumerate() {
            let (r0, r1) = (&plane[y0 * w..(y0 + 1) * w], &plane[y1 * w..(y1 + 1) * w]);
            let row = &mut out[(ch * h2 + y) * w2..(ch * h2 + y + 1) * w2];
            for (o, &(x0, x1, fx)) in row.iter_mut().zip(&tx) {
                let top = r0[x0] * (1.0 - fx) + r0[x1] * fx;
                let bottom = r1[x0] * (1.0 - fx) + r1[x1] * fx;
                *o = top * (1.0 - fy) + bottom * fy;
            }
        }
    }
    reshaped_like(map.shape(), c, h2, w2, out)
}

/// A `[C, H, W]` or `[H, W]` map reduced by `factor` in both directions by averaging `factor ×
/// factor` blocks (in `f64`; the last partial row and column of blocks are dropped).
pub fn box_downscale(map: &Tensor<f32>, factor: usize) -> Tensor<f32> {
    let (c, h, w) = chw(map.shape(), "box_downscale");
    let (oh, ow) = (h / factor, w / factor);
    let data = map.data();
    let area = (factor * factor) as f64;
    let out = (0..c * oh * ow)
        .map(|i| {
            let (plane, y, x) = (i / (oh * ow), (i / ow) % oh, i % ow);
            let mut sum = 0.0f64;
            for dy in 0..factor {
                let row = (plane * h + y * factor + dy) * w + x * factor;
                sum += data[row..row + factor]
                    .iter()
                    .map(|&v| v as f64)
                    .sum::<f64>();
            }
            (sum / area) as f32
        })
        .collect();
    reshaped_like(map.shape(), c, oh, ow, out)
}

/// The sparse resize of spec §18.3 (sparse step 3): every valid pixel `(x, y)` (`valid ≥ 0.5`)
/// with disparity `d` moves to `(round(x·s_x), round(y·s_y))` (halves to even) with value
/// `d·s_x`, kept only if `0 < x' < W'` and `0 < y' < H'`; later pixels in row-major order
/// overwrite earlier ones. Returns the new disparity and validity `[H', W']` (0 where nothing
/// landed).
pub fn resize_sparse(
    disparity: &Tensor<f32>,
    valid: &Tensor<f32>,
    s_y: f64,
    s_x: f64,
) -> (Tensor<f32>, Tensor<f32>) {
    let (h, w) = match disparity.shape() {
        [h, w] => (*h, *w),
        s => panic!("resize_sparse: expected a disparity [H, W], got {s:?}"),
    };
    assert_eq!(
        valid.shape(),
        disparity.shape(),
        "resize_sparse: valid and disparity shapes differ"
    );
    let (h2, w2) = scaled_size(h, w, s_y, s_x);
    let mut out = vec![0f32; h2 * w2];
    let mut out_valid = vec![0f32; h2 * w2];
    // As numpy computes them (float32 coordinates times float64 factors give float64).
    for y in 0..h {
        for x in 0..w {
            let i = y * w + x;
            if valid.data()[i] < 0.5 {
                continue;
            }
            let x2 = (x as f64 * s_x).round_ties_even() as i64;
            let y2 = (y as f64 * s_y).round_ties_even() as i64;
            if x2 > 0 && x2 < w2 as i64 && y2 > 0 && y2 < h2 as i64 {
                let j = y2 as usize * w2 + x2 as usize;
                out[j] = (f64::from(disparity.data()[i]) * s_x) as f32;
                out_valid[j] = 1.0;
            }
        }
    }
    (
        Tensor::new(&[h2, w2], out),
        Tensor::new(&[h2, w2], out_valid),
    )
}

/// The window of `h × w` pixels at row `y0`, column `x0`. Panics if it leaves the map.
pub fn crop(map: &Tensor<f32>, y0: usize, x0: usize, h: usize, w: usize) -> Tensor<f32> {
    let (c, hs, ws) = chw(map.shape(), "crop");
    assert!(
        y0 + h <= hs && x0 + w <= ws,
        "crop: window {h}x{w} at ({y0}, {x0}) leaves the map {:?}",
        map.shape()
    );
    let src = map.data();
    let mut out = Vec::with_capacity(c * h * w);
    for ch in 0..c {
        for y in y0..y0 + h {
            let start = (ch * hs + y) * ws + x0;
            out.extend_from_slice(&src[start..start + w]);
        }
    }
    reshaped_like(map.shape(), c, h, w, out)
}

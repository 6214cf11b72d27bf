//! Matching descriptors that learn nothing, shared by the examples that measure how well a
//! model's own descriptors match: each pixel's descriptor scaled to unit length, so that the
//! all-pairs correlation of two such maps is a cosine similarity, and the images' 4×4 blocks as
//! descriptors on the 1/4 grid, whose cosine similarity after centring is the normalised
//! cross-correlation of the blocks.

use dmio::tensor::Tensor;

/// `f [B, C, h, w]` with each pixel's descriptor scaled to unit length (a zero descriptor stays
/// zero).
pub fn unit_columns(f: &Tensor<f32>) -> Tensor<f32> {
    let &[_, c, h, w] = f.shape() else {
        unreachable!("descriptors are [B, C, h, w]")
    };
    let d = f.data();
    // Pixel p = (b, y, x) of the map; its channel k sits at (b·C + k)·h·w + y·w + x.
    let at = |p: usize, k: usize| ((p / (h * w)) * c + k) * h * w + p % (h * w);
    let norms: Vec<f32> = (0..d.len() / c)
        .map(|p| (0..c).map(|k| d[at(p, k)].powi(2)).sum::<f32>().sqrt())
        .collect();
    Tensor::from_fn(f.shape(), |i| {
        let p = (i / (c * h * w)) * h * w + i % (h * w);
        d[i] / norms[p].max(f32::MIN_POSITIVE)
    })
}

/// Each 4×4 block of `images [B, 3, H, W]` as one descriptor of its 48 values less their mean,
/// scaled to unit length: `[B, 48, H/4, W/4]`.
pub fn block_descriptors(images: &Tensor<f32>) -> Tensor<f32> {
    let &[b, c, hh, ww] = images.shape() else {
        unreachable!("images are [B, 3, H, W]")
    };
    let (h, w, k) = (hh / 4, ww / 4, 16 * c);
    let pixels = images.data();
    // Channel j of cell (y, x) is pixel (4y + (j mod 16)/4, 4x + j mod 4) of colour j/16.
    let blocks = Tensor::from_fn(&[b, k, h, w], |i| {
        let (n, j, cell) = (i / (k * h * w), (i / (h * w)) % k, i % (h * w));
        let (y, x) = (4 * (cell / w) + (j % 16) / 4, 4 * (cell % w) + j % 4);
        pixels[((n * c + j / 16) * hh + y) * ww + x]
    });
    let d = blocks.data();
    let at = |p: usize, j: usize| ((p / (h * w)) * k + j) * h * w + p % (h * w);
    let means: Vec<f32> = (0..b * h * w)
        .map(|p| (0..k).map(|j| d[at(p, j)]).sum::<f32>() / k as f32)
        .collect();
    let centred = Tensor::from_fn(blocks.shape(), |i| {
        d[i] - means[(i / (k * h * w)) * h * w + i % (h * w)]
    });
    unit_columns(&centred)
}

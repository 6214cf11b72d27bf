//! The Aloe pair at quarter size (277×320) cut to its top-left 256×320, whose sides are multiples
//! of 32 as `Dmio::infer_aligned` needs.

use dmio::data::Batch;
use dmio::tensor::Tensor;
use dmio::train::validation::aloe_set;
use std::error::Error;
use std::path::Path;

/// The crop's height and width.
const CROP: (usize, usize) = (256, 320);

/// The repository's `assets/aloe` (found from any working directory) at quarter size: images,
/// ground truth (quarter-size pixels) and validity, cropped.
pub fn aloe_crop() -> Result<Batch, Box<dyn Error>> {
    let aloe = Path::new(env!("CARGO_MANIFEST_DIR")).join("assets/aloe");
    let pair = aloe_set(&aloe, 4)?.pairs.remove(0);
    Ok(Batch {
        left: top_left(&pair.left),
        right: top_left(&pair.right),
        disparity: top_left(&pair.disparity),
        valid: top_left(&pair.valid),
        filled: None,
    })
}

/// `[B, C, H, W]` cut to its top-left `CROP`.
fn top_left(x: &Tensor<f32>) -> Tensor<f32> {
    let &[b, c, h, w] = x.shape() else {
        unreachable!("[B, C, H, W]")
    };
    let (ch, cw) = CROP;
    let data = x.data();
    Tensor::from_fn(&[b, c, ch, cw], |i| {
        let (plane, y, xx) = (i / (ch * cw), (i / cw) % ch, i % cw);
        data[(plane * h + y) * w + xx]
    })
}

//! The Aloe pair at quarter size (277×320) with its ground truth, as one batch.

use dmio::data::Batch;
use dmio::train::validation::aloe_set;
use std::error::Error;
use std::path::Path;

/// The repository's `assets/aloe` (found from any working directory) at quarter size: images,
/// ground truth (quarter-size pixels) and validity.
pub fn aloe_quarter() -> Result<Batch, Box<dyn Error>> {
    let aloe = Path::new(env!("CARGO_MANIFEST_DIR")).join("assets/aloe");
    let pair = aloe_set(&aloe, 4)?.pairs.remove(0);
    Ok(Batch {
        left: pair.left,
        right: pair.right,
        disparity: pair.disparity,
        valid: pair.valid,
        filled: None,
    })
}

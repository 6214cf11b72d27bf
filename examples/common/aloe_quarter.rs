//! The Aloe pair at quarter size (277×320) with its ground truth, as one batch.

use dmio::data::Batch;
use dmio::train::validation::aloe_set;
use std::error::Error;
use std::path::Path;

/// `assets/aloe` at quarter size: images, ground truth (quarter-size pixels) and validity.
pub fn aloe_quarter() -> Result<Batch, Box<dyn Error>> {
    let pair = aloe_set(Path::new("assets/aloe"), 4)?.pairs.remove(0);
    Ok(Batch {
        left: pair.left,
        right: pair.right,
        disparity: pair.disparity,
        valid: pair.valid,
        filled: None,
    })
}

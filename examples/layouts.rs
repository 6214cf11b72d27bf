//! A model on the procedural scenes of two layouts (issue 8): EPE and bad-2 at N = 8 on 16 scenes
//! of the validation seed at 128×256, for the default layout (a background in the far half of
//! the disparity range behind shapes of radius 0.06–0.4 of the height) and for the near layout
//! of the fine-tuning stage (`--background-depth 1 --shape-radius 0.06 0.7`: large surfaces can
//! be near). A model that learned "large means far" fails on the second.
//!
//! ```sh
//! cargo run --release --example layouts -- weights/dmio-tiny.safetensors
//! ```

#[path = "common/model.rs"]
mod model;

use dmio::data::{Photos, SceneGenerator, SceneParams};
use dmio::train::validation::{procedural_set, score};
use model::model_from_args;
use std::error::Error;

/// Scenes per layout, as the ablation's procedural set.
const SCENES: usize = 16;
/// Update iterations at inference.
const ITERS: usize = 8;

fn main() -> Result<(), Box<dyn Error>> {
    dmio::cli::memory::keep_freed_memory();
    let net = model_from_args("layouts")?;
    let near = SceneParams {
        background_depth: 1.0,
        shape_radius: (0.06, 0.7),
        ..SceneParams::default()
    };
    for (name, params) in [("default", SceneParams::default()), ("near", near)] {
        let generator = SceneGenerator::new(params, Photos::bundled()?)?;
        let (epe, bad2) = score(&net, &procedural_set(&generator, SCENES), ITERS);
        println!("{name:8} layout: EPE {epe:.3} px, bad-2 {bad2:.2} %");
    }
    Ok(())
}

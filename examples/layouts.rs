//! A model on the procedural scenes of two layouts (issue 8): EPE and bad-2 at N = 8 on 16 scenes
//! of the validation seed at 128×256, for the default layout (a background in the far half of
//! the disparity range behind shapes of radius 0.06–0.4 of the height) and for the near layout
//! of the fine-tuning stage (`--background-depth 1 --shape-radius 0.06 0.7`: large surfaces can
//! be near). A model that learned "large means far" fails on the second.
//!
//! ```sh
//! cargo run --release --example layouts -- weights/dmio-tiny.safetensors
//! ```

use dmio::data::{Photos, SceneGenerator, SceneParams};
use dmio::dmio::model::Dmio;
use dmio::layers::Module;
use dmio::train::validation::{procedural_set, score};
use std::error::Error;

/// Scenes per layout, as the ablation's procedural set.
const SCENES: usize = 16;
/// Update iterations at inference.
const ITERS: usize = 8;

fn main() -> Result<(), Box<dyn Error>> {
    let path = std::env::args()
        .nth(1)
        .ok_or("usage: layouts MODEL.safetensors")?;
    let net = Dmio::<f32>::load(&path, None)?;
    net.set_training(false);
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

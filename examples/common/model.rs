//! The model a measuring example runs: the file named by its first argument.

use dmio::dmio::model::Dmio;
use dmio::layers::Module;
use std::error::Error;

/// The model file named by the first command-line argument, in inference mode (BatchNorm with its
/// running statistics); `example` names the example in the usage message.
pub fn model_from_args(example: &str) -> Result<Dmio<f32>, Box<dyn Error>> {
    let path = std::env::args()
        .nth(1)
        .ok_or(format!("usage: {example} MODEL.safetensors"))?;
    let net = Dmio::<f32>::load(&path, None)?;
    net.set_training(false);
    Ok(net)
}

//! The named intermediate tensors of one inference, for checking another backend against this
//! one (`dmio verify`). The names are those of the PyTorch mirror's fixtures; all are of the
//! padded computation (spec §4) except `final`:
//!
//! | name | shape | what |
//! |---|---|---|
//! | `feat.x4` … `feat.x32` | `[B, C, H/s, W/s]` | left MobileNet features after the decoder (§5) |
//! | `stem_2x`, `stem_4x` | | left stems (§6) |
//! | `desc.left`, `desc.right` | | descriptors (§6) |
//! | `gwc` | `[B, G, D/4, H/4, W/4]` | group-wise correlation volume (§7) |
//! | `geo_volume` | `[B, 8, D/4, H/4, W/4]` | aggregated geometry volume (§8) |
//! | `d0` | `[B, 1, H/4, W/4]` | soft-argmin initial disparity, 1/4 units (§8) |
//! | `context.l`, `hidden.l`, `gates.l.{z,r,q}` | | context network outputs per level `l` (§10) |
//! | `lookup.k` | `[B, 162, H/4, W/4]` | geometry lookup of iteration `k` (§11) |
//! | `disp.k` | `[B, 1, H/4, W/4]` | prediction after iteration `k`, 1/4 units (§15) |
//! | `disp_full.k` | `[B, 1, H, W]` | that prediction upsampled (§14), padded size |
//! | `final` | `[B, 1, H₀, W₀]` | the output of inference, cropped to the input size |

use super::model::{Dmio, Stage};
use crate::autograd::{Tape, Var};
use crate::tensor::{Float, Tensor};

impl<T: Float> Dmio<T> {
    /// Runs inference like [`Dmio::infer`] and returns every intermediate tensor of the table
    /// above, in computation order.
    pub fn trace(
        &self,
        left: &Tensor<T>,
        right: &Tensor<T>,
        iters: usize,
    ) -> Vec<(String, Tensor<T>)> {
        let mut named: Vec<(String, Tensor<T>)> = Vec::new();
        let tape = Tape::inference();
        let output = self.infer_observed(left, right, iters, &mut |stage| {
            let mut put = |name: String, v: &Var<T>| named.push((name, v.value().clone()));
            match stage {
                Stage::Encoded(e) => {
                    for (i, s) in ["x4", "x8", "x16", "x32"].iter().enumerate() {
                        put(format!("feat.{s}"), &e.features[i]);
                    }
                    put("stem_2x".into(), &e.stem_2x);
                    put("stem_4x".into(), &e.stem_4x);
                    put("desc.left".into(), &e.descriptors[0]);
                    put("desc.right".into(), &e.descriptors[1]);
                    put("gwc".into(), &e.volumes.gwc);
                    put("geo_volume".into(), &e.volumes.geometry);
                    put("d0".into(), &e.volumes.d0);
                    for l in 0..3 {
                        put(format!("context.{l}"), &e.context.context[l]);
                        put(format!("hidden.{l}"), &e.context.hidden[l]);
                        for (g, gate) in ["z", "r", "q"].iter().enumerate() {
                            put(format!("gates.{l}.{gate}"), &e.context.gates[l][g]);
                        }
                    }
                }
                Stage::Iteration {
                    k,
                    lookup,
                    disp,
                    mask,
                    stem_2x,
                } => {
                    put(format!("lookup.{k}"), lookup);
                    let disp = Var::constant(disp.clone());
                    put(format!("disp.{k}"), &disp);
                    let full = self.upsample(&tape, &disp, mask, stem_2x);
                    put(format!("disp_full.{k}"), &full);
                }
            }
        });
        named.push(("final".into(), output));
        named
    }
}

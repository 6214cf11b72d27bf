//! Training data: procedural stereo scenes and augmentation (spec §18.3, §18.6).
//!
//! Everything here depends only on [`crate::tensor`] (and [`crate::io`] to decode the texture
//! photographs). Images are `[3, H, W]` tensors with values in `[0, 255]`, disparity maps and
//! masks `[H, W]`; [`Batch::stack`] turns a list of samples into the `[B, …]` tensors the
//! network takes.
//!
//! - [`procedural`]: an endless, reproducible stream of synthetic stereo scenes (textured slanted
//!   planes with exact ground truth); scene `i` of seed `s` is a pure function of `(s, i)`.
//! - [`augment`]: the dense (Scene Flow) and sparse (KITTI) augmentors of spec §18.3, built from
//!   [`color_jitter`] and [`resize`].
//! - [`fill`]: the nearest-neighbour filling of sparse ground truth (spec §18.6).
//!
//! Every random choice is drawn from a [`ChaCha8Rng`](rand_chacha::ChaCha8Rng) the caller passes
//! in (or derives from a seed), and no result depends on the number of threads.

pub mod augment;
pub mod color_jitter;
pub mod fill;
pub mod noise;
pub mod procedural;
pub mod resize;
pub mod sample;
pub mod shapes;
pub mod texture;

pub use augment::{DenseAugmentor, SparseAugmentor};
pub use color_jitter::ColorJitter;
pub use fill::fill_nearest;
pub use procedural::{Photometric, Scene, SceneGenerator, SceneParams};
pub use sample::{Batch, StereoSample};
pub use texture::Photos;

use std::fmt;

/// A problem with data-pipeline settings or with a sample that came from outside the program
/// (e.g. an image smaller than the training crop).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct DataError(pub String);

impl fmt::Display for DataError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(&self.0)
    }
}

impl std::error::Error for DataError {}

//! Reading and writing images, disparity maps (PFM, 16-bit PNG) and dataset layouts.
//!
//! Everything here depends only on [`crate::tensor`]: images come out as `[1, 3, H, W]` tensors
//! with values in `[0, 255]`, disparity maps as `[1, 1, H, W]` tensors. Every error names the
//! file and the problem ([`IoError`]); every write is atomic ([`atomic`]).

pub mod atomic;
pub mod colormap;
pub mod datasets;
pub mod disparity;
pub mod image;
pub mod pfm;

pub use self::image::{read_image, read_mask};
pub use atomic::{check_output_path, write_atomic};
pub use disparity::{read_disparity, write_kitti_png, GroundTruth, GtFormat};
pub use pfm::{read_pfm, write_pfm};

use std::fmt;
use std::path::{Path, PathBuf};

/// A problem with a file: which file, and what is wrong with it.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct IoError {
    /// The file the problem is about.
    pub path: PathBuf,
    /// What is wrong with it.
    pub problem: String,
}

impl IoError {
    /// The error `problem` about the file at `path`.
    pub fn new(path: impl AsRef<Path>, problem: impl Into<String>) -> Self {
        Self {
            path: path.as_ref().to_path_buf(),
            problem: problem.into(),
        }
    }
}

impl fmt::Display for IoError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}: {}", self.path.display(), self.problem)
    }
}

impl std::error::Error for IoError {}

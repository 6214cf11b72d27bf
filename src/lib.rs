//! # dmio
//!
//! DMIO stereo matching ("Rethinking Iterative Stereo Matching from Diffusion Bridge Model
//! Perspective") on a from-scratch, deterministic CPU tensor and autograd core.
//!
//! The crate is layered; each layer depends only on the ones below it:
//! - [`tensor`]: contiguous n-d arrays over `f32`/`f64` and the kernels (GEMM, reductions, layout).
//! - [`autograd`]: a tape of differentiable ops, each with its forward and backward side by side.
//! - [`layers`]: modules with named parameters, built only from autograd ops.
//! - [`dmio`]: the network of the paper.
//! - [`check`]: the verification harness (finite-difference gradient checks, PyTorch fixtures).
//! - [`train`]: the training loop (AdamW, one-cycle, resumable checkpoints, learning curve).
//! - [`io`], [`eval`], [`data`], [`cli`]: images and disparity files, metrics, training data, and
//!   the `dmio` command line.

// Every public item is documented; CI's clippy (`-D warnings`) holds new ones to it.
#![warn(missing_docs)]

pub mod autograd;
pub mod check;
pub mod cli;
pub mod data;
pub mod dmio;
pub mod eval;
pub mod io;
pub mod layers;
pub mod tensor;
pub mod train;

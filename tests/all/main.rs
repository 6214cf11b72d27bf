//! The integration tests, one module per subject, compiled as a single test binary: each test
//! crate instantiates the library's generic kernels anew at `opt-level = 3`, so one crate
//! instead of 37 builds about 3x faster (measured: ~22 min → ~7 min on a slow 2-core host).
//! `cargo test --release` runs them all; `cargo test --release -- ops_conv::` one module.

#[macro_use]
mod common;

mod bridge;
mod checkpoint;
mod cli_average;
mod cli_bad_input;
mod cli_bundled;
mod cli_eval;
mod cli_infer;
mod cli_memory;
mod cli_train;
mod cli_verify;
mod config;
mod data_augment;
mod data_procedural;
mod determinism;
mod dmio_context;
mod dmio_features;
mod dmio_model;
mod dmio_refine;
mod dmio_refinement;
mod dmio_train;
mod dmio_update;
mod eval_datasets;
mod geometry;
mod harness;
mod io_formats;
mod layers_attention;
mod layers_basic;
mod layers_blocks;
mod layers_recurrent;
mod losses;
mod mirror;
mod ops_basic;
mod ops_conv;
mod ops_norm_pool;
mod ops_sampling;
mod optim;
mod props;
mod tape;
mod train;
mod upsample;
mod verify;

//! The DMIO network of the paper, one file per module (spec §2–§17).

pub mod bridge;
pub mod config;
mod config_json;
pub mod geometry;
pub mod update;
pub mod upsample;

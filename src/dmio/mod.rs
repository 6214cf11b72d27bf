//! The DMIO network of the paper, one file per module (spec §2–§17).

pub mod bridge;
pub mod bundled;
pub mod checkpoint;
pub mod config;
mod config_json;
pub mod context;
pub mod cost_volume;
pub mod ensemble;
pub mod feature;
pub mod geometry;
pub mod inference;
pub mod loss;
pub mod model;
pub mod refinement;
pub mod rescale;
pub mod trace;
pub mod update;
pub mod upsample;
pub mod verify;

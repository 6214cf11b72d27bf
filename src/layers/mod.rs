//! Modules with named parameters, built only from differentiable ops, and what trains them:
//! losses, the AdamW optimiser, gradient clipping and the learning-rate schedule.

pub mod agent_attention;
pub mod blocks;
pub mod channel_attention;
pub mod checkpoint;
pub mod conv;
pub mod gru;
pub mod loss;
pub mod mobilenet;
pub mod module;
pub mod norm;
pub mod optim;
pub mod schedule;
pub mod time_encoder;

pub use conv::{Conv, Conv2d, Conv3d, ConvSpec, Linear, WeightInit};
pub use module::{Buffer, Entry, Init, ModeSwitch, Module, StateDict};
pub use norm::{BatchNorm, ChannelLayerNorm};

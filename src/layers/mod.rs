//! Modules with named parameters, built only from differentiable ops, and what trains them:
//! the AdamW optimiser, gradient clipping and the learning-rate schedule.

pub mod checkpoint;
pub mod optim;
pub mod schedule;

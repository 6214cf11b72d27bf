//! The normalisation and pooling ops (spec §1.2, §3, §10.2): BatchNorm in training and evaluation
//! form, InstanceNorm, Restormer's channel LayerNorm, and average / max / adaptive-average
//! pooling. Kernels for both passes are in [`crate::tensor::norm_pool`].

mod layer_norm;
mod norm;
mod pool;

//! The differentiable ops, one family per file. Each file adds methods to [`Var`](super::Var):
//! the forward computes the value with `tensor` kernels and records a backward closure that
//! saves only what the derivative needs.

mod activation;
mod arith;
mod conv;
mod matmul;
mod norm_pool;
mod reduce;
mod sampling;
mod shape;
mod softmax;
mod unary;

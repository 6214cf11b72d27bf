//! Tape-based reverse-mode automatic differentiation.
//!
//! [`Tape`] records ops in creation order; [`Var`] is a value on it. Each op family lives in one file
//! under [`ops`], with its forward and backward side by side; the files add methods to [`Var`].

pub mod ops;
mod param;
mod tape;

pub use param::{zero_grad, Param};
pub use tape::{BackwardFn, Gradients, Tape, Var};

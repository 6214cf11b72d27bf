//! Kernels of the sampling ops (issue 3): resizing, the 1-D linear sampler, the 3×3 unfold, the
//! stereo cost volumes and a softmax over the disparity axis, each forward with its adjoint.
//!
//! Every backward here is written as a gather or as a scatter confined to a block that one task
//! owns (a plane, a lane, a `(batch, group)` slab), so no two tasks ever write the same element
//! and the bits never depend on the thread count.

pub mod resize;
pub mod sampler;
pub mod softmax;
pub mod unfold;
pub mod volume;

/// The `(N, C, H, W)` of a 4-D shape; panics with the op's name otherwise.
pub(crate) fn nchw(op: &str, shape: &[usize]) -> (usize, usize, usize, usize) {
    match *shape {
        [n, c, h, w] => (n, c, h, w),
        _ => panic!("{op}: expected an NCHW tensor, got shape {shape:?}"),
    }
}

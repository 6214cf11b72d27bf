//! Pooling ops on `[B, C, ...]` (spec §1.2): average pooling with padding counted in the divisor
//! (PyTorch defaults `count_include_pad=True`, `ceil_mode=False`), max pooling, adaptive average
//! pooling. Backward: average pooling spreads `g/divisor` over each window; max pooling sends `g`
//! to the first maximum of each window. Kernels: [`crate::tensor::norm_pool::pool`].

use crate::autograd::Var;
use crate::tensor::norm_pool::pool::{
    avg_pool, avg_pool_backward, max_pool, max_pool_backward, PoolGeometry,
};
use crate::tensor::Float;

impl<T: Float> Var<T> {
    /// `avg_pool2d` on `[B, C, H, W]`: mean over each `kernel` window moved by `stride`, zero
    /// `padding` counted in the divisor (always `kH·kW`); output `floor((n + 2p - k)/s) + 1`.
    /// IGEV's `pool2x` is `([3, 3], [2, 2], [1, 1])`, the pyramid pool `([1, 2], [1, 2], [0, 0])`.
    pub fn avg_pool2d(
        &self,
        kernel: [usize; 2],
        stride: [usize; 2],
        padding: [usize; 2],
    ) -> Var<T> {
        let geom = PoolGeometry::sliding("avg_pool2d", self.shape(), &kernel, &stride, &padding);
        record_avg(self, geom)
    }

    /// `avg_pool3d` on `[B, C, D, H, W]`, as [`Var::avg_pool2d`] with a depth axis.
    pub fn avg_pool3d(
        &self,
        kernel: [usize; 3],
        stride: [usize; 3],
        padding: [usize; 3],
    ) -> Var<T> {
        let geom = PoolGeometry::sliding("avg_pool3d", self.shape(), &kernel, &stride, &padding);
        record_avg(self, geom)
    }

    /// `adaptive_avg_pool2d` on `[B, C, H, W]` to `output = [OH, OW]`: bin `i` of an axis of length
    /// `L` averages inputs `floor(i·L/O) .. ceil((i+1)·L/O)` (spec §1.2, §12.3).
    pub fn adaptive_avg_pool2d(&self, output: [usize; 2]) -> Var<T> {
        let geom = PoolGeometry::adaptive("adaptive_avg_pool2d", self.shape(), &output);
        record_avg(self, geom)
    }

    /// `max_pool2d` on `[B, C, H, W]`: maximum over each window, padding never selected. The
    /// gradient goes to the first maximum of the window in row-major scan order (PyTorch's rule).
    pub fn max_pool2d(
        &self,
        kernel: [usize; 2],
        stride: [usize; 2],
        padding: [usize; 2],
    ) -> Var<T> {
        let geom = PoolGeometry::sliding("max_pool2d", self.shape(), &kernel, &stride, &padding);
        let (y, argmax) = max_pool(self.value(), &geom);
        Var::from_op(y, &[self], move |g, _| {
            vec![Some(max_pool_backward(g, &argmax, &geom))]
        })
    }
}

fn record_avg<T: Float>(x: &Var<T>, geom: PoolGeometry) -> Var<T> {
    let y = avg_pool(x.value(), &geom);
    Var::from_op(y, &[x], move |g, _| vec![Some(avg_pool_backward(g, &geom))])
}

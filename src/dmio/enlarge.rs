//! Test-time enlargement (**not the paper's**): the network run on the pair enlarged `U` times
//! and its answer brought back, and the rule that picks `U` from a first answer.
//!
//! The network matches on a 1/4-resolution grid, and its errors scale with that grid: a pair
//! whose disparities fill only a small part of the cost volume's depth `M` is matched on cells
//! four of its pixels wide. Enlarged `U` times (bilinear), the same pair is matched on cells of
//! `4/U` of its pixels, while its disparities, `U` times larger, still fit the depth the network
//! was trained with as long as `U · d ≤ M`. [`AutoUpscale`] reads that `d` off a first run at the
//! pair's own size.

use super::model::Dmio;
use crate::data::resize::resize_bilinear;
use crate::tensor::Tensor;

/// The largest enlargement.
pub const MAX_UPSCALE: usize = 4;

/// A `[1, C, H, W]` map resized by `factor` in both directions (bilinear, [`resize_bilinear`]).
pub fn resize_map(map: &Tensor<f32>, factor: f64) -> Tensor<f32> {
    let [_, c, h, w] = map.shape().try_into().expect("resize_map: [1, C, H, W]");
    let resized = resize_bilinear(&map.clone().reshaped(&[c, h, w]), factor, factor);
    let (h2, w2) = (resized.shape()[1], resized.shape()[2]);
    resized.reshaped(&[1, c, h2, w2])
}

/// The disparity `[1, 1, U·H, U·W]` of the enlarged pair as a disparity of the pair itself:
/// sampled back (bilinear) and divided by `U`.
pub fn shrink_disparity(big: &Tensor<f32>, u: usize) -> Tensor<f32> {
    resize_map(big, 1.0 / u as f64).map(|d| d / u as f32)
}

impl Dmio<f32> {
    /// [`Dmio::infer`] on the pair `[1, 3, H, W]` enlarged `u` times, answered at the pair's size
    /// and in its pixels. The cost volume keeps the config's depth `M`, in enlarged pixels: the
    /// pair's disparities must fit in `M / u`.
    pub fn infer_upscaled(
        &self,
        left: &Tensor<f32>,
        right: &Tensor<f32>,
        iters: usize,
        u: usize,
    ) -> Tensor<f32> {
        if u == 1 {
            return self.infer(left, right, iters);
        }
        let (big_left, big_right) = (resize_map(left, u as f64), resize_map(right, u as f64));
        shrink_disparity(&self.infer(&big_left, &big_right, iters), u)
    }
}

/// The rule of `--upscale auto`: the largest `U ≤ MAX_UPSCALE` with `U · q ≤ fill · M` and
/// `U² · H · W ≤ max_pixels`, where `q` is the `quantile` of a first answer's disparities at the
/// pair's own size `H × W` and `M` the cost volume's depth; `U = 1` when not even 2 fits.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct AutoUpscale {
    /// Which quantile of the first answer stands for the pair's largest disparity, in `[0, 1]`.
    pub quantile: f64,
    /// The share of the depth `M` that `U · q` may use, in `(0, 1]`: room for the disparities
    /// beyond the quantile and for the first answer's underestimates.
    pub fill: f64,
    /// The most pixels the enlarged pair may have (memory and time grow with them).
    pub max_pixels: usize,
}

impl AutoUpscale {
    /// The enlargement for a pair whose first answer (at `U = 1`) is `first`, with a cost
    /// volume `max_disp` deep.
    pub fn choose(&self, first: &Tensor<f32>, max_disp: usize) -> usize {
        let q = quantile(first.data(), self.quantile);
        let room = self.fill * max_disp as f64;
        let pixels = first.len();
        (1..=MAX_UPSCALE)
            .rev()
            .find(|&u| u as f64 * q <= room && u * u * pixels <= self.max_pixels)
            .unwrap_or(1)
    }
}

/// The `p`-quantile of `values` (the element of rank `⌊p·(n−1)⌋` in ascending order; NaN sorts
/// last); 0 for no values.
pub fn quantile(values: &[f32], p: f64) -> f64 {
    if values.is_empty() {
        return 0.0;
    }
    let mut sorted = values.to_vec();
    sorted.sort_by(|a, b| a.total_cmp(b));
    let rank = (p.clamp(0.0, 1.0) * (sorted.len() - 1) as f64).floor() as usize;
    sorted[rank] as f64
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn quantile_takes_the_element_of_its_rank() {
        let values = [5.0, 1.0, 4.0, 2.0, 3.0];
        assert_eq!(quantile(&values, 0.0), 1.0);
        assert_eq!(quantile(&values, 0.5), 3.0);
        assert_eq!(quantile(&values, 0.99), 4.0);
        assert_eq!(quantile(&values, 1.0), 5.0);
        assert_eq!(quantile(&[], 0.5), 0.0);
    }

    #[test]
    fn the_rule_picks_the_largest_enlargement_that_fits() {
        let rule = AutoUpscale {
            quantile: 1.0,
            fill: 0.8,
            max_pixels: 64,
        };
        let of = |d: f32| Tensor::new(&[1, 1, 1, 2], vec![d, d / 2.0]);
        // 0.8 · 96 = 76.8 px of room.
        assert_eq!(rule.choose(&of(19.0), 96), 4); // 4 · 19 = 76
        assert_eq!(rule.choose(&of(20.0), 96), 3); // 3 · 20 = 60, 4 · 20 = 80
        assert_eq!(rule.choose(&of(38.0), 96), 2);
        assert_eq!(rule.choose(&of(39.0), 96), 1); // 2 · 39 = 78
        assert_eq!(rule.choose(&of(200.0), 96), 1);
        // 2 pixels: 4² · 2 = 32 and 5² · 2 = 50 fit in 64, but 4 is the largest factor; with
        // room for 18 pixels only 3² · 2 does.
        let small = AutoUpscale {
            max_pixels: 18,
            ..rule
        };
        assert_eq!(small.choose(&of(10.0), 96), 3);
        assert_eq!(small.choose(&of(30.0), 96), 2);
    }
}

//! Test-time rescaling (**not the paper's**): the network run on the pair enlarged `U` times
//! and its answer brought back, and the rules that pick `U`, or a reduction `K` of a pair too
//! large for the cost volume, from a first answer.
//!
//! The network matches on a 1/4-resolution grid, and its errors scale with that grid: a pair
//! whose disparities fill only a small part of the cost volume's depth `M` is matched on cells
//! four of its pixels wide. Enlarged `U` times (bilinear), the same pair is matched on cells of
//! `4/U` of its pixels, while its disparities, `U` times larger, still fit the depth the network
//! was trained with as long as `U · d ≤ M`. [`AutoScale::enlargement`] reads that `d` off a first
//! run at the pair's own size. The other way round, a pair whose disparities exceed `M` must be
//! reduced: [`AutoScale::reduction`] reads them off a run at a coarse size, where they fit.

use super::model::Dmio;
use crate::data::resize::{resize_bilinear, resize_bilinear_to};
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

/// The disparity `[1, 1, H/K, W/K]` of a pair reduced `K` times by `K × K` blocks as a
/// disparity of the pair itself, `[1, 1, H, W]`: enlarged onto the blocks' pixels (bilinear,
/// [`resize_bilinear_to`]; the rows and columns of a partial last block replicate the last ones)
/// and multiplied by `K`.
pub fn enlarge_disparity(small: &Tensor<f32>, k: usize, (h, w): (usize, usize)) -> Tensor<f32> {
    let [_, _, hs, ws] = small
        .shape()
        .try_into()
        .expect("enlarge_disparity: [1, 1, H, W]");
    let plane = small.clone().reshaped(&[hs, ws]);
    let big = resize_bilinear_to(&plane, (h, w), k as f64, k as f64);
    big.map(|d| d * k as f32).reshaped(&[1, 1, h, w])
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

/// The rule of `--upscale auto` and `--downscale auto`: a pair fits the cost volume at a scale
/// where `q`, the `quantile` of its disparities, is at most `fill · M` (`M` the volume's depth)
/// and its pixels at most `max_pixels`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct AutoScale {
    /// Which quantile of the first answer stands for the pair's largest disparity, in `[0, 1]`.
    pub quantile: f64,
    /// The share of the depth `M` that `q` may use at the chosen scale, in `(0, 1]`: room for
    /// the disparities beyond the quantile and for the first answer's underestimates.
    pub fill: f64,
    /// The most pixels the pair may have at the chosen scale (memory and time grow with them).
    pub max_pixels: usize,
}

impl AutoScale {
    /// The enlargement for a pair whose first answer (at `U = 1`, `H × W`) is `first`, with a
    /// cost volume `max_disp` deep: the largest `U ≤ MAX_UPSCALE` with `U · q ≤ fill · M` and
    /// `U² · H · W ≤ max_pixels`; 1 when not even 2 fits.
    pub fn enlargement(&self, first: &Tensor<f32>, max_disp: usize) -> usize {
        let q = quantile(first.data(), self.quantile);
        let room = self.fill * max_disp as f64;
        let pixels = first.len();
        (1..=MAX_UPSCALE)
            .rev()
            .find(|&u| u as f64 * q <= room && u * u * pixels <= self.max_pixels)
            .unwrap_or(1)
    }

    /// The enlargement and the volume's depth for a network whose cost volume may be deepened
    /// from `max_disp` up to `deepest` (`Config::deepest_volume`): `U` as
    /// [`AutoScale::enlargement`] picks it for a volume `deepest` deep, and the shallowest depth
    /// that holds `U · q / fill`, a multiple of 32 between `max_disp` and `deepest` (`U = 1`:
    /// `max_disp`, the first answer's). With `deepest = max_disp`:
    /// [`AutoScale::enlargement`]'s `U` at `max_disp`.
    pub fn deepened(&self, first: &Tensor<f32>, max_disp: usize, deepest: usize) -> (usize, usize) {
        let deepest = deepest.max(max_disp);
        match self.enlargement(first, deepest) {
            1 => (1, max_disp),
            u => {
                let needed = u as f64 * quantile(first.data(), self.quantile) / self.fill;
                let depth = (needed / 32.0).ceil() as usize * 32;
                (u, depth.clamp(max_disp, deepest))
            }
        }
    }

    /// The reduction of a pair of `pixels` pixels whose answer at `1/k0` of its size is `coarse`,
    /// with a cost volume `max_disp` deep: the smallest `K ≤ k_max` with `q · k0 / K ≤ fill · M`
    /// (`q · k0`: the quantile in the pair's pixels) and `pixels / K² ≤ max_pixels`; `k_max` when
    /// none fits.
    pub fn reduction(
        &self,
        coarse: &Tensor<f32>,
        k0: usize,
        pixels: usize,
        max_disp: usize,
        k_max: usize,
    ) -> usize {
        let q = quantile(coarse.data(), self.quantile) * k0 as f64;
        let room = self.fill * max_disp as f64;
        (1..=k_max)
            .find(|&k| q <= room * k as f64 && pixels <= self.max_pixels * k * k)
            .unwrap_or(k_max)
    }
}

/// The coarse reduction `--downscale auto` first runs at: the smallest `K ≤ k_max` that leaves an
/// `H × W` pair at most `max_pixels` pixels (`⌊H/K⌋ · ⌊W/K⌋`, as a `K × K` box filter leaves it);
/// `k_max` when none does.
pub fn coarse_factor(h: usize, w: usize, max_pixels: usize, k_max: usize) -> usize {
    (1..=k_max)
        .find(|&k| (h / k) * (w / k) <= max_pixels)
        .unwrap_or(k_max)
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
    fn enlarging_whole_blocks_is_the_resize_by_the_factor() {
        // 6 × 8 reduced 2 times: every block whole, so the pair's size is the resize's.
        let small = Tensor::from_fn(&[1, 1, 3, 4], |i| (i * i % 7) as f32 + 0.25);
        let by_factor = resize_map(&small, 2.0).map(|d| d * 2.0);
        assert_eq!(
            enlarge_disparity(&small, 2, (6, 8)).data(),
            by_factor.data()
        );
        // 7 × 9: the extra row and column repeat the last ones.
        let odd = enlarge_disparity(&small, 2, (7, 9));
        assert_eq!(odd.shape(), &[1, 1, 7, 9]);
        let at = |t: &Tensor<f32>, w: usize, y: usize, x: usize| t.data()[y * w + x];
        for x in 0..8 {
            assert_eq!(at(&odd, 9, 6, x), at(&odd, 9, 5, x));
        }
        for y in 0..7 {
            assert_eq!(at(&odd, 9, y, 8), at(&odd, 9, y, 7));
        }
    }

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
        let rule = AutoScale {
            quantile: 1.0,
            fill: 0.8,
            max_pixels: 64,
        };
        let of = |d: f32| Tensor::new(&[1, 1, 1, 2], vec![d, d / 2.0]);
        // 0.8 · 96 = 76.8 px of room.
        assert_eq!(rule.enlargement(&of(19.0), 96), 4); // 4 · 19 = 76
        assert_eq!(rule.enlargement(&of(20.0), 96), 3); // 3 · 20 = 60, 4 · 20 = 80
        assert_eq!(rule.enlargement(&of(38.0), 96), 2);
        assert_eq!(rule.enlargement(&of(39.0), 96), 1); // 2 · 39 = 78
        assert_eq!(rule.enlargement(&of(200.0), 96), 1);
        // 2 pixels: 4² · 2 = 32 and 5² · 2 = 50 fit in 64, but 4 is the largest factor; with
        // room for 18 pixels only 3² · 2 does.
        let small = AutoScale {
            max_pixels: 18,
            ..rule
        };
        assert_eq!(small.enlargement(&of(10.0), 96), 3);
        assert_eq!(small.enlargement(&of(30.0), 96), 2);
    }

    #[test]
    fn a_deeper_volume_lets_the_rule_enlarge_further_as_deep_as_needed() {
        let rule = AutoScale {
            quantile: 1.0,
            fill: 0.8,
            max_pixels: 1 << 20,
        };
        let of = |d: f32| Tensor::new(&[1, 1, 1, 2], vec![d, d / 2.0]);
        // Up to 96 (the trained depth): as `enlargement`, at 96.
        assert_eq!(rule.deepened(&of(20.0), 96, 96), (3, 96));
        assert_eq!(rule.deepened(&of(20.0), 96, 64), (3, 96));
        // Up to 192 (153.6 px of room): 4 · 20 = 80 needs 80 / 0.8 = 100 px, so 128.
        assert_eq!(rule.deepened(&of(20.0), 96, 192), (4, 128));
        // 3 · 30 = 90 needs 112.5 px, so 128; 4 · 30 = 120 needs 150 > 128 but fits 160.
        assert_eq!(rule.deepened(&of(30.0), 96, 128), (3, 128));
        assert_eq!(rule.deepened(&of(30.0), 96, 160), (4, 160));
        // 4 · 10 = 40 needs 50 px: never shallower than the trained depth.
        assert_eq!(rule.deepened(&of(10.0), 96, 192), (4, 96));
        // Not even 2 fits: U = 1 at the trained depth, the first answer's.
        assert_eq!(rule.deepened(&of(300.0), 96, 192), (1, 96));
    }

    #[test]
    fn the_rule_reduces_by_the_smallest_factor_that_fits() {
        let rule = AutoScale {
            quantile: 1.0,
            fill: 0.8,
            max_pixels: 1000,
        };
        let of = |d: f32| Tensor::new(&[1, 1, 1, 2], vec![d, d / 2.0]);
        // 76.8 px of room; the answer at 1/4 of the size, so 4 · q in the pair's pixels.
        assert_eq!(rule.reduction(&of(19.0), 4, 1000, 96, 16), 1); // 76 ≤ 76.8
        assert_eq!(rule.reduction(&of(20.0), 4, 1000, 96, 16), 2); // 80 > 76.8, 40 ≤ 76.8
        assert_eq!(rule.reduction(&of(40.0), 4, 1000, 96, 16), 3); // 160 / 2 = 80, 160 / 3
        assert_eq!(rule.reduction(&of(500.0), 4, 1000, 96, 16), 16);
        // 4000 pixels: 1000 fit at K = 2 (4000 / 4), whatever the disparities.
        assert_eq!(rule.reduction(&of(1.0), 4, 4000, 96, 16), 2);
        assert_eq!(rule.reduction(&of(1.0), 4, 4001, 96, 16), 3);
    }

    #[test]
    fn the_coarse_factor_is_the_smallest_that_leaves_few_enough_pixels() {
        // Aloe, 1110 × 1282, under 2¹⁶ pixels: 1/4 leaves 277 · 320 = 88 640, 1/5 222 · 256.
        assert_eq!(coarse_factor(1110, 1282, 1 << 16, 16), 5);
        assert_eq!(coarse_factor(100, 100, 1 << 16, 16), 1);
        assert_eq!(coarse_factor(10_000, 10_000, 1 << 16, 16), 16);
    }
}

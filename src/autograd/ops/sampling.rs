//! The sampling ops (issue 3): bilinear and nearest resizing, the 1-D linear sampler of the
//! geometry lookup, the 3×3 unfold, the stereo cost volumes, ReLU6 and a softmax along the
//! strided disparity axis. Each op is one forward kernel and its own backward kernel from
//! `tensor::sampling`; shapes are NCHW unless stated.

use crate::autograd::Var;
use crate::tensor::sampling::{resize, sampler, softmax, unfold, volume};
use crate::tensor::shape::normalize_axis;
use crate::tensor::{lit, Float};
use std::rc::Rc;

impl<T: Float> Var<T> {
    /// Bilinear resize `[N, C, H, W]` → `[N, C, out_h, out_w]`, as
    /// `F.interpolate(mode="bilinear", align_corners)` (spec §1.2: with `align_corners` the source
    /// coordinate is `dst·(n_in - 1)/(n_out - 1)`, without it `(dst + 0.5)·n_in/n_out - 0.5`
    /// clamped at 0). Backward: each input plane gathers the weighted output gradients of its plane.
    pub fn interpolate_bilinear(&self, out_h: usize, out_w: usize, align_corners: bool) -> Var<T> {
        let shape = self.shape().to_vec();
        let y = resize::bilinear(self.value(), out_h, out_w, align_corners);
        Var::from_op(y, &[self], move |g, _| {
            vec![Some(resize::bilinear_backward(g, &shape, align_corners))]
        })
    }

    /// Bilinear resize by an integer `factor` in both directions (`F.interpolate(scale_factor)`
    /// for integer factors, where `n_in/n_out = 1/factor` exactly).
    pub fn upsample_bilinear(&self, factor: usize, align_corners: bool) -> Var<T> {
        let (h, w) = plane_size("upsample_bilinear", self.shape());
        self.interpolate_bilinear(h * factor, w * factor, align_corners)
    }

    /// Nearest resize `[N, C, H, W]` → `[N, C, out_h, out_w]` (`F.interpolate(mode="nearest")`:
    /// source index `min(floor(dst·n_in/n_out), n_in - 1)`; `floor(dst/f)` for an integer factor
    /// `f`, spec §1.2). Backward: each input pixel sums the gradients of the outputs that copy it.
    pub fn interpolate_nearest(&self, out_h: usize, out_w: usize) -> Var<T> {
        let shape = self.shape().to_vec();
        let y = resize::nearest(self.value(), out_h, out_w);
        Var::from_op(y, &[self], move |g, _| {
            vec![Some(resize::nearest_backward(g, &shape))]
        })
    }

    /// Nearest resize by an integer `factor` in both directions.
    pub fn upsample_nearest(&self, factor: usize) -> Var<T> {
        let (h, w) = plane_size("upsample_nearest", self.shape());
        self.interpolate_nearest(h * factor, w * factor)
    }

    /// The 1-D linear sampler with zero padding (spec §1.2, the lookup of §11.2):
    /// `self = volume [M, C, L]` (or `[M, L]`, read as `C = 1`), `coords [M, K]` in element units,
    /// result `[M, C, K]` (or `[M, K]`) with
    /// `out[m, c, k] = Σ_{j ∈ {⌊p⌋, ⌊p⌋+1}} v[m, c, j]·(1 - |p - j|)`, `p = coords[m, k]`, and
    /// `v = 0` outside `[0, L-1]` — `F.grid_sample(bilinear, zeros, align_corners=True)` on a
    /// height-1 image. Gradients flow to the volume (`Σ_k g·weight`) and to the coordinates
    /// (`Σ_c g·(v[⌊p⌋+1] - v[⌊p⌋])`); the sampler has kinks at integer `p`.
    pub fn linear_sample_1d(&self, coords: &Var<T>) -> Var<T> {
        let flat = self.shape().len() == 2;
        let volume = match *self.shape() {
            [m, l] => Rc::new(self.value().clone().reshaped(&[m, 1, l])),
            _ => self.shared(),
        };
        let p = coords.shared();
        let mut y = sampler::linear_sample(&volume, &p);
        if flat {
            let shape = [y.shape()[0], y.shape()[2]];
            y = y.reshaped(&shape);
        }
        let volume_shape = self.shape().to_vec();
        Var::from_op(y, &[self, coords], move |g, need| {
            let g = g
                .clone()
                .reshaped(&[p.shape()[0], volume.shape()[1], p.shape()[1]]);
            let gv = need[0].then(|| {
                sampler::linear_sample_backward_volume(&g, volume.shape(), &p)
                    .reshaped(&volume_shape)
            });
            let gp = need[1].then(|| sampler::linear_sample_backward_coords(&g, &volume, &p));
            vec![gv, gp]
        })
    }

    /// The 3×3 unfold with zero padding (spec §1.2, §14.1): `[B, C, H, W]` → `[B, 9C, H, W]`,
    /// channel `9c + 3(dy+1) + (dx+1)` = `x[c, y+dy, x+dx]` (0 outside), i.e.
    /// `F.unfold(x, 3, padding=1)` viewed as 4-D. Backward: each input plane gathers its 9 taps.
    pub fn unfold3x3(&self) -> Var<T> {
        let shape = self.shape().to_vec();
        Var::from_op(unfold::unfold3x3(self.value()), &[self], move |g, _| {
            vec![Some(unfold::unfold3x3_backward(g, &shape))]
        })
    }

    /// ReLU6 (spec §1.2, MobileNetV2): `min(max(x, 0), 6)` (NaN stays NaN, as in torch); the gradient passes where
    /// `0 < x < 6`, as torch's `hardtanh` backward (0 at both boundaries).
    pub fn relu6(&self) -> Var<T> {
        let six: T = lit(6.0);
        self.pointwise_from_input(
            move |x| {
                if x.is_nan() {
                    x
                } else {
                    x.max(T::zero()).min(six)
                }
            },
            move |x| {
                if x > T::zero() && x < six {
                    T::one()
                } else {
                    T::zero()
                }
            },
        )
    }

    /// Softmax along `axis` (negative counts from the end) for lanes with a large stride, such
    /// as the disparity axis 2 of a cost volume `[B, C, D, H, W]`: the same values, bit for bit,
    /// as [`Var::softmax`], computed in `D × 256`-pixel tiles so that even a single-slab volume
    /// runs in parallel with contiguous inner loops. Backward `gx = y ⊙ (g - Σ_d g ⊙ y)`.
    pub fn softmax_strided(&self, axis: isize) -> Var<T> {
        let axis = normalize_axis("softmax_strided", axis, self.shape().len());
        let y = Rc::new(softmax::softmax_strided(self.value(), axis));
        let saved = Rc::clone(&y);
        Var::from_op(y, &[self], move |g, _| {
            vec![Some(softmax::softmax_strided_backward(g, &saved, axis))]
        })
    }

    /// The group-wise correlation volume, paper Eq. (1), spec §7 (IGEV `build_gwc_volume`):
    /// `self = f_l`, `right = f_r`, both `[B, C, H, W]` → `[B, G, D, H, W]` with
    /// `C(g, d, y, x) = (G/C) Σ_{c ∈ group g} f_l(c, y, x)·f_r(c, y, x - d)` for `x ≥ d`, else 0;
    /// groups are `C/G` consecutive channels, `d = 0..max_disp-1`. Backward to both features.
    pub fn gwc_volume(&self, right: &Var<T>, groups: usize, max_disp: usize) -> Var<T> {
        let (fl, fr) = (self.shared(), right.shared());
        let y = volume::gwc_volume(&fl, &fr, groups, max_disp);
        Var::from_op(y, &[self, right], move |g, need| {
            volume::gwc_volume_backward(g, &fl, &fr, groups, [need[0], need[1]]).into()
        })
    }

    /// The all-pairs row correlation `C_A`, paper Eq. (4), spec §11.1: `self = f_l [B, C, H, W1]`,
    /// `right = f_r [B, C, H, W2]` → `[B, H, W1, W2]`,
    /// `C_A[b, y, x, x'] = Σ_c f_l[b, c, y, x]·f_r[b, c, y, x']`, unnormalised (IGEV's
    /// `CorrBlock1D.corr` without its singleton axis). Backward to both features, by GEMM.
    pub fn all_pairs_correlation(&self, right: &Var<T>) -> Var<T> {
        let (fl, fr) = (self.shared(), right.shared());
        let y = volume::all_pairs_correlation(&fl, &fr);
        Var::from_op(y, &[self, right], move |g, need| {
            volume::all_pairs_correlation_backward(g, &fl, &fr, [need[0], need[1]]).into()
        })
    }
}

/// `(H, W)` of an NCHW shape; panics with the op's name otherwise.
fn plane_size(op: &str, shape: &[usize]) -> (usize, usize) {
    match *shape {
        [_, _, h, w] => (h, w),
        _ => panic!("{op}: expected an NCHW tensor, got shape {shape:?}"),
    }
}

//! The combined geometry encoding volume and its lookup (spec §11; IGEV `core/geometry.py`;
//! paper Eq. (4) for the all-pairs correlation and Eq. (12)–(13) for the lookup).
//!
//! Built once per image pair: a 2-level pyramid of the geometry volume `C_G` (per pixel a `G×D`
//! table, pooled in pairs along `D`) and of the all-pairs row correlation `C_A` (per pixel a row of
//! `w` right-image columns, pooled in pairs). Each iteration samples 9 taps around the current
//! disparity at both levels, giving `2·9·(G + 1)` channels (162 for `G = 8`).

use crate::autograd::Var;
use crate::tensor::{lit, Float, Tensor};

/// Lookup radius `r`: taps at offsets `−r..=r`.
pub const RADIUS: usize = 4;
/// Pyramid levels.
pub const LEVELS: usize = 2;

/// The two pyramids, per pixel `m = (b·h + y)·w + x`.
pub struct GeometryVolume<T: Float> {
    /// Geometry tables per level: `[M, G, D/2^l]`.
    geometry: Vec<Var<T>>,
    /// All-pairs correlation rows per level: `[M, ⌊w/2^l⌋]`.
    correlation: Vec<Var<T>>,
    batch: usize,
    height: usize,
    width: usize,
}

/// Means of consecutive pairs along the last axis (`avg_pool [1, 2]`, spec §1.2); an odd
/// trailing element is dropped.
fn pool_pairs<T: Float>(x: &Var<T>) -> Var<T> {
    let shape = x.shape().to_vec();
    let last = shape.len() - 1;
    let half = shape[last] / 2;
    let even = x.narrow(last as isize, 0, 2 * half);
    let mut paired = shape.clone();
    paired[last] = half;
    paired.push(2);
    even.reshape(&paired).mean(&[-1], false)
}

impl<T: Float> GeometryVolume<T> {
    /// From the geometry encoding volume `C_G [B, G, D, h, w]` and the matching descriptors
    /// `f_l`, `f_r [B, C, h, w]` (spec §11.1).
    pub fn new(cost: &Var<T>, left: &Var<T>, right: &Var<T>) -> Self {
        let [b, g, d, h, w] = cost.shape().try_into().unwrap_or_else(|_| {
            panic!(
                "GeometryVolume: C_G {:?} is not [B, G, D, h, w]",
                cost.shape()
            )
        });
        let m = b * h * w;
        // G0[m][c, d] = C_G[b, c, d, y, x].
        let g0 = cost.permute(&[0, 3, 4, 1, 2]).reshape(&[m, g, d]);
        // A0[m][x'] = Σ_c f_l[c, y, x]·f_r[c, y, x'], Eq. (4), no normalisation.
        let a0 = left.all_pairs_correlation(right).reshape(&[m, w]);
        let (g1, a1) = (pool_pairs(&g0), pool_pairs(&a0));
        Self {
            geometry: vec![g0, g1],
            correlation: vec![a0, a1],
            batch: b,
            height: h,
            width: w,
        }
    }

    /// The all-pairs correlation `C_A` at level 0 (Eq. (4)): `[B·h·w, w]`, row
    /// `m = (b·h + y)·w + x` the left pixel, column the right image's `x'`.
    pub fn correlation(&self) -> &Var<T> {
        &self.correlation[0]
    }

    /// Number of lookup channels: `levels · (2r + 1) · (G + 1)`.
    pub fn channels(&self) -> usize {
        let groups = self.geometry[0].shape()[1];
        LEVELS * (2 * RADIUS + 1) * (groups + 1)
    }

    /// Spec §11.2–11.3: the lookup at the disparity `disp [B, 1, h, w]` (1/4 units; data, no
    /// gradient), `[B, 162, h, w]`. Per level `l`: geometry taps at `δ/2^l + i` along the
    /// disparity axis (channel `9c + i + r`), then correlation taps at `x/2^l − δ/2^l + i` along the
    /// right-image columns; level 0 first. Taps outside the tables read 0.
    pub fn lookup(&self, disp: &Tensor<T>) -> Var<T> {
        let (b, h, w) = (self.batch, self.height, self.width);
        assert_eq!(
            disp.shape(),
            [b, 1, h, w],
            "GeometryVolume::lookup: disparity shape"
        );
        let m = b * h * w;
        let taps = 2 * RADIUS + 1;
        let mut parts = Vec::with_capacity(2 * LEVELS);
        for level in 0..LEVELS {
            let scale: T = lit(1.0 / (1 << level) as f64);
            let offset = |k: usize| T::from_usize(k).expect("tap") - lit::<T>(RADIUS as f64);
            let d = disp.data();
            let along_disparity =
                Tensor::from_fn(&[m, taps], |i| d[i / taps] * scale + offset(i % taps));
            let along_columns = Tensor::from_fn(&[m, taps], |i| {
                let x = T::from_usize((i / taps) % w).expect("column");
                (x - d[i / taps]) * scale + offset(i % taps)
            });
            let geometry = self.geometry[level].linear_sample_1d(&Var::constant(along_disparity));
            parts.push(geometry.reshape(&[m, geometry.shape()[1] * taps]));
            parts.push(self.correlation[level].linear_sample_1d(&Var::constant(along_columns)));
        }
        let refs: Vec<&Var<T>> = parts.iter().collect();
        let features = Var::concat(&refs, 1);
        let c = features.shape()[1];
        features.reshape(&[b, h, w, c]).permute(&[0, 3, 1, 2])
    }
}

//! The 1-D linear sampler with zero padding (spec §1.2; the geometry lookup of §11.2), its adjoint
//! with respect to the sampled lanes and its derivative with respect to the coordinates.
//!
//! Layout: `volume [M, C, L]` holds `M·C` lanes of length `L`; `coords [M, K]` holds `K` positions
//! per `m`, shared by the `C` lanes of that `m`; the result is `[M, C, K]`:
//! `out[m, c, k] = S(volume[m, c, ·], coords[m, k])` with
//! `S(v, p) = Σ_{j ∈ {⌊p⌋, ⌊p⌋+1}} v[j]·(1 - |p - j|)`, `v[j] = 0` outside `[0, L-1]`.
//! This is `F.grid_sample(bilinear, padding_mode="zeros", align_corners=True)` on a height-1
//! image, with `p` in element units.

use crate::tensor::parallel::for_each_row;
use crate::tensor::{Float, Tensor};

/// The sizes `(M, C, L, K)` of a sampling; panics with both shapes if they do not fit.
pub fn sample_dims(volume: &[usize], coords: &[usize]) -> (usize, usize, usize, usize) {
    match (volume, coords) {
        (&[m, c, l], &[m2, k]) if m == m2 => (m, c, l, k),
        _ => panic!(
            "linear_sample_1d: volume {volume:?} must be [M, C, L] and coordinates {coords:?} [M, K]"
        ),
    }
}

/// The taps of position `p` in a lane of length `len`: `(j0, w0, w1)` with `j0 = ⌊p⌋`, weight
/// `w0 = 1 - (p - j0)` on `j0` and `w1 = p - j0` on `j0 + 1`; `None` if neither tap lies in
/// `[0, len - 1]` (or `p` is not finite), so the sample is 0.
fn taps<T: Float>(p: T, len: usize) -> Option<(isize, T, T)> {
    let floor = p.floor();
    let j = floor.to_f64_exact();
    if !(j >= -1.0 && j <= len as f64 - 1.0) {
        return None;
    }
    let w1 = p - floor;
    Some((j as isize, T::one() - w1, w1))
}

/// `v[j]`, or 0 outside the lane.
fn at<T: Float>(v: &[T], j: isize) -> T {
    if j >= 0 && (j as usize) < v.len() {
        v[j as usize]
    } else {
        T::zero()
    }
}

/// Forward: `[M, C, L]` sampled at `[M, K]` → `[M, C, K]`.
pub fn linear_sample<T: Float>(volume: &Tensor<T>, coords: &Tensor<T>) -> Tensor<T> {
    let (m, c, l, k) = sample_dims(volume.shape(), coords.shape());
    let mut out = Tensor::zeros(&[m, c, k]);
    for_each_row(out.data_mut(), c * k, |i, block| {
        let ps = &coords.data()[i * k..(i + 1) * k];
        for (ch, row) in block.chunks_mut(k).enumerate() {
            let v = &volume.data()[(i * c + ch) * l..(i * c + ch + 1) * l];
            for (o, &p) in row.iter_mut().zip(ps) {
                if let Some((j, w0, w1)) = taps(p, l) {
                    *o = w0 * at(v, j) + w1 * at(v, j + 1);
                }
            }
        }
    });
    out
}

/// Adjoint with respect to the volume: `gv[m, c, j] = Σ_k g[m, c, k]·(1 - |p[m, k] - j|)⁺`,
/// accumulated in `k` order inside the block of `m`, which one task owns.
pub fn linear_sample_backward_volume<T: Float>(
    g: &Tensor<T>,
    volume_shape: &[usize],
    coords: &Tensor<T>,
) -> Tensor<T> {
    let (_, c, l, k) = sample_dims(volume_shape, coords.shape());
    let mut gv = Tensor::zeros(volume_shape);
    for_each_row(gv.data_mut(), c * l, |i, block| {
        let ps = &coords.data()[i * k..(i + 1) * k];
        for (ch, lane) in block.chunks_mut(l).enumerate() {
            let gs = &g.data()[(i * c + ch) * k..(i * c + ch + 1) * k];
            for (&gk, &p) in gs.iter().zip(ps) {
                let Some((j, w0, w1)) = taps(p, l) else {
                    continue;
                };
                if j >= 0 {
                    lane[j as usize] += w0 * gk;
                }
                if ((j + 1) as usize) < l {
                    lane[(j + 1) as usize] += w1 * gk;
                }
            }
        }
    });
    gv
}

/// Derivative with respect to the coordinates: `gp[m, k] = Σ_c g[m, c, k]·(v[j0+1] - v[j0])`
/// with `j0 = ⌊p⌋` (the right derivative at integer positions, as torch's floor-based taps).
pub fn linear_sample_backward_coords<T: Float>(
    g: &Tensor<T>,
    volume: &Tensor<T>,
    coords: &Tensor<T>,
) -> Tensor<T> {
    let (_, c, l, k) = sample_dims(volume.shape(), coords.shape());
    let mut gp = Tensor::zeros(coords.shape());
    for_each_row(gp.data_mut(), k, |i, row| {
        let ps = &coords.data()[i * k..(i + 1) * k];
        for ch in 0..c {
            let v = &volume.data()[(i * c + ch) * l..(i * c + ch + 1) * l];
            let gs = &g.data()[(i * c + ch) * k..(i * c + ch + 1) * k];
            for ((o, &gk), &p) in row.iter_mut().zip(gs).zip(ps) {
                if let Some((j, _, _)) = taps(p, l) {
                    *o += gk * (at(v, j + 1) - at(v, j));
                }
            }
        }
    });
    gp
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn samples_between_and_beyond_the_ends() {
        let v = Tensor::<f64>::new(&[1, 1, 3], vec![1., 2., 4.]);
        let p = Tensor::new(&[1, 5], vec![-1.5, -0.25, 0.5, 1.75, 2.5]);
        let y = linear_sample(&v, &p);
        assert_eq!(y.data(), &[0., 0.75, 1.5, 3.5, 2.0]);
    }
}

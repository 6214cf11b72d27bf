//! Nearest-neighbour filling of sparse ground truth (spec §18.6, DMIO's KITTI resolution).
//!
//! Each invalid pixel takes the value of the Euclidean-nearest valid pixel; among equally near
//! valid pixels the first in row-major (scan) order wins. The result `D_gt_filled` feeds only the
//! bridge target and the SSIM loss; the pixel losses keep the sparse mask.
//!
//! Exact in two passes. (1) For every column `x` and row `y`, the nearest valid row `g(x, y)`
//! in that column (the upper one on a tie, as it comes first in scan order). (2) For every
//! pixel, the nearest valid pixel overall lies in some column `x'` at row `g(x', y)` — any valid
//! pixel of column `x'` is at least that far — so it is the minimum over columns of
//! `((x − x')² + (y − g)², g, x')`, compared lexicographically (distance, then row, then column:
//! scan order). Columns are visited outwards from `x` and the search stops once `(x − x')²`
//! exceeds the best squared distance, which keeps the cost near `O(H·W·r)` for holes of radius
//! `r`.

use crate::tensor::Tensor;

/// `disparity` `[H, W]` with every pixel where `valid < 0.5` replaced by the value of the
/// nearest valid pixel (ties: scan order). `None` if no pixel is valid (spec §18.6: the caller
/// then uses `D̄0` as the bridge target and skips the SSIM term).
pub fn fill_nearest(disparity: &Tensor<f32>, valid: &Tensor<f32>) -> Option<Tensor<f32>> {
    let (h, w) = match disparity.shape() {
        [h, w] => (*h, *w),
        s => panic!("fill_nearest: expected a disparity [H, W], got {s:?}"),
    };
    assert_eq!(
        valid.shape(),
        disparity.shape(),
        "fill_nearest: valid and disparity shapes differ"
    );
    let ok: Vec<bool> = valid.data().iter().map(|&v| v >= 0.5).collect();
    if !ok.iter().any(|&v| v) {
        return None;
    }
    let nearest_row = nearest_valid_rows(&ok, h, w);
    let src = disparity.data();
    let mut out = src.to_vec();
    for y in 0..h {
        for x in 0..w {
            if ok[y * w + x] {
                continue;
            }
            // (squared distance, row, column) of the best valid pixel so far.
            let mut best: Option<(usize, usize, usize)> = None;
            for k in 0..w {
                if let Some((d2, _, _)) = best {
                    if k * k > d2 {
                        break;
                    }
                }
                let left = x.checked_sub(k);
                let right = (k > 0 && x + k < w).then_some(x + k);
                for xc in [left, right].into_iter().flatten() {
                    if let Some(yc) = nearest_row[xc * h + y] {
                        let candidate = (k * k + yc.abs_diff(y).pow(2), yc, xc);
                        if best.is_none_or(|b| candidate < b) {
                            best = Some(candidate);
                        }
                    }
                }
            }
            let (_, yc, xc) = best.expect("some pixel is valid");
            out[y * w + x] = src[yc * w + xc];
        }
    }
    Some(Tensor::new(&[h, w], out))
}

/// For column `x` and row `y` (stored at `x·h + y`), the nearest valid row of that column, the
/// upper one on a tie; `None` if the column has no valid pixel.
fn nearest_valid_rows(ok: &[bool], h: usize, w: usize) -> Vec<Option<usize>> {
    let mut out = vec![None; w * h];
    for x in 0..w {
        let column = &mut out[x * h..(x + 1) * h];
        let mut above = None;
        for (y, slot) in column.iter_mut().enumerate() {
            if ok[y * w + x] {
                above = Some(y);
            }
            *slot = above;
        }
        let mut below = None;
        for y in (0..h).rev() {
            if ok[y * w + x] {
                below = Some(y);
            }
            column[y] = match (column[y], below) {
                (Some(a), Some(b)) if b - y < y - a => Some(b),
                (None, b) => b,
                (a, _) => a,
            };
        }
    }
    out
}

//! The evaluation protocol of spec §19 (IGEV `evaluate_stereo.py`): which ground-truth pixels
//! count for each dataset, and how per-image results are combined.
//!
//! | dataset | valid set | EPE | outlier rates (bad-τ, D1) |
//! | --- | --- | --- | --- |
//! | single pair | the format's valid pixels (and mask = 255 if a mask is given) | over the pixels | over the pixels |
//! | SceneFlow | finite, `< 512` and `abs(gt) < 192` | mean of per-image EPEs | pooled over all pixels |
//! | KITTI 2012 / 2015 | `gt > 0` and `abs(gt) < 192` | mean of per-image EPEs | pooled over all pixels |
//! | Middlebury | mask = 255 and `gt < 192` | mean of per-image EPEs | mean of per-image rates |
//! | ETH3D | `gt < 512` and mask = 255 | mean of per-image EPEs | mean of per-image rates |
//!
//! Images without a valid pixel (whose EPE is NaN) are left out of per-image means, as IGEV's
//! SceneFlow validation does. The headline outlier metric of each benchmark is
//! [`Protocol::headline`].

use super::metrics::{Counts, Metrics};
use crate::io::datasets::Dataset;
use crate::io::disparity::GroundTruth;
use crate::tensor::Tensor;

/// How per-image results become one number.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Aggregation {
    /// Every valid pixel of every image counts once.
    Pooled,
    /// The mean over images of the per-image value.
    PerImage,
}

impl Aggregation {
    /// The name printed for this aggregation: `pooled` or `per_image`.
    pub fn name(self) -> &'static str {
        match self {
            Self::Pooled => "pooled",
            Self::PerImage => "per_image",
        }
    }
}

/// The valid rule and aggregations of one benchmark (or of a single pair: `dataset = None`).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Protocol {
    /// The benchmark, or `None` for a single pair.
    pub dataset: Option<Dataset>,
    /// How the EPE is aggregated over images.
    pub epe: Aggregation,
    /// How the outlier rates (bad-τ, D1) are aggregated over images.
    pub outliers: Aggregation,
}

/// IGEV's disparity limit in its validation scripts (spec §19), independent of the network's.
pub const EVAL_MAX_DISP: f32 = 192.0;

/// The loaders' "unknown" bound for PFM ground truth (spec §18.2).
pub const PFM_UNKNOWN: f32 = 512.0;

impl Protocol {
    /// The protocol of `dataset`, or of a single pair for `None`.
    pub fn of(dataset: Option<Dataset>) -> Self {
        use Aggregation::*;
        let (epe, outliers) = match dataset {
            None => (Pooled, Pooled),
            Some(Dataset::SceneFlow | Dataset::Kitti2012 | Dataset::Kitti2015) => {
                (PerImage, Pooled)
            }
            Some(Dataset::Middlebury | Dataset::Eth3d) => (PerImage, PerImage),
        };
        Self {
            dataset,
            epe,
            outliers,
        }
    }

    /// The outlier metric the benchmark reports (IGEV's table): `bad3` for SceneFlow (IGEV's
    /// "D1" there), `d1` for KITTI (the official definition), `bad2` for Middlebury, `bad1`
    /// for ETH3D; `None` for a single pair.
    pub fn headline(&self) -> Option<&'static str> {
        self.dataset.map(|d| match d {
            Dataset::SceneFlow => "bad3",
            Dataset::Kitti2012 | Dataset::Kitti2015 => "d1",
            Dataset::Middlebury => "bad2",
            Dataset::Eth3d => "bad1",
        })
    }

    /// The pixels that count, from the ground truth and the optional non-occlusion mask
    /// (`[1, 1, H, W]`, 255 = non-occluded), row-major.
    pub fn valid(&self, gt: &GroundTruth, mask: Option<&Tensor<f32>>) -> Vec<bool> {
        let nocc = |i: usize| mask.is_none_or(|m| m.data()[i] == 255.0);
        let (d, v) = (gt.disp.data(), gt.valid.data());
        (0..d.len())
            .map(|i| {
                let (g, ok) = (d[i], v[i] > 0.5);
                match self.dataset {
                    None => ok && nocc(i),
                    Some(Dataset::SceneFlow) => ok && g < PFM_UNKNOWN && g.abs() < EVAL_MAX_DISP,
                    Some(Dataset::Kitti2012 | Dataset::Kitti2015) => {
                        ok && g > 0.0 && g.abs() < EVAL_MAX_DISP
                    }
                    Some(Dataset::Middlebury) => nocc(i) && g < EVAL_MAX_DISP,
                    Some(Dataset::Eth3d) => g < PFM_UNKNOWN && nocc(i),
                }
            })
            .collect()
    }

    /// The aggregate metrics of per-image counts under this protocol.
    pub fn aggregate(&self, images: &[Counts]) -> Metrics {
        let pooled = images
            .iter()
            .fold(Counts::default(), |a, c| a.merge(c))
            .metrics();
        let per: Vec<Metrics> = images
            .iter()
            .map(Counts::metrics)
            .filter(|m| !m.epe.is_nan())
            .collect();
        let mean = |f: &dyn Fn(&Metrics) -> f64| per.iter().map(f).sum::<f64>() / per.len() as f64;
        let pick = |agg: Aggregation, pooled: f64, f: &dyn Fn(&Metrics) -> f64| match agg {
            Aggregation::Pooled => pooled,
            Aggregation::PerImage => mean(f),
        };
        Metrics {
            epe: pick(self.epe, pooled.epe, &|m| m.epe),
            bad: [0, 1, 2].map(|k| pick(self.outliers, pooled.bad[k], &|m| m.bad[k])),
            d1: pick(self.outliers, pooled.d1, &|m| m.d1),
            pixels: pooled.pixels,
        }
    }
}

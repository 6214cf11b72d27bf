//! Batches of training pairs. A source gives the batch of any step as a pure function of its seed
//! and the step, so the step count is the whole data cursor and a resumed run sees the same data.
//! Samples of a batch are built in parallel, each by one task, and stacked in order, so the
//! result does not depend on the number of threads.

use super::args::TrainArgs;
use super::TrainError;
pub use crate::data::Batch;
use crate::data::{fill_nearest, DenseAugmentor, SceneGenerator, SparseAugmentor, StereoSample};
use crate::io::datasets::{list_samples, Dataset, Sample};
use crate::io::disparity::read_disparity;
use crate::io::read_image;
use crate::tensor::random::{derive_seed, rng};
use crate::tensor::Tensor;
use rand::seq::SliceRandom;
use rayon::prelude::*;

/// Where the batches of a run come from.
pub trait BatchSource: Sync {
    /// The batch of optimiser step `step` (0-based); the same for the same step, whatever else
    /// has been asked before and however many threads build it.
    fn batch(&self, step: u64) -> Result<Batch, TrainError>;
}

/// The endless procedural stream: step `k` takes scenes `k·B … k·B + B − 1` of the seed.
pub struct ProceduralSource {
    /// The scene generator, at the run's crop size and scene layout.
    pub generator: SceneGenerator,
    /// The seed of the scene stream.
    pub seed: u64,
    /// Pairs per batch `B`.
    pub batch: usize,
}

impl BatchSource for ProceduralSource {
    fn batch(&self, step: u64) -> Result<Batch, TrainError> {
        let start = step * self.batch as u64;
        Ok(self.generator.batch(self.seed, start, self.batch))
    }
}

/// The procedural stream of a run whose scenes follow its volume's depth
/// (`TrainArgs::scenes_follow_depth`): step `k` takes the scenes of [`ProceduralSource`] from
/// the generator of its depth, whose disparities are the layout's scaled by that depth.
pub struct DepthScaledSource {
    /// One generator per depth of the run's `volume_depths`: `(depth, generator)`.
    pub generators: Vec<(usize, SceneGenerator)>,
    /// The run's settings, which draw each step's depth.
    pub args: TrainArgs,
    /// The config's `max_disp`.
    pub own_depth: usize,
}

impl BatchSource for DepthScaledSource {
    fn batch(&self, step: u64) -> Result<Batch, TrainError> {
        let depth = self.args.volume_depth(self.own_depth, step);
        let (_, generator) = self
            .generators
            .iter()
            .find(|(d, _)| *d == depth)
            .ok_or_else(|| TrainError::Settings(format!("no scenes of depth {depth}")))?;
        let start = step * self.args.batch as u64;
        Ok(generator.batch(self.args.seed, start, self.args.batch))
    }
}

/// The stream of the dataset sampler: which pair each batch slot reads.
const ORDER_STREAM: u64 = 0x0D3E;
/// The stream of the augmentation of each batch slot.
const AUGMENT_STREAM: u64 = 0xA06;

/// How the pairs of a dataset are augmented (spec §18.3).
pub enum Augmentor {
    /// Dense ground truth (Scene Flow, Middlebury).
    Dense(DenseAugmentor),
    /// Sparse ground truth (KITTI): the batch also carries the nearest-filled ground truth of
    /// spec §18.6 for the bridge target and the SSIM term.
    Sparse(SparseAugmentor),
}

/// A dataset read from its official layout: epoch `e` visits the pairs in a seeded random order,
/// slot `i` of the run (step `k`, batch position `b`, `i = k·B + b`) reads pair `order_e[i mod n]`
/// and is augmented from its own seeded generator.
pub struct DatasetSource {
    /// The dataset's training pairs, in listing order (`n` of them).
    pub samples: Vec<Sample>,
    /// The augmentation of every pair read.
    pub augmentor: Augmentor,
    /// Seeds each epoch's order and each slot's augmentation.
    pub seed: u64,
    /// Pairs per batch `B`.
    pub batch: usize,
}

impl DatasetSource {
    /// The training pairs of `name` under `root`, augmented to `crop`: `sceneflow` (the `TRAIN`
    /// split), `kitti` (the KITTI 2012 and/or 2015 training pairs), `middlebury` (`trainingH`).
    pub fn open(
        name: &str,
        root: &std::path::Path,
        crop: (usize, usize),
        seed: u64,
        batch: usize,
    ) -> Result<Self, TrainError> {
        let list = |d: Dataset, split: &str| {
            list_samples(d, split, root).map_err(|e| TrainError::Data(e.to_string()))
        };
        let (samples, augmentor) = match name {
            "sceneflow" => (
                list(Dataset::SceneFlow, "TRAIN")?,
                Augmentor::Dense(DenseAugmentor::new(crop)),
            ),
            "kitti" => {
                // KITTI 2012 and 2015 under one root (`training/colored_0`, `training/image_2`):
                // whichever is there; an error only if neither is.
                let (k12, k15) = (
                    list(Dataset::Kitti2012, "training"),
                    list(Dataset::Kitti2015, "training"),
                );
                let s = match (k12, k15) {
                    (Err(e), Err(_)) => return Err(e),
                    (a, b) => a
                        .unwrap_or_default()
                        .into_iter()
                        .chain(b.unwrap_or_default())
                        .collect(),
                };
                (s, Augmentor::Sparse(SparseAugmentor::new(crop)))
            }
            "middlebury" => (
                list(Dataset::Middlebury, "trainingH")?,
                Augmentor::Dense(DenseAugmentor::new(crop)),
            ),
            other => {
                return Err(TrainError::Settings(format!(
                    "--data {other}: expected procedural, sceneflow, kitti or middlebury"
                )))
            }
        };
        if samples.is_empty() {
            return Err(TrainError::Data(format!(
                "{}: no {name} training pairs found in the official layout",
                root.display()
            )));
        }
        Ok(Self {
            samples,
            augmentor,
            seed,
            batch,
        })
    }

    /// The pair read by run slot `slot`.
    fn pair_of(&self, slot: u64) -> &Sample {
        let n = self.samples.len() as u64;
        let mut order: Vec<usize> = (0..self.samples.len()).collect();
        order.shuffle(&mut rng(derive_seed(self.seed, &[ORDER_STREAM, slot / n])));
        &self.samples[order[(slot % n) as usize]]
    }

    /// Reads and augments the pair of run slot `slot`.
    fn sample(&self, slot: u64) -> Result<StereoSample, TrainError> {
        let pair = self.pair_of(slot);
        let data = |e: crate::io::IoError| TrainError::Data(e.to_string());
        let (left, right) = (
            read_image(&pair.left).map_err(data)?,
            read_image(&pair.right).map_err(data)?,
        );
        let gt = read_disparity(&pair.gt, pair.gt_format).map_err(data)?;
        let raw = StereoSample::try_new(left, right, gt.disp, gt.valid)
            .map_err(|e| TrainError::Data(format!("{}: {e}", pair.name)))?;
        let mut r = rng(derive_seed(self.seed, &[AUGMENT_STREAM, slot]));
        let augmented = match &self.augmentor {
            Augmentor::Dense(a) => a.apply(&raw, &mut r),
            Augmentor::Sparse(a) => a
                .apply(&raw, &mut r)
                .map_err(|e| TrainError::Data(format!("{}: {e}", pair.name)))?,
        };
        Ok(augmented)
    }
}

impl BatchSource for DatasetSource {
    fn batch(&self, step: u64) -> Result<Batch, TrainError> {
        let first = step * self.batch as u64;
        let samples: Result<Vec<StereoSample>, TrainError> = (0..self.batch as u64)
            .into_par_iter()
            .map(|b| self.sample(first + b))
            .collect();
        let samples = samples?;
        let mut batch = Batch::stack(&samples);
        if let Augmentor::Sparse(_) = self.augmentor {
            batch.filled = Some(filled_ground_truth(&samples));
        }
        Ok(batch)
    }
}

/// The nearest-filled ground truth of each sample and its validity, `[B, 1, H, W]` each: 1
/// everywhere, or 0 for a sample without any valid pixel (spec §18.6).
fn filled_ground_truth(samples: &[StereoSample]) -> (Tensor<f32>, Tensor<f32>) {
    let (h, w) = samples[0].size();
    let (mut disp, mut valid) = (Vec::new(), Vec::new());
    for s in samples {
        match fill_nearest(&s.disparity, &s.valid) {
            Some(f) => {
                disp.extend_from_slice(f.data());
                valid.extend(std::iter::repeat_n(1.0, h * w));
            }
            None => {
                disp.extend(std::iter::repeat_n(0.0, h * w));
                valid.extend(std::iter::repeat_n(0.0, h * w));
            }
        }
    }
    let shape = [samples.len(), 1, h, w];
    (Tensor::new(&shape, disp), Tensor::new(&shape, valid))
}

//! One training sample (a stereo pair with its ground truth) and a batch of them.

use super::DataError;
use crate::tensor::layout::narrow;
use crate::tensor::Tensor;

/// A rectified stereo pair with the left view's ground-truth disparity.
///
/// `left`, `right`: `[3, H, W]`, values in `[0, 255]`. `disparity`: `[H, W]`, positive left-view
/// disparities in pixels (`x_right = x_left − d`). `valid`: `[H, W]`, 1 where `disparity` holds a
/// ground-truth value and 0 elsewhere (sparse data such as KITTI; dense data is valid where the
/// value is finite and `|d| < 512`, spec §18.3 step 6).
#[derive(Clone, Debug, PartialEq)]
pub struct StereoSample {
    /// The left view `[3, H, W]`, values in `[0, 255]`.
    pub left: Tensor<f32>,
    /// The right view `[3, H, W]`, values in `[0, 255]`.
    pub right: Tensor<f32>,
    /// The left view's ground-truth disparity `[H, W]`, in pixels.
    pub disparity: Tensor<f32>,
    /// 1 where `disparity` holds a ground-truth value, 0 elsewhere, `[H, W]`.
    pub valid: Tensor<f32>,
}

impl StereoSample {
    /// A sample from images of shape `[3, H, W]` or `[1, 3, H, W]` (as [`crate::io::read_image`]
    /// returns them) and disparity/validity maps of shape `[H, W]` or `[1, 1, H, W]`, or an error
    /// naming the tensor whose shape disagrees with the left image.
    pub fn try_new(
        left: Tensor<f32>,
        right: Tensor<f32>,
        disparity: Tensor<f32>,
        valid: Tensor<f32>,
    ) -> Result<Self, DataError> {
        let (h, w) = image_size(left.shape())
            .ok_or_else(|| DataError(format!("left image has shape {:?}", left.shape())))?;
        let mismatch = |what: &str, t: &Tensor<f32>| {
            DataError(format!(
                "{what} has shape {:?} but the left image is {h}x{w}",
                t.shape()
            ))
        };
        if image_size(right.shape()) != Some((h, w)) {
            return Err(mismatch("right image", &right));
        }
        for (what, t) in [("disparity", &disparity), ("valid mask", &valid)] {
            if t.shape() != [h, w] && t.shape() != [1, 1, h, w] {
                return Err(mismatch(what, t));
            }
        }
        Ok(Self {
            left: left.reshaped(&[3, h, w]),
            right: right.reshaped(&[3, h, w]),
            disparity: disparity.reshaped(&[h, w]),
            valid: valid.reshaped(&[h, w]),
        })
    }

    /// [`Self::try_new`] for tensors made by the program; panics on a shape mismatch.
    pub fn new(
        left: Tensor<f32>,
        right: Tensor<f32>,
        disparity: Tensor<f32>,
        valid: Tensor<f32>,
    ) -> Self {
        Self::try_new(left, right, disparity, valid)
            .unwrap_or_else(|e| panic!("StereoSample::new: {e}"))
    }

    /// A dense sample: valid wherever the disparity is finite and `|d| < 512` (spec §18.3).
    pub fn dense(left: Tensor<f32>, right: Tensor<f32>, disparity: Tensor<f32>) -> Self {
        let valid = dense_valid(&disparity);
        Self::new(left, right, disparity, valid)
    }

    /// Height and width.
    pub fn size(&self) -> (usize, usize) {
        (self.disparity.shape()[0], self.disparity.shape()[1])
    }
}

/// `1` where `|d| < 512` (false for NaN and infinities), `0` elsewhere (spec §18.3 step 6).
pub fn dense_valid(disparity: &Tensor<f32>) -> Tensor<f32> {
    let data = disparity
        .data()
        .iter()
        .map(|d| if d.abs() < 512.0 { 1.0 } else { 0.0 })
        .collect();
    Tensor::new(disparity.shape(), data)
}

/// `(H, W)` of an image shaped `[3, H, W]` or `[1, 3, H, W]`.
fn image_size(shape: &[usize]) -> Option<(usize, usize)> {
    match shape {
        [3, h, w] | [1, 3, h, w] => Some((*h, *w)),
        _ => None,
    }
}

/// Samples stacked along a leading batch axis: `left`, `right` `[B, 3, H, W]`; `disparity`,
/// `valid` `[B, 1, H, W]` (the layout of spec §2 and of the loss, §17).
#[derive(Clone, Debug, PartialEq)]
pub struct Batch {
    /// The left views `[B, 3, H, W]`, values in `[0, 255]`.
    pub left: Tensor<f32>,
    /// The right views `[B, 3, H, W]`, values in `[0, 255]`.
    pub right: Tensor<f32>,
    /// The ground-truth disparities `[B, 1, H, W]`, in pixels.
    pub disparity: Tensor<f32>,
    /// The ground-truth validity `[B, 1, H, W]` (1 valid, 0 not).
    pub valid: Tensor<f32>,
    /// For sparse ground truth: the nearest-neighbour filled disparity and its validity (spec
    /// §18.6; a sample without any valid pixel has validity 0), `[B, 1, H, W]` each. `None` for
    /// dense data.
    pub filled: Option<(Tensor<f32>, Tensor<f32>)>,
}

impl Batch {
    /// Stacks samples of one size in the order given. Panics if the list is empty or the sizes
    /// differ.
    pub fn stack(samples: &[StereoSample]) -> Self {
        assert!(!samples.is_empty(), "Batch::stack: no samples");
        let (h, w) = samples[0].size();
        for (i, s) in samples.iter().enumerate() {
            assert_eq!(
                s.size(),
                (h, w),
                "Batch::stack: sample {i} is {:?}, sample 0 is {h}x{w}",
                s.size()
            );
        }
        let b = samples.len();
        let cat = |pick: &dyn Fn(&StereoSample) -> &Tensor<f32>, c: usize| {
            let mut data = Vec::with_capacity(b * c * h * w);
            samples
                .iter()
                .for_each(|s| data.extend_from_slice(pick(s).data()));
            Tensor::new(&[b, c, h, w], data)
        };
        Self {
            left: cat(&|s| &s.left, 3),
            right: cat(&|s| &s.right, 3),
            disparity: cat(&|s| &s.disparity, 1),
            valid: cat(&|s| &s.valid, 1),
            filled: None,
        }
    }

    /// The first sample alone, as a batch of one.
    pub fn first_sample(&self) -> Self {
        let first = |t: &Tensor<f32>| narrow(t, 0, 0, 1);
        Self {
            left: first(&self.left),
            right: first(&self.right),
            disparity: first(&self.disparity),
            valid: first(&self.valid),
            filled: self.filled.as_ref().map(|(d, v)| (first(d), first(v))),
        }
    }
}

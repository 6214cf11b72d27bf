//! Full-resolution disparity refinement: **not the paper's** (nor IGEV's), an optional module
//! after the last upsampling, off in every preset (`Config::refinement = 0`). After StereoNet's
//! edge-aware refinement (Khamis et al., ECCV 2018, §3.3) with StereoDRNet's photometric error
//! as a second guide: a residual network at full resolution that sees the upsampled disparity,
//! the left image and how badly the right image, warped by that disparity, matches it, and adds
//! a correction. Its last convolution starts at zero, so an added refinement starts as the
//! identity. State_dict prefix `refinement`.

use crate::autograd::{Tape, Var};
use crate::layers::{Conv2d, ConvSpec, Entry, Init, Module};
use crate::tensor::{lit, Float, Tensor};

/// The dilations of the residual blocks (StereoNet's: a receptive field of 37 pixels).
pub const DILATIONS: [usize; 6] = [1, 2, 4, 8, 1, 1];

/// Input channels: the disparity, the normalised left image (3), the photometric error (3).
pub const INPUTS: usize = 7;

/// The disparity enters the network divided by this (full-resolution pixels), so that the
/// inputs have like ranges.
pub const DISPARITY_SCALE: f64 = 32.0;

/// The LeakyReLU slope of every block.
const SLOPE: f64 = 0.2;

/// `stem → 6 dilated residual blocks → head`, `channels` wide.
pub struct Refinement<T: Float> {
    /// `Conv(7 → C, 3×3, pad 1)` (`refinement.stem`).
    pub stem: Conv2d<T>,
    /// `Conv(C → C, 3×3, dilation d, pad d)` for `d` in [`DILATIONS`], each inside
    /// `x + LeakyReLU(conv(x))` (`refinement.blocks.<i>`).
    pub blocks: Vec<Conv2d<T>>,
    /// `Conv(C → 1, 3×3, pad 1)`, zero-initialised: the correction in full-resolution pixels
    /// (`refinement.head`).
    pub head: Conv2d<T>,
}

impl<T: Float> Refinement<T> {
    /// A refinement `channels` wide in `init`'s scope.
    pub fn new(init: &Init, channels: usize) -> Self {
        let blocks = DILATIONS
            .iter()
            .enumerate()
            .map(|(i, &d)| {
                let spec = ConvSpec::new(channels, channels, 3).padding(d);
                spec.dilation(d).build(&init.sub("blocks").sub(i))
            })
            .collect();
        Self {
            stem: ConvSpec::new(INPUTS, channels, 3)
                .padding(1)
                .build(&init.sub("stem")),
            blocks,
            head: ConvSpec::new(channels, 1, 3)
                .padding(1)
                .zero_init()
                .build(&init.sub("head")),
        }
    }

    /// `disp [B, 1, H, W]` (full-resolution pixels) and the guide `[B, 6, H, W]` of
    /// [`guide`] → the refined disparity `disp + head(…)`, `[B, 1, H, W]`.
    pub fn forward(&self, tape: &Tape<T>, disp: &Var<T>, guide: &Var<T>) -> Var<T> {
        let scaled = disp.mul_scalar(lit(1.0 / DISPARITY_SCALE));
        let input = Var::concat(&[&scaled, guide], 1);
        let mut x = self.stem.forward(tape, &input).leaky_relu(lit(SLOPE));
        for block in &self.blocks {
            x = x.add(&block.forward(tape, &x).leaky_relu(lit(SLOPE)));
        }
        disp.add(&self.head.forward(tape, &x))
    }
}

impl<T: Float> Module<T> for Refinement<T> {
    fn visit<'a>(&'a self, f: &mut dyn FnMut(Entry<'a, T>)) {
        self.stem.visit(f);
        self.blocks.visit(f);
        self.head.visit(f);
    }
}

/// The refinement's guide `[B, 6, H, W]` from the normalised images `left`, `right`
/// `[B, 3, H, W]` (spec §4: values in `[−1, 1]`) and a disparity `disp [B, 1, H, W]`: the left
/// image, then `|left − right(x − d)|` per channel, the right image sampled linearly along its
/// row; where `x − d` falls outside the right image the error is 0.
pub fn guide<T: Float>(left: &Tensor<T>, right: &Tensor<T>, disp: &Tensor<T>) -> Tensor<T> {
    let [b, c, h, w] = left.shape().try_into().expect("left is [B, 3, H, W]");
    assert_eq!(right.shape(), left.shape(), "refine::guide: right image");
    assert_eq!(disp.shape(), [b, 1, h, w], "refine::guide: disparity");
    let (l, r, d) = (left.data(), right.data(), disp.data());
    Tensor::from_fn(&[b, 2 * c, h, w], |i| {
        let (n, ch, y, x) = (
            i / (2 * c * h * w),
            (i / (h * w)) % (2 * c),
            (i / w) % h,
            i % w,
        );
        let pixel = |image: &[T], channel: usize, column: usize| {
            image[((n * c + channel) * h + y) * w + column]
        };
        if ch < c {
            return pixel(l, ch, x);
        }
        let channel = ch - c;
        let source = x as f64 - d[(n * h + y) * w + x].to_f64().unwrap_or(f64::NAN);
        if !(source >= 0.0 && source <= (w - 1) as f64) {
            return T::zero();
        }
        let left_column = (source.floor() as usize).min(w - 1);
        let right_column = (left_column + 1).min(w - 1);
        let frac: T = lit(source - left_column as f64);
        let warped = pixel(r, channel, left_column) * (T::one() - frac)
            + pixel(r, channel, right_column) * frac;
        (pixel(l, channel, x) - warped).abs()
    })
}

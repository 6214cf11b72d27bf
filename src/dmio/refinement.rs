//! Full-resolution disparity refinement: **not the paper's** (nor IGEV's), an optional module
//! after the last upsampling, off in every preset (`Config::refinement = 0`). After StereoNet's
//! edge-aware refinement (Khamis et al., ECCV 2018, §3.3) with StereoDRNet's photometric error
//! as a second guide: a residual network at full resolution that sees the upsampled disparity
//! `d`, the left image and how badly the right image, warped by `d` and by the lowest and
//! highest disparity within a window around it (`lo`, `hi`, `Config::refinement_radius`: the
//! two sides of an edge that the upsampling blends), matches it. It answers with a slide between
//! them, not a free correction: one value `t = tanh(head(…))` moves the answer from `d` towards
//! `hi` (`t > 0`) or `lo` (`t < 0`), so it stays in `[lo, hi]` (where the best convex upsampling
//! of the 1/4-resolution prediction lies, for a window as wide as one cell on either side) and
//! only pixels with a choice to make, where `lo < hi`, teach it. Its last convolution starts
//! at zero, so a new refinement is the identity. It may run more than once
//! (`Config::refinement_passes`): each pass slides the previous one's answer within a window
//! drawn afresh around it, so an edge can move farther than one window. State_dict prefix
//! `refinement`.

use crate::autograd::{Tape, Var};
use crate::layers::{Conv2d, ConvSpec, Entry, Init, Module};
use crate::tensor::{lit, Float, Tensor};

/// The dilations of the residual blocks (StereoNet's: a receptive field of 37 pixels).
pub const DILATIONS: [usize; 6] = [1, 2, 4, 8, 1, 1];

/// Input channels: the disparity and the [`guide`].
pub const INPUTS: usize = 1 + GUIDE;

/// The disparity enters the network divided by this (full-resolution pixels), so that the
/// inputs have like ranges.
pub const DISPARITY_SCALE: f64 = 32.0;

/// The LeakyReLU slope of every block.
const SLOPE: f64 = 0.2;

/// `stem → 6 dilated residual blocks → head`, `channels` wide.
pub struct Refinement<T: Float> {
    /// `Conv(15 → C, 3×3, pad 1)` (`refinement.stem`).
    pub stem: Conv2d<T>,
    /// `Conv(C → C, 3×3, dilation d, pad d)` for `d` in [`DILATIONS`], each inside
    /// `x + LeakyReLU(conv(x))` (`refinement.blocks.<i>`).
    pub blocks: Vec<Conv2d<T>>,
    /// `Conv(C → 1, 3×3, pad 1)`, zero-initialised: the slide `t` before its tanh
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

    /// `disp [B, 1, H, W]` (full-resolution pixels), the guide `[B, 14, H, W]` of [`guide`] and
    /// the [`candidates`] `[B, 2, H, W]` → the refined disparity `d + t·(hi − d)` for `t ≥ 0`,
    /// `d + t·(d − lo)` for `t < 0`, `[B, 1, H, W]`; written `d + t·(hi − lo)/2 +
    /// |t|·((hi + lo)/2 − d)`, whose first term keeps a gradient at `t = 0`.
    pub fn forward(
        &self,
        tape: &Tape<T>,
        disp: &Var<T>,
        guide: &Var<T>,
        candidates: &Var<T>,
    ) -> Var<T> {
        let scaled = disp.mul_scalar(lit(1.0 / DISPARITY_SCALE));
        let input = Var::concat(&[&scaled, guide], 1);
        let mut x = self.stem.forward(tape, &input).leaky_relu(lit(SLOPE));
        for block in &self.blocks {
            x = x.add(&block.forward(tape, &x).leaky_relu(lit(SLOPE)));
        }
        let slide = self.head.forward(tape, &x).tanh();
        let (lo, hi) = (candidates.narrow(1, 0, 1), candidates.narrow(1, 1, 1));
        let half: T = lit(0.5);
        let (span, middle) = (hi.sub(&lo).mul_scalar(half), hi.add(&lo).mul_scalar(half));
        let size = slide.relu().add(&slide.neg().relu());
        disp.add(&slide.mul(&span))
            .add(&size.mul(&middle.sub(disp)))
    }
}

impl<T: Float> Module<T> for Refinement<T> {
    fn visit<'a>(&'a self, f: &mut dyn FnMut(Entry<'a, T>)) {
        self.stem.visit(f);
        self.blocks.visit(f);
        self.head.visit(f);
    }
}

/// One tensor of a refinement `C` channels wide (`narrow`: a convolution's weight `[out, in, k,
/// k]` or bias `[out]`) set into the same tensor of a wider one (`fresh`, `C′ > C`, as drawn), so
/// that the wider refinement computes what the narrow one did: `narrow`'s entries where both
/// channel indices lie inside it, zero where a kept output would read a new channel, and
/// `fresh`'s for the new outputs. The new channels thus start hidden but not dead: what they
/// read is drawn, what reads them is zero, so the first gradient step reaches the latter.
pub fn widened<T: Float>(narrow: &Tensor<T>, fresh: &Tensor<T>) -> Result<Tensor<T>, String> {
    let (n, f) = (narrow.shape(), fresh.shape());
    let fits = n.len() == f.len()
        && n.len() <= 4
        && n.iter().zip(f).all(|(a, b)| a <= b)
        && n.get(2..) == f.get(2..);
    if !fits {
        return Err(format!(
            "a refinement tensor {n:?} does not fit into the wider one's {f:?}"
        ));
    }
    let (inputs_narrow, inputs_fresh) = (
        n.get(1).copied().unwrap_or(1),
        f.get(1).copied().unwrap_or(1),
    );
    let kernel: usize = f.iter().skip(2).product();
    Ok(Tensor::from_fn(f, |i| {
        let (out, input, k) = (
            i / (inputs_fresh * kernel),
            (i / kernel) % inputs_fresh,
            i % kernel,
        );
        match (out < n[0], input < inputs_narrow) {
            (false, _) => fresh.data()[i],
            (true, false) => T::zero(),
            (true, true) => narrow.data()[(out * inputs_narrow + input) * kernel + k],
        }
    }))
}

/// The default half-width of the window whose lowest and highest disparities are the two
/// candidates of the guide (`Config::refinement_radius`; full-resolution pixels: about one
/// 1/4-resolution cell on either side).
pub const DEFAULT_CANDIDATE_RADIUS: usize = 4;

/// The default number of refinement passes (`Config::refinement_passes`).
pub const DEFAULT_PASSES: usize = 1;

/// The most refinement passes that `dmio train`, `infer` and `eval` accept.
pub const MAX_PASSES: usize = 16;

/// The candidates' offsets from the disparity enter the network divided by this.
pub const OFFSET_SCALE: f64 = 4.0;

/// Channels of the guide: the left image (3), the photometric error at the disparity and at
/// its two candidates (3 each), the candidates' offsets (2).
pub const GUIDE: usize = 14;

/// The candidates `[B, 2, H, W]` of a disparity `disp [B, 1, H, W]`: the lowest and the
/// highest disparity `lo`, `hi` within `radius` pixels of each pixel (the `(2·radius + 1)²`
/// window). Where the disparity is a blend across an edge, the true value is nearer one of them.
pub fn candidates<T: Float>(disp: &Tensor<T>, radius: usize) -> Tensor<T> {
    let [b, _, h, w] = disp.shape().try_into().expect("disp is [B, 1, H, W]");
    let (lo, hi) = window_extremes(disp.data(), [b, h, w], radius);
    Tensor::from_fn(&[b, 2, h, w], |i| {
        let (n, k, yx) = (i / (2 * h * w), (i / (h * w)) % 2, i % (h * w));
        [&lo, &hi][k][n * h * w + yx]
    })
}

/// The refinement's guide `[B, 14, H, W]` from the normalised images `left`, `right`
/// `[B, 3, H, W]` (spec §4: values in `[−1, 1]`), a disparity `disp [B, 1, H, W]` and its
/// [`candidates`]: how well each choice matches. Channels: the left image (0–2), then the
/// photometric error `|left − right(x − d′)|` per colour at `d′ = d` (3–5), `lo` (6–8) and `hi`
/// (9–11), and `(lo − d)/4`, `(hi − d)/4` (12, 13). The right image is sampled linearly along its
/// row; where `x − d′` falls outside it the error is 0.
pub fn guide<T: Float>(
    left: &Tensor<T>,
    right: &Tensor<T>,
    disp: &Tensor<T>,
    candidates: &Tensor<T>,
) -> Tensor<T> {
    let [b, c, h, w] = left.shape().try_into().expect("left is [B, 3, H, W]");
    assert_eq!(c, 3, "refinement::guide: the images have 3 channels");
    assert_eq!(right.shape(), left.shape(), "refinement::guide: right");
    assert_eq!(disp.shape(), [b, 1, h, w], "refinement::guide: disparity");
    assert_eq!(
        candidates.shape(),
        [b, 2, h, w],
        "refinement::guide: candidates"
    );
    let planes = candidates.data();
    let (lo, hi): (Vec<T>, Vec<T>) = (0..b * h * w)
        .map(|i| {
            let (n, yx) = (i / (h * w), i % (h * w));
            (planes[2 * n * h * w + yx], planes[(2 * n + 1) * h * w + yx])
        })
        .unzip();
    let (l, r, d) = (left.data(), right.data(), disp.data());
    let offset: T = lit(1.0 / OFFSET_SCALE);
    Tensor::from_fn(&[b, GUIDE, h, w], |i| {
        let (n, ch, yx) = (i / (GUIDE * h * w), (i / (h * w)) % GUIDE, i % (h * w));
        let at = n * h * w + yx;
        let candidates = [d[at], lo[at], hi[at]];
        match ch {
            0..=2 => l[(n * c + ch) * h * w + yx],
            3..=11 => {
                let (candidate, channel) = ((ch - 3) / 3, (ch - 3) % 3);
                let row = (n * c + channel) * h * w + yx - yx % w;
                let error =
                    |x: usize, d: T| photometric_error(&l[row..row + w], &r[row..row + w], x, d);
                error(yx % w, candidates[candidate])
            }
            12 => (lo[at] - d[at]) * offset,
            _ => (hi[at] - d[at]) * offset,
        }
    })
}

/// `|left[x] − right(x − d)|` on one row, the right row sampled linearly; 0 where `x − d` lies
/// outside it.
fn photometric_error<T: Float>(left: &[T], right: &[T], x: usize, d: T) -> T {
    let w = left.len();
    let source = x as f64 - d.to_f64().unwrap_or(f64::NAN);
    if !(source >= 0.0 && source <= (w - 1) as f64) {
        return T::zero();
    }
    let below = (source.floor() as usize).min(w - 1);
    let above = (below + 1).min(w - 1);
    let frac: T = lit(source - below as f64);
    let warped = right[below] * (T::one() - frac) + right[above] * frac;
    (left[x] - warped).abs()
}

/// The lowest and highest value of each `(2r + 1)²` window (clipped at the borders) of the maps
/// `values [B, H, W]` (flattened): along the rows, then along the columns.
fn window_extremes<T: Float>(values: &[T], [b, h, w]: [usize; 3], r: usize) -> (Vec<T>, Vec<T>) {
    let pass = |source: &[T], along_rows: bool, pick: fn(T, T) -> T| -> Vec<T> {
        (0..b * h * w)
            .map(|i| {
                let (plane, y, x) = (i - i % (h * w), (i / w) % h, i % w);
                let (centre, len) = if along_rows { (x, w) } else { (y, h) };
                let index = |k: usize| match along_rows {
                    true => plane + y * w + k,
                    false => plane + k * w + x,
                };
                (centre.saturating_sub(r)..=(centre + r).min(len - 1))
                    .map(|k| source[index(k)])
                    .reduce(pick)
                    .expect("a window holds its centre")
            })
            .collect()
    };
    let lowest = |a: T, b: T| if b < a { b } else { a };
    let highest = |a: T, b: T| if b > a { b } else { a };
    let lo = pass(&pass(values, true, lowest), false, lowest);
    let hi = pass(&pass(values, true, highest), false, highest);
    (lo, hi)
}

//! Test-time ensemble (**not the paper's**): the network run on copies of the pair flipped
//! upside down and shifted by one pixel, and their answers, brought back to the pair's pixels,
//! combined by the per-pixel median.
//!
//! Both changes keep the pair a rectified stereo pair with the same disparities: flipping both
//! views upside down keeps every row, and shifting both views right (or down) by the same pixel
//! keeps every match. But they move the pair against the network's 1/4-resolution grid and
//! change what its learned filters see, so the members' errors differ, and the median of a few
//! keeps where they agree (`examples/ensemble.rs`: bad-2 of procedural small photographs and of
//! quarter-size Aloe, for 1, 2, 4 and 8 members).

use crate::tensor::{lit, Float, Tensor};

/// One member of the ensemble: the pair flipped upside down or not, then its content shifted
/// `down` rows and `right` columns (the first row and column repeated in the gap).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Member {
    /// Both views flipped upside down.
    pub flip: bool,
    /// Rows the content moves down.
    pub down: usize,
    /// Columns the content moves right (both views alike, so the disparities stay).
    pub right: usize,
}

/// The members, in the order an ensemble of `n` takes its first `n`: the pair as given, flipped,
/// each of those shifted right, then each of the four shifted down.
pub const MEMBERS: [Member; 8] = [
    member(false, 0, 0),
    member(true, 0, 0),
    member(false, 0, 1),
    member(true, 0, 1),
    member(false, 1, 0),
    member(true, 1, 0),
    member(false, 1, 1),
    member(true, 1, 1),
];

/// The ensemble sizes accepted: 1 (the network alone), 2, 4 or 8 members.
pub const SIZES: [usize; 4] = [1, 2, 4, 8];

const fn member(flip: bool, down: usize, right: usize) -> Member {
    Member { flip, down, right }
}

impl Member {
    /// A view `[B, C, H, W]` as this member shows it to the network (same shape).
    pub fn view<T: Float>(&self, view: &Tensor<T>) -> Tensor<T> {
        let [_, _, h, w] = view.shape().try_into().expect("Member::view: [B, C, H, W]");
        Tensor::from_fn(view.shape(), |i| {
            let (plane, y, x) = (i / (h * w), (i / w) % h, i % w);
            let y = y.saturating_sub(self.down);
            let y = if self.flip { h - 1 - y } else { y };
            view.data()[(plane * h + y) * w + x.saturating_sub(self.right)]
        })
    }

    /// The member's answer `[B, 1, H, W]` in the pair's pixels: undone shift and flip. The last
    /// `down` rows and `right` columns of the pair (the member showed none of them) are NaN.
    pub fn restore<T: Float>(&self, answer: &Tensor<T>) -> Tensor<T> {
        let [_, _, h, w] = answer
            .shape()
            .try_into()
            .expect("Member::restore: [B, 1, H, W]");
        Tensor::from_fn(answer.shape(), |i| {
            let (plane, y, x) = (i / (h * w), (i / w) % h, i % w);
            let y = if self.flip { h - 1 - y } else { y };
            let (yv, xv) = (y + self.down, x + self.right);
            match yv < h && xv < w {
                true => answer.data()[(plane * h + yv) * w + xv],
                false => T::nan(),
            }
        })
    }
}

/// The per-pixel median of the answers (all of one shape), skipping NaN; an even count takes
/// the mean of the middle two, and a pixel without a finite answer is NaN.
pub fn median<T: Float>(answers: &[Tensor<T>]) -> Tensor<T> {
    let shape = answers.first().expect("median of no answers").shape();
    Tensor::from_fn(shape, |i| {
        let mut values: Vec<T> = answers
            .iter()
            .map(|a| a.data()[i])
            .filter(|v| v.is_finite())
            .collect();
        values.sort_by(|a, b| a.partial_cmp(b).expect("finite"));
        let n = values.len();
        match n % 2 {
            _ if n == 0 => T::nan(),
            1 => values[n / 2],
            _ => (values[n / 2 - 1] + values[n / 2]) * lit(0.5),
        }
    })
}

/// The first `n` [`MEMBERS`], each run by `run` on the pair as that member shows it, and the
/// [`median`] of their restored answers (for `n = 1`, `run`'s answer on the pair itself). `n`
/// is one of [`SIZES`].
pub fn ensembled<T: Float, E>(
    n: usize,
    (left, right): (&Tensor<T>, &Tensor<T>),
    mut run: impl FnMut(&Tensor<T>, &Tensor<T>) -> Result<Tensor<T>, E>,
) -> Result<Tensor<T>, E> {
    assert!(
        SIZES.contains(&n),
        "ensembled: {n} members is not one of {SIZES:?}"
    );
    if n == 1 {
        return run(left, right);
    }
    let mut answers = Vec::with_capacity(n);
    for m in &MEMBERS[..n] {
        answers.push(m.restore(&run(&m.view(left), &m.view(right))?));
    }
    Ok(median(&answers))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// `[1, 1, 3, 4]` holding `10·y + x`, a map whose every value says where it is.
    fn positions() -> Tensor<f64> {
        Tensor::from_fn(&[1, 1, 3, 4], |i| (10 * (i / 4) + i % 4) as f64)
    }

    #[test]
    fn views_flip_and_shift_and_restore_undoes_them() {
        let p = positions();
        let view = member(true, 1, 1).view(&p);
        // Flipped rows 2, 1, 0, moved down one row and right one column, edges repeated.
        let want = [20., 20., 21., 22., 20., 20., 21., 22., 10., 10., 11., 12.];
        assert_eq!(view.data(), &want);
        for m in MEMBERS {
            let back = m.restore(&m.view(&p));
            for (i, (&b, &v)) in back.data().iter().zip(p.data()).enumerate() {
                let (y, x) = (i / 4, i % 4);
                let unseen = if m.flip { y < m.down } else { y + m.down >= 3 };
                match unseen || x + m.right >= 4 {
                    true => assert!(b.is_nan(), "{m:?} pixel {i}: {b}"),
                    false => assert_eq!(b, v, "{m:?} pixel {i}"),
                }
            }
        }
    }

    #[test]
    fn median_skips_nan_and_averages_the_middle_pair() {
        let t = |v: [f64; 3]| Tensor::new(&[3], v.to_vec());
        let answers = [
            t([1., 5., f64::NAN]),
            t([4., f64::NAN, f64::NAN]),
            t([2., 7., f64::NAN]),
            t([3., 6., f64::NAN]),
        ];
        let m = median(&answers);
        assert_eq!(&m.data()[..2], &[2.5, 6.0]);
        assert!(m.data()[2].is_nan());
    }

    /// A "network" that answers the left view's first channel is unchanged by any flip or shift
    /// of the pair, so every member agrees with it and so does the ensemble, on every pixel.
    #[test]
    fn an_equivariant_answer_is_the_ensemble_s_answer() {
        let left = Tensor::from_fn(&[1, 3, 5, 6], |i| (i * 7 % 11) as f64);
        let first = |t: &Tensor<f64>| {
            let plane = 5 * 6;
            Tensor::new(&[1, 1, 5, 6], t.data()[..plane].to_vec())
        };
        for n in SIZES {
            let got = ensembled(n, (&left, &left), |l, _| Ok::<_, ()>(first(l))).unwrap();
            assert_eq!(got.data(), first(&left).data(), "{n} members");
        }
    }
}

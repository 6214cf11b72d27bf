//! Disparity planes and the 2-D outlines of scene surfaces, in left-image pixel coordinates
//! (pixel `(x, y)` is column `x`, row `y`; pixel centres at integers).

use rand::Rng;
use rand_chacha::ChaCha8Rng;
use std::f64::consts::{PI, TAU};

/// A disparity plane `d(x, y) = a + b·x + c·y` over the left image. A plane in 3-D seen by a
/// rectified pair has exactly this form (inverse depth is affine in image coordinates).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Plane {
    /// Disparity at `(0, 0)`, in pixels.
    pub a: f64,
    /// Disparity change per pixel along `x` (below 1: a plane never occludes itself).
    pub b: f64,
    /// Disparity change per pixel along `y`.
    pub c: f64,
}

impl Plane {
    /// The plane through disparity `d0` at `(x0, y0)` with slopes `b` (per pixel in x) and `c`.
    pub fn through(d0: f64, x0: f64, y0: f64, b: f64, c: f64) -> Self {
        Self {
            a: d0 - b * x0 - c * y0,
            b,
            c,
        }
    }

    /// `d(x, y)`.
    pub fn at(&self, x: f64, y: f64) -> f64 {
        self.a + self.b * x + self.c * y
    }

    /// The left-image column whose point of this plane the right image sees at column `x_r` of
    /// row `y`: the solution of `x_l − d(x_l, y) = x_r`, i.e.
    /// `x_l = (x_r + a + c·y) / (1 − b)` (needs `b < 1`: a plane never occludes itself).
    pub fn left_x(&self, x_r: f64, y: f64) -> f64 {
        (x_r + self.a + self.c * y) / (1.0 - self.b)
    }
}

/// The outline of a surface in the left image.
#[derive(Clone, Debug, PartialEq)]
pub enum Shape {
    /// The whole plane (the background).
    Everywhere,
    /// `(u/rx)² + (v/ry)² ≤ 1` in the frame rotated by `angle` about the centre.
    Ellipse {
        /// Centre `(x, y)` in left-image pixels.
        centre: (f64, f64),
        /// Semi-axis along the rotated `u` axis, in pixels.
        rx: f64,
        /// Semi-axis along the rotated `v` axis, in pixels.
        ry: f64,
        /// Rotation of the `(u, v)` frame from the image axes, in radians (drawn from `[0, π)`).
        angle: f64,
    },
    /// `|u| ≤ hx` and `|v| ≤ hy` in the rotated frame.
    Rectangle {
        /// Centre `(x, y)` in left-image pixels.
        centre: (f64, f64),
        /// Half-width along `u`, in pixels.
        hx: f64,
        /// Half-height along `v`, in pixels.
        hy: f64,
        /// Rotation of the `(u, v)` frame from the image axes, in radians.
        angle: f64,
    },
    /// `|u|/hx + |v|/hy ≤ 1` in the rotated frame (a rhombus).
    Diamond {
        /// Centre `(x, y)` in left-image pixels.
        centre: (f64, f64),
        /// Half-diagonal along `u`, in pixels.
        hx: f64,
        /// Half-diagonal along `v`, in pixels.
        hy: f64,
        /// Rotation of the `(u, v)` frame from the image axes, in radians.
        angle: f64,
    },
    /// A star-shaped polygon (vertices in angular order about a centre), even–odd rule.
    Polygon {
        /// The vertices `(x, y)` in left-image pixels, in angular order about a centre.
        vertices: Vec<(f64, f64)>,
    },
}

impl Shape {
    /// A random shape (ellipse, rectangle, diamond or polygon, equally likely) centred at
    /// `centre` with bounding radius at most `radius`; the first three have their short side
    /// `aspect` times the long one, `aspect` drawn uniformly from the range `(lo, hi)`.
    pub fn random(
        centre: (f64, f64),
        radius: f64,
        (lo, hi): (f64, f64),
        rng: &mut ChaCha8Rng,
    ) -> Self {
        let angle = rng.gen_range(0.0..PI);
        let aspect = rng.gen_range(lo..=hi);
        match rng.gen_range(0..4) {
            0 => Shape::Ellipse {
                centre,
                rx: radius,
                ry: radius * aspect,
                angle,
            },
            // Half-sizes chosen so that the corner lies within `radius`.
            1 => {
                let hx = radius / (1.0 + aspect * aspect).sqrt();
                Shape::Rectangle {
                    centre,
                    hx,
                    hy: hx * aspect,
                    angle,
                }
            }
            2 => Shape::Diamond {
                centre,
                hx: radius,
                hy: radius * aspect,
                angle,
            },
            _ => {
                let n = rng.gen_range(3..=9);
                let start = rng.gen_range(0.0..TAU);
                let vertices = (0..n)
                    .map(|k| {
                        // Jittered angles keep the vertices in angular order (star-shaped).
                        let t = start + (k as f64 + rng.gen_range(-0.35..0.35)) * TAU / n as f64;
                        let r = radius * rng.gen_range(0.45..=1.0);
                        (centre.0 + r * t.cos(), centre.1 + r * t.sin())
                    })
                    .collect();
                Shape::Polygon { vertices }
            }
        }
    }

    /// Whether `(x, y)` lies inside.
    pub fn contains(&self, x: f64, y: f64) -> bool {
        let local = |centre: (f64, f64), angle: f64| {
            let (s, c) = angle.sin_cos();
            let (dx, dy) = (x - centre.0, y - centre.1);
            (c * dx + s * dy, -s * dx + c * dy)
        };
        match self {
            Shape::Everywhere => true,
            Shape::Ellipse {
                centre,
                rx,
                ry,
                angle,
            } => {
                let (u, v) = local(*centre, *angle);
                (u / rx).powi(2) + (v / ry).powi(2) <= 1.0
            }
            Shape::Rectangle {
                centre,
                hx,
                hy,
                angle,
            } => {
                let (u, v) = local(*centre, *angle);
                u.abs() <= *hx && v.abs() <= *hy
            }
            Shape::Diamond {
                centre,
                hx,
                hy,
                angle,
            } => {
                let (u, v) = local(*centre, *angle);
                u.abs() / hx + v.abs() / hy <= 1.0
            }
            Shape::Polygon { vertices } => {
                let mut inside = false;
                let mut j = vertices.len() - 1;
                for (i, &(xi, yi)) in vertices.iter().enumerate() {
                    let (xj, yj) = vertices[j];
                    if (yi > y) != (yj > y) && x < xi + (y - yi) * (xj - xi) / (yj - yi) {
                        inside = !inside;
                    }
                    j = i;
                }
                inside
            }
        }
    }
}

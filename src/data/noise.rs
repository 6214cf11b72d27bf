//! Multi-octave value noise: a smooth random function of the plane, defined everywhere and
//! evaluated exactly at any real coordinate (no raster, so the left and right views sample the
//! same continuous texture).
//!
//! One octave with cell size `λ` (pixels), rotation `θ` and offset `o` is
//! `v(x, y) = lerp_v(lerp_u(L₀₀, L₁₀, f(t_u)), lerp_u(L₀₁, L₁₁, f(t_u)), f(t_v))` at
//! `(u, v) = R(θ)·(x, y)/λ + o`, where `L` are lattice values in `[0, 1)` hashed from the integer
//! corners and `f(t) = t²(3 − 2t)` is the smoothstep fade (C¹). The fractal sum
//! `n = Σ_k w_k v_k / Σ_k w_k` stays in `[0, 1)`.
//!
//! Smoothness bound used by the geometry test: along any direction, the second derivative of
//! one octave is at most `(6 + 4.5)/λ²` per unit of lattice value (`|f''| ≤ 6`, and the mixed term
//! `2|cos θ sin θ|·|f'(t_u) f'(t_v)|·|L₀₀ − L₁₀ − L₀₁ + L₁₁| ≤ 1·1.5·1.5·2`), so the sum is
//! bounded by `10.5/λ_min²`; see [`SECOND_DERIVATIVE_BOUND`].

use rand::Rng;
use rand_chacha::ChaCha8Rng;

/// Along any straight line, `|∂²n/∂s²| ≤ SECOND_DERIVATIVE_BOUND / λ_min²` for a fractal noise
/// whose finest cell is `λ_min` pixels (see the module documentation).
pub const SECOND_DERIVATIVE_BOUND: f64 = 10.5;

/// One octave of value noise.
#[derive(Clone, Debug, PartialEq)]
pub struct Octave {
    /// Hash key of the lattice.
    pub key: u64,
    /// Cell size in pixels.
    pub cell: f64,
    /// `cos θ`, `sin θ` of the lattice rotation.
    pub cos: f64,
    /// `sin θ` of the lattice rotation.
    pub sin: f64,
    /// Lattice offset, in cells.
    pub offset: (f64, f64),
    /// Weight in the fractal sum.
    pub weight: f64,
}

/// A fractal sum of octaves, normalised to `[0, 1)`.
#[derive(Clone, Debug, PartialEq)]
pub struct FractalNoise {
    /// The octaves, coarse to fine when made by `FractalNoise::random`.
    pub octaves: Vec<Octave>,
}

impl FractalNoise {
    /// `octaves` octaves from coarse to fine, the finest with cell `finest_cell` pixels, each
    /// finer one half the cell of the one before and `roughness` times its weight; random keys,
    /// rotations and offsets from `rng`.
    pub fn random(octaves: usize, finest_cell: f64, roughness: f64, rng: &mut ChaCha8Rng) -> Self {
        assert!(
            octaves >= 1,
            "FractalNoise::random: needs at least one octave"
        );
        let octaves = (0..octaves)
            .map(|k| {
                let theta = rng.gen_range(0.0..std::f64::consts::TAU);
                Octave {
                    key: rng.gen(),
                    cell: finest_cell * 2f64.powi((octaves - 1 - k) as i32),
                    cos: theta.cos(),
                    sin: theta.sin(),
                    offset: (rng.gen_range(0.0..1.0), rng.gen_range(0.0..1.0)),
                    weight: roughness.powi(k as i32),
                }
            })
            .collect();
        Self { octaves }
    }

    /// The noise value at `(x, y)`, in `[0, 1)`.
    pub fn at(&self, x: f64, y: f64) -> f64 {
        let (mut sum, mut total) = (0.0, 0.0);
        for o in &self.octaves {
            sum += o.weight * o.at(x, y);
            total += o.weight;
        }
        sum / total
    }

    /// The smallest cell size, in pixels.
    pub fn finest_cell(&self) -> f64 {
        self.octaves
            .iter()
            .map(|o| o.cell)
            .fold(f64::INFINITY, f64::min)
    }
}

impl Octave {
    /// This octave's value at `(x, y)`, in `[0, 1)`.
    pub fn at(&self, x: f64, y: f64) -> f64 {
        let u = (self.cos * x + self.sin * y) / self.cell + self.offset.0;
        let v = (-self.sin * x + self.cos * y) / self.cell + self.offset.1;
        let (iu, iv) = (u.floor(), v.floor());
        let (fu, fv) = (fade(u - iu), fade(v - iv));
        let (iu, iv) = (iu as i64, iv as i64);
        let l = |du: i64, dv: i64| lattice(self.key, iu + du, iv + dv);
        let top = l(0, 0) + (l(1, 0) - l(0, 0)) * fu;
        let bottom = l(0, 1) + (l(1, 1) - l(0, 1)) * fu;
        top + (bottom - top) * fv
    }
}

/// Smoothstep `t²(3 − 2t)`.
fn fade(t: f64) -> f64 {
    t * t * (3.0 - 2.0 * t)
}

/// The lattice value at integer corner `(i, j)`, uniform in `[0, 1)`.
fn lattice(key: u64, i: i64, j: i64) -> f64 {
    let h = mix64(
        key ^ (i as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15)
            ^ (j as u64).wrapping_mul(0xC2B2_AE3D_27D4_EB4F),
    );
    (h >> 11) as f64 * (1.0 / (1u64 << 53) as f64)
}

/// The SplitMix64 finaliser: a bijective, well-mixing hash of 64 bits.
pub fn mix64(mut z: u64) -> u64 {
    z = z.wrapping_add(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

//! Spec §19 metrics over a valid set `V`, with `e = |d_pred − d_gt|`:
//! EPE = mean of `e`; bad-τ = `100·|{e > τ}|/|V|` for τ = 1, 2, 3; KITTI D1 (the official
//! benchmark definition, not IGEV's `e > 3` shortcut) = `100·|{e > 3 and e > 0.05·d_gt}|/|V|`.
//!
//! [`Counts`] holds the sums over a set of pixels, so that pixel-pooled and per-image averages
//! can both be formed from the same per-image counts. Sums run in `f64` in pixel order.

use serde_json::{json, Value};

/// The sums behind the metrics over some set of valid pixels.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Counts {
    /// `|V|`.
    pub pixels: u64,
    /// `Σ e` over `V`.
    pub error_sum: f64,
    /// `|{e > τ}|` for τ = 1, 2, 3.
    pub over: [u64; 3],
    /// `|{e > 3 and e > 0.05·d_gt}|`.
    pub d1: u64,
}

impl Counts {
    /// The counts of `pred` against `gt` over the pixels where `valid` holds (all three
    /// row-major over the same pixels). Panics if the lengths differ.
    pub fn of(pred: &[f32], gt: &[f32], valid: &[bool]) -> Self {
        assert!(
            pred.len() == gt.len() && gt.len() == valid.len(),
            "Counts::of: {} predictions, {} GT values, {} valid flags",
            pred.len(),
            gt.len(),
            valid.len()
        );
        let mut c = Self::default();
        for ((&p, &g), _) in pred.iter().zip(gt).zip(valid).filter(|(_, &v)| v) {
            c.add(f64::from(p), f64::from(g));
        }
        c
    }

    /// Adds one valid pixel with prediction `pred` and ground truth `gt`.
    pub fn add(&mut self, pred: f64, gt: f64) {
        let e = (pred - gt).abs();
        // A NaN prediction counts as an error of every kind (its `e` is NaN, so compare the
        // negations: NaN > τ is false).
        let nan = e.is_nan();
        self.pixels += 1;
        self.error_sum += e;
        for (k, tau) in [1.0, 2.0, 3.0].iter().enumerate() {
            self.over[k] += u64::from(nan || e > *tau);
        }
        self.d1 += u64::from(nan || (e > 3.0 && e > 0.05 * gt));
    }

    /// The counts of the union of two disjoint pixel sets.
    pub fn merge(&self, other: &Self) -> Self {
        Self {
            pixels: self.pixels + other.pixels,
            error_sum: self.error_sum + other.error_sum,
            over: [0, 1, 2].map(|k| self.over[k] + other.over[k]),
            d1: self.d1 + other.d1,
        }
    }

    /// The metrics of these pixels (NaN for an empty set).
    pub fn metrics(&self) -> Metrics {
        let n = self.pixels as f64;
        let pct = |k: u64| 100.0 * k as f64 / n;
        Metrics {
            epe: self.error_sum / n,
            bad: self.over.map(pct),
            d1: pct(self.d1),
            pixels: self.pixels,
        }
    }
}

/// EPE (pixels) and the outlier rates (percent) over a valid set.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Metrics {
    /// End-point error: the mean absolute disparity error, in pixels.
    pub epe: f64,
    /// bad-1, bad-2, bad-3 in percent.
    pub bad: [f64; 3],
    /// KITTI D1 in percent.
    pub d1: f64,
    /// The valid pixels the metrics are over.
    pub pixels: u64,
}

impl Metrics {
    /// The five metrics with their names, in table order.
    pub fn named(&self) -> [(&'static str, f64); 5] {
        [
            ("epe", self.epe),
            ("bad1", self.bad[0]),
            ("bad2", self.bad[1]),
            ("bad3", self.bad[2]),
            ("d1", self.d1),
        ]
    }

    /// A JSON object of the metrics (NaN, for no valid pixels, as `null`).
    pub fn to_json(&self) -> Value {
        let mut m = serde_json::Map::new();
        for (name, v) in self.named() {
            m.insert(
                name.into(),
                if v.is_finite() { json!(v) } else { Value::Null },
            );
        }
        m.insert("valid_pixels".into(), json!(self.pixels));
        Value::Object(m)
    }
}

/// A fixed-width table: a header row and one row per `(label, metrics)`.
pub fn format_table(rows: &[(String, Metrics)]) -> String {
    let width = rows.iter().map(|(l, _)| l.len()).max().unwrap_or(0).max(5);
    let mut out = format!(
        "{:<width$} {:>9} {:>8} {:>8} {:>8} {:>8} {:>12}\n",
        "", "EPE (px)", "bad-1 %", "bad-2 %", "bad-3 %", "D1 %", "valid px"
    );
    for (label, m) in rows {
        out += &format!(
            "{label:<width$} {:>9.4} {:>8.3} {:>8.3} {:>8.3} {:>8.3} {:>12}\n",
            m.epe, m.bad[0], m.bad[1], m.bad[2], m.d1, m.pixels
        );
    }
    out
}

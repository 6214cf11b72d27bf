//! The one-cycle learning-rate schedule as IGEV configures PyTorch's `OneCycleLR` (spec §18.1):
//! linear annealing, no momentum cycling.

/// `OneCycleLR(max_lr, total_steps, pct_start, anneal_strategy="linear")` with PyTorch's
/// `div_factor = 25` and `final_div_factor = 1e4`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct OneCycle {
    /// The peak learning rate `max`, reached at the end of the warm-up.
    pub max_lr: f64,
    /// `T`, the number of steps the schedule spans.
    pub total_steps: u64,
    /// The fraction of `T` spent warming up linearly from `max/25` to `max`.
    pub pct_start: f64,
}

impl OneCycle {
    /// IGEV's schedule for `num_steps` training steps: max 2e-4, `T = num_steps + 100`, 1 % warm-up.
    pub fn igev(num_steps: u64) -> Self {
        Self {
            max_lr: 2e-4,
            total_steps: num_steps + 100,
            pct_start: 0.01,
        }
    }

    /// The learning rate of optimiser step `n` (0-based). With `lr₀ = max/25`, `lr_end = lr₀/1e4`
    /// and `e₁ = pct_start·T − 1`: `lr₀ + (max − lr₀)·n/e₁` for `n ≤ e₁`, else
    /// `max + (lr_end − max)·(n − e₁)/(T − 1 − e₁)`.
    pub fn lr(&self, n: u64) -> f64 {
        let initial = self.max_lr / 25.0;
        let last = initial / 1e4;
        let warmup_end = self.pct_start * self.total_steps as f64 - 1.0;
        let end = (self.total_steps - 1) as f64;
        let n = n as f64;
        // PyTorch's `_annealing_linear(start, end, pct) = (end - start) * pct + start`.
        let anneal = |from: f64, to: f64, pct: f64| (to - from) * pct + from;
        if n <= warmup_end {
            anneal(initial, self.max_lr, n / warmup_end)
        } else {
            anneal(self.max_lr, last, (n - warmup_end) / (end - warmup_end))
        }
    }
}

//! The lost test (the selected hypothesis' innovation window against its χ² bound) and the
//! forgetting factor that defines every window in time.

use super::HypothesisBank;
use crate::filter::Filter;

/// The per-read forgetting factor of a window that spans `span_s` seconds of reads, but no
/// fewer than `min_reads` reads: Σ λ^k = max(span/Δt, min_reads) at a steady rate, so the
/// bank behaves alike at 1 and at 100 reads/s.
pub(super) fn forgetting(dt_s: f64, span_s: f64, min_reads: f64) -> f64 {
    let by_time = (-dt_s.max(0.0) / span_s).exp();
    by_time.max(1.0 - 1.0 / min_reads)
}

impl<F: Filter> HypothesisBank<F> {
    /// `Some(passes)` once slot `i` has seen the window's minimum number of reads.
    pub(super) fn window_ok(&self, i: usize) -> Option<bool> {
        let h = self.slots[i].as_ref()?;
        if (h.age as usize) < self.params.lost_window {
            return None;
        }
        Some(h.window.passes(self.params.lost_p))
    }

    /// The forgetting factor of the lost test's window over a read `dt_s` after the last.
    pub(super) fn lost_lambda(&self, dt_s: f64) -> f64 {
        forgetting(
            dt_s,
            self.params.lost_window_s,
            self.params.lost_window as f64,
        )
    }
}

/// Wilson-Hilferty approximation of the χ²(k) quantile at upper-tail probability `p` (k need
/// not be an integer).
pub(super) fn chi2_quantile(k: f64, p: f64) -> f64 {
    // Normal quantile by a rational approximation (Abramowitz & Stegun 26.2.23), |error| < 5e-4.
    let t = (-2.0 * p.ln()).sqrt();
    let z = t
        - (2.515517 + 0.802853 * t + 0.010328 * t * t)
            / (1.0 + 1.432788 * t + 0.189269 * t * t + 0.001308 * t * t * t);
    let a = 2.0 / (9.0 * k);
    k * (1.0 - a + z * a.sqrt()).powi(3)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn windows_span_time_with_a_minimum_of_reads() {
        // 100 reads/s, 1 s span: about 100 reads of memory.
        let l = forgetting(0.01, 1.0, 8.0);
        assert!((1.0 / (1.0 - l) - 100.5).abs() < 1.0, "{l}");
        // 1 read/s: the minimum of 8 reads.
        let l = forgetting(1.0, 1.0, 8.0);
        assert!((1.0 / (1.0 - l) - 8.0).abs() < 1e-9, "{l}");
    }
}

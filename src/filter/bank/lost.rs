//! The lost test (the selected hypothesis' innovation window against its χ² bound), the
//! inferred noise, and the forgetting factor that defines every window in time.

use super::noise::{Evidence, NOISE_MIN_READS, NOISE_SPAN_S};
use super::HypothesisBank;
use crate::filter::{Filter, MeasNoise};

/// The per-read forgetting factor of a window that spans `span_s` seconds of reads, but no
/// fewer than `min_reads` reads: Σ λ^k = max(span/Δt, min_reads) at a steady rate, so the
/// bank behaves alike at 1 and at 100 reads/s.
pub(super) fn forgetting(dt_s: f64, span_s: f64, min_reads: f64) -> f64 {
    let by_time = (-dt_s.max(0.0) / span_s).exp();
    by_time.max(1.0 - 1.0 / min_reads)
}

impl<F: Filter> HypothesisBank<F> {
    /// The measurement noise the next read will be processed with: the configured R times the
    /// inferred factors (see [`Self::noise_scale`]).
    pub fn meas_noise(&self) -> MeasNoise {
        self.noise
    }

    /// The inferred noise scale (RSSI, phase): variance factors in
    /// [`NOISE_SCALE_MIN`](super::noise::NOISE_SCALE_MIN)..=[`NOISE_SCALE_MAX`](super::NOISE_SCALE_MAX)
    /// applied to the configured σ².
    pub fn noise_scale(&self) -> [f64; 2] {
        self.noise_scale.k()
    }

    /// Updates the inferred noise from this read's innovations of every live hypothesis,
    /// weighted by its posterior weight (`wmax`: the largest log-weight), and sets the R of
    /// the next read.
    pub(super) fn update_noise_scale(&mut self, dt_s: f64, wmax: f64) {
        let mut ev = [Evidence::default(); 2];
        let r = self.noise;
        for (_, h) in self.live() {
            let Some(inn) = h.last.filter(|_| h.age > 0) else {
                continue;
            };
            // Beyond 30 nats behind, a weight is below 1e-13 of the leader's: nothing to add.
            if h.log_w - wmax < -30.0 {
                continue;
            }
            let w = (h.log_w - wmax).exp();
            ev[0].add(w, inn.nis_rssi, r.var_rssi / inn.s_rssi);
            if inn.dim == 2 {
                ev[1].add(w, inn.nis_phase, r.var_phase / inn.s_phase);
            }
        }
        let lambda = forgetting(dt_s, NOISE_SPAN_S, NOISE_MIN_READS);
        self.noise_scale.update(ev, lambda);
        let k = self.noise_scale.k();
        self.noise = MeasNoise {
            var_rssi: self.noise_base.var_rssi * k[0],
            var_phase: self.noise_base.var_phase * k[1],
        };
    }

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

//! The windowed normalised-innovation (lost) test and the inferred noise scale.

use super::HypothesisBank;
use crate::filter::{Filter, MeasNoise};

/// Largest noise scale (variance multiplier) the bank infers: σ up to 3× the assumed one.
pub const NOISE_SCALE_MAX: f64 = 9.0;
/// Reads the running noise-scale estimate averages over (an exponential window).
const NOISE_SCALE_READS: f64 = 100.0;
/// Pseudo-reads at scale 1 the estimate starts with (so the first reads cannot swing it).
pub(super) const NOISE_SCALE_PRIOR_READS: f64 = 8.0;
/// Each normalised squared innovation component is clipped here before averaging (a 3σ
/// outlier, or a wrong selection, raises the scale by a bounded step only).
const NOISE_SCALE_CLIP: f64 = 9.0;
/// Mean of min(χ²(1), NOISE_SCALE_CLIP): what the clipped average is when R is right.
const NOISE_SCALE_CLIPPED_MEAN: f64 = 0.9946;

impl<F: Filter> HypothesisBank<F> {
    /// The measurement noise the next read will be processed with: the configured R, inflated
    /// by the scale inferred from the innovations (see [`Self::noise_scale`]).
    pub fn meas_noise(&self) -> MeasNoise {
        self.noise
    }

    /// The inferred noise scale (RSSI, phase): variance multipliers in 1..=[`NOISE_SCALE_MAX`]
    /// applied to the configured σ², 1 while the reads are no noisier than assumed.
    pub fn noise_scale(&self) -> [f64; 2] {
        [
            self.noise.var_rssi / self.noise_base.var_rssi,
            self.noise.var_phase / self.noise_base.var_phase,
        ]
    }

    /// Robust running estimate of the real noise scale from the selected hypothesis' innovations:
    /// each component's Δz²/S (χ²(1) when R is right) is clipped, scaled back to the base R and
    /// averaged over about [`NOISE_SCALE_READS`] reads. Only inflates: an assumed σ larger than
    /// the real one just makes the bank conservative.
    pub(super) fn update_noise_scale(&mut self) {
        let sel = self.sel();
        if self.lost || (sel.age as usize) < self.params.lost_window || sel.log_w < -1.0 {
            // Only a selection that explains the reads says anything about their noise.
            return;
        }
        let last_nis = sel.last_nis;
        self.noise_reads = (self.noise_reads + 1.0).min(NOISE_SCALE_READS);
        let a = 1.0 / self.noise_reads;
        let scale = self.noise_scale();
        let dims = if self.phase_on { 2 } else { 1 };
        for (j, &u) in last_nis.iter().enumerate().take(dims) {
            let x = u.min(NOISE_SCALE_CLIP) * scale[j];
            self.noise_mean[j] += a * (x - self.noise_mean[j]);
        }
        let k =
            |j: usize| (self.noise_mean[j] / NOISE_SCALE_CLIPPED_MEAN).clamp(1.0, NOISE_SCALE_MAX);
        self.noise = MeasNoise {
            var_rssi: self.noise_base.var_rssi * k(0),
            var_phase: self.noise_base.var_phase * k(1),
        };
    }

    /// `Some(passes)` once slot `i` has a full window of reads.
    pub(super) fn window_ok(&self, i: usize) -> Option<bool> {
        let h = self.slots[i].as_ref()?;
        let n = self.params.lost_window;
        if (h.age as usize) < n {
            return None;
        }
        let (sum, k) = h.window_sum(n);
        Some(sum <= self.chi2_bound[k])
    }
}

/// Wilson-Hilferty approximation of the χ²(k) quantile at upper-tail probability `p`.
pub(super) fn chi2_quantile(k: f64, p: f64) -> f64 {
    // Normal quantile by a rational approximation (Abramowitz & Stegun 26.2.23), |error| < 5e-4.
    let t = (-2.0 * p.ln()).sqrt();
    let z = t
        - (2.515517 + 0.802853 * t + 0.010328 * t * t)
            / (1.0 + 1.432788 * t + 0.189269 * t * t + 0.001308 * t * t * t);
    let a = 2.0 / (9.0 * k);
    k * (1.0 - a + z * a.sqrt()).powi(3)
}

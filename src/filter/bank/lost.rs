//! The windowed normalised-innovation (lost) test and the inferred noise scale.

use super::{HypothesisBank, MAX_WINDOW};
use crate::filter::{Filter, MeasNoise};
use crate::prefetch;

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
    /// averaged over about [`NOISE_SCALE_READS`] reads. A σ assumed too small otherwise makes
    /// every weight update overconfident (one noisy read then moves a far hypothesis ahead by
    /// many nats) and the absolute χ² lost test fail on a good track. Only inflates: an assumed
    /// σ larger than the real one just makes the bank conservative.
    pub(super) fn update_noise_scale(&mut self) {
        let (s, sel) = (&self.slots, self.selected);
        if self.lost || (s.age[sel] as usize) < self.params.lost_window || s.w[sel] < -1.0 {
            // Only a selection that explains the reads says anything about their noise.
            return;
        }
        self.noise_reads = (self.noise_reads + 1.0).min(NOISE_SCALE_READS);
        let a = 1.0 / self.noise_reads;
        let scale = self.noise_scale();
        let dims = if self.phase_on { 2 } else { 1 };
        let last_nis = [s.nis_rssi[sel], s.nis_phase[sel]];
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

    /// `Some(passes)` once the slot has a full window of reads.
    pub(super) fn window_ok(&self, i: usize) -> Option<bool> {
        if (self.slots.age[i] as usize) < self.params.lost_window {
            return None;
        }
        let (sum, k) = self.window(i);
        Some(sum <= self.chi2_bound[k])
    }

    /// Sum of slot `i`'s normalised innovations over the last `lost_window` reads, and their
    /// measurement dimensions (the slot has at least that many reads).
    pub(super) fn window(&self, i: usize) -> (f64, usize) {
        self.window_n(i, self.params.lost_window)
    }

    /// The same over the last `n` (≤ the slot's age, ≤ `lost_window`) reads.
    pub(super) fn window_n(&self, i: usize, n: usize) -> (f64, usize) {
        self.rings.window(i, self.slots.age[i], n)
    }
}

/// Every slot's normalised innovations and measurement dimensions over its last reads, for the
/// window test: slot i's ring is entries `i·len ..` of each array, indexed by the slot's age
/// modulo `len`, the smallest power of two that holds `lost_window` reads. Rings of the window's
/// length rather than [`MAX_WINDOW`]'s (and apart from [`super::Slots`], so that the passes over
/// all slots walk compact memory): at the default window of 8 a slot's ring is a line of
/// innovations and 8 bytes of dimensions, where 32-read rings made the step's writes sweep
/// 58 KB at n_f = 200 (benches/PERFORMANCE.md, fourteenth round).
#[derive(Debug, Clone)]
pub(super) struct NisRings {
    nis: Vec<f64>,
    dims: Vec<u8>,
    /// Entries per slot (a power of two).
    len: usize,
}

impl NisRings {
    /// Rings for `slots` slots and windows up to `window` (≤ [`MAX_WINDOW`]) reads.
    pub(super) fn new(slots: usize, window: usize) -> NisRings {
        assert!(window <= MAX_WINDOW);
        let len = window.next_power_of_two();
        NisRings {
            nis: vec![0.0; slots * len],
            dims: vec![0; slots * len],
            len,
        }
    }

    /// Records slot `i`'s innovation at the read it was `age` reads old.
    #[inline(always)]
    pub(super) fn push(&mut self, i: usize, age: u32, nis: f64, dim: u8) {
        let k = i * self.len + (age as usize & (self.len - 1));
        self.nis[k] = nis;
        self.dims[k] = dim;
    }

    /// The sum of slot `i`'s last `n` innovations (`n` ≤ `age`, ≤ the window) now that it
    /// is `age` reads old, and of their dimensions.
    pub(super) fn window(&self, i: usize, age: u32, n: usize) -> (f64, usize) {
        debug_assert!(n <= self.len && n <= age as usize);
        let base = i * self.len;
        let (mut sum, mut k) = (0.0, 0usize);
        for j in 0..n {
            let idx = base + ((age as usize - 1 - j) & (self.len - 1));
            sum += self.nis[idx];
            k += self.dims[idx] as usize;
        }
        (sum, k)
    }

    /// Asks for slot `i`'s ring ([`crate::prefetch`]).
    pub(super) fn prefetch(&self, i: usize) {
        let r = i * self.len..(i + 1) * self.len;
        prefetch::value(&self.nis[r.clone()]);
        prefetch::value(&self.dims[r]);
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

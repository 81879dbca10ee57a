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

/// Every slot's normalised innovations over its last reads, for the window test, by rows: row
/// r holds every slot's innovation at one step (slot i at entry `r·slots + i`), the steps
/// round a ring of `len` rows, the smallest power of two that holds `lost_window` reads. A live
/// slot is credited at every step (or dropped), so a slot `age` reads old has its last `age`
/// innovations (up to `len`) in the last rows. One row per step, rather than a ring per slot:
/// a dense bank's step writes a row of contiguous entries, in a loop the compiler vectorises,
/// where a ring per slot took a store to another line for each slot (benches/PERFORMANCE.md,
/// seventeenth round). The measurement dimension is the step's, the same for every slot.
#[derive(Debug, Clone)]
pub(super) struct NisRings {
    nis: Vec<f64>,
    /// Each row's measurement dimension.
    dims: Vec<u8>,
    slots: usize,
    /// Rows (a power of two).
    len: usize,
    /// The latest step's row.
    row: usize,
}

impl NisRings {
    /// Rings for `slots` slots and windows up to `window` (≤ [`MAX_WINDOW`]) reads.
    pub(super) fn new(slots: usize, window: usize) -> NisRings {
        assert!(window <= MAX_WINDOW);
        let len = window.next_power_of_two();
        NisRings {
            nis: vec![0.0; slots * len],
            dims: vec![0; len],
            slots,
            len,
            row: len - 1,
        }
    }

    /// A new step, whose innovations have measurement dimension `dim`: its row replaces the
    /// oldest.
    #[inline(always)]
    pub(super) fn begin_step(&mut self, dim: u8) {
        self.row = (self.row + 1) & (self.len - 1);
        self.dims[self.row] = dim;
    }

    /// Records slot `i`'s innovation at this step.
    #[inline(always)]
    pub(super) fn push(&mut self, i: usize, nis: f64) {
        self.nis[self.row * self.slots + i] = nis;
    }

    /// This step's row: slot i's innovation at entry i.
    #[inline(always)]
    pub(super) fn row_mut(&mut self) -> &mut [f64] {
        &mut self.nis[self.row * self.slots..][..self.slots]
    }

    /// The sum of slot `i`'s last `n` innovations (`n` ≤ `age`, ≤ the window) now that it
    /// is `age` reads old, newest first, and of their dimensions.
    pub(super) fn window(&self, i: usize, age: u32, n: usize) -> (f64, usize) {
        debug_assert!(n <= self.len && n <= age as usize);
        let (mut sum, mut k) = (0.0, 0usize);
        for j in 0..n {
            let r = (self.row + self.len - j) & (self.len - 1);
            sum += self.nis[r * self.slots + i];
            k += self.dims[r] as usize;
        }
        (sum, k)
    }

    /// Asks for what the next step touches of slot `i`'s innovations ([`crate::prefetch`]):
    /// its entry in the next row, and if `window`, its entries in the last rows too.
    pub(super) fn prefetch(&self, i: usize, window: bool) {
        let next = (self.row + 1) & (self.len - 1);
        prefetch::value(&self.nis[next * self.slots + i]);
        if window {
            for r in 0..self.len {
                prefetch::value(&self.nis[r * self.slots + i]);
            }
            prefetch::value(&self.dims[..]);
        }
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

//! The inferred measurement noise: the configured σ_RSSI and σ_φ are a starting point, and the
//! bank estimates, per component, the factor k by which the real noise variance differs.
//!
//! Each read, each live hypothesis' innovation component j has u = Δz_j² and predicted variance
//! S = c + k·R0 (c: the state's share, R0: the configured noise variance). Its Gaussian
//! log-likelihood's score in ln k is ½·f·(u/S − 1) with f = kR0/S, the share of S that is
//! noise, and its Fisher information ½·f². The estimate is a recursive Fisher scoring in ln k
//! over the hypotheses' posterior mixture, with the information forgotten over a span of time
//! (and at least a number of reads), so it starts and moves at any read rate, both ways. A
//! vague hypothesis (S ≫ R) carries f ≈ 0: it cannot pull the estimate, however small its
//! normalised innovation. Each u/S is clipped (an outlier moves the estimate by a bounded step);
//! the mean of the clipped χ²(1) is what is expected when k is right.

use super::lost::forgetting;
use super::HypothesisBank;
use crate::filter::{Filter, MeasNoise};

/// Range of the inferred variance factor: σ from a third of the configured one (a reader
/// quieter than assumed) to five times it (4× noisier is well inside).
pub const NOISE_SCALE_MIN: f64 = 1.0 / 9.0;
pub const NOISE_SCALE_MAX: f64 = 25.0;
/// Clip of each normalised squared innovation component (3σ).
const CLIP: f64 = 9.0;
/// E[min(χ²(1), CLIP)].
const CLIPPED_MEAN: f64 = 0.9950;
/// Prior information, in reads at f = 1 (the first reads cannot swing the estimate).
const PRIOR_READS: f64 = 4.0;
/// The information is forgotten over this span of read time...
const NOISE_SPAN_S: f64 = 30.0;
/// ... and over no fewer reads.
const NOISE_MIN_READS: f64 = 30.0;

impl<F: Filter> HypothesisBank<F> {
    /// The measurement noise the next read will be processed with: the configured R times the
    /// inferred factors (see [`Self::noise_scale`]).
    pub fn meas_noise(&self) -> MeasNoise {
        self.noise
    }

    /// The inferred noise scale (RSSI, phase): variance factors in
    /// [`NOISE_SCALE_MIN`]..=[`NOISE_SCALE_MAX`] applied to the configured σ².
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
            let Some(inn) = h.last else {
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
}

/// The estimate of the noise variance factors (RSSI, phase).
#[derive(Debug, Clone, Copy)]
pub(super) struct NoiseScale {
    ln_k: [f64; 2],
    info: [f64; 2],
}

impl Default for NoiseScale {
    fn default() -> Self {
        NoiseScale {
            ln_k: [0.0; 2],
            info: [0.5 * PRIOR_READS; 2],
        }
    }
}

/// One component's evidence: the mixture's mean score and information for this read.
#[derive(Debug, Clone, Copy, Default)]
pub(super) struct Evidence {
    score: f64,
    info: f64,
    weight: f64,
}

impl Evidence {
    /// Adds one hypothesis' component with normalised squared innovation `nis` (u/S), noise
    /// share `f` (R/S) and posterior weight `w` (unnormalised).
    pub(super) fn add(&mut self, w: f64, nis: f64, f: f64) {
        if !(w > 0.0 && nis.is_finite() && f.is_finite()) {
            return;
        }
        self.score += w * 0.5 * f * (nis.min(CLIP) - CLIPPED_MEAN);
        self.info += w * 0.5 * f * f;
        self.weight += w;
    }
}

impl NoiseScale {
    /// The variance factors (RSSI, phase).
    pub(super) fn k(&self) -> [f64; 2] {
        [self.ln_k[0].exp(), self.ln_k[1].exp()]
    }

    /// One read's evidence per component, with forgetting factor `lambda` on what came before.
    pub(super) fn update(&mut self, evidence: [Evidence; 2], lambda: f64) {
        let (lo, hi) = (NOISE_SCALE_MIN.ln(), NOISE_SCALE_MAX.ln());
        for (j, e) in evidence.iter().enumerate() {
            if e.weight <= 0.0 {
                continue;
            }
            // The prior's information is a floor: reads that say little (f ≈ 0) never make
            // the information vanish, so they cannot move the estimate by much either.
            self.info[j] = (lambda * self.info[j] + e.info / e.weight).max(0.5 * PRIOR_READS);
            self.ln_k[j] = (self.ln_k[j] + e.score / e.weight / self.info[j]).clamp(lo, hi);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Feeds reads whose normalised innovations come from a noise `true_k` times the assumed
    /// variance, with the estimate's own R in the loop (S = c + kR0): the estimate converges to
    /// `true_k`, up or down, at a low and a high read rate.
    fn converge(true_k: f64, c_share: f64, reads: usize, lambda: f64) -> f64 {
        let mut ns = NoiseScale::default();
        // A deterministic stand-in for χ²(1): the squares of evenly spaced normal quantiles.
        let z: Vec<f64> = (1..=99)
            .map(|i| {
                let p = i as f64 / 100.0;
                // The normal quantile, by bisection.
                let mut lo = -5.0f64;
                let mut hi = 5.0f64;
                for _ in 0..60 {
                    let mid = 0.5 * (lo + hi);
                    if normal_cdf(mid) < p {
                        lo = mid;
                    } else {
                        hi = mid;
                    }
                }
                0.5 * (lo + hi)
            })
            .collect();
        for r in 0..reads {
            let k = ns.k()[0];
            let s = c_share + k;
            let u = (c_share + true_k) * z[(r * 37) % z.len()].powi(2);
            let mut e = Evidence::default();
            e.add(1.0, u / s, k / s);
            ns.update([e, Evidence::default()], lambda);
        }
        ns.k()[0]
    }

    fn normal_cdf(x: f64) -> f64 {
        // Abramowitz & Stegun 7.1.26 for erf.
        let t = 1.0 / (1.0 + 0.3275911 * x.abs() / 2f64.sqrt());
        let y = 1.0
            - (((((1.061405429 * t - 1.453152027) * t) + 1.421413741) * t - 0.284496736) * t
                + 0.254829592)
                * t
                * (-(x * x) / 2.0).exp();
        0.5 * (1.0 + x.signum() * y)
    }

    #[test]
    fn converges_up_and_down() {
        for &(true_k, lambda) in &[(11.0, 0.97), (11.0, 0.999), (0.45, 0.97), (1.0, 0.999)] {
            let k = converge(true_k, 0.05, 3000, lambda);
            assert!(
                (k / true_k - 1.0).abs() < 0.15,
                "true {true_k}, λ {lambda}: estimated {k}"
            );
        }
        // Capped.
        assert!((converge(100.0, 0.05, 3000, 0.97) - NOISE_SCALE_MAX).abs() < 1e-9);
    }

    #[test]
    fn a_vague_hypothesis_does_not_pull_it() {
        // Tiny normalised innovations from a hypothesis whose S is almost all state
        // uncertainty (f ≈ 0) leave the estimate where it is.
        let mut ns = NoiseScale::default();
        for _ in 0..1000 {
            let mut e = Evidence::default();
            e.add(1.0, 0.01, 1e-4);
            ns.update([e, e], 0.97);
        }
        assert!(ns.k()[0] > 0.95, "{:?}", ns.k());
    }
}

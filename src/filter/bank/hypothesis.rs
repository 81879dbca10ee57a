//! One hypothesis of the bank: a filter instance with its weight and the bookkeeping the bank's
//! tests look at (age, probation, its last innovation, its innovation window).

use crate::filter::{Filter, Innovation};

/// The motion a hypothesis assumes.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(super) enum Motion {
    /// Constant velocity with the velocity random walk σ_dv.
    Moving,
    /// Held still: v = 0 with a random walk a hundredth of σ_dv ([`HELD_DV_FRACTION`]), so a
    /// hold is estimated as a hold (the mean of its reads), not as a slow drift.
    Held,
    /// Manoeuvring: a random walk [`AGILE_DV_FACTOR`] times σ_dv, for a target that speeds
    /// up, slows down or turns faster than smooth motion allows.
    Agile,
    /// Moving steadily: a random walk [`STEADY_DV_FRACTION`] of σ_dv, for a target whose
    /// velocity changes less than σ_dv allows (a conveyor, a slow sweep).
    Steady,
}

impl Motion {
    /// The factor on σ_dv² of this motion's velocity random walk.
    pub(super) fn q_factor(self) -> f64 {
        match self {
            Motion::Moving => 1.0,
            Motion::Held => HELD_DV_FRACTION * HELD_DV_FRACTION,
            Motion::Agile => AGILE_DV_FACTOR * AGILE_DV_FACTOR,
            Motion::Steady => STEADY_DV_FRACTION * STEADY_DV_FRACTION,
        }
    }
}

/// A held hypothesis' velocity random walk, as a fraction of σ_dv: small enough that a hold is
/// averaged over its whole length. The position sd a velocity random walk σ adds over a hold of
/// T seconds is σ·T^1.5/√3: at the default σ_dv (0.0003 m/s per √s) and this fraction, under a
/// millimetre over a one-minute hold (a tenth would let it wander by 8 mm). A target that moves
/// again is taken over by the restarted and agile hypotheses spawned beside it.
pub(super) const HELD_DV_FRACTION: f64 = 0.01;
/// An agile hypothesis' velocity random walk, as a multiple of σ_dv.
pub(super) const AGILE_DV_FACTOR: f64 = 10.0;
/// A steady hypothesis' velocity random walk, as a fraction of σ_dv. Steady motion is followed
/// best with a smaller σ_dv than the default, which also has to let a track follow changes: on
/// the matrix's steps and sweeps at 3 reads/s and more the oracle does best with a third of it
/// (tests/common/matrix.rs).
pub(super) const STEADY_DV_FRACTION: f64 = 1.0 / 3.0;

/// Where a hypothesis came from.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(super) enum Origin {
    /// One of the n_f the bank starts with (paper Sec. III-A).
    Initial,
    /// Re-seeded where the recent reads point, a distance unrelated to the track: on probation
    /// for its first reads.
    Reseeded,
    /// A "motion changed" hypothesis spawned at the selection's distance.
    Spawned,
}

/// A filter instance and what the bank knows of it.
#[derive(Debug, Clone)]
pub(super) struct Hypothesis<F> {
    pub(super) filter: F,
    pub(super) motion: Motion,
    /// Log-space weight (eqs. 12/20), relative to the leader (≤ 0).
    pub(super) log_w: f64,
    /// Reads since the hypothesis was (re)seeded.
    pub(super) age: u32,
    /// Read time at which it was (re)seeded, seconds (−∞ for the initial ones).
    pub(super) born_s: f64,
    pub(super) origin: Origin,
    /// The last read's innovation (`None` until its first read).
    pub(super) last: Option<Innovation>,
    /// Its normalised innovations over the recent reads, for the lost test.
    pub(super) window: NisWindow,
}

impl<F: Filter> Hypothesis<F> {
    pub(super) fn new(
        filter: F,
        motion: Motion,
        log_w: f64,
        origin: Origin,
        born_s: f64,
    ) -> Hypothesis<F> {
        Hypothesis {
            filter,
            motion,
            log_w,
            age: 0,
            born_s,
            origin,
            last: None,
            window: NisWindow::default(),
        }
    }

    /// Distance (m) of the mean.
    pub(super) fn d_m(&self) -> f64 {
        self.filter.mean()[0]
    }

    /// Credits one step's innovation: the weight update −½(NIS + `ln_det_s`) (eqs. 12/20 with
    /// `ln_det_s` = 0), and the window with forgetting factor `lambda`.
    pub(super) fn credit(&mut self, inn: &Innovation, ln_det_s: f64, lambda: f64) {
        self.log_w -= 0.5 * (inn.nis + ln_det_s);
        self.window.push(inn.nis, inn.dim, lambda);
        self.last = Some(*inn);
        self.age = self.age.saturating_add(1);
    }
}

/// An exponentially forgetting window of normalised innovations: Q = Σ λ^k NIS_k, with the
/// weighted measurement dimensions M = Σ λ^k dim_k and V = Σ λ^2k dim_k. If the hypothesis
/// explains the reads, each NIS is χ²(dim) and Q has mean M and variance 2V, which
/// Satterthwaite's approximation turns into a scaled χ²: Q ≈ (V/M)·χ²(M²/V).
#[derive(Debug, Clone, Copy, Default)]
pub(super) struct NisWindow {
    q: f64,
    m: f64,
    v: f64,
}

impl NisWindow {
    fn push(&mut self, nis: f64, dim: u8, lambda: f64) {
        let dim = f64::from(dim);
        self.q = lambda * self.q + nis;
        self.m = lambda * self.m + dim;
        self.v = lambda * lambda * self.v + dim;
    }

    /// Whether Q stays within its upper `p` quantile (see the type's doc).
    pub(super) fn passes(&self, p: f64) -> bool {
        if self.m <= 0.0 {
            return true;
        }
        let scale = self.v / self.m;
        self.q <= scale * super::lost::chi2_quantile(self.m / scale, p)
    }
}

//! The estimator: one Kalman filter per distance hypothesis, and the multi-hypothesis bank over
//! them (paper Sec. III).
//!
//! - [`ukf::Ukf`] and [`ekf::Ekf`] are single instances of the paper's equations (eqs. 4-10
//!   and 13-18), behind the small [`Filter`] trait: the one implementation of each filter.
//! - [`bank::Bank`] runs n_f instances, weights them (eqs. 12 and 20), selects one, keeps them
//!   physical, notices when the selection stops explaining the reads and re-seeds.
//!
//! State x = [d, v]: distance probe-target (m) and its rate (m/s), constant-velocity dynamics with
//! a velocity random walk (eq. 4) over the real Δt between reads: d' = d + Δt·v, v' = v + n with
//! n ~ N(0, σ_dv²·Δt/1 s). At Δt = 1 s this is the paper's discrete model with Q(2,2) = σ_Δv².
//!
//! Pure: no I/O, no clocks.
//!
//! What the daemon does per pair:
//!
//! ```
//! use m6e_track::filter::{Bank, BankParams, BankState, ProbeRead};
//! use m6e_track::model::{Model, ModelParams};
//!
//! // `[pair.model]` and `[pair.filter]`, validated (errors name the key).
//! let model = Model::new(ModelParams::default()).unwrap();
//! let mut bank = Bank::new(model.clone(), BankParams::default()).unwrap();
//! // Each probe read (the tracker makes one of each decoded `TagRead`); here a still target at
//! // 8 cm read ten times a second, hopping over four channels.
//! let channels_khz = [865_700, 866_300, 866_900, 867_500];
//! for k in 0..50 {
//!     let freq_khz = channels_khz[k % 4];
//!     let z = model.predict(0.08, freq_khz);
//!     let read = ProbeRead {
//!         t_s: 0.1 * k as f64,
//!         rssi_dbm: z.rssi_dbm.round(),
//!         phase_deg: z.phase_rad.to_degrees().round() % 180.0,
//!         freq_khz,
//!     };
//!     match bank.step(&read) {
//!         // One `DIST` object: d, d_sd, v, v_sd, state, hyp, hyps, conf.
//!         Ok(est) => assert!(est.d_m > 0.0 && est.state.as_str().len() > 0),
//!         // Refused (counted in `bank.counters()`): nothing else lost.
//!         Err(e) => eprintln!("read refused: {e}"),
//!     }
//! }
//! let last = bank.last_estimate().unwrap();
//! assert!((last.d_m - 0.08).abs() < 0.01);
//! assert_eq!(last.state, BankState::Tracking);
//! // After `stale_after_s` without reads: `bank.reset()`.
//! ```

pub mod bank;
pub mod ekf;
pub mod linalg;
pub mod ukf;

pub use bank::{
    Bank, BankCounters, BankError, BankMode, BankParams, BankState, Estimate, FilterKind,
    HypothesisBank, HypothesisView, PhaseMode, ProbeRead, ReadError,
};
pub use ekf::Ekf;
pub use linalg::Cov2;
pub use ukf::Ukf;

use crate::model::Channel;

/// One measurement as the filter sees it: RSSI in dBm and, unless running phase-less, the
/// phase in rad (any representative modulo π).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Observation {
    pub rssi_dbm: f64,
    pub phase_rad: Option<f64>,
}

/// Measurement noise variances assumed by the filter (the paper's R, eq. 10).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MeasNoise {
    /// σ_RSSI², dB².
    pub var_rssi: f64,
    /// σ_φ², rad².
    pub var_phase: f64,
}

/// What an update learned: the normalised innovation squared Δzᵀ S⁻¹ Δz (eqs. 11/19) and the
/// measurement dimension it was computed over (2 with phase, 1 phase-less), and each
/// component's own normalised square Δz_i² / S_ii (each χ²(1) if the assumed R is right: the
/// bank estimates the real noise scale from them).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Innovation {
    pub nis: f64,
    pub dim: u8,
    /// Δz_RSSI² / S_RSSI,RSSI.
    pub nis_rssi: f64,
    /// Δz_φ² / S_φφ (0 phase-less).
    pub nis_phase: f64,
    /// S's diagonal: the predicted variances of the RSSI (dB²) and of the phase (rad², 0
    /// phase-less), R included.
    pub s_rssi: f64,
    pub s_phase: f64,
    /// ln det S: with the NIS, the Gaussian log-likelihood of the read,
    /// −½(Δzᵀ S⁻¹ Δz + ln det S + dim·ln 2π).
    pub ln_det_s: f64,
}

/// Why a filter step failed. The filter is left unchanged when this is returned.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
pub enum FilterError {
    #[error("the covariance is not positive definite (even after repair)")]
    NotPositiveDefinite,
    #[error("a non-finite value appeared in the filter")]
    NonFinite,
    #[error("the innovation covariance is singular")]
    SingularInnovation,
}

/// The interface the bank (and anything else) uses over both filter kinds.
pub trait Filter: Clone {
    /// An instance with mean [d_m, v_mps] and covariance `p`.
    fn init(d_m: f64, v_mps: f64, p: Cov2) -> Self;
    /// The current mean [d (m), v (m/s)].
    fn mean(&self) -> [f64; 2];
    /// The current covariance.
    fn cov(&self) -> Cov2;
    /// Predict over `dt_s` with velocity random-walk variance `q_vv` (m²/s², already scaled by
    /// Δt), then correct with `obs` on the carrier `ch`. On error the state is not changed.
    fn step(
        &mut self,
        dt_s: f64,
        q_vv: f64,
        obs: &Observation,
        ch: &Channel<'_>,
        noise: &MeasNoise,
    ) -> Result<Innovation, FilterError>;
}

//! The multi-hypothesis bank (paper Sec. III-A/B "MHEKF"/"MHUKF"), made robust.
//!
//! n_f filter instances start evenly over [d_min, d_max] with σ_d0 = (d_max − d_min)/n_f/6 and
//! v = 0 (paper Sec. III-A). Each read steps every live instance and adds −½·NIS to its
//! log-space weight (eqs. 12 and 20); weights are kept bounded by subtracting the maximum. The
//! online estimate is the instance with the largest weight at each read; the offline one is the
//! instance with the largest final weight ([`Bank::best_slot`]).
//!
//! Beyond the paper (DESIGN.md "The estimator"):
//! - **Physical hypotheses.** An instance whose d leaves [d_floor, d_ceiling] (or whose filter
//!   fails) is dropped; [d_min, d_max] is only where instances start and are re-seeded, so a
//!   target may be tracked beyond d_max.
//! - **Noise scale inferred.** The configured σ_RSSI and σ_φ are a floor: a robust running mean
//!   of the selected instance's per-component normalised squared innovations inflates R (up to
//!   [`NOISE_SCALE_MAX`]×) when the reads are noisier than assumed. A σ assumed too small makes
//!   every weight update (eqs. 12/20) overconfident, so that one noisy read moves a far-off
//!   hypothesis ahead by many nats, and makes the absolute χ² lost test below fail on a good
//!   track; a real reader's noise is not known in advance (tests/noise_mismatch.rs).
//! - **Lost detection.** The selected instance's normalised innovations over the last
//!   `lost_window` reads are tested against the χ² bound they would meet if it explained the
//!   reads; failing it makes the state `lost`.
//! - **Recovery.** Losing (or losing most slots) triggers re-seeding: the distances that best
//!   explain the recent reads are found on a grid over [d_floor, d_ceiling] and free or hopeless
//!   slots restart there, some nats behind the leader, so they take over only if they explain
//!   the next reads clearly better. A good track is never replaced by this.
//! - **Motion changes.** The paper's bank collapses onto one track that overshoots when the
//!   target stops or turns. Once a second (of read time) a "the motion changed" hypothesis is
//!   spawned at the selected one's distance with v = 0 and the initial velocity uncertainty,
//!   in a hopeless slot; if the target stopped or turned it explains the next reads better and
//!   takes over. So σ_dv can describe smooth motion between changes, which keeps the estimate
//!   quiet, without making it lag at every turn.
//! - **Probation.** A re-seeded or spawned hypothesis is not selected before it has seen a few
//!   reads, so one lucky read cannot make the estimate jump; a re-seeded one far from an
//!   established selection must moreover explain its reads (up to `lost_window` of them)
//!   clearly better than the selection explains the same reads.
//! - **Duplicates merged.** Instances that have collapsed onto the selected one (within a fraction
//!   of its standard deviation) are merged into it (weights added), which makes `conf` mean
//!   "how much of the belief is on this track", and frees their slots.
//! - **Optional pruning.** Instances far behind the leader are dropped to save time; recovery
//!   re-seeds slots when needed.
//! - **Phase-less mode.** With a reader that reports no phase, the bank runs on RSSI alone
//!   ([`PhaseMode`]); `auto` detects a constant phase over the first reads and says so in
//!   [`Estimate::phase_used`].
//!
//! No allocation after [`Bank::new`]: every buffer is sized there.

use super::linalg::Cov2;
use super::{Ekf, Filter, FilterError, MeasNoise, Observation, Ukf};
use crate::model::{wrap_mod_pi, wrap_phase_residual, Model, ModelParams};

/// Which filter each hypothesis runs (`[pair.filter] kind`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum FilterKind {
    /// `"mhukf"`: unscented (paper Sec. III-B).
    Mhukf,
    /// `"mhekf"`: extended (paper Sec. III-A).
    Mhekf,
}

impl FilterKind {
    pub fn as_str(self) -> &'static str {
        match self {
            FilterKind::Mhukf => "mhukf",
            FilterKind::Mhekf => "mhekf",
        }
    }

    pub fn parse(s: &str) -> Option<FilterKind> {
        match s {
            "mhukf" => Some(FilterKind::Mhukf),
            "mhekf" => Some(FilterKind::Mhekf),
            _ => None,
        }
    }
}

/// Whether the phase is used (`[pair.filter] phase`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum PhaseMode {
    /// `"auto"`: use it, unless the first [`PHASE_AUTO_READS`] reads all report the same phase
    /// while their RSSI or channel changed (an M6e Nano reports 0 or a constant), in which case
    /// the bank restarts on RSSI alone and replays those reads. (A real phase changes with the
    /// channel and with the distance.)
    Auto,
    /// `"on"`: always use the phase.
    On,
    /// `"off"`: RSSI only.
    Off,
}

impl PhaseMode {
    pub fn as_str(self) -> &'static str {
        match self {
            PhaseMode::Auto => "auto",
            PhaseMode::On => "on",
            PhaseMode::Off => "off",
        }
    }

    pub fn parse(s: &str) -> Option<PhaseMode> {
        match s {
            "auto" => Some(PhaseMode::Auto),
            "on" => Some(PhaseMode::On),
            "off" => Some(PhaseMode::Off),
            _ => None,
        }
    }
}

/// Reads looked at by [`PhaseMode::Auto`] before deciding that the phase is junk.
pub const PHASE_AUTO_READS: usize = 24;

/// Longest `lost_window` (and the recent-read buffer used to re-seed).
pub const MAX_WINDOW: usize = 32;

/// The bank's parameters: `[pair.filter]` in the configuration (DESIGN.md). The defaults are the
/// daemon's own, chosen for real motion rather than copied from one of the paper's runs.
#[derive(Debug, Clone, PartialEq)]
pub struct BankParams {
    /// `kind`: MHUKF or MHEKF. Default MHUKF (the paper's better one).
    pub kind: FilterKind,
    /// `hypotheses`: n_f. Default 50 (paper Sec. IV-E, V).
    pub hypotheses: usize,
    /// `d_min_m`: hypotheses start (and are re-seeded) evenly over [d_min_m, d_max_m].
    /// Default 0.01 m (paper).
    pub d_min_m: f64,
    /// `d_max_m`: default 0.2 m (paper Sec. IV-F, V).
    pub d_max_m: f64,
    /// `d_floor_m`: no hypothesis is trusted below this (the far-field model's pole is at 0).
    /// Default 0.005 m.
    pub d_floor_m: f64,
    /// `d_ceiling_m`: nor above this. Default 1.0 m (beyond ~0.5 m the model is flat).
    pub d_ceiling_m: f64,
    /// `sigma_rssi_db`: RSSI noise assumed. Default 0.6 dB: the paper's 0.5 dB plus the
    /// reader's integer-dBm quantization (uniform, sd 1/√12 ≈ 0.29 dB), root-sum-square.
    pub sigma_rssi_db: f64,
    /// `sigma_phase_deg`: phase noise assumed. Default 3°: about 2° of read noise plus the
    /// integer-degree quantization and some model mismatch; the paper's simulations' 10°
    /// throws away most of the phase's information, its experiments' 0.2° (Sec. V) trusts the
    /// model far beyond what it is. Both σ are floors: the bank inflates them when the
    /// innovations show noisier reads (a phase noise of 5° is then handled, see the module doc).
    pub sigma_phase_deg: f64,
    /// `sigma_v0_mps`: initial velocity sd, also that of re-seeded and spawned hypotheses.
    /// Default 0.01 m/s: instances start at v = 0 while the target may already move at a cm/s
    /// or so; the paper's 1e-4..1e-3 m/s makes the start (and every recovery) lag.
    pub sigma_v0_mps: f64,
    /// `sigma_dv_mps`: velocity random walk, sd sigma_dv_mps·√(Δt/1 s). Default 0.0007 m/s:
    /// smooth motion between changes. Stops and turns are not left to this random walk (a
    /// single filter with a tight σ_dv lags by centimetres at every turn, one with a loose σ_dv
    /// is noisy everywhere): the bank spawns "motion changed" hypotheses (v = 0, σ_v0) once a
    /// second and switches to one when the target stopped or turned. Measured on the paper's
    /// trajectories (tests/accuracy.rs): 0.004 m/s costs ~40% more error on constant motion,
    /// 0.0005 m/s starts to lag.
    pub sigma_dv_mps: f64,
    /// `phase`: use the phase, or not, or detect ("auto", default).
    pub phase: PhaseMode,
    /// `prune`: drop instances more than `prune_nats` behind the leader (saves time). Default
    /// false: the full bank is the most robust.
    pub prune: bool,
    /// `prune_nats`: how far behind (in log-weight) an instance is hopeless. Default 50.
    pub prune_nats: f64,
    /// `lost_window`: reads in the normalised-innovation test. Default 8.
    pub lost_window: usize,
    /// `lost_p`: false-alarm probability of that test per read, if the selection is right.
    /// Default 1e-4.
    pub lost_p: f64,
}

impl Default for BankParams {
    fn default() -> BankParams {
        BankParams {
            kind: FilterKind::Mhukf,
            hypotheses: 50,
            d_min_m: 0.01,
            d_max_m: 0.2,
            d_floor_m: 0.005,
            d_ceiling_m: 1.0,
            sigma_rssi_db: 0.6,
            sigma_phase_deg: 3.0,
            sigma_v0_mps: 0.01,
            sigma_dv_mps: 0.0007,
            phase: PhaseMode::Auto,
            prune: false,
            prune_nats: 50.0,
            lost_window: 8,
            lost_p: 1e-4,
        }
    }
}

/// Why [`BankParams`] were refused (names are the configuration keys).
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum BankError {
    #[error("{name} must be finite and > 0, got {value}")]
    NotPositive { name: &'static str, value: f64 },
    #[error("hypotheses must be 1..=4096, got {0}")]
    Hypotheses(usize),
    #[error("need d_floor_m < d_min_m < d_max_m <= d_ceiling_m, got {d_floor_m}, {d_min_m}, {d_max_m}, {d_ceiling_m}")]
    Range {
        d_floor_m: f64,
        d_min_m: f64,
        d_max_m: f64,
        d_ceiling_m: f64,
    },
    #[error("lost_window must be 2..={MAX_WINDOW}, got {0}")]
    LostWindow(usize),
    #[error("lost_p must be in (0, 0.5), got {0}")]
    LostP(f64),
}

/// A read refused by [`Bank::step`]: counted, and (but for `NoHypothesis`) the bank unchanged.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ReadError {
    #[error("read time is not finite: {0}")]
    Time(f64),
    #[error("RSSI {0} dBm is not finite or outside -150..=30 dBm")]
    Rssi(f64),
    #[error("phase {0}° is not finite or outside 0..=360°")]
    Phase(f64),
    #[error("frequency {0} kHz is outside 100 MHz..6 GHz")]
    Frequency(u32),
    /// Every hypothesis failed or left the physical range on this read: the bank has started
    /// again from its initial hypotheses (the only refusal that changes the bank).
    #[error("every hypothesis failed on this read; the bank restarted")]
    NoHypothesis,
}

/// One probe read as the reader reports it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Read {
    /// Time of the read on the run's clock, seconds.
    pub t_s: f64,
    /// RSSI, dBm (an integer on the M6e).
    pub rssi_dbm: f64,
    /// Phase, degrees (an integer 0..180 on the M6e; taken modulo 180).
    pub phase_deg: f64,
    /// Carrier frequency, kHz.
    pub freq_khz: u32,
}

impl From<&crate::reads::TagRead> for Read {
    /// A decoded tag read as the bank takes it (time µs → s; integer dBm and degrees kept).
    fn from(r: &crate::reads::TagRead) -> Read {
        Read {
            t_s: r.t_us as f64 * 1e-6,
            rssi_dbm: r.rssi_dbm as f64,
            phase_deg: r.phase_deg as f64,
            freq_khz: r.freq_khz,
        }
    }
}

/// The bank's state, as DESIGN.md's `DIST` `state`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum BankState {
    /// No hypothesis yet clearly best.
    Converging,
    Tracking,
    /// The selected hypothesis no longer explains the reads; the bank is recovering.
    Lost,
}

impl BankState {
    pub fn as_str(self) -> &'static str {
        match self {
            BankState::Converging => "converging",
            BankState::Tracking => "tracking",
            BankState::Lost => "lost",
        }
    }
}

/// The estimate after one read: maps 1:1 onto DESIGN.md's `DIST` fields.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Estimate {
    /// `t`: the read's time, seconds.
    pub t_s: f64,
    /// `d`: distance probe-target, metres.
    pub d_m: f64,
    /// `d_sd`: of the selected hypothesis, metres.
    pub d_sd_m: f64,
    /// `v`: rate of change of d, m/s.
    pub v_mps: f64,
    /// `v_sd`, m/s.
    pub v_sd_mps: f64,
    /// `state`.
    pub state: BankState,
    /// `hyp`: 0-based slot of the selected hypothesis.
    pub hyp: u32,
    /// `hyps`: live hypotheses.
    pub hyps: u32,
    /// `conf`: the selected hypothesis' normalised weight, 0..1.
    pub conf: f64,
    /// Whether this read's phase was used (false in phase-less mode).
    pub phase_used: bool,
}

/// One live hypothesis, as [`HypothesisBank::hypothesis`] shows it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct HypothesisView {
    pub d_m: f64,
    pub v_mps: f64,
    pub cov: Cov2,
    /// Log-space weight relative to the leader (≤ 0), eqs. 12/20.
    pub log_weight: f64,
    /// Reads since the slot was (re)seeded.
    pub age: u32,
}

/// Counts of what the bank refused or repaired (for the daemon's summary).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct BankCounters {
    pub reads: u64,
    pub rejected: u64,
    /// Hypotheses dropped for leaving [d_floor, d_ceiling] (or for a d sd wider than it).
    pub out_of_range: u64,
    /// Hypotheses dropped because their filter failed (typed [`FilterError`]).
    pub filter_errors: u64,
    pub merged: u64,
    /// Hypotheses dropped for being hopeless: `prune_nats` behind with `prune`, else
    /// 1000 nats behind.
    pub pruned: u64,
    /// Re-seeding events, and hypotheses re-seeded.
    pub reseeds: u64,
    pub reseeded: u64,
    /// "Motion changed" hypotheses spawned at the selected distance.
    pub spawned: u64,
    /// Times the state went to `lost`.
    pub lost: u64,
}

/// Lowest log-weight, relative to the leader (bounded weights). A hypothesis this far behind
/// has lost by e^-1000: it is dropped and its slot reused (spawning, re-seeding), which keeps
/// the time per read down without touching any hypothesis that could still win.
const W_FLOOR: f64 = -1e3;
/// A re-seeded hypothesis starts this many nats behind the leader: it must explain the next
/// reads clearly better than the leader to take over.
const RESEED_PENALTY_NATS: f64 = 6.0;
/// A spawned "motion changed" hypothesis starts this many nats behind the leader.
const SPAWN_PENALTY_NATS: f64 = 3.0;
/// Distance grid for re-seeding, over [d_floor, d_ceiling].
const GRID: usize = 256;
/// Recent reads considered when re-seeding: those within this many seconds of the newest.
const RESEED_SPAN_S: f64 = 1.0;
/// Candidate distances taken per re-seeding event.
const RESEED_CANDIDATES: usize = 6;
/// Two hypotheses are duplicates within this many of the selected one's sds, in d and v.
const MERGE_SDS: f64 = 0.25;
/// `conf` needed (with a passing innovation test) for `tracking`.
const CONF_TRACKING: f64 = 0.5;
/// A re-seeded or spawned hypothesis is not selected before it has seen this many reads (one
/// lucky read must not make the estimate jump).
const PROBATION_READS: u32 = 3;
/// How often, in seconds of read time, a "the motion changed" hypothesis is spawned at the
/// selected one's distance with v = 0 and the initial velocity uncertainty.
const SPAWN_EVERY_S: f64 = 1.0;
/// Only slots at least this far behind the leader (nats) are recycled for spawning.
const SPAWN_RECYCLE_NATS: f64 = 10.0;
/// Largest noise scale (variance multiplier) the bank infers: σ up to 3× the assumed one.
pub const NOISE_SCALE_MAX: f64 = 9.0;
/// Reads the running noise-scale estimate averages over (an exponential window).
const NOISE_SCALE_READS: f64 = 100.0;
/// Pseudo-reads at scale 1 the estimate starts with (so the first reads cannot swing it).
const NOISE_SCALE_PRIOR_READS: f64 = 8.0;
/// Each normalised squared innovation component is clipped here before averaging (a 3σ
/// outlier, or a wrong selection, raises the scale by a bounded step only).
const NOISE_SCALE_CLIP: f64 = 9.0;
/// Mean of min(χ²(1), NOISE_SCALE_CLIP): what the clipped average is when R is right.
const NOISE_SCALE_CLIPPED_MEAN: f64 = 0.9946;
/// Two hypotheses are "far apart" beyond this many sds of their combined d uncertainty.
const FAR_SDS: f64 = 3.0;
/// A far re-seeded hypothesis replaces an established selection only if its normalised
/// innovations over its reads (up to `lost_window`) sum to at least this much less (≈ 5 nats)
/// than the selection's over the same reads.
const SWITCH_NIS: f64 = 10.0;

/// One hypothesis slot.
#[derive(Debug, Clone)]
struct Slot<F> {
    filter: F,
    /// Log-space weight w̄ (eqs. 12/20), relative to the leader (≤ 0).
    w: f64,
    alive: bool,
    /// Reads since this slot was (re)seeded.
    age: u32,
    /// Re-seeded or spawned (on probation until `PROBATION_READS` reads), not an initial one.
    fresh: bool,
    /// Re-seeded from the grid (a distance unrelated to the track), not spawned or initial.
    reseeded: bool,
    /// Normalised innovations of the last reads, a ring indexed by `age`.
    nis: [f64; MAX_WINDOW],
    /// Measurement dimensions of those reads.
    dims: [u8; MAX_WINDOW],
    /// The last read's normalised squared innovation components (RSSI, phase).
    last_nis: [f64; 2],
}

/// The multi-hypothesis bank over filter type `F` (use [`Bank`] to pick at run time).
#[derive(Debug, Clone)]
pub struct HypothesisBank<F: Filter> {
    model: Model,
    params: BankParams,
    slots: Vec<Slot<F>>,
    /// The R the filters use now: `noise_base` times the inferred `noise_scale`.
    noise: MeasNoise,
    /// The R of the parameters (`sigma_rssi_db`, `sigma_phase_deg`).
    noise_base: MeasNoise,
    /// Running means of the selected hypothesis' clipped normalised squared innovations
    /// (RSSI, phase), in units of the base R, and how many reads they hold.
    noise_mean: [f64; 2],
    noise_reads: f64,
    t_prev: Option<f64>,
    phase_on: bool,
    /// Auto phase detection: still undecided, and the reads seen so far.
    phase_undecided: bool,
    first_reads: Vec<Read>,
    /// Recent reads (for re-seeding), a ring.
    recent: Vec<Read>,
    recent_next: usize,
    recent_len: usize,
    /// Grid costs for re-seeding.
    grid_cost: Vec<f64>,
    cands: Vec<f64>,
    selected: usize,
    lost: bool,
    /// Read time of the last spawn.
    t_spawn: Option<f64>,
    /// Reads since the last re-seeding.
    reads_since_reseed: u32,
    /// χ² bound for the window test, per measurement dimension sum (index = Σ dims).
    chi2_bound: Vec<f64>,
    counters: BankCounters,
    last: Option<Estimate>,
}

/// The bank the daemon holds: MHUKF or MHEKF chosen by [`BankParams::kind`].
#[derive(Debug, Clone)]
pub enum Bank {
    Ukf(HypothesisBank<Ukf>),
    Ekf(HypothesisBank<Ekf>),
}

impl Bank {
    pub fn new(model: Model, params: BankParams) -> Result<Bank, BankError> {
        Ok(match params.kind {
            FilterKind::Mhukf => Bank::Ukf(HypothesisBank::new(model, params)?),
            FilterKind::Mhekf => Bank::Ekf(HypothesisBank::new(model, params)?),
        })
    }

    /// Feed one read; the estimate after it, or why it was refused (counted, bank unchanged).
    pub fn step(&mut self, read: &Read) -> Result<Estimate, ReadError> {
        match self {
            Bank::Ukf(b) => b.step(read),
            Bank::Ekf(b) => b.step(read),
        }
    }

    /// Back to the initial hypotheses (e.g. after the pair went stale).
    pub fn reset(&mut self) {
        match self {
            Bank::Ukf(b) => b.reset(),
            Bank::Ekf(b) => b.reset(),
        }
    }

    /// The slot with the largest weight now (offline selection: call after the last read).
    pub fn best_slot(&self) -> usize {
        match self {
            Bank::Ukf(b) => b.best_slot(),
            Bank::Ekf(b) => b.best_slot(),
        }
    }

    pub fn counters(&self) -> BankCounters {
        match self {
            Bank::Ukf(b) => b.counters(),
            Bank::Ekf(b) => b.counters(),
        }
    }

    pub fn last_estimate(&self) -> Option<Estimate> {
        match self {
            Bank::Ukf(b) => b.last,
            Bank::Ekf(b) => b.last,
        }
    }

    /// Slot `i`, when live (see [`HypothesisBank::hypothesis`]).
    pub fn hypothesis(&self, i: usize) -> Option<HypothesisView> {
        match self {
            Bank::Ukf(b) => b.hypothesis(i),
            Bank::Ekf(b) => b.hypothesis(i),
        }
    }

    pub fn params(&self) -> &BankParams {
        match self {
            Bank::Ukf(b) => b.params(),
            Bank::Ekf(b) => b.params(),
        }
    }

    /// The inferred noise scale (RSSI, phase), see [`HypothesisBank::noise_scale`].
    pub fn noise_scale(&self) -> [f64; 2] {
        match self {
            Bank::Ukf(b) => b.noise_scale(),
            Bank::Ekf(b) => b.noise_scale(),
        }
    }

    /// Whether the phase is being used (false once running phase-less).
    pub fn phase_used(&self) -> bool {
        match self {
            Bank::Ukf(b) => b.phase_on,
            Bank::Ekf(b) => b.phase_on,
        }
    }
}

/// Wilson-Hilferty approximation of the χ²(k) quantile at upper-tail probability `p`.
fn chi2_quantile(k: f64, p: f64) -> f64 {
    // Normal quantile by a rational approximation (Abramowitz & Stegun 26.2.23), |error| < 5e-4.
    let t = (-2.0 * p.ln()).sqrt();
    let z = t
        - (2.515517 + 0.802853 * t + 0.010328 * t * t)
            / (1.0 + 1.432788 * t + 0.189269 * t * t + 0.001308 * t * t * t);
    let a = 2.0 / (9.0 * k);
    k * (1.0 - a + z * a.sqrt()).powi(3)
}

fn check_positive(name: &'static str, value: f64) -> Result<(), BankError> {
    if value.is_finite() && value > 0.0 {
        Ok(())
    } else {
        Err(BankError::NotPositive { name, value })
    }
}

impl BankParams {
    /// Checks the parameters (the configuration calls this to name a bad key).
    pub fn validate(&self) -> Result<(), BankError> {
        if !(1..=4096).contains(&self.hypotheses) {
            return Err(BankError::Hypotheses(self.hypotheses));
        }
        check_positive("d_floor_m", self.d_floor_m)?;
        check_positive("d_min_m", self.d_min_m)?;
        check_positive("d_max_m", self.d_max_m)?;
        check_positive("d_ceiling_m", self.d_ceiling_m)?;
        if !(self.d_floor_m < self.d_min_m
            && self.d_min_m < self.d_max_m
            && self.d_max_m <= self.d_ceiling_m)
        {
            return Err(BankError::Range {
                d_floor_m: self.d_floor_m,
                d_min_m: self.d_min_m,
                d_max_m: self.d_max_m,
                d_ceiling_m: self.d_ceiling_m,
            });
        }
        check_positive("sigma_rssi_db", self.sigma_rssi_db)?;
        check_positive("sigma_phase_deg", self.sigma_phase_deg)?;
        check_positive("sigma_v0_mps", self.sigma_v0_mps)?;
        check_positive("sigma_dv_mps", self.sigma_dv_mps)?;
        check_positive("prune_nats", self.prune_nats)?;
        if !(2..=MAX_WINDOW).contains(&self.lost_window) {
            return Err(BankError::LostWindow(self.lost_window));
        }
        if !(self.lost_p > 0.0 && self.lost_p < 0.5) {
            return Err(BankError::LostP(self.lost_p));
        }
        Ok(())
    }
}

impl<F: Filter> HypothesisBank<F> {
    /// A bank of `params.hypotheses` instances of `F` over `model`. The model's own floor is
    /// raised to `d_floor_m` if lower, so no hypothesis is ever evaluated nearer the pole.
    pub fn new(model: Model, params: BankParams) -> Result<HypothesisBank<F>, BankError> {
        params.validate()?;
        let model = if model.d_floor_m() < params.d_floor_m {
            Model::new(ModelParams {
                d_floor_m: params.d_floor_m,
                ..model.params().clone()
            })
            .expect("raising a valid model's floor keeps it valid")
        } else {
            model
        };
        let noise = MeasNoise {
            var_rssi: params.sigma_rssi_db.powi(2),
            var_phase: params.sigma_phase_deg.to_radians().powi(2),
        };
        let n = params.hypotheses;
        let dummy = Slot {
            filter: F::init(params.d_min_m, 0.0, Cov2::diag(1.0, 1.0)),
            w: 0.0,
            alive: false,
            age: 0,
            fresh: false,
            reseeded: false,
            nis: [0.0; MAX_WINDOW],
            dims: [0; MAX_WINDOW],
            last_nis: [0.0; 2],
        };
        let chi2_bound = (0..=2 * MAX_WINDOW)
            .map(|k| {
                if k == 0 {
                    f64::INFINITY
                } else {
                    chi2_quantile(k as f64, params.lost_p)
                }
            })
            .collect();
        let mut bank = HypothesisBank {
            model,
            phase_on: params.phase != PhaseMode::Off,
            phase_undecided: params.phase == PhaseMode::Auto,
            first_reads: Vec::with_capacity(PHASE_AUTO_READS),
            slots: vec![dummy; n],
            noise,
            noise_base: noise,
            noise_mean: [1.0; 2],
            noise_reads: NOISE_SCALE_PRIOR_READS,
            t_prev: None,
            recent: vec![
                Read {
                    t_s: 0.0,
                    rssi_dbm: 0.0,
                    phase_deg: 0.0,
                    freq_khz: 0
                };
                MAX_WINDOW
            ],
            recent_next: 0,
            recent_len: 0,
            grid_cost: vec![0.0; GRID],
            cands: Vec::with_capacity(RESEED_CANDIDATES),
            selected: 0,
            lost: false,
            t_spawn: None,
            reads_since_reseed: 0,
            chi2_bound,
            counters: BankCounters::default(),
            last: None,
            params,
        };
        bank.reset();
        Ok(bank)
    }

    pub fn params(&self) -> &BankParams {
        &self.params
    }

    pub fn counters(&self) -> BankCounters {
        self.counters
    }

    /// Back to the paper's initial hypotheses: n_f instances evenly over [d_min, d_max],
    /// σ_d0 = (d_max − d_min)/n_f/6, v = 0, σ_v0, weights 0; and to the configured R (the noise
    /// scale is learnt again: a re-initialised pair may be read under other conditions).
    pub fn reset(&mut self) {
        let n = self.slots.len();
        let p = &self.params;
        let span = p.d_max_m - p.d_min_m;
        let sd0 = span / n as f64 / 6.0;
        let cov = Cov2::diag(sd0 * sd0, p.sigma_v0_mps * p.sigma_v0_mps);
        for (i, s) in self.slots.iter_mut().enumerate() {
            // Centres of n equal segments of [d_min, d_max].
            let d = p.d_min_m + span * (i as f64 + 0.5) / n as f64;
            s.filter = F::init(d, 0.0, cov);
            s.w = 0.0;
            s.alive = true;
            s.age = 0;
            s.fresh = false;
            s.reseeded = false;
        }
        self.t_prev = None;
        self.t_spawn = None;
        self.reads_since_reseed = 0;
        self.phase_on = p.phase != PhaseMode::Off;
        self.phase_undecided = p.phase == PhaseMode::Auto;
        self.first_reads.clear();
        self.recent_len = 0;
        self.recent_next = 0;
        self.selected = 0;
        self.lost = false;
        self.last = None;
        self.noise = self.noise_base;
        self.noise_mean = [1.0; 2];
        self.noise_reads = NOISE_SCALE_PRIOR_READS;
    }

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
    fn update_noise_scale(&mut self) {
        let s = &self.slots[self.selected];
        if self.lost || (s.age as usize) < self.params.lost_window || s.w < -1.0 {
            // Only a selection that explains the reads says anything about their noise.
            return;
        }
        self.noise_reads = (self.noise_reads + 1.0).min(NOISE_SCALE_READS);
        let a = 1.0 / self.noise_reads;
        let scale = self.noise_scale();
        let dims = if self.phase_on { 2 } else { 1 };
        for (j, &u) in s.last_nis.iter().enumerate().take(dims) {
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

    /// The live slot with the largest weight among those off probation (online selection);
    /// any live slot if all are on probation. A re-seeded leader far from an established
    /// selection (one with a full window of reads) takes over only if it explains its own
    /// reads (up to a window) clearly better than the selection explains the same reads
    /// ([`SWITCH_NIS`]): a re-seeded hypothesis' weight lead won on a noisy read or two never
    /// makes the estimate jump. (Initial hypotheses have the whole run behind their weights;
    /// spawned ones start at the selection's distance.)
    fn select(&self) -> usize {
        let mut best = None;
        let mut bw = f64::NEG_INFINITY;
        for (i, s) in self.slots.iter().enumerate() {
            let eligible = !s.fresh || s.age >= PROBATION_READS;
            if s.alive && eligible && s.w > bw {
                bw = s.w;
                best = Some(i);
            }
        }
        let best = best.unwrap_or_else(|| self.best_slot());
        let cur = self.selected;
        let w = self.params.lost_window;
        let (c, b) = (&self.slots[cur], &self.slots[best]);
        if best == cur || !b.reseeded || !c.alive || (c.age as usize) < w {
            return best;
        }
        let (dc, db) = (c.filter.mean()[0], b.filter.mean()[0]);
        let sd = (c.filter.cov().dd + b.filter.cov().dd).max(0.0).sqrt();
        if (db - dc).abs() <= FAR_SDS * sd {
            return best;
        }
        // Over the challenger's reads (all of them, up to a window): with sparse reads a
        // selection that is badly lost must not be kept for a whole window.
        let n = (b.age as usize).min(w);
        if self.window_n(best, n).0 + SWITCH_NIS <= self.window_n(cur, n).0 {
            best
        } else {
            cur
        }
    }

    /// Sum of slot `i`'s normalised innovations over the last `lost_window` reads, and their
    /// measurement dimensions (the slot has at least that many reads).
    fn window(&self, i: usize) -> (f64, usize) {
        self.window_n(i, self.params.lost_window)
    }

    /// The same over the last `n` (≤ the slot's age, ≤ [`MAX_WINDOW`]) reads.
    fn window_n(&self, i: usize, n: usize) -> (f64, usize) {
        let s = &self.slots[i];
        let (mut sum, mut k) = (0.0, 0usize);
        for j in 0..n {
            let idx = (s.age as usize - 1 - j) % MAX_WINDOW;
            sum += s.nis[idx];
            k += s.dims[idx] as usize;
        }
        (sum, k)
    }

    /// The live slot with the largest weight (offline selection after the last read).
    pub fn best_slot(&self) -> usize {
        let mut best = 0;
        let mut bw = f64::NEG_INFINITY;
        for (i, s) in self.slots.iter().enumerate() {
            if s.alive && s.w > bw {
                bw = s.w;
                best = i;
            }
        }
        best
    }

    /// Slot `i`, when live (e.g. to record per-hypothesis trajectories for offline selection:
    /// a slot whose `age` restarted was re-seeded and begins a new trajectory).
    pub fn hypothesis(&self, i: usize) -> Option<HypothesisView> {
        let s = self.slots.get(i)?;
        s.alive.then(|| {
            let [d_m, v_mps] = s.filter.mean();
            HypothesisView {
                d_m,
                v_mps,
                cov: s.filter.cov(),
                log_weight: s.w,
                age: s.age,
            }
        })
    }

    /// Number of slots (n_f).
    pub fn len(&self) -> usize {
        self.slots.len()
    }

    pub fn is_empty(&self) -> bool {
        self.slots.is_empty()
    }

    fn validate_read(read: &Read) -> Result<(), ReadError> {
        if !read.t_s.is_finite() {
            return Err(ReadError::Time(read.t_s));
        }
        if !(read.rssi_dbm.is_finite() && (-150.0..=30.0).contains(&read.rssi_dbm)) {
            return Err(ReadError::Rssi(read.rssi_dbm));
        }
        if !(read.phase_deg.is_finite() && (0.0..=360.0).contains(&read.phase_deg)) {
            return Err(ReadError::Phase(read.phase_deg));
        }
        if !(100_000..=6_000_000).contains(&read.freq_khz) {
            return Err(ReadError::Frequency(read.freq_khz));
        }
        Ok(())
    }

    /// Feed one read. Refused reads are counted and leave the bank unchanged. Δt is the time
    /// since the previous accepted read, clamped at 0 (times never go backwards).
    pub fn step(&mut self, read: &Read) -> Result<Estimate, ReadError> {
        if let Err(e) = Self::validate_read(read) {
            self.counters.rejected += 1;
            return Err(e);
        }
        self.counters.reads += 1;
        if self.phase_undecided {
            if self.first_reads.len() < PHASE_AUTO_READS {
                self.first_reads.push(*read);
            }
            let p0 = self.first_reads[0].phase_deg;
            if self.first_reads.iter().any(|r| r.phase_deg != p0) {
                // The phase varies: it is real.
                self.phase_undecided = false;
                self.first_reads.clear();
            } else if self.first_reads.len() == PHASE_AUTO_READS {
                let r0 = self.first_reads[0];
                let others_vary = self
                    .first_reads
                    .iter()
                    .any(|r| r.rssi_dbm != r0.rssi_dbm || r.freq_khz != r0.freq_khz);
                if !others_vary {
                    // Nothing varied at all (a still target, a quiet reader, one channel): no
                    // evidence against the phase, which is consistent. Keep it.
                    self.phase_undecided = false;
                    self.first_reads.clear();
                    return self.step_inner(read);
                }
                // A constant phase while RSSI or channel change: junk. Restart on RSSI alone
                // and replay what we saw.
                let mut buf = [*read; PHASE_AUTO_READS];
                buf.copy_from_slice(&self.first_reads);
                let counters = self.counters;
                self.reset();
                self.counters = counters;
                self.phase_undecided = false;
                self.phase_on = false;
                let mut est = None;
                for r in &buf {
                    est = Some(self.step_inner(r));
                }
                return est.expect("PHASE_AUTO_READS > 0");
            }
        }
        self.step_inner(read)
    }

    fn step_inner(&mut self, read: &Read) -> Result<Estimate, ReadError> {
        let dt = match self.t_prev {
            Some(t0) => (read.t_s - t0).max(0.0),
            None => 0.0,
        };
        let q_vv = self.params.sigma_dv_mps.powi(2) * dt;
        let obs = Observation {
            rssi_dbm: read.rssi_dbm,
            phase_rad: self
                .phase_on
                .then(|| wrap_mod_pi(read.phase_deg.to_radians())),
        };
        let ch = self.model.channel(read.freq_khz);
        let (floor, ceiling) = (self.params.d_floor_m, self.params.d_ceiling_m);
        let span2 = (ceiling - floor).powi(2);
        let mut any = false;
        let mut wmax = f64::NEG_INFINITY;
        let mut dropped = false;
        for s in self.slots.iter_mut() {
            if !s.alive {
                continue;
            }
            match s.filter.step(dt, q_vv, &obs, &ch, &self.noise) {
                Ok(inn) => {
                    let d = s.filter.mean()[0];
                    // Outside the physical range, or knowing nothing any more.
                    if d < floor || d > ceiling || s.filter.cov().dd > span2 {
                        s.alive = false;
                        self.counters.out_of_range += 1;
                        dropped = true;
                        continue;
                    }
                    // Eqs. 12/20.
                    s.w -= 0.5 * inn.nis;
                    let k = s.age as usize % MAX_WINDOW;
                    s.nis[k] = inn.nis;
                    s.dims[k] = inn.dim;
                    s.last_nis = [inn.nis_rssi, inn.nis_phase];
                    s.age = s.age.saturating_add(1);
                    any = true;
                    wmax = wmax.max(s.w);
                }
                Err(FilterError::NotPositiveDefinite)
                | Err(FilterError::NonFinite)
                | Err(FilterError::SingularInnovation) => {
                    s.alive = false;
                    self.counters.filter_errors += 1;
                    dropped = true;
                }
            }
        }
        self.t_prev = Some(read.t_s);
        self.push_recent(read);
        if !any {
            // Nothing survived: start again from the paper's seeding (this read is lost).
            let counters = self.counters;
            self.reset();
            self.counters = counters;
            self.t_prev = Some(read.t_s);
            return Err(ReadError::NoHypothesis);
        }
        // Bounded log-weights: leader at 0, floor at W_FLOOR; prune the hopeless if asked.
        let prune = self.params.prune.then_some(-self.params.prune_nats);
        for s in self.slots.iter_mut().filter(|s| s.alive) {
            s.w -= wmax;
            if s.w <= W_FLOOR || prune.is_some_and(|p| s.w < p) {
                s.alive = false;
                self.counters.pruned += 1;
            }
        }
        self.selected = self.select();
        self.merge_duplicates();

        // Windowed normalised-innovation test on the selected hypothesis.
        let window_ok = self.window_ok(self.selected);
        let was_lost = self.lost;
        self.lost = match window_ok {
            Some(ok) => !ok,
            None => self.lost,
        };
        if self.lost && !was_lost {
            self.counters.lost += 1;
        }
        self.update_noise_scale();
        // Re-seed when the selection is lost (and again every window while it stays lost), or
        // when most slots have been dropped.
        self.reads_since_reseed = self.reads_since_reseed.saturating_add(1);
        let retry = self.reads_since_reseed as usize >= self.params.lost_window;
        if (self.lost && (!was_lost || retry)) || (dropped && self.live() < self.slots.len() / 4) {
            self.reseed();
        }
        if !self.lost && self.slots[self.selected].age >= PROBATION_READS {
            let due = self.t_spawn.map_or(true, |t| read.t_s - t >= SPAWN_EVERY_S);
            if due {
                self.spawn();
                self.t_spawn = Some(read.t_s);
            }
        }
        Ok(self.estimate(read.t_s))
    }

    fn live(&self) -> usize {
        self.slots.iter().filter(|s| s.alive).count()
    }

    /// `Some(passes)` once the slot has a full window of reads.
    fn window_ok(&self, i: usize) -> Option<bool> {
        if (self.slots[i].age as usize) < self.params.lost_window {
            return None;
        }
        let (sum, k) = self.window(i);
        Some(sum <= self.chi2_bound[k])
    }

    /// Merge live hypotheses that have collapsed onto the selected one into it.
    fn merge_duplicates(&mut self) {
        let sel = self.selected;
        let [d0, v0] = self.slots[sel].filter.mean();
        let p = self.slots[sel].filter.cov();
        let (tol_d, tol_v) = (MERGE_SDS * p.dd.sqrt(), MERGE_SDS * p.vv.sqrt());
        let w_sel = self.slots[sel].w;
        let mut mass = 1.0; // in units of exp(w_sel)
        for (i, s) in self.slots.iter_mut().enumerate() {
            if i == sel || !s.alive {
                continue;
            }
            let [d, v] = s.filter.mean();
            if (d - d0).abs() <= tol_d && (v - v0).abs() <= tol_v {
                mass += (s.w - w_sel).exp();
                s.alive = false;
                self.counters.merged += 1;
            }
        }
        if mass > 1.0 {
            // The selection absorbs the merged weight, then everything is re-referenced to the
            // leader (the selection is not always the leader, see `select`).
            self.slots[sel].w = w_sel + mass.ln();
            let wmax = self
                .slots
                .iter()
                .filter(|s| s.alive)
                .fold(f64::NEG_INFINITY, |m, s| m.max(s.w));
            for s in self.slots.iter_mut().filter(|s| s.alive) {
                s.w = (s.w - wmax).max(W_FLOOR);
            }
        }
    }

    fn push_recent(&mut self, read: &Read) {
        self.recent[self.recent_next] = *read;
        self.recent_next = (self.recent_next + 1) % MAX_WINDOW;
        self.recent_len = (self.recent_len + 1).min(MAX_WINDOW);
    }

    /// Re-seed free slots (and, when there are too few, the weakest ones, never the selected
    /// hypothesis) at the distances that best explain the recent reads.
    fn reseed(&mut self) {
        self.counters.reseeds += 1;
        self.reads_since_reseed = 0;
        let p = &self.params;
        let (lo, hi) = (p.d_floor_m, p.d_ceiling_m);
        let step = (hi - lo) / (GRID as f64 - 1.0);
        // Cost of each grid distance (held still over the recent reads).
        let newest = (self.recent_next + MAX_WINDOW - 1) % MAX_WINDOW;
        let t_new = self.recent[newest].t_s;
        for c in self.grid_cost.iter_mut() {
            *c = 0.0;
        }
        for j in 0..self.recent_len {
            let r = self.recent[(newest + MAX_WINDOW - j) % MAX_WINDOW];
            if t_new - r.t_s > RESEED_SPAN_S && j > 0 {
                break;
            }
            let ch = self.model.channel(r.freq_khz);
            let ph = wrap_mod_pi(r.phase_deg.to_radians());
            for (g, c) in self.grid_cost.iter_mut().enumerate() {
                let d = lo + step * g as f64;
                let (zr, zp) = ch.predict_unwrapped(d);
                let er = r.rssi_dbm - zr;
                *c += er * er / self.noise.var_rssi;
                if self.phase_on {
                    let ep = wrap_phase_residual(ph - zp);
                    *c += ep * ep / self.noise.var_phase;
                }
            }
        }
        // Local minima, best first.
        self.cands.clear();
        // Interior ones only: the far-field model flattens towards a constant as d grows, so
        // the cost usually falls towards d_ceiling without a minimum there; an end of the grid
        // is where the search stops, not a distance the reads point to.
        for _ in 0..RESEED_CANDIDATES {
            let mut best = None;
            let mut bc = f64::INFINITY;
            for g in 1..GRID - 1 {
                let c = self.grid_cost[g];
                let left = self.grid_cost[g - 1];
                let right = self.grid_cost[g + 1];
                let d = lo + step * g as f64;
                if c <= left
                    && c <= right
                    && c < bc
                    && !self.cands.iter().any(|&x| (x - d).abs() < 2.0 * step)
                {
                    bc = c;
                    best = Some(d);
                }
            }
            match best {
                Some(d) => self.cands.push(d),
                None => break,
            }
        }
        // Slots to use: free ones first, then the weakest (never the selected one).
        let sd = step;
        let cov = Cov2::diag(sd * sd, p.sigma_v0_mps * p.sigma_v0_mps);
        let sel = self.selected;
        for ci in 0..self.cands.len() {
            let d = self.cands[ci];
            // Already covered by a live hypothesis?
            if self.slots.iter().any(|s| {
                s.alive
                    && (s.filter.mean()[0] - d).abs() <= 2.0 * s.filter.cov().dd.sqrt().max(step)
            }) {
                continue;
            }
            let slot = match self.slots.iter().position(|s| !s.alive) {
                Some(i) => i,
                None => {
                    let mut wi = None;
                    let mut ww = f64::INFINITY;
                    for (i, s) in self.slots.iter().enumerate() {
                        if i != sel && s.w < ww {
                            ww = s.w;
                            wi = Some(i);
                        }
                    }
                    match wi {
                        Some(i) if ww < -RESEED_PENALTY_NATS => i,
                        _ => break,
                    }
                }
            };
            let s = &mut self.slots[slot];
            s.filter = F::init(d, 0.0, cov);
            s.w = -RESEED_PENALTY_NATS;
            s.alive = true;
            s.age = 0;
            s.fresh = true;
            s.reseeded = true;
            self.counters.reseeded += 1;
        }
    }

    /// Spawn a "the motion changed" hypothesis: the selected one's distance, v = 0, the initial
    /// velocity uncertainty, in a free or hopeless slot. It takes over if the target stops or
    /// turns, instead of the selection overshooting.
    fn spawn(&mut self) {
        let sel = self.selected;
        let slot = match self.slots.iter().position(|s| !s.alive) {
            Some(i) => i,
            None => {
                let mut wi = None;
                let mut ww = -SPAWN_RECYCLE_NATS;
                for (i, s) in self.slots.iter().enumerate() {
                    if i != sel && s.w < ww {
                        ww = s.w;
                        wi = Some(i);
                    }
                }
                match wi {
                    Some(i) => i,
                    None => return,
                }
            }
        };
        let [d, _] = self.slots[sel].filter.mean();
        let p = self.slots[sel].filter.cov();
        let sv0 = self.params.sigma_v0_mps;
        let s = &mut self.slots[slot];
        s.filter = F::init(d, 0.0, Cov2::diag(p.dd, sv0 * sv0));
        s.w = -SPAWN_PENALTY_NATS;
        s.alive = true;
        s.age = 0;
        s.fresh = true;
        s.reseeded = false;
        self.counters.spawned += 1;
    }

    fn estimate(&mut self, t_s: f64) -> Estimate {
        let sel = self.selected;
        let s = &self.slots[sel];
        let [d, v] = s.filter.mean();
        let p = s.filter.cov();
        let mut total = 0.0;
        let mut hyps = 0u32;
        for s in self.slots.iter().filter(|s| s.alive) {
            total += s.w.exp();
            hyps += 1;
        }
        let conf = (s.w.exp() / total).clamp(0.0, 1.0);
        let state = if self.lost {
            BankState::Lost
        } else if conf >= CONF_TRACKING && self.window_ok(sel) == Some(true) {
            BankState::Tracking
        } else {
            BankState::Converging
        };
        let e = Estimate {
            t_s,
            d_m: d,
            d_sd_m: p.dd.max(0.0).sqrt(),
            v_mps: v,
            v_sd_mps: p.vv.max(0.0).sqrt(),
            state,
            hyp: sel as u32,
            hyps,
            conf,
            phase_used: self.phase_on,
        };
        self.last = Some(e);
        e
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::ModelParams;
    use rand_chacha::rand_core::{RngCore, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    /// Reads of a target at `d(t)`, 10 per second over four channels, RSSI noise 0.5 dB and
    /// phase noise 2° before quantization (the accuracy tests' generator, in small).
    fn reads(model: &Model, seconds: f64, seed: u64, d: impl Fn(f64) -> f64) -> Vec<Read> {
        reads_sigma(model, seconds, seed, 2.0, d)
    }

    /// [`reads`] with phase noise `sigma_phase_deg` before quantization.
    fn reads_sigma(
        model: &Model,
        seconds: f64,
        seed: u64,
        sigma_phase_deg: f64,
        d: impl Fn(f64) -> f64,
    ) -> Vec<Read> {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let mut normal = move || {
            let u = |r: &mut ChaCha8Rng| (r.next_u64() >> 11) as f64 / (1u64 << 53) as f64;
            let (u1, u2) = (1.0 - u(&mut rng), u(&mut rng));
            (-2.0 * u1.ln()).sqrt() * (2.0 * PI_F * u2).cos()
        };
        let chans = [865_700, 866_300, 866_900, 867_500];
        let n = (seconds * 10.0) as usize;
        (0..n)
            .map(|i| {
                let t = i as f64 * 0.1;
                let f = chans[i % 4];
                let p = model.predict(d(t), f);
                Read {
                    t_s: t,
                    rssi_dbm: (p.rssi_dbm + 0.5 * normal()).round(),
                    phase_deg: (p.phase_rad.to_degrees() + sigma_phase_deg * normal())
                        .round()
                        .rem_euclid(180.0),
                    freq_khz: f,
                }
            })
            .collect()
    }

    const PI_F: f64 = std::f64::consts::PI;

    fn model() -> Model {
        Model::new(ModelParams::default()).unwrap()
    }

    #[test]
    fn bad_params_name_their_key() {
        let bad = |p: BankParams| p.validate().unwrap_err();
        let d = BankParams::default();
        assert!(d.validate().is_ok());
        assert_eq!(
            bad(BankParams {
                hypotheses: 0,
                ..d.clone()
            }),
            BankError::Hypotheses(0)
        );
        assert!(matches!(
            bad(BankParams {
                sigma_phase_deg: -1.0,
                ..d.clone()
            }),
            BankError::NotPositive {
                name: "sigma_phase_deg",
                ..
            }
        ));
        assert!(matches!(
            bad(BankParams {
                d_min_m: 0.3,
                ..d.clone()
            }),
            BankError::Range { .. }
        ));
        assert!(matches!(
            bad(BankParams {
                d_floor_m: 0.02,
                ..d.clone()
            }),
            BankError::Range { .. }
        ));
        assert_eq!(
            bad(BankParams {
                lost_window: 1,
                ..d.clone()
            }),
            BankError::LostWindow(1)
        );
        assert!(Bank::new(
            model(),
            BankParams {
                sigma_dv_mps: f64::NAN,
                ..d
            }
        )
        .is_err());
        assert_eq!(FilterKind::parse("mhekf"), Some(FilterKind::Mhekf));
        assert_eq!(PhaseMode::parse("off"), Some(PhaseMode::Off));
        assert_eq!(FilterKind::parse("kalman"), None);
    }

    #[test]
    fn initial_seeding_is_the_papers() {
        let b = HypothesisBank::<Ukf>::new(model(), BankParams::default()).unwrap();
        let n = b.len();
        assert_eq!(n, 50);
        let sd0 = (0.2 - 0.01) / 50.0 / 6.0;
        for i in 0..n {
            let h = b.hypothesis(i).unwrap();
            let want = 0.01 + 0.19 * (i as f64 + 0.5) / 50.0;
            assert!((h.d_m - want).abs() < 1e-15);
            assert_eq!(h.v_mps, 0.0);
            assert!((h.cov.dd.sqrt() - sd0).abs() < 1e-15);
            assert!((h.cov.vv.sqrt() - 0.01).abs() < 1e-15);
            assert_eq!(h.log_weight, 0.0);
        }
    }

    /// The bank is a loop over reference instances: every slot never merged, spawned into or
    /// re-seeded holds exactly what an independent instance fed the same reads, with the R the
    /// bank uses for each read, holds. With phase noise 2° (as assumed or less) that R is the
    /// configured one throughout; with 5° the bank inflates it.
    fn bank_equals_reference_loop<F: Filter + std::fmt::Debug>(sigma_phase_deg: f64) {
        let m = model();
        let p = BankParams::default();
        let rs = reads_sigma(&m, 20.0, 3, sigma_phase_deg, |t| 0.05 + 0.005 * t);
        let mut bank = HypothesisBank::<F>::new(m.clone(), p.clone()).unwrap();
        let mut refs: Vec<F> = (0..bank.len())
            .map(|i| {
                let h = bank.hypothesis(i).unwrap();
                F::init(h.d_m, h.v_mps, h.cov)
            })
            .collect();
        let mut ok = vec![true; refs.len()];
        let configured = MeasNoise {
            var_rssi: p.sigma_rssi_db.powi(2),
            var_phase: p.sigma_phase_deg.to_radians().powi(2),
        };
        let mut t_prev = None;
        let mut compared = 0;
        let mut inflated = 0;
        let mut max_phase_scale: f64 = 1.0;
        for (k, r) in rs.iter().enumerate() {
            let noise = bank.meas_noise();
            assert!(noise.var_rssi >= configured.var_rssi);
            assert!(noise.var_phase >= configured.var_phase);
            if noise != configured {
                inflated += 1;
            }
            max_phase_scale = max_phase_scale.max(noise.var_phase / configured.var_phase);
            bank.step(r).unwrap();
            let dt = t_prev.map_or(0.0, |t0| r.t_s - t0);
            t_prev = Some(r.t_s);
            let obs = Observation {
                rssi_dbm: r.rssi_dbm,
                phase_rad: Some(wrap_mod_pi(r.phase_deg.to_radians())),
            };
            let ch = m.channel(r.freq_khz);
            for (f, ok) in refs.iter_mut().zip(ok.iter_mut()) {
                if *ok
                    && f.step(dt, p.sigma_dv_mps.powi(2) * dt, &obs, &ch, &noise)
                        .is_err()
                {
                    *ok = false;
                }
            }
            // Every slot still holding its original hypothesis matches its reference exactly.
            for (i, f) in refs.iter().enumerate() {
                if let Some(h) = bank.hypothesis(i) {
                    if h.age as usize == k + 1 && ok[i] {
                        assert_eq!([h.d_m, h.v_mps], f.mean(), "slot {i} read {k}");
                        assert_eq!(h.cov, f.cov(), "slot {i} read {k}");
                        compared += 1;
                    }
                }
            }
        }
        assert!(compared >= 500, "only {compared} comparisons");
        if sigma_phase_deg <= p.sigma_phase_deg {
            assert!(max_phase_scale < 1.1, "phase R inflated ×{max_phase_scale}");
        } else {
            assert!(inflated > 100, "R inflated on only {inflated} reads");
        }
    }

    #[test]
    fn ukf_bank_equals_a_loop_over_reference_ukfs() {
        bank_equals_reference_loop::<Ukf>(2.0);
        bank_equals_reference_loop::<Ukf>(5.0);
    }

    #[test]
    fn ekf_bank_equals_a_loop_over_reference_ekfs() {
        bank_equals_reference_loop::<Ekf>(2.0);
        bank_equals_reference_loop::<Ekf>(5.0);
    }

    /// The phase noise scale is inferred (σ_φ 3° assumed, 5° + integer rounding real: variance
    /// ×2.8), the RSSI's stays ~1 (0.5 dB + rounding vs 0.6 dB assumed), and reads as noisy as
    /// assumed leave R alone.
    #[test]
    fn the_noise_scale_follows_the_reads() {
        let m = model();
        for kind in [FilterKind::Mhukf, FilterKind::Mhekf] {
            let p = BankParams {
                kind,
                ..BankParams::default()
            };
            let mut bank = Bank::new(m.clone(), p.clone()).unwrap();
            for r in reads_sigma(&m, 60.0, 11, 5.0, |t| 0.08 + 0.04 * (t / 10.0).sin()) {
                bank.step(&r).unwrap();
            }
            let [sr, sp] = bank.noise_scale();
            let want = (25.0 + 1.0 / 12.0) / 9.0;
            assert!((sp / want - 1.0).abs() < 0.3, "{kind:?}: phase scale {sp}");
            assert!(sr < 1.3, "{kind:?}: RSSI scale {sr}");
            // Back to the configured R on reset.
            bank.reset();
            assert_eq!(bank.noise_scale(), [1.0, 1.0]);
            let mut quiet = Bank::new(m.clone(), p).unwrap();
            for r in reads_sigma(&m, 60.0, 12, 1.0, |t| 0.08 + 0.04 * (t / 10.0).sin()) {
                quiet.step(&r).unwrap();
            }
            let [sr, sp] = quiet.noise_scale();
            assert!(sp < 1.05 && sr < 1.3, "{kind:?}: {sr} {sp}");
        }
    }

    #[test]
    fn bad_reads_are_refused_counted_and_change_nothing() {
        let m = model();
        let rs = reads(&m, 10.0, 4, |_| 0.1);
        let mut a = Bank::new(m.clone(), BankParams::default()).unwrap();
        let mut b = Bank::new(m, BankParams::default()).unwrap();
        let bads = [
            Read {
                rssi_dbm: f64::NAN,
                ..rs[0]
            },
            Read {
                rssi_dbm: 200.0,
                ..rs[0]
            },
            Read {
                phase_deg: 400.0,
                ..rs[0]
            },
            Read {
                t_s: f64::INFINITY,
                ..rs[0]
            },
            Read {
                freq_khz: 0,
                ..rs[0]
            },
        ];
        for (k, r) in rs.iter().enumerate() {
            let ea = a.step(r).unwrap();
            if k % 10 == 5 {
                for bad in &bads {
                    assert!(b.step(bad).is_err());
                }
            }
            let eb = b.step(r).unwrap();
            assert_eq!(ea, eb);
        }
        assert_eq!(b.counters().rejected, 5 * 10);
        assert_eq!(b.counters().reads, rs.len() as u64);
        assert!(matches!(b.step(&bads[2]), Err(ReadError::Phase(_))));
    }

    #[test]
    fn estimates_are_physical_and_bounded() {
        let m = model();
        for kind in [FilterKind::Mhukf, FilterKind::Mhekf] {
            let p = BankParams {
                kind,
                ..BankParams::default()
            };
            let mut bank = Bank::new(m.clone(), p.clone()).unwrap();
            // Out to 0.6 m: beyond d_max, and back.
            let rs = reads(&m, 60.0, 5, |t| {
                0.05 + 0.55 * (1.0 - (t / 30.0 - 1.0).abs())
            });
            for r in &rs {
                let e = bank.step(r).unwrap();
                assert!(e.d_m >= p.d_floor_m && e.d_m <= p.d_ceiling_m, "{e:?}");
                assert!(e.d_sd_m.is_finite() && e.d_sd_m > 0.0);
                assert!(e.v_sd_mps.is_finite() && e.v_sd_mps > 0.0);
                assert!((0.0..=1.0).contains(&e.conf));
                assert!(e.hyps >= 1 && e.hyps as usize <= p.hypotheses);
                assert!((e.hyp as usize) < p.hypotheses);
                assert!(e.phase_used);
                for i in 0..p.hypotheses {
                    if let Some(h) = bank.hypothesis(i) {
                        assert!(h.log_weight <= 0.0 && h.log_weight >= W_FLOOR);
                        assert!(h.cov.is_positive_definite());
                    }
                }
            }
            // The target went beyond d_max (0.2 m) and was followed there.
            let peak = rs
                .iter()
                .map(|r| (r.t_s - 30.0).abs())
                .enumerate()
                .min_by(|a, b| a.1.partial_cmp(&b.1).unwrap())
                .unwrap()
                .0;
            let mut bank2 = Bank::new(m.clone(), p).unwrap();
            let mut at_peak = None;
            for (k, r) in rs.iter().enumerate() {
                let e = bank2.step(r).unwrap();
                if k == peak {
                    at_peak = Some(e);
                }
            }
            let e = at_peak.unwrap();
            assert!((e.d_m - 0.6).abs() < 0.1, "{e:?}");
            assert!(e.d_m > 0.2);
        }
    }

    #[test]
    fn a_jump_is_detected_as_lost_and_recovered() {
        jump_detected_and_recovered(2.0);
    }

    /// The inferred noise scale does not hide a real jump: with reads noisier than assumed
    /// (5° phase noise, R inflated ×2.8 before the jump) it is still noticed and recovered.
    #[test]
    fn a_jump_is_detected_with_noisier_reads_than_assumed() {
        jump_detected_and_recovered(5.0);
    }

    fn jump_detected_and_recovered(sigma_phase_deg: f64) {
        let m = model();
        // Still at 6 cm for 20 s, then (a swap of tags, a knock) at 17 cm.
        let rs = reads_sigma(&m, 60.0, 6, sigma_phase_deg, |t| {
            if t < 20.0 {
                0.06
            } else {
                0.17
            }
        });
        let mut bank = Bank::new(m, BankParams::default()).unwrap();
        let mut states = Vec::new();
        let mut last = None;
        for r in &rs {
            let e = bank.step(r).unwrap();
            states.push((r.t_s, e.state));
            last = Some(e);
        }
        let tracking_before = states
            .iter()
            .filter(|(t, _)| (10.0..20.0).contains(t))
            .all(|(_, s)| *s == BankState::Tracking);
        assert!(tracking_before, "not tracking before the jump");
        let lost_after = states
            .iter()
            .any(|(t, s)| (20.0..25.0).contains(t) && *s == BankState::Lost);
        assert!(lost_after, "the jump was not noticed");
        let e = last.unwrap();
        assert!((e.d_m - 0.17).abs() < 0.01, "not recovered: {e:?}");
        assert_eq!(e.state, BankState::Tracking);
        let c = bank.counters();
        assert!(c.lost >= 1 && c.reseeds >= 1, "{c:?}");
    }

    #[test]
    fn constant_phase_switches_to_rssi_only_and_says_so() {
        let m = model();
        let rs: Vec<Read> = reads(&m, 30.0, 7, |t| 0.05 + 0.004 * t)
            .into_iter()
            .map(|r| Read {
                phase_deg: 0.0,
                ..r
            })
            .collect();
        let mut auto = Bank::new(m.clone(), BankParams::default()).unwrap();
        let mut off = Bank::new(
            m.clone(),
            BankParams {
                phase: PhaseMode::Off,
                ..BankParams::default()
            },
        )
        .unwrap();
        for (k, r) in rs.iter().enumerate() {
            let ea = auto.step(r).unwrap();
            let eo = off.step(r).unwrap();
            assert!(!eo.phase_used);
            if k + 1 < PHASE_AUTO_READS {
                assert!(ea.phase_used);
            } else {
                // Switched, replayed: from here on exactly the phase-less bank.
                assert!(!ea.phase_used);
                assert_eq!(ea, eo, "read {k}");
            }
        }
        // Phase "off" ignores whatever phase is reported.
        let mut off2 = Bank::new(
            m.clone(),
            BankParams {
                phase: PhaseMode::Off,
                ..BankParams::default()
            },
        )
        .unwrap();
        let mut off3 = off2.clone();
        for r in &rs {
            let a = off2.step(r).unwrap();
            let b = off3
                .step(&Read {
                    phase_deg: 123.0,
                    ..*r
                })
                .unwrap();
            assert_eq!(a, b);
        }
        // A varying phase keeps it on.
        let mut auto2 = Bank::new(m.clone(), BankParams::default()).unwrap();
        for r in reads(&m, 5.0, 8, |_| 0.1) {
            assert!(auto2.step(&r).unwrap().phase_used);
        }
    }

    #[test]
    fn a_perfectly_still_single_channel_reader_keeps_its_phase() {
        let m = model();
        let z = m.predict(0.1, 866_500);
        let r = Read {
            t_s: 0.0,
            rssi_dbm: z.rssi_dbm.round(),
            phase_deg: z.phase_rad.to_degrees().round(),
            freq_khz: 866_500,
        };
        let mut bank = Bank::new(m, BankParams::default()).unwrap();
        for k in 0..40 {
            let e = bank
                .step(&Read {
                    t_s: 0.1 * k as f64,
                    ..r
                })
                .unwrap();
            assert!(e.phase_used, "read {k}");
        }
    }

    #[test]
    fn offline_selection_is_the_largest_final_weight() {
        let m = model();
        let mut bank = Bank::new(m.clone(), BankParams::default()).unwrap();
        for r in reads(&m, 10.0, 9, |t| 0.08 + 0.002 * t) {
            bank.step(&r).unwrap();
        }
        let best = bank.best_slot();
        let bw = bank.hypothesis(best).unwrap().log_weight;
        assert_eq!(bw, 0.0);
        for i in 0..bank.params().hypotheses {
            if let Some(h) = bank.hypothesis(i) {
                assert!(h.log_weight <= bw);
            }
        }
        assert!((bank.hypothesis(best).unwrap().d_m - 0.1).abs() < 0.01);
    }

    #[test]
    fn chi2_quantiles_are_close() {
        // χ²(16) at p = 1e-3: 39.25; χ²(2) at p = 0.05: 5.99.
        assert!((chi2_quantile(16.0, 1e-3) - 39.25).abs() < 0.5);
        assert!((chi2_quantile(2.0, 0.05) - 5.99).abs() < 0.2);
    }
}

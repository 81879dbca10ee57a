//! The multi-hypothesis bank (paper Sec. III-A/B "MHEKF"/"MHUKF"): the paper's own
//! (`bank = "paper"`) and the robust one (`bank = "robust"`, default), options of one
//! implementation (docs/estimator.md).
//!
//! n_f filter instances start evenly over [d_min, d_max] with σ_d0 = (d_max − d_min)/n_f/6 and
//! v = 0 (paper Sec. III-A). Each read steps every live instance and updates its log-space
//! weight, kept bounded by subtracting the maximum. The online estimate is the selected
//! instance (the robust bank: with its branch, `HypothesisBank::branch`); the offline one is
//! the instance with the largest final weight ([`Bank::best_slot`]).
//!
//! **Paper** ([`BankMode::Paper`]): a predict before every update (the first over
//! [`PAPER_DT_S`]), the model clamped at [`PAPER_D_FLOOR_M`], the weight update −½·NIS of eqs.
//! 12/20, the largest weight selected; nothing else.
//!
//! **Robust** ([`BankMode::Robust`]), beyond the paper:
//! - **The whole Gaussian likelihood** −½(NIS + ln det S) in the weights: a spread-out
//!   hypothesis cannot overtake a tight one by having a small normalised innovation.
//! - **Noise inferred** (`noise.rs`): the configured σ_RSSI and σ_φ are where a Fisher scoring of
//!   the real noise factors over the posterior mixture starts (a third to five times σ).
//! - **Physical hypotheses**: an instance whose d leaves [d_floor, d_ceiling] (or whose filter
//!   fails) is dropped; [d_min, d_max] is only where instances start.
//! - **Lost detection** (`lost.rs`): the selected instance's normalised innovations over a
//!   window of `lost_window_s` and at least `lost_window` reads, against the χ² bound they would
//!   meet if it explained the reads.
//! - **Recovery** (`reseed.rs`): losing (or losing most slots) re-seeds free or hopeless slots
//!   where the recent reads point, some nats behind the leader and on probation.
//! - **Motion changes**: once a second "the motion changed" hypotheses are spawned at the
//!   selected one's distance, held, restarted (fast and slow), agile and turned, and a steady
//!   one, the same track with a smaller σ_dv (`hypothesis.rs`, `reseed.rs`); the one that
//!   explains the next reads best takes over.
//! - **Selection with hysteresis** (`select.rs`): a far leader (another phase branch) must lead
//!   by more than a near one before the estimate jumps to it; a hypothesis too vague to pick a
//!   branch (`VAGUE_BRANCH_FRACTION`) is not selected.
//! - **Duplicates merged** into the selected one (weights added), so `conf` means "how much of
//!   the belief is on this track"; **optional pruning**.
//! - **Phase-less mode**: with a reader that reports no phase, the bank runs on RSSI alone
//!   ([`PhaseMode`]); `auto` detects a constant phase over the first reads and says so in
//!   [`Estimate::phase_used`].
//!
//! Every window and period is a span of read time with a minimum number of reads, so the bank
//! behaves alike at 1 and at 100 reads/s. The slots are a plain vector, one `Hypothesis` or
//! none per slot; a slot's index is the `hyp` of the output. Every buffer is sized in
//! [`HypothesisBank::new`].

mod hypothesis;
mod io;
mod lost;
mod noise;
mod params;
mod reseed;
mod select;
#[cfg(test)]
mod tests;

pub use io::{
    BankCounters, BankState, Estimate, HypothesisView, ProbeRead, ReadError, FREQ_MAX_KHZ,
    FREQ_MIN_KHZ,
};
pub use noise::{NOISE_SCALE_MAX, NOISE_SCALE_MIN};
pub use params::{
    BankError, BankMode, BankParams, FilterKind, PhaseMode, MAX_WINDOW, PAPER_DT_S,
    PAPER_D_FLOOR_M, PHASE_AUTO_READS,
};

use super::linalg::Cov2;
use super::{Ekf, Filter, FilterError, MeasNoise, Observation, Ukf};
use crate::model::{wrap_mod_pi, Model, ModelParams};
use hypothesis::{Hypothesis, Motion, Origin};
use noise::NoiseScale;
use reseed::{GRID, MAX_RECENT, RESEED_CANDIDATES, SPAWN_EVERY_S, SPAWN_MIN_READS};
use std::f64::consts::PI;

/// Weight needed on hypotheses agreeing with the selected one's distance (with a passing
/// innovation test) for `tracking`.
const CONF_TRACKING: f64 = 0.5;
/// A re-seeded hypothesis is not selected before it has seen this many reads over at least
/// [`PROBATION_S`] (one lucky read must not make the estimate jump to another distance).
/// Spawned ones start at the selection's distance and need none.
const PROBATION_READS: u32 = 3;
const PROBATION_S: f64 = 0.25;
/// A hypothesis whose distance sd exceeds this fraction of a phase branch (λ/4, where the
/// phase repeats) is not selected while the phase is used: its Gaussian spans the branches
/// instead of picking one, its predicted phase is a blur that absorbs any stray read, and as
/// an estimate it would say nothing. It keeps its weight and can be selected once reads
/// narrow it.
const VAGUE_BRANCH_FRACTION: f64 = 0.5;

/// The multi-hypothesis bank over filter type `F` (use [`Bank`] to pick at run time).
#[derive(Debug, Clone)]
pub struct HypothesisBank<F: Filter> {
    model: Model,
    params: BankParams,
    /// Slot i: its hypothesis, or `None` when free.
    slots: Vec<Option<Hypothesis<F>>>,
    /// The R the filters use now: `noise_base` times the inferred `noise_scale`.
    noise: MeasNoise,
    /// The R of the parameters (`sigma_rssi_db`, `sigma_phase_deg`).
    noise_base: MeasNoise,
    /// The inferred factors on `noise_base`.
    noise_scale: NoiseScale,
    t_prev: Option<f64>,
    phase_on: bool,
    /// Auto phase detection: still undecided, and the reads seen so far.
    phase_undecided: bool,
    first_reads: Vec<ProbeRead>,
    /// The last [`MAX_RECENT`] reads (for re-seeding), oldest first.
    recent: std::collections::VecDeque<ProbeRead>,
    /// Grid costs for re-seeding.
    grid_cost: Vec<f64>,
    cands: Vec<f64>,
    selected: usize,
    lost: bool,
    /// Read time of the last spawn, and reads since.
    t_spawn: Option<f64>,
    reads_since_spawn: u32,
    /// Read time of the last re-seeding, and reads since.
    t_reseed: Option<f64>,
    reads_since_reseed: u32,
    counters: BankCounters,
    last: Option<Estimate>,
}

/// The bank the daemon holds: MHUKF or MHEKF chosen by [`BankParams::kind`].
#[derive(Debug, Clone)]
pub enum Bank {
    Ukf(HypothesisBank<Ukf>),
    Ekf(HypothesisBank<Ekf>),
}

/// `$bank.$method(..)` on whichever filter the bank runs.
macro_rules! each_kind {
    ($bank:expr, $b:ident => $e:expr) => {
        match $bank {
            Bank::Ukf($b) => $e,
            Bank::Ekf($b) => $e,
        }
    };
}

impl Bank {
    pub fn new(model: Model, params: BankParams) -> Result<Bank, BankError> {
        Ok(match params.kind {
            FilterKind::Mhukf => Bank::Ukf(HypothesisBank::new(model, params)?),
            FilterKind::Mhekf => Bank::Ekf(HypothesisBank::new(model, params)?),
        })
    }

    /// Feed one read; the estimate after it, or why it was refused (counted, bank unchanged).
    pub fn step(&mut self, read: &ProbeRead) -> Result<Estimate, ReadError> {
        each_kind!(self, b => b.step(read))
    }

    /// Back to the initial hypotheses (e.g. after the pair went stale).
    pub fn reset(&mut self) {
        each_kind!(self, b => b.reset())
    }

    /// The slot with the largest weight now (offline selection: call after the last read).
    pub fn best_slot(&self) -> usize {
        each_kind!(self, b => b.best_slot())
    }

    pub fn counters(&self) -> BankCounters {
        each_kind!(self, b => b.counters())
    }

    pub fn last_estimate(&self) -> Option<Estimate> {
        each_kind!(self, b => b.last)
    }

    /// Slot `i`, when live (see [`HypothesisBank::hypothesis`]).
    pub fn hypothesis(&self, i: usize) -> Option<HypothesisView> {
        each_kind!(self, b => b.hypothesis(i))
    }

    pub fn params(&self) -> &BankParams {
        each_kind!(self, b => b.params())
    }

    /// The inferred noise scale (RSSI, phase), see [`HypothesisBank::noise_scale`].
    pub fn noise_scale(&self) -> [f64; 2] {
        each_kind!(self, b => b.noise_scale())
    }

    /// Whether the phase is being used (false once running phase-less).
    pub fn phase_used(&self) -> bool {
        each_kind!(self, b => b.phase_on)
    }
}

impl<F: Filter> HypothesisBank<F> {
    /// A bank of `params.hypotheses` instances of `F` over `model`. The robust bank raises the
    /// model's floor to `d_floor_m` if lower, so no hypothesis is ever evaluated nearer the
    /// pole; the paper's sets it to [`PAPER_D_FLOOR_M`].
    pub fn new(model: Model, params: BankParams) -> Result<HypothesisBank<F>, BankError> {
        params.validate()?;
        let floor = match params.bank {
            BankMode::Robust => model.d_floor_m().max(params.d_floor_m),
            BankMode::Paper => PAPER_D_FLOOR_M,
        };
        let model = if model.d_floor_m() != floor {
            Model::new(ModelParams {
                d_floor_m: floor,
                ..model.params().clone()
            })
            .expect("a valid model with a positive floor is valid")
        } else {
            model
        };
        let noise = MeasNoise {
            var_rssi: params.sigma_rssi_db.powi(2),
            var_phase: params.sigma_phase_deg.to_radians().powi(2),
        };
        let mut bank = HypothesisBank {
            model,
            slots: vec![None; params.hypotheses],
            phase_on: true,
            phase_undecided: false,
            first_reads: Vec::with_capacity(PHASE_AUTO_READS),
            noise,
            noise_base: noise,
            noise_scale: NoiseScale::default(),
            t_prev: None,
            recent: std::collections::VecDeque::with_capacity(MAX_RECENT),
            grid_cost: vec![0.0; GRID],
            cands: Vec::with_capacity(RESEED_CANDIDATES),
            selected: 0,
            lost: false,
            t_spawn: None,
            reads_since_spawn: 0,
            t_reseed: None,
            reads_since_reseed: 0,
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
        for (i, slot) in self.slots.iter_mut().enumerate() {
            // Centres of n equal segments of [d_min, d_max].
            let d = p.d_min_m + span * (i as f64 + 0.5) / n as f64;
            *slot = Some(Hypothesis::new(
                F::init(d, 0.0, cov),
                Motion::Moving,
                0.0,
                Origin::Initial,
                f64::NEG_INFINITY,
            ));
        }
        self.t_prev = None;
        self.t_spawn = None;
        self.reads_since_spawn = 0;
        self.t_reseed = None;
        self.reads_since_reseed = 0;
        // The paper's bank always uses the phase.
        let paper = p.bank == BankMode::Paper;
        self.phase_on = paper || p.phase != PhaseMode::Off;
        self.phase_undecided = !paper && p.phase == PhaseMode::Auto;
        self.first_reads.clear();
        self.recent.clear();
        self.selected = 0;
        self.lost = false;
        self.last = None;
        self.noise = self.noise_base;
        self.noise_scale = NoiseScale::default();
    }

    /// Slot `i`, when live (e.g. to record per-hypothesis trajectories for offline selection:
    /// a slot whose `age` restarted was re-seeded and begins a new trajectory).
    pub fn hypothesis(&self, i: usize) -> Option<HypothesisView> {
        let h = self.slots.get(i)?.as_ref()?;
        let [d_m, v_mps] = h.filter.mean();
        Some(HypothesisView {
            d_m,
            v_mps,
            cov: h.filter.cov(),
            log_weight: h.log_w,
            age: h.age,
        })
    }

    /// Number of slots (n_f).
    pub fn len(&self) -> usize {
        self.slots.len()
    }

    pub fn is_empty(&self) -> bool {
        self.slots.is_empty()
    }

    /// The live hypotheses with their slots, in slot order.
    fn live(&self) -> impl Iterator<Item = (usize, &Hypothesis<F>)> {
        self.slots
            .iter()
            .enumerate()
            .filter_map(|(i, s)| s.as_ref().map(|h| (i, h)))
    }

    fn live_count(&self) -> usize {
        self.slots.iter().filter(|s| s.is_some()).count()
    }

    /// The selected hypothesis (always live between steps).
    fn sel(&self) -> &Hypothesis<F> {
        self.slots[self.selected]
            .as_ref()
            .expect("the selected slot is live")
    }

    fn validate_read(read: &ProbeRead) -> Result<(), ReadError> {
        if !read.t_s.is_finite() {
            return Err(ReadError::Time(read.t_s));
        }
        if !(read.rssi_dbm.is_finite() && (-150.0..=30.0).contains(&read.rssi_dbm)) {
            return Err(ReadError::Rssi(read.rssi_dbm));
        }
        if !(read.phase_deg.is_finite() && (0.0..=360.0).contains(&read.phase_deg)) {
            return Err(ReadError::Phase(read.phase_deg));
        }
        if !(io::FREQ_MIN_KHZ..=io::FREQ_MAX_KHZ).contains(&read.freq_khz) {
            return Err(ReadError::Frequency(read.freq_khz));
        }
        Ok(())
    }

    /// Feed one read. Refused reads are counted and leave the bank unchanged. Δt is the time
    /// since the previous accepted read, clamped at 0 (times never go backwards).
    pub fn step(&mut self, read: &ProbeRead) -> Result<Estimate, ReadError> {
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
                self.phase_undecided = false;
                if !others_vary {
                    // Nothing varied at all (a still target, a quiet reader, one channel): no
                    // evidence against the phase, which is consistent. Keep it.
                    self.first_reads.clear();
                    return self.step_inner(read);
                }
                // A constant phase while RSSI or channel change: junk. Restart on RSSI alone
                // and replay what we saw.
                let seen = std::mem::take(&mut self.first_reads);
                let counters = self.counters;
                self.reset();
                self.counters = counters;
                self.phase_undecided = false;
                self.phase_on = false;
                let mut est = Err(ReadError::NoHypothesis);
                for r in &seen {
                    est = self.step_inner(r);
                }
                return est;
            }
        }
        self.step_inner(read)
    }

    fn step_inner(&mut self, read: &ProbeRead) -> Result<Estimate, ReadError> {
        let paper = self.params.bank == BankMode::Paper;
        let dt = match self.t_prev {
            Some(t0) => (read.t_s - t0).max(0.0),
            // The paper predicts before every update, the first one included.
            None if paper => PAPER_DT_S,
            None => 0.0,
        };
        let q_vv = self.params.sigma_dv_mps.powi(2) * dt;
        let obs = Observation {
            rssi_dbm: read.rssi_dbm,
            phase_rad: self
                .phase_on
                .then(|| wrap_mod_pi(read.phase_deg.to_radians())),
        };
        let lambda = self.lost_lambda(dt);
        let (wmax, dropped) = self.step_hypotheses(dt, q_vv, &obs, read.freq_khz, lambda);
        self.t_prev = Some(read.t_s);
        self.push_recent(read);
        if wmax == f64::NEG_INFINITY {
            // Nothing survived: start again from the paper's seeding (this read is lost).
            let counters = self.counters;
            self.reset();
            self.counters = counters;
            self.t_prev = Some(read.t_s);
            return Err(ReadError::NoHypothesis);
        }
        if paper {
            // Weights relative to the leader (bounded), the largest selected: nothing else.
            for h in self.slots.iter_mut().flatten() {
                h.log_w -= wmax;
            }
            self.selected = self.best_slot();
            return Ok(self.estimate(read.t_s));
        }
        self.update_noise_scale(dt, wmax);
        let vague_sd_m = match self.phase_on {
            // λ/4 = π/(2β).
            true => VAGUE_BRANCH_FRACTION * PI / (2.0 * self.model.channel(read.freq_khz).beta()),
            false => f64::INFINITY,
        };
        let leader = self.rebase_and_prune(wmax, read.t_s, vague_sd_m);
        self.selected = self.select(leader.unwrap_or_else(|| self.best_slot()), vague_sd_m);
        self.merge_duplicates();

        // The innovation-window test on the selected hypothesis.
        let was_lost = self.lost;
        if let Some(ok) = self.window_ok(self.selected) {
            self.lost = !ok;
        }
        if self.lost && !was_lost {
            self.counters.lost += 1;
        }
        // Re-seed when the selection is lost (and again every window while it stays lost), or
        // when most slots have been dropped.
        self.reads_since_reseed = self.reads_since_reseed.saturating_add(1);
        let retry = self.reads_since_reseed as usize >= self.params.lost_window
            && self
                .t_reseed
                .is_none_or(|t| read.t_s - t >= self.params.lost_window_s);
        if (self.lost && (!was_lost || retry))
            || (dropped && self.live_count() < self.slots.len() / 4)
        {
            self.reseed(read.t_s);
        }
        self.reads_since_spawn = self.reads_since_spawn.saturating_add(1);
        if !self.lost && self.sel().age >= PROBATION_READS {
            let due = self.reads_since_spawn >= SPAWN_MIN_READS
                && self.t_spawn.is_none_or(|t| read.t_s - t >= SPAWN_EVERY_S);
            if due {
                self.spawn(read.t_s);
            }
        }
        Ok(self.estimate(read.t_s))
    }

    /// Steps every live hypothesis and credits its innovation to its weight (eqs. 12/20); drops
    /// those whose filter failed or that left the physical range. The largest weight left (−∞
    /// if none) and whether any was dropped.
    fn step_hypotheses(
        &mut self,
        dt: f64,
        q_vv: f64,
        obs: &Observation,
        freq_khz: u32,
        lambda: f64,
    ) -> (f64, bool) {
        let ch = self.model.channel(freq_khz);
        let paper = self.params.bank == BankMode::Paper;
        let (floor, ceiling) = match self.params.bank {
            BankMode::Robust => (self.params.d_floor_m, self.params.d_ceiling_m),
            BankMode::Paper => (f64::NEG_INFINITY, f64::INFINITY),
        };
        // A P_dd beyond the physical range squared knows nothing any more.
        let span2 = (ceiling - floor).powi(2);
        let (mut wmax, mut dropped) = (f64::NEG_INFINITY, false);
        for slot in self.slots.iter_mut() {
            let Some(h) = slot else { continue };
            let q = q_vv * h.motion.q_factor();
            match h.filter.step(dt, q, obs, &ch, &self.noise) {
                Ok(inn) => {
                    let d = h.d_m();
                    if d < floor || d > ceiling || h.filter.cov().dd > span2 {
                        *slot = None;
                        self.counters.out_of_range += 1;
                        dropped = true;
                    } else {
                        // The paper's weights are −½·NIS (eqs. 12/20); the robust bank's the
                        // whole Gaussian log-likelihood, so that a vague hypothesis (large S,
                        // small NIS) cannot overtake a tight one that explains the read.
                        let ln_det = if paper { 0.0 } else { inn.ln_det_s };
                        h.credit(&inn, ln_det, lambda);
                        wmax = wmax.max(h.log_w);
                    }
                }
                Err(
                    FilterError::NotPositiveDefinite
                    | FilterError::NonFinite
                    | FilterError::SingularInnovation,
                ) => {
                    *slot = None;
                    self.counters.filter_errors += 1;
                    dropped = true;
                }
            }
        }
        (wmax, dropped)
    }

    /// The selected hypothesis' branch: the live hypotheses that put the distance where it
    /// does, within 2σ of the two together (its held, moving and agile siblings), with their
    /// weights relative to the largest (unnormalised).
    fn branch(&self, wmax: f64) -> Branch {
        let sel = self.sel();
        let p0 = sel.filter.cov();
        let mut b = Branch {
            origin: sel.filter.mean(),
            origin_var: [p0.dd, p0.vv],
            ..Branch::default()
        };
        let var0 = p0.dd;
        for (_, h) in self.live() {
            let p = h.filter.cov();
            let [d, v] = h.filter.mean();
            let dev = [d - b.origin[0], v - b.origin[1]];
            if dev[0] * dev[0] > 4.0 * (var0 + p.dd).max(0.0) {
                continue;
            }
            let w = (h.log_w - wmax).exp();
            b.weight += w;
            for (i, var) in [p.dd, p.vv].into_iter().enumerate() {
                b.dev[i] += w * dev[i];
                b.second[i] += w * (var.max(0.0) + dev[i] * dev[i]);
            }
        }
        b
    }

    fn estimate(&mut self, t_s: f64) -> Estimate {
        // Relative to the largest: after a re-seeding every weight can sit at the floor
        // (−1000 nats), where exp() underflows to 0 and 0/0 would make `conf` NaN.
        let wmax = self
            .live()
            .map(|(_, h)| h.log_w)
            .fold(f64::NEG_INFINITY, f64::max);
        let (hyps, total) = self.live().fold((0, 0.0), |(n, s), (_, h)| {
            (n + 1, s + (h.log_w - wmax).exp())
        });
        let sel = self.sel();
        let conf = ((sel.log_w - wmax).exp() / total).clamp(0.0, 1.0);
        let branch = self.branch(wmax);
        // The paper's bank has no innovation test: its state is the weights' alone.
        let explains =
            self.params.bank == BankMode::Paper || self.window_ok(self.selected) == Some(true);
        // Once tracking, the selection stays so while no other hypothesis leads it by the
        // selection's own switching margin (it is kept as the estimate until then).
        let kept = self.last.is_some_and(|e| e.state == BankState::Tracking)
            && sel.log_w - wmax > -select::SWITCH_NATS;
        let state = if self.lost {
            BankState::Lost
        } else if explains
            && (kept || conf >= CONF_TRACKING || branch.weight >= CONF_TRACKING * total)
        {
            BankState::Tracking
        } else {
            BankState::Converging
        };
        // The paper's estimate is the selected instance; the robust bank's is the posterior
        // mean of its branch, so that a hold and the ramp through it that share the weight
        // at the end of a step are averaged, not picked between (docs/estimator.md).
        let ([d, v], [var_dd, var_vv]) = match self.params.bank {
            BankMode::Paper => (branch.origin, branch.origin_var),
            BankMode::Robust => branch.moments(),
        };
        let e = Estimate {
            t_s,
            d_m: d,
            d_sd_m: var_dd.max(0.0).sqrt(),
            v_mps: v,
            v_sd_mps: var_vv.max(0.0).sqrt(),
            state,
            hyp: self.selected as u32,
            hyps: hyps as u32,
            conf,
            phase_used: self.phase_on,
        };
        self.last = Some(e);
        e
    }
}

/// Weighted sums over a branch of hypotheses (see [`HypothesisBank::branch`]), about the
/// selected one's mean (no cancellation in the variances).
#[derive(Debug, Default)]
struct Branch {
    /// The selected hypothesis' mean [d (m), v (m/s)].
    origin: [f64; 2],
    /// Its variances [P_dd, P_vv].
    origin_var: [f64; 2],
    /// Σ w.
    weight: f64,
    /// Σ w·δ, δ = x − origin, for [d, v].
    dev: [f64; 2],
    /// Σ w·(P_ii + δ²) for [d, v].
    second: [f64; 2],
}

impl Branch {
    /// Mean [d (m), v (m/s)] and variances [m², (m/s)²] of the mixture (moment matching); the
    /// selected hypothesis' own if the weights underflow (it sits at the floor while lost).
    fn moments(&self) -> ([f64; 2], [f64; 2]) {
        if self.weight <= 0.0 || !self.weight.is_finite() {
            return (self.origin, self.origin_var);
        }
        let shift = self.dev.map(|x| x / self.weight);
        let m = [0, 1].map(|i| self.origin[i] + shift[i]);
        let var = [0, 1].map(|i| self.second[i] / self.weight - shift[i] * shift[i]);
        (m, var)
    }
}

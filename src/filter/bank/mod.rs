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

mod io;
mod live;
mod lost;
mod params;
mod prefetch;
mod reseed;
mod select;
mod slots;
#[cfg(test)]
mod tests;

pub use io::{
    BankCounters, BankState, Estimate, HypothesisView, Read, ReadError, FREQ_MAX_KHZ, FREQ_MIN_KHZ,
};
pub use lost::NOISE_SCALE_MAX;
pub use params::{BankError, BankParams, FilterKind, PhaseMode, MAX_WINDOW, PHASE_AUTO_READS};

use super::linalg::Cov2;
use super::{vmath, Ekf, Filter, FilterError, Lanes, MeasNoise, Observation, Ukf};
use crate::model::{wrap_mod_pi, Model, ModelParams};
use live::LiveSet;
use lost::{chi2_quantile, NisRings, NOISE_SCALE_PRIOR_READS};
use reseed::{GridTables, GRID, RESEED_CANDIDATES, SPAWN_EVERY_S};
use slots::{bit_select, largest, Credit, Slots};
use std::marker::PhantomData;

/// Weight needed on hypotheses agreeing with the selected one's distance (with a passing
/// innovation test) for `tracking`.
const CONF_TRACKING: f64 = 0.5;
/// A re-seeded or spawned hypothesis is not selected before it has seen this many reads (one
/// lucky read must not make the estimate jump).
const PROBATION_READS: u32 = 3;
/// The fast path steps every slot where it is ([`HypothesisBank::states`]) when at least this
/// many eighths of them are live: a dead slot stepped costs a kernel lane (with AVX2 here, 60
/// ns for the UKF, 22 for the EKF), a live one copied side by side and back under 10 ns.
const DENSE_LIVE_EIGHTHS: usize = 7;

/// The multi-hypothesis bank over filter type `F` (use [`Bank`] to pick at run time).
#[derive(Debug, Clone)]
pub struct HypothesisBank<F: Filter> {
    model: Model,
    params: BankParams,
    slots: Slots,
    /// Each slot's filter state [d, v] and P, lane i for slot i (live or not), side by side:
    /// the fast path steps a bank whose slots are nearly all live here, in place
    /// ([`DENSE_LIVE_EIGHTHS`]), instead of copying them into [`Self::lanes`] and back.
    states: Lanes,
    /// Which slots are live.
    live: LiveSet,
    /// Per slot (same index): the recent innovations for the window test.
    rings: NisRings,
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
    /// The model on the re-seeding grid, per channel.
    grid_tables: GridTables,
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
    /// The live hypotheses side by side for the fast path ([`Filter::step_lanes`]) when
    /// fewer are live than [`DENSE_LIVE_EIGHTHS`].
    lanes: Lanes,
    /// Room for each slot's e^(w − w_max) ([`Self::estimate`]: the live ones, in slot order).
    exps: Vec<f64>,
    /// The filter the states are stepped with.
    filter: PhantomData<F>,
    /// [`DENSE_LIVE_EIGHTHS`] (tests set more than 8 to step copies only).
    dense_eighths: usize,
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
            slots: Slots::new(n),
            live: LiveSet::new(n),
            rings: NisRings::new(n, params.lost_window),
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
            grid_tables: GridTables::default(),
            cands: Vec::with_capacity(RESEED_CANDIDATES),
            selected: 0,
            lost: false,
            t_spawn: None,
            reads_since_reseed: 0,
            chi2_bound,
            counters: BankCounters::default(),
            last: None,
            states: Lanes::with_capacity(n),
            lanes: Lanes::with_capacity(n),
            exps: vec![0.0; n],
            filter: PhantomData,
            dense_eighths: DENSE_LIVE_EIGHTHS,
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
        self.states.clear();
        for i in 0..n {
            // Centres of n equal segments of [d_min, d_max].
            let d = p.d_min_m + span * (i as f64 + 0.5) / n as f64;
            self.states.push(i as u32, [d, 0.0], cov);
            self.slots.start(i, 0.0, false, false);
        }
        self.live.fill();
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

    /// Slot `i`, when live (e.g. to record per-hypothesis trajectories for offline selection:
    /// a slot whose `age` restarted was re-seeded and begins a new trajectory).
    pub fn hypothesis(&self, i: usize) -> Option<HypothesisView> {
        let s = &self.slots;
        (i < s.len() && self.live.contains(i)).then(|| {
            let ([d_m, v_mps], cov) = self.states.state(i);
            HypothesisView {
                d_m,
                v_mps,
                cov,
                log_weight: s.w[i],
                age: s.age[i],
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
        if !(io::FREQ_MIN_KHZ..=io::FREQ_MAX_KHZ).contains(&read.freq_khz) {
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
        let n_live = self.live.count();
        let (any, wmax, dropped) = if self.steps_in_place(n_live) {
            self.step_hypotheses::<true>(dt, q_vv, &obs, read.freq_khz, n_live)
        } else {
            self.step_hypotheses::<false>(dt, q_vv, &obs, read.freq_khz, n_live)
        };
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
        let leader = self.rebase_and_prune(wmax);
        self.selected = self.select(leader);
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
        if !self.lost && self.slots.age[self.selected] >= PROBATION_READS {
            let due = self.t_spawn.map_or(true, |t| read.t_s - t >= SPAWN_EVERY_S);
            if due {
                self.spawn();
                self.t_spawn = Some(read.t_s);
            }
        }
        Ok(self.estimate(read.t_s))
    }

    /// Steps every live hypothesis (eqs. 12/20 for the weights): all at once on the fast path,
    /// the lanes it leaves (repairs, errors, the model's floor) by the reference filter, one by
    /// one. `IN_PLACE` (nearly every slot live, [`Self::steps_in_place`]): the fast path steps
    /// every slot where it is, the few dead ones with them (their results are not looked at);
    /// else the live ones are copied side by side and back. One loop per path (the all-live
    /// step measured 3 % faster than with one loop serving both; benches/PERFORMANCE.md,
    /// fourteenth round). Whether any survived, the largest weight, and whether any was
    /// dropped.
    fn step_hypotheses<const IN_PLACE: bool>(
        &mut self,
        dt: f64,
        q_vv: f64,
        obs: &Observation,
        freq_khz: u32,
        n_live: usize,
    ) -> (bool, f64, bool) {
        let ch = self.model.channel(freq_khz);
        let (floor, ceiling) = (self.params.d_floor_m, self.params.d_ceiling_m);
        let span2 = (ceiling - floor).powi(2);
        if IN_PLACE {
            F::step_lanes(&mut self.states, dt, q_vv, obs, &ch, &self.noise);
        } else {
            let lanes = &mut self.lanes;
            lanes.clear();
            for i in self.live.iter() {
                let (mean, p) = self.states.state(i);
                lanes.push(i as u32, mean, p);
            }
            F::step_lanes(lanes, dt, q_vv, obs, &ch, &self.noise);
        }
        // The copied lanes' new states back into their slots, so that the pass below reads
        // every state from `states`, on either path.
        if !IN_PLACE {
            for j in 0..n_live {
                if self.lanes.done(j).is_some() {
                    let (mean, p) = self.lanes.state(j);
                    self.states.set_state(self.lanes.tag(j) as usize, mean, p);
                }
            }
        }
        let n_stepped = if IN_PLACE { self.slots.len() } else { n_live };
        let dim = if obs.phase_rad.is_some() { 2 } else { 1 };
        self.rings.begin_step(dim);
        let mut credit = Credit {
            slots: self.slots.credited_fields(),
            live: &mut self.live,
            rings: &mut self.rings,
            counters: &mut self.counters,
            floor,
            ceiling,
            span2,
            dim,
            any: false,
            wmax: f64::NEG_INFINITY,
            dropped: false,
        };
        // The lanes the fast path handled. Through slices ([`Lanes::view`]): read through the
        // structs, every lane loaded their fields again after the slot's writes.
        let stepped = if IN_PLACE {
            self.states.view()
        } else {
            self.lanes.view()
        };
        let states = self.states.view();
        let mut deferred = false;
        if IN_PLACE {
            deferred = credit.take_dense(stepped, self.states.width());
        } else {
            for j in 0..n_stepped {
                let i = stepped.tag[j] as usize;
                if !stepped.done[j] {
                    deferred = true;
                    continue;
                }
                credit.take(i, stepped.innovation(j), states.d[i], states.pdd[i]);
            }
        }
        // Then those it left (repairs, errors, the model's floor), by the reference filter, one
        // by one. Each slot's bookkeeping is its own, so doing these last changes nothing. (Kept
        // apart, the fast path's innovations never pass through the reference's `Result`: merged
        // with it, they went through a stack slot read back at other widths than it was
        // written, a store-forwarding miss per lane; benches/PERFORMANCE.md, twelfth round.)
        if deferred {
            for j in 0..n_stepped {
                let (i, done) = if IN_PLACE {
                    if !credit.live.contains(j) {
                        continue;
                    }
                    (j, self.states.done(j).is_some())
                } else {
                    (self.lanes.tag(j) as usize, self.lanes.done(j).is_some())
                };
                if done {
                    continue;
                }
                let ([d, v], p) = self.states.state(i);
                let mut f = F::init(d, v, p);
                match f.step(dt, q_vv, obs, &ch, &self.noise) {
                    Ok(inn) => {
                        self.states.set_state(i, f.mean(), f.cov());
                        let [d, _] = f.mean();
                        credit.take(i, inn, d, f.cov().dd);
                    }
                    Err(FilterError::NotPositiveDefinite)
                    | Err(FilterError::NonFinite)
                    | Err(FilterError::SingularInnovation) => {
                        credit.live.set(i, false);
                        credit.counters.filter_errors += 1;
                        credit.dropped = true;
                    }
                }
            }
        }
        (credit.any, credit.wmax, credit.dropped)
    }

    fn live(&self) -> usize {
        self.live.count()
    }

    /// Whether a step with `n_live` slots live runs the fast path on [`Self::states`] in place
    /// ([`DENSE_LIVE_EIGHTHS`]).
    fn steps_in_place(&self, n_live: usize) -> bool {
        n_live * 8 >= self.slots.len() * self.dense_eighths
    }

    /// Weight (relative to the largest, unnormalised) of the live hypotheses that put the
    /// distance where the selected one does, within 2σ of the two together: a "motion changed"
    /// sibling that shares the weight at a turn does not make the distance any less certain.
    /// `exps`: each live slot's e^(w − w_max), in slot order ([`Self::estimate`]).
    fn agreement(&self, d_m: f64, var_dd: f64, exps: &[f64]) -> f64 {
        let states = self.states.view();
        // Four running sums as in `sum_in_four`, and +0 added for a slot outside: the sums
        // start at +0 and the weights are not negative, so adding +0 changes no bit.
        let mut s = [0.0; 4];
        for (k, (i, &e)) in self.live.iter().zip(exps).enumerate() {
            let dd = states.d[i] - d_m;
            let inside = dd * dd <= 4.0 * (var_dd + states.pdd[i]).max(0.0);
            s[k % 4] += if inside { e } else { 0.0 };
        }
        (s[0] + s[1]) + (s[2] + s[3])
    }

    fn estimate(&mut self, t_s: f64) -> Estimate {
        let sel = self.selected;
        // The live slots' weights side by side, then relative to the largest: after a
        // re-seeding every weight can sit at the floor (-1000 nats), where exp() underflows to
        // 0 and 0/0 made `conf` NaN. Their e^(w − w_max) in one loop the compiler vectorises
        // (`exp_weight`, in the AVX2 build where the CPU has it), then the sum in slot order.
        let mut buf = std::mem::take(&mut self.exps);
        let (hyps, wmax, total) =
            slots::live_weights(&self.live, &self.slots.w, &mut buf, self.states.width());
        let exps = &buf[..hyps];
        let ([d, v], p) = self.states.state(sel);
        let conf = (vmath::exp_weight(self.slots.w[sel] - wmax) / total).clamp(0.0, 1.0);
        let state = if self.lost {
            BankState::Lost
        } else if self.window_ok(sel) == Some(true)
            && (conf >= CONF_TRACKING || self.agreement(d, p.dd, exps) >= CONF_TRACKING * total)
        {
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
            hyps: hyps as u32,
            conf,
            phase_used: self.phase_on,
        };
        self.last = Some(e);
        self.exps = buf;
        e
    }
}

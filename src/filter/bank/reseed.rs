//! Re-seeding from the recent reads (recovery) and spawned "the motion changed" hypotheses.

use super::hypothesis::{Hypothesis, Motion, Origin, HELD_DV_FRACTION};
use super::{HypothesisBank, ProbeRead};
use crate::filter::linalg::Cov2;
use crate::filter::Filter;
use crate::model::{wrap_mod_pi, wrap_phase_residual};

/// A re-seeded hypothesis starts this many nats behind the leader: it must explain the next
/// reads clearly better than the leader to take over.
const RESEED_PENALTY_NATS: f64 = 6.0;
/// A spawned "motion changed" hypothesis starts this many nats behind the leader.
const SPAWN_PENALTY_NATS: f64 = 3.0;
/// A turned one starts this many behind: a reversal is a rarer event than a change of speed,
/// and beyond the near field the turned track mirrors the true one, so at 3 nats it wins by
/// chance more often than the others.
const TURN_PENALTY_NATS: f64 = 4.5;
/// A restarted hypothesis' velocity sd, as fractions of σ_v0: a fast start and a slow one. A
/// start is as likely to be a creep as a jerk, and one Gaussian cannot say both: beyond the
/// near field, where the reads say little, a restart at σ_v0 spreads so fast that a held
/// hypothesis still tight but already centimetres behind keeps the lead, while one at a
/// quarter of σ_v0 stays as tight as the slow target's track.
const RESTART_V_FRACTIONS: [f64; 2] = [1.0, 0.25];
/// Distance grid for re-seeding, over [d_floor, d_ceiling].
pub(super) const GRID: usize = 256;
/// Recent reads considered when re-seeding: those within this many seconds of the newest, but
/// no fewer than [`RESEED_MIN_READS`] (when there are as many) and no more than [`MAX_RECENT`].
const RESEED_SPAN_S: f64 = 0.25;
const RESEED_MIN_READS: usize = 8;
pub(super) const MAX_RECENT: usize = 64;
/// Candidate distances taken per re-seeding event.
pub(super) const RESEED_CANDIDATES: usize = 6;
/// How often, in seconds of read time and in no fewer reads, a "the motion changed" hypothesis
/// is spawned at the selected one's distance with v = 0 and the initial velocity uncertainty.
pub(super) const SPAWN_EVERY_S: f64 = 1.0;
pub(super) const SPAWN_MIN_READS: u32 = 2;
/// Only slots at least this far behind the leader (nats) are recycled for spawning.
const SPAWN_RECYCLE_NATS: f64 = 10.0;
/// The selection is "clearly moving" while its velocity is this many of its sds from 0: only
/// then are a turned and a steady hypothesis spawned. A target that may be still has no
/// direction to reverse (the restarted ones cover it), and a held one, not a steady one, is what
/// a hold is estimated with.
const MOVING_MIN_SDS: f64 = 3.0;

impl<F: Filter> HypothesisBank<F> {
    pub(super) fn push_recent(&mut self, read: &ProbeRead) {
        if self.recent.len() == MAX_RECENT {
            self.recent.pop_front();
        }
        self.recent.push_back(*read);
    }

    /// The first free slot, else the live one (never the selected) with the lowest weight if
    /// that is below `below` nats.
    fn slot_to_reuse(&self, below: f64) -> Option<usize> {
        if let Some(i) = self.slots.iter().position(|s| s.is_none()) {
            return Some(i);
        }
        let mut weakest = None;
        let mut ww = below;
        for (i, h) in self.live() {
            if i != self.selected && h.log_w < ww {
                ww = h.log_w;
                weakest = Some(i);
            }
        }
        weakest
    }

    /// The cost Σ (Δz/σ)² of every grid distance held still over the recent reads (see
    /// [`RESEED_SPAN_S`]), into `grid_cost`.
    fn grid_costs(&mut self, lo: f64, step: f64) {
        self.grid_cost.fill(0.0);
        let Some(t_new) = self.recent.back().map(|r| r.t_s) else {
            return;
        };
        let (var_rssi, var_phase) = (self.noise.var_rssi, self.noise.var_phase);
        for (j, r) in self.recent.iter().rev().enumerate() {
            if t_new - r.t_s > RESEED_SPAN_S && j >= RESEED_MIN_READS {
                break;
            }
            let ch = self.model.channel(r.freq_khz);
            let ph = wrap_mod_pi(r.phase_deg.to_radians());
            for (g, c) in self.grid_cost.iter_mut().enumerate() {
                let (zr, zp) = ch.predict_unwrapped(lo + step * g as f64);
                *c += (r.rssi_dbm - zr).powi(2) / var_rssi;
                if self.phase_on {
                    *c += wrap_phase_residual(ph - zp).powi(2) / var_phase;
                }
            }
        }
    }

    /// Re-seed free slots (and, when there are too few, the weakest ones, never the selected
    /// hypothesis) at the distances that best explain the recent reads.
    pub(super) fn reseed(&mut self, t_s: f64) {
        self.counters.reseeds += 1;
        self.reads_since_reseed = 0;
        self.t_reseed = Some(t_s);
        let (lo, hi) = (self.params.d_floor_m, self.params.d_ceiling_m);
        let step = (hi - lo) / (GRID as f64 - 1.0);
        self.grid_costs(lo, step);
        // Local minima, best first. Interior ones only: the far-field model flattens towards a
        // constant as d grows, so the cost usually falls towards d_ceiling without a minimum
        // there; an end of the grid is where the search stops, not a distance the reads point to.
        self.cands.clear();
        for _ in 0..RESEED_CANDIDATES {
            let mut best = None;
            let mut bc = f64::INFINITY;
            for g in 1..GRID - 1 {
                let c = self.grid_cost[g];
                let d = lo + step * g as f64;
                if c <= self.grid_cost[g - 1]
                    && c <= self.grid_cost[g + 1]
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
        let sv0 = self.params.sigma_v0_mps;
        let cov = Cov2::diag(step * step, sv0 * sv0);
        for ci in 0..self.cands.len() {
            let d = self.cands[ci];
            // Already covered by a live hypothesis?
            let covered = self
                .live()
                .any(|(_, h)| (h.d_m() - d).abs() <= 2.0 * h.filter.cov().dd.sqrt().max(step));
            if covered {
                continue;
            }
            let Some(slot) = self.slot_to_reuse(-RESEED_PENALTY_NATS) else {
                break;
            };
            self.slots[slot] = Some(Hypothesis::new(
                F::init(d, 0.0, cov),
                Motion::Moving,
                -RESEED_PENALTY_NATS,
                Origin::Reseeded,
                t_s,
            ));
            self.counters.reseeded += 1;
        }
    }

    /// Spawn "the motion changed" hypotheses at the selected one's distance, in free or
    /// hopeless slots: a moving one with v = 0 and the initial velocity uncertainty (the target
    /// started or stopped); unless the selection is held, a held one (the target stopped);
    /// unless it is agile, an agile one with the selected velocity made uncertain (the target
    /// speeds up or slows down); while the selection is clearly moving, a turned one with the
    /// selected velocity reversed (the target came back) and, if it is moving (not agile), a
    /// steady one: the same state with a smaller velocity random walk (the target moves more
    /// smoothly than σ_dv allows). The one that explains the next reads best takes over,
    /// instead of the selection overshooting, lagging, wandering or drifting through a hold.
    pub(super) fn spawn(&mut self, t_s: f64) {
        self.t_spawn = Some(t_s);
        self.reads_since_spawn = 0;
        let sel = self.sel();
        let ([d, v], p, motion) = (sel.filter.mean(), sel.filter.cov(), sel.motion);
        let sv0 = self.params.sigma_v0_mps;
        let s_held = self.params.sigma_dv_mps * HELD_DV_FRACTION;
        let clearly_moving = v.abs() > MOVING_MIN_SDS * p.vv.max(0.0).sqrt();
        let restart = |i: usize| {
            let sd = RESTART_V_FRACTIONS[i] * sv0;
            Some((Motion::Moving, 0.0, sd * sd, SPAWN_PENALTY_NATS))
        };
        let new = [
            // Started or stopped: v = 0, velocity unknown again (fast or slow).
            restart(0),
            restart(1),
            (motion != Motion::Held).then_some((
                Motion::Held,
                0.0,
                s_held * s_held,
                SPAWN_PENALTY_NATS,
            )),
            // Manoeuvring: the selected velocity, made uncertain.
            (motion != Motion::Agile).then_some((
                Motion::Agile,
                v,
                p.vv + sv0 * sv0,
                SPAWN_PENALTY_NATS,
            )),
            // Steady: the same track under a smoother prior on its velocity. It is no motion
            // event (the state is the selection's own), so it pays no penalty: it starts level
            // with the selection and the reads decide.
            (motion == Motion::Moving && clearly_moving).then_some((Motion::Steady, v, p.vv, 0.0)),
            // Turned: the same speed the other way. Where the phase is symmetric about a turn
            // (the reads say little beyond the near field), the track that carries on and the
            // one that came back explain the first reads after it alike, and one that has to
            // learn −v from v = 0 lags a centimetre behind; with this one at hand the reads
            // decide as soon as the two part.
            clearly_moving.then_some((Motion::Moving, -v, p.vv, TURN_PENALTY_NATS)),
        ];
        for (motion, v, p_vv, penalty) in new.into_iter().flatten() {
            let Some(slot) = self.slot_to_reuse(-SPAWN_RECYCLE_NATS) else {
                return;
            };
            self.slots[slot] = Some(Hypothesis::new(
                F::init(d, v, Cov2::diag(p.dd, p_vv)),
                motion,
                -penalty,
                Origin::Spawned,
                t_s,
            ));
            self.counters.spawned += 1;
        }
    }
}

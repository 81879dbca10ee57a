//! Re-seeding from the recent reads (recovery) and spawned "the motion changed" hypotheses.

use super::{HypothesisBank, Read, MAX_WINDOW};
use crate::filter::linalg::Cov2;
use crate::filter::Filter;
use crate::model::{wrap_mod_pi, wrap_phase_residual};

/// A re-seeded hypothesis starts this many nats behind the leader: it must explain the next
/// reads clearly better than the leader to take over.
const RESEED_PENALTY_NATS: f64 = 6.0;
/// A spawned "motion changed" hypothesis starts this many nats behind the leader.
const SPAWN_PENALTY_NATS: f64 = 3.0;
/// Distance grid for re-seeding, over [d_floor, d_ceiling].
pub(super) const GRID: usize = 256;
/// Recent reads considered when re-seeding: those within this many seconds of the newest.
const RESEED_SPAN_S: f64 = 1.0;
/// Candidate distances taken per re-seeding event.
pub(super) const RESEED_CANDIDATES: usize = 6;
/// How often, in seconds of read time, a "the motion changed" hypothesis is spawned at the
/// selected one's distance with v = 0 and the initial velocity uncertainty.
pub(super) const SPAWN_EVERY_S: f64 = 1.0;
/// Only slots at least this far behind the leader (nats) are recycled for spawning.
const SPAWN_RECYCLE_NATS: f64 = 10.0;

impl<F: Filter> HypothesisBank<F> {
    pub(super) fn push_recent(&mut self, read: &Read) {
        self.recent[self.recent_next] = *read;
        self.recent_next = (self.recent_next + 1) % MAX_WINDOW;
        self.recent_len = (self.recent_len + 1).min(MAX_WINDOW);
    }

    /// Re-seed free slots (and, when there are too few, the weakest ones, never the selected
    /// hypothesis) at the distances that best explain the recent reads.
    pub(super) fn reseed(&mut self) {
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
    pub(super) fn spawn(&mut self) {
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
}

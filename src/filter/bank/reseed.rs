//! Re-seeding from the recent reads (recovery) and spawned "the motion changed" hypotheses.

use super::{HypothesisBank, Read, MAX_WINDOW};
use crate::filter::linalg::Cov2;
use crate::filter::vmath;
use crate::filter::Filter;
use crate::model::{wrap_mod_pi, Model};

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

/// Channels whose grid tables a bank keeps (a hopping table has up to 50); beyond that the
/// oldest table is replaced, so a stream of odd frequencies cannot grow the memory.
const GRID_TABLES_MAX: usize = 64;

/// The model at each of the [`GRID`] re-seeding distances, per channel, built on first use
/// (the model and the grid are fixed for a bank's life, so a table never goes out of date).
/// The room for all [`GRID_TABLES_MAX`] tables is allocated with the bank (zeroed, so its
/// pages become resident only as channels are used): a step never allocates.
#[derive(Debug, Clone)]
pub(super) struct GridTables {
    /// The channel of each table held, in order.
    freq_khz: Vec<u32>,
    /// Table t: RSSI dBm at `[2·t·GRID ..][..GRID]`, phase rad (not reduced) after it.
    values: Vec<f64>,
    /// The table replaced next once all are in use.
    next: usize,
}

impl Default for GridTables {
    fn default() -> Self {
        GridTables {
            freq_khz: Vec::with_capacity(GRID_TABLES_MAX),
            values: vec![0.0; 2 * GRID * GRID_TABLES_MAX],
            next: 0,
        }
    }
}

impl GridTables {
    /// RSSI dBm and phase rad over the grid `lo + step·g` for `freq_khz`, built if missing.
    fn get(&mut self, model: &Model, lo: f64, step: f64, freq_khz: u32) -> (&[f64], &[f64]) {
        let t = match self.freq_khz.iter().position(|&f| f == freq_khz) {
            Some(t) => t,
            None => {
                let t = if self.freq_khz.len() < GRID_TABLES_MAX {
                    self.freq_khz.push(freq_khz);
                    self.freq_khz.len() - 1
                } else {
                    let t = self.next;
                    self.freq_khz[t] = freq_khz;
                    self.next = (t + 1) % GRID_TABLES_MAX;
                    t
                };
                let ch = model.channel(freq_khz);
                let (rssi, phase) = self.values[2 * t * GRID..][..2 * GRID].split_at_mut(GRID);
                for (g, (r, p)) in rssi.iter_mut().zip(phase.iter_mut()).enumerate() {
                    (*r, *p) = ch.predict_unwrapped(lo + step * g as f64);
                }
                t
            }
        };
        self.values[2 * t * GRID..][..2 * GRID].split_at(GRID)
    }

    /// Channels held.
    #[cfg(test)]
    pub(super) fn len(&self) -> usize {
        self.freq_khz.len()
    }
}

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
        // Cost of each grid distance (held still over the recent reads): the model at every
        // grid distance comes from the channel's table (one evaluation per channel and bank,
        // not one per read and grid point: that made a re-seeding cost ≈ 290 µs at 170 reads/s).
        let newest = (self.recent_next + MAX_WINDOW - 1) % MAX_WINDOW;
        let t_new = self.recent[newest].t_s;
        self.grid_cost.fill(0.0);
        let (var_rssi, var_phase) = (self.noise.var_rssi, self.noise.var_phase);
        for j in 0..self.recent_len {
            let r = self.recent[(newest + MAX_WINDOW - j) % MAX_WINDOW];
            if t_new - r.t_s > RESEED_SPAN_S && j > 0 {
                break;
            }
            let (rssi, phase) = self.grid_tables.get(&self.model, lo, step, r.freq_khz);
            let cost = &mut self.grid_cost[..];
            for (c, zr) in cost.iter_mut().zip(rssi) {
                let er = r.rssi_dbm - zr;
                *c += er * er / var_rssi;
            }
            if self.phase_on {
                let ph = wrap_mod_pi(r.phase_deg.to_radians());
                for (c, zp) in cost.iter_mut().zip(phase) {
                    let ep = vmath::wrap_phase_residual(ph - zp);
                    *c += ep * ep / var_phase;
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
            if self.live.iter().any(|i| {
                let ([di, _], p) = self.states.state(i);
                (di - d).abs() <= 2.0 * p.dd.sqrt().max(step)
            }) {
                continue;
            }
            let slot = match self.live.first_dead() {
                Some(i) => i,
                None => {
                    let mut wi = None;
                    let mut ww = f64::INFINITY;
                    for (i, &w) in self.slots.w.iter().enumerate() {
                        if i != sel && w < ww {
                            ww = w;
                            wi = Some(i);
                        }
                    }
                    match wi {
                        Some(i) if ww < -RESEED_PENALTY_NATS => i,
                        _ => break,
                    }
                }
            };
            self.states.set_state(slot, [d, 0.0], cov);
            self.slots.start(slot, -RESEED_PENALTY_NATS, true, true);
            self.live.set(slot, true);
            self.counters.reseeded += 1;
        }
    }

    /// Spawn a "the motion changed" hypothesis: the selected one's distance, v = 0, the initial
    /// velocity uncertainty, in a free or hopeless slot. It takes over if the target stops or
    /// turns, instead of the selection overshooting.
    pub(super) fn spawn(&mut self) {
        let sel = self.selected;
        let slot = match self.live.first_dead() {
            Some(i) => i,
            None => {
                let mut wi = None;
                let mut ww = -SPAWN_RECYCLE_NATS;
                for (i, &w) in self.slots.w.iter().enumerate() {
                    if i != sel && w < ww {
                        ww = w;
                        wi = Some(i);
                    }
                }
                match wi {
                    Some(i) => i,
                    None => return,
                }
            }
        };
        let ([d, _], p) = self.states.state(sel);
        let sv0 = self.params.sigma_v0_mps;
        self.states
            .set_state(slot, [d, 0.0], Cov2::diag(p.dd, sv0 * sv0));
        self.slots.start(slot, -SPAWN_PENALTY_NATS, true, false);
        self.live.set(slot, true);
        self.counters.spawned += 1;
    }
}

//! Weights, selection (online and offline), merging of duplicates and pruning.

use super::hypothesis::Origin;
use super::{HypothesisBank, PROBATION_READS, PROBATION_S};
use crate::filter::Filter;

/// Lowest log-weight, relative to the leader (bounded weights). A hypothesis this far behind
/// has lost by e^-1000: it is dropped and its slot reused (spawning, re-seeding), which keeps
/// the time per read down without touching any hypothesis that could still win.
pub(super) const W_FLOOR: f64 = -1e3;
/// A spawned hypothesis further than this behind the leader is dropped (nats): spawns are
/// renewed every second, and if the leader explains the reads, the odds that one that far
/// behind ever leads again are below e^-20 (the likelihood ratio is a martingale: Ville's
/// inequality). Every live hypothesis costs a filter step per read.
const SPAWN_KEEP_NATS: f64 = 20.0;
/// A leader is "far" from the selection beyond this many of the selection's d sds (its own sd
/// is left out: a vague leader must not count as near and switch on the smaller margin).
const FAR_SDS: f64 = 3.0;
/// A far leader replaces the selection only when it leads it by this many nats...
pub(super) const SWITCH_NATS: f64 = 3.0;
/// ... a near one (the same track, e.g. a spawned sibling) by this many.
const NEAR_SWITCH_NATS: f64 = 1.0;
/// Two hypotheses are duplicates within this many of the selected one's sds, in d and v.
const MERGE_SDS: f64 = 0.25;

impl<F: Filter> HypothesisBank<F> {
    /// Bounded log-weights: leader at 0, floor at W_FLOOR; prune the hopeless if asked. Returns
    /// the live slot with the largest weight among those off probation at read time `t_s` and
    /// with a distance sd within `vague_sd_m`, if any (the first in slot order on a tie): the
    /// online selection.
    pub(super) fn rebase_and_prune(
        &mut self,
        wmax: f64,
        t_s: f64,
        vague_sd_m: f64,
    ) -> Option<usize> {
        let prune = self.params.prune.then_some(-self.params.prune_nats);
        let mut best = None;
        let mut bw = f64::NEG_INFINITY;
        for (i, slot) in self.slots.iter_mut().enumerate() {
            let Some(h) = slot else { continue };
            h.log_w -= wmax;
            let w = h.log_w;
            // A spawned hypothesis this far behind lost its bet on the motion; the next spawn
            // renews it.
            let spent = h.origin == Origin::Spawned && w < -SPAWN_KEEP_NATS;
            if w <= W_FLOOR || spent || prune.is_some_and(|p| w < p) {
                *slot = None;
                self.counters.pruned += 1;
                continue;
            }
            let on_probation = h.origin == Origin::Reseeded
                && (h.age < PROBATION_READS || t_s - h.born_s < PROBATION_S);
            let vague = h.filter.cov().dd > vague_sd_m * vague_sd_m;
            let eligible = !on_probation && !vague;
            if eligible && w > bw {
                bw = w;
                best = Some(i);
            }
        }
        best
    }

    /// The online selection given the leader among the eligible: the leader if the current
    /// selection has grown vague (its d sd beyond `vague_sd_m`), or once it leads the current
    /// selection by [`NEAR_SWITCH_NATS`] (within [`FAR_SDS`] of the selection's sd) or
    /// by [`SWITCH_NATS`] (further), else the current selection. Where the reads leave the
    /// distance ambiguous (the phase repeats every λ/4, the model flattens with distance) two
    /// branches can trade the lead read after read; the estimate jumps to the other branch only
    /// when the evidence for it is clear (a sequential test at odds e^SWITCH_NATS).
    pub(super) fn select(&self, leader: usize, vague_sd_m: f64) -> usize {
        let (Some(b), Some(c)) = (&self.slots[leader], &self.slots[self.selected]) else {
            return leader;
        };
        let sd = c.filter.cov().dd.max(0.0).sqrt();
        // A selection grown vague is not kept against an eligible leader.
        if leader == self.selected || sd > vague_sd_m {
            return leader;
        }
        let near = (b.d_m() - c.d_m()).abs() <= FAR_SDS * sd;
        let margin = if near { NEAR_SWITCH_NATS } else { SWITCH_NATS };
        if b.log_w - c.log_w >= margin {
            leader
        } else {
            self.selected
        }
    }

    /// The live slot with the largest weight (offline selection after the last read).
    pub fn best_slot(&self) -> usize {
        let mut best = 0;
        let mut bw = f64::NEG_INFINITY;
        for (i, h) in self.live() {
            if h.log_w > bw {
                bw = h.log_w;
                best = i;
            }
        }
        best
    }

    /// Merge live hypotheses that have collapsed onto the selected one into it.
    pub(super) fn merge_duplicates(&mut self) {
        let sel = self.selected;
        let (w_sel, [d0, v0], p, motion) = {
            let h = self.sel();
            (h.log_w, h.filter.mean(), h.filter.cov(), h.motion)
        };
        let (tol_d, tol_v) = (MERGE_SDS * p.dd.sqrt(), MERGE_SDS * p.vv.sqrt());
        let mut mass = 1.0; // in units of exp(w_sel)
        for (i, slot) in self.slots.iter_mut().enumerate() {
            let Some(h) = slot else { continue };
            let [d, v] = h.filter.mean();
            // Only the same motion: a held and a moving hypothesis at one distance are two
            // explanations, not one.
            if i != sel && h.motion == motion && (d - d0).abs() <= tol_d && (v - v0).abs() <= tol_v
            {
                mass += (h.log_w - w_sel).exp();
                *slot = None;
                self.counters.merged += 1;
            }
        }
        if mass > 1.0 {
            // The selection absorbs the merged weight, then everything is re-referenced to the
            // leader (the selection is not always the leader, see `select`).
            if let Some(h) = &mut self.slots[sel] {
                h.log_w = w_sel + mass.ln();
            }
            let wmax = self
                .live()
                .map(|(_, h)| h.log_w)
                .fold(f64::NEG_INFINITY, f64::max);
            for h in self.slots.iter_mut().flatten() {
                h.log_w = (h.log_w - wmax).max(W_FLOOR);
            }
        }
    }
}

//! Weights, selection (online and offline), merging of duplicates and pruning.

use super::{HypothesisBank, PROBATION_READS};
use crate::filter::Filter;

/// Lowest log-weight, relative to the leader (bounded weights). A hypothesis this far behind
/// has lost by e^-1000: it is dropped and its slot reused (spawning, re-seeding), which keeps
/// the time per read down without touching any hypothesis that could still win.
pub(super) const W_FLOOR: f64 = -1e3;
/// Two hypotheses are duplicates within this many of the selected one's sds, in d and v.
const MERGE_SDS: f64 = 0.25;
/// Two hypotheses are "far apart" beyond this many sds of their combined d uncertainty.
const FAR_SDS: f64 = 3.0;
/// A far re-seeded hypothesis replaces an established selection only if its normalised
/// innovations over its reads (up to `lost_window`) sum to at least this much less (≈ 5 nats)
/// than the selection's over the same reads.
const SWITCH_NIS: f64 = 10.0;

impl<F: Filter> HypothesisBank<F> {
    /// Bounded log-weights: leader at 0, floor at W_FLOOR; prune the hopeless if asked. Returns
    /// the live slot with the largest weight among those off probation, if any (the first in
    /// slot order on a tie).
    pub(super) fn rebase_and_prune(&mut self, wmax: f64) -> Option<usize> {
        let prune = self.params.prune.then_some(-self.params.prune_nats);
        let mut best = None;
        let mut bw = f64::NEG_INFINITY;
        for (i, slot) in self.slots.iter_mut().enumerate() {
            let Some(h) = slot else { continue };
            h.log_w -= wmax;
            let w = h.log_w;
            if w <= W_FLOOR || prune.is_some_and(|p| w < p) {
                *slot = None;
                self.counters.pruned += 1;
                continue;
            }
            let eligible = !h.fresh || h.age >= PROBATION_READS;
            if eligible && w > bw {
                bw = w;
                best = Some(i);
            }
        }
        best
    }

    /// The live slot with the largest weight among those off probation (online selection;
    /// that slot is `eligible_leader`, found by [`Self::rebase_and_prune`]); any live slot if
    /// all are on probation. A re-seeded leader far from an established selection (one with a
    /// full window of reads) takes over only if it explains its own reads (up to a window)
    /// clearly better than the selection explains the same reads ([`SWITCH_NIS`]): a
    /// re-seeded hypothesis' weight lead won on a noisy read or two never makes the estimate
    /// jump. (Initial hypotheses have the whole run behind their weights; spawned ones start
    /// at the selection's distance.)
    pub(super) fn select(&self, eligible_leader: Option<usize>) -> usize {
        let best = eligible_leader.unwrap_or_else(|| self.best_slot());
        let w = self.params.lost_window;
        let (Some(b), Some(c)) = (&self.slots[best], &self.slots[self.selected]) else {
            return best;
        };
        if best == self.selected || !b.reseeded || (c.age as usize) < w {
            return best;
        }
        let sd = (c.filter.cov().dd + b.filter.cov().dd).max(0.0).sqrt();
        if (b.d_m() - c.d_m()).abs() <= FAR_SDS * sd {
            return best;
        }
        // Over the challenger's reads (all of them, up to a window): with sparse reads a
        // selection that is badly lost must not be kept for a whole window.
        let n = (b.age as usize).min(w);
        if b.window_sum(n).0 + SWITCH_NIS <= c.window_sum(n).0 {
            best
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
        let (w_sel, [d0, v0], p) = {
            let h = self.sel();
            (h.log_w, h.filter.mean(), h.filter.cov())
        };
        let (tol_d, tol_v) = (MERGE_SDS * p.dd.sqrt(), MERGE_SDS * p.vv.sqrt());
        let mut mass = 1.0; // in units of exp(w_sel)
        for (i, slot) in self.slots.iter_mut().enumerate() {
            let Some(h) = slot else { continue };
            let [d, v] = h.filter.mean();
            if i != sel && (d - d0).abs() <= tol_d && (v - v0).abs() <= tol_v {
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

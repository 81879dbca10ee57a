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
    /// Bounded log-weights: leader at 0, floor at W_FLOOR; prune the hopeless if asked. Also
    /// the first half of [`Self::select`], in the same pass over the live slots (one pass
    /// fewer over all of them at every read): the live slot with the largest weight among
    /// those off probation, if any.
    pub(super) fn rebase_and_prune(&mut self, wmax: f64) -> Option<usize> {
        let prune = self.params.prune.then_some(-self.params.prune_nats);
        let mut best = None;
        let mut bw = f64::NEG_INFINITY;
        let mut c = self.live.cursor();
        while let Some(i) = c.next(&self.live) {
            let s = &mut self.slots[i];
            s.w -= wmax;
            if s.w <= W_FLOOR || prune.is_some_and(|p| s.w < p) {
                self.live.set(i, false);
                self.counters.pruned += 1;
                continue;
            }
            let eligible = !s.fresh || s.age >= PROBATION_READS;
            if eligible && s.w > bw {
                bw = s.w;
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
        let cur = self.selected;
        let w = self.params.lost_window;
        let (c, b) = (&self.slots[cur], &self.slots[best]);
        if best == cur || !b.reseeded || !self.live.contains(cur) || (c.age as usize) < w {
            return best;
        }
        let (([dc, _], pc), ([db, _], pb)) = (self.states.state(cur), self.states.state(best));
        let sd = (pc.dd + pb.dd).max(0.0).sqrt();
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

    /// The live slot with the largest weight (offline selection after the last read).
    pub fn best_slot(&self) -> usize {
        let mut best = 0;
        let mut bw = f64::NEG_INFINITY;
        for i in self.live.iter() {
            if self.slots[i].w > bw {
                bw = self.slots[i].w;
                best = i;
            }
        }
        best
    }

    /// Merge live hypotheses that have collapsed onto the selected one into it.
    pub(super) fn merge_duplicates(&mut self) {
        let sel = self.selected;
        let ([d0, v0], p) = self.states.state(sel);
        let (tol_d, tol_v) = (MERGE_SDS * p.dd.sqrt(), MERGE_SDS * p.vv.sqrt());
        let w_sel = self.slots[sel].w;
        // Through slices (see `Lanes::view`).
        let states = self.states.view();
        // Both comparisons evaluated, so that the dense pass below has no branch.
        let near =
            |i: usize| ((states.d[i] - d0).abs() <= tol_d) & ((states.v[i] - v0).abs() <= tol_v);
        let mut mass = 1.0; // in units of exp(w_sel)
        if self.steps_in_place(self.live.count()) {
            // Nearly every slot live: the test for all of them, 64 at a time into a word of
            // bits, in a loop without branches that the compiler vectorises, then the merges
            // where that word and the live set's agree, in slot order as below.
            let n = self.slots.len();
            for k in 0..self.live.words() {
                let base = 64 * k;
                let mut bits = 0u64;
                for (b, i) in (base..n.min(base + 64)).enumerate() {
                    bits |= u64::from(near(i)) << b;
                }
                bits &= self.live.word(k);
                while bits != 0 {
                    let i = base + bits.trailing_zeros() as usize;
                    bits &= bits - 1;
                    if i != sel {
                        mass += (self.slots[i].w - w_sel).exp();
                        self.live.set(i, false);
                        self.counters.merged += 1;
                    }
                }
            }
        } else {
            let mut c = self.live.cursor();
            while let Some(i) = c.next(&self.live) {
                if i != sel && near(i) {
                    mass += (self.slots[i].w - w_sel).exp();
                    self.live.set(i, false);
                    self.counters.merged += 1;
                }
            }
        }
        if mass > 1.0 {
            // The selection absorbs the merged weight, then everything is re-referenced to the
            // leader (the selection is not always the leader, see `select`).
            self.slots[sel].w = w_sel + mass.ln();
            let wmax = self
                .live
                .iter()
                .fold(f64::NEG_INFINITY, |m, i| m.max(self.slots[i].w));
            for i in self.live.iter() {
                let s = &mut self.slots[i];
                s.w = (s.w - wmax).max(W_FLOOR);
            }
        }
    }
}

//! Weights, selection (online and offline), merging of duplicates and pruning.

use super::{HypothesisBank, PROBATION_READS};
use crate::filter::soa::Width;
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
        if self.steps_in_place(self.live.count()) {
            // SAFETY: the CPU has AVX2 (checked when the width was set).
            #[cfg(target_arch = "x86_64")]
            if self.states.width() != Width::Baseline {
                return unsafe { self.rebase_and_prune_dense_avx2(wmax) };
            }
            return self.rebase_and_prune_dense(wmax);
        }
        let prune = self.params.prune.then_some(-self.params.prune_nats);
        let mut best = None;
        let mut bw = f64::NEG_INFINITY;
        // Cut to one length: one bounds check for the three.
        let n = self.slots.len();
        let s = &mut self.slots;
        let (ws, fresh, age) = (&mut s.w[..n], &s.fresh[..n], &s.age[..n]);
        let mut c = self.live.cursor();
        while let Some(i) = c.next(&self.live) {
            ws[i] -= wmax;
            let w = ws[i];
            if w <= W_FLOOR || prune.is_some_and(|p| w < p) {
                self.live.set(i, false);
                self.counters.pruned += 1;
                continue;
            }
            let eligible = !fresh[i] || age[i] >= PROBATION_READS;
            if eligible && w > bw {
                bw = w;
                best = Some(i);
            }
        }
        best
    }

    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2")]
    unsafe fn rebase_and_prune_dense_avx2(&mut self, wmax: f64) -> Option<usize> {
        self.rebase_and_prune_dense(wmax)
    }

    /// [`Self::rebase_and_prune`] for a bank nearly every slot of which is live: every slot
    /// tested, 64 at a time, in loops without a branch per slot that the compiler vectorises.
    /// The same results as the walk over the live slots: a dead slot's weight is left as it
    /// was (w − 0 is w, bit for bit), and the leader is the first slot in slot order with the
    /// largest eligible weight, as the walk's strict comparison finds it.
    #[inline(always)]
    fn rebase_and_prune_dense(&mut self, wmax: f64) -> Option<usize> {
        let (prune_on, prune_below) = (self.params.prune, -self.params.prune_nats);
        let n = self.slots.len();
        let s = &mut self.slots;
        let mut best = None;
        let mut bw = f64::NEG_INFINITY;
        for k in 0..self.live.words() {
            let (base, end) = (64 * k, n.min(64 * k + 64));
            let m = (end - base).min(64);
            let w = &mut s.w[base..][..m];
            let (fresh, age) = (&s.fresh[base..][..m], &s.age[base..][..m]);
            let live = self.live.word(k);
            let mut kill = 0u64;
            // The eligible weights, −∞ elsewhere.
            let mut eligible = [f64::NEG_INFINITY; 64];
            for b in 0..m {
                let l = live >> b & 1 == 1;
                w[b] -= if l { wmax } else { 0.0 };
                let wb = w[b];
                let drop = (wb <= W_FLOOR) | (prune_on & (wb < prune_below));
                kill |= u64::from(l & drop) << b;
                let ok = l & !drop & (!fresh[b] | (age[b] >= PROBATION_READS));
                eligible[b] = if ok { wb } else { f64::NEG_INFINITY };
            }
            self.live.remove_word(k, kill);
            self.counters.pruned += u64::from(kill.count_ones());
            let top = super::largest(&eligible[..m]);
            if top > bw {
                let mut at = 0u64;
                for (b, &e) in eligible[..m].iter().enumerate() {
                    at |= u64::from(e == top) << b;
                }
                bw = top;
                best = Some(base + at.trailing_zeros() as usize);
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
        let s = &self.slots;
        if best == cur || !s.reseeded[best] || !self.live.contains(cur) || (s.age[cur] as usize) < w
        {
            return best;
        }
        let (([dc, _], pc), ([db, _], pb)) = (self.states.state(cur), self.states.state(best));
        let sd = (pc.dd + pb.dd).max(0.0).sqrt();
        if (db - dc).abs() <= FAR_SDS * sd {
            return best;
        }
        // Over the challenger's reads (all of them, up to a window): with sparse reads a
        // selection that is badly lost must not be kept for a whole window.
        let n = (s.age[best] as usize).min(w);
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
            if self.slots.w[i] > bw {
                bw = self.slots.w[i];
                best = i;
            }
        }
        best
    }

    /// Merge live hypotheses that have collapsed onto the selected one into it.
    pub(super) fn merge_duplicates(&mut self) {
        if self.steps_in_place(self.live.count()) {
            // SAFETY: the CPU has AVX2 (checked when the width was set).
            #[cfg(target_arch = "x86_64")]
            if self.states.width() != Width::Baseline {
                return unsafe { self.merge_duplicates_dense_avx2() };
            }
            return self.merge_duplicates_of::<true>();
        }
        self.merge_duplicates_of::<false>()
    }

    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2")]
    unsafe fn merge_duplicates_dense_avx2(&mut self) {
        self.merge_duplicates_of::<true>()
    }

    /// [`Self::merge_duplicates`]; `DENSE` (nearly every slot live): every slot tested, 64 at a
    /// time, in loops without a branch per slot that the compiler vectorises, with the same
    /// results as the walk over the live slots.
    #[inline(always)]
    fn merge_duplicates_of<const DENSE: bool>(&mut self) {
        let sel = self.selected;
        let ([d0, v0], p) = self.states.state(sel);
        let (tol_d, tol_v) = (MERGE_SDS * p.dd.sqrt(), MERGE_SDS * p.vv.sqrt());
        let w_sel = self.slots.w[sel];
        // Through slices (see `Lanes::view`).
        let states = self.states.view();
        // Both comparisons evaluated, so that the dense pass below has no branch.
        let near =
            |i: usize| ((states.d[i] - d0).abs() <= tol_d) & ((states.v[i] - v0).abs() <= tol_v);
        let mut mass = 1.0; // in units of exp(w_sel)
        if DENSE {
            // The test for every slot, 64 at a time into a word of bits, then the merges where
            // that word and the live set's agree, in slot order as the walk makes them.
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
                        mass += (self.slots.w[i] - w_sel).exp();
                        self.live.set(i, false);
                        self.counters.merged += 1;
                    }
                }
            }
        } else {
            let mut c = self.live.cursor();
            while let Some(i) = c.next(&self.live) {
                if i != sel && near(i) {
                    mass += (self.slots.w[i] - w_sel).exp();
                    self.live.set(i, false);
                    self.counters.merged += 1;
                }
            }
        }
        if mass > 1.0 {
            // The selection absorbs the merged weight, then everything is re-referenced to the
            // leader (the selection is not always the leader, see `select`).
            self.slots.w[sel] = w_sel + mass.ln();
            if DENSE {
                self.rebase_to_leader_dense();
            } else {
                let w = &mut self.slots.w;
                let wmax = self.live.iter().fold(f64::NEG_INFINITY, |m, i| m.max(w[i]));
                for i in self.live.iter() {
                    w[i] = (w[i] - wmax).max(W_FLOOR);
                }
            }
        }
    }

    /// Every live weight relative to the largest, and at least [`W_FLOOR`], over every slot
    /// 64 at a time (dead ones keep theirs): the walk's results.
    #[inline(always)]
    fn rebase_to_leader_dense(&mut self) {
        let n = self.slots.len();
        let w = &mut self.slots.w[..n];
        let mut wmax = f64::NEG_INFINITY;
        for k in 0..self.live.words() {
            let (base, m) = (64 * k, (n - 64 * k).min(64));
            let (w, live) = (&w[base..][..m], self.live.word(k));
            let mut live_w = [f64::NEG_INFINITY; 64];
            for b in 0..m {
                live_w[b] = if live >> b & 1 == 1 {
                    w[b]
                } else {
                    f64::NEG_INFINITY
                };
            }
            wmax = wmax.max(super::largest(&live_w[..m]));
        }
        for k in 0..self.live.words() {
            let (base, m) = (64 * k, (n - 64 * k).min(64));
            let (w, live) = (&mut w[base..][..m], self.live.word(k));
            for (b, w) in w.iter_mut().enumerate() {
                let rebased = (*w - wmax).max(W_FLOOR);
                *w = super::bit_select(live >> b & 1 == 1, rebased, *w);
            }
        }
    }
}

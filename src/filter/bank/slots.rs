//! The slots' bookkeeping: each slot's weight, age and last innovations, one array per field
//! ([`Slots`]), and what a step credits to each slot it stepped ([`Credit`]: eqs. 12/20, the
//! innovation rings, the physical range), slot by slot or, for a dense bank, 64 slots at a time
//! in the AVX2 build.

use super::lost::NisRings;
use super::{BankCounters, LiveSet};
use crate::filter::soa::{LanesView, Width};
use crate::filter::Innovation;

/// The hypothesis slots' bookkeeping, one array per field, slot i at index i (its filter's
/// state is in [`super::HypothesisBank::states`]): the passes over every slot of a dense bank then
/// run several slots per vector instruction.
#[derive(Debug, Clone)]
pub(super) struct Slots {
    /// Log-space weight w̄ (eqs. 12/20), relative to the leader (≤ 0).
    pub(super) w: Vec<f64>,
    /// Reads since the slot was (re)seeded.
    pub(super) age: Vec<u32>,
    /// Re-seeded or spawned (on probation until `PROBATION_READS` reads), not an initial one.
    pub(super) fresh: Vec<bool>,
    /// Re-seeded from the grid (a distance unrelated to the track), not spawned or initial.
    pub(super) reseeded: Vec<bool>,
    /// The last read's normalised squared innovation components: RSSI and phase.
    pub(super) nis_rssi: Vec<f64>,
    pub(super) nis_phase: Vec<f64>,
}

impl Slots {
    pub(super) fn new(n: usize) -> Slots {
        Slots {
            w: vec![0.0; n],
            age: vec![0; n],
            fresh: vec![false; n],
            reseeded: vec![false; n],
            nis_rssi: vec![0.0; n],
            nis_phase: vec![0.0; n],
        }
    }

    pub(super) fn len(&self) -> usize {
        self.w.len()
    }

    pub(super) fn is_empty(&self) -> bool {
        self.w.is_empty()
    }

    /// The fields a step's credit writes, each cut to the slots' count: indexed with one
    /// index, they need one bounds check between them.
    #[inline(always)]
    pub(super) fn credited_fields(&mut self) -> CreditedFields<'_> {
        let n = self.w.len();
        CreditedFields {
            w: &mut self.w[..n],
            age: &mut self.age[..n],
            nis_rssi: &mut self.nis_rssi[..n],
            nis_phase: &mut self.nis_phase[..n],
        }
    }

    /// Asks for slot i's fields ([`crate::prefetch`]).
    pub(super) fn prefetch(&self, i: usize) {
        use crate::prefetch::value;
        value(&self.w[i]);
        value(&self.age[i]);
        value(&self.fresh[i]);
        value(&self.reseeded[i]);
        value(&self.nis_rssi[i]);
        value(&self.nis_phase[i]);
    }

    /// Slot i starts a hypothesis: weight `w`, no reads yet, on probation if `fresh`.
    pub(super) fn start(&mut self, i: usize, w: f64, fresh: bool, reseeded: bool) {
        self.w[i] = w;
        self.age[i] = 0;
        self.fresh[i] = fresh;
        self.reseeded[i] = reseeded;
    }
}

/// What [`Credit`] writes of the slots ([`Slots::credited_fields`]).
pub(super) struct CreditedFields<'a> {
    w: &'a mut [f64],
    age: &'a mut [u32],
    nis_rssi: &'a mut [f64],
    nis_phase: &'a mut [f64],
}

/// `x` folded by `op` from `init` in four running folds, r_k taking every fourth value and
/// r₀ the last few, then (r₀ op r₁) op (r₂ op r₃): the operations do not wait one on the next,
/// as a one-by-one fold's 200 do in an all-live step. Below four values it is the fold.
#[inline(always)]
pub(super) fn fold_in_four(x: &[f64], init: f64, op: impl Fn(f64, f64) -> f64) -> f64 {
    let mut r = [init; 4];
    let mut chunks = x.chunks_exact(4);
    for c in &mut chunks {
        for k in 0..4 {
            r[k] = op(r[k], c[k]);
        }
    }
    for &w in chunks.remainder() {
        r[0] = op(r[0], w);
    }
    op(op(r[0], r[1]), op(r[2], r[3]))
}

/// The largest of `x` (−∞ if empty), NaN ignored as by `f64::max` ([`fold_in_four`]: a
/// maximum is exact, so any order gives the same value).
#[inline]
pub(super) fn largest(x: &[f64]) -> f64 {
    fold_in_four(x, f64::NEG_INFINITY, f64::max)
}

/// The sum of `x` ([`fold_in_four`]; with the agreement's likewise, the estimate took
/// 2,040-2,465 TSC ticks against 2,266-2,848 in alternated runs: benches/PERFORMANCE.md,
/// sixteenth round). Another order of additions than the fold's, so it can round differently
/// (within a few ulp of the total for the estimate's non-negative weights).
#[inline]
pub(super) fn sum_in_four(x: &[f64]) -> f64 {
    fold_in_four(x, 0.0, |a, b| a + b)
}

/// A step's bookkeeping for each slot stepped ([`super::HypothesisBank::step_hypotheses`]): its
/// weight (eqs. 12/20), innovation ring and age, or its end if it left the physical range.
pub(super) struct Credit<'a> {
    pub(super) slots: CreditedFields<'a>,
    pub(super) live: &'a mut LiveSet,
    pub(super) rings: &'a mut NisRings,
    pub(super) counters: &'a mut BankCounters,
    pub(super) floor: f64,
    pub(super) ceiling: f64,
    /// (ceiling − floor)², m²: a P_dd beyond it knows nothing any more.
    pub(super) span2: f64,
    /// The step's measurement dimension (2 with phase, 1 without).
    pub(super) dim: u8,
    /// Whether any slot survived, the largest weight, whether any was dropped.
    pub(super) any: bool,
    pub(super) wmax: f64,
    pub(super) dropped: bool,
}

impl Credit<'_> {
    /// Slot i's step gave innovation `inn` and a new state with distance `d_m` and P_dd
    /// `p_dd`.
    #[inline(always)]
    pub(super) fn take(&mut self, i: usize, inn: Innovation, d_m: f64, p_dd: f64) {
        // Outside the physical range, or knowing nothing any more.
        if d_m < self.floor || d_m > self.ceiling || p_dd > self.span2 {
            self.live.set(i, false);
            self.counters.out_of_range += 1;
            self.dropped = true;
            return;
        }
        let s = &mut self.slots;
        // Eqs. 12/20.
        s.w[i] -= 0.5 * inn.nis;
        debug_assert_eq!(inn.dim, self.dim, "one measurement dimension per step");
        self.rings.push(i, inn.nis);
        s.nis_rssi[i] = inn.nis_rssi;
        s.nis_phase[i] = inn.nis_phase;
        s.age[i] = s.age[i].saturating_add(1);
        self.any = true;
        self.wmax = self.wmax.max(s.w[i]);
    }
}

impl Credit<'_> {
    /// [`Credit::take`] for every slot of a bank stepped in place ([`crate::filter::Lanes::view`] of its
    /// states, every slot a lane), live or not, that the fast path handled: in passes over 64
    /// slots at a time without a branch per slot, which the compiler vectorises (in the AVX2
    /// build where `width` allows). The same results as `take` on each such live slot in slot
    /// order. Whether it left any live slot for the reference filter.
    pub(super) fn take_dense(&mut self, st: LanesView<'_>, width: Width) -> bool {
        // SAFETY: the CPU has AVX2 (checked when the width was set).
        #[cfg(target_arch = "x86_64")]
        if width != Width::Baseline {
            return unsafe { self.take_dense_avx2(st) };
        }
        let _ = width;
        self.take_dense_of(st)
    }

    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2")]
    unsafe fn take_dense_avx2(&mut self, st: LanesView<'_>) -> bool {
        self.take_dense_of(st)
    }

    #[inline(always)]
    fn take_dense_of(&mut self, st: LanesView<'_>) -> bool {
        let s = &mut self.slots;
        let n = s.w.len();
        let mut deferred = false;
        for k in 0..self.live.words() {
            let (base, end) = (64 * k, n.min(64 * k + 64));
            let m = (end - base).min(64);
            // This word's slots, each array cut to them: no bounds check in the loops.
            let (w, age) = (&mut s.w[base..][..m], &mut s.age[base..][..m]);
            let (last_r, last_p) = (&mut s.nis_rssi[base..][..m], &mut s.nis_phase[base..][..m]);
            let (d, pdd, done) = (
                &st.d[base..][..m],
                &st.pdd[base..][..m],
                &st.done[base..][..m],
            );
            let (nis, nis_r, nis_p) = (
                &st.nis[base..][..m],
                &st.nis_rssi[base..][..m],
                &st.nis_phase[base..][..m],
            );
            let live = self.live.word(k);
            // Which slots the fast path handled, which of those stayed in range (the
            // comparisons as `take`'s, so that a NaN compares as there), and which of them are
            // live: those are credited.
            let (mut handled, mut inside) = (0u64, 0u64);
            let mut credited = [false; 64];
            for b in 0..m {
                let out = (d[b] < self.floor) | (d[b] > self.ceiling) | (pdd[b] > self.span2);
                handled |= u64::from(done[b]) << b;
                inside |= u64::from(!out) << b;
                credited[b] = (live >> b & 1 == 1) & done[b] & !out;
            }
            let credit = live & handled & inside;
            let kill = live & handled & !inside;
            deferred |= live & !handled != 0;
            self.live.remove_word(k, kill);
            self.counters.out_of_range += u64::from(kill.count_ones());
            self.dropped |= kill != 0;
            self.any |= credit != 0;
            // Eqs. 12/20 and the rest of `take`: a slot not credited keeps its values (w − 0
            // is w, bit for bit; age + 0 is age). The credited weights, −∞ elsewhere, for the
            // largest.
            let ring = &mut self.rings.row_mut()[base..][..m];
            let mut weights = [f64::NEG_INFINITY; 64];
            for b in 0..m {
                let c = credited[b];
                w[b] -= if c { 0.5 * nis[b] } else { 0.0 };
                ring[b] = bit_select(c, nis[b], ring[b]);
                weights[b] = if c { w[b] } else { f64::NEG_INFINITY };
                last_r[b] = bit_select(c, nis_r[b], last_r[b]);
                last_p[b] = bit_select(c, nis_p[b], last_p[b]);
                age[b] = age[b].saturating_add(u32::from(c));
            }
            self.wmax = self.wmax.max(largest(&weights[..m]));
        }
        deferred
    }
}

/// `if c { a } else { b }` by a mask of bits. Stored back where `b` came from, a select of
/// `b` became a conditional store, which the compiler would not vectorise.
#[inline(always)]
pub(super) fn bit_select(c: bool, a: f64, b: f64) -> f64 {
    let mask = u64::from(c).wrapping_neg();
    f64::from_bits((a.to_bits() & mask) | (b.to_bits() & !mask))
}

/// The estimate's weights: each live slot's e^(w − w_max) ([`crate::filter::vmath::exp_weight`],
/// in the AVX2 build where `width` allows: the same bits in every build), in slot order, into
/// the front of `buf`; how many, w_max and their sum ([`sum_in_four`]). (The gathering, the
/// largest and the sum in an AVX2 build as well measured no faster: benches/PERFORMANCE.md,
/// seventeenth round.)
pub(super) fn live_weights(
    live: &LiveSet,
    w: &[f64],
    buf: &mut [f64],
    width: Width,
) -> (usize, f64, f64) {
    let hyps = live.gather(w, buf);
    let exps = &mut buf[..hyps];
    let wmax = largest(exps);
    crate::filter::soa::exp_weights(exps, wmax, width);
    (hyps, wmax, sum_in_four(exps))
}

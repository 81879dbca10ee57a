//! Which slots hold a live hypothesis: one bit per slot. The passes the bank makes at every
//! read (stepping, weights, selection, merging, the estimate) visit the live slots only, in
//! slot order, instead of testing all n_f slots: a typical bank at n_f = 200 has about 6 live,
//! and testing the rest cost more than the live ones' arithmetic (issue 6; `bench_cold`). A
//! bank with nearly every slot live is the other way round: its passes take every slot of a
//! 64-slot word at once, with the word's bits as a mask ([`LiveSet::word`]).

/// A set of slot indices below `n`, as bits.
#[derive(Debug, Clone, PartialEq, Eq)]
pub(super) struct LiveSet {
    words: Vec<u64>,
    n: usize,
}

impl LiveSet {
    /// All `n` slots dead.
    pub(super) fn new(n: usize) -> LiveSet {
        LiveSet {
            words: vec![0; n.div_ceil(64)],
            n,
        }
    }

    /// Asks for the set's words ([`crate::prefetch`]).
    pub(super) fn prefetch(&self) {
        crate::prefetch::value(self);
        crate::prefetch::value(&self.words[..]);
    }

    pub(super) fn contains(&self, i: usize) -> bool {
        i < self.n && self.words[i / 64] & (1 << (i % 64)) != 0
    }

    pub(super) fn set(&mut self, i: usize, live: bool) {
        assert!(i < self.n, "slot {i} of {}", self.n);
        let bit = 1u64 << (i % 64);
        if live {
            self.words[i / 64] |= bit;
        } else {
            self.words[i / 64] &= !bit;
        }
    }

    /// Slots 64k .. 64k + 63 as bits (bit b for slot 64k + b).
    #[inline(always)]
    pub(super) fn word(&self, k: usize) -> u64 {
        self.words[k]
    }

    /// Slots 64k + b dead for each bit b of `bits`.
    #[inline(always)]
    pub(super) fn remove_word(&mut self, k: usize, bits: u64) {
        self.words[k] &= !bits;
    }

    /// `src[i]` for each live slot i, in slot order, into the front of `dst`; how many. A word
    /// of live slots with none dead is one copy.
    #[inline(always)]
    pub(super) fn gather(&self, src: &[f64], dst: &mut [f64]) -> usize {
        let mut h = 0;
        for (k, &word) in self.words.iter().enumerate() {
            let base = 64 * k;
            let m = (self.n - base).min(64);
            let full = if m == 64 { u64::MAX } else { (1u64 << m) - 1 };
            if word == full {
                dst[h..h + m].copy_from_slice(&src[base..base + m]);
                h += m;
                continue;
            }
            let mut bits = word;
            while bits != 0 {
                dst[h] = src[base + bits.trailing_zeros() as usize];
                bits &= bits - 1;
                h += 1;
            }
        }
        h
    }

    /// How many 64-slot words the set has.
    pub(super) fn words(&self) -> usize {
        self.words.len()
    }

    /// Every slot live.
    pub(super) fn fill(&mut self) {
        self.words.fill(u64::MAX);
        if self.n % 64 != 0 {
            *self
                .words
                .last_mut()
                .expect("n > 0 when not a multiple of 64") = (1u64 << (self.n % 64)) - 1;
        }
    }

    pub(super) fn count(&self) -> usize {
        self.words.iter().map(|w| w.count_ones() as usize).sum()
    }

    /// The lowest dead slot.
    pub(super) fn first_dead(&self) -> Option<usize> {
        self.words
            .iter()
            .enumerate()
            .find(|(_, w)| **w != u64::MAX)
            .map(|(k, w)| k * 64 + w.trailing_ones() as usize)
            .filter(|&i| i < self.n)
    }

    /// The live slots in ascending order, as a cursor that does not borrow the set, so that a
    /// pass may kill the slot it is visiting: `while let Some(i) = c.next(&bank.live)`. A slot
    /// killed or revived later in the same 64-slot word is seen as it was when the cursor
    /// reached that word; the bank's passes only ever kill the slot they visit.
    pub(super) fn cursor(&self) -> Cursor {
        Cursor {
            word: 0,
            bits: self.words.first().copied().unwrap_or(0),
        }
    }

    /// The live slots in ascending order (a pass that changes nothing).
    pub(super) fn iter(&self) -> impl Iterator<Item = usize> + '_ {
        self.words.iter().enumerate().flat_map(|(k, &w)| {
            let mut bits = w;
            std::iter::from_fn(move || {
                (bits != 0).then(|| {
                    let b = bits.trailing_zeros() as usize;
                    bits &= bits - 1;
                    k * 64 + b
                })
            })
        })
    }
}

/// See [`LiveSet::cursor`].
#[derive(Debug, Clone, Copy)]
pub(super) struct Cursor {
    word: usize,
    bits: u64,
}

impl Cursor {
    pub(super) fn next(&mut self, set: &LiveSet) -> Option<usize> {
        while self.bits == 0 {
            self.word += 1;
            self.bits = *set.words.get(self.word)?;
        }
        let b = self.bits.trailing_zeros() as usize;
        self.bits &= self.bits - 1;
        Some(self.word * 64 + b)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    proptest! {
        /// Against a Vec<bool>: membership, count, the first dead slot, both iterations, and a
        /// cursor pass that kills what it visits.
        #[test]
        fn behaves_like_a_vec_of_bools(
            n in 1usize..300,
            ops in proptest::collection::vec((any::<usize>(), any::<bool>()), 0..400),
            fill_first in any::<bool>(),
        ) {
            let mut set = LiveSet::new(n);
            let mut model = vec![false; n];
            if fill_first {
                set.fill();
                model.fill(true);
            }
            for (i, live) in ops {
                set.set(i % n, live);
                model[i % n] = live;
            }
            let want: Vec<usize> = (0..n).filter(|&i| model[i]).collect();
            prop_assert_eq!(set.iter().collect::<Vec<_>>(), want.clone());
            prop_assert_eq!(set.count(), want.len());
            prop_assert_eq!(set.first_dead(), model.iter().position(|l| !l));
            for (i, &live) in model.iter().enumerate() {
                prop_assert_eq!(set.contains(i), live);
            }
            prop_assert!(!set.contains(n));
            let mut seen = Vec::new();
            let mut c = set.cursor();
            while let Some(i) = c.next(&set) {
                seen.push(i);
                set.set(i, false);
            }
            prop_assert_eq!(seen, want);
            prop_assert_eq!(set.count(), 0);
        }
    }

    #[test]
    fn fill_sets_exactly_n() {
        for n in [1, 63, 64, 65, 128, 200] {
            let mut s = LiveSet::new(n);
            s.fill();
            assert_eq!(s.count(), n);
            assert_eq!(s.first_dead(), None);
        }
    }
}

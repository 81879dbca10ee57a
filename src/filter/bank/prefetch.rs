//! What the bank's next step touches, asked for ahead of the read ([`crate::prefetch`]): the
//! bank's own fields, the live slots, their states and innovation rings, the lanes they are
//! stepped in, and the code of the kernel that steps them.

use super::{Bank, HypothesisBank, Read, ReadError};
use crate::filter::{Estimate, Filter};
use crate::prefetch;

impl<F: Filter> HypothesisBank<F> {
    /// Asks for what [`HypothesisBank::step`] touches at the next read, but for the model's
    /// channel (which depends on the read).
    pub fn prefetch(&self) {
        prefetch::value(self);
        self.live.prefetch();
        let n_live = self.live.count();
        let dense = self.steps_in_place(n_live);
        for i in self.live.iter() {
            self.slots.prefetch(i);
            self.rings.prefetch(i, i == self.selected);
            if !dense {
                self.states.prefetch_lane(i);
            }
        }
        // The estimate's weights.
        prefetch::first(&self.exps, n_live);
        // What the fast path steps: every slot in place, or the live ones side by side.
        let n = if dense {
            self.states.prefetch(self.slots.len());
            self.slots.len()
        } else {
            self.lanes.prefetch(n_live);
            n_live
        };
        prefetch::value(&self.chi2_bound[..]);
        if let Some(r) = self.recent.get(self.recent_next) {
            prefetch::value(r);
        }
        F::lanes_code(self.lanes.width(), n, self.phase_on).prefetch();
    }

    /// The functions a step runs through but for the kernel ([`crate::prefetch::HotCode`]).
    fn hot_functions(out: &mut Vec<usize>) {
        type Step<F> = fn(&mut HypothesisBank<F>, &Read) -> Result<Estimate, ReadError>;
        out.extend([
            HypothesisBank::<F>::step as Step<F> as usize,
            HypothesisBank::<F>::step_inner as Step<F> as usize,
            HypothesisBank::<F>::update_noise_scale as fn(&mut HypothesisBank<F>) as usize,
            HypothesisBank::<F>::window_ok as fn(&HypothesisBank<F>, usize) -> Option<bool>
                as usize,
            HypothesisBank::<F>::rebase_and_prune
                as fn(&mut HypothesisBank<F>, f64) -> Option<usize> as usize,
            HypothesisBank::<F>::select as fn(&HypothesisBank<F>, Option<usize>) -> usize as usize,
            HypothesisBank::<F>::merge_duplicates as fn(&mut HypothesisBank<F>) as usize,
            HypothesisBank::<F>::push_recent as fn(&mut HypothesisBank<F>, &Read) as usize,
        ]);
    }
}

impl Bank {
    /// See [`HypothesisBank::prefetch`].
    pub fn prefetch(&self) {
        match self {
            Bank::Ukf(b) => b.prefetch(),
            Bank::Ekf(b) => b.prefetch(),
        }
    }

    /// The functions a step of this bank runs through, but for the kernel, whose build and
    /// variant [`Bank::prefetch`] picks at each read ([`crate::prefetch::HotCode`]).
    pub fn hot_functions(&self, out: &mut Vec<usize>) {
        out.push(Bank::step as fn(&mut Bank, &Read) -> Result<Estimate, ReadError> as usize);
        let width = match self {
            Bank::Ukf(b) => {
                HypothesisBank::<crate::filter::Ukf>::hot_functions(out);
                b.states.width()
            }
            Bank::Ekf(b) => {
                HypothesisBank::<crate::filter::Ekf>::hot_functions(out);
                b.states.width()
            }
        };
        out.push(crate::filter::soa::exp_weights_entry(width));
    }
}

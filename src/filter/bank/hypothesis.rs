//! One hypothesis of the bank: a filter instance with its weight and the bookkeeping the bank's
//! tests look at (age, probation, its last normalised innovations).

use super::MAX_WINDOW;
use crate::filter::{Filter, Innovation};

/// A filter instance and what the bank knows of it.
#[derive(Debug, Clone)]
pub(super) struct Hypothesis<F> {
    pub(super) filter: F,
    /// Log-space weight w̄ (eqs. 12/20), relative to the leader (≤ 0).
    pub(super) log_w: f64,
    /// Reads since the hypothesis was (re)seeded.
    pub(super) age: u32,
    /// Re-seeded or spawned (on probation for its first reads), not an initial one.
    pub(super) fresh: bool,
    /// Re-seeded from the grid (a distance unrelated to the track), not spawned or initial.
    pub(super) reseeded: bool,
    /// The last read's normalised squared innovation components: RSSI and phase.
    pub(super) last_nis: [f64; 2],
    /// Its normalised innovations over the last reads, for the window test.
    pub(super) window: NisWindow,
}

impl<F: Filter> Hypothesis<F> {
    pub(super) fn new(filter: F, log_w: f64, fresh: bool, reseeded: bool) -> Hypothesis<F> {
        Hypothesis {
            filter,
            log_w,
            age: 0,
            fresh,
            reseeded,
            last_nis: [0.0; 2],
            window: NisWindow::default(),
        }
    }

    /// Distance (m) of the mean.
    pub(super) fn d_m(&self) -> f64 {
        self.filter.mean()[0]
    }

    /// Credits one step's innovation: the weight update −½(NIS + `ln_det_s`) (eqs. 12/20 with
    /// `ln_det_s` = 0) and the window.
    pub(super) fn credit(&mut self, inn: &Innovation, ln_det_s: f64) {
        self.log_w -= 0.5 * (inn.nis + ln_det_s);
        self.window.push(inn.nis, inn.dim);
        self.last_nis = [inn.nis_rssi, inn.nis_phase];
        self.age = self.age.saturating_add(1);
    }

    /// The sum of the last `n` normalised innovations (`n` ≤ its age and ≤ [`MAX_WINDOW`]),
    /// newest first, and of their measurement dimensions.
    pub(super) fn window_sum(&self, n: usize) -> (f64, usize) {
        debug_assert!(n <= self.age as usize);
        self.window.sum_last(n)
    }
}

/// The last [`MAX_WINDOW`] normalised innovations and their dimensions, a ring.
#[derive(Debug, Clone)]
pub(super) struct NisWindow {
    nis: [f64; MAX_WINDOW],
    dim: [u8; MAX_WINDOW],
    /// Where the next one goes.
    next: usize,
}

impl Default for NisWindow {
    fn default() -> Self {
        NisWindow {
            nis: [0.0; MAX_WINDOW],
            dim: [0; MAX_WINDOW],
            next: 0,
        }
    }
}

impl NisWindow {
    fn push(&mut self, nis: f64, dim: u8) {
        self.nis[self.next] = nis;
        self.dim[self.next] = dim;
        self.next = (self.next + 1) % MAX_WINDOW;
    }

    fn sum_last(&self, n: usize) -> (f64, usize) {
        let n = n.min(MAX_WINDOW);
        let (mut sum, mut k) = (0.0, 0usize);
        for j in 1..=n {
            let i = (self.next + MAX_WINDOW - j) % MAX_WINDOW;
            sum += self.nis[i];
            k += self.dim[i] as usize;
        }
        (sum, k)
    }
}

//! The estimates of a run, per pair, as `DIST` objects carry them: what `eval` scores and
//! `--plot` draws.

use crate::output::objects::{Dist, TrackState};

/// One `DIST`: the estimate after one accepted probe read, and the read.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DistPoint {
    /// Seconds on the run's clock.
    pub t_s: f64,
    pub d_m: f64,
    pub d_sd_m: f64,
    /// 0-based slot of the selected hypothesis.
    pub hyp: u32,
    pub state: TrackState,
    pub rssi_dbm: i32,
    /// Degrees as reported (0..180 on an M6e).
    pub phase_deg: i32,
    pub freq_khz: u32,
}

/// The estimates of one pair, in time order.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct PairSeries {
    pub name: String,
    pub points: Vec<DistPoint>,
}

/// Collects `DIST` objects into one series per pair (in order of first appearance).
#[derive(Debug, Clone, Default)]
pub struct Collector {
    pub pairs: Vec<PairSeries>,
}

impl Collector {
    pub fn push(&mut self, d: &Dist) {
        let i = match self.pairs.iter().position(|p| p.name == d.pair) {
            Some(i) => i,
            None => {
                self.pairs.push(PairSeries {
                    name: d.pair.clone(),
                    points: Vec::new(),
                });
                self.pairs.len() - 1
            }
        };
        self.pairs[i].points.push(DistPoint {
            t_s: d.t,
            d_m: d.d,
            d_sd_m: d.d_sd,
            hyp: d.hyp,
            state: d.state,
            rssi_dbm: d.rssi,
            phase_deg: d.phase,
            freq_khz: d.freq,
        });
    }

    pub fn series(&self, name: &str) -> Option<&PairSeries> {
        self.pairs.iter().find(|p| p.name == name)
    }
}

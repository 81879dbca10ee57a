//! When the module reads which tag, on which channel, and where its search cycles end.
//!
//! The module's continuous read (docs/protocol.md 5) is a sequence of search cycles of the start
//! command's length; at the end of each it sends the end-of-cycle frame (5.3) and the record
//! timestamps restart. Reads form one renewal process of all tags together: the interval to the
//! next read is the mean (1 / total rate) times `1 + jitter * u`, u uniform in [-1, 1), and the
//! tag is drawn with probability proportional to its rate. Reads that would fall in the few
//! milliseconds the module spends closing a cycle are not made. The channel follows the hop
//! table in order, `hop_dwell_ms` per channel.

use crate::sim::rng::{SimRng, Stream};
use crate::sim::scenario::Scenario;

/// Which tag of the scenario a read is of.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum TagRef {
    /// The probe of pair `i` (index into `Scenario::pairs`).
    Probe(usize),
    /// The target of pair `i`.
    Target(usize),
    /// Stray tag `i` (index into `Scenario::strays`).
    Stray(usize),
}

/// A read the module will make.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PlannedRead {
    /// True time of the read on the capture clock, µs.
    pub t_us: f64,
    pub tag: TagRef,
    /// Logical antenna (TX = RX port).
    pub antenna: u8,
    pub freq_khz: u32,
    /// The record's timestamp: ms since the start of its search cycle (docs/protocol.md 6.3).
    pub timestamp_ms: u32,
}

/// One step of the module's streaming, in time order.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Planned {
    Read(PlannedRead),
    /// The module closes a search cycle and sends the end-of-cycle frame at `t_us`.
    EndOfCycle {
        t_us: f64,
    },
}

/// The module stops making reads this long before a cycle's end (it closes the cycle), ms.
/// Real logs show the last timestamps of a 1000 ms cycle around 990 ms (docs/protocol.md 5.3).
pub const CYCLE_CLOSE_MS: f64 = 5.0;
/// After an end-of-cycle frame the next cycle starts within this range, ms.
pub const CYCLE_RESTART_MS: (f64, f64) = (1.0, 3.0);

/// The channel at `t_us`, hopping from `start_us` over the table in order.
pub fn channel_at(scenario: &Scenario, start_us: f64, t_us: f64) -> u32 {
    let r = &scenario.reader;
    let hop = ((t_us - start_us).max(0.0) / (r.hop_dwell_ms as f64 * 1000.0)) as usize;
    r.frequencies_khz[hop % r.frequencies_khz.len()]
}

/// The reads and cycle ends from the first cycle's start `start_us` (the start
/// acknowledgement) until `stop_us` (the module receives the stop command), in time order.
/// Nothing at or after `stop_us` is planned: the stop sequence sends its own last end of cycle.
pub fn plan(scenario: &Scenario, seed: u64, start_us: f64, stop_us: f64) -> Vec<Planned> {
    let mut rng = SimRng::new(seed, Stream::Schedule);
    // The tags and their rates, in a fixed order: pairs (probe, target), then strays.
    let mut tags: Vec<(TagRef, u8, f64)> = Vec::new();
    for (i, p) in scenario.pairs.iter().enumerate() {
        tags.push((TagRef::Probe(i), p.antenna, p.probe_rate_hz));
        if p.target_epc.is_some() && p.target_rate_hz > 0.0 {
            tags.push((TagRef::Target(i), p.antenna, p.target_rate_hz));
        }
    }
    for (i, s) in scenario.strays.iter().enumerate() {
        if s.rate_hz > 0.0 {
            tags.push((TagRef::Stray(i), s.antenna, s.rate_hz));
        }
    }
    let total_hz: f64 = tags.iter().map(|t| t.2).sum();
    let mean_us = 1e6 / total_hz;
    let jitter = scenario.host.rate_jitter;
    let cycle_us = scenario.reader.cycle_ms as f64 * 1000.0;

    let mut out = Vec::new();
    let mut cycle_start = start_us;
    let mut t = start_us + mean_us * (1.0 + jitter * (2.0 * rng.uniform() - 1.0)) / 2.0;
    while cycle_start < stop_us {
        let cycle_end = cycle_start + cycle_us;
        let last_read = cycle_end - CYCLE_CLOSE_MS * 1000.0;
        while t < last_read && t < stop_us {
            let pick = rng.uniform() * total_hz;
            let mut acc = 0.0;
            let mut chosen = tags[tags.len() - 1];
            for tag in &tags {
                acc += tag.2;
                if pick < acc {
                    chosen = *tag;
                    break;
                }
            }
            out.push(Planned::Read(PlannedRead {
                t_us: t,
                tag: chosen.0,
                antenna: chosen.1,
                freq_khz: channel_at(scenario, start_us, t),
                timestamp_ms: ((t - cycle_start) / 1000.0) as u32,
            }));
            t += mean_us * (1.0 + jitter * (2.0 * rng.uniform() - 1.0));
        }
        if cycle_end >= stop_us {
            break;
        }
        out.push(Planned::EndOfCycle { t_us: cycle_end });
        cycle_start = cycle_end + 1000.0 * rng.uniform_in(CYCLE_RESTART_MS.0, CYCLE_RESTART_MS.1);
        // Reads the module would have made while closing the cycle are skipped.
        t = t.max(cycle_start);
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    fn stationary() -> Scenario {
        Scenario::named("stationary").unwrap()
    }

    #[test]
    fn rates_cycles_and_timestamps() {
        let s = stationary();
        let (start, stop) = (50_000.0, 10_050_000.0);
        let p = plan(&s, 1, start, stop);
        let reads: Vec<&PlannedRead> = p
            .iter()
            .filter_map(|e| match e {
                Planned::Read(r) => Some(r),
                _ => None,
            })
            .collect();
        let cycles = p
            .iter()
            .filter(|e| matches!(e, Planned::EndOfCycle { .. }))
            .count();
        // 10 s of 1 s cycles: the 10th cycle ends at the stop, which sends its own.
        assert_eq!(cycles, 9);
        let probe = reads.iter().filter(|r| r.tag == TagRef::Probe(0)).count() as f64;
        // 150 probe reads/s minus ~0.6 % lost to cycle closes; binomial sd ~ 30.
        assert!((probe - 1491.0).abs() < 150.0, "{probe} probe reads");
        let target = reads.iter().filter(|r| r.tag == TagRef::Target(0)).count() as f64;
        assert!((target - 250.0).abs() < 60.0, "{target} target reads");
        // Times increase; timestamps stay inside a cycle and restart after each end of cycle.
        let mut last_t = 0.0;
        let mut last_ts = 0;
        let mut restarts = 0;
        for e in &p {
            match e {
                Planned::Read(r) => {
                    assert!(r.t_us > last_t && r.t_us < stop);
                    assert!(r.timestamp_ms < 1000 - CYCLE_CLOSE_MS as u32);
                    if r.timestamp_ms < last_ts {
                        restarts += 1;
                    }
                    last_ts = r.timestamp_ms;
                    last_t = r.t_us;
                }
                Planned::EndOfCycle { t_us } => {
                    assert!(*t_us > last_t);
                    last_t = *t_us;
                }
            }
        }
        assert_eq!(restarts, 9);
    }

    #[test]
    fn channels_hop_in_table_order() {
        let s = stationary();
        let start = 1000.0;
        let f = |ms: f64| channel_at(&s, start, start + ms * 1000.0);
        assert_eq!(f(0.0), 865_700);
        assert_eq!(f(199.9), 865_700);
        assert_eq!(f(200.0), 866_300);
        assert_eq!(f(650.0), 867_500);
        assert_eq!(f(800.0), 865_700);
        let p = plan(&s, 3, start, 2_000_000.0);
        for e in p {
            if let Planned::Read(r) = e {
                assert_eq!(r.freq_khz, channel_at(&s, start, r.t_us));
            }
        }
    }

    #[test]
    fn plan_depends_on_the_seed_only() {
        let s = stationary();
        assert_eq!(plan(&s, 5, 0.0, 3e6), plan(&s, 5, 0.0, 3e6));
        assert_ne!(plan(&s, 5, 0.0, 3e6), plan(&s, 6, 0.0, 3e6));
    }
}

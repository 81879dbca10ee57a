//! The pairs stage: each tag read is routed by EPC to its probe/target pair; one estimator bank
//! per pair (docs/architecture.md).
//!
//! Pure: time comes in with the reads (`TagRead::t_us`) and with [`Tracker::tick`]; nothing here
//! reads a clock. A pair whose probe is not seen for `stale_after_s` goes `stale` (a `PAIR`
//! object) and is re-initialised when the probe comes back: after a gap the old hypotheses say
//! nothing about where the target is now.
//!
//! Staleness is measured in the reader's time, not the host's: only the reader's own frames
//! (reads, end-of-cycle frames) move the clock, and [`Tracker::on_reader_attached`] restarts it
//! after the reader was away. A reader that is unplugged, reset or silent for a while does not
//! make the probe stale, so its filter state survives the outage; and a replay of a recording
//! decides exactly as the live run did.

use crate::config::{self, PairConfig};
use crate::filter::bank::{self, Bank, BankError, BankParams, BankState, Estimate, PhaseMode};
use crate::mercury::Epc;
use crate::model::{Model, ModelError, ModelParams};
use crate::reads::TagRead;

/// Everything one pair needs: who it is, and its model and filter parameters.
#[derive(Debug, Clone, PartialEq)]
pub struct PairSpec {
    pub name: String,
    pub probe_epc: Epc,
    pub target_epc: Option<Epc>,
    /// Only probe reads on this logical antenna count (the model assumes one antenna).
    pub antenna: Option<u8>,
    /// No probe read for this long, microseconds: the pair goes stale.
    pub stale_after_us: u64,
    pub model: ModelParams,
    pub filter: BankParams,
}

impl PairSpec {
    /// The pair as the configuration describes it (`[[pair]]`, `[pair.model]`, `[pair.filter]`).
    pub fn from_config(p: &PairConfig) -> PairSpec {
        let m = &p.model;
        let filter = p.filter.bank_params();
        let model = ModelParams {
            d0_m: m.d0_m,
            rssi0_dbm: m.rssi0_dbm,
            gamma0: m.gamma0,
            phi_gamma0_rad: m.phi_gamma0_rad,
            phi0_rad: m.phi0_rad,
            channel_phi0_rad: m.channel_phi0_rad.clone(),
            near_field: m.near_field.clone(),
            near_field_below_m: m.near_field_below_m,
            d_floor_m: filter.d_floor_m,
            fixed_beta_rad_per_m: None,
        };
        PairSpec {
            name: p.name.clone(),
            probe_epc: p.probe_epc,
            target_epc: p.target_epc,
            antenna: p.antenna,
            stale_after_us: (p.stale_after_s * 1e6).round() as u64,
            model,
            filter,
        }
    }
}

/// Why a pair could not be set up.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum TrackError {
    #[error("pair '{pair}': model: {error}")]
    Model { pair: String, error: ModelError },
    #[error("pair '{pair}': filter: {error}")]
    Filter { pair: String, error: BankError },
    #[error("pairs '{0}' and '{1}' have the same probe EPC")]
    SharedProbe(String, String),
}

/// What became of the reads, for the summary: `reads = probe + target + other`, and
/// `probe = accepted + rejected + wrong_antenna`.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct TrackCounters {
    pub reads: u64,
    /// Reads of a pair's probe tag.
    pub probe: u64,
    /// Probe reads the estimator accepted (one `DIST` each).
    pub accepted: u64,
    /// Probe reads the estimator refused (out of range, non-finite, no hypothesis left).
    pub rejected: u64,
    /// Probe reads on another antenna than the pair's.
    pub wrong_antenna: u64,
    /// Reads of a pair's target tag (not used by the estimate).
    pub target: u64,
    /// Reads of tags no pair knows.
    pub other: u64,
}

/// Per-pair figures for the summary.
#[derive(Debug, Clone, PartialEq)]
pub struct PairSummary {
    pub name: String,
    pub accepted: u64,
    pub rejected: u64,
    pub wrong_antenna: u64,
    pub resets: u64,
    pub last: Option<Estimate>,
    pub phase_used: bool,
}

/// A pair's tracking state (the `state` of `DIST` and `PAIR` objects).
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum TrackState {
    /// No hypothesis yet clearly best.
    Converging,
    Tracking,
    /// The selected hypothesis no longer explains the reads; the bank is recovering.
    Lost,
    /// No probe read for `stale_after_s` (PAIR objects only).
    Stale,
}

/// What the tracker tells the outputs.
#[derive(Debug, Clone, PartialEq)]
pub enum TrackEvent {
    /// A probe read the estimator accepted, and the estimate after it. `t_us` is the read's time
    /// clamped so that it never goes backwards within the pair.
    Dist {
        pair: usize,
        t_us: u64,
        read: TagRead,
        estimate: Estimate,
    },
    /// The pair changed state.
    Pair {
        pair: usize,
        t_us: u64,
        state: TrackState,
        reason: String,
    },
}

#[derive(Clone)]
struct PairTrack {
    spec: PairSpec,
    bank: Bank,
    /// Time of the last accepted read (DIST times never go backwards).
    last_t_us: Option<u64>,
    /// Time of the last probe read, accepted or not (staleness).
    last_seen_us: Option<u64>,
    stale: bool,
    /// The state last announced in a `PAIR` object.
    announced: Option<TrackState>,
    phase_announced: bool,
    accepted: u64,
    rejected: u64,
    wrong_antenna: u64,
    resets: u64,
}

/// EPC -> pair index, sorted by the EPC's bytes: every read is looked up here, and a binary
/// search over a handful of EPCs is simpler and cheaper than hashing one.
#[derive(Debug, Clone, Default)]
struct EpcIndex(Vec<(Epc, usize)>);

impl EpcIndex {
    fn find(&self, epc: &Epc) -> Result<usize, usize> {
        self.0
            .binary_search_by(|(e, _)| e.as_bytes().cmp(epc.as_bytes()))
    }

    fn get(&self, epc: &Epc) -> Option<usize> {
        self.find(epc).ok().map(|k| self.0[k].1)
    }

    /// Maps `epc` to `pair`, replacing an earlier mapping.
    fn insert(&mut self, epc: Epc, pair: usize) {
        match self.find(&epc) {
            Ok(k) => self.0[k].1 = pair,
            Err(k) => self.0.insert(k, (epc, pair)),
        }
    }
}

/// Routes reads to pairs and runs one bank per pair.
#[derive(Clone)]
pub struct Tracker {
    pairs: Vec<PairTrack>,
    probes: EpcIndex,
    targets: EpcIndex,
    counters: TrackCounters,
    /// Each pair as configured (before [`Tracker::set_phase_less`]), for
    /// [`Tracker::reconfigure`] to tell an unchanged pair.
    configured: Vec<PairSpec>,
    /// [`Tracker::set_phase_less`] was called: pairs added later run on RSSI alone too.
    phase_less: bool,
}

/// What [`Tracker::reconfigure`] did, by pair name.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct Reconfigured {
    pub added: Vec<String>,
    pub removed: Vec<String>,
    /// Same name, other parameters: started afresh.
    pub changed: Vec<String>,
    /// Unchanged: filter state and counters kept.
    pub kept: Vec<String>,
}

impl Reconfigured {
    /// Whether any pair was added, removed or changed.
    pub fn any(&self) -> bool {
        !(self.added.is_empty() && self.removed.is_empty() && self.changed.is_empty())
    }
}

impl Tracker {
    pub fn new(specs: Vec<PairSpec>) -> Result<Tracker, TrackError> {
        let configured = specs.clone();
        let mut pairs = Vec::with_capacity(specs.len());
        let mut probes = EpcIndex::default();
        let mut targets = EpcIndex::default();
        for (i, spec) in specs.into_iter().enumerate() {
            let model = Model::new(spec.model.clone()).map_err(|error| TrackError::Model {
                pair: spec.name.clone(),
                error,
            })?;
            let bank =
                Bank::new(model, spec.filter.clone()).map_err(|error| TrackError::Filter {
                    pair: spec.name.clone(),
                    error,
                })?;
            if let Some(j) = probes.get(&spec.probe_epc) {
                let other: &PairTrack = &pairs[j];
                return Err(TrackError::SharedProbe(other.spec.name.clone(), spec.name));
            }
            probes.insert(spec.probe_epc, i);
            if let Some(t) = spec.target_epc {
                targets.insert(t, i);
            }
            pairs.push(PairTrack {
                spec,
                bank,
                last_t_us: None,
                last_seen_us: None,
                stale: false,
                announced: None,
                phase_announced: false,
                accepted: 0,
                rejected: 0,
                wrong_antenna: 0,
                resets: 0,
            });
        }
        Ok(Tracker {
            pairs,
            probes,
            targets,
            counters: TrackCounters::default(),
            configured,
            phase_less: false,
        })
    }

    /// New pairs (a configuration reload): a pair whose name and parameters are unchanged
    /// keeps its filter state and counters; an added or changed one starts afresh; a removed
    /// one is dropped. On an error nothing changes.
    pub fn reconfigure(&mut self, specs: Vec<PairSpec>) -> Result<Reconfigured, TrackError> {
        let mut next = Tracker::new(specs)?;
        let mut old: Vec<Option<PairTrack>> = std::mem::take(&mut self.pairs)
            .into_iter()
            .map(Some)
            .collect();
        let mut done = Reconfigured::default();
        for (i, spec) in next.configured.iter().enumerate() {
            match self.configured.iter().position(|s| s.name == spec.name) {
                Some(j) if self.configured[j] == *spec => {
                    next.pairs[i] = old[j].take().expect("names are unique");
                    done.kept.push(spec.name.clone());
                }
                Some(_) => done.changed.push(spec.name.clone()),
                None => done.added.push(spec.name.clone()),
            }
        }
        done.removed = self
            .configured
            .iter()
            .filter(|s| !next.configured.iter().any(|n| n.name == s.name))
            .map(|s| s.name.clone())
            .collect();
        if self.phase_less {
            let fresh = |p: &&mut PairTrack| !done.kept.contains(&p.spec.name);
            for p in next.pairs.iter_mut().filter(fresh) {
                p.spec.filter.phase = PhaseMode::Off;
                let model = Model::new(p.spec.model.clone()).expect("validated in Tracker::new");
                p.bank = Bank::new(model, p.spec.filter.clone())
                    .expect("the same parameters with the phase off are valid");
                p.phase_announced = true;
            }
        }
        next.counters = self.counters;
        next.phase_less = self.phase_less;
        *self = next;
        Ok(done)
    }

    /// The pairs of a configuration.
    pub fn from_config(config: &config::Config) -> Result<Tracker, TrackError> {
        Tracker::new(config.pairs.iter().map(PairSpec::from_config).collect())
    }

    pub fn pair_name(&self, pair: usize) -> &str {
        &self.pairs[pair].spec.name
    }

    pub fn pair_count(&self) -> usize {
        self.pairs.len()
    }

    pub fn counters(&self) -> TrackCounters {
        self.counters
    }

    pub fn summaries(&self) -> Vec<PairSummary> {
        self.pairs
            .iter()
            .map(|p| PairSummary {
                name: p.spec.name.clone(),
                accepted: p.accepted,
                rejected: p.rejected,
                wrong_antenna: p.wrong_antenna,
                resets: p.resets,
                last: p.bank.last_estimate(),
                phase_used: p.bank.phase_used(),
            })
            .collect()
    }

    /// Runs every pair on RSSI alone from now on (the reader reports no phase: an M6e Nano).
    /// Banks restart, since what they learnt from the phase was junk.
    pub fn set_phase_less(&mut self, t_us: u64, reason: &str, sink: &mut dyn FnMut(TrackEvent)) {
        self.phase_less = true;
        for (i, p) in self.pairs.iter_mut().enumerate() {
            if p.spec.filter.phase == PhaseMode::Off {
                continue;
            }
            p.spec.filter.phase = PhaseMode::Off;
            let model = Model::new(p.spec.model.clone()).expect("validated in Tracker::new");
            p.bank = Bank::new(model, p.spec.filter.clone())
                .expect("the same parameters with the phase off are valid");
            p.phase_announced = true;
            p.announced = Some(TrackState::Converging);
            sink(TrackEvent::Pair {
                pair: i,
                t_us,
                state: TrackState::Converging,
                reason: format!("estimating from RSSI alone: {reason}"),
            });
        }
    }

    /// Time passes without probe reads: pairs whose probe has not been seen for `stale_after_s`
    /// go stale. Called before every read and at every end of a search cycle, with the reader's
    /// time.
    pub fn tick(&mut self, now_us: u64, sink: &mut dyn FnMut(TrackEvent)) {
        for (i, p) in self.pairs.iter_mut().enumerate() {
            let Some(seen) = p.last_seen_us else { continue };
            if !p.stale && now_us.saturating_sub(seen) >= p.spec.stale_after_us {
                p.stale = true;
                p.announced = Some(TrackState::Stale);
                sink(TrackEvent::Pair {
                    pair: i,
                    t_us: now_us,
                    state: TrackState::Stale,
                    reason: format!(
                        "no probe read for {:.1} s",
                        p.spec.stale_after_us as f64 * 1e-6
                    ),
                });
            }
        }
    }

    /// The reader (re)attached or rebooted at `t_us`: time without a reader is not time without
    /// the probe, so each pair's staleness clock restarts here.
    pub fn on_reader_attached(&mut self, t_us: u64) {
        for p in &mut self.pairs {
            if let Some(seen) = p.last_seen_us.as_mut() {
                *seen = (*seen).max(t_us);
            }
        }
    }

    /// One decoded tag read (any tag).
    pub fn on_read(&mut self, read: &TagRead, sink: &mut dyn FnMut(TrackEvent)) {
        self.counters.reads += 1;
        self.tick(read.t_us, sink);
        let Some(i) = self.probes.get(&read.epc) else {
            if self.targets.get(&read.epc).is_some() {
                self.counters.target += 1;
            } else {
                self.counters.other += 1;
            }
            return;
        };
        self.counters.probe += 1;
        let p = &mut self.pairs[i];
        if p.spec.antenna.is_some_and(|a| a != read.antenna) {
            p.wrong_antenna += 1;
            self.counters.wrong_antenna += 1;
            return;
        }
        p.last_seen_us = Some(read.t_us);
        if p.stale {
            p.stale = false;
            p.bank.reset();
            p.resets += 1;
            p.last_t_us = None;
            p.announced = Some(TrackState::Converging);
            sink(TrackEvent::Pair {
                pair: i,
                t_us: read.t_us,
                state: TrackState::Converging,
                reason: "probe seen again: re-initialised".to_string(),
            });
        }
        // DIST times never go backwards within a pair (docs/interfaces.md `t`).
        let t_us = p.last_t_us.map_or(read.t_us, |last| read.t_us.max(last));
        let bank_read = bank::ProbeRead {
            t_s: t_us as f64 * 1e-6,
            rssi_dbm: f64::from(read.rssi_dbm),
            phase_deg: f64::from(read.phase_deg),
            freq_khz: read.freq_khz,
        };
        match p.bank.step(&bank_read) {
            Ok(estimate) => {
                p.accepted += 1;
                self.counters.accepted += 1;
                p.last_t_us = Some(t_us);
                if !estimate.phase_used && !p.phase_announced {
                    p.phase_announced = true;
                    sink(TrackEvent::Pair {
                        pair: i,
                        t_us,
                        state: track_state(estimate.state),
                        reason: "the probe's phase never changes (a reader without phase, \
                                 e.g. an M6e Nano): estimating from RSSI alone"
                            .to_string(),
                    });
                }
                let state = track_state(estimate.state);
                if p.announced != Some(state) {
                    let reason = match (p.announced, state) {
                        (None, _) => "first probe read",
                        (_, TrackState::Tracking) => "one hypothesis explains the reads",
                        (_, TrackState::Lost) => {
                            "the selected hypothesis no longer explains the reads: re-seeding"
                        }
                        _ => "no hypothesis clearly best",
                    };
                    p.announced = Some(state);
                    sink(TrackEvent::Pair {
                        pair: i,
                        t_us,
                        state,
                        reason: reason.to_string(),
                    });
                }
                sink(TrackEvent::Dist {
                    pair: i,
                    t_us,
                    read: *read,
                    estimate,
                });
            }
            Err(e) => {
                p.rejected += 1;
                self.counters.rejected += 1;
                tracing::debug!(pair = %p.spec.name, "read refused: {e}");
            }
        }
    }
}

/// The pair's state as the bank reports it.
pub fn track_state(s: BankState) -> TrackState {
    match s {
        BankState::Converging => TrackState::Converging,
        BankState::Tracking => TrackState::Tracking,
        BankState::Lost => TrackState::Lost,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::reads::ReadSource;

    const PROBE: &str = "E28011700000020A0B0C0D01";
    const TARGET: &str = "E28011700000020A0B0C0D02";

    fn spec() -> PairSpec {
        PairSpec {
            name: "gripper".into(),
            probe_epc: PROBE.parse().unwrap(),
            target_epc: Some(TARGET.parse().unwrap()),
            antenna: Some(1),
            stale_after_us: 2_000_000,
            model: ModelParams::default(),
            filter: BankParams::default(),
        }
    }

    fn read(epc: &str, t_us: u64, d_m: f64, ant: u8) -> TagRead {
        let model = Model::new(ModelParams::default()).unwrap();
        let p = model.predict(d_m, 867_500);
        TagRead {
            t_us,
            epc: epc.parse().unwrap(),
            antenna: ant,
            antenna_byte: ant << 4 | ant,
            rssi_dbm: p.rssi_dbm.round() as i8,
            phase_deg: (p.phase_rad.to_degrees().round() as u16) % 180,
            freq_khz: 867_500,
            timestamp_ms: 0,
            source: ReadSource::Stream,
        }
    }

    fn collect(tracker: &mut Tracker, reads: &[TagRead]) -> Vec<TrackEvent> {
        let mut events = Vec::new();
        for r in reads {
            tracker.on_read(r, &mut |e| events.push(e));
        }
        events
    }

    proptest::proptest! {
        /// The sorted index answers as a map does, for EPCs of any length, in any order,
        /// inserted again or not (prefixes of one another included: short EPCs of few values).
        #[test]
        fn the_epc_index_answers_as_a_hash_map_does(
            ops in proptest::collection::vec(
                (proptest::collection::vec(0u8..3, 0..4), 0usize..10, proptest::bool::ANY),
                0..60,
            )
        ) {
            let mut index = EpcIndex::default();
            let mut want = std::collections::HashMap::new();
            for (bytes, pair, insert) in ops {
                let epc = Epc::from_slice(&bytes).unwrap();
                if insert {
                    index.insert(epc, pair);
                    want.insert(bytes.clone(), pair);
                }
                proptest::prop_assert_eq!(index.get(&epc), want.get(&bytes).copied());
            }
            for (bytes, pair) in &want {
                proptest::prop_assert_eq!(index.get(&Epc::from_slice(bytes).unwrap()), Some(*pair));
            }
        }
    }

    /// A reload keeps an unchanged pair's state (its reads so far), starts a changed one
    /// afresh, adds and drops pairs, and changes nothing when the new pairs are refused.
    #[test]
    fn reconfigure_keeps_unchanged_pairs_and_restarts_changed_ones() {
        let other = |name: &str, probe: &str| PairSpec {
            name: name.into(),
            probe_epc: probe.parse().unwrap(),
            target_epc: None,
            ..spec()
        };
        let mut t = Tracker::new(vec![spec(), other("b", "AA01")]).unwrap();
        let reads: Vec<_> = (0..20).map(|i| read(PROBE, i * 10_000, 0.1, 1)).collect();
        collect(&mut t, &reads);
        collect(&mut t, &[read("AA01", 300_000, 0.1, 1)]);
        let accepted = |t: &Tracker, name: &str| {
            t.summaries()
                .into_iter()
                .find(|p| p.name == name)
                .map(|p| p.accepted)
        };
        assert_eq!(accepted(&t, "gripper"), Some(20));
        let mut changed_b = other("b", "AA01");
        changed_b.stale_after_us = 5_000_000;
        let done = t
            .reconfigure(vec![changed_b.clone(), other("c", "AA02"), spec()])
            .unwrap();
        assert_eq!(done.kept, vec!["gripper".to_string()]);
        assert_eq!(done.changed, vec!["b".to_string()]);
        assert_eq!(done.added, vec!["c".to_string()]);
        assert!(done.removed.is_empty() && done.any());
        assert_eq!(accepted(&t, "gripper"), Some(20), "state kept");
        assert_eq!(accepted(&t, "b"), Some(0), "started afresh");
        // Routing follows the new order: the kept pair's next read still gives its DIST.
        let events = collect(&mut t, &[read(PROBE, 400_000, 0.1, 1)]);
        assert!(events.iter().any(
            |e| matches!(e, TrackEvent::Dist { pair, .. } if t.pair_name(*pair) == "gripper")
        ));
        assert_eq!(t.counters().reads, 22, "counters carry over");
        // Refused (a shared probe): nothing changes.
        assert!(t.reconfigure(vec![spec(), other("x", PROBE)]).is_err());
        assert_eq!(t.pair_count(), 3);
        let done = t.reconfigure(vec![spec()]).unwrap();
        assert_eq!(done.removed, vec!["b".to_string(), "c".to_string()]);
        assert_eq!(accepted(&t, "gripper"), Some(21));
        assert!(!t.reconfigure(vec![spec()]).unwrap().any());
    }

    #[test]
    fn routes_by_epc_and_antenna_and_counts_everything() {
        let mut t = Tracker::new(vec![spec()]).unwrap();
        let reads = [
            read(PROBE, 0, 0.1, 1),
            read(TARGET, 10_000, 0.1, 1),
            read("AABB", 20_000, 0.1, 1),
            read(PROBE, 30_000, 0.1, 2),
            read(PROBE, 40_000, 0.1, 1),
        ];
        let events = collect(&mut t, &reads);
        let dists = events
            .iter()
            .filter(|e| matches!(e, TrackEvent::Dist { .. }))
            .count();
        assert_eq!(dists, 2);
        let c = t.counters();
        assert_eq!((c.reads, c.probe, c.target, c.other), (5, 3, 1, 1));
        assert_eq!((c.accepted, c.wrong_antenna, c.rejected), (2, 1, 0));
        assert_eq!(c.reads, c.probe + c.target + c.other);
        assert_eq!(c.probe, c.accepted + c.rejected + c.wrong_antenna);
    }

    #[test]
    fn dist_times_never_go_backwards() {
        let mut t = Tracker::new(vec![spec()]).unwrap();
        let events = collect(
            &mut t,
            &[
                read(PROBE, 1_000_000, 0.1, 1),
                read(PROBE, 900_000, 0.1, 1),
                read(PROBE, 1_100_000, 0.1, 1),
            ],
        );
        let times: Vec<u64> = events
            .iter()
            .filter_map(|e| match e {
                TrackEvent::Dist { t_us, .. } => Some(*t_us),
                _ => None,
            })
            .collect();
        assert_eq!(times, vec![1_000_000, 1_000_000, 1_100_000]);
    }

    #[test]
    fn stale_after_silence_then_reinitialised() {
        let mut t = Tracker::new(vec![spec()]).unwrap();
        let mut events = collect(&mut t, &[read(PROBE, 0, 0.1, 1)]);
        t.tick(1_999_999, &mut |e| events.push(e));
        assert!(!events.iter().any(|e| matches!(
            e,
            TrackEvent::Pair {
                state: TrackState::Stale,
                ..
            }
        )));
        t.tick(2_000_000, &mut |e| events.push(e));
        t.tick(3_000_000, &mut |e| events.push(e));
        let stale = events
            .iter()
            .filter(|e| {
                matches!(
                    e,
                    TrackEvent::Pair {
                        state: TrackState::Stale,
                        ..
                    }
                )
            })
            .count();
        assert_eq!(stale, 1, "stale is announced once");
        events.extend(collect(&mut t, &[read(PROBE, 3_500_000, 0.1, 1)]));
        assert!(events.iter().any(|e| matches!(
            e,
            TrackEvent::Pair { state: TrackState::Converging, reason, .. } if reason.contains("re-initialised")
        )));
        assert_eq!(t.summaries()[0].resets, 1);
    }

    #[test]
    fn two_pairs_cannot_share_a_probe() {
        let mut b = spec();
        b.name = "other".into();
        assert!(matches!(
            Tracker::new(vec![spec(), b]),
            Err(TrackError::SharedProbe(..))
        ));
    }

    #[test]
    fn a_dist_event_carries_the_read_and_the_estimate() {
        let mut t = Tracker::new(vec![spec()]).unwrap();
        let r = read(PROBE, 1_500_000, 0.1, 1);
        let events = collect(&mut t, &[r]);
        let Some(TrackEvent::Dist {
            pair,
            t_us,
            read: got,
            estimate,
        }) = events.iter().find(|e| matches!(e, TrackEvent::Dist { .. }))
        else {
            panic!("no DIST in {events:?}")
        };
        assert_eq!((*pair, *t_us), (0, 1_500_000));
        assert_eq!(*got, r);
        assert_eq!(estimate.t_s, 1.5);
        assert!(estimate.d_m > 0.0 && estimate.conf > 0.0);
        assert_eq!(t.pair_name(0), "gripper");
    }
}

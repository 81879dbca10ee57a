//! From reads to output objects: the part of the data flow that replay and the live daemon
//! share. Each [`ReadEvent`] of the reads stage goes to the tracker and becomes the objects of
//! docs/interfaces.md (`READ`, `DIST`, `PAIR`, `STATUS`).
//!
//! Pure: no I/O, no clocks. The caller says where objects go.

use crate::mercury::responses::VersionInfo;
use crate::mercury::status::Status as StatusWord;
use crate::output::objects::{self, Object, Read};
use crate::reads::{ReadEvent, TagRead};
use crate::track::{track_state, TrackCounters, TrackEvent, Tracker};

/// What the pipeline counted, beside the tracker's own counters.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct PipelineCounters {
    pub dists: u64,
    pub pair_objects: u64,
    pub status_objects: u64,
    /// End-of-cycle statuses not sent again: the same condition as the cycle before.
    pub status_repeats: u64,
    pub bad_records: u64,
}

#[derive(Clone)]
pub struct Pipeline {
    tracker: Tracker,
    /// Emit a `READ` per tag read (`--reads`, or a socket client asked for them).
    pub reads: bool,
    /// Wall clock at `t = 0`, microseconds since the epoch, if known (the `time` field).
    pub started_unix_us: Option<i64>,
    counters: PipelineCounters,
    /// Reused buffer for the tracker's events.
    scratch: Vec<TrackEvent>,
    /// The "no phase" `STATUS` was sent.
    phase_less_announced: bool,
    /// The status of the last end-of-cycle frame, if not 0x0400: a condition that lasts is
    /// reported once, not once per search cycle.
    cycle_status: Option<StatusWord>,
    /// The tracker's objects are written here and lent to `out`: a `DIST` reuses the last
    /// one's strings, so that a read allocates nothing once warm.
    object: Object,
}

impl Pipeline {
    pub fn new(tracker: Tracker, reads: bool, started_unix_us: Option<i64>) -> Pipeline {
        Pipeline {
            tracker,
            reads,
            started_unix_us,
            counters: PipelineCounters::default(),
            scratch: Vec::with_capacity(4),
            phase_less_announced: false,
            cycle_status: None,
            object: Object::Dist(objects::Dist::blank()),
        }
    }

    pub fn tracker(&self) -> &Tracker {
        &self.tracker
    }

    /// The pairs stage, to reconfigure its pairs (a configuration reload).
    pub fn tracker_mut(&mut self) -> &mut Tracker {
        &mut self.tracker
    }

    pub fn counters(&self) -> PipelineCounters {
        self.counters
    }

    pub fn track_counters(&self) -> TrackCounters {
        self.tracker.counters()
    }

    /// One event of the reads stage; every object it yields goes to `out`, in order.
    pub fn on_event(&mut self, event: &ReadEvent, out: &mut dyn FnMut(&Object)) {
        match event {
            ReadEvent::Read(read) => self.on_read(read, out),
            // The host is (re)connecting: the time it was away from the reader is not time
            // without the probe (src/track.rs).
            ReadEvent::HostProbe { t_us } => self.tracker.on_reader_attached(*t_us),
            ReadEvent::CycleEnd { t_us } => {
                self.cycle_status = None;
                self.tick(*t_us, out);
            }
            ReadEvent::Status { t_us, status } => {
                if self.cycle_status == Some(*status) {
                    self.counters.status_repeats += 1;
                } else {
                    self.cycle_status = Some(*status);
                    self.counters.status_objects += 1;
                    out(&Object::Status(status_object(*t_us, *status)));
                }
                self.tick(*t_us, out);
            }
            ReadEvent::BadRecord { t_us, error } => {
                self.counters.bad_records += 1;
                tracing::warn!(
                    "t={:.6} s: tag record skipped: {error}",
                    *t_us as f64 * 1e-6
                );
            }
            ReadEvent::Boot { t_us, version } => {
                tracing::info!(
                    "t={:.6} s: the module booted: {} firmware {}",
                    *t_us as f64 * 1e-6,
                    version.model().name(),
                    version.firmware_string()
                );
                self.on_version(*t_us, version, out);
            }
            // The host's probe at (re)connect was answered.
            ReadEvent::Version { t_us, version } => self.on_version(*t_us, version, out),
            ReadEvent::StreamStarted { .. }
            | ReadEvent::StreamStopped { .. }
            | ReadEvent::Temperature { .. } => {}
        }
    }

    /// The module said what it is (version reply or boot frame). One that reports no phase
    /// (an M6e Nano) gets a `STATUS` saying so, once, and every pair runs on RSSI alone. Decided
    /// here, from the bytes, so that a replay of a recording does what the live run did.
    /// Either way the reader is (back) here: its staleness clock restarts, and a status of a
    /// cycle before the reset is not the condition of the next one.
    fn on_version(&mut self, t_us: u64, version: &VersionInfo, out: &mut dyn FnMut(&Object)) {
        self.tracker.on_reader_attached(t_us);
        self.cycle_status = None;
        let model = version.model();
        if model.reports_phase() || self.phase_less_announced {
            return;
        }
        self.phase_less_announced = true;
        let reason = format!(
            "the {} (model 0x{:02X}) reports no phase",
            model.name(),
            version.hardware[0]
        );
        self.counters.status_objects += 1;
        out(&Object::Status(phase_less_status(t_us, &reason)));
        let mut events = std::mem::take(&mut self.scratch);
        self.tracker
            .set_phase_less(t_us, &reason, &mut |e| events.push(e));
        self.emit_all(&mut events, out);
    }

    /// The reader's time moved without a read (an end of cycle): staleness.
    fn tick(&mut self, now_us: u64, out: &mut dyn FnMut(&Object)) {
        let mut events = std::mem::take(&mut self.scratch);
        self.tracker.tick(now_us, &mut |e| events.push(e));
        self.emit_all(&mut events, out);
    }

    fn on_read(&mut self, read: &TagRead, out: &mut dyn FnMut(&Object)) {
        if self.reads {
            out(&Object::Read(Read::from_tag_read(
                read,
                self.started_unix_us,
            )));
        }
        let mut events = std::mem::take(&mut self.scratch);
        self.tracker.on_read(read, &mut |e| events.push(e));
        self.emit_all(&mut events, out);
    }

    /// Emits and drains `events`, then keeps the buffer for the next call (no allocation per
    /// read once it has grown).
    fn emit_all(&mut self, events: &mut Vec<TrackEvent>, out: &mut dyn FnMut(&Object)) {
        for e in events.drain(..) {
            match e {
                TrackEvent::Dist { .. } => self.counters.dists += 1,
                TrackEvent::Pair { .. } => self.counters.pair_objects += 1,
            }
            write_track_object(&self.tracker, &e, self.started_unix_us, &mut self.object);
            out(&self.object);
        }
        self.scratch = std::mem::take(events);
    }
}

/// The output object of a tracker event, written into `slot`; `started_unix_us` is the wall clock
/// at `t = 0`, if known. A `DIST` written over a `DIST` keeps its strings' buffers (the
/// pair's name, the time), so that the read path allocates nothing.
pub fn write_track_object(
    tracker: &Tracker,
    event: &TrackEvent,
    started_unix_us: Option<i64>,
    slot: &mut Object,
) {
    match event {
        TrackEvent::Dist {
            pair,
            t_us,
            read,
            estimate: e,
        } => {
            if !matches!(slot, Object::Dist(_)) {
                *slot = Object::Dist(objects::Dist::blank());
            }
            let Object::Dist(d) = slot else {
                unreachable!("made a DIST above")
            };
            d.pair.clear();
            d.pair.push_str(tracker.pair_name(*pair));
            match started_unix_us {
                Some(s) => {
                    objects::write_rfc3339_micros(s, *t_us, d.time.get_or_insert_with(String::new))
                }
                None => d.time = None,
            }
            d.t = objects::seconds(*t_us);
            d.d = round6(e.d_m);
            d.d_sd = round6(e.d_sd_m);
            d.v = round6(e.v_mps);
            d.v_sd = round6(e.v_sd_mps);
            d.state = track_state(e.state);
            d.hyp = e.hyp;
            d.hyps = e.hyps;
            d.conf = round6(e.conf);
            d.rssi = i32::from(read.rssi_dbm);
            d.phase = i32::from(read.phase_deg);
            d.freq = read.freq_khz;
            d.ant = read.antenna;
        }
        TrackEvent::Pair {
            pair,
            t_us,
            state,
            reason,
        } => {
            *slot = Object::Pair(objects::Pair {
                pair: tracker.pair_name(*pair).to_string(),
                t: objects::seconds(*t_us),
                state: *state,
                reason: reason.clone(),
            })
        }
    }
}

/// Micrometres and micro-units are far below what the estimate knows; keep the JSON short.
fn round6(x: f64) -> f64 {
    (x * 1e6).round() / 1e6
}

/// The `STATUS` object saying the pairs run on RSSI alone. A host-side condition, not a status
/// word: `code` 0.
pub fn phase_less_status(t_us: u64, reason: &str) -> objects::Status {
    objects::Status {
        t: objects::seconds(t_us),
        code: 0,
        name: "no phase".into(),
        message: format!("{reason}: every pair is estimated from RSSI alone"),
    }
}

/// The `STATUS` object of a status word the reader reported in the stream.
pub fn status_object(t_us: u64, status: StatusWord) -> objects::Status {
    let name = status
        .name()
        .map(str::to_string)
        .unwrap_or_else(|| format!("status 0x{:04X}", status.0));
    let message = match status.0 {
        0x0504 => "the module is over its temperature limit and throttles reading: cool it or \
                   lower the read power or duty cycle"
            .to_string(),
        0x0505 => "high return loss: check the antenna cable and connector".to_string(),
        0x0503 => "antenna not connected: check the configured antenna ports".to_string(),
        _ => format!(
            "the reader reported 0x{:04X} ({name}) at the end of a search cycle",
            status.0
        ),
    };
    objects::Status {
        t: objects::seconds(t_us),
        code: u32::from(status.0),
        name,
        message,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::track::PairSpec;

    fn pipeline() -> Pipeline {
        let spec = PairSpec {
            name: "gripper".into(),
            probe_epc: "E28011700000020A0B0C0D01".parse().unwrap(),
            target_epc: None,
            antenna: None,
            stale_after_us: 2_000_000,
            model: crate::model::ModelParams::default(),
            filter: crate::filter::bank::BankParams::default(),
        };
        Pipeline::new(Tracker::new(vec![spec]).unwrap(), false, None)
    }

    fn nano() -> VersionInfo {
        let mut v = crate::sim::stream::SIM_VERSION;
        v.hardware = [0x30, 0x00, 0x00, 0x02];
        v
    }

    fn run(p: &mut Pipeline, events: &[ReadEvent]) -> Vec<Object> {
        let mut out = Vec::new();
        for e in events {
            p.on_event(e, &mut |o| out.push(o.clone()));
        }
        out
    }

    #[test]
    fn a_nano_is_announced_once_and_its_pairs_go_phase_less() {
        let mut p = pipeline();
        let version = ReadEvent::Version {
            t_us: 10,
            version: nano(),
        };
        let boot = ReadEvent::Boot {
            t_us: 20,
            version: nano(),
        };
        let out = run(&mut p, &[version, boot]);
        let statuses: Vec<_> = out
            .iter()
            .filter_map(|o| match o {
                Object::Status(s) => Some(s),
                _ => None,
            })
            .collect();
        assert_eq!(statuses.len(), 1, "{out:?}");
        assert_eq!(
            (statuses[0].code, statuses[0].name.as_str()),
            (0, "no phase")
        );
        assert!(out
            .iter()
            .any(|o| matches!(o, Object::Pair(p) if p.reason.contains("RSSI alone"))));
    }

    #[test]
    fn an_m6e_is_not_phase_less_and_cycle_statuses_become_status_objects() {
        let mut p = pipeline();
        let out = run(
            &mut p,
            &[
                ReadEvent::Version {
                    t_us: 10,
                    version: crate::sim::stream::SIM_VERSION,
                },
                ReadEvent::Status {
                    t_us: 2_500_000,
                    status: StatusWord(0x0504),
                },
            ],
        );
        assert_eq!(out.len(), 1, "{out:?}");
        let Object::Status(s) = &out[0] else {
            panic!("{out:?}")
        };
        assert_eq!((s.t, s.code), (2.5, 1284));
        assert_eq!(s.name, "temperature exceeds limits");
        assert_eq!(p.counters().status_objects, 1);
    }

    fn probe_read(t_us: u64) -> ReadEvent {
        let model = crate::model::Model::new(crate::model::ModelParams::default()).unwrap();
        let m = model.predict(0.08, 867_500);
        ReadEvent::Read(TagRead {
            t_us,
            epc: "E28011700000020A0B0C0D01".parse().unwrap(),
            antenna: 1,
            antenna_byte: 0x11,
            rssi_dbm: m.rssi_dbm.round() as i8,
            phase_deg: (m.phase_rad.to_degrees().round() as u16) % 180,
            freq_khz: 867_500,
            timestamp_ms: 0,
            source: crate::reads::ReadSource::Stream,
        })
    }

    fn pair_states(out: &[Object]) -> Vec<(f64, String)> {
        out.iter()
            .filter_map(|o| match o {
                Object::Pair(p) => Some((p.t, format!("{:?}", p.state))),
                _ => None,
            })
            .collect()
    }

    fn resets(out: &[Object]) -> usize {
        out.iter()
            .filter(|o| matches!(o, Object::Pair(p) if p.reason.contains("re-initialised")))
            .count()
    }

    /// Probe reads every 100 ms from `from_s` for `n` reads, with a cycle end after each.
    fn reading(from_us: u64, n: u64) -> Vec<ReadEvent> {
        (0..n)
            .flat_map(|i| {
                let t = from_us + i * 100_000;
                [probe_read(t), ReadEvent::CycleEnd { t_us: t + 50_000 }]
            })
            .collect()
    }

    #[test]
    fn the_probe_goes_stale_when_cycles_go_on_without_it() {
        let mut p = pipeline();
        let mut events = reading(0, 20);
        // The reader keeps cycling, the probe is gone: stale at the first cycle end 2 s after
        // its last read (1.9 s), not before.
        events.extend((1..=30).map(|i| ReadEvent::CycleEnd {
            t_us: 1_900_000 + i * 100_000,
        }));
        events.extend(reading(5_000_000, 3));
        let out = run(&mut p, &events);
        let states = pair_states(&out);
        let stale: Vec<_> = states.iter().filter(|(_, s)| s == "Stale").collect();
        assert_eq!(stale.len(), 1, "{states:?}");
        assert_eq!(stale[0].0, 3.9);
        assert_eq!(resets(&out), 1, "re-initialised when it came back");
    }

    #[test]
    fn a_reader_outage_does_not_make_the_probe_stale() {
        // Reads until 1.9 s, then nothing from the reader (unplugged, silent or reset) for
        // 8 s, then the host's probe is answered and the probe is read again: the filter goes
        // on (no stale, no reset), as long as the probe comes back within stale_after_s of the
        // reader's return.
        for back in [
            // A module left streaming: its reads come before any answer to the probe.
            ReadEvent::HostProbe { t_us: 10_000_000 },
            ReadEvent::Version {
                t_us: 10_000_000,
                version: crate::sim::stream::SIM_VERSION,
            },
            ReadEvent::Boot {
                t_us: 10_000_000,
                version: crate::sim::stream::SIM_VERSION,
            },
        ] {
            let mut p = pipeline();
            let mut events = reading(0, 20);
            events.push(back);
            events.push(ReadEvent::StreamStarted { t_us: 10_500_000 });
            events.extend(reading(11_000_000, 20));
            let out = run(&mut p, &events);
            let states = pair_states(&out);
            assert!(states.iter().all(|(_, s)| s != "Stale"), "{states:?}");
            assert_eq!(resets(&out), 0);
        }
        // Control: without the reader's return in between, the same gap is staleness.
        let mut p = pipeline();
        let mut events = reading(0, 20);
        events.extend(reading(11_000_000, 20));
        assert_eq!(resets(&run(&mut p, &events)), 1);
    }

    #[test]
    fn a_lasting_status_is_reported_once_until_it_clears() {
        let mut p = pipeline();
        let hot = |t_us| ReadEvent::Status {
            t_us,
            status: StatusWord(0x0504),
        };
        let out = run(
            &mut p,
            &[
                hot(1_000_000),
                hot(2_000_000),
                hot(3_000_000),
                ReadEvent::Status {
                    t_us: 4_000_000,
                    status: StatusWord(0x0505),
                },
                ReadEvent::CycleEnd { t_us: 5_000_000 },
                hot(6_000_000),
            ],
        );
        let codes: Vec<_> = out
            .iter()
            .filter_map(|o| match o {
                Object::Status(s) => Some((s.t, s.code)),
                _ => None,
            })
            .collect();
        assert_eq!(codes, [(1.0, 0x0504), (4.0, 0x0505), (6.0, 0x0504)]);
        assert_eq!(p.counters().status_objects, 3);
        assert_eq!(p.counters().status_repeats, 2);
    }

    #[test]
    fn a_dist_object_carries_the_pair_the_read_and_the_estimate() {
        let mut p = pipeline();
        p.started_unix_us = Some(0);
        let event = probe_read(1_500_000);
        let ReadEvent::Read(read) = event else {
            unreachable!("probe_read makes a tag read")
        };
        let out = run(&mut p, &[event]);
        let dist = out
            .iter()
            .find(|o| matches!(o, Object::Dist(_)))
            .expect("a DIST");
        let json = dist.to_json();
        assert!(json.starts_with(
            r#"{"class":"DIST","pair":"gripper","t":1.5,"time":"1970-01-01T00:00:01.500000Z","d":"#
        ), "{json}");
        for key in [
            "\"d_sd\":",
            "\"v\":",
            "\"v_sd\":",
            "\"state\":",
            "\"hyp\":",
            "\"hyps\":",
            "\"conf\":",
            &format!("\"rssi\":{}", read.rssi_dbm),
            &format!("\"phase\":{}", read.phase_deg),
            "\"freq\":867500",
            "\"ant\":1",
        ] {
            assert!(json.contains(key), "{key} missing in {json}");
        }
    }
}

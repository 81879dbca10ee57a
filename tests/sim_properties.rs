//! Properties of the simulator over random settings: whatever the rates, channels, cycle
//! length, chunking and baud rate, the capture decodes (through the daemon's replay) to exactly
//! the reads the simulator says it sent, with one end of cycle per cycle and no CRC error.

use m6e_track::reads::ReadEvent;
use m6e_track::replay::{replay, ReplayOptions};
use m6e_track::sim::scenario::Scenario;
use m6e_track::sim::simulate;
use m6e_track::sim::trajectory::Trajectory;
use proptest::prelude::*;

#[derive(Debug, Clone)]
struct Settings {
    probe_hz: f64,
    target_hz: f64,
    strays: usize,
    channels: Vec<u32>,
    hop_ms: u32,
    cycle_ms: u16,
    latency: (u32, u32),
    read_max: usize,
    baud: u32,
    jitter: f64,
    duration_s: f64,
    seed: u64,
}

fn settings() -> impl Strategy<Value = Settings> {
    (
        (20.0..120.0f64, 0.0..30.0f64, 0..=2usize),
        prop::collection::vec(865_600u32..=867_600, 1..6),
        (1u32..500, 50u16..1500),
        (0u32..3000, 0u32..10_000, 1usize..300),
        prop::sample::select(vec![115_200u32, 230_400, 460_800, 921_600]),
        (0.0..0.95f64, 0.5..3.0f64, any::<u64>()),
    )
        .prop_map(
            |((p, t, s), channels, (hop, cycle), (lo, extra, max), baud, (j, d, seed))| Settings {
                probe_hz: p,
                target_hz: t,
                strays: s,
                channels,
                hop_ms: hop,
                cycle_ms: cycle,
                latency: (lo, lo + extra),
                read_max: max,
                baud,
                jitter: j,
                duration_s: d,
                seed,
            },
        )
}

fn scenario(s: &Settings) -> Scenario {
    let mut sc = Scenario::named("forward").unwrap();
    let p = &mut sc.pairs[0];
    p.trajectory = Trajectory::starting_at(0.0, 0.05)
        .move_to(0.05 + 0.02 * s.duration_s, 0.02)
        .build()
        .unwrap();
    p.probe_rate_hz = s.probe_hz;
    p.target_rate_hz = s.target_hz;
    sc.strays.truncate(s.strays);
    sc.reader.frequencies_khz = s.channels.clone();
    sc.reader.hop_dwell_ms = s.hop_ms;
    sc.reader.cycle_ms = s.cycle_ms;
    sc.reader.baud = s.baud;
    sc.host.read_latency_us = s.latency;
    sc.host.read_max_bytes = s.read_max;
    sc.host.rate_jitter = s.jitter;
    sc
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 256, ..ProptestConfig::default() })]

    #[test]
    fn any_settings_decode_to_the_reads_sent(s in settings()) {
        let sc = scenario(&s);
        sc.validate().unwrap();
        let sim = simulate(&sc, s.seed).unwrap();
        let mut reader = m6e_track::capture::CaptureReader::new(&sim.capture[..]).unwrap();
        let mut reads = Vec::new();
        let summary = replay(&mut reader, ReplayOptions::default(), &mut |ev| {
            if let ReadEvent::Read(r) = ev {
                reads.push(r);
            }
        })
        .unwrap();
        let c = sim.session.counts;
        prop_assert_eq!(summary.rx.crc_errors, 0);
        prop_assert_eq!(summary.rx.skipped_bytes, 0);
        prop_assert_eq!(summary.rx.frames, c.module_frames);
        prop_assert_eq!(summary.reads.end_of_cycles, c.end_of_cycle_frames);
        prop_assert_eq!(reads.len(), sim.session.reads.len());
        for (got, sent) in reads.iter().zip(&sim.session.reads) {
            prop_assert_eq!(got.epc, sent.epc);
            prop_assert_eq!(got.rssi_dbm, sent.rssi_dbm);
            prop_assert_eq!(got.phase_deg, sent.phase_deg);
            prop_assert_eq!(got.freq_khz, sent.freq_khz);
            prop_assert!(s.channels.contains(&got.freq_khz));
            prop_assert!(got.phase_deg < 180);
            prop_assert!(sent.timestamp_ms < s.cycle_ms as u32);
        }
        // Records: time-ordered, none empty, none over the read() limit.
        prop_assert_eq!(sim.session.records.iter().filter(|r| r.dir == 1)
            .map(|r| r.bytes.len() as u64).sum::<u64>(), c.module_bytes);
        prop_assert!(sim.session.records.windows(2).all(|w| w[0].t_us <= w[1].t_us));
        prop_assert!(sim.session.records.iter().all(|r| !r.bytes.is_empty()));
        prop_assert!(sim.session.records.iter().filter(|r| r.dir == 1)
            .all(|r| r.bytes.len() <= s.read_max));
    }
}

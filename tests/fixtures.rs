//! The committed fixtures are exactly what the simulator makes, and they decode to exactly what
//! the simulator says it put on the wire.
//!
//! `M6E_REGENERATE_FIXTURES=1 cargo test --test fixtures` rewrites them (then review the diff).

use std::path::PathBuf;

use clap::Parser;
use m6e_track::capture::{CaptureReader, Dir};
use m6e_track::mercury::stream::StreamMessage;
use m6e_track::mercury::{Decoder, Direction, Frame};
use m6e_track::sim::fixtures::{Fixture, FIXTURES};
use m6e_track::sim::options::SimulateArgs;
use m6e_track::sim::schedule::TagRef;
use m6e_track::sim::{simulate, truth_path, Simulation};

#[derive(Parser)]
struct Cmd {
    #[command(flatten)]
    args: SimulateArgs,
}

fn fixtures_dir() -> PathBuf {
    PathBuf::from(concat!(env!("CARGO_MANIFEST_DIR"), "/fixtures"))
}

/// Simulates a fixture through the same option parsing as `m6e-track simulate`.
fn regenerate(f: &Fixture) -> (SimulateArgs, Simulation) {
    let out = fixtures_dir().join(f.file);
    let mut argv = vec!["simulate".to_string()];
    argv.extend(f.args.iter().map(|s| s.to_string()));
    argv.extend(["--out".to_string(), out.display().to_string()]);
    let args = Cmd::try_parse_from(argv)
        .expect("fixture options parse")
        .args;
    let scenario = args.scenario().expect("fixture scenario valid");
    let sim = simulate(&scenario, args.seed).expect("fixture simulates");
    (args, sim)
}

#[test]
fn fixtures_are_byte_identical_to_a_fresh_simulation() {
    let rewrite = std::env::var_os("M6E_REGENERATE_FIXTURES").is_some();
    let mut stale = Vec::new();
    for f in FIXTURES {
        let (args, sim) = regenerate(f);
        if rewrite {
            m6e_track::sim::write_files(&sim, &args.out).unwrap();
            continue;
        }
        let capture = std::fs::read(&args.out)
            .unwrap_or_else(|e| panic!("{}: {e}; regenerate with: {}", f.file, f.command()));
        let truth = std::fs::read_to_string(truth_path(&args.out)).unwrap_or_default();
        if capture != sim.capture || truth != sim.truth_csv {
            stale.push(format!(
                "{} differs from a fresh simulation ({} vs {} bytes); if the change is intended: {}",
                f.file,
                capture.len(),
                sim.capture.len(),
                f.command()
            ));
        }
    }
    assert!(stale.is_empty(), "{}", stale.join("\n"));
}

#[test]
fn fixtures_readme_gives_every_command() {
    let readme = std::fs::read_to_string(fixtures_dir().join("README.md")).unwrap();
    for f in FIXTURES {
        assert!(
            readme.contains(&f.command()),
            "fixtures/README.md lacks: {}",
            f.command()
        );
    }
}

/// A decoded tag read, in the fields the simulator controls.
#[derive(Debug, Clone, PartialEq)]
struct Decoded {
    epc: String,
    rssi: i8,
    phase: u16,
    freq: u32,
    antenna: u8,
    timestamp_ms: u32,
}

/// Reads a fixture file with the library's capture reader and decodes the module's bytes.
struct Decode {
    reads: Vec<Decoded>,
    frames: u64,
    crc_errors: u64,
    end_of_cycles: u64,
    start_acks: u64,
    stop_acks: u64,
    bad_records: u64,
    host_records: u64,
}

fn decode_file(path: &std::path::Path) -> Decode {
    let file = std::fs::File::open(path).unwrap();
    let mut reader = CaptureReader::new(std::io::BufReader::new(file)).unwrap();
    let mut dec = Decoder::new(Direction::ModuleToHost);
    let mut d = Decode {
        reads: Vec::new(),
        frames: 0,
        crc_errors: 0,
        end_of_cycles: 0,
        start_acks: 0,
        stop_acks: 0,
        bad_records: 0,
        host_records: 0,
    };
    let handle = |f: Frame<'_>, d: &mut Decode| match StreamMessage::parse(&f) {
        Ok(StreamMessage::Tag(t)) => {
            let r = t.record;
            d.reads.push(Decoded {
                epc: r.epc.to_hex(),
                rssi: r.rssi_dbm.unwrap(),
                phase: r.phase_deg.unwrap(),
                freq: r.freq_khz.unwrap(),
                antenna: r.antenna.unwrap(),
                timestamp_ms: r.timestamp_ms.unwrap(),
            });
        }
        Ok(StreamMessage::EndOfCycle(_)) => d.end_of_cycles += 1,
        Ok(StreamMessage::StartAck { .. }) => d.start_acks += 1,
        Ok(StreamMessage::StopAck { .. }) => d.stop_acks += 1,
        Ok(_) => {}
        Err(_) => d.bad_records += 1,
    };
    while let Some(rec) = reader.next_record().unwrap() {
        if rec.dir == Dir::HostToReader {
            d.host_records += 1;
            continue;
        }
        dec.feed(&rec.bytes);
        while let Some(f) = dec.next_frame() {
            handle(f, &mut d);
        }
    }
    assert!(
        reader.damage().is_none(),
        "{}: {:?}",
        path.display(),
        reader.damage()
    );
    dec.finish();
    let s = dec.stats();
    d.frames = s.frames;
    d.crc_errors = s.crc_errors;
    d
}

#[test]
fn fixtures_decode_to_what_the_simulator_sent() {
    for f in FIXTURES {
        let (args, sim) = regenerate(f);
        let d = decode_file(&args.out);
        let c = sim.session.counts;
        let emitted: Vec<Decoded> = sim
            .session
            .reads
            .iter()
            .map(|r| Decoded {
                epc: r.epc.to_hex(),
                rssi: r.rssi_dbm,
                phase: r.phase_deg,
                freq: r.freq_khz,
                antenna: r.antenna_byte,
                timestamp_ms: r.timestamp_ms,
            })
            .collect();
        assert_eq!(d.start_acks, 1, "{}", f.file);
        assert_eq!(d.stop_acks, 1, "{}", f.file);
        assert_eq!(d.host_records, c.host_frames, "{}", f.file);
        if c.corruption.total() == 0 {
            assert_eq!(d.crc_errors, 0, "{}", f.file);
            assert_eq!(d.bad_records, 0, "{}", f.file);
            assert_eq!(d.frames, c.module_frames, "{}", f.file);
            assert_eq!(d.end_of_cycles, c.end_of_cycle_frames, "{}", f.file);
            assert_eq!(d.reads.len(), emitted.len(), "{}", f.file);
            assert_eq!(d.reads, emitted, "{}", f.file);
        } else {
            // Every decoded read is one the simulator sent, in order (a bad frame is dropped,
            // never turned into a read), and every frame corruption did not touch survives.
            assert!(d.crc_errors > 0, "{}", f.file);
            let mut it = emitted.iter();
            for r in &d.reads {
                assert!(
                    it.any(|e| e == r),
                    "{}: decoded read not sent: {r:?}",
                    f.file
                );
            }
            let intact = sim.session.reads.iter().filter(|r| !r.corrupted).count();
            assert!(
                d.reads.len() >= intact,
                "{}: {} reads decoded, {intact} frames were intact",
                f.file,
                d.reads.len()
            );
            assert!(d.reads.len() < emitted.len(), "{}", f.file);
        }
        // The probe's reads: its EPC, its pair's antenna, RSSI within rounding plus 5 sd of the
        // noise-free model.
        let sigma = args.sigma_rssi.unwrap_or(0.5);
        for (i, p) in sim.session.reads.iter().enumerate() {
            if let TagRef::Probe(k) = p.tag {
                let pair = &args.scenario().unwrap().pairs[k];
                assert_eq!(emitted[i].epc, pair.probe_epc.to_hex());
                assert_eq!(p.antenna_byte, pair.antenna * 0x11);
                let err = (p.rssi_dbm as f64 - p.model_rssi_dbm).abs();
                assert!(err <= 0.5 + 5.0 * sigma, "{}: RSSI off by {err} dB", f.file);
                assert!(p.phase_deg < 180);
            }
        }
    }
}

/// Through the daemon's own replay path (`--replay`): the reads come out in order with the
/// values sent, and their reconstructed times (cycle start on the host clock + the record's ms
/// offset) sit within the link's latency of the true read times.
#[test]
fn fixtures_replay_with_times_near_the_truth() {
    use m6e_track::reads::ReadEvent;
    use m6e_track::replay::{replay_file, ReplayOptions};
    for f in FIXTURES {
        let (args, sim) = regenerate(f);
        let mut reads = Vec::new();
        let (header, summary) = replay_file(&args.out, ReplayOptions::default(), &mut |ev| {
            if let ReadEvent::Read(r) = ev {
                reads.push(r)
            }
        })
        .unwrap();
        assert_eq!(header.source.as_deref(), Some("simulator"), "{}", f.file);
        assert!(header.problem.is_none(), "{}: {:?}", f.file, header.problem);
        let c = sim.session.counts;
        assert_eq!(summary.reads.stop_acks, 1, "{}", f.file);
        if c.corruption.total() > 0 {
            assert!(summary.rx.crc_errors > 0 && summary.rx.skipped_bytes > 0);
            continue;
        }
        assert_eq!(summary.rx.frames, c.module_frames, "{}", f.file);
        assert_eq!(summary.tx.frames, c.host_frames, "{}", f.file);
        assert_eq!(summary.rx.crc_errors, 0, "{}", f.file);
        assert_eq!(
            summary.reads.end_of_cycles, c.end_of_cycle_frames,
            "{}",
            f.file
        );
        assert_eq!(reads.len(), sim.session.reads.len(), "{}", f.file);
        let (mut lo_us, mut hi_us, mut sum_us) = (f64::MAX, f64::MIN, 0.0);
        for (got, sent) in reads.iter().zip(&sim.session.reads) {
            assert_eq!(got.epc, sent.epc);
            assert_eq!(got.rssi_dbm, sent.rssi_dbm);
            assert_eq!(got.phase_deg, sent.phase_deg);
            assert_eq!(got.freq_khz, sent.freq_khz);
            assert_eq!(got.antenna_byte, sent.antenna_byte);
            // Reconstructed minus true: the end-of-cycle frame's trip to the host (UART, queue
            // and read() latency up to 8 ms) minus the module's 1-3 ms cycle restart and the
            // timestamp's truncation to whole ms.
            let dt = got.t_us as f64 - sent.t_us;
            assert!(
                (-4_500.0..20_000.0).contains(&dt),
                "{}: read time off by {dt} µs",
                f.file
            );
            lo_us = lo_us.min(dt);
            hi_us = hi_us.max(dt);
            sum_us += dt;
        }
        eprintln!(
            "{}: reconstructed - true read time: min {:.0} µs, mean {:.0} µs, max {:.0} µs",
            f.file,
            lo_us,
            sum_us / reads.len() as f64,
            hi_us
        );
    }
}

/// The `[config]` in each fixture's header is a valid configuration (the daemon's own loader)
/// naming the pairs the simulator played.
#[test]
fn fixture_headers_carry_a_valid_config_with_the_pairs() {
    use m6e_track::config::{load_from, Source};
    for f in FIXTURES {
        let (args, sim) = regenerate(f);
        let scenario = args.scenario().unwrap();
        // No --config, a system file that does not exist: the header's [config] is used.
        let loaded = load_from(
            None,
            Some((f.file, &sim.header)),
            std::path::Path::new("/nonexistent"),
        )
        .unwrap_or_else(|e| panic!("{}: {e}", f.file));
        assert_eq!(loaded.source, Source::CaptureHeader(f.file.to_string()));
        assert!(loaded.warning.is_none(), "{}: {:?}", f.file, loaded.warning);
        let cfg = loaded.config;
        assert_eq!(cfg.reader.region.as_deref(), Some("EU3"), "{}", f.file);
        assert_eq!(cfg.reader.frequencies_khz, scenario.reader.frequencies_khz);
        assert_eq!(cfg.reader.antennas, scenario.reader.antennas);
        assert_eq!(cfg.pairs.len(), scenario.pairs.len());
        for (c, p) in cfg.pairs.iter().zip(&scenario.pairs) {
            assert_eq!(c.name, p.name);
            assert_eq!(c.probe_epc, p.probe_epc);
            assert_eq!(c.target_epc, p.target_epc);
            assert_eq!(c.antenna, Some(p.antenna));
        }
    }
}

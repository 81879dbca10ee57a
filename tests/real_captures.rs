//! Real M6e Nano captures (../shared/captures): `--replay FILE --reads` must print exactly the
//! reads of each capture's expected.json, in order, and the totals must match. The captures are
//! third-party data kept outside the repository; without them these tests say so and pass.

use std::path::{Path, PathBuf};

use assert_cmd::Command;
use m6e_track::reads::{ReadEvent, ReadSource};
use m6e_track::replay::{replay_file, ReplayOptions};
use serde_json::Value;

const CAPTURES: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/../shared/captures");

fn captures() -> Option<Vec<(PathBuf, Value)>> {
    let dir = Path::new(CAPTURES);
    let Ok(entries) = std::fs::read_dir(dir) else {
        eprintln!("SKIP: no real captures at {CAPTURES} (they live outside the repository)");
        return None;
    };
    let mut v: Vec<(PathBuf, Value)> = entries
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.extension().is_some_and(|x| x == "bin"))
        .map(|p| {
            let exp = p.with_extension("expected.json");
            let text =
                std::fs::read_to_string(&exp).unwrap_or_else(|e| panic!("{}: {e}", exp.display()));
            (
                p,
                serde_json::from_str(&text).expect("expected.json is JSON"),
            )
        })
        .collect();
    v.sort_by(|a, b| a.0.cmp(&b.0));
    assert!(!v.is_empty(), "{CAPTURES} holds no .bin captures");
    Some(v)
}

/// The logical antenna READ prints: TX port (high nibble, 0 = 16) of the raw TX/RX byte.
fn tx_port(raw: u64) -> u64 {
    match raw >> 4 {
        0 => 16,
        p => p,
    }
}

#[test]
fn replay_reads_through_the_binary_match_expected_json() {
    let Some(caps) = captures() else { return };
    let mut total = 0;
    for (path, exp) in &caps {
        let name = path.file_name().unwrap().to_string_lossy();
        let out = Command::cargo_bin("m6e-track")
            .unwrap()
            .arg("--replay")
            .arg(path)
            .arg("--reads")
            .output()
            .unwrap();
        assert!(out.status.success(), "{name}: exit {:?}", out.status);
        let stdout = String::from_utf8(out.stdout).unwrap();
        let objects: Vec<Value> = stdout
            .lines()
            .map(|l| serde_json::from_str(l).unwrap_or_else(|e| panic!("{name}: {l}: {e}")))
            .collect();
        // All of these are M6e Nano captures: the version reply makes the daemon say, once,
        // that the module reports no phase; everything else on stdout is a READ.
        let (got, others): (Vec<Value>, Vec<Value>) =
            objects.into_iter().partition(|o| o["class"] == "READ");
        assert!(others.len() <= 1, "{name}: {others:?}");
        for o in &others {
            assert_eq!(o["class"], "STATUS", "{name}");
            assert_eq!(o["name"], "no phase", "{name}");
        }
        let want = exp["reads"].as_array().unwrap();
        assert_eq!(got.len(), want.len(), "{name}: number of READ objects");
        for (i, (g, w)) in got.iter().zip(want).enumerate() {
            assert_eq!(g["class"], "READ", "{name} #{i}");
            assert_eq!(g["epc"], w["epc"], "{name} #{i} epc");
            assert_eq!(g["rssi"], w["rssi"], "{name} #{i} rssi");
            assert_eq!(g["phase"], w["phase"], "{name} #{i} phase");
            assert_eq!(g["freq"], w["freq_khz"], "{name} #{i} freq");
            assert_eq!(
                g["ant"].as_u64(),
                Some(tx_port(w["antenna"].as_u64().unwrap())),
                "{name} #{i} ant"
            );
            assert!(g["t"].as_f64().is_some(), "{name} #{i} t");
        }
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert!(
            stderr.contains(&format!("reads {}", want.len())),
            "{name}: summary on stderr: {stderr}"
        );
        eprintln!("{name}: {} reads", got.len());
        total += got.len();
    }
    eprintln!("{} captures, {total} reads", caps.len());
}

#[test]
fn replay_totals_and_sources_match_expected_json() {
    let Some(caps) = captures() else { return };
    for (path, exp) in &caps {
        let name = path.file_name().unwrap().to_string_lossy();
        let mut reads = Vec::new();
        let mut bad = 0;
        let (_, s) = replay_file(path, ReplayOptions::default(), &mut |e| match e {
            ReadEvent::Read(r) => reads.push(r),
            ReadEvent::BadRecord { .. } => bad += 1,
            _ => {}
        })
        .unwrap();
        let t = &exp["totals"];
        let n = |k: &str| {
            t[k].as_u64()
                .unwrap_or_else(|| panic!("{name}: totals.{k}"))
        };
        assert_eq!(s.rx.frames, n("frames_rx"), "{name}: rx frames");
        assert_eq!(s.tx.frames, n("frames_tx"), "{name}: tx frames");
        assert_eq!(s.rx.crc_errors + s.tx.crc_errors, n("crc_errors"), "{name}");
        assert_eq!(s.rx.skipped_bytes, 0, "{name}: a real capture has no junk");
        assert_eq!(bad, n("decode_errors"), "{name}: bad records");
        assert_eq!(s.reads.stream_reads, n("stream_tag_reads"), "{name}");
        assert_eq!(s.reads.buffer_reads, n("buffer_tag_reads"), "{name}");
        assert_eq!(s.reads.start_acks, n("start_acks"), "{name}");
        assert_eq!(s.reads.stop_acks, n("stop_acks"), "{name}");
        assert_eq!(s.reads.stats_frames, n("stats_frames"), "{name}");
        assert_eq!(s.records, n("records"), "{name}: records");
        assert!(s.damage.is_none(), "{name}: {:?}", s.damage);
        // Our end-of-cycle count is every 0x22 frame with a non-zero status (docs/interfaces.md); the
        // expected count excludes synchronous "no tags" replies, so ours is at least as large.
        assert!(s.reads.end_of_cycles >= n("end_of_cycle_frames"), "{name}");
        let want = exp["reads"].as_array().unwrap();
        for (i, (g, w)) in reads.iter().zip(want).enumerate() {
            let src = if g.source == ReadSource::Stream {
                "stream"
            } else {
                "buffer"
            };
            assert_eq!(src, w["source"], "{name} #{i}");
            assert_eq!(u64::from(g.antenna_byte), w["antenna"].as_u64().unwrap());
            assert_eq!(
                u64::from(g.timestamp_ms),
                w["timestamp_ms"].as_u64().unwrap()
            );
            // Reconstructed times against the time the frame arrived (expected `t_us`): a
            // streamed read lies within host-stamp jitter of its frame (wrong cycle starts
            // would put it up to a cycle, 1 s, off); a buffer read precedes its 0x29 reply by
            // less than the 0x22 command's time-out plus the exchange.
            let frame_us = w["t_us"].as_i64().unwrap();
            let dt_ms = (g.t_us as i64 - frame_us) as f64 / 1e3;
            match g.source {
                ReadSource::Stream => assert!(dt_ms.abs() < 100.0, "{name} #{i}: {dt_ms} ms"),
                ReadSource::Buffer => {
                    assert!((-1500.0..0.0).contains(&dt_ms), "{name} #{i}: {dt_ms} ms")
                }
            }
        }
        eprintln!(
            "{name}: frames {} (rx {} / tx {}), crc errors {}, reads {} (stream {}, buffer {})",
            s.rx.frames + s.tx.frames,
            s.rx.frames,
            s.tx.frames,
            s.rx.crc_errors + s.tx.crc_errors,
            reads.len(),
            s.reads.stream_reads,
            s.reads.buffer_reads
        );
    }
}

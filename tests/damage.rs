//! Damaged bytes (issue 5 item 2): a fixture's module -> host bytes with 0.1 %, 1 % and 5 % of
//! bytes flipped, inserted or deleted at random (`sim::corrupt`, which keeps the map from each
//! original byte to where it landed), replayed through the decoder and the reads stage.
//!
//! Asserted for every rate:
//! * every frame the damage did not touch is decoded, at its place, unless a false frame (garbage
//!   whose 16-bit CRC happens to pass) overlaps it: the one loss no decoder can avoid
//!   (tests/proptests.rs states the same exception); such losses are counted and reported;
//! * no damaged frame turns into a read: every read that comes out is one the clean capture has
//!   (same EPC, antenna, RSSI, phase, frequency, record time stamp);
//! * nothing panics, and the summary counts CRC errors and skipped bytes (the library's and the
//!   binary's `--replay` summary line agree).
//!
//! `scripts/damage.sh` prints the table for several seeds and fixtures (the ignored test below).

use std::collections::HashMap;
use std::io::Cursor;
use std::process::Command;

use m6e_track::capture::{CaptureReader, CaptureWriter, Dir, Record};
use m6e_track::mercury::frame::Direction;
use m6e_track::mercury::{Decoder, DecoderStats};
use m6e_track::reads::{ReadEvent, ReadPipeline, TagRead};
use m6e_track::sim::corrupt::{corrupt_mapped, CorruptionCounts};
use m6e_track::sim::rng::{SimRng, Stream};

const RATES: [f64; 3] = [0.001, 0.01, 0.05];
/// A read with its frame's time instead of cycle start + offset is off by the host's read
/// latency (the fixtures' `read()` latency is at most 8 ms) plus the time the decoder holds an
/// intact frame behind a false start whose LEN it must wait out (up to 255 bytes: a few chunks,
/// tens of ms); a lost cycle start used to put reads a whole cycle (1000 ms) early.
const TIME_TOLERANCE_US: u64 = 200_000;

fn fixture(name: &str) -> Vec<u8> {
    std::fs::read(format!("{}/fixtures/{name}", env!("CARGO_MANIFEST_DIR"))).unwrap()
}

/// Header text and records of a capture.
fn load(bytes: &[u8]) -> (String, Vec<Record>) {
    let mut r = CaptureReader::new(Cursor::new(bytes)).unwrap();
    let mut recs = Vec::new();
    while let Some(rec) = r.next_record().unwrap() {
        recs.push(rec);
    }
    assert!(r.damage().is_none());
    (r.header().text.clone(), recs)
}

/// Module -> host frames of `records` with their offsets in the concatenated dir-1 bytes.
fn frames_with_offsets(records: &[Record]) -> (Vec<(usize, Vec<u8>)>, DecoderStats) {
    let mut d = Decoder::new(Direction::ModuleToHost);
    let mut out = Vec::new();
    let mut in_frames = 0usize;
    let mut take = |d: &mut Decoder, out: &mut Vec<(usize, Vec<u8>)>| {
        while let Some(f) = d.next_frame() {
            let b = f.as_bytes().to_vec();
            // Every byte before this frame was in an earlier frame or skipped.
            let at = d.stats().skipped_bytes as usize + in_frames;
            in_frames += b.len();
            out.push((at, b));
        }
    };
    for rec in records.iter().filter(|r| r.dir == Dir::ReaderToHost) {
        d.feed(&rec.bytes);
        take(&mut d, &mut out);
    }
    d.finish();
    take(&mut d, &mut out);
    (out, d.stats())
}

fn reads_of(records: &[Record]) -> (Vec<TagRead>, ReadPipeline) {
    let mut p = ReadPipeline::new();
    let mut reads = Vec::new();
    let mut sink = |e: ReadEvent| {
        if let ReadEvent::Read(r) = e {
            reads.push(r);
        }
    };
    for rec in records {
        p.push(rec.dir.frame_direction(), rec.t_us, &rec.bytes, &mut sink);
    }
    p.finish(&mut sink);
    (reads, p)
}

/// What a read says, without its reconstructed time (which depends on cycle frames).
type ReadKey = (Vec<u8>, u8, i8, u16, u32, u32);

fn key(r: &TagRead) -> ReadKey {
    (
        r.epc.as_bytes().to_vec(),
        r.antenna_byte,
        r.rssi_dbm,
        r.phase_deg,
        r.freq_khz,
        r.timestamp_ms,
    )
}

/// The figures of one damaged replay.
#[derive(Debug, Default, Clone)]
struct Figures {
    corruption: CorruptionCounts,
    frames: usize,
    untouched: usize,
    untouched_decoded: usize,
    /// Untouched frames lost under a CRC-passing false frame (the documented exception).
    lost_to_false_frames: usize,
    /// Untouched frames lost with no false frame over them: must be 0.
    lost_otherwise: usize,
    /// Decoded frames that are not an untouched original at its place.
    false_frames: usize,
    reads_clean: usize,
    reads: usize,
    /// Reads whose content no clean read has: must be 0.
    false_reads: usize,
    /// Reads the clean capture has, but at another reconstructed time (a cycle frame was lost,
    /// so the read has its frame's time instead: docs/interfaces.md `t`).
    mistimed_reads: usize,
    /// Of those, reads more than [`TIME_TOLERANCE_US`] off: must be 0.
    misdated_reads: usize,
    /// Largest time error of a read, microseconds.
    max_time_error_us: u64,
    crc_errors: u64,
    skipped_bytes: u64,
}

/// Damages the dir-1 bytes of `records` at `rate` (seed `seed`), record by record (record
/// boundaries and times stay), and measures.
fn damage(records: &[Record], rate: f64, seed: u64) -> (Vec<Record>, Figures) {
    let mut rng = SimRng::new(seed, Stream::Corruption);
    let mut fig = Figures::default();
    // Map over the concatenated dir-1 bytes: original offset -> damaged offset.
    let mut out_pos: Vec<Option<usize>> = Vec::new();
    let mut damaged = Vec::with_capacity(records.len());
    let mut out_len = 0usize;
    for rec in records {
        if rec.dir != Dir::ReaderToHost {
            damaged.push(rec.clone());
            continue;
        }
        let c = corrupt_mapped(&rec.bytes, rate, &mut rng, &mut fig.corruption);
        out_pos.extend(c.out_pos.iter().map(|p| p.map(|p| p + out_len)));
        out_len += c.bytes.len();
        if !c.bytes.is_empty() {
            damaged.push(Record {
                bytes: c.bytes,
                ..rec.clone()
            });
        }
    }
    let intact = |a: usize, n: usize| match (out_pos[a], out_pos[a + n - 1]) {
        (Some(first), Some(last)) => {
            last - first == n - 1 && out_pos[a..a + n].iter().all(|p| p.is_some())
        }
        _ => false,
    };

    let (clean_frames, clean_stats) = frames_with_offsets(records);
    assert_eq!(clean_stats.skipped_bytes, 0, "the fixture is clean");
    let (got, stats) = frames_with_offsets(&damaged);
    fig.frames = clean_frames.len();
    fig.crc_errors = stats.crc_errors;
    fig.skipped_bytes = stats.skipped_bytes;
    let got_at: HashMap<usize, &Vec<u8>> = got.iter().map(|(a, f)| (*a, f)).collect();
    let mut expected: HashMap<usize, &Vec<u8>> = HashMap::new();
    for (a, f) in &clean_frames {
        if intact(*a, f.len()) {
            expected.insert(out_pos[*a].unwrap(), f);
        }
    }
    let false_frames: Vec<(usize, usize)> = got
        .iter()
        .filter(|(a, f)| expected.get(a) != Some(&f))
        .map(|(a, f)| (*a, f.len()))
        .collect();
    fig.false_frames = false_frames.len();
    fig.untouched = expected.len();
    for (&at, f) in &expected {
        if got_at.get(&at) == Some(f) {
            fig.untouched_decoded += 1;
        } else if false_frames
            .iter()
            .any(|&(g, n)| g < at + f.len() && g + n > at)
        {
            fig.lost_to_false_frames += 1;
        } else {
            fig.lost_otherwise += 1;
        }
    }

    let (clean_reads, _) = reads_of(records);
    let (reads, pipeline) = reads_of(&damaged);
    // The reads stage saw the same decoder counters.
    assert_eq!(pipeline.rx_stats(), stats);
    fig.reads_clean = clean_reads.len();
    fig.reads = reads.len();
    let mut by_key: HashMap<ReadKey, Vec<u64>> = HashMap::new();
    for r in &clean_reads {
        by_key.entry(key(r)).or_default().push(r.t_us);
    }
    for r in &reads {
        match by_key.get(&key(r)) {
            None => {
                fig.false_reads += 1;
                eprintln!("false read: {r:?}");
            }
            Some(times) => {
                let err = times.iter().map(|t| t.abs_diff(r.t_us)).min().unwrap();
                if err > 0 {
                    fig.mistimed_reads += 1;
                }
                if err > TIME_TOLERANCE_US {
                    fig.misdated_reads += 1;
                }
                fig.max_time_error_us = fig.max_time_error_us.max(err);
            }
        }
    }
    (damaged, fig)
}

fn check(name: &str, rate: f64, seed: u64, fig: &Figures) {
    let ctx = format!("{name} rate {rate} seed {seed}: {fig:?}");
    assert!(fig.corruption.total() > 0, "{ctx}");
    assert_eq!(fig.lost_otherwise, 0, "untouched frame lost: {ctx}");
    assert_eq!(
        fig.untouched_decoded + fig.lost_to_false_frames,
        fig.untouched,
        "{ctx}"
    );
    assert_eq!(fig.false_reads, 0, "a damaged frame became a read: {ctx}");
    assert_eq!(fig.misdated_reads, 0, "a read a whole cycle off: {ctx}");
    assert!(fig.crc_errors > 0 && fig.skipped_bytes > 0, "{ctx}");
    assert!(fig.untouched < fig.frames, "{ctx}");
}

#[test]
fn damaged_bytes_lose_only_damaged_frames_and_make_no_reads() {
    let (_, records) = load(&fixture("two_pairs.bin"));
    for rate in RATES {
        let (_, fig) = damage(&records, rate, 1);
        check("two_pairs.bin", rate, 1, &fig);
        // At these rates the documented exception stays rare: at most a few frames in 2154.
        assert!(fig.lost_to_false_frames <= 3, "{fig:?}");
    }
}

/// Regression: mismatch.bin at 5 %, seed 1 made a false frame whose frame CRC passed and whose
/// tag record became a read (EPC E2798011700000020B200D01, 5913172 kHz, phase 14085) before
/// tag records were checked against their own Gen2 CRC (`TagRecord::tag_crc_matches`).
#[test]
fn a_crc_passing_false_frame_makes_no_read() {
    let (_, records) = load(&fixture("mismatch.bin"));
    let (_, fig) = damage(&records, 0.05, 1);
    assert_eq!(fig.false_frames, 1, "{fig:?}");
    check("mismatch.bin", 0.05, 1, &fig);
}

/// Regression: a lost end-of-cycle frame put the next cycle's reads a whole cycle early (their
/// offsets added to the previous cycle's start). Now the time stamp going backwards shows the
/// lost cycle start, and those reads get their frames' times (docs/interfaces.md `t`).
#[test]
fn a_lost_end_of_cycle_frame_does_not_shift_reads_by_a_cycle() {
    let (_, records) = load(&fixture("run1.bin"));
    let (clean, _) = reads_of(&records);
    let eoc = [0xFF, 0x00, 0x22, 0x04, 0x00, 0x84, 0xE0];
    // Drop the 5th end-of-cycle frame (it sits whole inside one record in this fixture).
    let mut seen = 0;
    let mut cut = records.clone();
    for r in cut.iter_mut().filter(|r| r.dir == Dir::ReaderToHost) {
        if let Some(i) = r.bytes.windows(7).position(|w| w == eoc) {
            seen += 1;
            if seen == 5 {
                r.bytes.drain(i..i + 7);
                break;
            }
        }
    }
    assert_eq!(seen, 5);
    let (reads, p) = reads_of(&cut);
    assert_eq!(reads.len(), clean.len());
    assert_eq!(p.read_stats().lost_cycle_starts, 1);
    let worst = reads
        .iter()
        .zip(&clean)
        .map(|(a, b)| a.t_us.abs_diff(b.t_us))
        .max()
        .unwrap();
    assert!(worst > 0 && worst < TIME_TOLERANCE_US, "worst {worst} us");
}

/// `--replay` of a damaged capture: the end-of-replay summary counts the CRC errors and skipped
/// bytes the decoders saw.
#[test]
fn replay_summary_counts_crc_errors_and_skipped_bytes() {
    let bytes = fixture("run1.bin");
    let (header, records) = load(&bytes);
    let (damaged, fig) = damage(&records, 0.01, 7);
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("damaged.bin");
    let mut w = CaptureWriter::new(std::fs::File::create(&path).unwrap(), &header).unwrap();
    for r in &damaged {
        w.record(r.t_us, r.dir, &r.bytes).unwrap();
    }
    w.flush().unwrap();
    drop(w);
    let lib = m6e_track::replay::replay_file(&path, Default::default(), &mut |_| {})
        .unwrap()
        .1;
    assert_eq!(lib.rx.crc_errors, fig.crc_errors);
    assert_eq!(lib.rx.skipped_bytes, fig.skipped_bytes);
    assert_eq!(lib.reads.reads() as usize, fig.reads);
    let out = Command::new(env!("CARGO_BIN_EXE_m6e-track"))
        .arg("--replay")
        .arg(&path)
        .stdout(std::process::Stdio::null())
        .output()
        .unwrap();
    assert!(out.status.success(), "{out:?}");
    let stderr = String::from_utf8_lossy(&out.stderr);
    let want = format!(
        "CRC errors {}, skipped bytes {}, reads {} ",
        lib.rx.crc_errors + lib.tx.crc_errors,
        lib.rx.skipped_bytes + lib.tx.skipped_bytes,
        fig.reads
    );
    assert!(fig.crc_errors > 0 && fig.skipped_bytes > 0);
    assert!(stderr.contains(&want), "want '{want}' in:\n{stderr}");
}

/// The table for `scripts/damage.sh`: every fixture (or DAMAGE_FIXTURES, comma-separated) x
/// DAMAGE_SEEDS (default 1..=5) x the three rates. Asserts the same as the CI test.
#[test]
#[ignore = "long: run by scripts/damage.sh"]
fn damage_table() {
    let seeds: Vec<u64> = std::env::var("DAMAGE_SEEDS")
        .unwrap_or_else(|_| "1,2,3,4,5".into())
        .split(',')
        .map(|s| s.trim().parse().unwrap())
        .collect();
    let names: Vec<String> = match std::env::var("DAMAGE_FIXTURES") {
        Ok(s) => s.split(',').map(|s| s.trim().to_string()).collect(),
        Err(_) => {
            let mut v: Vec<String> =
                std::fs::read_dir(format!("{}/fixtures", env!("CARGO_MANIFEST_DIR")))
                    .unwrap()
                    .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
                    .filter(|n| n.ends_with(".bin") && n != "corrupted.bin")
                    .collect();
            v.sort();
            v
        }
    };
    println!(
        "{:<18} {:>5} {:>4} {:>7} {:>6} {:>9} {:>9} {:>8} {:>6} {:>6} {:>6} {:>6} {:>6} {:>8} {:>8} {:>8}",
        "fixture", "rate%", "seed", "events", "frames", "untouched", "decoded", "decoded%",
        "lostFF", "lostX", "falseF", "reads", "falseR", "mistimed", "maxErrMs", "CRCerr"
    );
    let mut total = Figures::default();
    for name in &names {
        let (_, records) = load(&fixture(name));
        for rate in RATES {
            for &seed in &seeds {
                let (_, f) = damage(&records, rate, seed);
                println!(
                    "{:<18} {:>5} {:>4} {:>7} {:>6} {:>9} {:>9} {:>8.3} {:>6} {:>6} {:>6} {:>6} {:>6} {:>8} {:>8.1} {:>8}",
                    name,
                    rate * 100.0,
                    seed,
                    f.corruption.total(),
                    f.frames,
                    f.untouched,
                    f.untouched_decoded,
                    100.0 * f.untouched_decoded as f64 / f.untouched as f64,
                    f.lost_to_false_frames,
                    f.lost_otherwise,
                    f.false_frames,
                    f.reads,
                    f.false_reads,
                    f.mistimed_reads,
                    f.max_time_error_us as f64 * 1e-3,
                    f.crc_errors,
                );
                total.untouched += f.untouched;
                total.untouched_decoded += f.untouched_decoded;
                total.lost_to_false_frames += f.lost_to_false_frames;
                total.lost_otherwise += f.lost_otherwise;
                total.false_frames += f.false_frames;
                total.false_reads += f.false_reads;
                total.mistimed_reads += f.mistimed_reads;
                total.max_time_error_us = total.max_time_error_us.max(f.max_time_error_us);
                total.reads += f.reads;
                check(name, rate, seed, &f);
            }
        }
    }
    println!(
        "total: {} untouched frames, {} decoded ({:.4} %), {} lost under a CRC-passing false frame, \
         {} lost otherwise; {} false frames; {} reads, {} false reads, {} mistimed reads (largest error {:.1} ms)",
        total.untouched,
        total.untouched_decoded,
        100.0 * total.untouched_decoded as f64 / total.untouched as f64,
        total.lost_to_false_frames,
        total.lost_otherwise,
        total.false_frames,
        total.reads,
        total.false_reads,
        total.mistimed_reads,
        total.max_time_error_us as f64 * 1e-3,
    );
}

//! End to end: every simulated fixture replayed with its own header configuration, through the
//! decoder, the reads stage, the tracker and the pipeline, as `m6e-track --replay` does; the
//! `DIST` objects are compared with the truth sidecar.
//!
//! This checks what the estimator's own accuracy tests cannot: the real read times the reads
//! stage reconstructs, per-read frequencies, stray and target reads, corrupted bytes, and the
//! shipped filter defaults, all at once.

use std::path::Path;

use m6e_track::config;
use m6e_track::output::objects::{Object, TrackState};
use m6e_track::pipeline::Pipeline;
use m6e_track::replay;
use m6e_track::sim::truth::{parse_truth_csv, truth_at};
use m6e_track::track::Tracker;

struct PairErrors {
    name: String,
    errors_m: Vec<f64>,
    /// Each DIST's time, seconds.
    t_s: Vec<f64>,
    lost: usize,
}

impl PairErrors {
    /// Mean error over the last second of estimates: where the track ends up, without betting
    /// on one read.
    fn final_m(&self) -> f64 {
        let end = *self.t_s.last().unwrap();
        let tail: Vec<f64> = self
            .t_s
            .iter()
            .zip(&self.errors_m)
            .filter(|(t, _)| **t >= end - 1.0)
            .map(|(_, e)| *e)
            .collect();
        tail.iter().sum::<f64>() / tail.len() as f64
    }
}

struct Outcome {
    pairs: Vec<PairErrors>,
    probe_reads: u64,
    dists: u64,
    crc_errors: u64,
}

fn replay_fixture(name: &str) -> Outcome {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("fixtures");
    let capture = dir.join(format!("{name}.bin"));
    let truth_text = std::fs::read_to_string(dir.join(format!("{name}.truth.csv"))).unwrap();
    let truth = parse_truth_csv(&truth_text).unwrap();

    let mut reader = replay::open(&capture).unwrap();
    let header = reader.header().clone();
    let loaded = config::load_from(
        None,
        Some((name, &header.text)),
        Path::new("/nonexistent/m6e-track.toml"),
    )
    .unwrap();
    assert!(
        matches!(loaded.source, config::Source::CaptureHeader(_)),
        "{name}: the fixture's header should carry its configuration"
    );
    let tracker = Tracker::from_config(&loaded.config).unwrap();
    let mut pipeline = Pipeline::new(tracker, false, header.started_unix_us);
    let mut pairs: Vec<PairErrors> = Vec::new();
    let summary = replay::replay(&mut reader, replay::ReplayOptions::default(), &mut |ev| {
        pipeline.on_event(&ev, &mut |obj| {
            if let Object::Dist(d) = obj {
                let truth_m = truth_at(&truth, &d.pair, d.t)
                    .unwrap_or_else(|| panic!("{name}: no truth for pair {}", d.pair));
                let i = match pairs.iter().position(|p| p.name == d.pair) {
                    Some(i) => i,
                    None => {
                        pairs.push(PairErrors {
                            name: d.pair.clone(),
                            errors_m: Vec::new(),
                            t_s: Vec::new(),
                            lost: 0,
                        });
                        pairs.len() - 1
                    }
                };
                pairs[i].errors_m.push((d.d - truth_m).abs());
                pairs[i].t_s.push(d.t);
                if d.state == TrackState::Lost {
                    pairs[i].lost += 1;
                }
            }
        })
    })
    .unwrap();
    let tc = pipeline.track_counters();
    assert_eq!(
        tc.reads,
        tc.probe + tc.target + tc.other,
        "{name}: reads unaccounted for"
    );
    assert_eq!(
        tc.probe,
        tc.accepted + tc.rejected + tc.wrong_antenna,
        "{name}: probe reads unaccounted for"
    );
    Outcome {
        pairs,
        probe_reads: tc.probe,
        dists: pipeline.counters().dists,
        crc_errors: summary.rx.crc_errors,
    }
}

/// (fixture, mean error bound, worst error bound, final error bound), metres. "Final" is the
/// mean error over the last second.
///
/// The worst error includes the first reads, before the bank has chosen. `far` ends at 50 cm,
/// where the model's RSSI is almost flat (the paper's Sec. IV-E limit), hence its looser final
/// bound.
const CASES: &[(&str, f64, f64, f64)] = &[
    ("run1", 0.005, 0.03, 0.01),
    ("back_and_forth", 0.005, 0.04, 0.01),
    ("piecewise", 0.005, 0.03, 0.01),
    ("stationary", 0.002, 0.01, 0.005),
    ("two_pairs", 0.005, 0.03, 0.01),
    ("steps", 0.005, 0.03, 0.01),
    ("corrupted", 0.005, 0.03, 0.01),
    ("far", 0.008, 0.05, 0.03),
];

#[test]
fn fixtures_replay_within_bounds_of_the_truth() {
    let mut failures = Vec::new();
    println!(
        "{:<16} {:<8} {:>6} {:>9} {:>9} {:>9} {:>9} {:>5}",
        "fixture", "pair", "dists", "mean mm", "median", "worst", "last 1 s", "lost"
    );
    for &(name, mean_max, worst_max, final_max) in CASES {
        let o = replay_fixture(name);
        assert!(o.probe_reads > 500, "{name}: too few probe reads");
        assert_eq!(
            o.dists, o.probe_reads,
            "{name}: every probe read yields a DIST"
        );
        if name == "corrupted" {
            assert!(o.crc_errors > 0, "the corrupted fixture has CRC errors");
        } else {
            assert_eq!(o.crc_errors, 0, "{name}: CRC errors in a clean fixture");
        }
        for p in &o.pairs {
            let n = p.errors_m.len();
            let mean = p.errors_m.iter().sum::<f64>() / n as f64;
            let worst = p.errors_m.iter().cloned().fold(0.0, f64::max);
            let last = p.final_m();
            let mut sorted = p.errors_m.clone();
            sorted.sort_by(f64::total_cmp);
            println!(
                "{:<16} {:<8} {:>6} {:>9.2} {:>9.2} {:>9.2} {:>9.2} {:>5}",
                name,
                p.name,
                n,
                mean * 1e3,
                sorted[n / 2] * 1e3,
                worst * 1e3,
                last * 1e3,
                p.lost
            );
            // run1's reads match the model (a smooth sweep, simulated with the model's own
            // parameters): never "lost" (issue 27). A fixture with jumps may be, for a moment
            // now and then.
            if name == "run1" && p.lost > 0 {
                failures.push(format!(
                    "run1/{}: {} estimates in state lost",
                    p.name, p.lost
                ));
            }
            if p.lost * 50 > n {
                failures.push(format!(
                    "{name}/{}: {} of {n} estimates in state lost (≤ 2 %)",
                    p.name, p.lost
                ));
            }
            if mean > mean_max || worst > worst_max || last > final_max {
                failures.push(format!(
                    "{name}/{}: mean {:.1} mm (≤ {:.0}), worst {:.1} mm (≤ {:.0}), final {:.1} mm (≤ {:.0})",
                    p.name,
                    mean * 1e3,
                    mean_max * 1e3,
                    worst * 1e3,
                    worst_max * 1e3,
                    last * 1e3,
                    final_max * 1e3
                ));
            }
        }
    }
    assert!(
        failures.is_empty(),
        "out of bounds:\n{}",
        failures.join("\n")
    );
}

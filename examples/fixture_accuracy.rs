//! Runs the shipped estimator (default `BankParams`, the paper's model) over the probe reads of
//! every fixture, as `--replay` decodes them, and prints the error against the truth sidecar.
//!
//! `cargo run --release --example fixture_accuracy`
//!
//! A figure printer, not a test: it shows how hard each fixture is for the estimator of the day.

use m6e_track::filter::bank::{Bank, BankParams, Read};
use m6e_track::model::{Model, ModelParams};
use m6e_track::reads::ReadEvent;
use m6e_track::replay::{replay_file, ReplayOptions};
use m6e_track::sim::fixtures::FIXTURES;
use m6e_track::sim::scenario::{PROBE2_EPC, PROBE_EPC};
use m6e_track::sim::truth::{parse_truth_csv, truth_at};

fn main() {
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("fixtures");
    println!("fixture            pair     reads  mean|err| mm  worst mm  final mm");
    for f in FIXTURES {
        let path = dir.join(f.file);
        let truth_text = std::fs::read_to_string(path.with_extension("truth.csv"))
            .unwrap_or_else(|e| panic!("{}: {e}", f.file));
        let truth = parse_truth_csv(&truth_text).unwrap();
        let mut reads = Vec::new();
        replay_file(&path, ReplayOptions::default(), &mut |ev| {
            if let ReadEvent::Read(r) = ev {
                reads.push(r)
            }
        })
        .unwrap_or_else(|e| panic!("{}: {e}", f.file));
        for (pair, epc) in [("gripper", PROBE_EPC), ("drawer", PROBE2_EPC)] {
            if truth_at(&truth, pair, 0.0).is_none() {
                continue;
            }
            let model = Model::new(ModelParams::default()).unwrap();
            let mut bank = Bank::new(model, BankParams::default()).unwrap();
            let (mut n, mut sum, mut worst, mut last) = (0usize, 0.0, 0.0f64, 0.0);
            for r in reads.iter().filter(|r| r.epc.to_hex() == epc) {
                let t_s = r.t_us as f64 * 1e-6;
                let read = Read {
                    t_s,
                    rssi_dbm: r.rssi_dbm as f64,
                    phase_deg: r.phase_deg as f64,
                    freq_khz: r.freq_khz,
                };
                let Ok(e) = bank.step(&read) else { continue };
                let err = (e.d_m - truth_at(&truth, pair, t_s).unwrap()).abs();
                n += 1;
                sum += err;
                worst = worst.max(err);
                last = err;
            }
            println!(
                "{:<18} {:<8} {:>5}  {:>12.1}  {:>8.1}  {:>8.1}",
                f.file,
                pair,
                n,
                sum / n.max(1) as f64 * 1e3,
                worst * 1e3,
                last * 1e3
            );
        }
    }
}

//! The bank with its shipped defaults (σ_φ = 3°) on reads whose phase noise is not what it
//! assumes: 5° (the assumed σ too small by ~2×, as with a noisier reader than expected) and 1°
//! (too large by ~2×), before quantization to integer degrees; RSSI noise 0.5 dB as in
//! tests/accuracy.rs. The paper's four trajectories and the smooth one, dense case (ten reads
//! per 1 s step over four channels), both filters, 100 runs each, fixed seeds.
//!
//! Requirement (docs/estimator.md: never report a distance it did not measure): a 2×
//! noise mismatch must not put any estimate after the first second more than 5 cm from the truth,
//! nor keep the bank in `lost` (at most 0.5 % of the reads of a case, over all its runs).
//! `cargo test --test noise_mismatch -- --nocapture` prints the table.

mod common;

use common::*;
use m6e_track::filter::{BankState, FilterKind};

const RUNS: u64 = 100;
/// Seeds: SEED_BASE + run (different from tests/accuracy.rs's).
const SEED_BASE: u64 = 0x00D1_5A00;
/// Largest error allowed after the first second, metres.
const MAX_ERR_M: f64 = 0.05;
/// Largest fraction of a case's reads in state `lost`.
const MAX_LOST: f64 = 0.005;

struct CaseResult {
    traj: &'static str,
    kind: FilterKind,
    sigma_phase_deg: f64,
    mean_m: f64,
    /// Largest error after the first second over all runs, metres, and the run.
    worst_m: f64,
    worst_run: u64,
    lost: usize,
    reads: usize,
}

fn evaluate(sigma_phase_deg: f64) -> Vec<CaseResult> {
    let model = default_model();
    let mut out = Vec::new();
    for traj in all_trajectories().into_iter().chain([sine()]) {
        for kind in [FilterKind::Mhukf, FilterKind::Mhekf] {
            let p = params(kind);
            let mut r = CaseResult {
                traj: traj.name,
                kind,
                sigma_phase_deg,
                mean_m: 0.0,
                worst_m: 0.0,
                worst_run: 0,
                lost: 0,
                reads: 0,
            };
            for run_i in 0..RUNS {
                let rs = reads_with(
                    &model,
                    &traj,
                    Case::Dense,
                    SEED_BASE + run_i,
                    sigma_phase_deg,
                );
                let (e, ests) = run(&model, &p, &rs);
                r.mean_m += e.mean() / RUNS as f64;
                for ((read, _), (err, est)) in rs.iter().zip(e.abs_err_m.iter().zip(&ests)) {
                    if read.t_s >= 1.0 && *err > r.worst_m {
                        r.worst_m = *err;
                        r.worst_run = run_i;
                    }
                    if est.state == BankState::Lost {
                        r.lost += 1;
                    }
                }
                r.reads += rs.len();
            }
            out.push(r);
        }
    }
    out
}

#[test]
fn a_two_fold_phase_noise_mismatch_neither_jumps_nor_stays_lost() {
    let mut failures = Vec::new();
    println!();
    println!(
        "{:<11} {:<6} {:>7} {:>9} {:>12} {:>9}",
        "trajectory", "filter", "phase", "mean mm", "worst>1s mm", "lost %"
    );
    for sigma in [5.0, 1.0] {
        for r in evaluate(sigma) {
            let lost = r.lost as f64 / r.reads as f64;
            println!(
                "{:<11} {:<6} {:>6.0}° {:>9.2} {:>12.1} {:>9.3}",
                r.traj,
                r.kind.as_str(),
                r.sigma_phase_deg,
                r.mean_m * 1e3,
                r.worst_m * 1e3,
                lost * 100.0
            );
            let k = r.kind.as_str();
            if r.worst_m > MAX_ERR_M {
                failures.push(format!(
                    "{k} {} at {sigma}°: error {:.1} mm > {:.0} mm after 1 s (run {})",
                    r.traj,
                    r.worst_m * 1e3,
                    MAX_ERR_M * 1e3,
                    r.worst_run
                ));
            }
            if lost > MAX_LOST {
                failures.push(format!(
                    "{k} {} at {sigma}°: {:.2} % of reads lost > {:.1} %",
                    r.traj,
                    lost * 100.0,
                    MAX_LOST * 100.0
                ));
            }
        }
    }
    println!("(dense case, {RUNS} runs each; shipped defaults: sigma_phase_deg 3°; worst: largest single error after the first second)");
    assert!(
        failures.is_empty(),
        "noise-mismatch requirements failed:\n{}",
        failures.join("\n")
    );
}

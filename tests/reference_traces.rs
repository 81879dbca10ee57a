//! `bank = "paper"` against a reference implementation of the paper's MHEKF and MHUKF.
//!
//! `../shared/reference/` holds, for four scenarios (S1-S4), the measurements (one read per
//! step, ΔT = 1 s, β fixed at 18.16 rad/m), the settings, and every hypothesis' posterior
//! (d, v, P, log-weight) after every read, from an independent implementation of the paper's
//! Sec. III (its README gives the conventions). The library is driven with those measurements
//! and must reproduce, at every step, the selected hypothesis exactly and every hypothesis
//! within [`NEAR_NATS`] of the leader to a relative 1e-9 (absolute 1e-12 near zero). The
//! hypotheses far behind the leader are sensitive to rounding order (the reference's README):
//! how far they are is printed, not asserted.
//!
//! `cargo test --release --test reference_traces -- --nocapture` prints the comparison.

mod common;

use std::path::Path;

use common::reference::{self, SCENARIOS};
use m6e_track::filter::{Bank, BankMode, BankParams, ProbeRead};

/// Hypotheses within this many nats of the leader must match.
const NEAR_NATS: f64 = 50.0;
const REL_TOL: f64 = 1e-9;
const ABS_TOL: f64 = 1e-12;

/// A CSV of numbers with a header line: the rows, each as its numbers.
fn csv(path: &Path) -> Vec<Vec<f64>> {
    let text = std::fs::read_to_string(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    text.lines()
        .skip(1)
        .filter(|l| !l.trim().is_empty())
        .map(|l| {
            l.split(',')
                .map(|x| {
                    x.trim()
                        .parse::<f64>()
                        .unwrap_or_else(|e| panic!("{x}: {e}"))
                })
                .collect()
        })
        .collect()
}

/// |a − b| relative to the larger, or 0 when within the absolute tolerance.
fn rel_err(a: f64, b: f64) -> f64 {
    let diff = (a - b).abs();
    if diff <= ABS_TOL {
        0.0
    } else {
        diff / a.abs().max(b.abs())
    }
}

#[derive(Debug, Default)]
struct Comparison {
    steps: usize,
    /// Hypothesis-steps within NEAR_NATS of the leader, and the largest relative error there.
    near: usize,
    near_max_rel: f64,
    /// The others, and the largest relative error of their d, v, P (not of their log-weight).
    far: usize,
    far_max_rel: f64,
    /// Steps whose selected hypothesis differs.
    selection_mismatches: usize,
    /// Largest |d̂ − reference d̂|, metres.
    estimate_max_diff_m: f64,
    /// Mean |d̂ − d_true|, metres (the reference's index.json has its own).
    mae_m: f64,
}

fn compare(dir: &Path, scenario: &str, kind: &str) -> Comparison {
    let settings = reference::settings(dir, scenario);
    let (model, params) = (
        reference::model(&settings),
        reference::paper_params(&settings, kind),
    );
    let n_f = params.hypotheses;
    let meas = csv(&dir.join(format!("{scenario}.measurements.csv")));
    let hyps = csv(&dir.join(format!("{scenario}.{kind}.hypotheses.csv")));
    let ests = csv(&dir.join(format!("{scenario}.{kind}.estimates.csv")));
    assert_eq!(
        hyps.len(),
        meas.len() * n_f,
        "{scenario} {kind}: hypothesis rows"
    );
    assert_eq!(ests.len(), meas.len());

    let mut bank = Bank::new(model, params).unwrap();
    let mut c = Comparison {
        steps: meas.len(),
        ..Comparison::default()
    };
    let mut abs_err_sum = 0.0;
    for (k, m) in meas.iter().enumerate() {
        assert_eq!(m[0] as usize, k);
        let read = ProbeRead {
            t_s: k as f64,
            rssi_dbm: m[2],
            phase_deg: m[3].to_degrees(),
            freq_khz: 866_500,
        };
        let est = bank.step(&read).expect("the reference's reads are valid");
        let rows = &hyps[k * n_f..(k + 1) * n_f];
        let leader = rows.iter().map(|r| r[7]).fold(f64::NEG_INFINITY, f64::max);
        for (i, r) in rows.iter().enumerate() {
            assert_eq!((r[0] as usize, r[1] as usize), (k, i));
            let h = bank
                .hypothesis(i)
                .unwrap_or_else(|| panic!("{scenario} {kind} step {k}: hypothesis {i} is gone"));
            let state = [
                rel_err(h.d_m, r[2]),
                rel_err(h.v_mps, r[3]),
                rel_err(h.cov.dd, r[4]),
                rel_err(h.cov.dv, r[5]),
                rel_err(h.cov.vv, r[6]),
            ];
            let state_max = state.iter().cloned().fold(0.0, f64::max);
            if r[7] >= leader - NEAR_NATS {
                // The bank keeps its log-weights relative to the leader (bounded): compare
                // them so.
                let w = rel_err(h.log_weight, r[7] - leader);
                let worst = state_max.max(w);
                assert!(
                    worst <= REL_TOL,
                    "{scenario} {kind} step {k} hyp {i}: relative error {worst:.3e} \
                     (d {} vs {}, v {} vs {}, P {:?} vs {:?}, logw {} vs {})",
                    h.d_m,
                    r[2],
                    h.v_mps,
                    r[3],
                    h.cov,
                    &r[4..7],
                    h.log_weight,
                    r[7] - leader
                );
                c.near += 1;
                c.near_max_rel = c.near_max_rel.max(worst);
            } else {
                c.far += 1;
                c.far_max_rel = c.far_max_rel.max(state_max);
            }
        }
        let e = &ests[k];
        if est.hyp as usize != e[2] as usize {
            c.selection_mismatches += 1;
        }
        c.estimate_max_diff_m = c.estimate_max_diff_m.max((est.d_m - e[3]).abs());
        abs_err_sum += (est.d_m - m[1]).abs();
    }
    c.mae_m = abs_err_sum / meas.len() as f64;
    c
}

#[test]
fn the_paper_bank_reproduces_the_reference_traces() {
    let Some(dir) = reference::dir() else {
        eprintln!("../shared/reference is absent: nothing to compare against");
        return;
    };
    println!(
        "\n{:<13} {:<4} {:>5} {:>6} {:>11} {:>6} {:>11} {:>4} {:>10} {:>8}",
        "scenario",
        "kind",
        "steps",
        "near",
        "near rel",
        "far",
        "far rel",
        "sel≠",
        "d̂ diff m",
        "MAE mm"
    );
    for scenario in SCENARIOS {
        for kind in ["ekf", "ukf"] {
            let c = compare(&dir, scenario, kind);
            println!(
                "{:<13} {:<4} {:>5} {:>6} {:>11.2e} {:>6} {:>11.2e} {:>4} {:>10.2e} {:>8.3}",
                scenario,
                kind,
                c.steps,
                c.near,
                c.near_max_rel,
                c.far,
                c.far_max_rel,
                c.selection_mismatches,
                c.estimate_max_diff_m,
                c.mae_m * 1e3
            );
            assert_eq!(c.selection_mismatches, 0, "{scenario} {kind}: {c:?}");
            assert!(c.near_max_rel <= REL_TOL, "{scenario} {kind}: {c:?}");
        }
    }
}

/// The comparison can fail: the robust bank on the same reads does not reproduce the traces
/// (its weights carry the log-determinant, among the rest).
#[test]
fn the_robust_bank_does_not_reproduce_them() {
    let Some(dir) = reference::dir() else {
        return;
    };
    let settings = reference::settings(&dir, SCENARIOS[0]);
    let (model, params) = (
        reference::model(&settings),
        reference::paper_params(&settings, "ukf"),
    );
    let mut bank = Bank::new(
        model,
        BankParams {
            bank: BankMode::Robust,
            ..params
        },
    )
    .unwrap();
    let meas = csv(&dir.join("s1_noisy.measurements.csv"));
    let hyps = csv(&dir.join("s1_noisy.ukf.hypotheses.csv"));
    let n_f = bank.params().hypotheses;
    let mut worst: f64 = 0.0;
    for (k, m) in meas.iter().enumerate().take(5) {
        bank.step(&ProbeRead {
            t_s: k as f64,
            rssi_dbm: m[2],
            phase_deg: m[3].to_degrees(),
            freq_khz: 866_500,
        })
        .unwrap();
        for i in 0..n_f {
            if let Some(h) = bank.hypothesis(i) {
                worst = worst.max(rel_err(h.d_m, hyps[k * n_f + i][2]));
            }
        }
    }
    assert!(
        worst > 1e-6,
        "the robust bank matched the paper's traces: {worst:e}"
    );
}

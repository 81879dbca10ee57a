//! Estimator benchmark: prints ns per hypothesis-step for the UKF and the EKF, ns per model
//! evaluation, and µs per bank step (one measurement) at n_f = 50, 200 and 1000, with and
//! without pruning, and with all hypotheses live (the first reads of a fresh bank).
//!
//! `cargo bench --bench estimator` (release profile, one thread). Reads are the accuracy tests'
//! dense back-and-forth case: real read times, four channels, quantized RSSI and phase. Each
//! figure is the fastest of several trials (wall clock), with the median beside it.

#[path = "../tests/common/mod.rs"]
mod common;

use common::*;
use m6e_track::filter::{
    Bank, BankParams, Cov2, Ekf, Filter, FilterKind, MeasNoise, Observation, ProbeRead, Ukf,
};
use m6e_track::model::{wrap_mod_pi, Model};
use std::hint::black_box;

use std::time::Instant;

fn reads_for_bench(model: &Model) -> Vec<ProbeRead> {
    let mut out = Vec::new();
    for seed in 0..4 {
        out.extend(
            reads(model, &back_and_forth(), Case::Dense, 77 + seed)
                .into_iter()
                .map(|(r, _)| r),
        );
    }
    out
}

/// ns per step of one filter instance started near the truth, over the reads.
fn per_hypothesis_step<F: Filter>(model: &Model, rs: &[(ProbeRead, f64)], reps: usize) -> f64 {
    let p = BankParams::default();
    let noise = MeasNoise {
        var_rssi: p.sigma_rssi_db.powi(2),
        var_phase: p.sigma_phase_deg.to_radians().powi(2),
    };
    let mut steps = 0u64;
    let t0 = Instant::now();
    for _ in 0..reps {
        let mut f = F::init(rs[0].1, 0.0, Cov2::diag(1e-6, 1e-4));
        let mut t_prev = rs[0].0.t_s;
        for (r, _) in rs {
            let dt = r.t_s - t_prev;
            t_prev = r.t_s;
            let obs = Observation {
                rssi_dbm: r.rssi_dbm,
                phase_rad: Some(wrap_mod_pi(r.phase_deg.to_radians())),
            };
            let ch = model.channel(r.freq_khz);
            let _ = black_box(f.step(dt, p.sigma_dv_mps.powi(2) * dt, &obs, &ch, &noise));
            steps += 1;
        }
        black_box(f.mean());
    }
    t0.elapsed().as_nanos() as f64 / steps as f64
}

/// µs per bank step, and the mean number of live hypotheses.
fn per_bank_step(model: &Model, params: &BankParams, rs: &[ProbeRead], reps: usize) -> (f64, f64) {
    let mut steps = 0u64;
    let mut live = 0u64;
    let mut elapsed = 0.0;
    for _ in 0..reps {
        let mut bank = Bank::new(model.clone(), params.clone()).unwrap();
        let t0 = Instant::now();
        for r in rs {
            if let Ok(e) = black_box(bank.step(r)) {
                live += e.hyps as u64;
            }
            steps += 1;
        }
        elapsed += t0.elapsed().as_secs_f64();
    }
    (elapsed * 1e6 / steps as f64, live as f64 / steps as f64)
}

/// µs per bank step over the first `first` reads of fresh banks (all n_f hypotheses live: the
/// worst case, before hopeless hypotheses are dropped).
fn per_full_bank_step(model: &Model, params: &BankParams, rs: &[ProbeRead], first: usize) -> f64 {
    let mut elapsed = 0.0;
    let mut steps = 0;
    for _ in 0..20 {
        let mut bank = Bank::new(model.clone(), params.clone()).unwrap();
        let t0 = Instant::now();
        for r in &rs[..first] {
            let _ = black_box(bank.step(r));
            steps += 1;
        }
        elapsed += t0.elapsed().as_secs_f64();
    }
    elapsed * 1e6 / steps as f64
}

const TRIALS: usize = 7;

/// (min, median) of `TRIALS` runs of `f`.
fn trials(mut f: impl FnMut() -> f64) -> (f64, f64) {
    let mut v: Vec<f64> = (0..TRIALS).map(|_| f()).collect();
    v.sort_by(|a, b| a.partial_cmp(b).unwrap());
    (v[0], v[TRIALS / 2])
}

fn main() {
    let model = default_model();
    let traj = back_and_forth();
    let rs = reads(&model, &traj, Case::Dense, 5);
    println!(
        "estimator benchmark (one thread, wall clock; reads: dense back-and-forth, {} per run)",
        rs.len(),
    );
    // Warm up.
    per_hypothesis_step::<Ukf>(&model, &rs, 20);
    let ukf = trials(|| per_hypothesis_step::<Ukf>(&model, &rs, 100));
    let ekf = trials(|| per_hypothesis_step::<Ekf>(&model, &rs, 100));
    println!(
        "hypothesis step, one instance  UKF: {:6.1} ns (median {:6.1})   EKF: {:6.1} ns (median {:6.1})",
        ukf.0, ukf.1, ekf.0, ekf.1
    );
    let model_ns = trials(|| {
        let ch = model.channel(866_500);
        let n = 500_000;
        let t0 = Instant::now();
        let mut acc = 0.0;
        for i in 0..n {
            let d = 0.01 + (i % 1000) as f64 * 3e-4;
            let (r, p) = ch.predict_unwrapped(black_box(d));
            acc += r + p;
        }
        black_box(acc);
        t0.elapsed().as_nanos() as f64 / n as f64
    });
    println!(
        "model evaluation (RSSI and phase at one distance): {:.1} ns (median {:.1})",
        model_ns.0, model_ns.1
    );
    let brs = reads_for_bench(&model);
    for kind in [FilterKind::Mhukf, FilterKind::Mhekf] {
        for n_f in [50usize, 200, 1000] {
            for prune in [false, true] {
                let p = BankParams {
                    kind,
                    hypotheses: n_f,
                    prune,
                    ..BankParams::default()
                };
                let mut live = 0.0;
                let (us, med) = trials(|| {
                    let (us, l) = per_bank_step(&model, &p, &brs, 1);
                    live = l;
                    us
                });
                println!(
                    "bank step  {:5}  n_f = {n_f:3}  prune = {:5}: {us:6.2} µs per measurement (median {med:6.2}; mean live hypotheses {live:5.1}, {:.0} ns per live hypothesis)",
                    kind.as_str(),
                    prune,
                    us * 1e3 / live
                );
                if !prune {
                    let (full, full_med) = trials(|| per_full_bank_step(&model, &p, &brs, 5));
                    println!(
                        "           first 5 reads, all {n_f} hypotheses live: {full:6.2} µs per measurement (median {full_med:6.2}; {:.0} ns per hypothesis)",
                        full * 1e3 / n_f as f64
                    );
                }
            }
        }
    }
}

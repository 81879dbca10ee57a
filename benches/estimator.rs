//! Estimator benchmark: prints ns per hypothesis-step for the UKF and the EKF (one reference
//! instance, and side by side over 200 lanes), and µs per bank step (one measurement) at
//! n_f = 50, 200 and 1000, with and without pruning, on the side-by-side path and (with all
//! hypotheses live) on the reference filters one by one, the layout before `filter::soa`.
//!
//! `cargo bench --bench estimator` (release profile, one thread). Reads are the accuracy tests'
//! dense back-and-forth case: real read times, four channels, quantized RSSI and phase. Times are
//! the benchmark thread's own CPU time (CLOCK_THREAD_CPUTIME_ID), so time spent descheduled on
//! a shared machine does not count; each figure is the fastest of several trials, with the
//! median beside it.

#[path = "../tests/common/mod.rs"]
mod common;

use common::*;
use m6e_track::filter::{
    Bank, BankParams, Cov2, Ekf, Filter, FilterKind, HypothesisBank, Lanes, MeasNoise, Observation,
    Read, ReferenceOnly, Ukf,
};
use m6e_track::model::{wrap_mod_pi, Model};
use std::hint::black_box;

/// A point on this thread's CPU-time clock.
#[derive(Clone, Copy)]
struct Instant(f64);

impl Instant {
    fn now() -> Instant {
        let mut ts = libc::timespec {
            tv_sec: 0,
            tv_nsec: 0,
        };
        // SAFETY: clock_gettime writes one timespec through a valid pointer.
        let rc = unsafe { libc::clock_gettime(libc::CLOCK_THREAD_CPUTIME_ID, &mut ts) };
        assert_eq!(rc, 0, "clock_gettime(CLOCK_THREAD_CPUTIME_ID) failed");
        Instant(ts.tv_sec as f64 + ts.tv_nsec as f64 * 1e-9)
    }

    fn elapsed(&self) -> Elapsed {
        Elapsed(Instant::now().0 - self.0)
    }
}

struct Elapsed(f64);

impl Elapsed {
    fn as_secs_f64(&self) -> f64 {
        self.0
    }
    fn as_nanos(&self) -> f64 {
        self.0 * 1e9
    }
}

fn reads_for_bench(model: &Model) -> Vec<Read> {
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
fn per_hypothesis_step<F: Filter>(model: &Model, rs: &[(Read, f64)], reps: usize) -> f64 {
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
    t0.elapsed().as_nanos() / steps as f64
}

/// ns per hypothesis-step side by side: `n` lanes spread around the truth, stepped together
/// ([`Filter::step_lanes`]) over the reads; also the fraction the fast path left to the
/// reference.
fn per_lane_step<F: Filter>(
    rs: &[(Read, f64)],
    model: &Model,
    n: usize,
    reps: usize,
) -> (f64, f64) {
    let p = BankParams::default();
    let noise = MeasNoise {
        var_rssi: p.sigma_rssi_db.powi(2),
        var_phase: p.sigma_phase_deg.to_radians().powi(2),
    };
    let mut lanes = Lanes::with_capacity(n);
    let (mut steps, mut deferred) = (0u64, 0u64);
    let mut elapsed = 0.0;
    for _ in 0..reps {
        lanes.clear();
        for i in 0..n {
            let d = rs[0].1 + 0.002 * (i as f64 / n as f64 - 0.5);
            lanes.push(i as u32, [d, 0.0], Cov2::diag(1e-6, 1e-4));
        }
        let mut t_prev = rs[0].0.t_s;
        let t0 = Instant::now();
        for (r, _) in rs {
            let dt = r.t_s - t_prev;
            t_prev = r.t_s;
            let obs = Observation {
                rssi_dbm: r.rssi_dbm,
                phase_rad: Some(wrap_mod_pi(r.phase_deg.to_radians())),
            };
            let ch = model.channel(r.freq_khz);
            F::step_lanes(
                &mut lanes,
                dt,
                p.sigma_dv_mps.powi(2) * dt,
                &obs,
                &ch,
                &noise,
            );
            steps += n as u64;
        }
        elapsed += t0.elapsed().as_nanos();
        deferred += (0..n).filter(|&j| lanes.done(j).is_none()).count() as u64;
    }
    black_box(lanes.state(0));
    (elapsed / steps as f64, deferred as f64 / (n * reps) as f64)
}

/// µs per bank step over the first `first` reads of fresh banks stepping the reference filters
/// one by one (all n_f hypotheses live): the bank before the side-by-side layout.
fn per_full_reference_bank_step<F: Filter>(
    model: &Model,
    params: &BankParams,
    rs: &[Read],
    first: usize,
) -> f64 {
    let mut elapsed = 0.0;
    let mut steps = 0;
    for _ in 0..20 {
        let mut bank =
            HypothesisBank::<ReferenceOnly<F>>::new(model.clone(), params.clone()).unwrap();
        let t0 = Instant::now();
        for r in &rs[..first] {
            let _ = black_box(bank.step(r));
            steps += 1;
        }
        elapsed += t0.elapsed().as_secs_f64();
    }
    elapsed * 1e6 / steps as f64
}

/// µs per bank step, and the mean number of live hypotheses.
fn per_bank_step(model: &Model, params: &BankParams, rs: &[Read], reps: usize) -> (f64, f64) {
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
fn per_full_bank_step(model: &Model, params: &BankParams, rs: &[Read], first: usize) -> f64 {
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
        "estimator benchmark (one thread, thread CPU time; reads: dense back-and-forth, {} per run; \
         kernels: {:?} build, M6E_TRACK_NO_AVX512 / M6E_TRACK_NO_AVX2 for narrower; LLVM's \
         machine scheduler {})",
        rs.len(),
        m6e_track::filter::Width::detect(),
        if m6e_track::filter::SCHEDULER_OFF {
            "off, as .cargo/config.toml asks"
        } else {
            "on (on x86-64: a RUSTFLAGS replaced .cargo/config.toml's flag)"
        }
    );
    // Warm up.
    per_hypothesis_step::<Ukf>(&model, &rs, 20);
    let ukf = trials(|| per_hypothesis_step::<Ukf>(&model, &rs, 100));
    let ekf = trials(|| per_hypothesis_step::<Ekf>(&model, &rs, 100));
    println!(
        "hypothesis step, one reference instance  UKF: {:6.1} ns (median {:6.1})   EKF: {:6.1} ns (median {:6.1})",
        ukf.0, ukf.1, ekf.0, ekf.1
    );
    let mut left = (0.0, 0.0);
    let ukf_l = trials(|| {
        let (ns, f) = per_lane_step::<Ukf>(&rs, &model, 200, 10);
        left.0 = f;
        ns
    });
    let ekf_l = trials(|| {
        let (ns, f) = per_lane_step::<Ekf>(&rs, &model, 200, 10);
        left.1 = f;
        ns
    });
    println!(
        "hypothesis step, side by side (200 lanes)  UKF: {:6.1} ns (median {:6.1})   EKF: {:6.1} ns (median {:6.1})   (left to the reference: {:.2}% / {:.2}%)",
        ukf_l.0, ukf_l.1, ekf_l.0, ekf_l.1, 100.0 * left.0, 100.0 * left.1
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
        t0.elapsed().as_nanos() / n as f64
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
                    let (reference, ref_med) = trials(|| match kind {
                        FilterKind::Mhukf => {
                            per_full_reference_bank_step::<Ukf>(&model, &p, &brs, 5)
                        }
                        FilterKind::Mhekf => {
                            per_full_reference_bank_step::<Ekf>(&model, &p, &brs, 5)
                        }
                    });
                    println!(
                        "           the same on the reference filters one by one (before): {reference:6.2} µs (median {ref_med:6.2}; {:.0} ns per hypothesis): {:.1}x",
                        reference * 1e3 / n_f as f64,
                        reference / full
                    );
                }
            }
        }
    }
}

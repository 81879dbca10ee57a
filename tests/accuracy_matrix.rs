//! The accuracy matrix against an oracle (issue 27, part 3; tests/common/matrix.rs builds it).
//! Required of the shipped defaults in every case: mean error after the first 5 s ≤ 1.25 × the
//! oracle's; no run with an error over 5 cm after the first 5 s, and every final error ≤ 1 cm,
//! wherever the oracle itself meets those two (where it does not, the table says so: the reads
//! do not allow them).
//!
//! ```sh
//! cargo test --release --test accuracy_matrix -- --nocapture              # CI subset (12 cases)
//! M6E_MATRIX=full cargo test --release --test accuracy_matrix -- --nocapture full_matrix
//! scripts/accuracy_matrix.sh                                               # the whole table
//! ```
//! `M6E_MATRIX_RUNS=N` changes the runs per case (default 20), `M6E_MATRIX_HYPOTHESES=N` the
//! bank's n_f in the full matrix (default: the shipped 50).

mod common;

use common::matrix::{
    all_cases, case_reads, ci_cases, evaluate, oracle_run, params_from_env, runs_from_env,
    schedule, table, trajectories, true_noise, Case, Row, MAX_FINAL_M, MAX_WORST_M,
    ORACLE_SIGMA_DV, PHASE_NOISE_DEG, RATES_HZ, SINGLE_CHANNEL_KHZ,
};
use common::{default_model, reference, Noise, EU_CHANNELS_KHZ};
use m6e_track::filter::{BankParams, MeasNoise};

/// Prints the table and fails naming every case that misses a requirement.
fn assert_requirements(rows: &[Row]) {
    println!("{}", table(rows));
    // The run counts and the largest values are two views of the same runs.
    for r in rows {
        let views = [
            (r.runs_over_worst[0], r.bank_worst_m, MAX_WORST_M),
            (r.runs_over_worst[1], r.oracle_worst_m, MAX_WORST_M),
            (r.runs_over_final[0], r.bank_final_max_m, MAX_FINAL_M),
            (r.runs_over_final[1], r.oracle_final_max_m, MAX_FINAL_M),
        ];
        for (runs_over, largest_m, bound_m) in views {
            assert!(runs_over <= r.runs, "{r:?}");
            assert_eq!(runs_over > 0, largest_m > bound_m, "{r:?}");
        }
    }
    let failing: Vec<String> = rows
        .iter()
        .filter(|r| !r.required_failures().is_empty())
        .map(|r| {
            format!(
                "{} at {}/s, {}°: {}",
                r.trajectory,
                r.rate_hz,
                r.phase_noise_deg,
                r.required_failures().join(", ")
            )
        })
        .collect();
    assert!(
        failing.is_empty(),
        "{} of {} cases miss the requirements:\n{}",
        failing.len(),
        rows.len(),
        failing.join("\n")
    );
}

#[test]
fn ci_subset_meets_the_requirements() {
    assert_requirements(&evaluate(
        &BankParams::default(),
        &ci_cases(),
        runs_from_env(),
    ));
}

#[test]
fn full_matrix_meets_the_requirements() {
    if std::env::var("M6E_MATRIX").as_deref() != Ok("full") {
        println!(
            "skipped: set M6E_MATRIX=full to run the whole matrix (scripts/accuracy_matrix.sh)"
        );
        return;
    }
    let params = params_from_env();
    println!(
        "bank: BankParams::default() with hypotheses = {}",
        params.hypotheses
    );
    assert_requirements(&evaluate(&params, &all_cases(), runs_from_env()));
}

/// The paper's own bank (`bank = "paper"`) with the paper's settings for S1-S4 (the UKF's of
/// `../shared/reference/sN.settings.json`) on the four trajectories they belong to, beside the
/// robust bank's rows: shown in the full matrix only (`scripts/accuracy_matrix.sh`). The claim
/// checked: over those 32 cases the robust defaults have the lower mean error.
#[test]
fn paper_bank_beside_the_robust_one() {
    if std::env::var("M6E_MATRIX").as_deref() != Ok("full") {
        println!("skipped: set M6E_MATRIX=full (scripts/accuracy_matrix.sh)");
        return;
    }
    let Some(dir) = reference::dir() else {
        println!("skipped: ../shared/reference is absent");
        return;
    };
    let runs = runs_from_env();
    let (mut paper_rows, mut robust_rows) = (Vec::new(), Vec::new());
    for (traj, name) in reference::SCENARIOS.iter().enumerate() {
        let paper = reference::paper_params(&reference::settings(&dir, name), "ukf");
        let cases: Vec<Case> = all_cases().into_iter().filter(|c| c.traj == traj).collect();
        paper_rows.extend(evaluate(&paper, &cases, runs));
        robust_rows.extend(evaluate(&BankParams::default(), &cases, runs));
    }
    println!("bank = \"paper\", the paper's settings for S1-S4 (UKF):");
    println!("{}", table(&paper_rows));
    let mean = |rows: &[Row]| rows.iter().map(|r| r.bank_mean_m).sum::<f64>() / rows.len() as f64;
    let (p, r) = (mean(&paper_rows), mean(&robust_rows));
    println!(
        "mean over these cases: paper {:.2} mm, robust {:.2} mm",
        p * 1e3,
        r * 1e3
    );
    assert!(
        r < p,
        "the robust bank ({r}) is not better than the paper's ({p})"
    );
}

// The harness itself.

#[test]
fn trajectories_hit_their_endpoints_and_step_at_whole_seconds() {
    let [sweep, back, stairs, away, reach, hold] = trajectories();
    let near = |a: f64, b: f64| (a - b).abs() < 1e-12;
    // Stairs are true steps: 1 cm at each whole second, flat in between.
    assert!(near(sweep.d_m(0.0), 0.04) && near(sweep.d_m(0.999), 0.04));
    assert!(near(sweep.d_m(1.0), 0.05) && near(sweep.d_m(23.5), 0.27));
    assert!(near(sweep.d_m(24.0), 0.28) && near(sweep.d_m(sweep.duration_s), 0.28));
    assert!(near(back.d_m(0.5), 0.04) && near(back.d_m(24.5), 0.28));
    assert!(near(back.d_m(25.0), 0.27) && near(back.d_m(48.5), 0.04));
    assert!(near(stairs.d_m(0.5), 0.05) && near(stairs.d_m(45.5), 0.50));
    assert!(near(stairs.d_m(stairs.duration_s), 0.50));
    // Away at 5 mm/s for 50 s, stopped 30 s, back at 2.5 mm/s for 100 s.
    assert!(near(away.d_m(0.0), 0.05) && near(away.d_m(10.0), 0.10));
    assert!(near(away.d_m(50.0), 0.30) && near(away.d_m(79.9), 0.30));
    assert!(near(away.d_m(120.0), 0.20) && near(away.d_m(180.0), 0.05));
    assert!(near(away.duration_s, 180.0));
    assert!(near(reach.d_m(0.0), 0.05) && near(reach.d_m(5.0), 0.20));
    assert!(near(reach.d_m(60.0), 0.05) && near(reach.d_m(2.5), 0.125));
    assert!(near(hold.d_m(0.0), 0.08) && near(hold.d_m(60.0), 0.08));
}

#[test]
fn schedule_keeps_the_rate_and_the_jitter_bounds() {
    for (i, &rate_hz) in RATES_HZ.iter().enumerate() {
        let duration_s = 2000.0;
        let times = schedule(rate_hz, duration_s, &mut Noise::new(7 + i as u64));
        let mean_rate = times.len() as f64 / duration_s;
        assert!(
            (mean_rate / rate_hz - 1.0).abs() < 0.03,
            "{rate_hz}/s: mean {mean_rate}/s"
        );
        assert_eq!(times[0].0, 0.0);
        let mut run = 1;
        for w in times.windows(2) {
            let gap = (w[1].0 - w[0].0) * rate_hz;
            assert!((0.5..=1.5).contains(&gap), "{rate_hz}/s: gap {gap} periods");
            run = if w[1].1 == w[0].1 { run + 1 } else { 1 };
            // A channel dwells 1 to 4 reads; a new cycle may start on the last one's channel.
            assert!(
                rate_hz < 2.0 || run <= 8,
                "{rate_hz}/s: {run} reads on one channel"
            );
        }
        if rate_hz < 2.0 {
            assert!(times.iter().all(|&(_, f)| f == SINGLE_CHANNEL_KHZ));
        } else {
            for ch in EU_CHANNELS_KHZ {
                let share = times.iter().filter(|&&(_, f)| f == ch).count() as f64;
                let share = share / times.len() as f64;
                assert!((share - 0.25).abs() < 0.03, "{rate_hz}/s: {ch} kHz {share}");
            }
        }
    }
}

#[test]
fn reads_are_quantized_as_the_m6e_reports() {
    let model = default_model();
    let case = Case {
        traj: 4,
        rate: 2,
        noise: 1,
    };
    let reads = case_reads(&model, case, 0);
    assert!(reads.len() > 500);
    for (r, d_m) in &reads {
        assert_eq!(r.rssi_dbm, r.rssi_dbm.round(), "{r:?}");
        assert_eq!(r.phase_deg, r.phase_deg.round(), "{r:?}");
        assert!((0.0..180.0).contains(&r.phase_deg), "{r:?}");
        assert!((*d_m - trajectories()[4].d_m(r.t_s)).abs() < 1e-15);
    }
    // The noise is there: the RSSI is off the model's by 0.5 dB ⊕ rounding, not 0 nor a lot.
    let rms_db = (reads
        .iter()
        .map(|(r, d)| (r.rssi_dbm - model.predict(*d, r.freq_khz).rssi_dbm).powi(2))
        .sum::<f64>()
        / reads.len() as f64)
        .sqrt();
    assert!((0.45..0.7).contains(&rms_db), "RSSI rms {rms_db} dB");
    // Same case and run, same reads.
    assert_eq!(case_reads(&model, case, 0), reads);
    assert_ne!(case_reads(&model, case, 1), reads);
}

#[test]
fn the_oracle_told_the_truth_beats_a_mistuned_one() {
    let model = default_model();
    let case = Case {
        traj: 5,
        rate: 2,
        noise: 1,
    };
    let sigma_v0 = BankParams::default().sigma_v0_mps;
    let truth = true_noise(PHASE_NOISE_DEG[case.noise]);
    // Told 1° of phase noise where there are 10°: it trusts each read too much.
    let overconfident = MeasNoise {
        var_phase: true_noise(1.0).var_phase,
        ..truth
    };
    let mean = |sigma_dv: f64, noise: &MeasNoise| {
        (0..5)
            .map(|run| {
                oracle_run(
                    &model,
                    &case_reads(&model, case, run),
                    sigma_dv,
                    sigma_v0,
                    noise,
                )
            })
            .map(|s| s.mean_m)
            .sum::<f64>()
            / 5.0
    };
    let told_truth = mean(1e-4, &truth);
    let mistuned_noise = mean(1e-4, &overconfident);
    let mistuned_motion = mean(3e-3, &truth);
    println!("oracle on a hold: {told_truth:e} m, told 1°: {mistuned_noise:e} m, σ_dv 3e-3: {mistuned_motion:e} m");
    assert!(told_truth < 0.8 * mistuned_noise);
    assert!(told_truth < 0.8 * mistuned_motion);
    // Started at the truth and told it, it stays within a millimetre on a hold.
    assert!(told_truth < 1e-3);

    // The row picks the best σ_dv: the smallest on a hold, and reports its mean.
    let rows = evaluate(&BankParams::default(), &[case], 3);
    let row = &rows[0];
    assert_eq!(row.oracle_sigma_dv, ORACLE_SIGMA_DV[0], "{row:?}");
    let best = row
        .oracle_means_m
        .iter()
        .cloned()
        .fold(f64::INFINITY, f64::min);
    assert_eq!(row.oracle_mean_m, best);
    assert!((row.ratio - row.bank_mean_m / row.oracle_mean_m).abs() < 1e-12);
    assert_eq!((row.runs, row.trajectory), (3, "hold 8cm"));
}

#[test]
fn the_ci_subset_covers_every_trajectory_rate_and_noise() {
    let cases = ci_cases();
    assert!((8..=12).contains(&cases.len()));
    for traj in 0..trajectories().len() {
        assert!(cases.iter().any(|c| c.traj == traj), "trajectory {traj}");
    }
    for rate in 0..RATES_HZ.len() {
        for noise in 0..PHASE_NOISE_DEG.len() {
            assert!(
                cases.iter().any(|c| c.rate == rate && c.noise == noise),
                "rate {rate}, noise {noise}"
            );
        }
    }
    let all = all_cases();
    assert_eq!(all.len(), 48);
    assert!(cases.iter().all(|c| all.contains(c)));
}

//! The accuracy matrix against an oracle (issue 27, part 3): six trajectories × four probe read
//! rates × two phase noises, each case run [`DEFAULT_RUNS`] times with fixed seeds. The bank
//! under test starts knowing nothing of the distance; the oracle is one EKF told the truth (the
//! start, the noise, the best of four σ_dv for the case). Every error is |d̂ − d| in metres.
//!
//! Reads: the default model plus 0.5 dB of RSSI noise and 2° or 10° of phase noise, rounded to
//! integer dBm and integer degrees modulo 180 as the M6e reports. Read times: each gap is
//! (1/rate)·(1 + U(−0.5, 0.5)). Channels: one (866.5 MHz) at 1 read/s; from 3 reads/s the four
//! EU channels, hopped as a reader's pseudo-random hop table: each cycle visits all four in a
//! shuffled order, each channel dwelling for 1 to 4 reads (uniform).

use super::{reported_with, Noise, EU_CHANNELS_KHZ, SIGMA_RSSI_DB};
use m6e_track::filter::{Bank, BankParams, Cov2, Ekf, Filter, MeasNoise, Observation, ProbeRead};
use m6e_track::model::{Model, ModelParams};
use std::f64::consts::PI;
use std::fmt::Write as _;
use std::sync::atomic::{AtomicUsize, Ordering};

/// Probe read rates, reads/s.
pub const RATES_HZ: [f64; 4] = [1.0, 3.0, 10.0, 50.0];
/// Phase noise before quantization, degrees.
pub const PHASE_NOISE_DEG: [f64; 2] = [2.0, 10.0];
/// The oracle's candidate velocity random walks, m/s per √s (q_vv = σ_dv²·Δt).
pub const ORACLE_SIGMA_DV: [f64; N_SIGMA_DV] = [1e-4, 3e-4, 1e-3, 3e-3];
/// How many σ_dv the oracle tries.
pub const N_SIGMA_DV: usize = 4;
/// Estimates from this read time on are scored, s.
pub const SETTLE_S: f64 = 5.0;
/// Runs per case unless `M6E_MATRIX_RUNS` says otherwise.
pub const DEFAULT_RUNS: usize = 20;
/// The single channel at 1 read/s, kHz.
pub const SINGLE_CHANNEL_KHZ: u32 = 866_500;

/// Required of the bank in every case: mean error ≤ this × the oracle's.
pub const MAX_RATIO: f64 = 1.25;
/// The goal for that ratio.
pub const GOAL_RATIO: f64 = 1.1;
/// Required: no run's worst error after [`SETTLE_S`] above this, m.
pub const MAX_WORST_M: f64 = 0.05;
/// Required: no run's final error above this, m.
pub const MAX_FINAL_M: f64 = 0.01;

/// One of the trajectories: true distance (m) as a function of time (s) on
/// [0, `duration_s`].
#[derive(Debug, Clone, Copy)]
pub struct Trajectory {
    pub name: &'static str,
    pub duration_s: f64,
    d_at: fn(f64) -> f64,
}

impl Trajectory {
    /// True distance at `t_s`, m (held at the ends outside [0, duration_s]).
    pub fn d_m(&self, t_s: f64) -> f64 {
        (self.d_at)(t_s.clamp(0.0, self.duration_s))
    }
}

/// Stairs of 1 cm: `from_m` during [0, 1) s, then one centimetre towards `to_m` at each whole
/// second, held at `to_m` once there.
fn stairs(from_m: f64, to_m: f64, t_s: f64) -> f64 {
    let steps = ((to_m - from_m).abs() / 0.01).round();
    let k = t_s.floor().min(steps);
    from_m + (to_m - from_m).signum() * 0.01 * k
}

fn forward(t: f64) -> f64 {
    stairs(0.04, 0.28, t)
}

fn back_and_forth(t: f64) -> f64 {
    // 25 levels up (4..28 cm), then 24 down to 4 cm: 49 levels of 1 s.
    let k = t.floor().min(48.0);
    0.04 + 0.01 * (24.0 - (k - 24.0).abs())
}

fn five_to_fifty(t: f64) -> f64 {
    stairs(0.05, 0.50, t)
}

fn away_stop_back(t: f64) -> f64 {
    if t < 50.0 {
        0.05 + 0.005 * t
    } else if t < 80.0 {
        0.30
    } else {
        0.30 - 0.0025 * (t - 80.0)
    }
}

fn reach(t: f64) -> f64 {
    0.125 - 0.075 * (2.0 * PI * t / 10.0).cos()
}

fn hold(_t: f64) -> f64 {
    0.08
}

/// The six trajectories, in the table's order.
pub fn trajectories() -> [Trajectory; 6] {
    [
        Trajectory {
            name: "sweep 4-28cm",
            duration_s: 25.0,
            d_at: forward,
        },
        Trajectory {
            name: "back-forth 4-28-4",
            duration_s: 49.0,
            d_at: back_and_forth,
        },
        Trajectory {
            name: "stairs 5-50cm",
            duration_s: 46.0,
            d_at: five_to_fifty,
        },
        Trajectory {
            name: "away-stop-back",
            duration_s: 180.0,
            d_at: away_stop_back,
        },
        Trajectory {
            name: "reach 5-20-5 sine",
            duration_s: 60.0,
            d_at: reach,
        },
        Trajectory {
            name: "hold 8cm",
            duration_s: 60.0,
            d_at: hold,
        },
    ]
}

/// Read times (s, from 0, below `duration_s`) and carriers (kHz) of one run.
pub fn schedule(rate_hz: f64, duration_s: f64, noise: &mut Noise) -> Vec<(f64, u32)> {
    let mut out = Vec::with_capacity((rate_hz * duration_s * 1.1) as usize + 1);
    let mut hop_order = EU_CHANNELS_KHZ;
    let mut hop_slot = hop_order.len();
    let mut dwell_left = 0usize;
    let mut t_s = 0.0;
    while t_s < duration_s {
        let freq_khz = if rate_hz < 2.0 {
            SINGLE_CHANNEL_KHZ
        } else {
            if dwell_left == 0 {
                hop_slot += 1;
                if hop_slot >= hop_order.len() {
                    shuffle(&mut hop_order, noise);
                    hop_slot = 0;
                }
                dwell_left = 1 + (noise.uniform() * 4.0) as usize;
            }
            dwell_left -= 1;
            hop_order[hop_slot]
        };
        out.push((t_s, freq_khz));
        t_s += (1.0 + (noise.uniform() - 0.5)) / rate_hz;
    }
    out
}

fn shuffle(v: &mut [u32], noise: &mut Noise) {
    for i in (1..v.len()).rev() {
        let j = ((noise.uniform() * (i + 1) as f64) as usize).min(i);
        v.swap(i, j);
    }
}

/// One case of the matrix: indices into [`trajectories`], [`RATES_HZ`], [`PHASE_NOISE_DEG`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Case {
    pub traj: usize,
    pub rate: usize,
    pub noise: usize,
}

/// All 48 cases, trajectory-major.
pub fn all_cases() -> Vec<Case> {
    let mut out = Vec::new();
    for traj in 0..6 {
        for rate in 0..RATES_HZ.len() {
            for noise in 0..PHASE_NOISE_DEG.len() {
                out.push(Case { traj, rate, noise });
            }
        }
    }
    out
}

/// The CI subset: every trajectory twice, once per phase noise, the rates in a Latin-square
/// pattern (each rate three times, each with both noises): 12 cases.
pub fn ci_cases() -> Vec<Case> {
    let mut out = Vec::new();
    for traj in 0..6 {
        out.push(Case {
            traj,
            rate: traj % 4,
            noise: 0,
        });
        out.push(Case {
            traj,
            rate: (traj + 2) % 4,
            noise: 1,
        });
    }
    out
}

/// The seed of one run's draws; `stream` 0 for the schedule, 1 for the reads' noise. The phase
/// noise is not part of it: a 2° and a 10° case share read times, channels and standard-normal
/// draws, so their rows differ only by the noise's size.
pub fn seed(case: Case, run: usize, stream: u64) -> u64 {
    0x4D36_4500_0000_0000
        ^ ((case.traj as u64) << 40)
        ^ ((case.rate as u64) << 32)
        ^ (stream << 24)
        ^ run as u64
}

/// The reads of one run of `case`, each with the true distance at its time (m).
pub fn case_reads(model: &Model, case: Case, run: usize) -> Vec<(ProbeRead, f64)> {
    let traj = trajectories()[case.traj];
    let times = schedule(
        RATES_HZ[case.rate],
        traj.duration_s,
        &mut Noise::new(seed(case, run, 0)),
    );
    let mut noise = Noise::new(seed(case, run, 1));
    let sigma_phase_deg = PHASE_NOISE_DEG[case.noise];
    times
        .into_iter()
        .map(|(t_s, freq_khz)| {
            let d_m = traj.d_m(t_s);
            let read = reported_with(model, &mut noise, t_s, d_m, freq_khz, sigma_phase_deg);
            (read, d_m)
        })
        .collect()
}

/// The noise the reads really have, as the oracle is told: σ² plus the rounding's q²/12
/// (q = 1 dB, 1°).
pub fn true_noise(sigma_phase_deg: f64) -> MeasNoise {
    MeasNoise {
        var_rssi: SIGMA_RSSI_DB * SIGMA_RSSI_DB + 1.0 / 12.0,
        var_phase: (sigma_phase_deg * sigma_phase_deg + 1.0 / 12.0) * (PI / 180.0).powi(2),
    }
}

/// One run's score.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RunScore {
    /// Mean |d̂ − d| over the estimates at read times ≥ [`SETTLE_S`], m.
    pub mean_m: f64,
    /// Largest of those, m.
    pub worst_m: f64,
    /// The last estimate's error, m.
    pub final_m: f64,
}

/// Scores (read time s, |d̂ − d| m) pairs in read order.
pub fn score(errors: &[(f64, f64)]) -> RunScore {
    let settled: Vec<f64> = errors
        .iter()
        .filter(|(t_s, _)| *t_s >= SETTLE_S)
        .map(|&(_, e)| e)
        .collect();
    RunScore {
        mean_m: settled.iter().sum::<f64>() / settled.len() as f64,
        worst_m: settled.iter().cloned().fold(0.0, f64::max),
        final_m: errors.last().map_or(f64::NAN, |&(_, e)| e),
    }
}

/// A fresh bank over the reads. Reads the bank refuses give no estimate (and are counted).
pub fn bank_run(model: &Model, params: &BankParams, reads: &[(ProbeRead, f64)]) -> (RunScore, u64) {
    let mut bank = Bank::new(model.clone(), params.clone()).expect("valid bank parameters");
    let mut errors = Vec::with_capacity(reads.len());
    let mut refused = 0;
    for (read, d_m) in reads {
        match bank.step(read) {
            Ok(est) => errors.push((read.t_s, (est.d_m - d_m).abs())),
            Err(_) => refused += 1,
        }
    }
    (score(&errors), refused)
}

/// The oracle: one constant-velocity EKF started at the true distance of the first read (v = 0,
/// P0 = diag((1 mm)², σ_v0²)), with velocity random walk `sigma_dv` (m/s per √s) and measurement
/// noise `noise`. A step the filter refuses leaves its state, and the estimate, as they were.
pub fn oracle_run(
    model: &Model,
    reads: &[(ProbeRead, f64)],
    sigma_dv: f64,
    sigma_v0_mps: f64,
    noise: &MeasNoise,
) -> RunScore {
    let Some(&(first, d0_m)) = reads.first() else {
        return score(&[]);
    };
    let mut ekf = Ekf::init(d0_m, 0.0, Cov2::diag(1e-6, sigma_v0_mps * sigma_v0_mps));
    let mut t_prev_s = first.t_s;
    let mut errors = Vec::with_capacity(reads.len());
    for (read, d_m) in reads {
        let dt_s = read.t_s - t_prev_s;
        let obs = Observation {
            rssi_dbm: read.rssi_dbm,
            phase_rad: Some(read.phase_deg.to_radians()),
        };
        let ch = model.channel(read.freq_khz);
        if ekf
            .step(dt_s, sigma_dv * sigma_dv * dt_s, &obs, &ch, noise)
            .is_ok()
        {
            t_prev_s = read.t_s;
        }
        errors.push((read.t_s, (ekf.mean()[0] - d_m).abs()));
    }
    score(&errors)
}

/// What one run of a case gave: the bank's score and refusals, the oracle's score per σ_dv.
struct RunResult {
    bank: RunScore,
    refused: u64,
    oracle: [RunScore; N_SIGMA_DV],
}

fn run_case(model: &Model, params: &BankParams, case: Case, run: usize) -> RunResult {
    let reads = case_reads(model, case, run);
    let (bank, refused) = bank_run(model, params, &reads);
    let noise = true_noise(PHASE_NOISE_DEG[case.noise]);
    let sigma_v0 = BankParams::default().sigma_v0_mps;
    let oracle = ORACLE_SIGMA_DV.map(|s| oracle_run(model, &reads, s, sigma_v0, &noise));
    RunResult {
        bank,
        refused,
        oracle,
    }
}

/// One row of the table: a case over all its runs (errors in m).
#[derive(Debug, Clone, PartialEq)]
pub struct Row {
    pub trajectory: &'static str,
    pub rate_hz: f64,
    pub phase_noise_deg: f64,
    pub runs: usize,
    /// Mean over runs of the bank's per-run mean error.
    pub bank_mean_m: f64,
    /// The same for the oracle with its best σ_dv.
    pub oracle_mean_m: f64,
    /// bank_mean_m / oracle_mean_m.
    pub ratio: f64,
    /// The largest per-run worst error of the bank.
    pub bank_worst_m: f64,
    /// The largest final error of the bank over runs.
    pub bank_final_max_m: f64,
    /// The oracle's winning σ_dv, m/s per √s.
    pub oracle_sigma_dv: f64,
    /// The oracle's mean error for each of [`ORACLE_SIGMA_DV`].
    pub oracle_means_m: [f64; N_SIGMA_DV],
    /// The largest per-run worst error of the oracle with its best σ_dv (large where even the
    /// oracle loses the track: its ratio is then no bound on the bank).
    pub oracle_worst_m: f64,
    /// The largest final error of the oracle with its best σ_dv (where it is over 1 cm too, the
    /// final-error requirement asks more than the oracle does).
    pub oracle_final_max_m: f64,
    /// Runs whose worst error after [`SETTLE_S`] is over [`MAX_WORST_M`]: the bank's, the
    /// oracle's (best σ_dv). The requirement is on the largest; these say how often.
    pub runs_over_worst: [usize; 2],
    /// Runs whose final error is over [`MAX_FINAL_M`]: the bank's, the oracle's.
    pub runs_over_final: [usize; 2],
    /// Reads the bank refused, over all runs.
    pub refused: u64,
}

/// `x ≤ max`, false for NaN (a case without a scored estimate fails).
fn at_most(x: f64, max: f64) -> bool {
    x <= max
}

impl Row {
    /// What this row misses of the requirements (empty if it meets them all); a miss
    /// the oracle shares is marked "(oracle too)".
    pub fn failures(&self) -> Vec<String> {
        self.misses()
            .into_iter()
            .map(|(m, oracle_too)| {
                if oracle_too {
                    format!("{m} (oracle too)")
                } else {
                    m
                }
            })
            .collect()
    }

    /// The misses the oracle does not share: what the CI test requires. Where an EKF started
    /// at the true distance and told the true noise has a run over 5 cm or ends over 1 cm off
    /// (the sine at a few reads per second moves several phase periods between reads; a step
    /// just before the last read), that bound asks more than the reads allow, and the row
    /// shows it instead.
    pub fn required_failures(&self) -> Vec<String> {
        self.misses()
            .into_iter()
            .filter(|(_, oracle_too)| !oracle_too)
            .map(|(m, _)| m)
            .collect()
    }

    /// Each requirement missed, and whether the oracle misses it too.
    fn misses(&self) -> Vec<(String, bool)> {
        let mut out = Vec::new();
        if !at_most(self.ratio, MAX_RATIO) {
            out.push((format!("ratio {:.2} > {MAX_RATIO}", self.ratio), false));
        }
        if !at_most(self.bank_worst_m, MAX_WORST_M) {
            out.push((
                format!(
                    "worst {:.1} mm > {:.0} mm",
                    self.bank_worst_m * 1e3,
                    MAX_WORST_M * 1e3
                ),
                !at_most(self.oracle_worst_m, MAX_WORST_M),
            ));
        }
        if !at_most(self.bank_final_max_m, MAX_FINAL_M) {
            out.push((
                format!(
                    "final {:.1} mm > {:.0} mm",
                    self.bank_final_max_m * 1e3,
                    MAX_FINAL_M * 1e3
                ),
                !at_most(self.oracle_final_max_m, MAX_FINAL_M),
            ));
        }
        out
    }
}

/// Runs `cases` (`runs` each) with the bank `params` and the oracle, on two threads; one row per
/// case, in the order given.
pub fn evaluate(params: &BankParams, cases: &[Case], runs: usize) -> Vec<Row> {
    let model = Model::new(ModelParams::default()).expect("default model");
    let jobs: Vec<(usize, usize)> = (0..cases.len())
        .flat_map(|c| (0..runs).map(move |r| (c, r)))
        .collect();
    let next = AtomicUsize::new(0);
    let mut results: Vec<Option<RunResult>> = (0..jobs.len()).map(|_| None).collect();
    let done: Vec<Vec<(usize, RunResult)>> = std::thread::scope(|s| {
        let workers: Vec<_> = (0..2)
            .map(|_| {
                s.spawn(|| {
                    let mut mine = Vec::new();
                    loop {
                        let j = next.fetch_add(1, Ordering::Relaxed);
                        let Some(&(c, r)) = jobs.get(j) else { break };
                        mine.push((j, run_case(&model, params, cases[c], r)));
                    }
                    mine
                })
            })
            .collect();
        workers
            .into_iter()
            .map(|w| w.join().expect("matrix worker"))
            .collect()
    });
    for (j, res) in done.into_iter().flatten() {
        results[j] = Some(res);
    }
    let mut results = results.into_iter().map(|r| r.expect("every job ran"));
    cases
        .iter()
        .map(|&case| {
            let rs: Vec<RunResult> = results.by_ref().take(runs).collect();
            summarize(case, &rs)
        })
        .collect()
}

fn summarize(case: Case, rs: &[RunResult]) -> Row {
    let n = rs.len() as f64;
    let bank_mean_m = rs.iter().map(|r| r.bank.mean_m).sum::<f64>() / n;
    let oracle_means_m: [f64; N_SIGMA_DV] =
        std::array::from_fn(|i| rs.iter().map(|r| r.oracle[i].mean_m).sum::<f64>() / n);
    let best = (0..N_SIGMA_DV)
        .min_by(|&a, &b| oracle_means_m[a].total_cmp(&oracle_means_m[b]))
        .expect("at least one σ_dv");
    let runs_over = |f: &dyn Fn(&RunScore) -> bool| {
        [
            rs.iter().filter(|r| f(&r.bank)).count(),
            rs.iter().filter(|r| f(&r.oracle[best])).count(),
        ]
    };
    Row {
        trajectory: trajectories()[case.traj].name,
        rate_hz: RATES_HZ[case.rate],
        phase_noise_deg: PHASE_NOISE_DEG[case.noise],
        runs: rs.len(),
        bank_mean_m,
        oracle_mean_m: oracle_means_m[best],
        ratio: bank_mean_m / oracle_means_m[best],
        bank_worst_m: rs.iter().map(|r| r.bank.worst_m).fold(0.0, f64::max),
        bank_final_max_m: rs.iter().map(|r| r.bank.final_m).fold(0.0, f64::max),
        oracle_sigma_dv: ORACLE_SIGMA_DV[best],
        oracle_means_m,
        oracle_worst_m: rs
            .iter()
            .map(|r| r.oracle[best].worst_m)
            .fold(0.0, f64::max),
        oracle_final_max_m: rs
            .iter()
            .map(|r| r.oracle[best].final_m)
            .fold(0.0, f64::max),
        runs_over_worst: runs_over(&|r| !at_most(r.worst_m, MAX_WORST_M)),
        runs_over_final: runs_over(&|r| !at_most(r.final_m, MAX_FINAL_M)),
        refused: rs.iter().map(|r| r.refused).sum(),
    }
}

/// The table (errors in mm), one row per case, then how many cases meet each requirement.
/// Columns: the bank's mean error (mean over runs), the oracle's (best σ_dv), their ratio, the
/// bank's worst run (largest per-run worst error), its largest final error, the oracle's σ_dv
/// (m/s per √s), its worst run and largest final error, its mean error for each σ_dv of
/// [`ORACLE_SIGMA_DV`], and how many runs of the bank and of the oracle go over the worst and
/// the final bounds ("b/o").
pub fn table(rows: &[Row]) -> String {
    let mut s = String::new();
    let _ = writeln!(
        s,
        "{:<18} {:>5} {:>4} {:>8} {:>9} {:>6} {:>8} {:>8} {:>10} {:>9} {:>9} {:>27} {:>9} {:>9} {:>4}  fails",
        "trajectory",
        "rate",
        "σφ°",
        "bank mm",
        "oracle mm",
        "ratio",
        "worst mm",
        "final mm",
        "oracle σdv",
        "orc worst",
        "orc final",
        "oracle mm per σdv",
        ">5cm b/o",
        ">1cm b/o",
        "runs"
    );
    for r in rows {
        let _ = writeln!(
            s,
            "{:<18} {:>5} {:>4} {:>8.2} {:>9.2} {:>6.2} {:>8.1} {:>8.1} {:>10.0e} {:>9.1} {:>9.1} {:>27} {:>9} {:>9} {:>4}  {}",
            r.trajectory,
            format!("{}/s", r.rate_hz),
            r.phase_noise_deg,
            r.bank_mean_m * 1e3,
            r.oracle_mean_m * 1e3,
            r.ratio,
            r.bank_worst_m * 1e3,
            r.bank_final_max_m * 1e3,
            r.oracle_sigma_dv,
            r.oracle_worst_m * 1e3,
            r.oracle_final_max_m * 1e3,
            r.oracle_means_m.map(|m| format!("{:.1}", m * 1e3)).join("/"),
            format!("{}/{}", r.runs_over_worst[0], r.runs_over_worst[1]),
            format!("{}/{}", r.runs_over_final[0], r.runs_over_final[1]),
            r.runs,
            r.failures().join(", ")
        );
    }
    let n = rows.len();
    let count = |f: &dyn Fn(&Row) -> bool| rows.iter().filter(|r| f(r)).count();
    let _ = writeln!(
        s,
        "cases: {n}; ratio ≤ {MAX_RATIO}: {}; ratio ≤ {GOAL_RATIO}: {}; worst ≤ {:.0} cm: {}; \
         final ≤ {:.0} cm: {}; all met: {}; all met or missed by the oracle too: {}",
        count(&|r| r.ratio <= MAX_RATIO),
        count(&|r| r.ratio <= GOAL_RATIO),
        MAX_WORST_M * 1e2,
        count(&|r| r.bank_worst_m <= MAX_WORST_M),
        MAX_FINAL_M * 1e2,
        count(&|r| r.bank_final_max_m <= MAX_FINAL_M),
        count(&|r| r.failures().is_empty()),
        count(&|r| r.required_failures().is_empty()),
    );
    let lost = count(&|r| r.oracle_worst_m > MAX_WORST_M);
    if lost > 0 {
        let _ = writeln!(
            s,
            "the oracle itself is off by over {:.0} cm in some run of {lost} cases (orc worst): \
             there the oracle loses the track and the ratio is no bound",
            MAX_WORST_M * 1e2
        );
    }
    let refused: u64 = rows.iter().map(|r| r.refused).sum();
    if refused > 0 {
        let _ = writeln!(s, "reads the bank refused (no estimate): {refused}");
    }
    s
}

/// Runs per case: `M6E_MATRIX_RUNS` if set (a positive integer), else [`DEFAULT_RUNS`].
pub fn runs_from_env() -> usize {
    match std::env::var("M6E_MATRIX_RUNS") {
        Ok(v) => match v.trim().parse::<usize>() {
            Ok(n) if n > 0 => n,
            _ => panic!("M6E_MATRIX_RUNS must be a positive integer, got {v:?}"),
        },
        Err(_) => DEFAULT_RUNS,
    }
}

/// The bank under test: `BankParams::default()`, with `hypotheses` from `M6E_MATRIX_HYPOTHESES`
/// if set (a positive integer).
pub fn params_from_env() -> BankParams {
    let mut params = BankParams::default();
    if let Ok(v) = std::env::var("M6E_MATRIX_HYPOTHESES") {
        params.hypotheses = match v.trim().parse::<usize>() {
            Ok(n) if n > 0 => n,
            _ => panic!("M6E_MATRIX_HYPOTHESES must be a positive integer, got {v:?}"),
        };
    }
    params
}

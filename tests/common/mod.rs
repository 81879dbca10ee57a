//! Trajectories and reads for the estimator's tests and benchmark: the paper's four
//! trajectories, the model plus noise, quantized as the M6e reports (integer dBm, integer degrees
//! modulo 180). A stable named generator (ChaCha8) so every run is reproducible.
#![allow(dead_code)]

pub mod matrix;
pub mod reference;

use m6e_track::filter::{Bank, BankParams, Estimate, FilterKind, ProbeRead};
use m6e_track::model::{Model, ModelParams};
use rand_chacha::rand_core::{RngCore, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// Standard normal and uniform draws from ChaCha8 (Box-Muller: no dependence on `rand`'s
/// distribution code, which may change between versions).
pub struct Noise {
    rng: ChaCha8Rng,
    spare: Option<f64>,
}

impl Noise {
    pub fn new(seed: u64) -> Noise {
        Noise {
            rng: ChaCha8Rng::seed_from_u64(seed),
            spare: None,
        }
    }

    /// Uniform in [0, 1).
    pub fn uniform(&mut self) -> f64 {
        (self.rng.next_u64() >> 11) as f64 * (1.0 / (1u64 << 53) as f64)
    }

    pub fn normal(&mut self) -> f64 {
        if let Some(z) = self.spare.take() {
            return z;
        }
        let u1 = 1.0 - self.uniform(); // (0, 1]
        let u2 = self.uniform();
        let r = (-2.0 * u1.ln()).sqrt();
        let (s, c) = (2.0 * std::f64::consts::PI * u2).sin_cos();
        self.spare = Some(r * s);
        r * c
    }
}

/// A trajectory: true distance (m) at integer steps k = 0..n (1 s apart), linear in between.
#[derive(Debug, Clone)]
pub struct Trajectory {
    pub name: &'static str,
    pub d_m: Vec<f64>,
}

impl Trajectory {
    pub fn at(&self, t_s: f64) -> f64 {
        let n = self.d_m.len();
        if t_s <= 0.0 {
            return self.d_m[0];
        }
        let k = t_s.floor() as usize;
        if k + 1 >= n {
            return self.d_m[n - 1];
        }
        let f = t_s - k as f64;
        self.d_m[k] * (1.0 - f) + self.d_m[k + 1] * f
    }

    pub fn duration_s(&self) -> f64 {
        (self.d_m.len() - 1) as f64
    }
}

fn ramp(from: f64, to: f64, steps: usize) -> Vec<f64> {
    (0..=steps)
        .map(|i| from + (to - from) * i as f64 / steps as f64)
        .collect()
}

/// Sec. V-A: 25 measures, 0.04 → 0.28 m in 1 cm steps.
pub fn forward_sweep() -> Trajectory {
    Trajectory {
        name: "forward",
        d_m: ramp(0.04, 0.28, 24),
    }
}

/// Sec. V-B: 0.04 → 0.28 m and back to 0.04 m in 1 cm steps (49 measures).
pub fn back_and_forth() -> Trajectory {
    let mut d = ramp(0.04, 0.28, 24);
    d.extend(ramp(0.28, 0.04, 24).into_iter().skip(1));
    Trajectory {
        name: "back-forth",
        d_m: d,
    }
}

/// Sec. IV-E: 5 → 50 cm in 1 cm steps.
pub fn five_to_fifty() -> Trajectory {
    Trajectory {
        name: "5-50cm",
        d_m: ramp(0.05, 0.50, 45),
    }
}

/// Sec. IV-F: away at 0.5 cm/step for 50 steps (5 → 30 cm), still for 20 steps, back to the
/// start at 0.25 cm/step (slower).
pub fn piecewise() -> Trajectory {
    let mut d = ramp(0.05, 0.30, 50);
    d.extend(std::iter::repeat_n(0.30, 20));
    d.extend(ramp(0.30, 0.05, 100).into_iter().skip(1));
    Trajectory {
        name: "piecewise",
        d_m: d,
    }
}

/// Not one of the paper's: smooth back-and-forth motion, d = 15 cm ± 8 cm with a 30 s period
/// (up to 1.7 cm/s, always accelerating), 90 s.
pub fn sine() -> Trajectory {
    Trajectory {
        name: "sine",
        d_m: (0..=90)
            .map(|k| 0.15 + 0.08 * (2.0 * std::f64::consts::PI * k as f64 / 30.0).sin())
            .collect(),
    }
}

pub fn all_trajectories() -> Vec<Trajectory> {
    vec![
        forward_sweep(),
        back_and_forth(),
        five_to_fifty(),
        piecewise(),
    ]
}

/// How the reads are taken.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Case {
    /// One read per 1 s step, at the step, one channel (866.5 MHz, the paper's β).
    Paper,
    /// Ten reads per step at jittered times, hopping over four EU channels.
    Dense,
}

impl Case {
    pub fn name(self) -> &'static str {
        match self {
            Case::Paper => "paper",
            Case::Dense => "dense",
        }
    }
}

/// The ETSI EU upper band's four channels, kHz.
pub const EU_CHANNELS_KHZ: [u32; 4] = [865_700, 866_300, 866_900, 867_500];

/// RSSI and phase noise before quantization (issue: 0.5 dB and 2°).
pub const SIGMA_RSSI_DB: f64 = 0.5;
pub const SIGMA_PHASE_DEG: f64 = 2.0;

/// One read as the reader would report it at distance `d_m` on `freq_khz`.
pub fn reported(model: &Model, noise: &mut Noise, t_s: f64, d_m: f64, freq_khz: u32) -> ProbeRead {
    reported_with(model, noise, t_s, d_m, freq_khz, SIGMA_PHASE_DEG)
}

/// [`reported`] with phase noise `sigma_phase_deg` before quantization instead of 2°.
pub fn reported_with(
    model: &Model,
    noise: &mut Noise,
    t_s: f64,
    d_m: f64,
    freq_khz: u32,
    sigma_phase_deg: f64,
) -> ProbeRead {
    let p = model.predict(d_m, freq_khz);
    let rssi = (p.rssi_dbm + SIGMA_RSSI_DB * noise.normal()).round();
    let phase = (p.phase_rad.to_degrees() + sigma_phase_deg * noise.normal())
        .round()
        .rem_euclid(180.0);
    ProbeRead {
        t_s,
        rssi_dbm: rssi,
        phase_deg: phase,
        freq_khz,
    }
}

/// The reads of one run, with the true distance at each read's time.
pub fn reads(model: &Model, traj: &Trajectory, case: Case, seed: u64) -> Vec<(ProbeRead, f64)> {
    reads_with(model, traj, case, seed, SIGMA_PHASE_DEG)
}

/// [`reads`] with phase noise `sigma_phase_deg` before quantization instead of 2° (the same
/// draws, so the same seed gives the same read times and channels).
pub fn reads_with(
    model: &Model,
    traj: &Trajectory,
    case: Case,
    seed: u64,
    sigma_phase_deg: f64,
) -> Vec<(ProbeRead, f64)> {
    let mut noise = Noise::new(seed);
    let mut out = Vec::new();
    let steps = traj.d_m.len();
    match case {
        Case::Paper => {
            for k in 0..steps {
                let t = k as f64;
                let d = traj.d_m[k];
                out.push((
                    reported_with(model, &mut noise, t, d, 866_500, sigma_phase_deg),
                    d,
                ));
            }
        }
        Case::Dense => {
            // Hop over the channels in a shuffled order per step (as a reader's hop table).
            let mut t_prev = -1.0;
            for k in 0..steps {
                let mut order = EU_CHANNELS_KHZ;
                for i in (1..order.len()).rev() {
                    let j = (noise.uniform() * (i + 1) as f64) as usize;
                    order.swap(i, j.min(i));
                }
                for j in 0..10 {
                    // Nominal slot j/10 within the step, jittered by up to ±40% of a slot.
                    let jitter = (noise.uniform() - 0.5) * 0.08;
                    let mut t = k as f64 + (j as f64 + 0.5) / 10.0 - 0.05 + jitter;
                    if k + 1 == steps && t > traj.duration_s() {
                        t = traj.duration_s();
                    }
                    if t <= t_prev {
                        t = t_prev + 1e-4;
                    }
                    t_prev = t;
                    let d = traj.at(t);
                    let f = order[(j / 3).min(3)];
                    out.push((
                        reported_with(model, &mut noise, t, d, f, sigma_phase_deg),
                        d,
                    ));
                }
            }
        }
    }
    out
}

/// Per-run errors: every estimate's |d̂ − d|.
#[derive(Debug, Clone)]
pub struct RunErrors {
    pub abs_err_m: Vec<f64>,
}

impl RunErrors {
    pub fn mean(&self) -> f64 {
        self.abs_err_m.iter().sum::<f64>() / self.abs_err_m.len() as f64
    }
    pub fn worst(&self) -> f64 {
        self.abs_err_m.iter().cloned().fold(0.0, f64::max)
    }
    pub fn last(&self) -> f64 {
        *self.abs_err_m.last().unwrap()
    }
}

/// Runs a fresh bank over the reads; all estimates' errors.
pub fn run(
    model: &Model,
    params: &BankParams,
    rs: &[(ProbeRead, f64)],
) -> (RunErrors, Vec<Estimate>) {
    let mut bank = Bank::new(model.clone(), params.clone()).unwrap();
    let mut errs = Vec::with_capacity(rs.len());
    let mut ests = Vec::with_capacity(rs.len());
    for (r, d) in rs {
        let e = bank.step(r).expect("simulated reads are valid");
        errs.push((e.d_m - d).abs());
        ests.push(e);
    }
    (RunErrors { abs_err_m: errs }, ests)
}

pub fn default_model() -> Model {
    Model::new(ModelParams::default()).unwrap()
}

pub fn params(kind: FilterKind) -> BankParams {
    BankParams {
        kind,
        ..BankParams::default()
    }
}

pub fn median(v: &mut [f64]) -> f64 {
    v.sort_by(|a, b| a.partial_cmp(b).unwrap());
    let n = v.len();
    if n % 2 == 1 {
        v[n / 2]
    } else {
        0.5 * (v[n / 2 - 1] + v[n / 2])
    }
}

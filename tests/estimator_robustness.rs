//! The estimator under random and hostile input (issue 5 item 5), MHUKF and MHEKF alike.
//!
//! Random valid reads (time steps of 0, a few ms, or a gap of minutes, now and then going
//! backwards; integer RSSI; integer phase 0..=180; frequencies from a hop table; half of them
//! from the model at a wandering distance, half pure noise), then the same with bad reads mixed
//! in (NaN, ±∞, RSSI/phase/frequency out of range, non-finite times). After every read:
//! * an accepted read's estimate has finite `d`, `v`, `d_sd`, `v_sd`, `conf`, with `d` inside
//!   [d_floor, d_ceiling], the sds ≥ 0 and `conf` in 0..=1;
//! * every live hypothesis has a finite mean and weight and a symmetric positive definite
//!   covariance;
//! * a bad read is refused with the error naming its field and leaves the bank as it was, and
//!   the bank's `rejected` counter equals the bad reads sent, exactly.
//!
//! CI runs `CI_STEPS` per filter; `scripts/estimator_stress.sh` runs the ignored test with
//! ESTIMATOR_STEPS (10,000,000 by default there) and prints the figures.

use m6e_track::filter::bank::{FREQ_MAX_KHZ, FREQ_MIN_KHZ};
use m6e_track::filter::{Bank, BankParams, FilterKind, ProbeRead, ReadError};
use m6e_track::model::{Model, ModelParams};
use rand_chacha::rand_core::{RngCore, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// Per filter kind, per phase (valid only, then mixed).
const CI_STEPS: u64 = 20_000;

/// Hop tables the reads draw from: EU (the fixtures'), and a few FCC channels.
const HOPS_KHZ: [u32; 8] = [
    865_700, 866_300, 866_900, 867_500, 902_750, 915_250, 920_200, 927_250,
];

struct Gen {
    rng: ChaCha8Rng,
    model: Model,
    t_s: f64,
    d_m: f64,
}

impl Gen {
    fn uniform(&mut self) -> f64 {
        (self.rng.next_u64() >> 11) as f64 * (1.0 / (1u64 << 53) as f64)
    }
    fn int(&mut self, lo: i64, hi: i64) -> i64 {
        lo + (self.rng.next_u64() % (hi - lo + 1) as u64) as i64
    }

    /// A valid read: its fields are in range; its time may repeat, jump, or go backwards.
    fn valid(&mut self) -> ProbeRead {
        let u = self.uniform();
        let dt = if u < 0.05 {
            0.0
        } else if u < 0.06 {
            1.0 + 600.0 * self.uniform() // a gap of up to 10 minutes
        } else if u < 0.07 {
            -0.5 * self.uniform() // backwards (clamped by the bank)
        } else {
            0.02 * self.uniform()
        };
        self.t_s += dt;
        self.d_m = (self.d_m + 0.002 * (self.uniform() - 0.5)).clamp(0.01, 0.5);
        let freq_khz = HOPS_KHZ[self.int(0, HOPS_KHZ.len() as i64 - 1) as usize];
        let (rssi_dbm, phase_deg) = if self.uniform() < 0.5 {
            let p = self.model.predict(self.d_m, freq_khz);
            (
                p.rssi_dbm.round().clamp(-128.0, 30.0),
                p.phase_rad.to_degrees().round().rem_euclid(180.0),
            )
        } else {
            (self.int(-100, -10) as f64, self.int(0, 180) as f64)
        };
        ProbeRead {
            t_s: self.t_s,
            rssi_dbm,
            phase_deg,
            freq_khz,
        }
    }

    /// A read with exactly one bad field, and the error it must get.
    fn bad(&mut self) -> (ProbeRead, fn(&ReadError) -> bool) {
        let mut r = self.valid();
        let nonfinite = [f64::NAN, f64::INFINITY, f64::NEG_INFINITY];
        let pick = |g: &mut Gen, v: &[f64]| v[g.int(0, v.len() as i64 - 1) as usize];
        match self.int(0, 3) {
            0 => {
                r.t_s = pick(self, &nonfinite);
                (r, |e| matches!(e, ReadError::Time(_)))
            }
            1 => {
                r.rssi_dbm = pick(
                    self,
                    &[f64::NAN, f64::INFINITY, -1e300, -151.0, 31.0, 127.0],
                );
                (r, |e| matches!(e, ReadError::Rssi(_)))
            }
            2 => {
                r.phase_deg = pick(self, &[f64::NAN, f64::NEG_INFINITY, -1.0, 360.5, 65535.0]);
                (r, |e| matches!(e, ReadError::Phase(_)))
            }
            _ => {
                r.freq_khz = [
                    0,
                    1,
                    100_000,
                    FREQ_MIN_KHZ - 1,
                    FREQ_MAX_KHZ + 1,
                    5_913_172,
                    u32::MAX,
                ][self.int(0, 6) as usize];
                (r, |e| matches!(e, ReadError::Frequency(_)))
            }
        }
    }
}

#[derive(Debug, Default)]
struct Figures {
    valid: u64,
    bad: u64,
    accepted: u64,
    /// Valid reads on which every hypothesis failed (the bank restarted).
    no_hypothesis: u64,
    hypotheses_checked: u64,
    max_abs_v_mps: f64,
}

fn spd(dd: f64, dv: f64, vv: f64) -> bool {
    dd.is_finite() && dv.is_finite() && vv.is_finite() && dd > 0.0 && vv > 0.0 && dd * vv > dv * dv
}

/// Checks the estimate and every hypothesis; panics with the step on failure.
fn check_bank(bank: &Bank, params: &BankParams, step: u64, fig: &mut Figures) {
    for i in 0..params.hypotheses {
        let Some(h) = bank.hypothesis(i) else {
            continue;
        };
        fig.hypotheses_checked += 1;
        assert!(
            h.d_m.is_finite() && h.v_mps.is_finite() && h.log_weight.is_finite(),
            "step {step}: hypothesis {i}: {h:?}"
        );
        // Cov2 stores one off-diagonal term: symmetric by construction; PD checked here.
        assert!(
            spd(h.cov.dd, h.cov.dv, h.cov.vv),
            "step {step}: hypothesis {i} covariance not SPD: {h:?}"
        );
    }
}

/// Runs `steps` reads through a bank of `kind`; bad reads make up `bad_fraction` of them.
fn run(kind: FilterKind, seed: u64, steps: u64, bad_fraction: f64) -> Figures {
    let model_params = ModelParams::default();
    let params = BankParams {
        kind,
        ..BankParams::default()
    };
    let mut bank = Bank::new(Model::new(model_params.clone()).unwrap(), params.clone()).unwrap();
    let mut g = Gen {
        rng: ChaCha8Rng::seed_from_u64(seed),
        model: Model::new(model_params).unwrap(),
        t_s: 0.0,
        d_m: 0.1,
    };
    let mut fig = Figures::default();
    for step in 0..steps {
        if g.uniform() < bad_fraction {
            let (read, is_right_error) = g.bad();
            let before = bank.last_estimate();
            let first = bank.hypothesis(bank.best_slot());
            match bank.step(&read) {
                Ok(e) => panic!("step {step}: bad read {read:?} accepted: {e:?}"),
                Err(e) => assert!(is_right_error(&e), "step {step}: {read:?} got {e:?}"),
            }
            fig.bad += 1;
            // Refused: the bank is unchanged.
            assert_eq!(bank.last_estimate(), before, "step {step}");
            assert_eq!(bank.hypothesis(bank.best_slot()), first, "step {step}");
        } else {
            let read = g.valid();
            fig.valid += 1;
            match bank.step(&read) {
                Ok(e) => {
                    fig.accepted += 1;
                    let ok = [e.d_m, e.v_mps, e.d_sd_m, e.v_sd_mps, e.conf, e.t_s]
                        .iter()
                        .all(|x| x.is_finite());
                    assert!(ok, "step {step}: non-finite estimate {e:?} after {read:?}");
                    assert!(
                        e.d_m >= params.d_floor_m && e.d_m <= params.d_ceiling_m,
                        "step {step}: {e:?}"
                    );
                    assert!(e.d_sd_m >= 0.0 && e.v_sd_mps >= 0.0, "step {step}: {e:?}");
                    assert!((0.0..=1.0).contains(&e.conf), "step {step}: {e:?}");
                    assert!(e.hyps >= 1 && (e.hyp as usize) < params.hypotheses);
                    fig.max_abs_v_mps = fig.max_abs_v_mps.max(e.v_mps.abs());
                }
                Err(ReadError::NoHypothesis) => fig.no_hypothesis += 1,
                Err(e) => panic!("step {step}: valid read {read:?} refused: {e}"),
            }
        }
        check_bank(&bank, &params, step, &mut fig);
    }
    let c = bank.counters();
    assert_eq!(c.rejected, fig.bad, "rejected counter");
    assert_eq!(c.reads, fig.valid, "reads counter");
    fig
}

fn report(kind: FilterKind, what: &str, f: &Figures) {
    println!(
        "{kind:?} {what}: {} steps ({} valid, {} bad): {} estimates, {} valid reads with no \
         hypothesis left (bank restarted), {} bad reads refused = bank counter; {} hypothesis \
         checks, all finite and SPD; max |v| {:.3} m/s",
        f.valid + f.bad,
        f.valid,
        f.bad,
        f.accepted,
        f.no_hypothesis,
        f.bad,
        f.hypotheses_checked,
        f.max_abs_v_mps,
    );
}

/// Regression: MHEKF, seed 1, step 878 (t = 3597.5 s, after a 10-minute gap): a re-seeding
/// left every live weight at the -1000-nat floor, exp() underflowed to 0 and `conf` was 0/0 =
/// NaN. `conf` is now normalised relative to the largest live weight.
#[test]
fn conf_is_finite_when_every_weight_sits_at_the_floor() {
    let f = run(FilterKind::Mhekf, 1, 900, 0.0);
    assert_eq!(f.valid, 900);
}

#[test]
fn random_valid_reads_keep_every_estimate_finite_and_every_covariance_spd() {
    for kind in [FilterKind::Mhukf, FilterKind::Mhekf] {
        let f = run(kind, 1, CI_STEPS, 0.0);
        assert_eq!(f.bad, 0);
        assert!(f.accepted > CI_STEPS * 9 / 10, "{f:?}");
        report(kind, "valid", &f);
    }
}

#[test]
fn bad_reads_are_refused_counted_and_change_nothing() {
    for kind in [FilterKind::Mhukf, FilterKind::Mhekf] {
        let f = run(kind, 2, CI_STEPS, 0.2);
        assert!(f.bad > CI_STEPS / 10, "{f:?}");
        report(kind, "mixed", &f);
    }
}

/// The full run for `scripts/estimator_stress.sh`: ESTIMATOR_STEPS per filter kind and phase.
#[test]
#[ignore = "long: run by scripts/estimator_stress.sh"]
fn estimator_stress() {
    let steps: u64 = std::env::var("ESTIMATOR_STEPS")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(10_000_000);
    let kinds: Vec<FilterKind> = match std::env::var("ESTIMATOR_KINDS").as_deref() {
        Ok("mhukf") => vec![FilterKind::Mhukf],
        Ok("mhekf") => vec![FilterKind::Mhekf],
        _ => vec![FilterKind::Mhukf, FilterKind::Mhekf],
    };
    for kind in kinds {
        let started = std::time::Instant::now();
        report(kind, "valid", &run(kind, 11, steps, 0.0));
        report(kind, "mixed (20 % bad)", &run(kind, 12, steps, 0.2));
        println!("{kind:?}: {:.0} s", started.elapsed().as_secs_f64());
    }
}

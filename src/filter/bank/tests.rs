//! Unit tests of the bank: seeding, equality with a loop over reference filters, the noise
//! scale, refused reads, bounds, lost detection and recovery, phase-less mode, selection.

use super::lost::chi2_quantile;
use super::select::W_FLOOR;
use super::*;
use crate::model::ModelParams;
use rand_chacha::rand_core::{RngCore, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// Reads of a target at `d(t)`, 10 per second over four channels, RSSI noise 0.5 dB and
/// phase noise 2° before quantization (the accuracy tests' generator, in small).
fn reads(model: &Model, seconds: f64, seed: u64, d: impl Fn(f64) -> f64) -> Vec<ProbeRead> {
    reads_sigma(model, seconds, seed, 2.0, d)
}

/// [`reads`] with phase noise `sigma_phase_deg` before quantization.
fn reads_sigma(
    model: &Model,
    seconds: f64,
    seed: u64,
    sigma_phase_deg: f64,
    d: impl Fn(f64) -> f64,
) -> Vec<ProbeRead> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut normal = move || {
        let u = |r: &mut ChaCha8Rng| (r.next_u64() >> 11) as f64 / (1u64 << 53) as f64;
        let (u1, u2) = (1.0 - u(&mut rng), u(&mut rng));
        (-2.0 * u1.ln()).sqrt() * (2.0 * PI_F * u2).cos()
    };
    let chans = [865_700, 866_300, 866_900, 867_500];
    let n = (seconds * 10.0) as usize;
    (0..n)
        .map(|i| {
            let t = i as f64 * 0.1;
            let f = chans[i % 4];
            let p = model.predict(d(t), f);
            ProbeRead {
                t_s: t,
                rssi_dbm: (p.rssi_dbm + 0.5 * normal()).round(),
                phase_deg: (p.phase_rad.to_degrees() + sigma_phase_deg * normal())
                    .round()
                    .rem_euclid(180.0),
                freq_khz: f,
            }
        })
        .collect()
}

const PI_F: f64 = std::f64::consts::PI;

fn model() -> Model {
    Model::new(ModelParams::default()).unwrap()
}

#[test]
fn bad_params_name_their_key() {
    let bad = |p: BankParams| p.validate().unwrap_err();
    let d = BankParams::default();
    assert!(d.validate().is_ok());
    assert_eq!(
        bad(BankParams {
            hypotheses: 0,
            ..d.clone()
        }),
        BankError::Hypotheses(0)
    );
    assert!(matches!(
        bad(BankParams {
            sigma_phase_deg: -1.0,
            ..d.clone()
        }),
        BankError::NotPositive {
            name: "sigma_phase_deg",
            ..
        }
    ));
    assert!(matches!(
        bad(BankParams {
            d_min_m: 0.3,
            ..d.clone()
        }),
        BankError::Range { .. }
    ));
    assert!(matches!(
        bad(BankParams {
            d_floor_m: 0.02,
            ..d.clone()
        }),
        BankError::Range { .. }
    ));
    assert_eq!(
        bad(BankParams {
            lost_window: 1,
            ..d.clone()
        }),
        BankError::LostWindow(1)
    );
    assert!(Bank::new(
        model(),
        BankParams {
            sigma_dv_mps: f64::NAN,
            ..d
        }
    )
    .is_err());
    assert_eq!(FilterKind::parse("mhekf"), Some(FilterKind::Mhekf));
    assert_eq!(PhaseMode::parse("off"), Some(PhaseMode::Off));
    assert_eq!(FilterKind::parse("kalman"), None);
}

#[test]
fn initial_seeding_is_the_papers() {
    let b = HypothesisBank::<Ukf>::new(model(), BankParams::default()).unwrap();
    let n = b.len();
    assert_eq!(n, 50);
    let sd0 = (0.2 - 0.01) / 50.0 / 6.0;
    for i in 0..n {
        let h = b.hypothesis(i).unwrap();
        let want = 0.01 + 0.19 * (i as f64 + 0.5) / 50.0;
        assert!((h.d_m - want).abs() < 1e-15);
        assert_eq!(h.v_mps, 0.0);
        assert!((h.cov.dd.sqrt() - sd0).abs() < 1e-15);
        assert!((h.cov.vv.sqrt() - 0.01).abs() < 1e-15);
        assert_eq!(h.log_weight, 0.0);
    }
}

/// The bank is a loop over reference instances: every slot never merged, spawned into or
/// re-seeded holds exactly what an independent instance fed the same reads, with the R the
/// bank uses for each read, holds. With phase noise 2° (less than the 3° assumed) the bank
/// learns a smaller phase R; with 5° a larger one.
fn bank_equals_reference_loop<F: Filter + std::fmt::Debug>(sigma_phase_deg: f64) {
    let m = model();
    let p = BankParams::default();
    let rs = reads_sigma(&m, 20.0, 3, sigma_phase_deg, |t| 0.05 + 0.005 * t);
    let mut bank = HypothesisBank::<F>::new(m.clone(), p.clone()).unwrap();
    let mut refs: Vec<F> = (0..bank.len())
        .map(|i| {
            let h = bank.hypothesis(i).unwrap();
            F::init(h.d_m, h.v_mps, h.cov)
        })
        .collect();
    let mut ok = vec![true; refs.len()];
    let configured = MeasNoise {
        var_rssi: p.sigma_rssi_db.powi(2),
        var_phase: p.sigma_phase_deg.to_radians().powi(2),
    };
    let mut t_prev = None;
    let mut compared = 0;
    let mut phase_scale = 1.0;
    for (k, r) in rs.iter().enumerate() {
        let noise = bank.meas_noise();
        phase_scale = noise.var_phase / configured.var_phase;
        bank.step(r).unwrap();
        let dt = t_prev.map_or(0.0, |t0| r.t_s - t0);
        t_prev = Some(r.t_s);
        let obs = Observation {
            rssi_dbm: r.rssi_dbm,
            phase_rad: Some(wrap_mod_pi(r.phase_deg.to_radians())),
        };
        let ch = m.channel(r.freq_khz);
        for (f, ok) in refs.iter_mut().zip(ok.iter_mut()) {
            if *ok
                && f.step(dt, p.sigma_dv_mps.powi(2) * dt, &obs, &ch, &noise)
                    .is_err()
            {
                *ok = false;
            }
        }
        // Every slot still holding its original hypothesis matches its reference: the bank
        // steps the same filter, so the same bits.
        for (i, f) in refs.iter().enumerate() {
            if let Some(h) = bank.hypothesis(i) {
                if h.age as usize == k + 1 && ok[i] {
                    let [d, v] = f.mean();
                    let p = f.cov();
                    assert_eq!([h.d_m, h.v_mps], [d, v], "slot {i} read {k}");
                    assert_eq!(h.cov, p, "slot {i} read {k}");
                    compared += 1;
                }
            }
        }
    }
    assert!(compared >= 500, "only {compared} comparisons");
    // Read noise plus the integer-degree rounding, against the 3° assumed.
    let true_scale = (sigma_phase_deg.powi(2) + 1.0 / 12.0) / p.sigma_phase_deg.powi(2);
    assert!(
        (phase_scale / true_scale - 1.0).abs() < 0.35,
        "phase R ×{phase_scale}, the reads' ×{true_scale}"
    );
}

#[test]
fn ukf_bank_equals_a_loop_over_reference_ukfs() {
    bank_equals_reference_loop::<Ukf>(2.0);
    bank_equals_reference_loop::<Ukf>(5.0);
}

#[test]
fn ekf_bank_equals_a_loop_over_reference_ekfs() {
    bank_equals_reference_loop::<Ekf>(2.0);
    bank_equals_reference_loop::<Ekf>(5.0);
}

/// The phase noise scale is inferred (σ_φ 3° assumed, 5° + integer rounding real: variance
/// ×2.8), the RSSI's stays ~1 (0.5 dB + rounding vs 0.6 dB assumed), and reads as noisy as
/// assumed leave R alone.
#[test]
fn the_noise_scale_follows_the_reads() {
    let m = model();
    for kind in [FilterKind::Mhukf, FilterKind::Mhekf] {
        let p = BankParams {
            kind,
            ..BankParams::default()
        };
        let mut bank = Bank::new(m.clone(), p.clone()).unwrap();
        for r in reads_sigma(&m, 60.0, 11, 5.0, |t| 0.08 + 0.04 * (t / 10.0).sin()) {
            bank.step(&r).unwrap();
        }
        let [sr, sp] = bank.noise_scale();
        let want = (25.0 + 1.0 / 12.0) / 9.0;
        assert!((sp / want - 1.0).abs() < 0.3, "{kind:?}: phase scale {sp}");
        assert!(sr < 1.3, "{kind:?}: RSSI scale {sr}");
        // Back to the configured R on reset.
        bank.reset();
        assert_eq!(bank.noise_scale(), [1.0, 1.0]);
        let mut quiet = Bank::new(m.clone(), p).unwrap();
        for r in reads_sigma(&m, 60.0, 12, 1.0, |t| 0.08 + 0.04 * (t / 10.0).sin()) {
            quiet.step(&r).unwrap();
        }
        let [sr, sp] = quiet.noise_scale();
        assert!(sp < 1.05 && sr < 1.3, "{kind:?}: {sr} {sp}");
    }
}

#[test]
fn bad_reads_are_refused_counted_and_change_nothing() {
    let m = model();
    let rs = reads(&m, 10.0, 4, |_| 0.1);
    let mut a = Bank::new(m.clone(), BankParams::default()).unwrap();
    let mut b = Bank::new(m, BankParams::default()).unwrap();
    let bads = [
        ProbeRead {
            rssi_dbm: f64::NAN,
            ..rs[0]
        },
        ProbeRead {
            rssi_dbm: 200.0,
            ..rs[0]
        },
        ProbeRead {
            phase_deg: 400.0,
            ..rs[0]
        },
        ProbeRead {
            t_s: f64::INFINITY,
            ..rs[0]
        },
        ProbeRead {
            freq_khz: 0,
            ..rs[0]
        },
    ];
    for (k, r) in rs.iter().enumerate() {
        let ea = a.step(r).unwrap();
        if k % 10 == 5 {
            for bad in &bads {
                assert!(b.step(bad).is_err());
            }
        }
        let eb = b.step(r).unwrap();
        assert_eq!(ea, eb);
    }
    assert_eq!(b.counters().rejected, 5 * 10);
    assert_eq!(b.counters().reads, rs.len() as u64);
    assert!(matches!(b.step(&bads[2]), Err(ReadError::Phase(_))));
}

#[test]
fn estimates_are_physical_and_bounded() {
    let m = model();
    for kind in [FilterKind::Mhukf, FilterKind::Mhekf] {
        let p = BankParams {
            kind,
            ..BankParams::default()
        };
        let mut bank = Bank::new(m.clone(), p.clone()).unwrap();
        // Out to 0.6 m: beyond d_max, and back.
        let rs = reads(&m, 60.0, 5, |t| {
            0.05 + 0.55 * (1.0 - (t / 30.0 - 1.0).abs())
        });
        for r in &rs {
            let e = bank.step(r).unwrap();
            assert!(e.d_m >= p.d_floor_m && e.d_m <= p.d_ceiling_m, "{e:?}");
            assert!(e.d_sd_m.is_finite() && e.d_sd_m > 0.0);
            assert!(e.v_sd_mps.is_finite() && e.v_sd_mps > 0.0);
            assert!((0.0..=1.0).contains(&e.conf));
            assert!(e.hyps >= 1 && e.hyps as usize <= p.hypotheses);
            assert!((e.hyp as usize) < p.hypotheses);
            assert!(e.phase_used);
            for i in 0..p.hypotheses {
                if let Some(h) = bank.hypothesis(i) {
                    assert!(h.log_weight <= 0.0 && h.log_weight >= W_FLOOR);
                    assert!(h.cov.is_positive_definite());
                }
            }
        }
        // The target went beyond d_max (0.2 m) and was followed there.
        let peak = rs
            .iter()
            .map(|r| (r.t_s - 30.0).abs())
            .enumerate()
            .min_by(|a, b| a.1.partial_cmp(&b.1).unwrap())
            .unwrap()
            .0;
        let mut bank2 = Bank::new(m.clone(), p).unwrap();
        let mut at_peak = None;
        for (k, r) in rs.iter().enumerate() {
            let e = bank2.step(r).unwrap();
            if k == peak {
                at_peak = Some(e);
            }
        }
        let e = at_peak.unwrap();
        assert!((e.d_m - 0.6).abs() < 0.1, "{e:?}");
        assert!(e.d_m > 0.2);
    }
}

#[test]
fn a_jump_is_detected_as_lost_and_recovered() {
    jump_detected_and_recovered(2.0);
}

/// The inferred noise scale does not hide a real jump: with reads noisier than assumed
/// (5° phase noise, R inflated ×2.8 before the jump) it is still noticed and recovered.
#[test]
fn a_jump_is_detected_with_noisier_reads_than_assumed() {
    jump_detected_and_recovered(5.0);
}

fn jump_detected_and_recovered(sigma_phase_deg: f64) {
    let m = model();
    // Still at 6 cm for 20 s, then (a swap of tags, a knock) at 17 cm.
    let rs = reads_sigma(&m, 60.0, 6, sigma_phase_deg, |t| {
        if t < 20.0 {
            0.06
        } else {
            0.17
        }
    });
    let mut bank = Bank::new(m, BankParams::default()).unwrap();
    let mut states = Vec::new();
    let mut last = None;
    for r in &rs {
        let e = bank.step(r).unwrap();
        states.push((r.t_s, e.state));
        last = Some(e);
    }
    let tracking_before = states
        .iter()
        .filter(|(t, _)| (10.0..20.0).contains(t))
        .all(|(_, s)| *s == BankState::Tracking);
    assert!(tracking_before, "not tracking before the jump");
    let lost_after = states
        .iter()
        .any(|(t, s)| (20.0..25.0).contains(t) && *s == BankState::Lost);
    assert!(lost_after, "the jump was not noticed");
    let e = last.unwrap();
    assert!((e.d_m - 0.17).abs() < 0.01, "not recovered: {e:?}");
    assert_eq!(e.state, BankState::Tracking);
    let c = bank.counters();
    assert!(c.lost >= 1 && c.reseeds >= 1, "{c:?}");
}

#[test]
fn constant_phase_switches_to_rssi_only_and_says_so() {
    let m = model();
    let rs: Vec<ProbeRead> = reads(&m, 30.0, 7, |t| 0.05 + 0.004 * t)
        .into_iter()
        .map(|r| ProbeRead {
            phase_deg: 0.0,
            ..r
        })
        .collect();
    let mut auto = Bank::new(m.clone(), BankParams::default()).unwrap();
    let mut off = Bank::new(
        m.clone(),
        BankParams {
            phase: PhaseMode::Off,
            ..BankParams::default()
        },
    )
    .unwrap();
    for (k, r) in rs.iter().enumerate() {
        let ea = auto.step(r).unwrap();
        let eo = off.step(r).unwrap();
        assert!(!eo.phase_used);
        if k + 1 < PHASE_AUTO_READS {
            assert!(ea.phase_used);
        } else {
            // Switched, replayed: from here on exactly the phase-less bank.
            assert!(!ea.phase_used);
            assert_eq!(ea, eo, "read {k}");
        }
    }
    // Phase "off" ignores whatever phase is reported.
    let mut off2 = Bank::new(
        m.clone(),
        BankParams {
            phase: PhaseMode::Off,
            ..BankParams::default()
        },
    )
    .unwrap();
    let mut off3 = off2.clone();
    for r in &rs {
        let a = off2.step(r).unwrap();
        let b = off3
            .step(&ProbeRead {
                phase_deg: 123.0,
                ..*r
            })
            .unwrap();
        assert_eq!(a, b);
    }
    // A varying phase keeps it on.
    let mut auto2 = Bank::new(m.clone(), BankParams::default()).unwrap();
    for r in reads(&m, 5.0, 8, |_| 0.1) {
        assert!(auto2.step(&r).unwrap().phase_used);
    }
}

#[test]
fn a_perfectly_still_single_channel_reader_keeps_its_phase() {
    let m = model();
    let z = m.predict(0.1, 866_500);
    let r = ProbeRead {
        t_s: 0.0,
        rssi_dbm: z.rssi_dbm.round(),
        phase_deg: z.phase_rad.to_degrees().round(),
        freq_khz: 866_500,
    };
    let mut bank = Bank::new(m, BankParams::default()).unwrap();
    for k in 0..40 {
        let e = bank
            .step(&ProbeRead {
                t_s: 0.1 * k as f64,
                ..r
            })
            .unwrap();
        assert!(e.phase_used, "read {k}");
    }
}

#[test]
fn offline_selection_is_the_largest_final_weight() {
    let m = model();
    let mut bank = Bank::new(m.clone(), BankParams::default()).unwrap();
    for r in reads(&m, 10.0, 9, |t| 0.08 + 0.002 * t) {
        bank.step(&r).unwrap();
    }
    let best = bank.best_slot();
    let bw = bank.hypothesis(best).unwrap().log_weight;
    assert_eq!(bw, 0.0);
    for i in 0..bank.params().hypotheses {
        if let Some(h) = bank.hypothesis(i) {
            assert!(h.log_weight <= bw);
        }
    }
    assert!((bank.hypothesis(best).unwrap().d_m - 0.1).abs() < 0.01);
}

#[test]
fn chi2_quantiles_are_close() {
    // χ²(16) at p = 1e-3: 39.25; χ²(2) at p = 0.05: 5.99.
    assert!((chi2_quantile(16.0, 1e-3) - 39.25).abs() < 0.5);
    assert!((chi2_quantile(2.0, 0.05) - 5.99).abs() < 0.2);
}

/// Re-seeding puts a candidate where the recent reads point: reads of a still target at
/// 12 cm, a re-seeding from them, and the grid's best interior minimum is within a grid step
/// or two of 12 cm, with phase and without.
#[test]
fn reseeding_finds_the_distance_the_reads_point_to() {
    let m = model();
    let rs = reads(&m, 3.0, 11, |_| 0.12);
    for phase_on in [true, false] {
        let mut bank = HypothesisBank::<Ukf>::new(m.clone(), BankParams::default()).unwrap();
        bank.phase_undecided = false;
        bank.phase_on = phase_on;
        for r in &rs {
            let _ = bank.step(r);
        }
        bank.reseed(0.0);
        let p = &bank.params;
        let step = (p.d_ceiling_m - p.d_floor_m) / (GRID as f64 - 1.0);
        let best = bank.cands[0];
        assert!(
            (best - 0.12).abs() <= 2.0 * step,
            "phase {phase_on}: best candidate {best} m"
        );
        // The costs are sums of squares over the reads of the last second, so they are
        // non-negative and smallest near the truth.
        assert!(bank.grid_cost.iter().all(|&c| c >= 0.0));
    }
}

/// The spawned "motion changed" hypotheses: held, restarted (fast and slow) and agile at the
/// selected distance; turned (the selected velocity reversed) and steady (the selected state,
/// level with it) only while the selection clearly moves, steady only from a moving selection.
#[test]
fn spawning_adds_turned_and_steady_hypotheses_only_while_moving() {
    let spawn_from = |motion: Motion, v_mps: f64, sd_v_mps: f64| {
        let mut bank = HypothesisBank::<Ukf>::new(model(), BankParams::default()).unwrap();
        bank.slots.iter_mut().for_each(|s| *s = None);
        bank.slots[0] = Some(Hypothesis::new(
            Ukf::init(0.15, v_mps, Cov2::diag(1e-6, sd_v_mps * sd_v_mps)),
            motion,
            0.0,
            Origin::Initial,
            0.0,
        ));
        bank.selected = 0;
        bank.spawn(1.0);
        bank
    };
    let spawned = |motion: Motion, v_mps: f64, sd_v_mps: f64| {
        spawn_from(motion, v_mps, sd_v_mps)
            .live()
            .filter(|(_, h)| h.origin == Origin::Spawned)
            .map(|(_, h)| (h.motion, h.filter.mean(), h.log_w))
            .collect::<Vec<_>>()
    };
    let moving = spawned(Motion::Moving, 0.01, 0.001);
    assert_eq!(moving.len(), 6, "{moving:?}");
    for (motion, [d, _], log_w) in &moving {
        assert_eq!(*d, 0.15, "{motion:?} spawned away from the selection");
        // Only the steady one starts level with the selection; the motion changes start behind.
        assert_eq!(*log_w == 0.0, *motion == Motion::Steady, "{moving:?}");
    }
    let turned = |s: &[(Motion, [f64; 2], f64)]| {
        s.iter()
            .any(|(m, [_, v], _)| *m == Motion::Moving && (*v + 0.01).abs() < 1e-15)
    };
    let steady = |s: &[(Motion, [f64; 2], f64)]| {
        s.iter()
            .any(|(m, [_, v], _)| *m == Motion::Steady && *v == 0.01)
    };
    assert!(turned(&moving), "{moving:?}");
    assert!(steady(&moving), "{moving:?}");
    assert!(moving.iter().any(|(m, _, _)| *m == Motion::Held));
    // Restarted twice at v = 0: fast (σ_v0) and slow (a quarter of it).
    let sv0 = BankParams::default().sigma_v0_mps;
    let mut restart_sds: Vec<f64> = spawn_from(Motion::Moving, 0.01, 0.001)
        .live()
        .filter(|(_, h)| h.motion == Motion::Moving && h.filter.mean()[1] == 0.0)
        .map(|(_, h)| h.filter.cov().vv.sqrt())
        .collect();
    restart_sds.sort_by(f64::total_cmp);
    assert_eq!(restart_sds.len(), 2, "{restart_sds:?}");
    assert!(
        (restart_sds[0] - 0.25 * sv0).abs() < 1e-12,
        "{restart_sds:?}"
    );
    assert!((restart_sds[1] - sv0).abs() < 1e-12, "{restart_sds:?}");
    assert!(moving
        .iter()
        .any(|(m, [_, v], _)| *m == Motion::Agile && *v == 0.01));
    // 1 cm/s known to ±1 cm/s: it may be still, there is no direction to reverse, and a hold
    // is the held hypothesis' to estimate.
    let unsure = spawned(Motion::Moving, 0.01, 0.01);
    assert_eq!(unsure.len(), 4, "{unsure:?}");
    assert!(!turned(&unsure) && !steady(&unsure), "{unsure:?}");
    // An agile selection is turned, but not made steady (nor agile again).
    let agile = spawned(Motion::Agile, 0.01, 0.001);
    assert_eq!(agile.len(), 4, "{agile:?}");
    assert!(turned(&agile) && !steady(&agile), "{agile:?}");
}

#[test]
fn the_robust_estimate_is_the_selected_branch_moment_matched() {
    // The selection at 15 cm, a held sibling at 15.2 cm with half its weight, and a hypothesis
    // on another branch (9 cm further) nearly level with it.
    let estimate = |bank_mode: BankMode| {
        let params = BankParams {
            bank: bank_mode,
            ..BankParams::default()
        };
        let mut bank = HypothesisBank::<Ukf>::new(model(), params).unwrap();
        bank.slots.iter_mut().for_each(|s| *s = None);
        let mut put = |i: usize, d: f64, v: f64, motion: Motion, log_w: f64| {
            let p = Cov2::diag(1e-6, 4e-6);
            bank.slots[i] = Some(Hypothesis::new(
                Ukf::init(d, v, p),
                motion,
                log_w,
                Origin::Initial,
                0.0,
            ));
        };
        put(0, 0.15, 0.01, Motion::Moving, 0.0);
        put(1, 0.152, 0.0, Motion::Held, 0.5f64.ln());
        put(2, 0.24, 0.0, Motion::Moving, -0.1);
        bank.selected = 0;
        bank.estimate(1.0)
    };
    let e = estimate(BankMode::Robust);
    let (w0, w1) = (1.0f64, 0.5f64);
    let d: f64 = (w0 * 0.15 + w1 * 0.152) / (w0 + w1);
    let v: f64 = (w0 * 0.01) / (w0 + w1);
    let var_d = 1e-6 + (w0 * (0.15 - d).powi(2) + w1 * (0.152 - d).powi(2)) / (w0 + w1);
    let var_v = 4e-6 + (w0 * (0.01 - v).powi(2) + w1 * v * v) / (w0 + w1);
    assert!((e.d_m - d).abs() < 1e-15, "{e:?} vs d {d}");
    assert!((e.v_mps - v).abs() < 1e-15, "{e:?} vs v {v}");
    assert!((e.d_sd_m - var_d.sqrt()).abs() < 1e-12, "{e:?}");
    assert!((e.v_sd_mps - var_v.sqrt()).abs() < 1e-12, "{e:?}");
    // `hyp` and `conf` stay the selected hypothesis' own: 1 of 1 + 0.5 + e^-0.1.
    assert_eq!(e.hyp, 0);
    assert!(
        (e.conf - 1.0 / (1.5 + (-0.1f64).exp())).abs() < 1e-12,
        "{e:?}"
    );
    // The paper's bank reports the selected instance alone.
    let p = estimate(BankMode::Paper);
    assert_eq!((p.d_m, p.v_mps), (0.15, 0.01));
    assert!((p.d_sd_m - 1e-3).abs() < 1e-15 && (p.v_sd_mps - 2e-3).abs() < 1e-15);
}

#[test]
fn a_hypothesis_spanning_phase_branches_is_not_selected() {
    // A tight hypothesis at 43 cm and, 4 nats ahead of it, one at 18 cm whose distance sd
    // (51 mm) spans more than half a phase branch (λ/8 ≈ 43 mm).
    let bank_with = |selected: usize| {
        let mut bank = HypothesisBank::<Ukf>::new(model(), BankParams::default()).unwrap();
        bank.slots.iter_mut().for_each(|s| *s = None);
        let mut put = |i: usize, d: f64, sd: f64, log_w: f64| {
            bank.slots[i] = Some(Hypothesis::new(
                Ukf::init(d, 0.0, Cov2::diag(sd * sd, 1e-4)),
                Motion::Moving,
                log_w,
                Origin::Initial,
                0.0,
            ));
        };
        put(0, 0.43, 0.010, -4.0);
        put(1, 0.18, 0.051, 0.0);
        bank.selected = selected;
        bank
    };
    let half_branch_m = 0.5 * PI_F / (2.0 * Model::beta(866_500));
    assert!((half_branch_m - 0.0433).abs() < 1e-3, "{half_branch_m}");
    let mut bank = bank_with(0);
    let leader = bank.rebase_and_prune(0.0, 1.0, half_branch_m);
    assert_eq!(leader, Some(0), "the vague leader is not eligible");
    // A selection that has grown vague gives way to the eligible leader at once.
    let bank = bank_with(1);
    assert_eq!(bank.select(0, half_branch_m), 0);
    // Without the phase there are no branches: the largest weight leads.
    let mut bank = bank_with(0);
    assert_eq!(bank.rebase_and_prune(0.0, 1.0, f64::INFINITY), Some(1));
}

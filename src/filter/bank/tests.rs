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
fn reads(model: &Model, seconds: f64, seed: u64, d: impl Fn(f64) -> f64) -> Vec<Read> {
    reads_sigma(model, seconds, seed, 2.0, d)
}

/// [`reads`] with phase noise `sigma_phase_deg` before quantization.
fn reads_sigma(
    model: &Model,
    seconds: f64,
    seed: u64,
    sigma_phase_deg: f64,
    d: impl Fn(f64) -> f64,
) -> Vec<Read> {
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
            Read {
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

/// |a − b| ≤ rel·max(|a|, |b|) (or both tiny).
fn close(a: f64, b: f64, rel: f64) -> bool {
    (a - b).abs() <= rel * a.abs().max(b.abs()).max(1e-300)
}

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
/// bank uses for each read, holds. With phase noise 2° (as assumed or less) that R is the
/// configured one throughout; with 5° the bank inflates it.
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
    let mut inflated = 0;
    let mut max_phase_scale: f64 = 1.0;
    for (k, r) in rs.iter().enumerate() {
        let noise = bank.meas_noise();
        assert!(noise.var_rssi >= configured.var_rssi);
        assert!(noise.var_phase >= configured.var_phase);
        if noise != configured {
            inflated += 1;
        }
        max_phase_scale = max_phase_scale.max(noise.var_phase / configured.var_phase);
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
        // Every slot still holding its original hypothesis matches its reference (the bank
        // steps them side by side, `soa`: the same arithmetic but for an ulp or two in ln and
        // sin/cos, so a relative 1e-9 over the whole run).
        for (i, f) in refs.iter().enumerate() {
            if let Some(h) = bank.hypothesis(i) {
                if h.age as usize == k + 1 && ok[i] {
                    let [d, v] = f.mean();
                    let p = f.cov();
                    assert!(close(h.d_m, d, 1e-9), "slot {i} read {k}: {} {d}", h.d_m);
                    assert!(
                        close(h.v_mps, v, 1e-9),
                        "slot {i} read {k}: {} {v}",
                        h.v_mps
                    );
                    assert!(close(h.cov.dd, p.dd, 1e-9), "slot {i} read {k}");
                    assert!(close(h.cov.dv, p.dv, 1e-9), "slot {i} read {k}");
                    assert!(close(h.cov.vv, p.vv, 1e-9), "slot {i} read {k}");
                    compared += 1;
                }
            }
        }
    }
    assert!(compared >= 500, "only {compared} comparisons");
    if sigma_phase_deg <= p.sigma_phase_deg {
        assert!(max_phase_scale < 1.1, "phase R inflated ×{max_phase_scale}");
    } else {
        assert!(inflated > 100, "R inflated on only {inflated} reads");
    }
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
        Read {
            rssi_dbm: f64::NAN,
            ..rs[0]
        },
        Read {
            rssi_dbm: 200.0,
            ..rs[0]
        },
        Read {
            phase_deg: 400.0,
            ..rs[0]
        },
        Read {
            t_s: f64::INFINITY,
            ..rs[0]
        },
        Read {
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
    let rs: Vec<Read> = reads(&m, 30.0, 7, |t| 0.05 + 0.004 * t)
        .into_iter()
        .map(|r| Read {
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
            .step(&Read {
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
    let r = Read {
        t_s: 0.0,
        rssi_dbm: z.rssi_dbm.round(),
        phase_deg: z.phase_rad.to_degrees().round(),
        freq_khz: 866_500,
    };
    let mut bank = Bank::new(m, BankParams::default()).unwrap();
    for k in 0..40 {
        let e = bank
            .step(&Read {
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

use crate::filter::soa::ReferenceOnly;

/// The whole bank on the side-by-side path against the same bank on the reference filters
/// alone, over a run that tracks, jumps (lost, re-seeded), spawns and merges, with phase and
/// phase-less: every estimate agrees to a relative 1e-9 and every discrete decision (state,
/// selected slot, number of hypotheses) is the same.
fn fast_path_equals_reference_path<F: Filter + std::fmt::Debug>(phase: PhaseMode, n_f: usize) {
    let m = model();
    let rs = reads_sigma(&m, 60.0, 11, 2.0, |t| {
        if t < 20.0 {
            0.06
        } else if t < 40.0 {
            // A jump (lost, re-seeded), then a slow motion away.
            0.17
        } else {
            0.17 + 0.004 * (t - 40.0)
        }
    });
    let p = BankParams {
        phase,
        hypotheses: n_f,
        ..BankParams::default()
    };
    let (ca, _) = assert_fast_equals_reference::<F>(&m, &rs, p);
    // The run went through the merge and spawn paths, and with phase the recovery ones (on
    // RSSI alone the jump is within what the track explains).
    assert!(ca.merged >= 1 && ca.spawned >= 1, "{ca:?}");
    if phase != PhaseMode::Off {
        assert!(ca.lost >= 1 && ca.reseeds >= 1, "{phase:?}: {ca:?}");
    }
}

/// Steps a fast bank and a bank on the reference filters one by one over `rs`, and asserts
/// that they agree as [`fast_path_equals_reference_path`] says. Returns the fast bank's counters
/// and how many of its steps left some of their lanes, not all, to the reference filter:
/// [stepping copies, stepping in place].
fn assert_fast_equals_reference<F: Filter + std::fmt::Debug>(
    m: &Model,
    rs: &[Read],
    p: BankParams,
) -> (BankCounters, [usize; 2]) {
    let mut fast = HypothesisBank::<F>::new(m.clone(), p.clone()).unwrap();
    let mut reference = HypothesisBank::<ReferenceOnly<F>>::new(m.clone(), p).unwrap();
    let mut worst: f64 = 0.0;
    let mut mixed = [0; 2];
    for (k, r) in rs.iter().enumerate() {
        let live_before = fast.live.clone();
        let in_place = fast.steps_in_place(live_before.count());
        let (a, b) = (fast.step(r), reference.step(r));
        // Whether this step left some lanes to the reference filter and took the others.
        let lanes = if in_place { &fast.states } else { &fast.lanes };
        let stepped: Vec<bool> = (0..lanes.len())
            .filter(|&j| !in_place || live_before.contains(j))
            .map(|j| lanes.done(j).is_some())
            .collect();
        if stepped.contains(&true) && stepped.contains(&false) {
            mixed[usize::from(in_place)] += 1;
        }
        match (a, b) {
            (Ok(a), Ok(b)) => {
                assert_eq!(
                    (a.state, a.hyp, a.hyps, a.phase_used),
                    (b.state, b.hyp, b.hyps, b.phase_used),
                    "read {k}"
                );
                for (x, y) in [(a.d_m, b.d_m), (a.v_mps, b.v_mps), (a.d_sd_m, b.d_sd_m)] {
                    assert!(close(x, y, 1e-9), "read {k}: {a:?} {b:?}");
                    worst = worst.max((x - y).abs());
                }
                assert!((a.conf - b.conf).abs() < 1e-9, "read {k}");
            }
            (a, b) => assert_eq!(a.is_ok(), b.is_ok(), "read {k}: {a:?} {b:?}"),
        }
    }
    let (ca, cb) = (fast.counters(), reference.counters());
    assert_eq!(format!("{ca:?}"), format!("{cb:?}"));
    assert!(worst < 1e-9, "worst {worst}");
    (ca, mixed)
}

/// The fast path leaves a lane in the near-field table's range to the reference filter: with a
/// table and a target that moves in and out of it, steps take some lanes on the fast path and
/// leave the others, stepping in place (every slot live, at first) and stepping copies (few
/// live), and the bank still equals the one on the reference filters.
#[test]
fn a_fast_path_that_leaves_some_lanes_equals_the_reference_path() {
    let m = Model::new(ModelParams {
        near_field: vec![
            (0.01, 2.0, 0.2),
            (0.02, 1.2, 0.1),
            (0.035, 0.5, 0.04),
            (0.05, 0.0, 0.0),
        ],
        near_field_below_m: 0.05,
        ..ModelParams::default()
    })
    .unwrap();
    let rs = reads_sigma(&m, 40.0, 5, 2.0, |t| 0.075 - 0.04 * (t * 0.4).cos());
    fn run<F: Filter + std::fmt::Debug>(m: &Model, rs: &[Read]) {
        let p = BankParams {
            hypotheses: 200,
            ..BankParams::default()
        };
        let (_, mixed) = assert_fast_equals_reference::<F>(m, rs, p);
        assert!(
            mixed[1] >= 1 && mixed[0] >= 10,
            "{}: {mixed:?} (copies, in place)",
            std::any::type_name::<F>()
        );
    }
    run::<Ukf>(&m, &rs);
    run::<Ekf>(&m, &rs);
}

#[test]
fn ukf_fast_path_equals_the_reference_path() {
    fast_path_equals_reference_path::<Ukf>(PhaseMode::On, 200);
    fast_path_equals_reference_path::<Ukf>(PhaseMode::Off, 50);
}

#[test]
fn ekf_fast_path_equals_the_reference_path() {
    fast_path_equals_reference_path::<Ekf>(PhaseMode::On, 200);
    fast_path_equals_reference_path::<Ekf>(PhaseMode::Off, 50);
}

/// Stepping the states in place (nearly every slot live) gives the same bits as stepping
/// copies of the live ones side by side: a bank that always copies agrees with the default
/// one on every estimate and every hypothesis, bit for bit, through a run whose first reads
/// have every slot live and whose later ones have few.
#[test]
fn stepping_in_place_gives_the_bits_of_stepping_copies() {
    fn run<F: Filter + std::fmt::Debug>() {
        let m = model();
        let rs = reads_sigma(&m, 20.0, 11, 2.0, |t| 0.06 + 0.003 * t);
        let mut in_place = HypothesisBank::<F>::new(m.clone(), BankParams::default()).unwrap();
        let mut copies = HypothesisBank::<F>::new(m, BankParams::default()).unwrap();
        copies.dense_eighths = 9;
        let (mut dense_reads, mut sparse_reads, mut dense_merges) = (0, 0, 0);
        for (k, r) in rs.iter().enumerate() {
            let merged = in_place.counters.merged;
            let dense = in_place.steps_in_place(in_place.live());
            if dense {
                dense_reads += 1;
            } else {
                sparse_reads += 1;
            }
            let (a, b) = (in_place.step(r), copies.step(r));
            if dense {
                // The merges of a dense step: the copying bank's walk makes them one by one.
                dense_merges += in_place.counters.merged - merged;
            }
            assert_eq!(format!("{a:?}"), format!("{b:?}"), "read {k}");
            for i in 0..in_place.len() {
                let (a, b) = (in_place.hypothesis(i), copies.hypothesis(i));
                assert_eq!(format!("{a:?}"), format!("{b:?}"), "read {k} slot {i}");
            }
        }
        assert!(
            dense_reads >= 1 && dense_merges >= 1 && sparse_reads >= 100,
            "{dense_reads} {dense_merges} {sparse_reads}"
        );
    }
    run::<Ukf>();
    run::<Ekf>();
}

/// The merge of a dense bank (every slot tested, 64 to a word of bits) merges what the walk
/// over the live slots merges, in the same order: the same live set, count and weights, bit
/// for bit, with dead slots, NaN states and banks of 7 to 200 slots (last words part full).
#[test]
fn the_dense_merge_equals_the_walk_over_the_live_slots() {
    use crate::filter::Cov2;
    let m = model();
    let mut rng = ChaCha8Rng::seed_from_u64(5);
    let mut merged = 0;
    for trial in 0..60 {
        let n = [200, 64, 130, 7][trial % 4];
        let p = BankParams {
            hypotheses: n,
            ..BankParams::default()
        };
        let mut dense = HypothesisBank::<Ukf>::new(m.clone(), p).unwrap();
        dense.live.fill();
        let sel = rng.next_u32() as usize % n;
        dense.selected = sel;
        for i in 0..n {
            let r = rng.next_u32();
            // A third near the selection's (0.05 m, 0 m/s), within 0.25 of its sds.
            let near = r % 3 == 0 || i == sel;
            let d = match (near, r % 97 == 0 && i != sel) {
                (_, true) => f64::NAN,
                (true, _) => 0.05 + f64::from(r % 7) * 2e-5,
                (false, _) => 0.02 + f64::from(r % 1000) * 1e-4,
            };
            let v = f64::from(r % 5) * 4e-4;
            dense.states.set_state(i, [d, v], Cov2::diag(1e-6, 1e-4));
            dense.slots.w[i] = -f64::from(r % 50) * 0.37;
            if r % 23 == 0 && i != sel && n > 7 {
                dense.live.set(i, false);
            }
        }
        let mut walk = dense.clone();
        walk.dense_eighths = 9;
        assert!(dense.steps_in_place(dense.live()) && !walk.steps_in_place(walk.live()));
        dense.merge_duplicates();
        walk.merge_duplicates();
        assert_eq!(dense.live, walk.live, "trial {trial}");
        assert_eq!(dense.counters.merged, walk.counters.merged, "trial {trial}");
        for i in 0..n {
            assert_eq!(
                dense.slots.w[i].to_bits(),
                walk.slots.w[i].to_bits(),
                "trial {trial}, slot {i}"
            );
        }
        merged += dense.counters.merged;
    }
    assert!(merged >= 60 * 20, "{merged}");
}

/// A dense bank's passes (the credit of each step, rebase and prune, the leader, the merge and
/// its re-referencing, the estimate's weights) over every slot 64 at a time give what the walks
/// over the live slots give, bit for bit: random banks of 7 to 200 slots with dead slots, NaN
/// states, slots out of range, fresh slots on probation and weights near the floor, pruning on
/// and off, stepped five reads with phase. Every slot's state, weight, age, last innovations and
/// window sums, the live set, the counters and the estimates agree.
#[test]
fn the_dense_passes_equal_the_walks_over_the_live_slots() {
    use crate::filter::Cov2;
    let m = model();
    let rs = reads(&m, 1.0, 3, |t| 0.06 + 0.01 * t);
    let mut rng = ChaCha8Rng::seed_from_u64(17);
    let (mut pruned, mut out_of_range, mut merged, mut dense_steps, mut full_words) =
        (0, 0, 0, 0, 0);
    for trial in 0..120 {
        let n = [200, 64, 130, 7][trial % 4];
        let p = BankParams {
            hypotheses: n,
            phase: PhaseMode::On,
            prune: trial % 2 == 1,
            prune_nats: 30.0,
            ..BankParams::default()
        };
        let mut dense = HypothesisBank::<Ukf>::new(m.clone(), p).unwrap();
        for i in 0..n {
            let r = rng.next_u32();
            let d = match r % 61 {
                0 => f64::NAN,
                1 => 0.5 * dense.params.d_floor_m,
                2 => 2.0 * dense.params.d_ceiling_m,
                _ => 0.02 + f64::from(r % 1000) * 2e-4,
            };
            let v = (f64::from(r % 9) - 4.0) * 1e-3;
            dense.states.set_state(i, [d, v], Cov2::diag(1e-6, 1e-4));
            // Some near the floor of the weights, some just above the pruning bound.
            dense.slots.w[i] = -f64::from(r % 1000) * [0.037, 1.01][(r >> 10) as usize % 2];
            let fresh = r % 5 == 0;
            dense
                .slots
                .start(i, dense.slots.w[i], fresh, fresh && r % 2 == 0);
            dense.slots.age[i] = (r >> 12) % 5;
            // Every third bank starts with every slot live (whole words of live slots).
            if r % 29 == 0 && n > 7 && trial % 3 != 0 {
                dense.live.set(i, false);
            }
        }
        let mut walk = dense.clone();
        walk.dense_eighths = 9;
        for (k, r) in rs[..5].iter().enumerate() {
            full_words += (0..dense.live.words())
                .filter(|&k| dense.live.word(k) == u64::MAX)
                .count();
            if dense.steps_in_place(dense.live()) {
                dense_steps += 1;
            }
            let (a, b) = (dense.step(r), walk.step(r));
            let at = format!("trial {trial}, read {k}");
            assert_eq!(format!("{a:?}"), format!("{b:?}"), "{at}");
            assert_eq!(dense.live, walk.live, "{at}");
            assert_eq!(
                format!("{:?}", dense.counters),
                format!("{:?}", walk.counters)
            );
            for i in 0..n {
                let (sa, sb) = (&dense.slots, &walk.slots);
                let bits = |s: &Slots| [s.w[i], s.nis_rssi[i], s.nis_phase[i]].map(f64::to_bits);
                assert_eq!(bits(sa), bits(sb), "{at}, slot {i}");
                assert_eq!(sa.age[i], sb.age[i], "{at}, slot {i}");
                assert_eq!(
                    format!("{:?}", dense.hypothesis(i)),
                    format!("{:?}", walk.hypothesis(i)),
                    "{at}, slot {i}"
                );
                if dense.live.contains(i) {
                    let w = (sa.age[i] as usize).min(dense.params.lost_window);
                    let (x, y) = (dense.window_n(i, w), walk.window_n(i, w));
                    assert_eq!((x.0.to_bits(), x.1), (y.0.to_bits(), y.1), "{at}, slot {i}");
                }
            }
        }
        pruned += dense.counters.pruned;
        out_of_range += dense.counters.out_of_range;
        merged += dense.counters.merged;
    }
    // The passes met what they test for.
    eprintln!("{dense_steps} dense steps, {full_words} full words, {pruned} pruned, {out_of_range} out of range, {merged} merged");
    assert!(
        dense_steps >= 100
            && full_words >= 50
            && pruned >= 100
            && out_of_range >= 100
            && merged >= 50,
        "{dense_steps} {full_words} {pruned} {out_of_range} {merged}"
    );
}

/// The estimate's weights: the live slots' weights in slot order (whole words of live slots
/// copied at once), e^(w − w_max) and their sum, the same bits in every build this CPU runs as
/// the walk over the live slots with `exp_weight` one at a time, on live sets with whole words,
/// part-full last words and NaN weights.
#[test]
fn live_weights_equal_the_walk_in_every_build() {
    use crate::filter::soa::Width;
    let mut rng = ChaCha8Rng::seed_from_u64(23);
    for trial in 0..40 {
        let n = [200, 64, 130, 7, 1][trial % 5];
        let mut live = LiveSet::new(n);
        live.fill();
        let w: Vec<f64> = (0..n)
            .map(|_| {
                let r = rng.next_u32();
                if r % 53 == 0 {
                    f64::NAN
                } else {
                    -f64::from(r % 3000) * 0.37
                }
            })
            .collect();
        for i in 0..n {
            if trial % 3 != 0 && rng.next_u32() % 4 == 0 {
                live.set(i, false);
            }
        }
        let walk: Vec<f64> = live.iter().map(|i| w[i]).collect();
        let wmax = walk.iter().fold(f64::NEG_INFINITY, |m, &x| m.max(x));
        let exps: Vec<f64> = walk.iter().map(|&x| vmath::exp_weight(x - wmax)).collect();
        let total = slots::sum_in_four(&exps);
        for width in Width::available() {
            let mut buf = vec![0.0; n];
            let (h, m, t) = slots::live_weights(&live, &w, &mut buf, width);
            assert_eq!(h, walk.len(), "trial {trial}, {width:?}");
            assert_eq!(m.to_bits(), wmax.to_bits(), "trial {trial}, {width:?}");
            assert_eq!(t.to_bits(), total.to_bits(), "trial {trial}, {width:?}");
            let got: Vec<u64> = buf[..h].iter().map(|x| x.to_bits()).collect();
            let want: Vec<u64> = exps.iter().map(|x| x.to_bits()).collect();
            assert_eq!(got, want, "trial {trial}, {width:?}");
        }
    }
}

/// Re-seeding's grid costs from the per-channel tables equal the model evaluated at every grid
/// distance for every recent read (what re-seeding did before the tables), phase on and off.
#[test]
fn reseed_grid_costs_equal_the_model_evaluated_directly() {
    use crate::model::wrap_phase_residual;
    let m = model();
    let rs = reads(&m, 3.0, 11, |t| 0.05 + 0.04 * t);
    for phase_on in [true, false] {
        let mut bank = HypothesisBank::<Ukf>::new(m.clone(), BankParams::default()).unwrap();
        bank.phase_undecided = false;
        bank.phase_on = phase_on;
        for r in &rs {
            let _ = bank.step(r);
        }
        bank.reseed();
        let p = bank.params.clone();
        let step = (p.d_ceiling_m - p.d_floor_m) / (GRID as f64 - 1.0);
        let mut want = vec![0.0; GRID];
        let newest = (bank.recent_next + MAX_WINDOW - 1) % MAX_WINDOW;
        let t_new = bank.recent[newest].t_s;
        for j in 0..bank.recent_len {
            let r = bank.recent[(newest + MAX_WINDOW - j) % MAX_WINDOW];
            if t_new - r.t_s > 1.0 && j > 0 {
                break;
            }
            let ch = bank.model.channel(r.freq_khz);
            let ph = wrap_mod_pi(r.phase_deg.to_radians());
            for (g, c) in want.iter_mut().enumerate() {
                let (zr, zp) = ch.predict_unwrapped(p.d_floor_m + step * g as f64);
                *c += (r.rssi_dbm - zr).powi(2) / bank.noise.var_rssi;
                if phase_on {
                    *c += wrap_phase_residual(ph - zp).powi(2) / bank.noise.var_phase;
                }
            }
        }
        for (g, (&got, &want)) in bank.grid_cost.iter().zip(&want).enumerate() {
            assert!(
                close(got, want, 1e-12),
                "phase {phase_on}, grid point {g}: {got} against {want}"
            );
        }
        assert_eq!(bank.grid_tables.len(), 4, "one table per channel read");
    }
}

/// A stream of ever new frequencies does not grow the re-seeding tables past their bound, and
/// a channel whose table was replaced is rebuilt with the same values.
#[test]
fn reseed_tables_are_bounded_and_rebuilt_when_replaced() {
    let m = model();
    let mut bank = HypothesisBank::<Ukf>::new(m, BankParams::default()).unwrap();
    let mut first = None;
    for k in 0..200u32 {
        let r = Read {
            t_s: k as f64 * 2.0, // one read per re-seeding span
            rssi_dbm: -60.0,
            phase_deg: 90.0,
            freq_khz: 840_000 + 500 * k,
        };
        bank.push_recent(&r);
        bank.reseed();
        if k == 0 {
            first = Some(bank.grid_cost.clone());
        }
        assert!(
            bank.grid_tables.len() <= 64,
            "{} tables",
            bank.grid_tables.len()
        );
    }
    assert_eq!(bank.grid_tables.len(), 64);
    // 840 MHz again, long after its table was replaced.
    bank.push_recent(&Read {
        t_s: 1000.0,
        rssi_dbm: -60.0,
        phase_deg: 90.0,
        freq_khz: 840_000,
    });
    bank.reseed();
    assert_eq!(Some(bank.grid_cost.clone()), first);
}

proptest::proptest! {
    /// `sum_in_four` is the fold below four values, bit for bit, and within the rounding bound
    /// of a sum in any order above: |error| ≤ (n − 1)·u·Σ|x| (u = 2⁻⁵³), against a compensated
    /// sum (Neumaier's) that is exact to well below that here.
    #[test]
    fn sum_in_four_is_a_sum(x in proptest::collection::vec(0.0f64..1.0, 0..300)) {
        // From +0, as `sum_in_four`'s sums start (std's `sum` starts at −0, which only an
        // empty slice shows; the estimate's never is).
        let fold = x.iter().fold(0.0, |s, &v| s + v);
        let got = slots::sum_in_four(&x);
        if x.len() < 4 {
            proptest::prop_assert_eq!(got.to_bits(), fold.to_bits());
        }
        let (mut sum, mut c) = (0.0f64, 0.0f64);
        for &v in &x {
            let t = sum + v;
            c += if sum.abs() >= v.abs() { (sum - t) + v } else { (v - t) + sum };
            sum = t;
        }
        let exact = sum + c;
        let bound = x.len().saturating_sub(1) as f64 * f64::EPSILON / 2.0 * x.iter().sum::<f64>();
        proptest::prop_assert!((got - exact).abs() <= bound * 1.01, "{} {} {}", got, exact, bound);
    }

    /// `largest` (four running maxima) is the one-by-one fold's value, bit for bit, whatever
    /// the length and order, with NaNs and signed zeros among the values.
    #[test]
    fn largest_is_the_fold_of_max(
        x in proptest::collection::vec(
            proptest::prop_oneof![
                -1e3f64..1.0,
                proptest::strategy::Just(f64::NAN),
                proptest::strategy::Just(-0.0),
                proptest::strategy::Just(0.0),
                proptest::strategy::Just(f64::NEG_INFINITY),
            ],
            0..40,
        )
    ) {
        let fold = x.iter().fold(f64::NEG_INFINITY, |m, &w| m.max(w));
        let got = largest(&x);
        // ±0 compare equal under max, so either may come out; otherwise the same bits.
        if fold == 0.0 {
            proptest::prop_assert_eq!(got, 0.0);
        } else {
            proptest::prop_assert_eq!(got.to_bits(), fold.to_bits());
        }
    }
}

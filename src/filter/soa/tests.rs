use super::*;
use crate::filter::{Ekf, Ukf};
use crate::model::{wrap_mod_pi, Model, ModelParams};

/// Reads of a target moving over [0.02, 0.62] m (the phase wraps every ~8.6 cm), four
/// channels, quantized as the M6e reports them.
fn trajectory(m: &Model) -> Vec<(f64, f64, f64, u32)> {
    let chans = [865_700, 866_300, 866_900, 867_500];
    (0..600)
        .map(|i| {
            let t = i as f64 * 0.1;
            let d = 0.32 - 0.3 * (t / 6.0).cos();
            let f = chans[i % 4];
            let z = m.predict(d, f);
            // Deterministic "noise": the reads are not on the model's curve.
            let wobble = ((i * 7919) % 13) as f64 - 6.0;
            (
                t,
                (z.rssi_dbm + 0.1 * wobble).round(),
                (z.phase_rad.to_degrees() + 0.5 * wobble)
                    .round()
                    .rem_euclid(180.0),
                f,
            )
        })
        .collect()
}

fn close(a: f64, b: f64, rel: f64) -> bool {
    (a - b).abs() <= rel * a.abs().max(b.abs()).max(1e-300)
}

/// From the same states, every lane the kernel handles gets what the reference filter
/// gets (relative 1e-9), and every lane where the reference repairs, errs or the model is
/// floored or in its near-field table is left untouched for the reference. The states are
/// those of hypotheses spread over [0.001, 1.5] m following a real run, including ones
/// that leave the range, have a covariance needing repair, or are not finite.
fn kernel_matches_reference<F: Filter>(m: &Model, phase: bool) -> (usize, usize) {
    let noise = MeasNoise {
        var_rssi: 0.25,
        var_phase: 2f64.to_radians().powi(2),
    };
    let n = 97;
    let mut filters: Vec<F> = (0..n)
        .map(|i| {
            let d = 0.001 + 1.5 * i as f64 / n as f64;
            let p = match i % 17 {
                // Indefinite (the reference repairs it).
                3 => Cov2 {
                    dd: 1e-4,
                    dv: 2e-3,
                    vv: 1e-4,
                },
                // Not finite (the reference refuses it).
                5 => Cov2::diag(f64::NAN, 1e-4),
                // Wide: sigma points far apart, some under the floor.
                7 => Cov2::diag(0.04, 1e-2),
                _ => Cov2::diag(1e-5 * (1 + i % 5) as f64, 1e-4),
            };
            F::init(d, 0.0, p)
        })
        .collect();
    let mut lanes = Lanes::with_capacity(n);
    let (mut handled, mut deferred) = (0, 0);
    let mut t_prev = 0.0;
    for (t, rssi, phase_deg, f) in trajectory(m) {
        let dt = t - t_prev;
        t_prev = t;
        let q = 1e-4 * dt;
        let obs = Observation {
            rssi_dbm: rssi,
            phase_rad: phase.then(|| wrap_mod_pi(phase_deg.to_radians())),
        };
        let ch = m.channel(f);
        lanes.clear();
        for (i, flt) in filters.iter().enumerate() {
            lanes.push(i as u32, flt.mean(), flt.cov());
        }
        F::step_lanes(&mut lanes, dt, q, &obs, &ch, &noise);
        for j in 0..lanes.len() {
            let flt = &mut filters[lanes.tag(j) as usize];
            let before = (flt.mean(), flt.cov());
            let want = flt.step(dt, q, &obs, &ch, &noise);
            match lanes.done(j) {
                Some(inn) => {
                    handled += 1;
                    let want = want.expect("the kernel handled a lane the reference refuses");
                    let ([d, v], p) = lanes.state(j);
                    let [d0, v0] = flt.mean();
                    let p0 = flt.cov();
                    for (a, b) in [
                        (d, d0),
                        (v, v0),
                        (p.dd, p0.dd),
                        (p.dv, p0.dv),
                        (p.vv, p0.vv),
                        (inn.nis, want.nis),
                        (inn.nis_rssi, want.nis_rssi),
                        (inn.nis_phase, want.nis_phase),
                    ] {
                        assert!(close(a, b, 1e-9), "t={t} lane {j}: {a} vs {b}");
                    }
                    assert_eq!(inn.dim, want.dim);
                }
                None => {
                    deferred += 1;
                    // (Debug: NaN ≠ NaN, but it prints the same.)
                    assert_eq!(
                        format!("{:?}", lanes.state(j)),
                        format!("{before:?}"),
                        "a deferred lane was changed"
                    );
                }
            }
            // Keep the run going: a refused or lost hypothesis restarts somewhere.
            let [d, _] = flt.mean();
            if want.is_err() || !(0.0..2.0).contains(&d) || !flt.cov().is_finite() {
                *flt = F::init(
                    0.001 + 1.5 * (j as f64 / n as f64),
                    0.0,
                    Cov2::diag(1e-4, 1e-4),
                );
            }
        }
    }
    (handled, deferred)
}

fn wrapped_model() -> Model {
    // φ0 puts the phase wrap (0 ≡ π) right at 10 cm on 866.5 MHz.
    let base = Model::new(ModelParams::default()).unwrap();
    let phi = base.predict(0.1, 866_500).phase_rad;
    Model::new(ModelParams {
        phi0_rad: -phi,
        ..ModelParams::default()
    })
    .unwrap()
}

#[test]
fn ukf_kernel_matches_the_reference_ukf() {
    for m in [Model::new(ModelParams::default()).unwrap(), wrapped_model()] {
        for phase in [true, false] {
            let (handled, deferred) = kernel_matches_reference::<Ukf>(&m, phase);
            // Almost everything on the fast path, and the rare paths exercised.
            assert!(handled > 50_000, "{handled}");
            assert!(deferred > 10, "{deferred}");
        }
    }
}

#[test]
fn ekf_kernel_matches_the_reference_ekf() {
    for m in [Model::new(ModelParams::default()).unwrap(), wrapped_model()] {
        for phase in [true, false] {
            let (handled, deferred) = kernel_matches_reference::<Ekf>(&m, phase);
            assert!(handled > 50_000, "{handled}");
            assert!(deferred > 10, "{deferred}");
        }
    }
}

#[test]
fn near_field_lanes_go_to_the_reference() {
    let m = Model::new(ModelParams {
        near_field: vec![(0.01, 1.0, 0.1), (0.03, 0.5, 0.05), (0.05, 0.0, 0.0)],
        ..ModelParams::default()
    })
    .unwrap();
    let mut lanes = Lanes::with_capacity(2);
    lanes.push(0, [0.02, 0.0], Cov2::diag(1e-6, 1e-6));
    lanes.push(1, [0.2, 0.0], Cov2::diag(1e-6, 1e-6));
    let obs = Observation {
        rssi_dbm: -60.0,
        phase_rad: Some(1.0),
    };
    let noise = MeasNoise {
        var_rssi: 0.25,
        var_phase: 0.01,
    };
    let ch = m.channel(866_500);
    Ukf::step_lanes(&mut lanes, 0.1, 1e-6, &obs, &ch, &noise);
    assert!(lanes.done(0).is_none() && lanes.done(1).is_some());
    lanes.clear();
    lanes.push(0, [0.02, 0.0], Cov2::diag(1e-6, 1e-6));
    Ekf::step_lanes(&mut lanes, 0.1, 1e-6, &obs, &ch, &noise);
    assert!(lanes.done(0).is_none());
}

/// A step of any number of lanes, on every build: the padding (copies of the last lane,
/// up to a multiple of 8) leaves the count as it was, and each lane gets the bits it gets
/// stepped alone.
#[test]
fn padding_changes_no_lane_and_not_the_count() {
    let m = wrapped_model();
    let noise = MeasNoise {
        var_rssi: 0.25,
        var_phase: 0.002,
    };
    let obs = Observation {
        rssi_dbm: -58.0,
        phase_rad: Some(1.2),
    };
    let ch = m.channel(866_900);
    let state = |i: usize| ([0.02 + 0.031 * i as f64, 0.01], Cov2::diag(1e-5, 1e-4));
    let bits = |x: ([f64; 2], Cov2)| [x.0[0], x.0[1], x.1.dd, x.1.dv, x.1.vv].map(f64::to_bits);
    for w in Width::available() {
        for ekf in [false, true] {
            let step = if ekf { ekf_step_lanes } else { ukf_step_lanes };
            for n in 1..=17 {
                let mut lanes = Lanes::with_capacity(n);
                lanes.set_width(w);
                for i in 0..n {
                    let (x, p) = state(i);
                    lanes.push(i as u32, x, p);
                }
                step(&mut lanes, 0.05, 1e-7, &obs, &ch, &noise);
                assert_eq!(lanes.len(), n);
                for i in 0..n {
                    let mut alone = Lanes::with_capacity(1);
                    alone.set_width(w);
                    let (x, p) = state(i);
                    alone.push(0, x, p);
                    step(&mut alone, 0.05, 1e-7, &obs, &ch, &noise);
                    assert!(lanes.done(i).is_some(), "{w:?} n={n} lane {i}");
                    assert_eq!(bits(lanes.state(i)), bits(alone.state(0)), "{w:?} n={n}");
                    assert_eq!(
                        lanes.done(i).map(|inn| inn.nis.to_bits()),
                        alone.done(0).map(|inn| inn.nis.to_bits())
                    );
                }
            }
        }
    }
}

#[test]
fn every_kernel_is_found_whole_in_the_executable() {
    for kernel in [Kernel::Ukf, Kernel::Ekf] {
        for &width in &Width::available() {
            for phase in [false, true] {
                for n in [1, 8, 200] {
                    let r = kernel_code(kernel, width, n, phase);
                    let entry = kernel_entry(kernel, width_for(width, n), phase);
                    assert!(
                        r.start <= entry && entry < r.end,
                        "{kernel:?} {width:?} n={n} phase {phase}: {r:?}, entry {entry:#x}"
                    );
                    // A kernel is kilobytes of code (the baseline's dispatcher, with both
                    // kernels inlined, tens of them), not the executable.
                    assert!((1 << 10..128 << 10).contains(&r.len()), "{r:?}");
                }
            }
        }
    }
    // Below AVX512_MIN_LANES the AVX-512 build steps with the AVX2 kernel.
    if Width::available().contains(&Width::Avx512) {
        let small = kernel_code(Kernel::Ukf, Width::Avx512, 8, true);
        assert_eq!(small, kernel_code(Kernel::Ukf, Width::Avx2, 8, true));
        assert_ne!(small, kernel_code(Kernel::Ukf, Width::Avx512, 200, true));
    }
}

#[test]
#[should_panic(expected = "capacity 3 used up")]
fn the_capacity_is_what_was_asked_for_not_the_padding() {
    let mut lanes = Lanes::with_capacity(3);
    for i in 0..4 {
        lanes.push(i, [0.1, 0.0], Cov2::diag(1e-5, 1e-4));
    }
}

/// Every build of the kernels this CPU runs (AVX2, AVX-512) gives the baseline's bits (no
/// fused multiply-add, no library calls): the results do not depend on the CPU.
#[test]
fn every_build_agrees_with_the_baseline_bit_for_bit() {
    let widths = Width::available();
    if widths.len() == 1 {
        eprintln!("only the baseline build runs on this CPU: nothing to compare");
        return;
    }
    let m = wrapped_model();
    let noise = MeasNoise {
        var_rssi: 0.25,
        var_phase: 0.002,
    };
    // Not a multiple of 8 or 4: the padding runs too.
    let n = 203;
    let mut base = Lanes::with_capacity(n);
    base.set_width(Width::Baseline);
    let mut wide: Vec<Lanes> = widths[1..]
        .iter()
        .map(|&w| {
            let mut l = Lanes::with_capacity(n);
            l.set_width(w);
            l
        })
        .collect();
    for i in 0..n {
        let d = 0.004 + 0.9 * i as f64 / n as f64;
        let p = Cov2::diag(1e-6 * (1 + i % 7) as f64, 1e-4);
        base.push(i as u32, [d, 0.01], p);
        for l in &mut wide {
            l.push(i as u32, [d, 0.01], p);
        }
    }
    let bits = |x: ([f64; 2], Cov2)| [x.0[0], x.0[1], x.1.dd, x.1.dv, x.1.vv].map(f64::to_bits);
    let mut t_prev = 0.0;
    for (t, rssi, phase_deg, f) in trajectory(&m) {
        let (dt, ch) = (t - t_prev, m.channel(f));
        t_prev = t;
        for phase in [Some(wrap_mod_pi(phase_deg.to_radians())), None] {
            let obs = Observation {
                rssi_dbm: rssi,
                phase_rad: phase,
            };
            for ekf in [false, true] {
                let step = if ekf { ekf_step_lanes } else { ukf_step_lanes };
                step(&mut base, dt, 1e-6 * dt, &obs, &ch, &noise);
                for l in &mut wide {
                    step(l, dt, 1e-6 * dt, &obs, &ch, &noise);
                    for j in 0..n {
                        let w = l.width();
                        assert_eq!(
                            bits(l.state(j)),
                            bits(base.state(j)),
                            "{w:?} t={t} lane {j}"
                        );
                        assert_eq!(
                            l.done(j).map(|i| i.nis.to_bits()),
                            base.done(j).map(|i| i.nis.to_bits()),
                            "{w:?} t={t} lane {j}"
                        );
                    }
                }
            }
        }
    }
}

/// The bank's weights give the same bits in every build this CPU runs as `exp_weight` one at
/// a time, at every count (the vector loops' remainders too), NaN and the floor included.
#[test]
fn exp_weights_give_the_same_bits_in_every_build() {
    let mut x: Vec<f64> = (0..203).map(|i| -(i as f64) * 3.7 - 0.01).collect();
    x[5] = f64::NAN;
    x[17] = 0.0;
    x[40] = -1e3;
    x[41] = vmath::EXP_MIN;
    for n in [0, 1, 3, 4, 7, 8, 9, 64, 200, 203] {
        let wmax = -0.5;
        let want: Vec<u64> = x[..n]
            .iter()
            .map(|&w| vmath::exp_weight(w - wmax).to_bits())
            .collect();
        for width in Width::available() {
            let mut got = x[..n].to_vec();
            exp_weights(&mut got, wmax, width);
            let got: Vec<u64> = got.iter().map(|v| v.to_bits()).collect();
            assert_eq!(got, want, "{width:?}, {n} weights");
        }
    }
}

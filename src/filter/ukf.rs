//! One unscented Kalman filter instance (paper Sec. III-B, eqs. 13-18): the readable reference.
//!
//! Augmented state x_a = [d, v, n_Δv] (n_a = 3) with mean [d̂, v̂, 0] and covariance
//! diag(P, σ_Δv²·Δt); 2n_a + 1 = 7 sigma points m_a ± √(n_a + κ)·(columns of the Cholesky
//! factor), κ = 3 − n_a = 0 (Julier & Uhlmann's choice for a Gaussian prior, the paper's
//! ref. [18]), so the centre point has weight κ/(n_a + κ) = 0 and the others 1/(2(n_a + κ)) = 1/6.
//!
//! The phase is known only modulo π: the predicted phase is the weighted circular mean modulo π
//! (points on both sides of the wrap average to the wrap, not to the far side) and every phase
//! residual is wrapped into (−π/2, π/2] (docs/estimator.md).

use super::linalg::{inv_sym2, Cov2};
use super::{Filter, FilterError, Innovation, MeasNoise, Observation};
use crate::model::{mean_mod_pi_from_directions, wrap_phase_residual, Channel};

/// Dimension of the augmented state [d, v, n_Δv].
pub const N_A: usize = 3;
/// Number of sigma points, 2n_a + 1.
pub const N_SIGMA: usize = 2 * N_A + 1;
/// κ = 3 − n_a (so n_a + κ = 3).
pub const KAPPA: f64 = 3.0 - N_A as f64;

/// Sigma-point weights: ω_0 = κ/(n_a + κ), ω_i = 1/(2(n_a + κ)).
const W0: f64 = KAPPA / (N_A as f64 + KAPPA);
const WI: f64 = 0.5 / (N_A as f64 + KAPPA);

#[inline]
fn weight(i: usize) -> f64 {
    if i == 0 {
        W0
    } else {
        WI
    }
}

/// One UKF over x = [d (m), v (m/s)].
#[derive(Debug, Clone, PartialEq)]
pub struct Ukf {
    x: [f64; 2],
    p: Cov2,
}

impl Filter for Ukf {
    fn init(d_m: f64, v_mps: f64, p: Cov2) -> Ukf {
        Ukf { x: [d_m, v_mps], p }
    }

    fn mean(&self) -> [f64; 2] {
        self.x
    }

    fn cov(&self) -> Cov2 {
        self.p
    }

    fn step(
        &mut self,
        dt_s: f64,
        q_vv: f64,
        obs: &Observation,
        ch: &Channel<'_>,
        noise: &MeasNoise,
    ) -> Result<Innovation, FilterError> {
        // Eq. 13: sigma points of the augmented Gaussian, m_a ± √(n_a + κ)·(columns of the
        // augmented Cholesky factor blockdiag(L, σ_n)): (l11, l21, 0), (0, l22, 0), (0, 0, σ_n).
        let ((l11, l21, l22), _) = self.p.cholesky_or_repair()?;
        let sn = q_vv.max(0.0).sqrt();
        let c = (N_A as f64 + KAPPA).sqrt();
        let cols = [[l11, l21, 0.0], [0.0, l22, 0.0], [0.0, 0.0, sn]];
        // Eq. 14: the dynamics A_a = [A, B] (d' = d + Δt·v, v' = v + n) on each point. They
        // are linear, so point i is the propagated mean ± the propagated column.
        let [d, v] = self.x;
        let centre = [d + dt_s * v, v];
        let mut offs = [[0.0f64; 2]; N_A];
        for (o, col) in offs.iter_mut().zip(cols.iter()) {
            *o = [c * (col[0] + dt_s * col[1]), c * (col[1] + col[2])];
        }
        let mut xi = [[0.0f64; 2]; N_SIGMA];
        xi[0] = centre;
        for k in 0..N_A {
            xi[1 + k] = [centre[0] + offs[k][0], centre[1] + offs[k][1]];
            xi[1 + N_A + k] = [centre[0] - offs[k][0], centre[1] - offs[k][1]];
        }
        // Eqs. 15-16: predicted mean and covariance.
        let mut xm = [0.0; 2];
        for (i, p) in xi.iter().enumerate() {
            xm[0] += weight(i) * p[0];
            xm[1] += weight(i) * p[1];
        }
        let mut pp = Cov2::diag(0.0, 0.0);
        for (i, p) in xi.iter().enumerate() {
            let (a, b) = (p[0] - xm[0], p[1] - xm[1]);
            pp.dd += weight(i) * a * a;
            pp.dv += weight(i) * a * b;
            pp.vv += weight(i) * b * b;
        }

        // Expected measurement at each point. The noise column leaves d' at the centre (n
        // enters v only), so h is needed at the centre and at centre ± the first two offsets.
        let (zc, zpm) = ch.predict_around(centre[0], [offs[0][0], offs[1][0]]);
        let mut z = [zc; N_SIGMA];
        for k in 0..2 {
            z[1 + k] = zpm[k].0;
            z[1 + N_A + k] = zpm[k].1;
        }
        let mut zr_mean = 0.0;
        let (mut zp_cos, mut zp_sin) = (0.0, 0.0);
        for (i, zi) in z.iter().enumerate() {
            zr_mean += weight(i) * zi.0;
            // κ = 0: the centre point weighs nothing (and costs no trigonometry).
            if weight(i) != 0.0 {
                let (s, c) = (2.0 * zi.1).sin_cos();
                zp_cos += weight(i) * c;
                zp_sin += weight(i) * s;
            }
        }
        // The predicted phase is the weighted circular mean modulo π, arg(Σ ω_i e^{2jZ_i})/2
        // (points on both sides of the wrap average to the wrap). When the points cover the
        // whole circle that mean does not exist: then each point's phase is unwrapped around
        // the centre point's and averaged.
        let zp_mean = mean_mod_pi_from_directions(zp_cos, zp_sin, 1.0).unwrap_or_else(|| {
            let dev: f64 = (0..N_SIGMA)
                .map(|i| weight(i) * wrap_phase_residual(z[i].1 - zc.1))
                .sum();
            zc.1 + dev
        });
        let mut zr = [0.0; N_SIGMA];
        let mut ep = [0.0; N_SIGMA];
        for (i, zi) in z.iter().enumerate() {
            zr[i] = zi.0;
            ep[i] = wrap_phase_residual(zi.1 - zp_mean);
        }

        let x_new;
        let p_new;
        let nis;
        let nis_rssi;
        let nis_phase;
        let ln_det_s;
        let s_diag;
        let dim;
        match obs.phase_rad {
            Some(phase) => {
                let (mut srr, mut srp, mut spp) = (noise.var_rssi, 0.0, noise.var_phase);
                let (mut xd_r, mut xd_p, mut xv_r, mut xv_p) = (0.0, 0.0, 0.0, 0.0);
                for i in 0..N_SIGMA {
                    let w = weight(i);
                    let er = zr[i] - zr_mean;
                    let ep = ep[i];
                    let (ed, ev) = (xi[i][0] - xm[0], xi[i][1] - xm[1]);
                    srr += w * er * er;
                    srp += w * er * ep;
                    spp += w * ep * ep;
                    xd_r += w * ed * er;
                    xd_p += w * ed * ep;
                    xv_r += w * ev * er;
                    xv_p += w * ev * ep;
                }
                let (ia, ib, ic) =
                    inv_sym2(srr, srp, spp).ok_or(FilterError::SingularInnovation)?;
                // Innovation, phase wrapped into (−π/2, π/2].
                let dr = obs.rssi_dbm - zr_mean;
                let dp = wrap_phase_residual(phase - zp_mean);
                // K = P_xz P_zz⁻¹ (eq. 17's gain).
                let k = [
                    [xd_r * ia + xd_p * ib, xd_r * ib + xd_p * ic],
                    [xv_r * ia + xv_p * ib, xv_r * ib + xv_p * ic],
                ];
                x_new = [
                    xm[0] + k[0][0] * dr + k[0][1] * dp,
                    xm[1] + k[1][0] * dr + k[1][1] * dp,
                ];
                // Eq. 18: P = P⁻ − K P_zz Kᵀ, which equals P⁻ − K P_xzᵀ.
                p_new = Cov2 {
                    dd: pp.dd - (k[0][0] * xd_r + k[0][1] * xd_p),
                    dv: pp.dv
                        - 0.5 * (k[0][0] * xv_r + k[0][1] * xv_p + k[1][0] * xd_r + k[1][1] * xd_p),
                    vv: pp.vv - (k[1][0] * xv_r + k[1][1] * xv_p),
                };
                nis = dr * (ia * dr + ib * dp) + dp * (ib * dr + ic * dp);
                nis_rssi = dr * dr / srr;
                nis_phase = dp * dp / spp;
                ln_det_s = (srr * spp - srp * srp).ln();
                s_diag = (srr, spp);
                dim = 2;
            }
            None => {
                let mut srr = noise.var_rssi;
                let (mut xd_r, mut xv_r) = (0.0, 0.0);
                for i in 0..N_SIGMA {
                    let w = weight(i);
                    let er = zr[i] - zr_mean;
                    srr += w * er * er;
                    xd_r += w * (xi[i][0] - xm[0]) * er;
                    xv_r += w * (xi[i][1] - xm[1]) * er;
                }
                if srr.is_nan() || srr <= 0.0 {
                    return Err(FilterError::SingularInnovation);
                }
                let dr = obs.rssi_dbm - zr_mean;
                let (k0, k1) = (xd_r / srr, xv_r / srr);
                x_new = [xm[0] + k0 * dr, xm[1] + k1 * dr];
                p_new = Cov2 {
                    dd: pp.dd - k0 * xd_r,
                    dv: pp.dv - 0.5 * (k0 * xv_r + k1 * xd_r),
                    vv: pp.vv - k1 * xv_r,
                };
                nis = dr * dr / srr;
                nis_rssi = nis;
                nis_phase = 0.0;
                ln_det_s = srr.ln();
                s_diag = (srr, 0.0);
                dim = 1;
            }
        }
        if !(x_new[0].is_finite() && x_new[1].is_finite() && nis.is_finite()) {
            return Err(FilterError::NonFinite);
        }
        // Keep P positive definite: repair now rather than fail at the next step.
        let p_new = if p_new.is_positive_definite() {
            p_new
        } else {
            p_new.repaired()?
        };
        self.x = x_new;
        self.p = p_new;
        Ok(Innovation {
            nis,
            dim,
            nis_rssi,
            nis_phase,
            s_rssi: s_diag.0,
            s_phase: s_diag.1,
            ln_det_s,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::filter::ekf::Ekf;
    use crate::model::{Model, ModelParams};

    fn noise() -> MeasNoise {
        MeasNoise {
            var_rssi: 0.5f64.powi(2),
            var_phase: 5f64.to_radians().powi(2),
        }
    }

    #[test]
    fn prediction_is_the_linear_constant_velocity_model() {
        // With an uninformative measurement (huge R) the step is the prediction alone:
        // x' = A x, P' = A P Aᵀ + Q exactly (the dynamics are linear).
        let m = Model::new(ModelParams::default()).unwrap();
        let ch = m.channel(866_500);
        let p0 = Cov2 {
            dd: 1e-4,
            dv: 2e-6,
            vv: 1e-5,
        };
        let mut u = Ukf::init(0.1, 0.01, p0);
        let big = MeasNoise {
            var_rssi: 1e30,
            var_phase: 1e30,
        };
        let obs = Observation {
            rssi_dbm: -60.0,
            phase_rad: Some(1.0),
        };
        let (dt, q) = (0.5, 4e-6);
        u.step(dt, q, &obs, &ch, &big).unwrap();
        let [d, v] = u.mean();
        assert!((d - (0.1 + dt * 0.01)).abs() < 1e-12);
        assert!((v - 0.01).abs() < 1e-12);
        let p = u.cov();
        let want_dd = p0.dd + 2.0 * dt * p0.dv + dt * dt * p0.vv;
        assert!((p.dd - want_dd).abs() < 1e-12 * want_dd.max(1e-12));
        assert!((p.dv - (p0.dv + dt * p0.vv)).abs() < 1e-15);
        assert!((p.vv - (p0.vv + q)).abs() < 1e-15);
    }

    #[test]
    fn phase_near_the_wrap_is_handled() {
        // Put the phase offset so the true phase sits at the wrap (0 ≡ π): a filter started at
        // the truth must stay there, whichever side of the wrap the reads land on.
        let base = Model::new(ModelParams::default()).unwrap();
        let d_true = 0.1;
        let f = 866_500;
        let phi = base.predict(d_true, f).phase_rad;
        let m = Model::new(ModelParams {
            phi0_rad: -phi,
            ..ModelParams::default()
        })
        .unwrap();
        let ch = m.channel(f);
        let z = m.predict(d_true, f);
        assert!(z.phase_rad < 1e-9 || z.phase_rad > std::f64::consts::PI - 1e-9);
        let mut u = Ukf::init(d_true, 0.0, Cov2::diag(1e-6, 1e-8));
        let mut e = Ekf::init(d_true, 0.0, Cov2::diag(1e-6, 1e-8));
        for k in 0..50 {
            // Alternate reads just below π and just above 0.
            let ph = if k % 2 == 0 {
                0.01
            } else {
                std::f64::consts::PI - 0.01
            };
            let obs = Observation {
                rssi_dbm: z.rssi_dbm,
                phase_rad: Some(ph),
            };
            let iu = u.step(1.0, 1e-8, &obs, &ch, &noise()).unwrap();
            let ie = e.step(1.0, 1e-8, &obs, &ch, &noise()).unwrap();
            assert!(iu.nis < 1.0 && ie.nis < 1.0, "k={k} {iu:?} {ie:?}");
        }
        assert!((u.mean()[0] - d_true).abs() < 1e-3, "{:?}", u.mean());
        assert!((e.mean()[0] - d_true).abs() < 1e-3, "{:?}", e.mean());
    }

    #[test]
    fn converges_from_nearby_and_covariance_stays_spd() {
        let m = Model::new(ModelParams::default()).unwrap();
        let ch = m.channel(866_500);
        let z = m.predict(0.08, 866_500);
        let obs = Observation {
            rssi_dbm: z.rssi_dbm,
            phase_rad: Some(z.phase_rad),
        };
        let mut u = Ukf::init(0.085, 0.0, Cov2::diag(1e-5, 1e-6));
        for _ in 0..30 {
            u.step(1.0, 1e-8, &obs, &ch, &noise()).unwrap();
            assert!(u.cov().cholesky().is_some());
        }
        assert!((u.mean()[0] - 0.08).abs() < 5e-4, "{:?}", u.mean());
        // Phase-less: still a valid step.
        let mut u2 = u.clone();
        let inn = u2
            .step(
                1.0,
                1e-8,
                &Observation {
                    rssi_dbm: z.rssi_dbm,
                    phase_rad: None,
                },
                &ch,
                &noise(),
            )
            .unwrap();
        assert_eq!(inn.dim, 1);
    }

    proptest::proptest! {
        /// Whatever the state, covariance and read, a step gives a finite state with a
        /// positive-definite covariance, or a typed error and the state untouched: never a NaN.
        #[test]
        fn steps_never_produce_nan(
            d in 0.0f64..1.2, v in -0.2f64..0.2,
            sd in 1e-6f64..0.3, sv in 1e-6f64..0.1, rho in -0.99f64..0.99,
            rssi in -90.0f64..-40.0, phase in 0.0f64..std::f64::consts::PI,
            dt in 0.0f64..10.0, q in 0.0f64..1e-4, use_phase in proptest::bool::ANY,
            f in 860_000u32..960_000,
        ) {
            let m = Model::new(ModelParams::default()).unwrap();
            let ch = m.channel(f);
            let p0 = Cov2 { dd: sd * sd, dv: rho * sd * sv, vv: sv * sv };
            let obs = Observation { rssi_dbm: rssi, phase_rad: use_phase.then_some(phase) };
            fn check<F: Filter + std::fmt::Debug>(
                mut flt: F, dt: f64, q: f64, obs: &Observation, ch: &Channel<'_>,
            ) {
                let before = format!("{flt:?}");
                match flt.step(dt, q, obs, ch, &noise()) {
                    Ok(inn) => {
                        let [d, v] = flt.mean();
                        assert!(d.is_finite() && v.is_finite() && inn.nis.is_finite());
                        assert!(inn.nis >= 0.0);
                        assert!(flt.cov().is_positive_definite(), "{:?}", flt.cov());
                    }
                    Err(_) => assert_eq!(format!("{flt:?}"), before),
                }
            }
            check(Ukf::init(d, v, p0), dt, q, &obs, &ch);
            check(Ekf::init(d, v, p0), dt, q, &obs, &ch);
        }
    }

    #[test]
    fn non_finite_covariance_is_a_typed_error_and_leaves_the_state() {
        let m = Model::new(ModelParams::default()).unwrap();
        let ch = m.channel(866_500);
        let mut u = Ukf::init(0.1, 0.0, Cov2::diag(f64::NAN, 1.0));
        let before = u.clone();
        let obs = Observation {
            rssi_dbm: -60.0,
            phase_rad: Some(1.0),
        };
        assert_eq!(
            u.step(1.0, 1e-8, &obs, &ch, &noise()).unwrap_err(),
            FilterError::NonFinite
        );
        assert_eq!(format!("{u:?}"), format!("{before:?}"));
    }
}

//! One extended Kalman filter instance (paper Sec. III-A, eqs. 4-10): the readable reference.
//!
//! The Jacobian H = [[∂RSSI/∂d, 0], [∂φ/∂d, 0]] is the model's analytic derivative
//! ([`crate::model::Model::jacobian`]) rather than the paper's spline of the model; the update
//! uses the Joseph form P = (I − KH) P⁻ (I − KH)ᵀ + K R Kᵀ, which stays symmetric positive
//! semi-definite under rounding where eq. 9 need not.

use super::linalg::{inv_sym2, Cov2};
use super::{Filter, FilterError, Innovation, MeasNoise, Observation};
use crate::model::{wrap_phase_residual, Channel};

/// One EKF over x = [d (m), v (m/s)].
#[derive(Debug, Clone, PartialEq)]
pub struct Ekf {
    x: [f64; 2],
    p: Cov2,
}

impl Filter for Ekf {
    fn init(d_m: f64, v_mps: f64, p: Cov2) -> Ekf {
        Ekf { x: [d_m, v_mps], p }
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
        if !self.p.is_finite() {
            return Err(FilterError::NonFinite);
        }
        // Eqs. 5-6: x⁻ = A x, P⁻ = A P Aᵀ + Q with A = [[1, Δt], [0, 1]], Q = diag(0, q_vv).
        let [d, v] = self.x;
        let xm = [d + dt_s * v, v];
        let p = self.p;
        let pp = Cov2 {
            dd: p.dd + 2.0 * dt_s * p.dv + dt_s * dt_s * p.vv,
            dv: p.dv + dt_s * p.vv,
            vv: p.vv + q_vv.max(0.0),
        };
        let ((zr, zp), jac) = ch.predict_with_jacobian(xm[0]);
        let (hr, hp) = (jac.drssi_dd, jac.dphase_dd);
        // P⁻Hᵀ: H has only a d column, so P⁻Hᵀ = [pp.dd, pp.dv]ᵀ · [hr, hp].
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
                // S = H P⁻ Hᵀ + R.
                let (srr, srp, spp) = (
                    hr * hr * pp.dd + noise.var_rssi,
                    hr * hp * pp.dd,
                    hp * hp * pp.dd + noise.var_phase,
                );
                let (ia, ib, ic) =
                    inv_sym2(srr, srp, spp).ok_or(FilterError::SingularInnovation)?;
                let dr = obs.rssi_dbm - zr;
                let dp = wrap_phase_residual(phase - zp);
                // K = P⁻Hᵀ S⁻¹; row j of P⁻Hᵀ is (pj·hr, pj·hp) with pj = pp.dd or pp.dv.
                let gr = hr * ia + hp * ib;
                let gp = hr * ib + hp * ic;
                let k = [[pp.dd * gr, pp.dd * gp], [pp.dv * gr, pp.dv * gp]];
                x_new = [
                    xm[0] + k[0][0] * dr + k[0][1] * dp,
                    xm[1] + k[1][0] * dr + k[1][1] * dp,
                ];
                // Joseph form. I − KH = [[1 − a, 0], [−b, 1]] with a = K·H[:,0] rows.
                let a = k[0][0] * hr + k[0][1] * hp;
                let b = k[1][0] * hr + k[1][1] * hp;
                let krk = |i: usize, j: usize| {
                    k[i][0] * k[j][0] * noise.var_rssi + k[i][1] * k[j][1] * noise.var_phase
                };
                p_new = joseph(pp, a, b, krk(0, 0), krk(0, 1), krk(1, 1));
                nis = dr * (ia * dr + ib * dp) + dp * (ib * dr + ic * dp);
                nis_rssi = dr * dr / srr;
                nis_phase = dp * dp / spp;
                ln_det_s = (srr * spp - srp * srp).ln();
                s_diag = (srr, spp);
                dim = 2;
            }
            None => {
                let srr = hr * hr * pp.dd + noise.var_rssi;
                if srr.is_nan() || srr <= 0.0 {
                    return Err(FilterError::SingularInnovation);
                }
                let dr = obs.rssi_dbm - zr;
                let k = [pp.dd * hr / srr, pp.dv * hr / srr];
                x_new = [xm[0] + k[0] * dr, xm[1] + k[1] * dr];
                let r = noise.var_rssi;
                p_new = joseph(
                    pp,
                    k[0] * hr,
                    k[1] * hr,
                    k[0] * k[0] * r,
                    k[0] * k[1] * r,
                    k[1] * k[1] * r,
                );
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

/// (I − KH) P (I − KH)ᵀ + K R Kᵀ with I − KH = [[1 − a, 0], [−b, 1]] and K R Kᵀ given by its
/// entries (kr00, kr01, kr11).
#[inline]
fn joseph(p: Cov2, a: f64, b: f64, kr00: f64, kr01: f64, kr11: f64) -> Cov2 {
    let ia = 1.0 - a;
    // M = (I − KH) P: rows (ia·dd, ia·dv), (−b·dd + dv, −b·dv + vv).
    let m00 = ia * p.dd;
    let m01 = ia * p.dv;
    let m10 = -b * p.dd + p.dv;
    let m11 = -b * p.dv + p.vv;
    // M (I − KH)ᵀ: columns of (I − KH)ᵀ are (ia, 0) and (−b, 1).
    Cov2 {
        dd: m00 * ia + kr00,
        dv: 0.5 * ((m10 * ia) + (-m00 * b + m01)) + kr01,
        vv: -m10 * b + m11 + kr11,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::{Model, ModelParams};

    #[test]
    fn joseph_equals_the_simple_form_at_the_optimal_gain() {
        // At the optimal gain (I − KH)P⁻ and the Joseph form agree; check on a scalar-RSSI step.
        let m = Model::new(ModelParams::default()).unwrap();
        let ch = m.channel(866_500);
        let p0 = Cov2 {
            dd: 4e-5,
            dv: 1e-6,
            vv: 1e-6,
        };
        let mut e = Ekf::init(0.1, 0.0, p0);
        let noise = MeasNoise {
            var_rssi: 0.25,
            var_phase: 0.01,
        };
        let obs = Observation {
            rssi_dbm: -59.0,
            phase_rad: None,
        };
        e.step(0.0, 0.0, &obs, &ch, &noise).unwrap();
        let h = m.jacobian(0.1, 866_500).drssi_dd;
        let s = h * h * p0.dd + 0.25;
        let k = [p0.dd * h / s, p0.dv * h / s];
        let simple = Cov2 {
            dd: (1.0 - k[0] * h) * p0.dd,
            dv: (1.0 - k[0] * h) * p0.dv,
            vv: p0.vv - k[1] * h * p0.dv,
        };
        let p = e.cov();
        assert!((p.dd - simple.dd).abs() < 1e-12 * p0.dd);
        assert!((p.dv - simple.dv).abs() < 1e-12 * p0.dd);
        assert!((p.vv - simple.vv).abs() < 1e-12 * p0.dd);
    }

    #[test]
    fn ekf_and_ukf_agree_when_nearly_linear() {
        use crate::filter::Ukf;
        let m = Model::new(ModelParams::default()).unwrap();
        let ch = m.channel(866_500);
        let p0 = Cov2::diag(1e-8, 1e-10);
        let z = m.predict(0.1002, 866_500);
        let obs = Observation {
            rssi_dbm: z.rssi_dbm,
            phase_rad: Some(z.phase_rad),
        };
        let noise = MeasNoise {
            var_rssi: 0.25,
            var_phase: 0.01,
        };
        let mut e = Ekf::init(0.1, 0.0, p0);
        let mut u = Ukf::init(0.1, 0.0, p0);
        let ie = e.step(1.0, 1e-10, &obs, &ch, &noise).unwrap();
        let iu = u.step(1.0, 1e-10, &obs, &ch, &noise).unwrap();
        assert!((e.mean()[0] - u.mean()[0]).abs() < 1e-7);
        assert!(
            (ie.nis - iu.nis).abs() < 1e-2 * ie.nis.max(1e-3),
            "{ie:?} {iu:?}"
        );
    }
}

//! The EKF step (eqs. 5-10, Joseph form) for every lane at once: [`crate::filter::ekf`]'s
//! arithmetic written per lane (see the module above for how the lanes and the builds are laid
//! out).

use super::{result_ok, vmath, Lanes, Shared, K_DB, PAD_LANES};

/// The EKF step (eqs. 5-10, Joseph form) of each lane; see [`crate::filter::ekf`], which this
/// follows operation for operation.
#[inline(always)]
pub(super) fn ekf_lanes<const PHASE: bool>(lanes: &mut Lanes, k: &Shared) {
    with_arrays!(ekf_lanes_of::<PHASE>, k, lanes)
}

/// [`ekf_lanes`] on the arrays, each its own argument, for the same reasons as
/// `ukf_kernel::ukf_lanes_of`.
#[inline(always)]
#[allow(clippy::too_many_arguments)]
fn ekf_lanes_of<const PHASE: bool>(
    k: &Shared,
    d: &mut [f64],
    v: &mut [f64],
    pdd: &mut [f64],
    pdv: &mut [f64],
    pvv: &mut [f64],
    out_nis: &mut [f64],
    out_r: &mut [f64],
    out_p: &mut [f64],
    done: &mut [bool],
) {
    // A step runs a whole number of PAD_LANES ([`Lanes::step_padded`]); with the count's low
    // bits cleared the compiler sees it too, and emits no scalar remainder loop either.
    debug_assert_eq!(d.len() % PAD_LANES, 0, "a kernel runs padded lanes");
    let n = d.len() & !(PAD_LANES - 1);
    // Equal lengths, said once before the loop: no bounds check inside it.
    let (v, pdd, pdv, pvv) = (&mut v[..n], &mut pdd[..n], &mut pdv[..n], &mut pvv[..n]);
    let (out_nis, out_r, out_p) = (&mut out_nis[..n], &mut out_r[..n], &mut out_p[..n]);
    let done = &mut done[..n];
    let dt = k.dt;
    let q = k.q_vv.max(0.0);
    for j in 0..n {
        let (p_dd, p_dv, p_vv) = (pdd[j], pdv[j], pvv[j]);
        let mut ok = (p_dd.abs() <= f64::MAX) & (p_dv.abs() <= f64::MAX) & (p_vv.abs() <= f64::MAX);
        // Eqs. 5-6.
        let (dj, vj) = (d[j], v[j]);
        let xm = [dj + dt * vj, vj];
        let pp_dd = p_dd + 2.0 * dt * p_dv + dt * dt * p_vv;
        let pp_dv = p_dv + dt * p_vv;
        let pp_vv = p_vv + q;
        // `Model::far_field` and `Channel::predict_with_jacobian` at x⁻ (the floor and the
        // near-field table deferred).
        let dd = xm[0];
        ok &= dd >= k.d_min;
        let inv_u = 1.0 / (dd + dd * dd * k.inv_d0);
        let g = k.gamma0 * inv_u;
        let dg = -g * (1.0 + 2.0 * dd * k.inv_d0) * inv_u;
        let theta = k.phi_g0 - 2.0 * k.beta * dd;
        let dtheta = -2.0 * k.beta;
        ok &= theta.abs() <= vmath::SIN_COS_MAX;
        let (s, c) = vmath::sin_cos(theta);
        let x = 1.0 + g * c;
        let y = g * s;
        let mag2 = x * x + y * y;
        // `ln_ok(x² + y²)` implies `atan2_ok(y, x)` (see [`vmath::ln_ok`]).
        ok &= vmath::ln_ok(mag2);
        let dmag2 = 2.0 * (dg * c - g * s * dtheta + g * dg);
        let arg = vmath::atan2(y, x);
        let darg = (dg * s + dtheta * (g * c + g * g)) / mag2;
        let (ln_mag2, arg2, dln, darg2) = (vmath::ln(mag2), 2.0 * arg, dmag2 / mag2, 2.0 * darg);
        let zr = k.rssi0 + K_DB * ln_mag2;
        let zp = arg2 + k.offset;
        let (hr, hp) = (K_DB * dln, darg2);

        let (x_new, p_new, nis, nis_r, nis_p);
        if PHASE {
            let (srr, srp, spp) = (
                hr * hr * pp_dd + k.var_r,
                hr * hp * pp_dd,
                hp * hp * pp_dd + k.var_p,
            );
            let det = srr * spp - srp * srp;
            ok &= (det > 0.0) & (srr > 0.0) & (det.abs() <= f64::MAX);
            let kd = 1.0 / det;
            let (ia, ib, ic) = (spp * kd, -srp * kd, srr * kd);
            let dr = k.rssi - zr;
            let dpr = k.phase - zp;
            ok &= dpr.abs() <= vmath::WRAP_MAX;
            let dp = vmath::wrap_phase_residual(dpr);
            let gr = hr * ia + hp * ib;
            let gp = hr * ib + hp * ic;
            let g = [[pp_dd * gr, pp_dd * gp], [pp_dv * gr, pp_dv * gp]];
            x_new = [
                xm[0] + g[0][0] * dr + g[0][1] * dp,
                xm[1] + g[1][0] * dr + g[1][1] * dp,
            ];
            let a = g[0][0] * hr + g[0][1] * hp;
            let b = g[1][0] * hr + g[1][1] * hp;
            let krk =
                |i: usize, j: usize| g[i][0] * g[j][0] * k.var_r + g[i][1] * g[j][1] * k.var_p;
            p_new = joseph([pp_dd, pp_dv, pp_vv], a, b, krk(0, 0), krk(0, 1), krk(1, 1));
            nis = dr * (ia * dr + ib * dp) + dp * (ib * dr + ic * dp);
            nis_r = dr * dr / srr;
            nis_p = dp * dp / spp;
        } else {
            let srr = hr * hr * pp_dd + k.var_r;
            ok &= srr > 0.0;
            let dr = k.rssi - zr;
            let g = [pp_dd * hr / srr, pp_dv * hr / srr];
            x_new = [xm[0] + g[0] * dr, xm[1] + g[1] * dr];
            let r = k.var_r;
            p_new = joseph(
                [pp_dd, pp_dv, pp_vv],
                g[0] * hr,
                g[1] * hr,
                g[0] * g[0] * r,
                g[0] * g[1] * r,
                g[1] * g[1] * r,
            );
            nis = dr * dr / srr;
            nis_r = nis;
            nis_p = 0.0;
        }
        ok &= result_ok(x_new, p_new, nis);
        d[j] = if ok { x_new[0] } else { dj };
        v[j] = if ok { x_new[1] } else { vj };
        pdd[j] = if ok { p_new[0] } else { p_dd };
        pdv[j] = if ok { p_new[1] } else { p_dv };
        pvv[j] = if ok { p_new[2] } else { p_vv };
        out_nis[j] = nis;
        out_r[j] = nis_r;
        out_p[j] = nis_p;
        done[j] = ok;
    }
}

/// The EKF's Joseph form on [dd, dv, vv] (as `ekf::joseph`).
#[inline(always)]
fn joseph(p: [f64; 3], a: f64, b: f64, kr00: f64, kr01: f64, kr11: f64) -> [f64; 3] {
    let ia = 1.0 - a;
    let m00 = ia * p[0];
    let m01 = ia * p[1];
    let m10 = -b * p[0] + p[1];
    let m11 = -b * p[1] + p[2];
    [
        m00 * ia + kr00,
        0.5 * ((m10 * ia) + (-m00 * b + m01)) + kr01,
        -m10 * b + m11 + kr11,
    ]
}

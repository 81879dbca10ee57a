//! The UKF step (eqs. 13-18) for every lane at once: [`crate::filter::ukf`]'s arithmetic written
//! per lane (see the module above for how the lanes and the builds are laid out).

use super::{result_ok, vmath, Lanes, Shared, PAD_LANES};
use crate::filter::ukf::{KAPPA, N_A, N_SIGMA};

/// Sigma-point weights (as the UKF's): ω_0 = κ/(n_a + κ), ω_i = 1/(2(n_a + κ)).
const W0: f64 = KAPPA / (N_A as f64 + KAPPA);
const WI: f64 = 0.5 / (N_A as f64 + KAPPA);
const W: [f64; N_SIGMA] = [W0, WI, WI, WI, WI, WI, WI];

// κ = 0, so the centre point's weight is 0 and every weighted sum below leaves its term out.
// With finite values that term is ±0, and adding ±0 to a sum that starts at +0 or at a
// variance changes no bit; a lane with a non-finite value is flagged either way. Should κ
// change, this fails to compile rather than give other bits.
const _: () = assert!(W0 == 0.0, "the kernel leaves out the centre point's terms");

/// The UKF step (eqs. 13-18) of each lane; see [`crate::filter::ukf`] for the derivation, which
/// this follows operation for operation.
#[inline(always)]
pub(super) fn ukf_lanes<const PHASE: bool>(lanes: &mut Lanes, k: &Shared) {
    with_arrays!(ukf_lanes_of::<PHASE>, k, lanes)
}

/// [`ukf_lanes`] on the arrays, each its own argument: the compiler then knows that no two
/// overlap (Rust's `&mut`), so it vectorises the loop without checking that at run time, and
/// emits no scalar copy of the whole step to fall back on (which never ran, but was about half
/// of each kernel's code, for the prefetch to ask for). The count's low bits are cleared here,
/// in the kernel: cleared by the caller instead, they brought the AVX-512 remainder loop back
/// (benches/PERFORMANCE.md, ninth round; `scripts/bench.sh` prints the kernels' sizes).
#[inline(always)]
#[allow(clippy::too_many_arguments)]
fn ukf_lanes_of<const PHASE: bool>(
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
    let sn = k.q_vv.max(0.0).sqrt();
    let c = (N_A as f64 + KAPPA).sqrt();
    for j in 0..n {
        // Eq. 13: Cholesky factor of P (the reference repairs a failing one: deferred).
        let (p_dd, p_dv, p_vv) = (pdd[j], pdv[j], pvv[j]);
        let l11 = p_dd.sqrt();
        let l21 = p_dv / l11;
        let s22 = p_vv - l21 * l21;
        let l22 = s22.sqrt();
        let mut ok = (p_dd > 0.0) & (s22 > 0.0);
        let cols = [[l11, l21, 0.0], [0.0, l22, 0.0], [0.0, 0.0, sn]];
        // Eq. 14: the linear dynamics on the centre and the offsets.
        let (dj, vj) = (d[j], v[j]);
        let centre = [dj + dt * vj, vj];
        let mut offs = [[0.0f64; 2]; N_A];
        unrolled!(a in [0, 1, 2] {
            let col = cols[a];
            offs[a] = [c * (col[0] + dt * col[1]), c * (col[1] + col[2])];
        });
        let mut xi = [[0.0f64; 2]; N_SIGMA];
        xi[0] = centre;
        unrolled!(a in [0, 1, 2] {
            xi[1 + a] = [centre[0] + offs[a][0], centre[1] + offs[a][1]];
            xi[1 + N_A + a] = [centre[0] - offs[a][0], centre[1] - offs[a][1]];
        });
        // Eqs. 15-16.
        let mut xm = [0.0; 2];
        unrolled!(i in [1, 2, 3, 4, 5, 6] {
            xm[0] += W[i] * xi[i][0];
            xm[1] += W[i] * xi[i][1];
        });
        let (mut pp_dd, mut pp_dv, mut pp_vv) = (0.0, 0.0, 0.0);
        unrolled!(i in [1, 2, 3, 4, 5, 6] {
            let (a, b) = (xi[i][0] - xm[0], xi[i][1] - xm[1]);
            pp_dd += W[i] * a * a;
            pp_dv += W[i] * a * b;
            pp_vv += W[i] * b * b;
        });
        // The model at the centre and centre ± the first two offsets (`Channel::predict_around`:
        // θ(d_c ± δ) by angle addition), the five in lockstep: each is a long chain of
        // dependent operations, too long for the processor to overlap one with the next when
        // they come one after the other (benches/PERFORMANCE.md, thirteenth round).
        let d_c = centre[0];
        let delta = [offs[0][0], offs[1][0]];
        // θ at the centre, and the angles 2βδ (the same bits as the model's polynomials up
        // to π/4, where no reduction is needed; an ulp or so from the library's beyond 0.8,
        // the model's switch to it).
        let ang = [
            k.phi_g0 - 2.0 * k.beta * d_c,
            2.0 * k.beta * delta[0],
            2.0 * k.beta * delta[1],
        ];
        ok &= ang
            .iter()
            .fold(true, |ok, a| ok & (a.abs() <= vmath::SIN_COS_MAX));
        let (sin, cos) = vmath::sin_cos_n(ang);
        let (sc, cc) = (sin[0], cos[0]);
        let (sd, cd) = ([sin[1], sin[2]], [cos[1], cos[2]]);
        // centre, +δ0, −δ0, +δ1, −δ1.
        let pts_d = [
            d_c,
            d_c + delta[0],
            d_c - delta[0],
            d_c + delta[1],
            d_c - delta[1],
        ];
        let pts_sin = [
            sc,
            sc * cd[0] - cc * sd[0],
            sc * cd[0] + cc * sd[0],
            sc * cd[1] - cc * sd[1],
            sc * cd[1] + cc * sd[1],
        ];
        let pts_cos = [
            cc,
            cc * cd[0] + sc * sd[0],
            cc * cd[0] - sc * sd[0],
            cc * cd[1] + sc * sd[1],
            cc * cd[1] - sc * sd[1],
        ];
        let (pts_z, pts_ok) = k.at_trig_n(pts_d, pts_sin, pts_cos);
        ok &= pts_ok.iter().fold(true, |ok, &o| ok & o);
        let zc = pts_z[0];
        let mut z = [zc; N_SIGMA];
        unrolled!(a in [0, 1] {
            z[1 + a] = pts_z[1 + 2 * a];
            z[1 + N_A + a] = pts_z[2 + 2 * a];
        });
        let mut zr_mean = 0.0;
        unrolled!(i in [1, 2, 3, 4, 5, 6] {
            zr_mean += W[i] * z[i].0;
        });
        // The third column's points have the centre's d, so z = zc there and their terms are
        // W·wrap(zc.1 − zc.1) = +0 (zc.1 is finite in a lane kept: else zp_mean is not, and
        // the check below flags it). A sum from +0 is never −0 under rounding to nearest, so
        // adding +0 changes no bit: they are left out.
        let mut zp_dev = 0.0;
        unrolled!(i in [1, 2, 4, 5] {
            zp_dev += W[i] * vmath::wrap_phase_residual(z[i].1 - zc.1);
        });
        let zp_mean = zc.1 + zp_dev;
        ok &= zp_mean.abs() <= vmath::WRAP_MAX;

        let (x_new, p_new, nis, nis_r, nis_p);
        if PHASE {
            let (mut srr, mut srp, mut spp) = (k.var_r, 0.0, k.var_p);
            let (mut xd_r, mut xd_p, mut xv_r, mut xv_p) = (0.0, 0.0, 0.0, 0.0);
            unrolled!(i in [1, 2, 3, 4, 5, 6] {
                let w = W[i];
                let er = z[i].0 - zr_mean;
                let ep = vmath::wrap_phase_residual(z[i].1 - zp_mean);
                let (ed, ev) = (xi[i][0] - xm[0], xi[i][1] - xm[1]);
                srr += w * er * er;
                srp += w * er * ep;
                spp += w * ep * ep;
                xd_r += w * ed * er;
                xd_p += w * ed * ep;
                xv_r += w * ev * er;
                xv_p += w * ev * ep;
            });
            // `inv_sym2`, its failure deferred.
            let det = srr * spp - srp * srp;
            ok &= (det > 0.0) & (srr > 0.0) & (det.abs() <= f64::MAX);
            let kd = 1.0 / det;
            let (ia, ib, ic) = (spp * kd, -srp * kd, srr * kd);
            let dr = k.rssi - zr_mean;
            let dpr = k.phase - zp_mean;
            ok &= dpr.abs() <= vmath::WRAP_MAX;
            let dp = vmath::wrap_phase_residual(dpr);
            let g = [
                [xd_r * ia + xd_p * ib, xd_r * ib + xd_p * ic],
                [xv_r * ia + xv_p * ib, xv_r * ib + xv_p * ic],
            ];
            x_new = [
                xm[0] + g[0][0] * dr + g[0][1] * dp,
                xm[1] + g[1][0] * dr + g[1][1] * dp,
            ];
            p_new = [
                pp_dd - (g[0][0] * xd_r + g[0][1] * xd_p),
                pp_dv - 0.5 * (g[0][0] * xv_r + g[0][1] * xv_p + g[1][0] * xd_r + g[1][1] * xd_p),
                pp_vv - (g[1][0] * xv_r + g[1][1] * xv_p),
            ];
            nis = dr * (ia * dr + ib * dp) + dp * (ib * dr + ic * dp);
            nis_r = dr * dr / srr;
            nis_p = dp * dp / spp;
        } else {
            let mut srr = k.var_r;
            let (mut xd_r, mut xv_r) = (0.0, 0.0);
            unrolled!(i in [1, 2, 3, 4, 5, 6] {
                let w = W[i];
                let er = z[i].0 - zr_mean;
                srr += w * er * er;
                xd_r += w * (xi[i][0] - xm[0]) * er;
                xv_r += w * (xi[i][1] - xm[1]) * er;
            });
            ok &= srr > 0.0;
            let dr = k.rssi - zr_mean;
            let (k0, k1) = (xd_r / srr, xv_r / srr);
            x_new = [xm[0] + k0 * dr, xm[1] + k1 * dr];
            p_new = [
                pp_dd - k0 * xd_r,
                pp_dv - 0.5 * (k0 * xv_r + k1 * xd_r),
                pp_vv - k1 * xv_r,
            ];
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

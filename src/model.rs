//! The measurement model h(d; params, f): what RSSI and phase the reader should report when the
//! probe tag is `d` metres from the target tag (paper Sec. II, eqs. 1-3).
//!
//! ```text
//! CH(d)  = 1 + Γ e^{-j2βd} / ((1 + d/D0) d),   Γ = Γ0 e^{jΦΓ0}          (eq. 1)
//! RSSI   = RSSI0 + 20 log10 |CH|²                                        (eq. 2)
//! φ      = (-2βD0 + 2 arg CH + φ0) mod π                                 (eq. 3)
//! ```
//!
//! β = 2πf/c comes from each read's own carrier frequency (the reader hops). The far-field formula
//! has a pole at d = 0, so the model never evaluates below `d_floor_m`. Below `near_field_below_m`
//! an optional calibration table (d → RSSI offset, phase offset) is added, interpolated by a
//! natural cubic spline: the paper switches to a near-field model there but never gives it.
//!
//! The model assumes the probe sits at a fixed distance D0 from one reader antenna; its
//! parameters belong to one probe/target pair.
//!
//! Pure: no I/O, no clocks, no allocation after [`Model::new`].

use std::f64::consts::{LN_10, PI};

/// Speed of light in vacuum, m/s.
pub const SPEED_OF_LIGHT_MPS: f64 = 299_792_458.0;

/// Parameters of the model, as in the configuration's `[pair.model]` (docs/interfaces.md).
#[derive(Debug, Clone, PartialEq)]
pub struct ModelParams {
    /// D0: reader antenna to probe tag distance, metres (paper: 1.0 m).
    pub d0_m: f64,
    /// RSSI0: the RSSI with no target tag, dBm (paper: -59.68 dBm).
    pub rssi0_dbm: f64,
    /// Γ0: magnitude of the target tag's reflection factor (paper: 0.02).
    pub gamma0: f64,
    /// ΦΓ0: phase of the target tag's reflection factor, rad (paper: 0.8416 rad).
    pub phi_gamma0_rad: f64,
    /// φ0: the set-up's phase offset, rad (the paper does not give it; 0 by default).
    pub phi0_rad: f64,
    /// Per-channel phase offsets added to φ0: `(freq_khz, offset_rad)`. A channel not listed
    /// gets no extra offset.
    pub channel_phi0_rad: Vec<(u32, f64)>,
    /// Near-field calibration table `(d_m, rssi_offset_db, phase_offset_rad)`, strictly
    /// increasing in `d_m`, at least two rows (or empty: no correction). Interpolated by a
    /// natural cubic spline and added to the far-field model for `d < near_field_below_m`;
    /// held at the end rows outside the table. For a continuous model, end the table with a
    /// zero-offset row at `near_field_below_m`.
    pub near_field: Vec<(f64, f64, f64)>,
    /// Where the near-field table applies: `d < near_field_below_m`, metres.
    pub near_field_below_m: f64,
    /// Physical lower bound on d, metres: the model is evaluated at `max(d, d_floor_m)`, away
    /// from the far-field pole at d = 0.
    pub d_floor_m: f64,
    /// β for every carrier, 1/m, instead of each read's own 2πf/c. The paper's simulations fix
    /// β = 18.16 rad/m (866.5 MHz) whatever the channel; `None` (the daemon, always): from
    /// each read's frequency. Not a configuration key.
    pub fixed_beta_rad_per_m: Option<f64>,
}

impl Default for ModelParams {
    /// The paper's values (Sec. II, Figs. 3-4) and docs/interfaces.md's defaults.
    fn default() -> ModelParams {
        ModelParams {
            d0_m: 1.0,
            rssi0_dbm: -59.68,
            gamma0: 0.02,
            phi_gamma0_rad: 0.8416,
            phi0_rad: 0.0,
            channel_phi0_rad: Vec::new(),
            near_field: Vec::new(),
            near_field_below_m: 0.05,
            d_floor_m: 0.005,
            fixed_beta_rad_per_m: None,
        }
    }
}

/// Why a [`ModelParams`] was refused.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ModelError {
    #[error("model parameter {name} must be finite, got {value}")]
    NotFinite { name: &'static str, value: f64 },
    #[error("model parameter {name} must be > 0, got {value}")]
    NotPositive { name: &'static str, value: f64 },
    #[error("near_field needs at least 2 rows (or none), got {0}")]
    NearFieldTooShort(usize),
    #[error("near_field rows must be strictly increasing in d_m (row {row})")]
    NearFieldNotIncreasing { row: usize },
    #[error("near_field row {row} holds a non-finite or non-positive value")]
    NearFieldBadRow { row: usize },
    #[error("channel_phi0_rad lists {freq_khz} kHz twice")]
    DuplicateChannel { freq_khz: u32 },
    #[error("channel_phi0_rad offset for {freq_khz} kHz is not finite")]
    ChannelNotFinite { freq_khz: u32 },
}

/// What the reader should report at a distance: RSSI in dBm, phase in rad in [0, π).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Prediction {
    pub rssi_dbm: f64,
    /// In [0, π): the reader reports the phase modulo π.
    pub phase_rad: f64,
}

/// The model's derivative in d at one distance and frequency (the EKF's Jacobian column).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Jacobian {
    /// dRSSI/dd, dB per metre.
    pub drssi_dd: f64,
    /// dφ/dd, rad per metre (of the unwrapped phase).
    pub dphase_dd: f64,
}

/// A natural cubic spline through `(x_i, y_i)`, held at the end values outside `[x_0, x_n]`.
#[derive(Debug, Clone, PartialEq)]
struct Spline {
    x: Vec<f64>,
    y: Vec<f64>,
    /// Second derivatives at the knots.
    m: Vec<f64>,
}

impl Spline {
    /// `x` strictly increasing, `x.len() == y.len() >= 2` (checked by the caller).
    fn natural(x: Vec<f64>, y: Vec<f64>) -> Spline {
        let n = x.len();
        let mut m = vec![0.0; n];
        if n > 2 {
            // Tridiagonal system for the interior second derivatives (Thomas algorithm).
            let mut c = vec![0.0; n];
            let mut r = vec![0.0; n];
            for i in 1..n - 1 {
                let h0 = x[i] - x[i - 1];
                let h1 = x[i + 1] - x[i];
                let a = h0 / 6.0;
                let b = (h0 + h1) / 3.0;
                let cc = h1 / 6.0;
                let rhs = (y[i + 1] - y[i]) / h1 - (y[i] - y[i - 1]) / h0;
                let denom = b - a * c[i - 1];
                c[i] = cc / denom;
                r[i] = (rhs - a * r[i - 1]) / denom;
            }
            for i in (1..n - 1).rev() {
                m[i] = r[i] - c[i] * m[i + 1];
            }
        }
        Spline { x, y, m }
    }

    /// Value and derivative at `t`.
    fn eval(&self, t: f64) -> (f64, f64) {
        let n = self.x.len();
        if t <= self.x[0] {
            return (self.y[0], 0.0);
        }
        if t >= self.x[n - 1] {
            return (self.y[n - 1], 0.0);
        }
        // Knot interval by bisection: tables are small, this is branch-light and allocation-free.
        let i = self.x.partition_point(|&xi| xi <= t) - 1;
        let h = self.x[i + 1] - self.x[i];
        let a = (self.x[i + 1] - t) / h;
        let b = (t - self.x[i]) / h;
        let (m0, m1) = (self.m[i], self.m[i + 1]);
        let v = a * self.y[i]
            + b * self.y[i + 1]
            + ((a * a * a - a) * m0 + (b * b * b - b) * m1) * h * h / 6.0;
        let dv = (self.y[i + 1] - self.y[i]) / h
            + (-(3.0 * a * a - 1.0) * m0 + (3.0 * b * b - 1.0) * m1) * h / 6.0;
        (v, dv)
    }
}

/// The measurement model, validated and ready to evaluate (no allocation per call).
#[derive(Debug, Clone, PartialEq)]
pub struct Model {
    params: ModelParams,
    /// 1/D0, 1/m.
    inv_d0: f64,
    /// Near-field RSSI and phase offset splines, when a table is given.
    near_field: Option<(Spline, Spline)>,
}

/// 20 log10(x) = K_DB · ln(x).
const K_DB: f64 = 20.0 / LN_10;

impl Model {
    /// Validates `params` and precomputes the near-field splines.
    pub fn new(params: ModelParams) -> Result<Model, ModelError> {
        let finite = |name, value: f64| {
            if value.is_finite() {
                Ok(())
            } else {
                Err(ModelError::NotFinite { name, value })
            }
        };
        let positive = |name, value: f64| {
            finite(name, value)?;
            if value > 0.0 {
                Ok(())
            } else {
                Err(ModelError::NotPositive { name, value })
            }
        };
        positive("d0_m", params.d0_m)?;
        finite("rssi0_dbm", params.rssi0_dbm)?;
        finite("gamma0", params.gamma0)?;
        finite("phi_gamma0_rad", params.phi_gamma0_rad)?;
        finite("phi0_rad", params.phi0_rad)?;
        positive("near_field_below_m", params.near_field_below_m)?;
        positive("d_floor_m", params.d_floor_m)?;
        if let Some(beta) = params.fixed_beta_rad_per_m {
            positive("fixed_beta_rad_per_m", beta)?;
        }
        for (i, &(f, off)) in params.channel_phi0_rad.iter().enumerate() {
            if !off.is_finite() {
                return Err(ModelError::ChannelNotFinite { freq_khz: f });
            }
            if params.channel_phi0_rad[..i].iter().any(|&(g, _)| g == f) {
                return Err(ModelError::DuplicateChannel { freq_khz: f });
            }
        }
        let near_field = match params.near_field.len() {
            0 => None,
            1 => return Err(ModelError::NearFieldTooShort(1)),
            _ => {
                for (row, &(d, r, p)) in params.near_field.iter().enumerate() {
                    if !(d.is_finite() && d > 0.0 && r.is_finite() && p.is_finite()) {
                        return Err(ModelError::NearFieldBadRow { row });
                    }
                    if row > 0 && d <= params.near_field[row - 1].0 {
                        return Err(ModelError::NearFieldNotIncreasing { row });
                    }
                }
                let x: Vec<f64> = params.near_field.iter().map(|r| r.0).collect();
                let yr = params.near_field.iter().map(|r| r.1).collect();
                let yp = params.near_field.iter().map(|r| r.2).collect();
                Some((Spline::natural(x.clone(), yr), Spline::natural(x, yp)))
            }
        };
        Ok(Model {
            inv_d0: 1.0 / params.d0_m,
            params,
            near_field,
        })
    }

    pub fn params(&self) -> &ModelParams {
        &self.params
    }

    /// The physical lower bound on d the model is evaluated at, metres.
    pub fn d_floor_m(&self) -> f64 {
        self.params.d_floor_m
    }

    /// β = 2πf/c, 1/m, for a carrier of `freq_khz`.
    pub fn beta(freq_khz: u32) -> f64 {
        2.0 * PI * (freq_khz as f64 * 1e3) / SPEED_OF_LIGHT_MPS
    }

    /// The β this model uses for a carrier of `freq_khz`: [`Model::beta`], unless fixed.
    fn beta_for(&self, freq_khz: u32) -> f64 {
        self.params
            .fixed_beta_rad_per_m
            .unwrap_or_else(|| Self::beta(freq_khz))
    }

    /// The constant part of the phase for a channel: -2βD0 + φ0 + the channel's offset, rad.
    fn phase_offset(&self, beta: f64, freq_khz: u32) -> f64 {
        let ch = self
            .params
            .channel_phi0_rad
            .iter()
            .find(|&&(f, _)| f == freq_khz)
            .map_or(0.0, |&(_, o)| o);
        -2.0 * beta * self.params.d0_m + self.params.phi0_rad + ch
    }

    /// The far-field terms at `d` (already floored): ln|CH|², 2 arg CH and their d-derivatives.
    #[inline]
    fn far_field(&self, d: f64, beta: f64) -> (f64, f64, f64, f64) {
        let p = &self.params;
        // CH = 1 + g e^{jθ}, g = Γ0 / ((1 + d/D0) d), θ = ΦΓ0 - 2βd.
        // Divisions are slow and this is the filters' inner loop: one reciprocal, reused.
        let inv_u = 1.0 / (d + d * d * self.inv_d0);
        let g = p.gamma0 * inv_u;
        let dg = -g * (1.0 + 2.0 * d * self.inv_d0) * inv_u;
        let theta = p.phi_gamma0_rad - 2.0 * beta * d;
        let dtheta = -2.0 * beta;
        let (s, c) = theta.sin_cos();
        let x = 1.0 + g * c;
        let y = g * s;
        let mag2 = x * x + y * y; // |CH|² = 1 + 2g cosθ + g²
        let dmag2 = 2.0 * (dg * c - g * s * dtheta + g * dg);
        let arg = y.atan2(x);
        // d arg CH / dd = (x y' - y x') / |CH|²
        let darg = (dg * s + dtheta * (g * c + g * g)) / mag2;
        (mag2.ln(), 2.0 * arg, dmag2 / mag2, 2.0 * darg)
    }

    /// The near-field offsets (RSSI dB, phase rad) and their derivatives at `d` (floored).
    #[inline]
    fn near(&self, d: f64) -> (f64, f64, f64, f64) {
        match &self.near_field {
            Some((sr, sp)) if d < self.params.near_field_below_m => {
                let (r, dr) = sr.eval(d);
                let (ph, dph) = sp.eval(d);
                (r, ph, dr, dph)
            }
            _ => (0.0, 0.0, 0.0, 0.0),
        }
    }

    /// h(d): the RSSI (dBm) and phase (rad, in [0, π)) expected at distance `d_m` on a carrier
    /// of `freq_khz` (eqs. 2-3, noise-free). `d_m` below `d_floor_m` is evaluated at the floor.
    pub fn predict(&self, d_m: f64, freq_khz: u32) -> Prediction {
        let (rssi, phase) = self.predict_unwrapped(d_m, freq_khz);
        Prediction {
            rssi_dbm: rssi,
            phase_rad: wrap_mod_pi(phase),
        }
    }

    /// As [`Model::predict`], but the phase is not reduced modulo π (continuous in d).
    pub fn predict_unwrapped(&self, d_m: f64, freq_khz: u32) -> (f64, f64) {
        let d = d_m.max(self.params.d_floor_m);
        let beta = self.beta_for(freq_khz);
        let (ln_mag2, arg2, _, _) = self.far_field(d, beta);
        let (nr, np, _, _) = self.near(d);
        (
            self.params.rssi0_dbm + K_DB * ln_mag2 + nr,
            arg2 + self.phase_offset(beta, freq_khz) + np,
        )
    }

    /// The analytic derivative of h in d at `d_m` (the EKF's Jacobian). Zero below `d_floor_m`,
    /// where the model is held constant.
    pub fn jacobian(&self, d_m: f64, freq_khz: u32) -> Jacobian {
        if d_m < self.params.d_floor_m {
            return Jacobian {
                drssi_dd: 0.0,
                dphase_dd: 0.0,
            };
        }
        let beta = self.beta_for(freq_khz);
        let (_, _, dln, darg2) = self.far_field(d_m, beta);
        let (_, _, dnr, dnp) = self.near(d_m);
        Jacobian {
            drssi_dd: K_DB * dln + dnr,
            dphase_dd: darg2 + dnp,
        }
    }

    /// Prediction and Jacobian at once (one evaluation of the transcendental functions).
    pub fn predict_with_jacobian(&self, d_m: f64, freq_khz: u32) -> (Prediction, Jacobian) {
        let ((rssi_dbm, phase), jac) = self.channel(freq_khz).predict_with_jacobian(d_m);
        let pred = Prediction {
            rssi_dbm,
            phase_rad: wrap_mod_pi(phase),
        };
        (pred, jac)
    }

    /// A channel's evaluator with β and the phase offset precomputed, for the filters' inner
    /// loops (the same numbers as [`Model::predict`]).
    pub fn channel(&self, freq_khz: u32) -> Channel<'_> {
        let beta = self.beta_for(freq_khz);
        Channel {
            model: self,
            beta,
            offset_rad: self.phase_offset(beta, freq_khz),
        }
    }
}

/// An (RSSI dBm, phase rad) pair, the phase not reduced modulo π.
pub type RssiPhase = (f64, f64);

/// The model on one carrier frequency: see [`Model::channel`].
#[derive(Debug, Clone, Copy)]
pub struct Channel<'a> {
    model: &'a Model,
    beta: f64,
    offset_rad: f64,
}

impl<'a> Channel<'a> {
    /// The model this channel evaluates.
    pub fn model(&self) -> &'a Model {
        self.model
    }

    /// β = 2πf/c of this carrier, 1/m.
    pub fn beta(&self) -> f64 {
        self.beta
    }

    /// The constant part of the phase on this carrier, −2βD0 + φ0 + the channel's offset, rad.
    pub fn offset_rad(&self) -> f64 {
        self.offset_rad
    }
}

impl Channel<'_> {
    /// RSSI (dBm) and phase (rad, not reduced modulo π) at `d_m`, floored as in
    /// [`Model::predict`].
    #[inline]
    pub fn predict_unwrapped(&self, d_m: f64) -> (f64, f64) {
        let m = self.model;
        let d = d_m.max(m.params.d_floor_m);
        let (ln_mag2, arg2, _, _) = m.far_field(d, self.beta);
        let (nr, np, _, _) = m.near(d);
        (
            m.params.rssi0_dbm + K_DB * ln_mag2 + nr,
            arg2 + self.offset_rad + np,
        )
    }

    /// RSSI (dBm) and phase (rad, not reduced) at `d_c` and at `d_c ± δ` for each δ in
    /// `deltas`: `(centre, [(plus, minus); N])`. The same numbers as
    /// [`Channel::predict_unwrapped`] (to rounding), with less trigonometry: θ(d_c ± δ) =
    /// θ(d_c) ∓ 2βδ, so sin and cos follow from the angle-addition formulas. This is what the
    /// UKF's symmetric sigma points need.
    #[inline]
    pub fn predict_around<const N: usize>(
        &self,
        d_c: f64,
        deltas: [f64; N],
    ) -> (RssiPhase, [(RssiPhase, RssiPhase); N]) {
        let floor = self.model.params.d_floor_m;
        let theta_c = self.model.params.phi_gamma0_rad - 2.0 * self.beta * d_c;
        let (sc, cc) = theta_c.sin_cos();
        let centre = if d_c >= floor {
            self.at_trig(d_c, sc, cc)
        } else {
            self.predict_unwrapped(d_c)
        };
        let mut out = [((0.0, 0.0), (0.0, 0.0)); N];
        for (o, &delta) in out.iter_mut().zip(deltas.iter()) {
            let (dp, dm) = (d_c + delta, d_c - delta);
            if dp >= floor && dm >= floor {
                let (sd, cd) = (2.0 * self.beta * delta).sin_cos();
                // θ+ = θc − 2βδ, θ− = θc + 2βδ.
                let plus = self.at_trig(dp, sc * cd - cc * sd, cc * cd + sc * sd);
                let minus = self.at_trig(dm, sc * cd + cc * sd, cc * cd - sc * sd);
                *o = (plus, minus);
            } else {
                *o = (self.predict_unwrapped(dp), self.predict_unwrapped(dm));
            }
        }
        (centre, out)
    }

    /// RSSI and phase at `d` (≥ the floor) given sin and cos of θ(d).
    #[inline]
    fn at_trig(&self, d: f64, s: f64, c: f64) -> (f64, f64) {
        let m = self.model;
        let p = &m.params;
        let g = p.gamma0 / (d + d * d * m.inv_d0);
        let x = 1.0 + g * c;
        let y = g * s;
        let (nr, np, _, _) = m.near(d);
        (
            p.rssi0_dbm + K_DB * (x * x + y * y).ln() + nr,
            2.0 * y.atan2(x) + self.offset_rad + np,
        )
    }

    /// Prediction (phase not reduced) and Jacobian at `d_m`, as [`Model::predict_with_jacobian`].
    #[inline]
    pub fn predict_with_jacobian(&self, d_m: f64) -> ((f64, f64), Jacobian) {
        let m = self.model;
        let floored = d_m < m.params.d_floor_m;
        let d = d_m.max(m.params.d_floor_m);
        let (ln_mag2, arg2, dln, darg2) = m.far_field(d, self.beta);
        let (nr, np, dnr, dnp) = m.near(d);
        let z = (
            m.params.rssi0_dbm + K_DB * ln_mag2 + nr,
            arg2 + self.offset_rad + np,
        );
        let jac = if floored {
            Jacobian {
                drssi_dd: 0.0,
                dphase_dd: 0.0,
            }
        } else {
            Jacobian {
                drssi_dd: K_DB * dln + dnr,
                dphase_dd: darg2 + dnp,
            }
        };
        (z, jac)
    }
}

/// `x` reduced into [0, π) (the reader's phase convention).
#[inline]
pub fn wrap_mod_pi(x: f64) -> f64 {
    // x − π·⌊x/π⌋ (fmod is a slow software loop on this target), then rounding fixed up.
    let mut r = x - PI * (x * (1.0 / PI)).floor();
    if r < 0.0 {
        r += PI;
    }
    if r >= PI {
        r -= PI;
    }
    if (0.0..PI).contains(&r) {
        r
    } else {
        0.0
    }
}

/// A phase residual (or any phase difference modulo π) wrapped into (-π/2, π/2].
#[inline]
pub fn wrap_phase_residual(x: f64) -> f64 {
    let half = 0.5 * PI;
    if x > -half && x <= half {
        return x;
    }
    // x − π·round(x/π) lies in [−π/2, π/2] up to rounding; then the half-open interval.
    let mut r = x - PI * (x * (1.0 / PI)).round();
    if r <= -half {
        r += PI;
    }
    if r > half {
        r -= PI;
    }
    r
}

/// The mean phase modulo π, in [0, π), from the weighted sum of doubled-phase directions
/// (Σ w cos 2φ, Σ w sin 2φ); `None` when the resultant is too short (no meaningful mean)
/// relative to `weight_norm` (Σ |w|).
#[inline]
pub fn mean_mod_pi_from_directions(sum_cos: f64, sum_sin: f64, weight_norm: f64) -> Option<f64> {
    let r = sum_sin.hypot(sum_cos);
    if r.is_nan() || r <= 1e-12 * weight_norm {
        return None;
    }
    Some(wrap_mod_pi(0.5 * sum_sin.atan2(sum_cos)))
}

/// Weighted circular mean of phases defined modulo π, in [0, π).
///
/// Sums the doubled angles as unit vectors (doubling maps "modulo π" onto the circle), so a
/// set straddling the wrap (e.g. 179° and 1°) averages to the wrap, not to 90°. Returns `None`
/// when the weighted resultant vanishes (no meaningful mean) or the slices differ in length.
pub fn circular_mean_mod_pi(weights: &[f64], phases_rad: &[f64]) -> Option<f64> {
    if weights.len() != phases_rad.len() || weights.is_empty() {
        return None;
    }
    let (mut s, mut c) = (0.0, 0.0);
    for (&w, &p) in weights.iter().zip(phases_rad) {
        let (sp, cp) = (2.0 * p).sin_cos();
        s += w * sp;
        c += w * cp;
    }
    let norm: f64 = weights.iter().map(|w| w.abs()).sum();
    mean_mod_pi_from_directions(c, s, norm)
}

#[cfg(test)]
mod tests {
    use super::*;

    const F: u32 = 866_500;

    #[test]
    fn paper_beta_is_866_5_mhz() {
        // The paper's β = 18.16 1/m (docs/interfaces.md: that is 866.5 MHz).
        assert!((Model::beta(866_500) - 18.16).abs() < 0.005);
    }

    #[test]
    fn no_target_far_away_gives_rssi0() {
        let m = Model::new(ModelParams {
            gamma0: 0.0,
            ..ModelParams::default()
        })
        .unwrap();
        let p = m.predict(0.1, F);
        assert!((p.rssi_dbm - (-59.68)).abs() < 1e-12);
        // Only -2βD0 + φ0 is left.
        let want = wrap_mod_pi(-2.0 * Model::beta(F));
        assert!((p.phase_rad - want).abs() < 1e-12);
    }

    #[test]
    fn rssi_matches_eq_2_by_complex_arithmetic() {
        let m = Model::new(ModelParams::default()).unwrap();
        for &d in &[0.01, 0.05, 0.1, 0.2, 0.5] {
            let beta = Model::beta(F);
            let g = 0.02 / ((1.0 + d) * d);
            let th = 0.8416 - 2.0 * beta * d;
            let (re, im) = (1.0 + g * th.cos(), g * th.sin());
            let rssi = -59.68 + 20.0 * (re * re + im * im).log10();
            let phase = wrap_mod_pi(-2.0 * beta + 2.0 * im.atan2(re));
            let p = m.predict(d, F);
            assert!((p.rssi_dbm - rssi).abs() < 1e-9, "d={d}");
            assert!(
                wrap_phase_residual(p.phase_rad - phase).abs() < 1e-9,
                "d={d}"
            );
            assert!((0.0..PI).contains(&p.phase_rad));
        }
    }

    #[test]
    fn model_spans_about_7_db_beyond_5_cm() {
        // docs/interfaces.md: "the whole model spans only about 7 dB beyond 5 cm".
        let m = Model::new(ModelParams::default()).unwrap();
        let (mut lo, mut hi) = (f64::MAX, f64::MIN);
        let mut d = 0.05;
        while d < 1.0 {
            let r = m.predict(d, F).rssi_dbm;
            lo = lo.min(r);
            hi = hi.max(r);
            d += 1e-4;
        }
        assert!((5.0..9.0).contains(&(hi - lo)), "span {}", hi - lo);
    }

    #[test]
    fn jacobian_matches_finite_differences() {
        let m = Model::new(ModelParams::default()).unwrap();
        for &f in &[865_700, 866_500, 867_500, 915_250] {
            let mut d = 0.006;
            while d < 1.0 {
                let h = 1e-7;
                let (r1, p1) = m.predict_unwrapped(d + h, f);
                let (r0, p0) = m.predict_unwrapped(d - h, f);
                let j = m.jacobian(d, f);
                let fr = (r1 - r0) / (2.0 * h);
                let fp = (p1 - p0) / (2.0 * h);
                assert!(
                    (j.drssi_dd - fr).abs() <= 1e-5 * (1.0 + fr.abs()),
                    "rssi d={d} {} vs {fr}",
                    j.drssi_dd
                );
                assert!(
                    (j.dphase_dd - fp).abs() <= 1e-5 * (1.0 + fp.abs()),
                    "phase d={d} {} vs {fp}",
                    j.dphase_dd
                );
                let (pp, jj) = m.predict_with_jacobian(d, f);
                assert_eq!(jj, j);
                assert_eq!(pp, m.predict(d, f));
                d *= 1.07;
            }
        }
    }

    #[test]
    fn floor_holds_the_model_and_zeroes_the_jacobian() {
        let m = Model::new(ModelParams::default()).unwrap();
        assert_eq!(m.predict(0.0, F), m.predict(0.005, F));
        assert_eq!(m.predict(-1.0, F), m.predict(0.005, F));
        assert!(m.predict(0.0, F).rssi_dbm.is_finite());
        assert_eq!(m.jacobian(0.001, F).drssi_dd, 0.0);
    }

    #[test]
    fn channel_offsets_shift_only_their_channel() {
        let m = Model::new(ModelParams {
            channel_phi0_rad: vec![(867_500, 0.3)],
            ..ModelParams::default()
        })
        .unwrap();
        let m0 = Model::new(ModelParams::default()).unwrap();
        let a = m.predict(0.1, 867_500).phase_rad;
        let b = m0.predict(0.1, 867_500).phase_rad;
        assert!((wrap_phase_residual(a - b) - 0.3).abs() < 1e-12);
        assert_eq!(m.predict(0.1, 865_700), m0.predict(0.1, 865_700));
        // The channel evaluator agrees with predict.
        let (r, p) = m.channel(867_500).predict_unwrapped(0.1);
        assert_eq!(r, m.predict(0.1, 867_500).rssi_dbm);
        assert!(wrap_phase_residual(p - a).abs() < 1e-12);
        // ... and so does the shared-trigonometry evaluation around a centre.
        for &d in &[0.004, 0.01, 0.05, 0.3] {
            let ch = m.channel(867_500);
            let (c, pm) = ch.predict_around(d, [1e-3, 0.02]);
            let close =
                |a: (f64, f64), b: (f64, f64)| (a.0 - b.0).abs() < 1e-9 && (a.1 - b.1).abs() < 1e-9;
            assert!(close(c, ch.predict_unwrapped(d)));
            for (k, &delta) in [1e-3, 0.02].iter().enumerate() {
                assert!(close(pm[k].0, ch.predict_unwrapped(d + delta)), "d={d}");
                assert!(close(pm[k].1, ch.predict_unwrapped(d - delta)), "d={d}");
            }
        }
    }

    #[test]
    fn near_field_spline_interpolates_and_differentiates() {
        let table = vec![
            (0.005, 3.0, 0.4),
            (0.01, 2.0, 0.3),
            (0.02, 1.0, 0.1),
            (0.03, 0.4, 0.05),
            (0.05, 0.0, 0.0),
        ];
        let m = Model::new(ModelParams {
            near_field: table.clone(),
            ..ModelParams::default()
        })
        .unwrap();
        let m0 = Model::new(ModelParams::default()).unwrap();
        // Through the knots exactly.
        for &(d, r, p) in &table[..4] {
            let (a, pa) = m.predict_unwrapped(d, F);
            let (b, pb) = m0.predict_unwrapped(d, F);
            assert!((a - b - r).abs() < 1e-12, "d={d}");
            assert!((pa - pb - p).abs() < 1e-12, "d={d}");
        }
        // Not applied at or above near_field_below_m.
        assert_eq!(m.predict(0.06, F), m0.predict(0.06, F));
        // Jacobian still matches finite differences inside the table.
        for &d in &[0.007, 0.013, 0.026, 0.04] {
            let h = 1e-7;
            let fr =
                (m.predict_unwrapped(d + h, F).0 - m.predict_unwrapped(d - h, F).0) / (2.0 * h);
            let j = m.jacobian(d, F);
            assert!((j.drssi_dd - fr).abs() < 1e-4 * (1.0 + fr.abs()), "d={d}");
        }
    }

    #[test]
    fn bad_params_are_refused_with_their_name() {
        let bad = |p: ModelParams| Model::new(p).unwrap_err();
        assert_eq!(
            bad(ModelParams {
                d0_m: 0.0,
                ..ModelParams::default()
            }),
            ModelError::NotPositive {
                name: "d0_m",
                value: 0.0
            }
        );
        assert!(matches!(
            bad(ModelParams {
                gamma0: f64::NAN,
                ..ModelParams::default()
            }),
            ModelError::NotFinite { name: "gamma0", .. }
        ));
        assert_eq!(
            bad(ModelParams {
                near_field: vec![(0.01, 0.0, 0.0)],
                ..ModelParams::default()
            }),
            ModelError::NearFieldTooShort(1)
        );
        assert_eq!(
            bad(ModelParams {
                near_field: vec![(0.02, 0.0, 0.0), (0.01, 0.0, 0.0)],
                ..ModelParams::default()
            }),
            ModelError::NearFieldNotIncreasing { row: 1 }
        );
        assert_eq!(
            bad(ModelParams {
                channel_phi0_rad: vec![(1, 0.0), (1, 0.1)],
                ..ModelParams::default()
            }),
            ModelError::DuplicateChannel { freq_khz: 1 }
        );
    }

    #[test]
    fn phase_residual_wraps_into_half_open_interval() {
        let h = 0.5 * PI;
        assert_eq!(wrap_phase_residual(h), h);
        assert!((wrap_phase_residual(-h) - h).abs() < 1e-15);
        assert!((wrap_phase_residual(PI - 0.1) + 0.1).abs() < 1e-12);
        assert!((wrap_phase_residual(-PI + 0.1) - 0.1).abs() < 1e-12);
        assert!((wrap_phase_residual(7.0 * PI + 0.2) - 0.2).abs() < 1e-12);
        for i in -1000..1000 {
            let x = i as f64 * 0.0137;
            let w = wrap_phase_residual(x);
            assert!(w > -h && w <= h);
            let k = (x - w) / PI;
            assert!((k - k.round()).abs() < 1e-9);
        }
    }

    #[test]
    fn mod_pi_reduces_into_half_open_interval() {
        assert_eq!(wrap_mod_pi(0.0), 0.0);
        assert_eq!(wrap_mod_pi(PI), 0.0);
        assert!(wrap_mod_pi(-1e-18) < PI);
        for i in -5000..5000 {
            let x = i as f64 * 0.0173 + 1e-3;
            let r = wrap_mod_pi(x);
            assert!((0.0..PI).contains(&r), "{x} -> {r}");
            let k = (x - r) / PI;
            assert!((k - k.round()).abs() < 1e-9, "{x} -> {r}");
        }
    }

    #[test]
    fn circular_mean_straddles_the_wrap() {
        let d = PI / 180.0;
        let m = circular_mean_mod_pi(&[0.5, 0.5], &[179.0 * d, 1.0 * d]).unwrap();
        assert!(m < 1e-9 || (PI - m) < 1e-9, "{m}");
        let m = circular_mean_mod_pi(&[0.25, 0.75], &[10.0 * d, 20.0 * d]).unwrap();
        assert!((m - 17.5 * d).abs() < 0.2 * d, "{}", m / d);
        // Opposite (mod π) phases: no mean.
        assert!(circular_mean_mod_pi(&[0.5, 0.5], &[0.0, 0.5 * PI]).is_none());
    }
}

//! The robust nonlinear least-squares fit of the model's parameters to reads at known distances.
//!
//! Unknowns: RSSI0, Γ0, ΦΓ0, one phase constant per channel `P_k` and, on request, D0 (paper
//! eqs. 1-3). With one phase constant per channel, φ0 and the channel offsets are not separately
//! identifiable (only `φ0 + offset_k` enters eq. 3), so the fit estimates `P_k` and reports
//! φ0 as their read-weighted circular mean modulo π and each channel's offset as `P_k − φ0`.
//!
//! Residuals: RSSI in dB, phase wrapped modulo π into (−π/2, π/2] (the reader reports the phase
//! modulo π), each divided by a robust scale (1.4826 · MAD) re-estimated between rounds. The loss
//! is Huber's, minimised by iteratively re-weighted Levenberg–Marquardt. Start: a grid over
//! (Γ0, ΦΓ0) with RSSI0 and the `P_k` solved in closed form at each node (a mean and circular
//! means), then LM from the best few nodes; the lowest robust cost wins.
//!
//! Uncertainties: `s² (Jᵀ W J)⁻¹` at the optimum, J the standardized Jacobian, W the Huber
//! weights and `s² = Σ w r² / (m − n)`.
//!
//! Pure: no I/O.

use std::f64::consts::PI;

use nalgebra::{DMatrix, DVector};

use crate::model::{wrap_phase_residual, Model, ModelParams};

/// One read at a known distance.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Sample {
    /// True probe-target distance, metres.
    pub d_m: f64,
    /// Reported RSSI, dBm.
    pub rssi_dbm: f64,
    /// Reported phase, rad (modulo π).
    pub phase_rad: f64,
    pub freq_khz: u32,
}

/// What to fit and how.
#[derive(Debug, Clone, PartialEq)]
pub struct FitOptions {
    /// D0, metres: the starting value, and the value used when `fit_d0` is false.
    pub d0_m: f64,
    /// Also fit D0 (weakly identifiable: through `1 + d/D0` and the channels' `−2βD0`).
    pub fit_d0: bool,
    /// The model's floor, metres (as in `[pair.filter] d_floor_m`).
    pub d_floor_m: f64,
    /// Use the phase (false for a reader without phase, e.g. an M6e Nano).
    pub use_phase: bool,
    /// Huber's threshold on standardized residuals (1.345: 95 % efficiency for Gaussian noise).
    pub huber_k: f64,
}

impl Default for FitOptions {
    fn default() -> FitOptions {
        FitOptions {
            d0_m: 1.0,
            fit_d0: false,
            d_floor_m: 0.005,
            use_phase: true,
            huber_k: 1.345,
        }
    }
}

/// A fitted value and its standard deviation (0 for a value held fixed).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Fitted {
    pub value: f64,
    pub sd: f64,
}

/// One channel's phase.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ChannelFit {
    pub freq_khz: u32,
    /// Reads on the channel.
    pub reads: usize,
    /// The channel's whole phase constant `φ0 + offset`, rad in (−π/2, π/2] (modulo π).
    pub phase_rad: Fitted,
    /// The channel's offset from φ0, rad in (−π/2, π/2] (`channel_phi0_rad`).
    pub offset_rad: Fitted,
}

/// The result of [`fit`].
#[derive(Debug, Clone, PartialEq)]
pub struct FitResult {
    pub rssi0_dbm: Fitted,
    pub gamma0: Fitted,
    /// ΦΓ0, rad, reduced into (−π, π].
    pub phi_gamma0_rad: Fitted,
    pub d0_m: Fitted,
    /// φ0, rad in (−π/2, π/2]: the channels' circular mean phase constant (modulo π).
    pub phi0_rad: Fitted,
    /// By frequency, ascending. Empty when the phase was not used.
    pub channels: Vec<ChannelFit>,
    /// Robust scale of the RSSI residuals at the optimum, dB.
    pub scale_rssi_db: f64,
    /// Robust scale of the phase residuals at the optimum, rad.
    pub scale_phase_rad: f64,
    /// Reads used.
    pub reads: usize,
    /// Residuals the Huber loss down-weighted (|r| > k·scale).
    pub downweighted: usize,
    /// Levenberg–Marquardt steps taken in the winning run.
    pub iterations: usize,
    /// The fitted model: `phi0_rad` = φ0, `channel_phi0_rad` = the offsets; no near field.
    pub params: ModelParams,
}

/// Why a fit failed.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum FitError {
    #[error("{0} reads: need at least {1} for {2} parameters")]
    TooFewReads(usize, usize, usize),
    #[error("all reads are at one distance ({0} m): the sweep must span distances")]
    OneDistance(f64),
    #[error("read {0} is not finite or below the model's floor")]
    BadSample(usize),
    #[error("the normal equations are singular: the reads do not determine the parameters")]
    Singular,
}

/// Unknowns in order: RSSI0, Γ0, ΦΓ0, P_1..P_K, [D0].
struct Layout {
    freqs: Vec<u32>,
    /// Channel index of each sample.
    chan: Vec<usize>,
    use_phase: bool,
    fit_d0: bool,
}

impl Layout {
    fn n(&self) -> usize {
        3 + if self.use_phase { self.freqs.len() } else { 0 } + usize::from(self.fit_d0)
    }
    fn d0_index(&self) -> usize {
        self.n() - 1
    }
    fn params(&self, x: &[f64], opts: &FitOptions) -> ModelParams {
        ModelParams {
            d0_m: if self.fit_d0 {
                x[self.d0_index()]
            } else {
                opts.d0_m
            },
            rssi0_dbm: x[0],
            gamma0: x[1],
            phi_gamma0_rad: x[2],
            phi0_rad: 0.0,
            channel_phi0_rad: if self.use_phase {
                self.freqs
                    .iter()
                    .enumerate()
                    .map(|(k, &f)| (f, x[3 + k]))
                    .collect()
            } else {
                Vec::new()
            },
            near_field: Vec::new(),
            near_field_below_m: 0.05,
            d_floor_m: opts.d_floor_m,
            fixed_beta_rad_per_m: None,
        }
    }
}

/// Residuals (measured − model) of every sample: RSSI dB, phase rad wrapped modulo π.
pub fn residuals(model: &Model, samples: &[Sample]) -> Vec<(f64, f64)> {
    samples
        .iter()
        .map(|s| {
            let (r, p) = model.predict_unwrapped(s.d_m, s.freq_khz);
            (s.rssi_dbm - r, wrap_phase_residual(s.phase_rad - p))
        })
        .collect()
}

/// A robust scale: 1.4826 · median |x − median x| (the standard deviation for Gaussian data,
/// robust to outliers), but at least half the plain standard deviation. The floor matters for
/// the reader's integer values: residuals at one distance take two or three values, more than
/// half of them often the same, and the MAD alone is then 0 (which would make every other
/// value an outlier and a Huber mean the biased median).
pub fn robust_scale(xs: &[f64]) -> f64 {
    if xs.is_empty() {
        return 0.0;
    }
    let med = median(xs);
    let dev: Vec<f64> = xs.iter().map(|x| (x - med).abs()).collect();
    let n = xs.len() as f64;
    let mean = xs.iter().sum::<f64>() / n;
    let sd = (xs.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / n).sqrt();
    (1.4826 * median(&dev)).max(0.5 * sd)
}

pub fn median(xs: &[f64]) -> f64 {
    let mut v = xs.to_vec();
    v.sort_by(f64::total_cmp);
    let n = v.len();
    if n == 0 {
        f64::NAN
    } else if n % 2 == 1 {
        v[n / 2]
    } else {
        0.5 * (v[n / 2 - 1] + v[n / 2])
    }
}

/// A robust mean: the plain mean of the values within 5 robust scales of the median.
///
/// Gross outliers (a stray read, a read given the wrong distance) are dropped; every other
/// value counts fully. A Huber or median estimate would not do here: the reader's integer
/// values make the residuals at one distance a lopsided two- or three-valued set, whose median
/// and Huber mean sit off the true mean by up to half a quantum, while the plain mean of
/// dithered integer values is unbiased.
pub fn robust_mean(xs: &[f64]) -> f64 {
    if xs.is_empty() {
        return f64::NAN;
    }
    let med = median(xs);
    let radius = 5.0 * robust_scale(xs);
    let (mut n, mut sum) = (0usize, 0.0);
    for &x in xs {
        if (x - med).abs() <= radius {
            n += 1;
            sum += x;
        }
    }
    if n == 0 {
        med
    } else {
        sum / n as f64
    }
}

fn huber_weight(r: f64, k: f64) -> f64 {
    let a = r.abs();
    if a <= k {
        1.0
    } else {
        k / a
    }
}

fn huber_rho(r: f64, k: f64) -> f64 {
    let a = r.abs();
    if a <= k {
        0.5 * r * r
    } else {
        k * (a - 0.5 * k)
    }
}

/// Smallest scales the standardization uses: a reader's quantum is 1 dB and 1°, so residual
/// spreads below these are rounding artefacts.
const MIN_SCALE_RSSI_DB: f64 = 0.05;
const MIN_SCALE_PHASE_RAD: f64 = 0.1 * PI / 180.0;

struct Problem<'a> {
    samples: &'a [Sample],
    layout: Layout,
    opts: &'a FitOptions,
}

impl Problem<'_> {
    fn model(&self, x: &[f64]) -> Option<Model> {
        if !(x[1] > 0.0 && x[1] < 1.0) {
            return None;
        }
        if self.layout.fit_d0
            && x[self.layout.d0_index()].partial_cmp(&0.05) != Some(std::cmp::Ordering::Greater)
        {
            return None;
        }
        Model::new(self.layout.params(x, self.opts)).ok()
    }

    /// Raw residuals at x.
    fn residuals(&self, x: &[f64]) -> Option<Vec<(f64, f64)>> {
        self.model(x).map(|m| residuals(&m, self.samples))
    }

    fn cost(&self, res: &[(f64, f64)], scales: (f64, f64)) -> f64 {
        let k = self.opts.huber_k;
        res.iter()
            .map(|&(er, ep)| {
                huber_rho(er / scales.0, k)
                    + if self.layout.use_phase {
                        huber_rho(ep / scales.1, k)
                    } else {
                        0.0
                    }
            })
            .sum()
    }

    fn scales(&self, res: &[(f64, f64)]) -> (f64, f64) {
        let r: Vec<f64> = res.iter().map(|e| e.0).collect();
        let p: Vec<f64> = res.iter().map(|e| e.1).collect();
        (
            robust_scale(&r).max(MIN_SCALE_RSSI_DB),
            robust_scale(&p).max(MIN_SCALE_PHASE_RAD),
        )
    }

    /// Standardized Jacobian of the *model* (d prediction / dx / scale), one row per residual
    /// (RSSI rows then, with phase, phase rows interleaved: row 2i RSSI, 2i+1 phase).
    fn jacobian(&self, x: &[f64], scales: (f64, f64)) -> Option<DMatrix<f64>> {
        let l = &self.layout;
        let n = l.n();
        let rows_per = if l.use_phase { 2 } else { 1 };
        let m = self.samples.len() * rows_per;
        let mut j = DMatrix::zeros(m, n);
        // Analytic columns: RSSI0 (1 on RSSI), P_k (1 on the channel's phase).
        for i in 0..self.samples.len() {
            j[(i * rows_per, 0)] = 1.0 / scales.0;
            if l.use_phase {
                j[(i * rows_per + 1, 3 + l.chan[i])] = 1.0 / scales.1;
            }
        }
        // Central differences for Γ0, ΦΓ0 and D0.
        let mut numeric = vec![(1usize, 1e-6 * x[1].abs().max(1e-4)), (2usize, 1e-6)];
        if l.fit_d0 {
            numeric.push((l.d0_index(), 1e-6 * x[l.d0_index()]));
        }
        for (col, h) in numeric {
            let mut xp = x.to_vec();
            let mut xm = x.to_vec();
            xp[col] += h;
            xm[col] -= h;
            let (mp, mm) = (self.model(&xp)?, self.model(&xm)?);
            for (i, s) in self.samples.iter().enumerate() {
                let a = mp.predict_unwrapped(s.d_m, s.freq_khz);
                let b = mm.predict_unwrapped(s.d_m, s.freq_khz);
                j[(i * rows_per, col)] = (a.0 - b.0) / (2.0 * h) / scales.0;
                if l.use_phase {
                    j[(i * rows_per + 1, col)] = (a.1 - b.1) / (2.0 * h) / scales.1;
                }
            }
        }
        Some(j)
    }

    /// Standardized residual vector and Huber weights, in the Jacobian's row order.
    fn weighted(&self, res: &[(f64, f64)], scales: (f64, f64)) -> (DVector<f64>, DVector<f64>) {
        let rows_per = if self.layout.use_phase { 2 } else { 1 };
        let m = res.len() * rows_per;
        let mut r = DVector::zeros(m);
        let mut w = DVector::zeros(m);
        let k = self.opts.huber_k;
        for (i, &(er, ep)) in res.iter().enumerate() {
            r[i * rows_per] = er / scales.0;
            w[i * rows_per] = huber_weight(r[i * rows_per], k);
            if self.layout.use_phase {
                r[i * rows_per + 1] = ep / scales.1;
                w[i * rows_per + 1] = huber_weight(r[i * rows_per + 1], k);
            }
        }
        (r, w)
    }

    /// Closed-form RSSI0 and P_k for given (Γ0, ΦΓ0[, D0]): the start values at a grid node.
    fn solve_linear(&self, x: &mut [f64]) -> Option<()> {
        x[0] = 0.0;
        let l = &self.layout;
        if l.use_phase {
            for k in 0..l.freqs.len() {
                x[3 + k] = 0.0;
            }
        }
        let res = self.residuals(x)?;
        let er: Vec<f64> = res.iter().map(|e| e.0).collect();
        x[0] = robust_mean(&er);
        if l.use_phase {
            let nk = l.freqs.len();
            let mut sums = vec![(0.0, 0.0); nk];
            for (i, &(_, ep)) in res.iter().enumerate() {
                let (s, c) = (2.0 * ep).sin_cos();
                sums[l.chan[i]].0 += s;
                sums[l.chan[i]].1 += c;
            }
            for (k, &(s, c)) in sums.iter().enumerate() {
                x[3 + k] = 0.5 * s.atan2(c);
            }
        }
        Some(())
    }

    /// Iteratively re-weighted LM from x; returns (x, robust cost at the final scales, scales,
    /// steps).
    fn refine(&self, mut x: Vec<f64>) -> Option<(Vec<f64>, (f64, f64), usize)> {
        let n = self.layout.n();
        let mut steps = 0;
        let mut scales = self.scales(&self.residuals(&x)?);
        for _round in 0..8 {
            let mut lambda = 1e-3;
            let mut res = self.residuals(&x)?;
            let mut cost = self.cost(&res, scales);
            for _ in 0..40 {
                let j = self.jacobian(&x, scales)?;
                let (r, w) = self.weighted(&res, scales);
                // Normal equations of the weighted problem: (Jᵀ W J) δ = Jᵀ W r.
                let jw = DMatrix::from_fn(j.nrows(), n, |i, c| j[(i, c)] * w[i]);
                let a = jw.transpose() * &j;
                let g = jw.transpose() * &r;
                let mut improved = false;
                for _ in 0..12 {
                    let mut al = a.clone();
                    for c in 0..n {
                        al[(c, c)] += lambda * a[(c, c)].max(1e-12);
                    }
                    let Some(delta) = al.cholesky().map(|ch| ch.solve(&g)) else {
                        lambda *= 10.0;
                        continue;
                    };
                    let xn: Vec<f64> = x.iter().zip(delta.iter()).map(|(a, d)| a + d).collect();
                    if let Some(rn) = self.residuals(&xn) {
                        let cn = self.cost(&rn, scales);
                        if cn <= cost {
                            let small = delta.iter().all(|d| d.abs() < 1e-10)
                                || (cost - cn) < 1e-10 * (1.0 + cost);
                            x = xn;
                            res = rn;
                            cost = cn;
                            lambda = (lambda * 0.3).max(1e-9);
                            improved = !small;
                            break;
                        }
                    }
                    lambda *= 10.0;
                }
                steps += 1;
                if !improved {
                    break;
                }
            }
            let next = self.scales(&res);
            let stable = ((next.0 - scales.0) / scales.0).abs() < 1e-3
                && ((next.1 - scales.1) / scales.1).abs() < 1e-3;
            scales = next;
            if stable {
                break;
            }
        }
        Some((x, scales, steps))
    }
}

/// Fits the model to `samples` (see the module doc).
pub fn fit(samples: &[Sample], opts: &FitOptions) -> Result<FitResult, FitError> {
    for (i, s) in samples.iter().enumerate() {
        if !(s.d_m.is_finite()
            && s.d_m >= opts.d_floor_m
            && s.rssi_dbm.is_finite()
            && s.phase_rad.is_finite())
        {
            return Err(FitError::BadSample(i));
        }
    }
    let mut freqs: Vec<u32> = samples.iter().map(|s| s.freq_khz).collect();
    freqs.sort_unstable();
    freqs.dedup();
    let chan = samples
        .iter()
        .map(|s| freqs.binary_search(&s.freq_khz).expect("listed"))
        .collect();
    let layout = Layout {
        freqs,
        chan,
        use_phase: opts.use_phase,
        fit_d0: opts.fit_d0,
    };
    let n = layout.n();
    let need = 3 * n;
    if samples.len() < need {
        return Err(FitError::TooFewReads(samples.len(), need, n));
    }
    let (dmin, dmax) = samples.iter().fold((f64::MAX, f64::MIN), |(a, b), s| {
        (a.min(s.d_m), b.max(s.d_m))
    });
    if dmax - dmin < 1e-3 {
        return Err(FitError::OneDistance(dmin));
    }
    let p = Problem {
        samples,
        layout,
        opts,
    };

    // Grid over (Γ0, ΦΓ0), RSSI0 and P_k in closed form at each node; fixed nominal scales.
    let nominal = (0.6, 3f64.to_radians());
    let mut nodes: Vec<(f64, Vec<f64>)> = Vec::new();
    for gi in 0..28 {
        let gamma0 = 0.002 * (0.3f64 / 0.002).powf(gi as f64 / 27.0);
        for pi in 0..72 {
            let mut x = vec![0.0; n];
            x[1] = gamma0;
            x[2] = -PI + (pi as f64 + 0.5) * (2.0 * PI / 72.0);
            if p.layout.fit_d0 {
                x[p.layout.d0_index()] = opts.d0_m;
            }
            if p.solve_linear(&mut x).is_none() {
                continue;
            }
            if let Some(res) = p.residuals(&x) {
                nodes.push((p.cost(&res, nominal), x));
            }
        }
    }
    nodes.sort_by(|a, b| a.0.total_cmp(&b.0));
    // LM from the best nodes that are not neighbours of a better one.
    let mut starts: Vec<Vec<f64>> = Vec::new();
    for (_, x) in &nodes {
        let near = starts
            .iter()
            .any(|s| (s[1].ln() - x[1].ln()).abs() < 0.5 && wrap_2pi(s[2] - x[2]).abs() < 0.5);
        if !near {
            starts.push(x.clone());
        }
        if starts.len() == 4 {
            break;
        }
    }
    // (cost at the common scale, x, scales, steps)
    type Run = (f64, Vec<f64>, (f64, f64), usize);
    let mut best: Option<Run> = None;
    let mut common: Option<(f64, f64)> = None;
    for x0 in starts {
        let Some((x, scales, steps)) = p.refine(x0) else {
            continue;
        };
        // Compare runs at one common scale (the first run's), so no run wins by inflating its own.
        let sc = *common.get_or_insert(scales);
        let Some(res) = p.residuals(&x) else { continue };
        let c = p.cost(&res, sc);
        if best.as_ref().is_none_or(|b| c < b.0) {
            best = Some((c, x, scales, steps));
        }
    }
    let (_, x, scales, steps) = best.ok_or(FitError::Singular)?;
    finish(&p, x, scales, steps)
}

/// (−π, π].
fn wrap_2pi(x: f64) -> f64 {
    let r = x - 2.0 * PI * (x / (2.0 * PI)).round();
    if r <= -PI {
        r + 2.0 * PI
    } else {
        r
    }
}

fn finish(
    p: &Problem,
    x: Vec<f64>,
    scales: (f64, f64),
    steps: usize,
) -> Result<FitResult, FitError> {
    let l = &p.layout;
    let n = l.n();
    let res = p.residuals(&x).ok_or(FitError::Singular)?;
    let j = p.jacobian(&x, scales).ok_or(FitError::Singular)?;
    let (r, w) = p.weighted(&res, scales);
    let jw = DMatrix::from_fn(j.nrows(), n, |i, c| j[(i, c)] * w[i]);
    let a = jw.transpose() * &j;
    let inv = a.try_inverse().ok_or(FitError::Singular)?;
    let m = r.len();
    let s2 = r.iter().zip(w.iter()).map(|(r, w)| w * r * r).sum::<f64>() / (m - n).max(1) as f64;
    let cov = inv * s2;
    let sd = |i: usize| cov[(i, i)].max(0.0).sqrt();
    let k = p.opts.huber_k;
    let downweighted = r.iter().filter(|v| v.abs() > k).count();

    let mut channels = Vec::new();
    let mut phi0 = Fitted {
        value: 0.0,
        sd: 0.0,
    };
    if l.use_phase {
        let nk = l.freqs.len();
        let mut counts = vec![0usize; nk];
        for &c in &l.chan {
            counts[c] += 1;
        }
        let total = l.chan.len() as f64;
        // φ0: the read-weighted circular mean (mod π) of the P_k; linearised, a weighted mean of
        // the P_k unwrapped around it, so var = aᵀ Σ a with a_k = n_k / N.
        let (mut s, mut c) = (0.0, 0.0);
        for kk in 0..nk {
            let (sn, cs) = (2.0 * x[3 + kk]).sin_cos();
            s += counts[kk] as f64 * sn;
            c += counts[kk] as f64 * cs;
        }
        let mean = wrap_phase_residual(0.5 * s.atan2(c));
        let a: Vec<f64> = counts.iter().map(|&c| c as f64 / total).collect();
        let var_lin = |coef: &dyn Fn(usize) -> f64| {
            let mut v = 0.0;
            for i in 0..nk {
                for jj in 0..nk {
                    v += coef(i) * coef(jj) * cov[(3 + i, 3 + jj)];
                }
            }
            v.max(0.0).sqrt()
        };
        phi0 = Fitted {
            value: mean,
            sd: var_lin(&|i| a[i]),
        };
        for kk in 0..nk {
            let pk = wrap_phase_residual(x[3 + kk]);
            channels.push(ChannelFit {
                freq_khz: l.freqs[kk],
                reads: counts[kk],
                phase_rad: Fitted {
                    value: pk,
                    sd: sd(3 + kk),
                },
                offset_rad: Fitted {
                    value: wrap_phase_residual(pk - mean),
                    sd: var_lin(&|i| if i == kk { 1.0 - a[i] } else { -a[i] }),
                },
            });
        }
    }
    let d0 = if l.fit_d0 {
        Fitted {
            value: x[l.d0_index()],
            sd: sd(l.d0_index()),
        }
    } else {
        Fitted {
            value: p.opts.d0_m,
            sd: 0.0,
        }
    };
    let params = ModelParams {
        d0_m: d0.value,
        rssi0_dbm: x[0],
        gamma0: x[1],
        phi_gamma0_rad: wrap_2pi(x[2]),
        phi0_rad: phi0.value,
        channel_phi0_rad: channels
            .iter()
            .map(|c| (c.freq_khz, c.offset_rad.value))
            .collect(),
        near_field: Vec::new(),
        near_field_below_m: 0.05,
        d_floor_m: p.opts.d_floor_m,
        fixed_beta_rad_per_m: None,
    };
    Ok(FitResult {
        rssi0_dbm: Fitted {
            value: x[0],
            sd: sd(0),
        },
        gamma0: Fitted {
            value: x[1],
            sd: sd(1),
        },
        phi_gamma0_rad: Fitted {
            value: wrap_2pi(x[2]),
            sd: sd(2),
        },
        d0_m: d0,
        phi0_rad: phi0,
        channels,
        scale_rssi_db: scales.0,
        scale_phase_rad: scales.1,
        reads: p.samples.len(),
        downweighted,
        iterations: steps,
        params,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sim::rng::{SimRng, Stream};

    fn truth() -> ModelParams {
        ModelParams {
            rssi0_dbm: -61.3,
            gamma0: 0.027,
            phi_gamma0_rad: 2.1,
            phi0_rad: 0.4,
            channel_phi0_rad: vec![(865_700, 0.1), (866_300, -0.2), (866_900, 0.05)],
            ..ModelParams::default()
        }
    }

    fn sweep(params: &ModelParams, seed: u64, outliers: bool) -> Vec<Sample> {
        let model = Model::new(params.clone()).unwrap();
        let mut rng = SimRng::new(seed, Stream::ProbeNoise);
        let freqs = [865_700, 866_300, 866_900, 867_500];
        let mut out = Vec::new();
        for pos in 0..25 {
            let d = 0.04 + 0.01 * pos as f64;
            for k in 0..48 {
                let f = freqs[k % 4];
                let p = model.predict(d, f);
                let mut rssi = rng.gaussian(p.rssi_dbm, 0.5).round();
                let phase = rng.gaussian(p.phase_rad, 2f64.to_radians());
                if outliers && k == 0 {
                    rssi += 8.0;
                }
                out.push(Sample {
                    d_m: d,
                    rssi_dbm: rssi,
                    phase_rad: crate::model::wrap_mod_pi(phase.to_degrees().round().to_radians()),
                    freq_khz: f,
                });
            }
        }
        out
    }

    #[test]
    fn recovers_known_parameters_despite_outliers() {
        let t = truth();
        let s = sweep(&t, 3, true);
        let r = fit(&s, &FitOptions::default()).unwrap();
        assert!((r.rssi0_dbm.value - t.rssi0_dbm).abs() < 0.2, "{r:?}");
        assert!((r.gamma0.value / t.gamma0 - 1.0).abs() < 0.1, "{r:?}");
        assert!(wrap_2pi(r.phi_gamma0_rad.value - t.phi_gamma0_rad).abs() < 0.1);
        let tm = Model::new(t.clone()).unwrap();
        let fm = Model::new(r.params.clone()).unwrap();
        for c in &r.channels {
            // The whole per-channel phase constant is what is identifiable.
            let dt = tm.predict(0.5, c.freq_khz).phase_rad - fm.predict(0.5, c.freq_khz).phase_rad;
            assert!(wrap_phase_residual(dt).abs() < 2f64.to_radians(), "{c:?}");
        }
        assert!(r.downweighted >= 25, "the +8 dB reads are down-weighted");
        assert!(r.rssi0_dbm.sd > 0.0 && r.rssi0_dbm.sd < 0.1);
    }

    #[test]
    fn robust_mean_of_integer_reads_is_not_the_median() {
        // 30 reads of -0.35, 15 of +0.65, 6 of -1.35 (integer dBm minus a model value): the
        // MAD is 0; the robust mean must be the mean, not the median -0.35.
        let mut xs = vec![-0.35; 30];
        xs.extend(vec![0.65; 15]);
        xs.extend(vec![-1.35; 6]);
        let mean = xs.iter().sum::<f64>() / xs.len() as f64;
        let h = robust_mean(&xs);
        assert!((h - mean).abs() < 1e-12, "{h} vs mean {mean}");
        // A wild value is dropped.
        xs.push(40.0);
        let h2 = robust_mean(&xs);
        assert!((h2 - mean).abs() < 1e-12, "{h2}");
    }

    #[test]
    fn fits_d0_on_request() {
        // Noise-free reads of a model with D0 = 0.8 m; the fit starts from 1.0 m.
        let t = ModelParams {
            d0_m: 0.8,
            ..truth()
        };
        let model = Model::new(t.clone()).unwrap();
        let mut s = Vec::new();
        for pos in 0..25 {
            let d = 0.04 + 0.01 * pos as f64;
            for f in [865_700, 866_300, 866_900, 867_500] {
                let p = model.predict(d, f);
                s.push(Sample {
                    d_m: d,
                    rssi_dbm: p.rssi_dbm,
                    phase_rad: p.phase_rad,
                    freq_khz: f,
                });
            }
        }
        let r = fit(
            &s,
            &FitOptions {
                fit_d0: true,
                ..FitOptions::default()
            },
        )
        .unwrap();
        assert!((r.d0_m.value - 0.8).abs() < 1e-3, "{r:?}");
        assert!(r.d0_m.sd > 0.0);
        assert!((r.gamma0.value - t.gamma0).abs() < 1e-5, "{r:?}");
        // Held when not asked for.
        let held = fit(&s, &FitOptions::default()).unwrap();
        assert_eq!((held.d0_m.value, held.d0_m.sd), (1.0, 0.0));
    }

    #[test]
    fn phase_less_and_errors() {
        let t = truth();
        let s = sweep(&t, 4, false);
        let r = fit(
            &s,
            &FitOptions {
                use_phase: false,
                ..FitOptions::default()
            },
        )
        .unwrap();
        assert!(r.channels.is_empty());
        assert!((r.rssi0_dbm.value - t.rssi0_dbm).abs() < 0.3, "{r:?}");
        assert!(matches!(
            fit(&s[..5], &FitOptions::default()),
            Err(FitError::TooFewReads(5, _, _))
        ));
        let one: Vec<Sample> = s.iter().filter(|x| x.d_m == s[0].d_m).copied().collect();
        assert!(matches!(
            fit(&one, &FitOptions::default()),
            Err(FitError::OneDistance(_))
        ));
    }
}

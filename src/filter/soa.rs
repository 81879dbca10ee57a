//! The bank's fast path: one UKF or EKF step for many hypotheses at once, laid out side by side
//! (structure of arrays) so the compiler runs several hypotheses per vector instruction.
//!
//! The structure allows it: the prediction is linear, the measurement depends on d alone, and
//! every hypothesis sees the same read, Δt and R; only the state [d, v] and P differ. Each kernel
//! is the reference filter's arithmetic ([`super::ukf`], [`super::ekf`]) written per lane, with
//! the library's transcendental functions replaced by the branch-free ones of `vmath`
//! (same results to an ulp or two) and every rare branch replaced by a flag: a lane whose
//! Cholesky factor needs repair, whose new covariance needs repair, that is near the model's
//! floor or in its near-field table, or whose step fails in any way, is left untouched and
//! flagged, and the caller runs the reference filter on it. So the fast path never decides an
//! error or a repair: the reference does, exactly as before.
//!
//! On x86-64 the kernels are compiled twice, for the baseline (SSE2, two lanes per instruction)
//! and for AVX2 (four), and picked at run time. No fused multiply-add is enabled, so both give
//! the same bits.
//!
//! Pure: no I/O, no clocks; no allocation once the lanes have their capacity.

use super::vmath;
use super::{Filter, FilterError, Innovation, MeasNoise, Observation};
use crate::filter::linalg::Cov2;
use crate::filter::ukf::{KAPPA, N_A, N_SIGMA};
use crate::model::Channel;
use crate::prefetch::CodeRange;
use std::f64::consts::LN_10;
use std::sync::OnceLock;

/// 20 log10(x) = K_DB · ln(x) (as the model's).
const K_DB: f64 = 20.0 / LN_10;

/// Hypotheses side by side: lane j holds one filter's state (and after a step its innovation),
/// plus a caller's tag (the bank's slot index). The arrays are sized once, at
/// [`Lanes::with_capacity`]; the first `len` entries are in use.
#[derive(Debug, Clone, Default)]
pub struct Lanes {
    len: usize,
    tag: Vec<u32>,
    d: Vec<f64>,
    v: Vec<f64>,
    pdd: Vec<f64>,
    pdv: Vec<f64>,
    pvv: Vec<f64>,
    nis: Vec<f64>,
    nis_rssi: Vec<f64>,
    nis_phase: Vec<f64>,
    /// Whether the last step handled the lane (else: untouched, for the reference filter).
    done: Vec<bool>,
    /// Measurement dimension of the last step (2 with phase, 1 phase-less).
    dim: u8,
    /// Which build of the kernels runs (decided once, at construction).
    width: Width,
    /// Lanes a caller may push; the arrays have room for [`Lanes::padded_len`] beyond it.
    capacity: usize,
}

/// Fewest lanes stepped with the AVX-512 build ([`Lanes::width_for_len`]).
pub const AVX512_MIN_LANES: usize = 64;

/// The builds of the kernels: the same source compiled for the baseline, for AVX2 (4 lanes per
/// instruction) and for AVX-512 (8). Only IEEE basic operations, no fused multiply-add: every
/// build gives the same bits (tested), so the CPU changes the speed, never the estimates.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub enum Width {
    #[default]
    Baseline,
    Avx2,
    Avx512,
}

/// A step runs a multiple of this many lanes ([`Lanes::padded_len`]): a whole number of
/// iterations of every build's vector loop. In the disassembly, the loops' entry checks ask
/// for 4 lanes (both AVX2 UKF builds, one AVX2 EKF build, the baseline EKF) or 8 (the other
/// AVX2 EKF build, interleaved twice, and every AVX-512 build).
const PAD_LANES: usize = 8;

impl Width {
    /// The widest build this CPU runs, unless the environment asks for less:
    /// `M6E_TRACK_NO_AVX512` stops at AVX2, `M6E_TRACK_NO_AVX2` at the baseline (for tools that
    /// do not decode every such instruction, e.g. valgrind 3.19).
    pub fn detect() -> Width {
        if std::env::var_os("M6E_TRACK_NO_AVX2").is_some() {
            return Width::Baseline;
        }
        match *Width::available().last().expect("the baseline") {
            Width::Avx512 if std::env::var_os("M6E_TRACK_NO_AVX512").is_some() => Width::Avx2,
            w => w,
        }
    }

    /// Every build this CPU runs, narrowest first.
    pub fn available() -> Vec<Width> {
        let mut v = vec![Width::Baseline];
        #[cfg(target_arch = "x86_64")]
        {
            if std::is_x86_feature_detected!("avx2") {
                v.push(Width::Avx2);
            }
            if std::is_x86_feature_detected!("avx512f")
                && std::is_x86_feature_detected!("avx512dq")
                && std::is_x86_feature_detected!("avx512vl")
            {
                v.push(Width::Avx512);
            }
        }
        v
    }
}

impl Lanes {
    /// Room for `n` lanes (the only allocation), and for the padding of a step.
    pub fn with_capacity(n: usize) -> Lanes {
        let room = n.next_multiple_of(PAD_LANES);
        Lanes {
            len: 0,
            tag: vec![0; room],
            d: vec![0.0; room],
            v: vec![0.0; room],
            pdd: vec![0.0; room],
            pdv: vec![0.0; room],
            pvv: vec![0.0; room],
            nis: vec![0.0; room],
            nis_rssi: vec![0.0; room],
            nis_phase: vec![0.0; room],
            done: vec![false; room],
            dim: 0,
            width: Width::detect(),
            capacity: n,
        }
    }

    /// The lanes a step runs: `len` rounded up to [`PAD_LANES`], so that the kernels need no
    /// scalar remainder loop. Such a loop is a second copy of the whole step, as large as the
    /// vector one (about 11 KB of code in each AVX2 UKF build); a bank merged down to a few
    /// hypotheses ran both at every read, and the live daemon, its caches cold after the idle
    /// between reads, paid for fetching both (benches/PERFORMANCE.md, fifth round). Since the
    /// ninth round the kernels' count says it is padded, and the compiler emits none. A
    /// padding lane costs under a tenth of a microsecond.
    fn padded_len(&self) -> usize {
        self.len.next_multiple_of(PAD_LANES)
    }

    /// Runs `kernel` over the lanes in use and the padding ([`Lanes::padded_len`]): copies of
    /// the last lane, whose results are not looked at.
    #[inline(always)]
    fn step_padded(&mut self, kernel: impl FnOnce(&mut Lanes)) {
        let n = self.len;
        if n == 0 {
            return;
        }
        let padded = self.padded_len();
        for j in n..padded {
            self.d[j] = self.d[n - 1];
            self.v[j] = self.v[n - 1];
            self.pdd[j] = self.pdd[n - 1];
            self.pdv[j] = self.pdv[n - 1];
            self.pvv[j] = self.pvv[n - 1];
        }
        self.len = padded;
        kernel(self);
        self.len = n;
    }

    /// The build for a step of the lanes in use: AVX-512 only from [`AVX512_MIN_LANES`]. Its
    /// vector loop takes 8 lanes at a time and leaves the rest to scalar code: a bank merged
    /// down to a few hypotheses ran 15 % slower on it than on AVX2 (n_f = 200, 6.3 live), one
    /// with all 200 live 25 % faster. Below 64 lanes the gain is a microsecond at most, not
    /// worth AVX-512's side effects on other code (frequency, larger saved state), which this
    /// VM could not measure.
    #[inline]
    fn width_for_len(&self) -> Width {
        width_for(self.width, self.len)
    }

    /// Asks for what a step of `n` lanes touches here ([`crate::prefetch`]): the arrays' first
    /// `n` lanes and their padding.
    pub fn prefetch(&self, n: usize) {
        use crate::prefetch::first;
        crate::prefetch::value(self);
        let m = n.next_multiple_of(PAD_LANES);
        first(&self.tag, m);
        for a in [
            &self.d,
            &self.v,
            &self.pdd,
            &self.pdv,
            &self.pvv,
            &self.nis,
            &self.nis_rssi,
            &self.nis_phase,
        ] {
            first(a, m);
        }
        first(&self.done, m);
    }

    /// The build of the kernels these lanes run.
    pub fn width(&self) -> Width {
        self.width
    }

    /// Runs another build (one of [`Width::available`]; tests and benchmarks compare them).
    pub fn set_width(&mut self, width: Width) {
        assert!(
            Width::available().contains(&width),
            "{width:?} does not run on this CPU"
        );
        self.width = width;
    }

    pub fn clear(&mut self) {
        self.len = 0;
    }

    /// Adds a lane with mean [d_m, v_mps] and covariance `p`, tagged `tag`. Panics when the
    /// capacity is used up.
    #[inline(always)]
    pub fn push(&mut self, tag: u32, mean: [f64; 2], p: Cov2) {
        let j = self.len;
        assert!(
            j < self.capacity,
            "Lanes: capacity {} used up",
            self.capacity
        );
        self.tag[j] = tag;
        self.d[j] = mean[0];
        self.v[j] = mean[1];
        self.pdd[j] = p.dd;
        self.pdv[j] = p.dv;
        self.pvv[j] = p.vv;
        self.done[j] = false;
        self.len = j + 1;
    }

    #[inline]
    pub fn len(&self) -> usize {
        self.len
    }

    pub fn is_empty(&self) -> bool {
        self.len == 0
    }

    #[inline]
    pub fn tag(&self, j: usize) -> u32 {
        self.tag[..self.len][j]
    }

    /// Lane j's mean and covariance (after a step: the new ones if [`Lanes::done`]).
    #[inline]
    pub fn state(&self, j: usize) -> ([f64; 2], Cov2) {
        assert!(j < self.len);
        (
            [self.d[j], self.v[j]],
            Cov2 {
                dd: self.pdd[j],
                dv: self.pdv[j],
                vv: self.pvv[j],
            },
        )
    }

    /// After a step: lane j's innovation if the fast path handled it, `None` if the reference
    /// filter must step it (its state is untouched).
    #[inline]
    pub fn done(&self, j: usize) -> Option<Innovation> {
        self.done[..self.len][j].then(|| Innovation {
            nis: self.nis[j],
            dim: self.dim,
            nis_rssi: self.nis_rssi[j],
            nis_phase: self.nis_phase[j],
        })
    }

    /// Marks every lane for the reference filter (what a filter without a fast path does).
    pub fn defer_all(&mut self) {
        self.done[..self.len].iter_mut().for_each(|f| *f = false);
    }
}

/// A filter stepped by its reference alone: `F` without its fast path (the default
/// [`Filter::step_lanes`] defers every lane). `HypothesisBank<ReferenceOnly<Ukf>>` is the bank
/// as it was before the side-by-side layout, kept to compare against (tests, benchmarks).
#[derive(Debug, Clone, PartialEq)]
pub struct ReferenceOnly<F>(pub F);

impl<F: Filter> Filter for ReferenceOnly<F> {
    fn init(d_m: f64, v_mps: f64, p: Cov2) -> Self {
        ReferenceOnly(F::init(d_m, v_mps, p))
    }
    fn mean(&self) -> [f64; 2] {
        self.0.mean()
    }
    fn cov(&self) -> Cov2 {
        self.0.cov()
    }
    fn step(
        &mut self,
        dt_s: f64,
        q_vv: f64,
        obs: &Observation,
        ch: &Channel<'_>,
        noise: &MeasNoise,
    ) -> Result<Innovation, FilterError> {
        self.0.step(dt_s, q_vv, obs, ch, noise)
    }
}

/// What every lane shares in one step: the read, Δt, R and the channel's constants.
#[derive(Debug, Clone, Copy)]
struct Shared {
    dt: f64,
    q_vv: f64,
    rssi: f64,
    phase: f64,
    var_r: f64,
    var_p: f64,
    beta: f64,
    offset: f64,
    phi_g0: f64,
    gamma0: f64,
    inv_d0: f64,
    rssi0: f64,
    floor: f64,
    /// Below this d the near-field table applies (−∞ without a table): such lanes are deferred.
    near_below: f64,
}

impl Shared {
    fn new(dt: f64, q_vv: f64, obs: &Observation, ch: &Channel<'_>, noise: &MeasNoise) -> Shared {
        let p = ch.model().params();
        Shared {
            dt,
            q_vv,
            rssi: obs.rssi_dbm,
            phase: obs.phase_rad.unwrap_or(0.0),
            var_r: noise.var_rssi,
            var_p: noise.var_phase,
            beta: ch.beta(),
            offset: ch.offset_rad(),
            phi_g0: p.phi_gamma0_rad,
            gamma0: p.gamma0,
            inv_d0: 1.0 / p.d0_m,
            rssi0: p.rssi0_dbm,
            floor: p.d_floor_m,
            near_below: if p.near_field.is_empty() {
                f64::NEG_INFINITY
            } else {
                p.near_field_below_m
            },
        }
    }

    /// The model at d (≥ the floor) from sin and cos of θ(d), as `Channel::at_trig`, and whether
    /// the lane may use it.
    #[inline(always)]
    fn at_trig(&self, d: f64, s: f64, c: f64) -> ((f64, f64), bool) {
        let g = self.gamma0 / (d + d * d * self.inv_d0);
        let x = 1.0 + g * c;
        let y = g * s;
        let mag2 = x * x + y * y;
        let ok =
            (d >= self.floor) & (d >= self.near_below) & vmath::ln_ok(mag2) & vmath::atan2_ok(y, x);
        (
            (
                self.rssi0 + K_DB * vmath::ln(mag2),
                2.0 * vmath::atan2(y, x) + self.offset,
            ),
            ok,
        )
    }
}

/// See [`Lanes::width_for_len`].
#[inline]
fn width_for(width: Width, n: usize) -> Width {
    match width {
        Width::Avx512 if n < AVX512_MIN_LANES => Width::Avx2,
        w => w,
    }
}

/// The UKF's kernels or the EKF's.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Kernel {
    Ukf,
    Ekf,
}

/// The code of the kernel a step of `n` lanes of build `width` runs, with or without phase
/// ([`crate::prefetch`]; looked up in the executable's symbols once per process).
pub fn kernel_code(kernel: Kernel, width: Width, n: usize, phase: bool) -> CodeRange {
    static CODE: OnceLock<[[[CodeRange; 2]; 3]; 2]> = OnceLock::new();
    let table = CODE.get_or_init(|| {
        let mut t = [[[CodeRange::default(); 2]; 3]; 2];
        for (k, kernel) in [Kernel::Ukf, Kernel::Ekf].into_iter().enumerate() {
            for (w, width) in [Width::Baseline, Width::Avx2, Width::Avx512]
                .into_iter()
                .enumerate()
            {
                for (p, phase) in [false, true].into_iter().enumerate() {
                    t[k][w][p] = CodeRange::of_function(kernel_entry(kernel, width, phase));
                }
            }
        }
        t
    });
    table[kernel as usize][width_for(width, n) as usize][usize::from(phase)]
}

/// The function a step runs: a build's kernel, or for the baseline its dispatcher (the baseline
/// kernels are inlined there).
fn kernel_entry(kernel: Kernel, width: Width, phase: bool) -> usize {
    #[cfg(target_arch = "x86_64")]
    {
        type K = unsafe fn(&mut Lanes, &Shared);
        let k: Option<K> = match (kernel, width, phase) {
            (Kernel::Ukf, Width::Avx512, true) => Some(ukf_avx512::<true>),
            (Kernel::Ukf, Width::Avx512, false) => Some(ukf_avx512::<false>),
            (Kernel::Ukf, Width::Avx2, true) => Some(ukf_avx2::<true>),
            (Kernel::Ukf, Width::Avx2, false) => Some(ukf_avx2::<false>),
            (Kernel::Ekf, Width::Avx512, true) => Some(ekf_avx512::<true>),
            (Kernel::Ekf, Width::Avx512, false) => Some(ekf_avx512::<false>),
            (Kernel::Ekf, Width::Avx2, true) => Some(ekf_avx2::<true>),
            (Kernel::Ekf, Width::Avx2, false) => Some(ekf_avx2::<false>),
            (_, Width::Baseline, _) => None,
        };
        if let Some(k) = k {
            return k as usize;
        }
    }
    let _ = (width, phase);
    match kernel {
        Kernel::Ukf => ukf_step_lanes as *const () as usize,
        Kernel::Ekf => ekf_step_lanes as *const () as usize,
    }
}

/// One step of every lane with the UKF ([`super::Ukf`]'s arithmetic).
pub fn ukf_step_lanes(
    lanes: &mut Lanes,
    dt_s: f64,
    q_vv: f64,
    obs: &Observation,
    ch: &Channel<'_>,
    noise: &MeasNoise,
) {
    let k = Shared::new(dt_s, q_vv, obs, ch, noise);
    let phase = obs.phase_rad.is_some();
    lanes.dim = if phase { 2 } else { 1 };
    let width = lanes.width_for_len();
    lanes.step_padded(|lanes| {
        // SAFETY: the CPU has the build's features (checked when the width was set).
        #[cfg(target_arch = "x86_64")]
        match (width, phase) {
            (Width::Avx512, true) => return unsafe { ukf_avx512::<true>(lanes, &k) },
            (Width::Avx512, false) => return unsafe { ukf_avx512::<false>(lanes, &k) },
            (Width::Avx2, true) => return unsafe { ukf_avx2::<true>(lanes, &k) },
            (Width::Avx2, false) => return unsafe { ukf_avx2::<false>(lanes, &k) },
            (Width::Baseline, _) => {}
        }
        if phase {
            ukf_lanes::<true>(lanes, &k)
        } else {
            ukf_lanes::<false>(lanes, &k)
        }
    });
}

/// One step of every lane with the EKF ([`super::Ekf`]'s arithmetic).
pub fn ekf_step_lanes(
    lanes: &mut Lanes,
    dt_s: f64,
    q_vv: f64,
    obs: &Observation,
    ch: &Channel<'_>,
    noise: &MeasNoise,
) {
    let k = Shared::new(dt_s, q_vv, obs, ch, noise);
    let phase = obs.phase_rad.is_some();
    lanes.dim = if phase { 2 } else { 1 };
    let width = lanes.width_for_len();
    lanes.step_padded(|lanes| {
        // SAFETY: the CPU has the build's features (checked when the width was set).
        #[cfg(target_arch = "x86_64")]
        match (width, phase) {
            (Width::Avx512, true) => return unsafe { ekf_avx512::<true>(lanes, &k) },
            (Width::Avx512, false) => return unsafe { ekf_avx512::<false>(lanes, &k) },
            (Width::Avx2, true) => return unsafe { ekf_avx2::<true>(lanes, &k) },
            (Width::Avx2, false) => return unsafe { ekf_avx2::<false>(lanes, &k) },
            (Width::Baseline, _) => {}
        }
        if phase {
            ekf_lanes::<true>(lanes, &k)
        } else {
            ekf_lanes::<false>(lanes, &k)
        }
    });
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
unsafe fn ukf_avx2<const PHASE: bool>(lanes: &mut Lanes, k: &Shared) {
    ukf_lanes::<PHASE>(lanes, k)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
unsafe fn ekf_avx2<const PHASE: bool>(lanes: &mut Lanes, k: &Shared) {
    ekf_lanes::<PHASE>(lanes, k)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,avx512f,avx512dq,avx512vl")]
unsafe fn ukf_avx512<const PHASE: bool>(lanes: &mut Lanes, k: &Shared) {
    ukf_lanes::<PHASE>(lanes, k)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,avx512f,avx512dq,avx512vl")]
unsafe fn ekf_avx512<const PHASE: bool>(lanes: &mut Lanes, k: &Shared) {
    ekf_lanes::<PHASE>(lanes, k)
}

/// `body` for each index of a fixed list, written out: after expansion every index is a
/// constant, the small arrays live in registers and the one loop left (over lanes) vectorises.
macro_rules! unrolled {
    ($i:ident in [$($k:literal),*] $body:block) => {
        $({
            let $i: usize = $k;
            $body
        })*
    };
}

/// Sigma-point weights (as the UKF's): ω_0 = κ/(n_a + κ), ω_i = 1/(2(n_a + κ)).
const W0: f64 = KAPPA / (N_A as f64 + KAPPA);
const WI: f64 = 0.5 / (N_A as f64 + KAPPA);
const W: [f64; N_SIGMA] = [W0, WI, WI, WI, WI, WI, WI];

/// Calls `$kernel(k, d, v, pdd, pdv, pvv, nis, nis_rssi, nis_phase, done)` on the lanes in use,
/// each array its own argument (see [`ukf_lanes_of`] for why). Written out where it is used, as
/// the same call by hand would be: a function taking the kernel as a value stopped it being
/// inlined into its build's `target_feature` function.
macro_rules! with_arrays {
    ($kernel:expr, $k:expr, $lanes:expr) => {{
        let lanes: &mut Lanes = $lanes;
        let n = lanes.len;
        $kernel(
            $k,
            &mut lanes.d[..n],
            &mut lanes.v[..n],
            &mut lanes.pdd[..n],
            &mut lanes.pdv[..n],
            &mut lanes.pvv[..n],
            &mut lanes.nis[..n],
            &mut lanes.nis_rssi[..n],
            &mut lanes.nis_phase[..n],
            &mut lanes.done[..n],
        )
    }};
}

/// The UKF step (eqs. 13-18) of each lane; see [`super::ukf`] for the derivation, which this
/// follows operation for operation.
#[inline(always)]
fn ukf_lanes<const PHASE: bool>(lanes: &mut Lanes, k: &Shared) {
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
        unrolled!(i in [0, 1, 2, 3, 4, 5, 6] {
            xm[0] += W[i] * xi[i][0];
            xm[1] += W[i] * xi[i][1];
        });
        let (mut pp_dd, mut pp_dv, mut pp_vv) = (0.0, 0.0, 0.0);
        unrolled!(i in [0, 1, 2, 3, 4, 5, 6] {
            let (a, b) = (xi[i][0] - xm[0], xi[i][1] - xm[1]);
            pp_dd += W[i] * a * a;
            pp_dv += W[i] * a * b;
            pp_vv += W[i] * b * b;
        });
        // The model at the centre and centre ± the first two offsets (`Channel::predict_around`:
        // θ(d_c ± δ) by angle addition).
        let d_c = centre[0];
        let theta_c = k.phi_g0 - 2.0 * k.beta * d_c;
        ok &= theta_c.abs() <= vmath::SIN_COS_MAX;
        let (sc, cc) = vmath::sin_cos(theta_c);
        let (zc, okc) = k.at_trig(d_c, sc, cc);
        ok &= okc;
        let mut z = [zc; N_SIGMA];
        unrolled!(a in [0, 1] {
            let delta = offs[a][0];
            let (dp, dm) = (d_c + delta, d_c - delta);
            let ang = 2.0 * k.beta * delta;
            // The same bits as the model's Taylor series up to π/4 (no reduction needed), an
            // ulp or so from the library's beyond 0.8 (the model's switch to it).
            ok &= ang.abs() <= vmath::SIN_COS_MAX;
            let (sd, cd) = vmath::sin_cos(ang);
            let (plus, okp) = k.at_trig(dp, sc * cd - cc * sd, cc * cd + sc * sd);
            let (minus, okm) = k.at_trig(dm, sc * cd + cc * sd, cc * cd - sc * sd);
            ok &= okp & okm;
            z[1 + a] = plus;
            z[1 + N_A + a] = minus;
        });
        let mut zr_mean = 0.0;
        let mut zp_dev = 0.0;
        unrolled!(i in [0, 1, 2, 3, 4, 5, 6] {
            zr_mean += W[i] * z[i].0;
            zp_dev += W[i] * vmath::wrap_phase_residual(z[i].1 - zc.1);
        });
        let zp_mean = zc.1 + zp_dev;
        ok &= zp_mean.abs() <= vmath::WRAP_MAX;

        let (x_new, p_new, nis, nis_r, nis_p);
        if PHASE {
            let (mut srr, mut srp, mut spp) = (k.var_r, 0.0, k.var_p);
            let (mut xd_r, mut xd_p, mut xv_r, mut xv_p) = (0.0, 0.0, 0.0, 0.0);
            unrolled!(i in [0, 1, 2, 3, 4, 5, 6] {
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
            unrolled!(i in [0, 1, 2, 3, 4, 5, 6] {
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

/// The EKF step (eqs. 5-10, Joseph form) of each lane; see [`super::ekf`], which this follows
/// operation for operation.
#[inline(always)]
fn ekf_lanes<const PHASE: bool>(lanes: &mut Lanes, k: &Shared) {
    with_arrays!(ekf_lanes_of::<PHASE>, k, lanes)
}

/// [`ekf_lanes`] on the arrays, each its own argument, for the same reasons as
/// [`ukf_lanes_of`].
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
        ok &= (dd >= k.floor) & (dd >= k.near_below);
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
        ok &= vmath::ln_ok(mag2) & vmath::atan2_ok(y, x);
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

/// Whether a lane's new state may be kept: non-finite results are the reference filter's error,
/// a covariance needing repair its repair (such a lane is left to it). Both comparisons of
/// each pair evaluated: no branch in the vector loop.
#[inline(always)]
fn result_ok(x_new: [f64; 2], p_new: [f64; 3], nis: f64) -> bool {
    let finite =
        (x_new[0].abs() <= f64::MAX) & (x_new[1].abs() <= f64::MAX) & (nis.abs() <= f64::MAX);
    let pd = (p_new[0] > 0.0)
        & (p_new[0] * p_new[2] - p_new[1] * p_new[1] > 0.0)
        & (p_new[2].abs() <= f64::MAX);
    finite & pd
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

#[cfg(test)]
mod tests {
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
}

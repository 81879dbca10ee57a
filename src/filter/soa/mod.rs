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
//! On x86-64 the kernels are compiled three times, for the baseline (SSE2, two lanes per
//! instruction), for AVX2 (four) and for AVX-512 (eight), and picked at run time ([`Width`]). No
//! fused multiply-add is enabled, so every build gives the same bits. The instructions keep the
//! source's order (LLVM's machine scheduler is off, [`SCHEDULER_OFF`]): the UKF kernel writes
//! its model evaluations in lockstep so that their chains overlap.
//!
//! Here: the lanes, the builds and the dispatch to them. The kernels' arithmetic is in
//! `ukf_kernel.rs` and `ekf_kernel.rs`.
//!
//! Pure: no I/O, no clocks; no allocation once the lanes have their capacity.

use super::vmath;
use super::{Filter, FilterError, Innovation, MeasNoise, Observation};
use crate::filter::linalg::Cov2;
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

/// Read-only slices of the lanes in use ([`Lanes::view`]): tag, d (m), v (m/s), P_dd (m²) and,
/// after a step, whether the fast path handled each lane and its innovation.
#[derive(Debug, Clone, Copy)]
pub struct LanesView<'a> {
    pub tag: &'a [u32],
    pub d: &'a [f64],
    pub v: &'a [f64],
    pub pdd: &'a [f64],
    pub done: &'a [bool],
    /// After a step: each lane's innovation (see [`Innovation`]), where the fast path handled it.
    pub nis: &'a [f64],
    pub nis_rssi: &'a [f64],
    pub nis_phase: &'a [f64],
    pub dim: u8,
}

impl LanesView<'_> {
    /// Lane j's innovation, for a lane the fast path handled ([`Lanes::done`]).
    #[inline(always)]
    pub fn innovation(&self, j: usize) -> Innovation {
        Innovation {
            nis: self.nis[j],
            dim: self.dim,
            nis_rssi: self.nis_rssi[j],
            nis_phase: self.nis_phase[j],
        }
    }
}

/// Whether this build has LLVM's machine scheduler off, as `.cargo/config.toml` asks on x86-64
/// (see `build.rs`): the kernels evaluate the model's points in lockstep, which the scheduler
/// undoes (benches/PERFORMANCE.md, thirteenth round). Speed only: the bits are the same.
pub const SCHEDULER_OFF: bool = cfg!(m6e_misched_off);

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

    /// Asks for lane j's state ([`crate::prefetch`]), which a step reads and writes.
    pub fn prefetch_lane(&self, j: usize) {
        use crate::prefetch::value;
        for a in [&self.d, &self.v, &self.pdd, &self.pdv, &self.pvv] {
            if let Some(x) = a.get(j) {
                value(x);
            }
        }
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

    #[inline(always)]
    pub fn len(&self) -> usize {
        self.len
    }

    pub fn is_empty(&self) -> bool {
        self.len == 0
    }

    #[inline(always)]
    pub fn tag(&self, j: usize) -> u32 {
        self.tag[..self.len][j]
    }

    /// Lane j's mean and covariance (after a step: the new ones if [`Lanes::done`]).
    #[inline(always)]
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

    /// Sets lane j's mean [d_m, v_mps] and covariance `p`.
    #[inline(always)]
    pub fn set_state(&mut self, j: usize, mean: [f64; 2], p: Cov2) {
        assert!(j < self.len);
        self.d[j] = mean[0];
        self.v[j] = mean[1];
        self.pdd[j] = p.dd;
        self.pdv[j] = p.dv;
        self.pvv[j] = p.vv;
    }

    /// After a step: lane j's innovation if the fast path handled it, `None` if the reference
    /// filter must step it (its state is untouched).
    #[inline(always)]
    pub fn done(&self, j: usize) -> Option<Innovation> {
        self.done[..self.len][j].then(|| Innovation {
            nis: self.nis[j],
            dim: self.dim,
            nis_rssi: self.nis_rssi[j],
            nis_phase: self.nis_phase[j],
        })
    }

    /// The lanes in use as slices, for a pass over many of them: the slices' pointers and
    /// lengths are then values the compiler keeps in registers, where this struct's fields were
    /// loaded again at every lane once the pass had written anything through another pointer.
    #[inline(always)]
    pub fn view(&self) -> LanesView<'_> {
        let n = self.len;
        LanesView {
            tag: &self.tag[..n],
            d: &self.d[..n],
            v: &self.v[..n],
            pdd: &self.pdd[..n],
            done: &self.done[..n],
            nis: &self.nis[..n],
            nis_rssi: &self.nis_rssi[..n],
            nis_phase: &self.nis_phase[..n],
            dim: self.dim,
        }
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
    /// The smallest d a lane may use: the floor, or where the near-field table ends if that is
    /// higher (lanes below are deferred: the reference clamps to the floor and adds the table).
    d_min: f64,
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
            d_min: if p.near_field.is_empty() {
                p.d_floor_m
            } else {
                p.d_floor_m.max(p.near_field_below_m)
            },
        }
    }

    /// The model at N distances d (≥ the floor) from sin and cos of θ(d), as
    /// `Channel::at_trig`, and whether the lane may use each; the N in lockstep (see
    /// [`vmath::sin_cos_n`]).
    #[inline(always)]
    fn at_trig_n<const N: usize>(
        &self,
        d: [f64; N],
        s: [f64; N],
        c: [f64; N],
    ) -> ([(f64, f64); N], [bool; N]) {
        let (mut x, mut y, mut mag2, mut ok) = ([0.0; N], [0.0; N], [0.0; N], [false; N]);
        for i in 0..N {
            let g = self.gamma0 / (d[i] + d[i] * d[i] * self.inv_d0);
            x[i] = 1.0 + g * c[i];
            y[i] = g * s[i];
            mag2[i] = x[i] * x[i] + y[i] * y[i];
            // `ln_ok(x² + y²)` implies `atan2_ok(y, x)` (see [`vmath::ln_ok`]).
            ok[i] = (d[i] >= self.d_min) & vmath::ln_ok(mag2[i]);
        }
        // The logarithms, then the angles: all ten in lockstep held more values than there
        // are registers, and ran slower (benches/PERFORMANCE.md, thirteenth round).
        let ln = vmath::ln_n(mag2);
        let arg = vmath::atan2_n(y, x);
        let mut z = [(0.0, 0.0); N];
        for i in 0..N {
            z[i] = (self.rssi0 + K_DB * ln[i], 2.0 * arg[i] + self.offset);
        }
        (z, ok)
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

/// Each weight x replaced by e^(x − wmax) ([`vmath::exp_weight`]), in the AVX2 build where
/// `width` allows: the bank's estimate at every read. The same bits in every build. (No
/// AVX-512 build: the hosts measured since it was written have none.)
pub fn exp_weights(x: &mut [f64], wmax: f64, width: Width) {
    // SAFETY: the CPU has AVX2 (checked when the width was set).
    #[cfg(target_arch = "x86_64")]
    if width != Width::Baseline {
        return unsafe { exp_weights_avx2(x, wmax) };
    }
    let _ = width;
    exp_weights_of(x, wmax)
}

/// The function [`exp_weights`] runs at `width` ([`crate::prefetch::HotCode`]).
pub fn exp_weights_entry(width: Width) -> usize {
    #[cfg(target_arch = "x86_64")]
    if width != Width::Baseline {
        return exp_weights_avx2 as unsafe fn(&mut [f64], f64) as usize;
    }
    let _ = width;
    exp_weights as fn(&mut [f64], f64, Width) as usize
}

#[inline(always)]
fn exp_weights_of(x: &mut [f64], wmax: f64) {
    x.iter_mut().for_each(|x| *x = vmath::exp_weight(*x - wmax));
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
unsafe fn exp_weights_avx2(x: &mut [f64], wmax: f64) {
    exp_weights_of(x, wmax)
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

/// Calls `$kernel(k, d, v, pdd, pdv, pvv, nis, nis_rssi, nis_phase, done)` on the lanes in use,
/// each array its own argument (see `ukf_kernel::ukf_lanes_of` for why). Written out where it
/// is used, as the same call by hand would be: a function taking the kernel as a value stopped
/// it being inlined into its build's `target_feature` function.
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

// The kernels' arithmetic, one file per filter; they use the macros above.
mod ekf_kernel;
mod ukf_kernel;

use ekf_kernel::ekf_lanes;
use ukf_kernel::ukf_lanes;

#[cfg(test)]
mod tests;

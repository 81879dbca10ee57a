//! The bank's parameters (`[pair.filter]`), their defaults and their validation.

/// Which filter each hypothesis runs (`[pair.filter] kind`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum FilterKind {
    /// `"mhukf"`: unscented (paper Sec. III-B).
    Mhukf,
    /// `"mhekf"`: extended (paper Sec. III-A).
    Mhekf,
}

impl FilterKind {
    pub fn as_str(self) -> &'static str {
        match self {
            FilterKind::Mhukf => "mhukf",
            FilterKind::Mhekf => "mhekf",
        }
    }

    pub fn parse(s: &str) -> Option<FilterKind> {
        match s {
            "mhukf" => Some(FilterKind::Mhukf),
            "mhekf" => Some(FilterKind::Mhekf),
            _ => None,
        }
    }
}

/// Which multi-hypothesis algorithm runs over the filters (`[pair.filter] bank`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum BankMode {
    /// `"robust"` (default): the paper's bank with what real reads need added
    /// (docs/estimator.md): physical hypotheses, the full Gaussian likelihood in the weights,
    /// inferred noise, lost detection and recovery, "motion changed" hypotheses, merging.
    #[default]
    Robust,
    /// `"paper"`: the paper's algorithm exactly (Sec. III): n_f instances over
    /// [d_min, d_max], a predict before every update (the first over the paper's ΔT = 1 s),
    /// the weight update of eqs. 12/20, the largest weight selected; nothing added, dropped,
    /// merged, re-seeded or adapted, the phase always used, the model clamped at
    /// [`PAPER_D_FLOOR_M`].
    Paper,
}

impl BankMode {
    pub fn as_str(self) -> &'static str {
        match self {
            BankMode::Robust => "robust",
            BankMode::Paper => "paper",
        }
    }

    pub fn parse(s: &str) -> Option<BankMode> {
        match s {
            "robust" => Some(BankMode::Robust),
            "paper" => Some(BankMode::Paper),
            _ => None,
        }
    }
}

/// Where the paper's bank clamps the model (its far-field formula has a pole at d = 0), metres.
pub const PAPER_D_FLOOR_M: f64 = 0.001;
/// The paper's step ΔT, seconds: what the paper's bank predicts over before its first read.
pub const PAPER_DT_S: f64 = 1.0;

/// Whether the phase is used (`[pair.filter] phase`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum PhaseMode {
    /// `"auto"`: use it, unless the first [`PHASE_AUTO_READS`] reads all report the same phase
    /// while their RSSI or channel changed (an M6e Nano reports 0 or a constant), in which case
    /// the bank restarts on RSSI alone and replays those reads. (A real phase changes with the
    /// channel and with the distance.)
    Auto,
    /// `"on"`: always use the phase.
    On,
    /// `"off"`: RSSI only.
    Off,
}

impl PhaseMode {
    pub fn as_str(self) -> &'static str {
        match self {
            PhaseMode::Auto => "auto",
            PhaseMode::On => "on",
            PhaseMode::Off => "off",
        }
    }

    pub fn parse(s: &str) -> Option<PhaseMode> {
        match s {
            "auto" => Some(PhaseMode::Auto),
            "on" => Some(PhaseMode::On),
            "off" => Some(PhaseMode::Off),
            _ => None,
        }
    }
}

/// Reads looked at by [`PhaseMode::Auto`] before deciding that the phase is junk.
pub const PHASE_AUTO_READS: usize = 24;

/// Largest `lost_window`, reads.
pub const MAX_WINDOW: usize = 32;

/// The bank's parameters: `[pair.filter]` in the configuration (docs/interfaces.md). The defaults are the
/// daemon's own, chosen for real motion rather than copied from one of the paper's runs.
#[derive(Debug, Clone, PartialEq)]
pub struct BankParams {
    /// `bank`: the robust bank (default) or the paper's own.
    pub bank: BankMode,
    /// `kind`: MHUKF or MHEKF. Default MHUKF (the paper's better one).
    pub kind: FilterKind,
    /// `hypotheses`: n_f. Default 50 (paper Sec. IV-E, V).
    pub hypotheses: usize,
    /// `d_min_m`: hypotheses start (and are re-seeded) evenly over [d_min_m, d_max_m].
    /// Default 0.01 m (paper).
    pub d_min_m: f64,
    /// `d_max_m`: default 0.2 m (paper Sec. IV-F, V).
    pub d_max_m: f64,
    /// `d_floor_m`: no hypothesis is trusted below this (the far-field model's pole is at 0).
    /// Default 0.005 m.
    pub d_floor_m: f64,
    /// `d_ceiling_m`: nor above this. Default 1.0 m (beyond ~0.5 m the model is flat).
    pub d_ceiling_m: f64,
    /// `sigma_rssi_db`: RSSI noise assumed. Default 0.6 dB: the paper's 0.5 dB plus the
    /// reader's integer-dBm quantization (uniform, sd 1/√12 ≈ 0.29 dB), root-sum-square.
    pub sigma_rssi_db: f64,
    /// `sigma_phase_deg`: phase noise assumed. Default 3°: about 2° of read noise plus the
    /// integer-degree quantization and some model mismatch; the paper's simulations' 10°
    /// throws away most of the phase's information, its experiments' 0.2° (Sec. V) trusts the
    /// model far beyond what it is. Both σ are where the robust bank's noise inference starts:
    /// it learns the reads' own noise, from a third to five times σ (the paper's bank uses
    /// them as given).
    pub sigma_phase_deg: f64,
    /// `sigma_v0_mps`: initial velocity sd, also that of re-seeded and spawned hypotheses.
    /// Default 0.01 m/s: instances start at v = 0 while the target may already move at a cm/s
    /// or so; the paper's 1e-4..1e-3 m/s makes the start (and every recovery) lag.
    pub sigma_v0_mps: f64,
    /// `sigma_dv_mps`: velocity random walk of a moving hypothesis, sd sigma_dv_mps·√(Δt/1 s).
    /// Default 0.0003 m/s: smooth motion. Stops, starts and manoeuvres are not left to this
    /// random walk (a single filter with a tight σ_dv lags by centimetres at every turn, one
    /// with a loose σ_dv is noisy everywhere): once a second the bank adds "motion changed"
    /// hypotheses at the selected one's distance, a held one (a hundredth of σ_dv), two
    /// restarted ones (v = 0, σ_v0 and a quarter of it), an agile one (ten times σ_dv) and,
    /// while it moves, a turned one (the selected velocity reversed) and a steady one (a third
    /// of σ_dv), and the one that explains the reads best takes over.
    pub sigma_dv_mps: f64,
    /// `phase`: use the phase, or not, or detect ("auto", default).
    pub phase: PhaseMode,
    /// `prune`: drop instances more than `prune_nats` behind the leader (saves time). Default
    /// false: the full bank is the most robust.
    pub prune: bool,
    /// `prune_nats`: how far behind (in log-weight) an instance is hopeless. Default 50.
    pub prune_nats: f64,
    /// `lost_window_s`: the span of read time the lost test's normalised innovations are
    /// summed over (an exponentially forgetting window). Default 0.25 s.
    pub lost_window_s: f64,
    /// `lost_window`: the fewest reads that window holds (at a low read rate it spans longer
    /// than `lost_window_s`), and the reads a hypothesis must have seen before it is tested.
    /// Default 8.
    pub lost_window: usize,
    /// `lost_p`: false-alarm probability of that test per read, if the selection is right.
    /// Default 1e-4.
    pub lost_p: f64,
}

impl Default for BankParams {
    fn default() -> BankParams {
        BankParams {
            bank: BankMode::Robust,
            kind: FilterKind::Mhukf,
            hypotheses: 50,
            d_min_m: 0.01,
            d_max_m: 0.2,
            d_floor_m: 0.005,
            d_ceiling_m: 1.0,
            sigma_rssi_db: 0.6,
            sigma_phase_deg: 3.0,
            sigma_v0_mps: 0.01,
            sigma_dv_mps: 0.0003,
            phase: PhaseMode::Auto,
            prune: false,
            prune_nats: 50.0,
            lost_window_s: 0.25,
            lost_window: 8,
            lost_p: 1e-4,
        }
    }
}

/// Why [`BankParams`] were refused (names are the configuration keys).
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum BankError {
    #[error("{name} must be finite and > 0, got {value}")]
    NotPositive { name: &'static str, value: f64 },
    #[error("hypotheses must be 1..=4096, got {0}")]
    Hypotheses(usize),
    #[error("need d_floor_m < d_min_m < d_max_m <= d_ceiling_m, got {d_floor_m}, {d_min_m}, {d_max_m}, {d_ceiling_m}")]
    Range {
        d_floor_m: f64,
        d_min_m: f64,
        d_max_m: f64,
        d_ceiling_m: f64,
    },
    #[error("lost_window must be 2..={MAX_WINDOW}, got {0}")]
    LostWindow(usize),
    #[error("lost_p must be in (0, 0.5), got {0}")]
    LostP(f64),
}

fn check_positive(name: &'static str, value: f64) -> Result<(), BankError> {
    if value.is_finite() && value > 0.0 {
        Ok(())
    } else {
        Err(BankError::NotPositive { name, value })
    }
}

impl BankParams {
    /// Checks the parameters (the configuration calls this to name a bad key).
    pub fn validate(&self) -> Result<(), BankError> {
        if !(1..=4096).contains(&self.hypotheses) {
            return Err(BankError::Hypotheses(self.hypotheses));
        }
        check_positive("d_floor_m", self.d_floor_m)?;
        check_positive("d_min_m", self.d_min_m)?;
        check_positive("d_max_m", self.d_max_m)?;
        check_positive("d_ceiling_m", self.d_ceiling_m)?;
        // The paper's bank has no physical range: only where the hypotheses start matters.
        let range_ok = match self.bank {
            BankMode::Robust => {
                self.d_floor_m < self.d_min_m
                    && self.d_min_m < self.d_max_m
                    && self.d_max_m <= self.d_ceiling_m
            }
            BankMode::Paper => self.d_min_m < self.d_max_m,
        };
        if !range_ok {
            return Err(BankError::Range {
                d_floor_m: self.d_floor_m,
                d_min_m: self.d_min_m,
                d_max_m: self.d_max_m,
                d_ceiling_m: self.d_ceiling_m,
            });
        }
        check_positive("sigma_rssi_db", self.sigma_rssi_db)?;
        check_positive("sigma_phase_deg", self.sigma_phase_deg)?;
        check_positive("sigma_v0_mps", self.sigma_v0_mps)?;
        check_positive("sigma_dv_mps", self.sigma_dv_mps)?;
        check_positive("prune_nats", self.prune_nats)?;
        check_positive("lost_window_s", self.lost_window_s)?;
        if !(2..=MAX_WINDOW).contains(&self.lost_window) {
            return Err(BankError::LostWindow(self.lost_window));
        }
        if !(self.lost_p > 0.0 && self.lost_p < 0.5) {
            return Err(BankError::LostP(self.lost_p));
        }
        Ok(())
    }
}

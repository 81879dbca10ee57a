//! The TOML configuration (docs/interfaces.md "Configuration"), validated, with errors that name the file,
//! the line and what was expected.
//!
//! The structs are plain data: the daemon maps them onto the model's and the filter's parameters.
//! Every key is documented in `config/m6e-track.toml`, which a test parses and validates.
//!
//! - [`Config::from_toml_str`] / [`Config::from_file`]: parse, reject unknown keys and bad values,
//!   then check ranges and cross-field rules ([`validate`]).
//! - [`Config::validate_for_live`]: the extra rules for talking to a real reader (a region).
//! - [`load`]: the loading order of docs/interfaces.md (`--config`, capture header, system file, defaults).

mod error;
mod file;
pub mod limits;
mod load;
mod locate;
pub mod mqtt;
pub mod regions;
mod validate;

use std::path::PathBuf;

use serde::{Deserialize, Deserializer, Serialize, Serializer};

use crate::filter::bank::{BankMode, BankParams};
use crate::mercury::Epc;

pub use error::{ConfigError, Problem};
pub use file::MAX_CONFIG_BYTES;
pub use limits::{MAX_HYPOTHESES, MAX_PAIRS, MAX_TOTAL_HYPOTHESES};
pub use load::{load, load_from, HeaderConfig, Loaded, Source, SYSTEM_PATH};
pub use regions::{region_code, region_name};

/// The whole configuration. Every section may be left out (built-in defaults).
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Config {
    pub serial: SerialConfig,
    pub reader: ReaderConfig,
    pub output: OutputConfig,
    pub log: LogConfig,
    /// `[[pair]]`: one probe/target pair each, with its own model and filter parameters.
    #[serde(rename = "pair", skip_serializing_if = "Vec::is_empty")]
    pub pairs: Vec<PairConfig>,
    /// `[mqtt]`: for `m6e-track mqtt` only; with it, pair names are topic levels. Boxed: the
    /// daemon carries it along unused.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub mqtt: Option<Box<mqtt::MqttConfig>>,
}

/// `[serial]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SerialConfig {
    /// The reader's serial device.
    pub port: PathBuf,
    /// The host baud rate to run at (the driver probes the module's current one first).
    pub baud: u32,
    /// Keys of earlier versions that no longer do anything ([`REMOVED_SERIAL_KEYS`]): read only
    /// so that a configuration naming them gets a clear message.
    #[serde(default, skip_serializing, rename = "keep_warm_us")]
    pub removed_keep_warm_us: Option<toml::Value>,
    #[serde(default, skip_serializing, rename = "prefetch")]
    pub removed_prefetch: Option<toml::Value>,
    #[serde(default, skip_serializing, rename = "cpu_latency_us")]
    pub removed_cpu_latency_us: Option<toml::Value>,
}

/// `[serial]` keys that were removed, and what to do instead. A configuration file that sets
/// one is refused (with its line); a capture header that does is replayed with a warning, so
/// that every recording still replays.
pub const REMOVED_SERIAL_KEYS: &[(&str, &str)] = &[
    (
        "keep_warm_us",
        "the read path is no longer rehearsed between reads; delete the line",
    ),
    (
        "prefetch",
        "the daemon no longer prefetches its code before reads; delete the line",
    ),
    (
        "cpu_latency_us",
        "the daemon no longer holds a CPU latency request; delete the line and, if wanted, \
         use a tuned profile or PM QoS (systemd/README.md)",
    ),
];

/// The `(key, why)` entries of `keys` whose flag in `set` (same order) is true.
fn keys_set(
    keys: &'static [(&'static str, &'static str)],
    set: &[bool],
) -> Vec<(&'static str, &'static str)> {
    keys.iter()
        .zip(set)
        .filter_map(|(&k, &set)| set.then_some(k))
        .collect()
}

impl SerialConfig {
    /// The removed keys this `[serial]` sets, with what to do instead.
    pub fn removed_keys(&self) -> Vec<(&'static str, &'static str)> {
        let set = [
            self.removed_keep_warm_us.is_some(),
            self.removed_prefetch.is_some(),
            self.removed_cpu_latency_us.is_some(),
        ];
        keys_set(REMOVED_SERIAL_KEYS, &set)
    }

    /// Forgets the removed keys (a capture header's, after the warning).
    pub fn clear_removed_keys(&mut self) {
        self.removed_keep_warm_us = None;
        self.removed_prefetch = None;
        self.removed_cpu_latency_us = None;
    }
}

impl Default for SerialConfig {
    fn default() -> Self {
        SerialConfig {
            port: PathBuf::from("/dev/m6e"),
            baud: 115_200,
            removed_keep_warm_us: None,
            removed_prefetch: None,
            removed_cpu_latency_us: None,
        }
    }
}

/// Baud rates an M6e-family module accepts (docs/protocol.md 1, the Mercury API's probe list).
pub const BAUD_RATES: &[u32] = &[
    9600, 19200, 38400, 57600, 115_200, 230_400, 460_800, 921_600,
];

/// `[reader]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ReaderConfig {
    /// Mercury region name (docs/protocol.md 4.4, see [`regions::regions`]); required when running live.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub region: Option<String>,
    /// Read TX power, dBm (sent as centi-dBm, docs/protocol.md 4.8); checked against the module's limits.
    pub power_dbm: f64,
    /// Logical antennas (TX ports, 1-based) to read on, in search order.
    pub antennas: Vec<u8>,
    /// Hop table, kHz. One entry = fixed frequency; empty = the region's own hop table.
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub frequencies_khz: Vec<u32>,
    /// Gen2 session (docs/protocol.md 4.10 key 0x00).
    pub session: Session,
    /// Gen2 inventory target (docs/protocol.md 4.10 key 0x01).
    pub target: Target,
}

impl Default for ReaderConfig {
    fn default() -> Self {
        ReaderConfig {
            region: None,
            power_dbm: 27.0,
            antennas: vec![1],
            frequencies_khz: Vec::new(),
            session: Session::S0,
            target: Target::A,
        }
    }
}

impl ReaderConfig {
    /// The region code of the configured region (docs/protocol.md 4.4), if one is configured.
    pub fn region_code(&self) -> Option<u8> {
        self.region.as_deref().and_then(region_code)
    }
}

/// Most entries a hop table may have (docs/protocol.md 4.5).
pub const MAX_HOP_TABLE: usize = 62;
/// Highest read power any M6e-family module allows, dBm (docs/protocol.md 9: M6e-A 31.5 dBm).
pub const MAX_POWER_DBM: f64 = 31.5;
/// UHF RFID band accepted in `frequencies_khz` (the regions of docs/protocol.md 4.4 all lie inside).
pub const FREQ_MIN_KHZ: u32 = 840_000;
pub const FREQ_MAX_KHZ: u32 = 960_000;

/// Gen2 session S0..S3. S0 (the default) lets a tag answer every round: many reads per second,
/// which is what the estimator wants.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum Session {
    S0,
    S1,
    S2,
    S3,
}

impl Session {
    /// The wire value of Gen2 key 0x00 (docs/protocol.md 4.10).
    pub fn code(self) -> u8 {
        self as u8
    }
}

/// Gen2 inventory target: A, B, or alternating AB / BA.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum Target {
    A,
    B,
    AB,
    BA,
}

impl Target {
    /// The two wire bytes of Gen2 key 0x01 (docs/protocol.md 4.10).
    pub fn code(self) -> [u8; 2] {
        match self {
            Target::A => [0x01, 0x00],
            Target::B => [0x01, 0x01],
            Target::AB => [0x00, 0x00],
            Target::BA => [0x00, 0x01],
        }
    }
}

/// `format` of `[output]` (and `--format`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Format {
    /// One compact JSON object per line.
    #[default]
    Json,
    /// One human-readable line per object.
    Text,
}

/// `[output]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct OutputConfig {
    /// Path of the UNIX socket served when running live (`--socket` overrides, `--no-socket` off).
    pub socket: PathBuf,
    /// Stdout format.
    pub format: Format,
    /// Also emit `READ` objects on stdout (as `--reads`).
    pub reads: bool,
    /// Objects queued per socket client before it starts missing objects (then it gets `LAG`).
    pub client_queue: usize,
    /// A client that has missed more than this many objects without catching up is dropped.
    pub client_max_dropped: u64,
    /// Socket clients at once; the next one gets an `ERROR` line and is closed.
    pub max_clients: usize,
    /// Socket clients at once of one account (by the peer's uid).
    pub max_clients_per_uid: usize,
}

impl Default for OutputConfig {
    fn default() -> Self {
        OutputConfig {
            socket: PathBuf::from("/run/m6e-track.sock"),
            format: Format::Json,
            reads: false,
            client_queue: 1024,
            client_max_dropped: 10_000,
            max_clients: 64,
            max_clients_per_uid: 16,
        }
    }
}

/// `[log]`.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct LogConfig {
    /// Lowest level logged to stderr (`M6E_TRACK_LOG` overrides it with a full filter).
    pub level: LogLevel,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum LogLevel {
    Off,
    Error,
    Warn,
    #[default]
    Info,
    Debug,
    Trace,
}

impl LogLevel {
    /// As a `tracing_subscriber::EnvFilter` directive.
    pub fn as_str(self) -> &'static str {
        match self {
            LogLevel::Off => "off",
            LogLevel::Error => "error",
            LogLevel::Warn => "warn",
            LogLevel::Info => "info",
            LogLevel::Debug => "debug",
            LogLevel::Trace => "trace",
        }
    }
}

/// `[[pair]]`: a probe tag, optionally its target tag, and the estimator's parameters.
///
/// The model assumes the probe sits at a fixed distance `d0_m` from one antenna; `d` is the
/// probe-target distance (paper eqs. 1-3).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PairConfig {
    /// Unique name, as in the `pair` field of `DIST` and `PAIR`.
    pub name: String,
    /// EPC of the probe tag (hex, case-insensitive).
    #[serde(deserialize_with = "de_epc", serialize_with = "ser_epc")]
    pub probe_epc: Epc,
    /// EPC of the target tag (informational; the estimate uses the probe's reads).
    #[serde(
        default,
        deserialize_with = "de_opt_epc",
        serialize_with = "ser_opt_epc",
        skip_serializing_if = "Option::is_none"
    )]
    pub target_epc: Option<Epc>,
    /// Only reads of the probe on this logical antenna (the model assumes one antenna).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub antenna: Option<u8>,
    /// No probe read for this long, seconds, while the reader reads (its outages do not count):
    /// `PAIR` state `stale`; re-initialised when it returns.
    #[serde(default = "default_stale_after_s")]
    pub stale_after_s: f64,
    #[serde(default)]
    pub model: ModelConfig,
    #[serde(default)]
    pub filter: FilterConfig,
}

fn default_stale_after_s() -> f64 {
    2.0
}

/// `[pair.model]`: the measurement model, paper eqs. 1-3. Defaults are the paper's.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ModelConfig {
    /// D0: fixed distance antenna-probe, metres.
    pub d0_m: f64,
    /// RSSI0: RSSI of the probe alone at D0, dBm.
    pub rssi0_dbm: f64,
    /// Γ0: magnitude of the target's reflection coefficient.
    pub gamma0: f64,
    /// ΦΓ0: phase of the target's reflection coefficient, radians.
    pub phi_gamma0_rad: f64,
    /// φ0: constant phase offset of the reader chain, radians.
    pub phi0_rad: f64,
    /// Per-channel phase offsets `[freq_khz, offset_rad]`, added to `phi0_rad` on that channel.
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub channel_phi0_rad: Vec<(u32, f64)>,
    /// Near-field calibration `[d_m, rssi_offset_db, phase_offset_rad]`, by increasing `d_m`.
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub near_field: Vec<(f64, f64, f64)>,
    /// Below this distance, metres, the near-field table applies.
    pub near_field_below_m: f64,
}

impl Default for ModelConfig {
    /// The paper's parameters (Bianchi et al. 2024, Sec. II), as the model defines them.
    fn default() -> Self {
        let m = crate::model::ModelParams::default();
        ModelConfig {
            d0_m: m.d0_m,
            rssi0_dbm: m.rssi0_dbm,
            gamma0: m.gamma0,
            phi_gamma0_rad: m.phi_gamma0_rad,
            phi0_rad: m.phi0_rad,
            channel_phi0_rad: m.channel_phi0_rad,
            near_field: m.near_field,
            near_field_below_m: m.near_field_below_m,
        }
    }
}

/// `kind` of `[pair.filter]`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum FilterKind {
    /// Multi-hypothesis unscented Kalman filter.
    #[default]
    Mhukf,
    /// Multi-hypothesis extended Kalman filter.
    Mhekf,
}

/// `[pair.filter]`: the multi-hypothesis bank. The keys that only the robust bank has are
/// optional (unset: the bank's default), so that `bank = "paper"` can refuse them when set.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct FilterConfig {
    /// The robust bank (default) or the paper's own algorithm.
    pub bank: BankMode,
    pub kind: FilterKind,
    /// n_f: hypotheses in the bank.
    pub hypotheses: u32,
    /// Hypotheses start (and are re-seeded) evenly over [d_min_m, d_max_m], metres.
    pub d_min_m: f64,
    pub d_max_m: f64,
    /// Measurement noise assumed by the filter: RSSI, dB.
    pub sigma_rssi_db: f64,
    /// Measurement noise assumed by the filter: phase, degrees.
    pub sigma_phase_deg: f64,
    /// Initial velocity uncertainty, m/s.
    pub sigma_v0_mps: f64,
    /// Velocity random walk, m/s per √s: over Δt the change has sd sigma_dv_mps·√(Δt/1 s).
    pub sigma_dv_mps: f64,
    /// Physical range, metres: no hypothesis is trusted outside [d_floor_m, d_ceiling_m].
    #[serde(skip_serializing_if = "Option::is_none")]
    pub d_floor_m: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub d_ceiling_m: Option<f64>,
    /// Use the phase ("on"), not ("off"), or decide from the first reads ("auto").
    #[serde(skip_serializing_if = "Option::is_none")]
    pub phase: Option<PhaseSetting>,
    /// Drop hypotheses more than `prune_nats` behind the leader (saves time).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub prune: Option<bool>,
    /// How far behind, in log-weight (nats), a hypothesis is hopeless when pruning.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub prune_nats: Option<f64>,
    /// The span of read time of the lost test's innovation window, seconds.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub lost_window_s: Option<f64>,
    /// The fewest reads in that window.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub lost_window: Option<u32>,
    /// False-alarm probability per read of that test when the selection is right.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub lost_p: Option<f64>,
}

/// `phase` of `[pair.filter]`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum PhaseSetting {
    /// Use the phase unless the first reads all report the same value (an M6e Nano).
    #[default]
    Auto,
    On,
    Off,
}

impl Default for FilterConfig {
    /// The estimator's own defaults ([`BankParams`]), chosen for real motion;
    /// `config/m6e-track.toml` documents why each is what it is.
    fn default() -> Self {
        let b = BankParams::default();
        FilterConfig {
            bank: b.bank,
            kind: match b.kind {
                crate::filter::bank::FilterKind::Mhukf => FilterKind::Mhukf,
                crate::filter::bank::FilterKind::Mhekf => FilterKind::Mhekf,
            },
            hypotheses: b.hypotheses as u32,
            d_min_m: b.d_min_m,
            d_max_m: b.d_max_m,
            sigma_rssi_db: b.sigma_rssi_db,
            sigma_phase_deg: b.sigma_phase_deg,
            sigma_v0_mps: b.sigma_v0_mps,
            sigma_dv_mps: b.sigma_dv_mps,
            d_floor_m: None,
            d_ceiling_m: None,
            phase: None,
            prune: None,
            prune_nats: None,
            lost_window_s: None,
            lost_window: None,
            lost_p: None,
        }
    }
}

/// The `[pair.filter]` keys that only the robust bank has, and why the paper's has none.
pub const ROBUST_ONLY_KEYS: &[(&str, &str)] = &[
    (
        "d_floor_m",
        "the paper's bank keeps every hypothesis wherever it goes (its model is clamped at 1 mm)",
    ),
    (
        "d_ceiling_m",
        "the paper's bank keeps every hypothesis wherever it goes",
    ),
    ("phase", "the paper's bank always uses the phase"),
    ("prune", "the paper's bank drops no hypothesis"),
    ("prune_nats", "the paper's bank drops no hypothesis"),
    ("lost_window_s", "the paper's bank has no lost test"),
    ("lost_window", "the paper's bank has no lost test"),
    ("lost_p", "the paper's bank has no lost test"),
];

impl FilterConfig {
    /// The robust-only keys this table sets ([`ROBUST_ONLY_KEYS`] order). `phase = "on"` is
    /// what the paper's bank does anyway and is not counted.
    pub fn robust_only_keys_set(&self) -> Vec<(&'static str, &'static str)> {
        let set = [
            self.d_floor_m.is_some(),
            self.d_ceiling_m.is_some(),
            self.phase.is_some_and(|p| p != PhaseSetting::On),
            self.prune.is_some(),
            self.prune_nats.is_some(),
            self.lost_window_s.is_some(),
            self.lost_window.is_some(),
            self.lost_p.is_some(),
        ];
        keys_set(ROBUST_ONLY_KEYS, &set)
    }

    /// The bank's parameters: the keys set, the bank's defaults for the others.
    pub fn bank_params(&self) -> BankParams {
        use crate::filter::bank::{FilterKind as Kind, PhaseMode};
        let d = BankParams::default();
        BankParams {
            bank: self.bank,
            kind: match self.kind {
                FilterKind::Mhukf => Kind::Mhukf,
                FilterKind::Mhekf => Kind::Mhekf,
            },
            hypotheses: self.hypotheses as usize,
            d_min_m: self.d_min_m,
            d_max_m: self.d_max_m,
            d_floor_m: self.d_floor_m.unwrap_or(d.d_floor_m),
            d_ceiling_m: self.d_ceiling_m.unwrap_or(d.d_ceiling_m),
            sigma_rssi_db: self.sigma_rssi_db,
            sigma_phase_deg: self.sigma_phase_deg,
            sigma_v0_mps: self.sigma_v0_mps,
            sigma_dv_mps: self.sigma_dv_mps,
            phase: match self.phase {
                None => d.phase,
                Some(PhaseSetting::Auto) => PhaseMode::Auto,
                Some(PhaseSetting::On) => PhaseMode::On,
                Some(PhaseSetting::Off) => PhaseMode::Off,
            },
            prune: self.prune.unwrap_or(d.prune),
            prune_nats: self.prune_nats.unwrap_or(d.prune_nats),
            lost_window_s: self.lost_window_s.unwrap_or(d.lost_window_s),
            lost_window: self.lost_window.map_or(d.lost_window, |w| w as usize),
            lost_p: self.lost_p.unwrap_or(d.lost_p),
        }
    }
}

fn de_epc<'de, D: Deserializer<'de>>(d: D) -> Result<Epc, D::Error> {
    let s = String::deserialize(d)?;
    s.parse::<Epc>()
        .map_err(|e| serde::de::Error::custom(format!("invalid EPC \"{s}\": {e}")))
}

fn de_opt_epc<'de, D: Deserializer<'de>>(d: D) -> Result<Option<Epc>, D::Error> {
    de_epc(d).map(Some)
}

fn ser_epc<S: Serializer>(epc: &Epc, s: S) -> Result<S::Ok, S::Error> {
    s.serialize_str(&epc.to_hex())
}

fn ser_opt_epc<S: Serializer>(epc: &Option<Epc>, s: S) -> Result<S::Ok, S::Error> {
    match epc {
        Some(e) => ser_epc(e, s),
        None => s.serialize_none(),
    }
}

impl Config {
    /// Parses and validates `text`; `origin` names it in errors (a file name, or e.g.
    /// `"run1.bin (capture header)"`).
    pub fn from_toml_str(text: &str, origin: &str) -> Result<Config, ConfigError> {
        load::parse_text(text, origin, &[])
    }

    /// Reads, parses and validates a configuration file.
    pub fn from_file(path: &std::path::Path) -> Result<Config, ConfigError> {
        let origin = path.display().to_string();
        let text = file::read(path, &origin)?;
        Config::from_toml_str(&text, &origin)
    }

    /// The configuration as TOML text (e.g. for a capture header's `[config]`); it reads back to
    /// an equal `Config`.
    pub fn to_toml_string(&self) -> String {
        toml::to_string(self).expect("a Config always serialises")
    }

    /// The configuration as a TOML table, e.g. to put under `config` in a capture header
    /// (`--record`): `header.insert("config".into(), config.to_toml_table().into())`.
    pub fn to_toml_table(&self) -> toml::Table {
        toml::Table::try_from(self).expect("a Config always serialises")
    }

    /// The range and cross-field rules, on a configuration built in code. Errors carry no line.
    pub fn validate(&self, origin: &str) -> Result<(), ConfigError> {
        let problems = validate::validate(self);
        if problems.is_empty() {
            Ok(())
        } else {
            Err(ConfigError::from_problems(origin, problems, None, &[]))
        }
    }

    /// The extra rules for running against a real reader: a region must be configured (the
    /// module refuses to transmit without one, docs/protocol.md 4.4).
    pub fn validate_for_live(&self, origin: &str) -> Result<(), ConfigError> {
        if self.reader.region.is_none() {
            return Err(ConfigError::single(
                origin,
                None,
                format!(
                    "reader.region: a region is required to run against a reader (one of {})",
                    regions::region_names()
                ),
            ));
        }
        Ok(())
    }

    /// The pair a probe EPC belongs to.
    pub fn pair_by_probe(&self, epc: &Epc) -> Option<&PairConfig> {
        self.pairs.iter().find(|p| &p.probe_epc == epc)
    }
}

#[cfg(test)]
mod tests;

//! What a simulation plays: the tags and their true motion, the reader's settings, the noise, the
//! host's timing and optional corruption. The named scenarios follow the paper's trajectories
//! (Sec. IV-E, IV-F, V-A, V-B) at realistic streaming rates and real motion speeds.

use crate::mercury::Epc;
use crate::model::ModelParams;
use crate::sim::trajectory::{Trajectory, TrajectoryError};

/// One probe/target pair: the probe is read at the pair's antenna, its RSSI and phase follow the
/// paper's model of the true distance; the target's reads are interleaved.
#[derive(Debug, Clone)]
pub struct PairSpec {
    pub name: String,
    pub probe_epc: Epc,
    /// The target tag, also read by the reader (its reads do not follow the probe's model).
    pub target_epc: Option<Epc>,
    /// Logical antenna (TX = RX port, 1-based) the probe and target are read on.
    pub antenna: u8,
    /// True probe-target distance on the capture clock.
    pub trajectory: Trajectory,
    /// Paper eqs. 1-3 parameters used to make the probe's RSSI and phase.
    pub model: ModelParams,
    /// Mean probe reads per second.
    pub probe_rate_hz: f64,
    /// Mean target reads per second (0 = the target is never read).
    pub target_rate_hz: f64,
}

/// A tag in the field that belongs to no pair.
#[derive(Debug, Clone)]
pub struct StraySpec {
    pub epc: Epc,
    pub antenna: u8,
    pub rate_hz: f64,
}

/// The reader's configuration, as the daemon would set it and as `[config.reader]` records it.
#[derive(Debug, Clone)]
pub struct ReaderSpec {
    /// Mercury region name (docs/protocol.md 4.4), e.g. "EU3".
    pub region: String,
    pub power_dbm: f64,
    /// The antenna search list (logical antennas, 1-based).
    pub antennas: Vec<u8>,
    /// The hop table, kHz, hopped in this order (one entry = fixed frequency).
    pub frequencies_khz: Vec<u32>,
    /// Time the reader stays on one channel, ms.
    pub hop_dwell_ms: u32,
    /// Search cycle length (the start command's timeout, docs/protocol.md 5.1): one end-of-cycle frame
    /// per cycle, record timestamps restart after it.
    pub cycle_ms: u16,
    /// UART rate: sets how long each byte takes on the wire.
    pub baud: u32,
}

/// Measurement noise of the probe reads, before the reader's quantization.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct NoiseSpec {
    pub sigma_rssi_db: f64,
    pub sigma_phase_deg: f64,
}

/// The host side's timing: how `read()` calls return.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct HostTiming {
    /// Relative jitter of the interval between reads: each interval is the mean times
    /// `1 + jitter * u`, u uniform in [-1, 1).
    pub rate_jitter: f64,
    /// A `read()` returns this long (uniform in [min, max], µs) after the first byte it holds
    /// arrived, with every byte that arrived by then (the OS and adapter latency).
    pub read_latency_us: (u32, u32),
    /// The most bytes one `read()` returns.
    pub read_max_bytes: usize,
}

/// Injected corruption of the streamed bytes (module -> host, between the start and the stop
/// acknowledgements, which are left intact so a replay still sees the session).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CorruptionSpec {
    /// Probability per streamed byte of one event: a flipped byte, an inserted random byte or a
    /// deleted byte (each a third of the events).
    pub rate_per_byte: f64,
}

/// How the probe's true behaviour differs from the model the capture's `[config]` gives the
/// daemon (which is the pair's `model`): real set-ups never match the paper's curve exactly
/// (paper Sec. V-A, Figs. 18-19), and a real reader adds its own phase offset per channel.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct MismatchSpec {
    /// The true RSSI0 is the configured one plus this, dB.
    pub rssi0_offset_db: f64,
    /// Each channel gets a phase offset drawn once from N(0, this), degrees, that the
    /// configuration does not know (no `channel_phi0_rad`).
    pub channel_phase_sd_deg: f64,
}

/// Everything one simulation needs.
#[derive(Debug, Clone)]
pub struct Scenario {
    pub name: String,
    pub pairs: Vec<PairSpec>,
    pub strays: Vec<StraySpec>,
    pub reader: ReaderSpec,
    pub noise: NoiseSpec,
    pub host: HostTiming,
    pub corruption: Option<CorruptionSpec>,
    /// Model mismatch (none by default: the probe follows the configured model exactly).
    pub mismatch: MismatchSpec,
    /// Model mismatch: the probe's true near-field correction `(d_m, rssi_offset_db,
    /// phase_offset_rad)` below each pair's `near_field_below_m`, which the header's `[config]`
    /// does not know (the far-field formula is wrong that close, paper Sec. II). Empty: none.
    pub near_field_truth: Vec<(f64, f64, f64)>,
    /// Written as the header's `started_unix_us` when given (never the real clock: fixtures
    /// must not change between runs).
    pub started_unix_us: Option<u64>,
}

/// Why a scenario cannot be simulated.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ScenarioError {
    #[error("unknown scenario '{0}' (known: {known})", known = scenario_names().join(", "))]
    Unknown(String),
    #[error("the scenario has no pair")]
    NoPair,
    #[error("pair '{pair}': {source}")]
    Trajectory {
        pair: String,
        source: TrajectoryError,
    },
    #[error("{what} must be a finite number >= 0, got {value}")]
    BadRate { what: String, value: f64 },
    #[error("pair '{0}': the probe read rate must be > 0")]
    NoProbeReads(String),
    #[error("the channel list is empty or longer than 62 entries (the hop table's limit): {0}")]
    BadChannels(usize),
    #[error("antenna {0} is not in 1..=16")]
    BadAntenna(u8),
    #[error("antenna {0} is used by a tag but missing from the reader's antenna list")]
    AntennaNotListed(u8),
    #[error("{0} must be > 0")]
    Zero(&'static str),
    #[error("read latency range {0}..{1} µs is empty")]
    BadLatency(u32, u32),
    #[error("noise sd must be finite and >= 0: {0}")]
    BadNoise(f64),
    #[error("corruption rate must be in [0, 0.5]: {0}")]
    BadCorruption(f64),
    #[error(
        "{frames_per_s:.0} tag frames/s need {load_pct:.0} % of a {baud} baud line; \
         lower the rates or raise the baud rate (at most 90 %)"
    )]
    LineOverloaded {
        frames_per_s: f64,
        load_pct: f64,
        baud: u32,
    },
    #[error("channel {freq_khz} kHz is outside region {region} ({bands})")]
    ChannelOutsideRegion {
        freq_khz: u32,
        region: String,
        bands: String,
    },
    #[error("two tags share the EPC {0}")]
    DuplicateEpc(String),
    #[error("two pairs share the name '{0}'")]
    DuplicatePair(String),
    #[error("the true near-field table: {0}")]
    BadNearField(String),
}

/// Bytes of one streamed tag frame with metadata 0x01FF and a 96-bit EPC (docs/protocol.md 5.2).
pub const TAG_FRAME_BYTES_96: usize = 47;

impl Scenario {
    /// When the last pair's trajectory ends, s: the host stops the reader then.
    pub fn end_s(&self) -> f64 {
        self.pairs
            .iter()
            .map(|p| p.trajectory.end_s())
            .fold(0.0, f64::max)
    }

    /// Total mean tag reads per second of all tags.
    pub fn total_rate_hz(&self) -> f64 {
        self.pairs
            .iter()
            .map(|p| p.probe_rate_hz + p.target_rate_hz)
            .sum::<f64>()
            + self.strays.iter().map(|s| s.rate_hz).sum::<f64>()
    }

    pub fn validate(&self) -> Result<(), ScenarioError> {
        if self.pairs.is_empty() {
            return Err(ScenarioError::NoPair);
        }
        let rate = |what: String, value: f64| {
            if value.is_finite() && value >= 0.0 {
                Ok(())
            } else {
                Err(ScenarioError::BadRate { what, value })
            }
        };
        let mut epcs: Vec<Epc> = Vec::new();
        let mut names: Vec<&str> = Vec::new();
        let mut tag_antennas: Vec<u8> = Vec::new();
        for p in &self.pairs {
            rate(format!("pair '{}' probe rate", p.name), p.probe_rate_hz)?;
            rate(format!("pair '{}' target rate", p.name), p.target_rate_hz)?;
            if p.probe_rate_hz <= 0.0 {
                return Err(ScenarioError::NoProbeReads(p.name.clone()));
            }
            if names.contains(&p.name.as_str()) {
                return Err(ScenarioError::DuplicatePair(p.name.clone()));
            }
            names.push(&p.name);
            epcs.push(p.probe_epc);
            epcs.extend(p.target_epc);
            tag_antennas.push(p.antenna);
        }
        for s in &self.strays {
            rate(format!("stray {} rate", s.epc), s.rate_hz)?;
            epcs.push(s.epc);
            tag_antennas.push(s.antenna);
        }
        for (i, e) in epcs.iter().enumerate() {
            if epcs[..i].contains(e) {
                return Err(ScenarioError::DuplicateEpc(e.to_hex()));
            }
        }
        let r = &self.reader;
        for &a in r.antennas.iter().chain(&tag_antennas) {
            if !(1..=16).contains(&a) {
                return Err(ScenarioError::BadAntenna(a));
            }
        }
        for &a in &tag_antennas {
            if !r.antennas.contains(&a) {
                return Err(ScenarioError::AntennaNotListed(a));
            }
        }
        if r.frequencies_khz.is_empty() || r.frequencies_khz.len() > 62 {
            return Err(ScenarioError::BadChannels(r.frequencies_khz.len()));
        }
        for &f in &r.frequencies_khz {
            if let Err(bands) = crate::mercury::commands::region::check_channel(&r.region, f) {
                return Err(ScenarioError::ChannelOutsideRegion {
                    freq_khz: f,
                    region: r.region.clone(),
                    bands,
                });
            }
        }
        if r.hop_dwell_ms == 0 {
            return Err(ScenarioError::Zero("the hop dwell time"));
        }
        if r.cycle_ms < 10 {
            return Err(ScenarioError::Zero(
                "the search cycle length (at least 10 ms)",
            ));
        }
        if r.baud == 0 {
            return Err(ScenarioError::Zero("the baud rate"));
        }
        let h = &self.host;
        rate("rate jitter".into(), h.rate_jitter)?;
        if h.rate_jitter >= 1.0 {
            return Err(ScenarioError::BadRate {
                what: "rate jitter (must be < 1)".into(),
                value: h.rate_jitter,
            });
        }
        if h.read_latency_us.0 > h.read_latency_us.1 {
            return Err(ScenarioError::BadLatency(
                h.read_latency_us.0,
                h.read_latency_us.1,
            ));
        }
        if h.read_max_bytes == 0 {
            return Err(ScenarioError::Zero("the read() size limit"));
        }
        for sd in [self.noise.sigma_rssi_db, self.noise.sigma_phase_deg] {
            if !(sd.is_finite() && sd >= 0.0) {
                return Err(ScenarioError::BadNoise(sd));
            }
        }
        let m = self.mismatch;
        for x in [m.rssi0_offset_db, m.channel_phase_sd_deg] {
            if !x.is_finite() {
                return Err(ScenarioError::BadNoise(x));
            }
        }
        if m.channel_phase_sd_deg < 0.0 {
            return Err(ScenarioError::BadNoise(m.channel_phase_sd_deg));
        }
        if !self.near_field_truth.is_empty() {
            let p = ModelParams {
                near_field: self.near_field_truth.clone(),
                ..ModelParams::default()
            };
            if let Err(e) = crate::model::Model::new(p) {
                return Err(ScenarioError::BadNearField(e.to_string()));
            }
        }
        if let Some(c) = self.corruption {
            if !(0.0..=0.5).contains(&c.rate_per_byte) {
                return Err(ScenarioError::BadCorruption(c.rate_per_byte));
            }
        }
        // 10 bits per byte on the UART (start, 8 data, stop).
        let frames_per_s = self.total_rate_hz();
        let load = frames_per_s * TAG_FRAME_BYTES_96 as f64 * 10.0 / r.baud as f64;
        if load > 0.9 {
            return Err(ScenarioError::LineOverloaded {
                frames_per_s,
                load_pct: load * 100.0,
                baud: r.baud,
            });
        }
        Ok(())
    }
}

/// The named scenarios, with a one-line description each (for `--help`).
pub const SCENARIOS: &[(&str, &str)] = &[
    (
        "forward",
        "paper Sec. V-A: probe moves away 4 -> 28 cm at 2 cm/s (1 s holds at both ends), 14 s",
    ),
    (
        "back-and-forth",
        "paper Sec. V-B: 4 -> 28 -> 4 cm at 2 cm/s, no pause at the turn, 26 s",
    ),
    (
        "far",
        "paper Sec. IV-C/E: 5 -> 50 cm at 3 cm/s (1 s holds), 17 s",
    ),
    (
        "piecewise",
        "paper Sec. IV-F: out 4 -> 20 cm at 2 cm/s, stationary 5 s, back to 4 cm at 1 cm/s, 30 s",
    ),
    ("stationary", "probe still at 10 cm for 10 s"),
    (
        "two-pairs",
        "two pairs on antennas 1 and 2: 5 -> 20 cm at 1.5 cm/s, and 8 cm held then 8 -> 16 cm, 12 s",
    ),
    (
        "steps",
        "paper Sec. V-A as measured: 4 -> 28 cm in 1 cm steps held 1 s each, 25 s",
    ),
    (
        "near-steps",
        "a calibration sweep into the near field: 1 -> 5 cm in 0.5 cm steps, then 1 cm steps to \
         28 cm, each held 1 s, 32 s",
    ),
];

pub fn scenario_names() -> Vec<&'static str> {
    SCENARIOS.iter().map(|(n, _)| *n).collect()
}

/// EPCs of the simulated tags (the probe/target pair of docs/interfaces.md's configuration example).
pub const PROBE_EPC: &str = "E28011700000020A0B0C0D01";
pub const TARGET_EPC: &str = "E28011700000020A0B0C0D02";
pub const PROBE2_EPC: &str = "E28011700000020A0B0C0D03";
pub const TARGET2_EPC: &str = "E28011700000020A0B0C0D04";
pub const STRAY_EPCS: [&str; 3] = [
    "E2801170000002FF00000011",
    "E2801170000002FF00000012",
    "300833B2DDD9014000000001",
];

fn epc(hex: &str) -> Epc {
    hex.parse().expect("built-in EPC")
}

fn pair(name: &str, probe: &str, target: &str, antenna: u8, trajectory: Trajectory) -> PairSpec {
    PairSpec {
        name: name.to_string(),
        probe_epc: epc(probe),
        target_epc: Some(epc(target)),
        antenna,
        trajectory,
        model: ModelParams::default(),
        probe_rate_hz: 100.0,
        target_rate_hz: 25.0,
    }
}

/// The defaults every named scenario starts from: an M6e in EU3 at 27 dBm on antenna 1, hopping
/// over the four ETSI high-power channels, 1 s search cycles, 115200 baud, noise of the paper's
/// simulations for RSSI (0.5 dB) and a few degrees of phase noise.
fn base(name: &str, pairs: Vec<PairSpec>) -> Scenario {
    Scenario {
        name: name.to_string(),
        pairs,
        strays: STRAY_EPCS[..2]
            .iter()
            .map(|e| StraySpec {
                epc: epc(e),
                antenna: 1,
                rate_hz: 10.0,
            })
            .collect(),
        reader: ReaderSpec {
            region: "EU3".to_string(),
            power_dbm: 27.0,
            antennas: vec![1],
            frequencies_khz: vec![865_700, 866_300, 866_900, 867_500],
            hop_dwell_ms: 200,
            cycle_ms: 1000,
            baud: 115_200,
        },
        noise: NoiseSpec {
            sigma_rssi_db: 0.5,
            sigma_phase_deg: 5.0,
        },
        host: HostTiming {
            rate_jitter: 0.5,
            read_latency_us: (500, 8000),
            read_max_bytes: 255,
        },
        corruption: None,
        mismatch: MismatchSpec::default(),
        near_field_truth: Vec::new(),
        started_unix_us: None,
    }
}

impl Scenario {
    /// A named scenario (see [`SCENARIOS`]), or [`ScenarioError::Unknown`].
    pub fn named(name: &str) -> Result<Scenario, ScenarioError> {
        let traj = |b: crate::sim::trajectory::TrajectoryBuilder| {
            b.build().map_err(|source| ScenarioError::Trajectory {
                pair: "gripper".into(),
                source,
            })
        };
        let gripper = |tr| pair("gripper", PROBE_EPC, TARGET_EPC, 1, tr);
        let mut s = match name {
            "forward" => {
                let tr = traj(
                    Trajectory::starting_at(0.0, 0.04)
                        .hold(1.0)
                        .move_to(0.28, 0.02)
                        .hold(1.0),
                )?;
                let mut p = gripper(tr);
                p.probe_rate_hz = 120.0;
                base(name, vec![p])
            }
            "back-and-forth" => {
                let tr = traj(
                    Trajectory::starting_at(0.0, 0.04)
                        .hold(1.0)
                        .move_to(0.28, 0.02)
                        .move_to(0.04, 0.02)
                        .hold(1.0),
                )?;
                base(name, vec![gripper(tr)])
            }
            "far" => {
                let tr = traj(
                    Trajectory::starting_at(0.0, 0.05)
                        .hold(1.0)
                        .move_to(0.50, 0.03)
                        .hold(1.0),
                )?;
                let mut p = gripper(tr);
                p.probe_rate_hz = 80.0;
                base(name, vec![p])
            }
            "piecewise" => {
                let tr = traj(
                    Trajectory::starting_at(0.0, 0.04)
                        .hold(1.0)
                        .move_to(0.20, 0.02)
                        .hold(5.0)
                        .move_to(0.04, 0.01),
                )?;
                let mut p = gripper(tr);
                p.probe_rate_hz = 60.0;
                base(name, vec![p])
            }
            "stationary" => {
                let tr = traj(Trajectory::starting_at(0.0, 0.10).hold(10.0))?;
                let mut p = gripper(tr);
                p.probe_rate_hz = 150.0;
                base(name, vec![p])
            }
            "two-pairs" => {
                let a = traj(
                    Trajectory::starting_at(0.0, 0.05)
                        .hold(1.0)
                        .move_to(0.20, 0.015)
                        .hold(1.0),
                )?;
                let b = Trajectory::starting_at(0.0, 0.08)
                    .hold(4.0)
                    .move_to(0.16, 0.01)
                    .build()
                    .map_err(|source| ScenarioError::Trajectory {
                        pair: "drawer".into(),
                        source,
                    })?;
                let mut pa = gripper(a);
                let mut pb = pair("drawer", PROBE2_EPC, TARGET2_EPC, 2, b);
                pa.probe_rate_hz = 70.0;
                pb.probe_rate_hz = 70.0;
                pa.target_rate_hz = 15.0;
                pb.target_rate_hz = 15.0;
                let mut s = base(name, vec![pa, pb]);
                s.reader.antennas = vec![1, 2];
                s.strays.truncate(1);
                s
            }
            "steps" => {
                let tr = traj(
                    Trajectory::starting_at(0.0, 0.04)
                        .hold(1.0)
                        .step_to(0.28, 0.01, 1.0),
                )?;
                let mut p = gripper(tr);
                p.probe_rate_hz = 60.0;
                base(name, vec![p])
            }
            "near-steps" => {
                let tr = traj(
                    Trajectory::starting_at(0.0, 0.01)
                        .hold(1.0)
                        .step_to(0.05, 0.005, 1.0)
                        .step_to(0.28, 0.01, 1.0),
                )?;
                let mut p = gripper(tr);
                p.probe_rate_hz = 60.0;
                base(name, vec![p])
            }
            _ => return Err(ScenarioError::Unknown(name.to_string())),
        };
        s.name = name.to_string();
        Ok(s)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_named_scenario_is_valid_and_listed() {
        for (name, _) in SCENARIOS {
            let s = Scenario::named(name).unwrap();
            s.validate().unwrap_or_else(|e| panic!("{name}: {e}"));
            assert_eq!(s.name, *name);
        }
        assert!(matches!(
            Scenario::named("sideways"),
            Err(ScenarioError::Unknown(_))
        ));
    }

    #[test]
    fn paper_endpoints() {
        let d = |name: &str, t: f64| {
            Scenario::named(name).unwrap().pairs[0]
                .trajectory
                .distance_at(t)
        };
        assert_eq!(d("forward", 0.0), 0.04);
        assert!((d("forward", 100.0) - 0.28).abs() < 1e-12);
        assert!((d("back-and-forth", 13.0) - 0.28).abs() < 1e-12);
        assert!((d("back-and-forth", 100.0) - 0.04).abs() < 1e-12);
        assert!((d("far", 100.0) - 0.50).abs() < 1e-12);
        assert!((d("piecewise", 9.0) - 0.20).abs() < 1e-12);
        assert!((d("piecewise", 14.0) - 0.20).abs() < 1e-12);
        assert!((d("piecewise", 100.0) - 0.04).abs() < 1e-12);
    }

    #[test]
    fn overload_and_bad_settings_are_named() {
        let mut s = Scenario::named("forward").unwrap();
        s.pairs[0].probe_rate_hz = 400.0;
        assert!(matches!(
            s.validate(),
            Err(ScenarioError::LineOverloaded { .. })
        ));
        s.reader.baud = 921_600;
        s.validate().unwrap();
        s.reader.frequencies_khz = vec![915_250];
        assert!(matches!(
            s.validate(),
            Err(ScenarioError::ChannelOutsideRegion {
                freq_khz: 915_250,
                ..
            })
        ));
        s.reader.region = "OPEN".into();
        s.validate().unwrap();
        s.reader.frequencies_khz.clear();
        assert_eq!(s.validate(), Err(ScenarioError::BadChannels(0)));
        let mut s = Scenario::named("forward").unwrap();
        s.pairs[0].antenna = 3;
        assert_eq!(s.validate(), Err(ScenarioError::AntennaNotListed(3)));
        let mut s = Scenario::named("forward").unwrap();
        s.strays[0].epc = s.pairs[0].probe_epc;
        assert!(matches!(s.validate(), Err(ScenarioError::DuplicateEpc(_))));
    }
}

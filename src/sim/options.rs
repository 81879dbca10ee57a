//! The `m6e-track simulate` subcommand's options, and running it.

use std::path::PathBuf;

use clap::Args;

use crate::sim::scenario::{CorruptionSpec, Scenario, ScenarioError, STRAY_EPCS};
use crate::sim::{simulate, write_files, SimError};

const AFTER_HELP: &str = "\
Scenarios (paper: Bianchi et al., IEEE J-RFID 2024):
  forward         Sec. V-A: 4 -> 28 cm at 2 cm/s, 1 s holds at both ends (14 s); 120 probe reads/s
  back-and-forth  Sec. V-B: 4 -> 28 -> 4 cm at 2 cm/s, 1 s holds (26 s); 100 probe reads/s
  far             Sec. IV-C/E: 5 -> 50 cm at 3 cm/s, 1 s holds (17 s); 80 probe reads/s
  piecewise       Sec. IV-F: 4 -> 20 cm at 2 cm/s, 5 s still, back at 1 cm/s (30 s); 60 reads/s
  stationary      10 cm for 10 s; 150 probe reads/s
  two-pairs       'gripper' (antenna 1) 5 -> 20 cm at 1.5 cm/s; 'drawer' (antenna 2) 8 cm for
                  4 s then 8 -> 16 cm at 1 cm/s (12 s); 70 probe reads/s each
  steps           Sec. V-A as measured: 4 -> 28 cm in 1 cm steps held 1 s each (25 s); 60 reads/s
  near-steps      a calibration sweep into the near field: 1 -> 5 cm in 0.5 cm steps, then 1 cm
                  steps to 28 cm, each held 1 s (32 s); 60 probe reads/s
Unless overridden: an M6e in EU3 at 27 dBm, channels 865700,866300,866900,867500 kHz (200 ms
each), 1000 ms search cycles, 115200 baud, target 25 reads/s (15 in two-pairs), two stray tags
at 10 reads/s each (one in two-pairs), noise 0.5 dB / 5 deg, jitter 0.5, read() latency
500..8000 us, read() at most 255 bytes, no model mismatch, no corruption.

Writes FILE (capture format v1, with the replay's [config] in its header) and the truth
sidecar beside it (FILE with extension .truth.csv: t_s,pair,d_m). The same options and seed
give the same bytes on every build.";

/// Writes a simulated capture of an M6e streaming reads of probe/target pairs moving along one
/// of the paper's trajectories, and its ground truth.
#[derive(Debug, Clone, Args)]
#[command(after_help = AFTER_HELP)]
pub struct SimulateArgs {
    /// The scenario (trajectories, rates): forward, back-and-forth, far, piecewise, stationary,
    /// two-pairs, steps, near-steps (see below).
    #[arg(long, value_name = "NAME")]
    pub scenario: String,

    /// Seed of every random draw (ChaCha8): same seed, same bytes.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,

    /// The capture to write; the truth goes to the same name with extension .truth.csv.
    #[arg(long, value_name = "FILE")]
    pub out: PathBuf,

    /// Mean probe reads per second, for every pair (real M6e streaming: ~50-170).
    #[arg(long, value_name = "HZ")]
    pub probe_rate: Option<f64>,

    /// Mean target-tag reads per second, for every pair (0: targets never read).
    #[arg(long, value_name = "HZ")]
    pub target_rate: Option<f64>,

    /// Number of stray tags in the field (0..=3).
    #[arg(long, value_name = "N")]
    pub strays: Option<usize>,

    /// Mean reads per second of each stray tag.
    #[arg(long, value_name = "HZ")]
    pub stray_rate: Option<f64>,

    /// Relative jitter of the interval between reads, in [0, 1): each interval is the mean
    /// times 1 + jitter * u, u uniform in [-1, 1).
    #[arg(long, value_name = "J")]
    pub jitter: Option<f64>,

    /// Hop table, kHz, comma-separated, hopped in this order (one entry = fixed frequency).
    /// The probe's phase follows each read's own frequency (beta = 2 pi f / c). Channels must
    /// lie in the region's band (checked for EU3, IN, NA2, NA3, JP, PRC, KR2, AU, NZ, OPEN).
    #[arg(long, value_name = "KHZ,...", value_delimiter = ',')]
    pub channels: Option<Vec<u32>>,

    /// Time on each channel before hopping, ms.
    #[arg(long, value_name = "MS")]
    pub hop_ms: Option<u32>,

    /// Search cycle length, ms (the start command's cycle): one end-of-cycle frame per cycle,
    /// record timestamps restart after it.
    #[arg(long, value_name = "MS")]
    pub cycle_ms: Option<u16>,

    /// Mercury region name written to the capture's [config.reader] and set at boot (e.g. EU3,
    /// NA2, OPEN).
    #[arg(long, value_name = "NAME")]
    pub region: Option<String>,

    /// Read power set at boot and written to [config.reader], dBm.
    #[arg(long, value_name = "DBM")]
    pub power_dbm: Option<f64>,

    /// UART rate: how long each byte takes on the wire (the header's `baud`).
    #[arg(long, value_name = "BAUD")]
    pub baud: Option<u32>,

    /// Standard deviation of the probe's RSSI noise before the reader rounds to integer dBm, dB.
    #[arg(long, value_name = "DB")]
    pub sigma_rssi: Option<f64>,

    /// Standard deviation of the probe's phase noise before the reader rounds to integer
    /// degrees modulo 180, degrees.
    #[arg(long, value_name = "DEG")]
    pub sigma_phase: Option<f64>,

    /// Model mismatch: the probe's true RSSI0 is the configured one (the header's [config]) plus
    /// this, dB.
    #[arg(long, value_name = "DB", allow_negative_numbers = true)]
    pub rssi0_offset: Option<f64>,

    /// Model mismatch: each channel gets a phase offset drawn once from N(0, DEG) that the
    /// header's [config] does not know (a real reader's per-channel phase).
    #[arg(long, value_name = "DEG")]
    pub channel_phase_sd: Option<f64>,

    /// Model mismatch: the probe's true near-field correction, rows D_M:RSSI_DB:PHASE_RAD
    /// (comma-separated, by increasing distance, at least two; end with a zero row at 0.05 for a
    /// continuous model), added below near_field_below_m; the header's [config] does not know it.
    #[arg(long, value_name = "D:DB:RAD,...", value_delimiter = ',', value_parser = parse_near_row)]
    pub near_field_truth: Option<Vec<(f64, f64, f64)>>,

    /// Injected corruption of the streamed bytes: probability per byte of a flipped, inserted or
    /// deleted byte (a third each); start and stop acknowledgements stay intact.
    #[arg(long, value_name = "P")]
    pub corrupt_rate: Option<f64>,

    /// Chunking: a host read() returns this long after its first byte arrived, uniform in
    /// MIN..=MAX microseconds, with every byte that arrived by then.
    #[arg(long, value_name = "MIN,MAX", value_parser = parse_range_us)]
    pub latency_us: Option<(u32, u32)>,

    /// Chunking: the most bytes one read() returns.
    #[arg(long, value_name = "BYTES")]
    pub read_max: Option<usize>,

    /// Wall-clock time at t = 0 to write into the header (microseconds since the Unix epoch);
    /// without it the header has none, so READ/DIST objects carry no `time`.
    #[arg(long, value_name = "US")]
    pub started_unix_us: Option<u64>,
}

/// `D:DB:RAD`: one near-field row.
fn parse_near_row(s: &str) -> Result<(f64, f64, f64), String> {
    let f: Vec<&str> = s.split(':').collect();
    let n = |x: &str| {
        x.trim()
            .parse::<f64>()
            .map_err(|e| format!("'{x}': {e} (expected D_M:RSSI_DB:PHASE_RAD)"))
    };
    match f.as_slice() {
        [d, r, p] => Ok((n(d)?, n(r)?, n(p)?)),
        _ => Err(format!("'{s}': expected D_M:RSSI_DB:PHASE_RAD")),
    }
}

/// `MIN,MAX` in microseconds.
fn parse_range_us(s: &str) -> Result<(u32, u32), String> {
    let (a, b) = s
        .split_once(',')
        .ok_or_else(|| format!("'{s}': expected MIN,MAX (microseconds)"))?;
    let n = |x: &str| {
        x.trim()
            .parse::<u32>()
            .map_err(|e| format!("'{x}': {e} (expected microseconds)"))
    };
    Ok((n(a)?, n(b)?))
}

/// Why `simulate` failed: bad options (exit 2) or the files (exit 1).
#[derive(Debug, thiserror::Error)]
pub enum SimulateError {
    #[error("{0}")]
    Usage(String),
    #[error("cannot write {path}: {source}")]
    Io {
        path: PathBuf,
        source: std::io::Error,
    },
}

impl From<ScenarioError> for SimulateError {
    fn from(e: ScenarioError) -> SimulateError {
        SimulateError::Usage(e.to_string())
    }
}

impl SimulateArgs {
    /// The named scenario with the options applied.
    pub fn scenario(&self) -> Result<Scenario, SimulateError> {
        let mut s = Scenario::named(&self.scenario)?;
        for p in &mut s.pairs {
            if let Some(r) = self.probe_rate {
                p.probe_rate_hz = r;
            }
            if let Some(r) = self.target_rate {
                p.target_rate_hz = r;
            }
        }
        if let Some(n) = self.strays {
            if n > STRAY_EPCS.len() {
                return Err(SimulateError::Usage(format!(
                    "--strays {n}: at most {} stray tags",
                    STRAY_EPCS.len()
                )));
            }
            let rate = s.strays.first().map_or(10.0, |t| t.rate_hz);
            s.strays = STRAY_EPCS[..n]
                .iter()
                .map(|e| crate::sim::scenario::StraySpec {
                    epc: e.parse().expect("built-in EPC"),
                    antenna: s.reader.antennas[0],
                    rate_hz: rate,
                })
                .collect();
        }
        if let Some(r) = self.stray_rate {
            for t in &mut s.strays {
                t.rate_hz = r;
            }
        }
        if let Some(j) = self.jitter {
            s.host.rate_jitter = j;
        }
        if let Some(c) = &self.channels {
            s.reader.frequencies_khz = c.clone();
        }
        if let Some(v) = self.hop_ms {
            s.reader.hop_dwell_ms = v;
        }
        if let Some(v) = self.cycle_ms {
            s.reader.cycle_ms = v;
        }
        if let Some(v) = &self.region {
            s.reader.region = v.clone();
        }
        if let Some(v) = self.power_dbm {
            s.reader.power_dbm = v;
        }
        if let Some(v) = self.baud {
            s.reader.baud = v;
        }
        if let Some(v) = self.sigma_rssi {
            s.noise.sigma_rssi_db = v;
        }
        if let Some(v) = self.sigma_phase {
            s.noise.sigma_phase_deg = v;
        }
        if let Some(v) = self.rssi0_offset {
            s.mismatch.rssi0_offset_db = v;
        }
        if let Some(v) = self.channel_phase_sd {
            s.mismatch.channel_phase_sd_deg = v;
        }
        if let Some(v) = &self.near_field_truth {
            s.near_field_truth = v.clone();
        }
        if let Some(v) = self.corrupt_rate {
            s.corruption = (v != 0.0).then_some(CorruptionSpec { rate_per_byte: v });
            if !(0.0..=0.5).contains(&v) {
                return Err(ScenarioError::BadCorruption(v).into());
            }
        }
        if let Some(v) = self.latency_us {
            s.host.read_latency_us = v;
        }
        if let Some(v) = self.read_max {
            if v > 65535 {
                return Err(SimulateError::Usage(format!(
                    "--read-max {v}: a capture record holds at most 65535 bytes"
                )));
            }
            s.host.read_max_bytes = v;
        }
        s.started_unix_us = self.started_unix_us;
        s.validate()?;
        Ok(s)
    }

    /// Runs the subcommand: writes the files, returns a one-line summary for stderr.
    pub fn run(&self) -> Result<String, SimulateError> {
        let scenario = self.scenario()?;
        let sim = simulate(&scenario, self.seed).map_err(|e| match e {
            SimError::Scenario(e) => e.into(),
            e => SimulateError::Usage(e.to_string()),
        })?;
        let truth = write_files(&sim, &self.out).map_err(|source| SimulateError::Io {
            path: self.out.clone(),
            source,
        })?;
        let c = &sim.session.counts;
        let probe = sim
            .session
            .reads
            .iter()
            .filter(|r| matches!(r.tag, crate::sim::schedule::TagRef::Probe(_)))
            .count();
        Ok(format!(
            "simulate: {} ({} bytes, {} records) and {}: scenario {}, seed {}, {:.1} s, \
             {} module frames ({} tag reads, {} of probes; {} end-of-cycle), {} host frames, \
             {} corruptions in {} frames",
            self.out.display(),
            sim.capture.len(),
            sim.session.records.len(),
            truth.display(),
            scenario.name,
            self.seed,
            scenario.end_s(),
            c.module_frames,
            c.tag_frames,
            probe,
            c.end_of_cycle_frames,
            c.host_frames,
            c.corruption.total(),
            c.corrupted_frames,
        ))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use clap::Parser;

    #[derive(Parser)]
    struct T {
        #[command(flatten)]
        a: SimulateArgs,
    }

    fn args(extra: &[&str]) -> SimulateArgs {
        let mut v = vec!["t", "--out", "x.bin"];
        v.extend_from_slice(extra);
        T::try_parse_from(v).unwrap().a
    }

    #[test]
    fn options_override_the_scenario() {
        let a = args(&[
            "--scenario",
            "two-pairs",
            "--probe-rate",
            "55",
            "--channels",
            "866900",
            "--latency-us",
            "100,200",
            "--strays",
            "3",
            "--corrupt-rate",
            "0.001",
        ]);
        let s = a.scenario().unwrap();
        assert!(s.pairs.iter().all(|p| p.probe_rate_hz == 55.0));
        assert_eq!(s.reader.frequencies_khz, vec![866_900]);
        assert_eq!(s.host.read_latency_us, (100, 200));
        assert_eq!(s.strays.len(), 3);
        assert_eq!(s.corruption.unwrap().rate_per_byte, 0.001);
    }

    #[test]
    fn bad_options_are_usage_errors() {
        for bad in [
            &["--scenario", "sideways"][..],
            &["--scenario", "forward", "--probe-rate", "2000"],
            &["--scenario", "forward", "--strays", "9"],
            &["--scenario", "forward", "--corrupt-rate", "2"],
            &["--scenario", "forward", "--region", "MARS"],
        ] {
            let a = args(bad);
            let r = a.scenario().and_then(|s| {
                simulate(&s, 1)
                    .map(|_| ())
                    .map_err(|e| SimulateError::Usage(e.to_string()))
            });
            assert!(matches!(r, Err(SimulateError::Usage(_))), "{bad:?}");
        }
    }

    #[test]
    fn near_field_truth_rows_are_parsed_and_checked() {
        let a = args(&[
            "--scenario",
            "near-steps",
            "--near-field-truth",
            "0.01:4.0:0.4,0.05:0:0",
        ]);
        let s = a.scenario().unwrap();
        assert_eq!(s.near_field_truth, vec![(0.01, 4.0, 0.4), (0.05, 0.0, 0.0)]);
        let bad = args(&[
            "--scenario",
            "near-steps",
            "--near-field-truth",
            "0.05:0:0,0.01:4.0:0.4",
        ]);
        assert!(matches!(bad.scenario(), Err(SimulateError::Usage(_))));
        let mut v = vec!["t", "--out", "x.bin", "--scenario", "steps"];
        v.extend(["--near-field-truth", "0.01:4.0"]);
        assert!(T::try_parse_from(v).is_err());
    }

    #[test]
    fn help_lists_every_scenario() {
        for (name, _) in crate::sim::SCENARIOS {
            assert!(AFTER_HELP.contains(&format!("  {name} ")), "{name}");
        }
    }
}

//! The inputs of `calibrate` and `eval`: a capture, its configuration (as a replay loads it:
//! `--config`, else the capture header's `[config]`), and the ground-truth sidecar
//! (docs/interfaces.md: `t_s,pair,d_m`, linear between rows, a repeated time is a step).

use std::path::{Path, PathBuf};

use crate::calibrate::fit::Sample;
use crate::capture::Header;
use crate::config::{self, Config, Loaded};
use crate::reads::{ReadEvent, TagRead};
use crate::replay;
use crate::sim::trajectory::Trajectory;
use crate::sim::truth::{parse_truth_csv, TruthRow};

/// Why the inputs could not be used. [`InputError::exit_code`] maps them onto docs/interfaces.md's exit
/// codes.
#[derive(Debug, thiserror::Error)]
pub enum InputError {
    #[error("{path}: {message}")]
    Capture { path: PathBuf, message: String },
    #[error("{0}")]
    Config(String),
    #[error("truth {path}: {message}")]
    Truth { path: PathBuf, message: String },
    /// The truth does not describe this capture's pairs.
    #[error("truth {path}: {message}")]
    TruthMismatch { path: PathBuf, message: String },
    #[error("{0}")]
    Usage(String),
}

impl InputError {
    /// 1 for unreadable or malformed files, 2 for a configuration or truth that does not fit.
    pub fn exit_code(&self) -> u8 {
        match self {
            InputError::Capture { .. } | InputError::Truth { .. } => 1,
            _ => 2,
        }
    }
}

/// The configuration for a capture, as `--replay` loads it.
pub fn load_config(
    capture: &Path,
    config_flag: Option<&Path>,
) -> Result<(Loaded, Header), InputError> {
    let reader = replay::open(capture).map_err(|e| InputError::Capture {
        path: capture.to_path_buf(),
        message: e.to_string(),
    })?;
    let header = reader.header().clone();
    let name = capture.display().to_string();
    let loaded = config::load(config_flag, Some((&name, &header.text)))
        .map_err(|e| InputError::Config(e.to_string()))?;
    Ok((loaded, header))
}

/// The truth sidecar, with one trajectory per pair.
#[derive(Debug, Clone)]
pub struct Truth {
    pub path: PathBuf,
    pub rows: Vec<TruthRow>,
    pairs: Vec<(String, Trajectory)>,
}

impl Truth {
    pub fn load(path: &Path) -> Result<Truth, InputError> {
        let bad = |message: String| InputError::Truth {
            path: path.to_path_buf(),
            message,
        };
        let text = std::fs::read_to_string(path).map_err(|e| bad(format!("cannot read: {e}")))?;
        Truth::parse(path, &text).map_err(bad)
    }

    pub fn parse(path: &Path, text: &str) -> Result<Truth, String> {
        let rows = parse_truth_csv(text)?;
        if rows.is_empty() {
            return Err("no rows after the header".into());
        }
        let mut names: Vec<String> = Vec::new();
        for r in &rows {
            if !names.contains(&r.pair) {
                names.push(r.pair.clone());
            }
        }
        let mut pairs = Vec::new();
        for n in names {
            let knots = rows
                .iter()
                .filter(|r| r.pair == n)
                .map(|r| (r.t_s, r.d_m))
                .collect();
            let tr = Trajectory::from_knots(knots).map_err(|e| format!("pair '{n}': {e}"))?;
            pairs.push((n, tr));
        }
        Ok(Truth {
            path: path.to_path_buf(),
            rows,
            pairs,
        })
    }

    pub fn pair_names(&self) -> Vec<&str> {
        self.pairs.iter().map(|p| p.0.as_str()).collect()
    }

    pub fn trajectory(&self, pair: &str) -> Option<&Trajectory> {
        self.pairs.iter().find(|p| p.0 == pair).map(|p| &p.1)
    }

    /// The true distance of `pair` at `t_s`, metres (held outside the rows).
    pub fn at(&self, pair: &str, t_s: f64) -> Option<f64> {
        self.trajectory(pair).map(|t| t.distance_at(t_s))
    }

    /// Times where `pair`'s truth jumps (two rows at one time with different distances).
    pub fn steps(&self, pair: &str) -> Vec<f64> {
        self.trajectory(pair).map_or_else(Vec::new, |tr| {
            tr.knots()
                .windows(2)
                .filter(|w| w[0].0 == w[1].0 && w[0].1 != w[1].1)
                .map(|w| w[0].0)
                .collect()
        })
    }

    /// Refuses a truth that names a pair `config` lacks (a mistyped name would silently drop
    /// its rows), and returns the indices of the configuration's pairs the truth has rows for.
    pub fn matching_pairs(&self, config: &Config) -> Result<Vec<usize>, InputError> {
        let cfg: Vec<&str> = config.pairs.iter().map(|p| p.name.as_str()).collect();
        let unknown: Vec<String> = self
            .pair_names()
            .into_iter()
            .filter(|n| !cfg.contains(n))
            .map(|n| format!("'{n}'"))
            .collect();
        if !unknown.is_empty() {
            return Err(InputError::TruthMismatch {
                path: self.path.clone(),
                message: format!(
                    "it names {} {} that the configuration does not have (its pairs: {})",
                    if unknown.len() == 1 { "pair" } else { "pairs" },
                    unknown.join(", "),
                    if cfg.is_empty() {
                        "none".to_string()
                    } else {
                        cfg.iter()
                            .map(|n| format!("'{n}'"))
                            .collect::<Vec<_>>()
                            .join(", ")
                    }
                ),
            });
        }
        let have: Vec<usize> = config
            .pairs
            .iter()
            .enumerate()
            .filter(|(_, p)| self.trajectory(&p.name).is_some())
            .map(|(i, _)| i)
            .collect();
        if have.is_empty() {
            let cfg: Vec<&str> = config.pairs.iter().map(|p| p.name.as_str()).collect();
            return Err(InputError::TruthMismatch {
                path: self.path.clone(),
                message: format!(
                    "its pairs [{}] are none of the configuration's pairs [{}]",
                    self.pair_names().join(", "),
                    cfg.join(", ")
                ),
            });
        }
        Ok(have)
    }
}

/// Every read of each configured pair's probe (on the pair's antenna, when it has one), in
/// capture order: `out[i]` for `config.pairs[i]`.
pub fn probe_reads(capture: &Path, config: &Config) -> Result<Vec<Vec<TagRead>>, InputError> {
    let mut out: Vec<Vec<TagRead>> = vec![Vec::new(); config.pairs.len()];
    replay::replay_file(capture, replay::ReplayOptions::default(), &mut |ev| {
        if let ReadEvent::Read(r) = ev {
            for (i, p) in config.pairs.iter().enumerate() {
                if p.probe_epc == r.epc && p.antenna.is_none_or_eq(r.antenna) {
                    out[i].push(r);
                }
            }
        }
    })
    .map_err(|e| InputError::Capture {
        path: capture.to_path_buf(),
        message: e.to_string(),
    })?;
    Ok(out)
}

trait AntennaFilter {
    fn is_none_or_eq(&self, a: u8) -> bool;
}

impl AntennaFilter for Option<u8> {
    fn is_none_or_eq(&self, a: u8) -> bool {
        self.is_none_or(|x| x == a)
    }
}

/// Refuses a pair whose truth rows cover none of `times_s` (its probe's reads or estimates, on
/// the capture clock): a truth written on another clock, or for another recording.
pub fn check_overlap(
    truth: &Truth,
    pair: &str,
    what: &str,
    times_s: &[f64],
) -> Result<(), InputError> {
    let Some(tr) = truth.trajectory(pair) else {
        return Ok(());
    };
    let (first, last) = (tr.knots()[0].0, tr.end_s());
    if times_s.iter().any(|&t| t >= first && t <= last) {
        return Ok(());
    }
    let message = match (
        times_s.iter().copied().reduce(f64::min),
        times_s.iter().copied().reduce(f64::max),
    ) {
        (Some(a), Some(b)) => format!(
            "pair '{pair}': its rows span t_s = {first} .. {last} s, but the capture's {what} \
             are at {a:.3} .. {b:.3} s: none is covered. t_s is on the capture's clock: \
             seconds since the capture was opened (t = 0 then, as the DIST objects' t)"
        ),
        _ => format!("pair '{pair}': the capture has no {what} at all"),
    };
    Err(InputError::TruthMismatch {
        path: truth.path.clone(),
        message,
    })
}

/// The reads of `pair` with their true distance, skipping those outside the truth's time span
/// (before its first row or after its last: where the target was is not known), those within
/// `guard_s` seconds of a step of the truth (the reconstructed read time may be a few ms off
/// the true one, docs/interfaces.md `t`) and those below `d_floor_m`.
pub fn samples(
    reads: &[TagRead],
    truth: &Truth,
    pair: &str,
    guard_s: f64,
    d_floor_m: f64,
) -> Vec<Sample> {
    let steps = truth.steps(pair);
    let Some(tr) = truth.trajectory(pair) else {
        return Vec::new();
    };
    let (first, last) = (tr.knots()[0].0, tr.end_s());
    reads
        .iter()
        .filter_map(|r| {
            let t = r.t_us as f64 * 1e-6;
            if t < first || t > last {
                return None;
            }
            if steps.iter().any(|&s| (t - s).abs() < guard_s) {
                return None;
            }
            let d = tr.distance_at(t);
            (d >= d_floor_m).then_some(Sample {
                d_m: d,
                rssi_dbm: f64::from(r.rssi_dbm),
                phase_rad: f64::from(r.phase_deg % 180).to_radians(),
                freq_khz: r.freq_khz,
            })
        })
        .collect()
}

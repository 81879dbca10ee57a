//! The `m6e-track calibrate` subcommand's options, and running it.

use std::path::PathBuf;

use clap::Args;

use crate::calibrate::bins::{summarise, BinSummary};
use crate::calibrate::collect::{
    check_overlap, load_config, probe_reads, samples, InputError, Truth,
};
use crate::calibrate::fit::{fit, FitOptions, FitResult};
use crate::calibrate::near_field::build_table;
use crate::calibrate::report::{render, PairReport};
use crate::model::{Model, ModelParams};
use crate::track::PairSpec;

const AFTER_HELP: &str = "\
Record a sweep at known distances (like the paper's Sec. V experiment): hold the target at a
series of measured distances from the probe, a second or more each, and write the truth file
(t_s,pair,d_m on the capture's clock; a repeated time is a step, e.g. '3.0,gripper,0.06' then
'3.0,gripper,0.07'). Moving sweeps work too: the truth is linear between rows. Reads before
the first row or after the last are not used.

The fit is a robust (Huber) Levenberg-Marquardt over every read's RSSI and phase (modulo pi):
RSSI0, Gamma0, PhiGamma0 and one phase constant per channel the reader hopped over (phi0 is
their mean, channel_phi0_rad the differences), and D0 with --fit-d0. Only D0 and the filter's
d_floor_m are taken from the configuration; the configured model is shown beside the fit for
comparison. The output is a TOML snippet (the report as comments, then [pair.model]) to paste
under the pair's [[pair]] block; -o writes it to a file too.";

/// Fits the measurement model (RSSI0, Gamma0, PhiGamma0, phi0 and per-channel phase offsets;
/// D0 on request) to a recorded sweep at known distances, and prints a [pair.model] snippet.
#[derive(Debug, Clone, Args)]
#[command(after_help = AFTER_HELP)]
pub struct CalibrateArgs {
    /// The capture of the sweep (recorded with --record, or simulated).
    #[arg(value_name = "CAPTURE")]
    pub capture: PathBuf,

    /// Ground truth: CSV with header t_s,pair,d_m (seconds on the capture clock, pair name,
    /// true distance in metres), linear between rows.
    #[arg(long, value_name = "FILE")]
    pub truth: PathBuf,

    /// The configuration naming the pairs (probe EPCs, antennas, D0). Default: the capture
    /// header's [config], else /etc/m6e-track/m6e-track.toml, else built-in defaults.
    #[arg(long, value_name = "FILE")]
    pub config: Option<PathBuf>,

    /// Calibrate only this pair (default: every configured pair the truth names).
    #[arg(long, value_name = "NAME")]
    pub pair: Option<String>,

    /// Also fit D0, the antenna-probe distance (weakly determined; needs a wide sweep).
    #[arg(long)]
    pub fit_d0: bool,

    /// Build the near-field table: fit the far-field model to reads at or beyond the pair's
    /// near_field_below_m only, and tabulate the mean residuals of the reads below it per
    /// --near-bin-m bin (the sweep must go below near_field_below_m).
    #[arg(long)]
    pub near_field: bool,

    /// Width of the near-field table's distance bins, metres.
    #[arg(long, value_name = "M", default_value_t = 0.005)]
    pub near_bin_m: f64,

    /// Width of the distance bins the residuals are reported in, metres (a step sweep's step
    /// gives one line per position).
    #[arg(long, value_name = "M", default_value_t = 0.005)]
    pub bin_m: f64,

    /// Reads closer than this to a step of the truth are not used, seconds (read times carry
    /// the host's latency of a few ms).
    #[arg(long, value_name = "S", default_value_t = 0.05)]
    pub guard_s: f64,

    /// Also write the output to this file.
    #[arg(short = 'o', long, value_name = "FILE")]
    pub out: Option<PathBuf>,
}

/// The calibration of one pair: what [`CalibrateArgs::calibrate`] found.
#[derive(Debug, Clone)]
pub struct PairCalibration {
    pub pair: String,
    pub fit: FitResult,
    /// The fitted model's parameters, with the near-field table when one was built.
    pub params: ModelParams,
    pub near_field: Option<Vec<(f64, f64, f64)>>,
    /// Reads of the probe with a truth (before the step guard).
    pub reads_total: usize,
    /// Reads away from the truth's steps (`--guard-s`).
    pub reads_used: usize,
    pub bins: Vec<BinSummary>,
    pub configured_bins: Vec<BinSummary>,
    pub phase_note: Option<&'static str>,
}

impl PairCalibration {
    /// The report and `[pair.model]` snippet.
    pub fn render(&self) -> String {
        render(&PairReport {
            pair: &self.pair,
            fit: &self.fit,
            reads_total: self.reads_total,
            reads_used: self.reads_used,
            bins: &self.bins,
            configured_bins: &self.configured_bins,
            near_field: self
                .near_field
                .as_deref()
                .map(|t| (t, self.params.near_field_below_m)),
            phase_note: self.phase_note,
        })
    }
}

impl CalibrateArgs {
    /// Runs the subcommand: the text for stdout (also written to `--out`).
    pub fn run(&self) -> Result<String, InputError> {
        let cals = self.calibrate()?;
        // One pair: its [pair.model] table, to paste under its [[pair]]. Several: one
        // [[pair]] table each, named, so that the whole is still one valid TOML document.
        let out: String = if cals.len() == 1 {
            cals[0].render()
        } else {
            let mut s = format!(
                "# m6e-track calibrate: {} pairs. Each [[pair]] below names its pair; move its \
                 [pair.model]\n# table under that pair's [[pair]] in the configuration \
                 (replacing the one there).\n",
                cals.len()
            );
            for c in &cals {
                s.push_str(&format!("\n[[pair]]\nname = {:?}\n{}", c.pair, c.render()));
            }
            s
        };
        if let Some(path) = &self.out {
            std::fs::write(path, &out).map_err(|e| InputError::Capture {
                path: path.clone(),
                message: format!("cannot write: {e}"),
            })?;
        }
        Ok(out)
    }

    /// Fits every selected pair.
    pub fn calibrate(&self) -> Result<Vec<PairCalibration>, InputError> {
        for (name, v) in [("--bin-m", self.bin_m), ("--near-bin-m", self.near_bin_m)] {
            if !(v.is_finite() && v > 0.0) {
                return Err(InputError::Usage(format!("{name} {v}: must be > 0")));
            }
        }
        if !(self.guard_s.is_finite() && self.guard_s >= 0.0) {
            return Err(InputError::Usage(format!(
                "--guard-s {}: must be >= 0",
                self.guard_s
            )));
        }
        let (loaded, _) = load_config(&self.capture, self.config.as_deref())?;
        let cfg = loaded.config;
        let truth = Truth::load(&self.truth)?;
        let mut wanted = truth.matching_pairs(&cfg)?;
        if let Some(name) = &self.pair {
            let Some(i) = cfg.pairs.iter().position(|p| &p.name == name) else {
                return Err(InputError::Usage(format!(
                    "--pair {name}: not a pair of {}",
                    loaded.source
                )));
            };
            if !wanted.contains(&i) {
                return Err(InputError::TruthMismatch {
                    path: self.truth.clone(),
                    message: format!("no rows for pair '{name}'"),
                });
            }
            wanted = vec![i];
        }
        let reads = probe_reads(&self.capture, &cfg)?;
        let mut out = Vec::new();
        for i in wanted {
            let pc = &cfg.pairs[i];
            let spec = PairSpec::from_config(pc);
            let times: Vec<f64> = reads[i].iter().map(|r| r.t_us as f64 * 1e-6).collect();
            check_overlap(&truth, &pc.name, "reads of its probe", &times)?;
            let floor = spec.model.d_floor_m;
            let all = samples(&reads[i], &truth, &pc.name, 0.0, floor);
            let used = samples(&reads[i], &truth, &pc.name, self.guard_s, floor);
            let phases_vary = used.windows(2).any(|w| w[0].phase_rad != w[1].phase_rad);
            let phase_note = (!phases_vary)
                .then_some("every read reports the same phase (a reader without phase?)");
            let below = spec.model.near_field_below_m;
            let (far, near): (Vec<_>, Vec<_>) = if self.near_field {
                used.iter().partition(|s| s.d_m >= below)
            } else {
                (used.clone(), Vec::new())
            };
            let opts = FitOptions {
                d0_m: spec.model.d0_m,
                fit_d0: self.fit_d0,
                d_floor_m: floor,
                use_phase: phases_vary,
                ..FitOptions::default()
            };
            let fitted = fit(&far, &opts)
                .map_err(|e| InputError::Usage(format!("pair '{}': cannot fit: {e}", pc.name)))?;
            let mut params = fitted.params.clone();
            params.near_field_below_m = below;
            let near_field = if self.near_field {
                let far_model = Model::new(params.clone()).expect("fitted parameters are valid");
                let t = build_table(&far_model, &near, below, self.near_bin_m, 5)
                    .map_err(|e| InputError::Usage(format!("pair '{}': {e}", pc.name)))?;
                params.near_field = t.clone();
                Some(t)
            } else {
                None
            };
            let fitted_model = Model::new(params.clone()).expect("fitted parameters are valid");
            let configured = Model::new(spec.model.clone())
                .map_err(|e| InputError::Config(format!("pair '{}': {e}", pc.name)))?;
            out.push(PairCalibration {
                pair: pc.name.clone(),
                bins: summarise(&fitted_model, &used, self.bin_m),
                configured_bins: summarise(&configured, &used, self.bin_m),
                fit: fitted,
                params,
                near_field,
                reads_total: all.len(),
                reads_used: used.len(),
                phase_note,
            });
        }
        Ok(out)
    }
}

//! The `m6e-track eval` subcommand's options, and running it.

use std::path::PathBuf;

use clap::Args;
use serde::Serialize;

use crate::calibrate::collect::{load_config, InputError, Truth};
use crate::eval::metrics::{pair_metrics, table, MetricOptions, PairMetrics};
use crate::eval::run::run_estimator;
use crate::model::Model;
use crate::plot::{render_svg, PairPlot};
use crate::track::PairSpec;

const AFTER_HELP: &str = "\
Figures per pair, over every DIST (estimate) of the run, the error being |d - d_true(t)| with
the truth interpolated at the estimate's time (held at the first and last rows outside them):
  n         estimates
  mean, median, rmse, max   of the error over all estimates
  final     mean error over the last --final-s seconds of estimates
  converge  time from the pair's first estimate to the first estimate after which the error
            stays <= --converge-m to the end ('never' when the last error is above it)
  switches  changes of the selected hypothesis' slot (DIST 'hyp') between estimates
  lost      estimates in state 'lost'
  near field  the error figures of the estimates whose true distance is below the pair's
            near_field_below_m (when the truth goes there)
--json prints one object: {\"capture\", \"config\", \"converge_m\", \"final_s\", \"pairs\": [{\"pair\",
\"estimates\", \"mean_m\", \"median_m\", \"rmse_m\", \"max_m\", \"final_m\", \"converge_s\" (omitted if never),
\"switches\", \"lost\", \"duration_s\", \"near\" {same error fields} (when any), \"without_near_field\"
{same fields} (with --compare-near-field)}]}; metres and seconds.
Exit codes: 0 done; 1 a capture or truth file that cannot be read or parsed; 2 bad options, an
invalid configuration, or a truth naming none of the configuration's pairs.";

/// Runs the estimator over a capture (as --replay does) and scores it against the truth, per
/// pair: error mean, median, RMSE, max, final, time to converge and hypothesis switches.
#[derive(Debug, Clone, Args)]
#[command(after_help = AFTER_HELP)]
pub struct EvalArgs {
    /// The capture to replay.
    #[arg(value_name = "CAPTURE")]
    pub capture: PathBuf,

    /// Ground truth: CSV with header t_s,pair,d_m (seconds on the capture clock, pair name,
    /// true distance in metres), linear between rows.
    #[arg(long, value_name = "FILE")]
    pub truth: PathBuf,

    /// The configuration (e.g. with a calibrated [pair.model]). Default: the capture header's
    /// [config], else /etc/m6e-track/m6e-track.toml, else built-in defaults.
    #[arg(long, value_name = "FILE")]
    pub config: Option<PathBuf>,

    /// One JSON object on stdout instead of the table.
    #[arg(long)]
    pub json: bool,

    /// Draw the run to this SVG file: distance estimate with a +-2 sd band against the truth,
    /// RSSI and phase reads against the model curve, the selected hypothesis over time.
    #[arg(long, value_name = "FILE")]
    pub plot: Option<PathBuf>,

    /// The error threshold of the time to converge, metres.
    #[arg(long, value_name = "M", default_value_t = 0.01)]
    pub converge_m: f64,

    /// The tail the final error is averaged over, seconds.
    #[arg(long, value_name = "S", default_value_t = 1.0)]
    pub final_s: f64,

    /// Also run with each pair's near-field table removed and show both, to see what the
    /// table changes.
    #[arg(long)]
    pub compare_near_field: bool,
}

#[derive(Serialize)]
struct JsonOut<'a> {
    capture: String,
    config: String,
    converge_m: f64,
    final_s: f64,
    pairs: Vec<JsonPair<'a>>,
}

#[derive(Serialize)]
struct JsonPair<'a> {
    #[serde(flatten)]
    metrics: &'a PairMetrics,
    #[serde(skip_serializing_if = "Option::is_none")]
    without_near_field: Option<&'a PairMetrics>,
}

impl EvalArgs {
    /// Runs the subcommand: the text for stdout.
    pub fn run(&self) -> Result<String, InputError> {
        if !(self.converge_m.is_finite() && self.converge_m > 0.0) {
            return Err(InputError::Usage(format!(
                "--converge-m {}: must be > 0",
                self.converge_m
            )));
        }
        if !(self.final_s.is_finite() && self.final_s >= 0.0) {
            return Err(InputError::Usage(format!(
                "--final-s {}: must be >= 0",
                self.final_s
            )));
        }
        let (loaded, _) = load_config(&self.capture, self.config.as_deref())?;
        let cfg = loaded.config;
        let truth = Truth::load(&self.truth)?;
        let wanted = truth.matching_pairs(&cfg)?;
        let runs = run_estimator(&self.capture, &cfg)?;
        let without = if self.compare_near_field {
            let mut c = cfg.clone();
            for p in &mut c.pairs {
                p.model.near_field.clear();
            }
            Some(run_estimator(&self.capture, &c)?)
        } else {
            None
        };
        let mut rows: Vec<(PairMetrics, Option<PairMetrics>)> = Vec::new();
        for &i in &wanted {
            let pc = &cfg.pairs[i];
            let tr = truth.trajectory(&pc.name).expect("matching pair");
            let times: Vec<f64> = runs
                .series(&pc.name)
                .map_or_else(Vec::new, |s| s.points.iter().map(|p| p.t_s).collect());
            crate::calibrate::collect::check_overlap(&truth, &pc.name, "estimates", &times)?;
            let opts = MetricOptions {
                converge_m: self.converge_m,
                final_s: self.final_s,
                near_below_m: Some(pc.model.near_field_below_m),
            };
            let Some(m) = runs
                .series(&pc.name)
                .and_then(|s| pair_metrics(s, tr, &opts))
            else {
                continue;
            };
            let w = without
                .as_ref()
                .and_then(|r| r.series(&pc.name))
                .and_then(|s| pair_metrics(s, tr, &opts));
            rows.push((m, w));
        }
        if rows.is_empty() {
            return Err(InputError::TruthMismatch {
                path: self.truth.clone(),
                message: "no configured pair with truth rows has an estimate in the capture".into(),
            });
        }
        if let Some(path) = &self.plot {
            let specs: Vec<(String, Model)> = wanted
                .iter()
                .map(|&i| {
                    let spec = PairSpec::from_config(&cfg.pairs[i]);
                    let model = Model::new(spec.model).expect("validated with the tracker");
                    (spec.name, model)
                })
                .collect();
            let plots: Vec<PairPlot> = specs
                .iter()
                .filter_map(|(name, model)| {
                    runs.series(name).map(|s| PairPlot {
                        name,
                        points: &s.points,
                        truth: truth.trajectory(name),
                        model,
                        compare: without
                            .as_ref()
                            .and_then(|r| r.series(name))
                            .map(|w| w.points.as_slice()),
                    })
                })
                .collect();
            let title = format!(
                "m6e-track eval {} --truth {}",
                self.capture.display(),
                self.truth.display()
            );
            let svg = render_svg(&title, &plots).map_err(|e| InputError::Usage(e.to_string()))?;
            std::fs::write(path, svg).map_err(|e| InputError::Capture {
                path: path.clone(),
                message: format!("cannot write: {e}"),
            })?;
            crate::say!("m6e-track eval: plot written to {}", path.display());
        }
        if self.json {
            let out = JsonOut {
                capture: self.capture.display().to_string(),
                config: loaded.source.to_string(),
                converge_m: self.converge_m,
                final_s: self.final_s,
                pairs: rows
                    .iter()
                    .map(|(m, w)| JsonPair {
                        metrics: m,
                        without_near_field: w.as_ref(),
                    })
                    .collect(),
            };
            let mut s = serde_json::to_string(&out).expect("plain data");
            s.push('\n');
            return Ok(s);
        }
        let mut labelled = Vec::new();
        for (m, w) in rows {
            let with = if w.is_some() { "with near field" } else { "" };
            labelled.push((with.to_string(), m));
            if let Some(w) = w {
                labelled.push(("without near field".to_string(), w));
            }
        }
        Ok(format!(
            "eval: {} with {}\n{}",
            self.capture.display(),
            loaded.source,
            table(&labelled)
        ))
    }
}

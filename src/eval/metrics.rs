//! How well a pair's estimates follow the truth.
//!
//! Definitions (also in `m6e-track eval --help`):
//! - error of an estimate: `|d − d_true(t)|`, the truth interpolated at the estimate's time;
//! - mean, median, RMSE and max over every estimate of the pair;
//! - final: the mean error over the last `final_s` seconds of estimates (where the track ends
//!   up, without betting on one read);
//! - time to converge: from the pair's first estimate to the first estimate after which the
//!   error stays at or below `converge_m` until the end; none when the last error is above it;
//! - hypothesis switches: how often the selected hypothesis' slot (`hyp`) changes between
//!   consecutive estimates;
//! - near field: the same error figures over the estimates whose true distance is below
//!   `near_below_m`, when there are any.
//!
//! Pure: no I/O.

use serde::Serialize;

use crate::output::objects::TrackState;
use crate::series::PairSeries;
use crate::sim::trajectory::Trajectory;

/// Parameters of the figures.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MetricOptions {
    /// The convergence threshold, metres.
    pub converge_m: f64,
    /// The tail the final error is averaged over, seconds.
    pub final_s: f64,
    /// Where the near-field figures apply (true distance below this), metres.
    pub near_below_m: Option<f64>,
}

impl Default for MetricOptions {
    fn default() -> MetricOptions {
        MetricOptions {
            converge_m: 0.01,
            final_s: 1.0,
            near_below_m: None,
        }
    }
}

/// Error figures over a set of estimates, metres.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct ErrorStats {
    pub estimates: usize,
    pub mean_m: f64,
    pub median_m: f64,
    pub rmse_m: f64,
    pub max_m: f64,
}

impl ErrorStats {
    /// `None` for no errors.
    pub fn of(errors: &[f64]) -> Option<ErrorStats> {
        if errors.is_empty() {
            return None;
        }
        let n = errors.len() as f64;
        Some(ErrorStats {
            estimates: errors.len(),
            mean_m: errors.iter().sum::<f64>() / n,
            median_m: crate::calibrate::fit::median(errors),
            rmse_m: (errors.iter().map(|e| e * e).sum::<f64>() / n).sqrt(),
            max_m: errors.iter().fold(0.0, |a: f64, &e| a.max(e)),
        })
    }
}

/// The figures of one pair.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct PairMetrics {
    pub pair: String,
    #[serde(flatten)]
    pub all: ErrorStats,
    pub final_m: f64,
    /// Seconds from the first estimate; omitted when the run never converged.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub converge_s: Option<f64>,
    pub switches: usize,
    /// Estimates in state `lost`.
    pub lost: usize,
    /// Seconds from the first to the last estimate.
    pub duration_s: f64,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub near: Option<ErrorStats>,
}

/// The figures of `series` against `truth`; `None` when the pair has no estimate.
pub fn pair_metrics(
    series: &PairSeries,
    truth: &Trajectory,
    opts: &MetricOptions,
) -> Option<PairMetrics> {
    let pts = &series.points;
    let first = pts.first()?;
    let last = pts.last()?;
    let truths: Vec<f64> = pts.iter().map(|p| truth.distance_at(p.t_s)).collect();
    let errors: Vec<f64> = pts
        .iter()
        .zip(&truths)
        .map(|(p, t)| (p.d_m - t).abs())
        .collect();
    let all = ErrorStats::of(&errors)?;
    let tail: Vec<f64> = pts
        .iter()
        .zip(&errors)
        .filter(|(p, _)| p.t_s >= last.t_s - opts.final_s)
        .map(|(_, e)| *e)
        .collect();
    let final_m = tail.iter().sum::<f64>() / tail.len() as f64;
    // The last estimate above the threshold; convergence is at the estimate after it.
    let converge_s = match errors.iter().rposition(|&e| e > opts.converge_m) {
        None => Some(0.0),
        Some(i) if i + 1 < pts.len() => Some(pts[i + 1].t_s - first.t_s),
        Some(_) => None,
    };
    let switches = pts.windows(2).filter(|w| w[0].hyp != w[1].hyp).count();
    let lost = pts.iter().filter(|p| p.state == TrackState::Lost).count();
    let near = opts.near_below_m.and_then(|below| {
        let e: Vec<f64> = errors
            .iter()
            .zip(&truths)
            .filter(|(_, &t)| t < below)
            .map(|(e, _)| *e)
            .collect();
        ErrorStats::of(&e)
    });
    Some(PairMetrics {
        pair: series.name.clone(),
        all,
        final_m,
        converge_s,
        switches,
        lost,
        duration_s: last.t_s - first.t_s,
        near,
    })
}

/// The figures as a table, one line per pair (`label` says which run, e.g. with or without
/// the near-field table; empty for none).
pub fn table(rows: &[(String, PairMetrics)]) -> String {
    let mut s = format!(
        "{:<30} {:>6} {:>8} {:>8} {:>8} {:>8} {:>8} {:>9} {:>8} {:>5}   near field: d < near_field_below_m\n",
        "pair", "n", "mean_cm", "med_cm", "rmse_cm", "max_cm", "final_cm", "converge", "switches",
        "lost"
    );
    for (label, m) in rows {
        let name = if label.is_empty() {
            m.pair.clone()
        } else {
            format!("{} ({label})", m.pair)
        };
        let conv = m
            .converge_s
            .map_or_else(|| "never".to_string(), |c| format!("{c:.2} s"));
        let near = m.near.map_or_else(
            || "-".to_string(),
            |n| {
                format!(
                    "n {}, mean {:.2} cm, rmse {:.2} cm",
                    n.estimates,
                    n.mean_m * 100.0,
                    n.rmse_m * 100.0
                )
            },
        );
        s.push_str(&format!(
            "{:<30} {:>6} {:>8.2} {:>8.2} {:>8.2} {:>8.2} {:>8.2} {:>9} {:>8} {:>5}   {near}\n",
            name,
            m.all.estimates,
            m.all.mean_m * 100.0,
            m.all.median_m * 100.0,
            m.all.rmse_m * 100.0,
            m.all.max_m * 100.0,
            m.final_m * 100.0,
            conv,
            m.switches,
            m.lost,
        ));
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::series::DistPoint;

    fn pt(t_s: f64, d_m: f64, hyp: u32) -> DistPoint {
        DistPoint {
            t_s,
            d_m,
            d_sd_m: 0.001,
            hyp,
            state: TrackState::Tracking,
            rssi_dbm: -60,
            phase_deg: 10,
            freq_khz: 866_900,
        }
    }

    #[test]
    fn figures_by_their_definitions() {
        let truth = Trajectory::from_knots(vec![(0.0, 0.10), (4.0, 0.10)]).unwrap();
        let s = PairSeries {
            name: "g".into(),
            points: vec![
                pt(0.0, 0.16, 0),
                pt(1.0, 0.12, 3),
                pt(2.0, 0.105, 3),
                pt(3.0, 0.095, 1),
                pt(4.0, 0.101, 1),
            ],
        };
        let m = pair_metrics(&s, &truth, &MetricOptions::default()).unwrap();
        let e = [0.06, 0.02, 0.005, 0.005, 0.001];
        assert!((m.all.mean_m - e.iter().sum::<f64>() / 5.0).abs() < 1e-12);
        assert!((m.all.median_m - 0.005).abs() < 1e-12);
        assert!((m.all.max_m - 0.06).abs() < 1e-12);
        // Last error above 1 cm at t = 1 s: converged at t = 2 s.
        assert_eq!(m.converge_s, Some(2.0));
        assert_eq!(m.switches, 2);
        // Final: mean over t >= 3 s.
        assert!((m.final_m - 0.003).abs() < 1e-12);
        let never = pair_metrics(
            &s,
            &truth,
            &MetricOptions {
                converge_m: 0.0005,
                ..MetricOptions::default()
            },
        )
        .unwrap();
        assert_eq!(never.converge_s, None);
    }
}

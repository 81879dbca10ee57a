//! Residuals summarised per distance bin (one bin per position of a step sweep when the bin
//! width is the step), for the calibration report and the near-field table.
//!
//! Pure: no I/O.

use crate::calibrate::fit::{residuals, robust_mean, Sample};
use crate::model::{circular_mean_mod_pi, wrap_phase_residual, Model};

/// The residuals (measured − model) of the reads in one distance bin.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BinSummary {
    /// Mean true distance of the bin's reads, metres.
    pub d_m: f64,
    pub reads: usize,
    /// Robust mean of the RSSI residuals, dB ([`robust_mean`]: unbiased on integer dBm, gross
    /// outliers dropped).
    pub rssi_mean_db: f64,
    /// Root mean square of the RSSI residuals, dB.
    pub rssi_rms_db: f64,
    /// Circular mean (modulo π) of the phase residuals, rad in (−π/2, π/2].
    pub phase_mean_rad: f64,
    /// Root mean square of the wrapped phase residuals, rad.
    pub phase_rms_rad: f64,
}

/// Indices of `samples` grouped by `round(d / bin_m)`, bins by increasing distance.
pub fn group(samples: &[Sample], bin_m: f64) -> Vec<Vec<usize>> {
    let mut keyed: Vec<(i64, usize)> = samples
        .iter()
        .enumerate()
        .map(|(i, s)| ((s.d_m / bin_m).round() as i64, i))
        .collect();
    keyed.sort_unstable();
    let mut out: Vec<Vec<usize>> = Vec::new();
    let mut last = None;
    for (k, i) in keyed {
        if last != Some(k) {
            out.push(Vec::new());
            last = Some(k);
        }
        out.last_mut().expect("pushed").push(i);
    }
    out
}

/// The residuals of `samples` against `model`, per bin of `bin_m` metres.
pub fn summarise(model: &Model, samples: &[Sample], bin_m: f64) -> Vec<BinSummary> {
    let res = residuals(model, samples);
    group(samples, bin_m)
        .into_iter()
        .map(|idx| {
            let n = idx.len() as f64;
            let er: Vec<f64> = idx.iter().map(|&i| res[i].0).collect();
            let ep: Vec<f64> = idx.iter().map(|&i| res[i].1).collect();
            let w = vec![1.0; ep.len()];
            let phase_mean = circular_mean_mod_pi(&w, &ep).map_or(0.0, wrap_phase_residual);
            BinSummary {
                d_m: idx.iter().map(|&i| samples[i].d_m).sum::<f64>() / n,
                reads: idx.len(),
                rssi_mean_db: robust_mean(&er),
                rssi_rms_db: (er.iter().map(|e| e * e).sum::<f64>() / n).sqrt(),
                phase_mean_rad: phase_mean,
                phase_rms_rad: (ep.iter().map(|e| e * e).sum::<f64>() / n).sqrt(),
            }
        })
        .collect()
}

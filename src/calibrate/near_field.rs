//! The near-field correction table (docs/interfaces.md: "keep the near field as a calibration table"):
//! below `near_field_below_m` the far-field formula (paper eqs. 1-3) is wrong, and the paper's
//! near-field model is not given. From reads at known distances below that limit, the table's
//! rows are the far-field model's mean residuals per distance bin — RSSI (dB) and phase (rad)
//! — closed by a zero row at `near_field_below_m`, so the corrected model is continuous there
//! (`model::ModelParams::near_field`).
//!
//! Pure: no I/O.

use crate::calibrate::bins::summarise;
use crate::calibrate::fit::Sample;
use crate::model::Model;

/// Why no table could be built.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum NearFieldError {
    #[error("no read below near_field_below_m = {0} m: the sweep must go closer")]
    NoReads(f64),
    #[error("no distance bin below {below_m} m has {min} reads or more")]
    TooFewReads { below_m: f64, min: usize },
}

/// Rows `(d_m, rssi_offset_db, phase_offset_rad)` from `near` (reads below `below_m`) against
/// the far-field `model` (fitted above `below_m`, without a near-field table): one row per bin
/// of `bin_m` metres with at least `min_reads` reads, then `(below_m, 0, 0)`.
pub fn build_table(
    model: &Model,
    near: &[Sample],
    below_m: f64,
    bin_m: f64,
    min_reads: usize,
) -> Result<Vec<(f64, f64, f64)>, NearFieldError> {
    let near: Vec<Sample> = near.iter().filter(|s| s.d_m < below_m).copied().collect();
    if near.is_empty() {
        return Err(NearFieldError::NoReads(below_m));
    }
    let mut rows: Vec<(f64, f64, f64)> = summarise(model, &near, bin_m)
        .into_iter()
        .filter(|b| b.reads >= min_reads)
        .map(|b| (b.d_m, b.rssi_mean_db, b.phase_mean_rad))
        .collect();
    if rows.is_empty() {
        return Err(NearFieldError::TooFewReads {
            below_m,
            min: min_reads,
        });
    }
    rows.push((below_m, 0.0, 0.0));
    Ok(rows)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::{wrap_mod_pi, ModelParams};

    #[test]
    fn noise_free_reads_give_back_the_table_at_its_knots() {
        let table = vec![
            (0.01, 4.0, 0.3),
            (0.02, 2.0, 0.15),
            (0.03, 0.8, 0.05),
            (0.05, 0.0, 0.0),
        ];
        let truth = Model::new(ModelParams {
            near_field: table.clone(),
            ..ModelParams::default()
        })
        .unwrap();
        let far = Model::new(ModelParams::default()).unwrap();
        let mut near = Vec::new();
        for &(d, _, _) in &table[..3] {
            for f in [865_700, 867_500] {
                let p = truth.predict(d, f);
                near.push(Sample {
                    d_m: d,
                    rssi_dbm: p.rssi_dbm,
                    phase_rad: wrap_mod_pi(p.phase_rad),
                    freq_khz: f,
                });
            }
        }
        let got = build_table(&far, &near, 0.05, 0.005, 2).unwrap();
        assert_eq!(got.len(), 4);
        for (g, t) in got.iter().zip(&table) {
            assert!((g.0 - t.0).abs() < 1e-12);
            assert!((g.1 - t.1).abs() < 1e-9, "{got:?}");
            assert!((g.2 - t.2).abs() < 1e-9, "{got:?}");
        }
        assert_eq!(
            build_table(&far, &near[..0], 0.05, 0.005, 2),
            Err(NearFieldError::NoReads(0.05))
        );
        assert!(matches!(
            build_table(&far, &near, 0.05, 0.005, 3),
            Err(NearFieldError::TooFewReads { .. })
        ));
    }
}

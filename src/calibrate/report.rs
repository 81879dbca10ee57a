//! What `m6e-track calibrate` prints: the fitted values with their uncertainties and the
//! residuals per position as TOML comments, then a `[pair.model]` table ready to paste into the
//! pair's configuration. The whole text is valid TOML (`tests/calibrate.rs` loads it).
//!
//! Pure: no I/O.

use std::fmt::Write;

use crate::calibrate::bins::BinSummary;
use crate::calibrate::fit::FitResult;

/// A near-field table's rows `(d_m, rssi_offset_db, phase_offset_rad)` and `near_field_below_m`.
pub type NearFieldRows<'a> = (&'a [(f64, f64, f64)], f64);

/// Everything the report says about one pair.
#[derive(Debug, Clone)]
pub struct PairReport<'a> {
    pub pair: &'a str,
    pub fit: &'a FitResult,
    /// Reads of the probe with a truth.
    pub reads_total: usize,
    /// Those not within the guard of a step (the far-field fit takes those at or beyond
    /// `near_field_below_m` of them when a near-field table is built).
    pub reads_used: usize,
    /// Per-position residuals of the fitted model (far field, and near field if built).
    pub bins: &'a [BinSummary],
    /// Per-position residuals of the configured model, for comparison.
    pub configured_bins: &'a [BinSummary],
    /// The near-field table, when one was built, and where it applies.
    pub near_field: Option<NearFieldRows<'a>>,
    /// Why the phase was not used, if it was not.
    pub phase_note: Option<&'a str>,
}

fn rms_of(bins: &[BinSummary], f: impl Fn(&BinSummary) -> f64) -> f64 {
    let n: usize = bins.iter().map(|b| b.reads).sum();
    let s: f64 = bins.iter().map(|b| f(b).powi(2) * b.reads as f64).sum();
    (s / n.max(1) as f64).sqrt()
}

/// The report and snippet of one pair.
pub fn render(r: &PairReport) -> String {
    let f = r.fit;
    let mut s = String::new();
    let (dmin, dmax) = r.bins.iter().fold((f64::MAX, f64::MIN), |(a, b), x| {
        (a.min(x.d_m), b.max(x.d_m))
    });
    let _ = writeln!(
        s,
        "# m6e-track calibrate: pair \"{}\": {} reads with a truth, {} away from its steps, {} in \
         the fit; {} positions ({:.1} .. {:.1} cm), {} channel(s)",
        r.pair,
        r.reads_total,
        r.reads_used,
        f.reads,
        r.bins.len(),
        dmin * 100.0,
        dmax * 100.0,
        f.channels.len().max(1),
    );
    if let Some(note) = r.phase_note {
        let _ = writeln!(s, "# phase not used: {note}");
    }
    let _ = writeln!(
        s,
        "# robust Huber fit (k = 1.345), {} LM steps; residual scale {:.3} dB, {:.2} deg; {} \
         residuals down-weighted",
        f.iterations,
        f.scale_rssi_db,
        f.scale_phase_rad.to_degrees(),
        f.downweighted
    );
    let _ = writeln!(s, "#");
    let _ = writeln!(s, "# parameter          fitted        +- 1 sd");
    let _ = writeln!(
        s,
        "# rssi0_dbm        {:>10.3}    {:>9.3} dB",
        f.rssi0_dbm.value, f.rssi0_dbm.sd
    );
    let _ = writeln!(
        s,
        "# gamma0           {:>10.5}    {:>9.5}",
        f.gamma0.value, f.gamma0.sd
    );
    let _ = writeln!(
        s,
        "# phi_gamma0_rad   {:>10.4}    {:>9.4} rad",
        f.phi_gamma0_rad.value, f.phi_gamma0_rad.sd
    );
    if f.d0_m.sd > 0.0 {
        let _ = writeln!(
            s,
            "# d0_m             {:>10.4}    {:>9.4} m",
            f.d0_m.value, f.d0_m.sd
        );
        let _ = writeln!(
            s,
            "#   (D0 and the phase constants trade off through -2 beta D0: their sds are large \
             together, the channels' whole phase is still well determined)"
        );
    } else {
        let _ = writeln!(s, "# d0_m             {:>10.4}    (held)", f.d0_m.value);
    }
    if !f.channels.is_empty() && f.d0_m.sd > 0.0 {
        // phi0 is only defined modulo pi, and with D0 free it slides along -2 beta D0: a
        // standard deviation of it says nothing.
        let _ = writeln!(
            s,
            "# phi0_rad         {:>10.4}    (modulo pi; no sd with D0 fitted: they trade off)",
            f.phi0_rad.value
        );
    } else if !f.channels.is_empty() {
        let _ = writeln!(
            s,
            "# phi0_rad         {:>10.4}    {:>9.4} rad  (circular mean of the channels)",
            f.phi0_rad.value, f.phi0_rad.sd
        );
    }
    if !f.channels.is_empty() {
        for c in &f.channels {
            let _ = writeln!(
                s,
                "#   {} kHz: offset {:>8.4} +- {:.4} rad ({:+.2} deg), {} reads",
                c.freq_khz,
                c.offset_rad.value,
                c.offset_rad.sd,
                c.offset_rad.value.to_degrees(),
                c.reads
            );
        }
    }
    let _ = writeln!(s, "#");
    let _ = writeln!(
        s,
        "# residuals (measured - model) per position: fitted model | configured model"
    );
    let _ = writeln!(
        s,
        "#    d_cm  reads  rssi_mean  rssi_rms  phase_mean  phase_rms |  rssi_mean  phase_mean"
    );
    for (b, c) in r.bins.iter().zip(r.configured_bins) {
        let _ = writeln!(
            s,
            "#  {:>6.2}  {:>5}  {:>+7.2} dB {:>6.2} dB {:>+8.2} deg {:>6.2} deg | {:>+7.2} dB {:>+8.2} deg",
            b.d_m * 100.0,
            b.reads,
            b.rssi_mean_db,
            b.rssi_rms_db,
            b.phase_mean_rad.to_degrees(),
            b.phase_rms_rad.to_degrees(),
            c.rssi_mean_db,
            c.phase_mean_rad.to_degrees(),
        );
    }
    let _ = writeln!(
        s,
        "#  all            rms of means {:.2} dB, {:.2} deg             | {:.2} dB, {:.2} deg",
        rms_of(r.bins, |b| b.rssi_mean_db),
        rms_of(r.bins, |b| b.phase_mean_rad.to_degrees()),
        rms_of(r.configured_bins, |b| b.rssi_mean_db),
        rms_of(r.configured_bins, |b| b.phase_mean_rad.to_degrees()),
    );
    let _ = writeln!(s, "#");
    let _ = writeln!(
        s,
        "# Paste under the pair's [[pair]] block (replacing its [pair.model] table):"
    );
    s.push_str(&snippet(r));
    s
}

/// The `[pair.model]` table alone.
pub fn snippet(r: &PairReport) -> String {
    let f = r.fit;
    let mut s = String::from("[pair.model]\n");
    let _ = writeln!(s, "d0_m = {:?}", round(f.d0_m.value, 5));
    let _ = writeln!(s, "rssi0_dbm = {:?}", round(f.rssi0_dbm.value, 3));
    let _ = writeln!(s, "gamma0 = {:?}", round(f.gamma0.value, 6));
    let _ = writeln!(s, "phi_gamma0_rad = {:?}", round(f.phi_gamma0_rad.value, 5));
    let _ = writeln!(s, "phi0_rad = {:?}", round(f.phi0_rad.value, 5));
    let items: Vec<String> = f
        .channels
        .iter()
        .map(|c| format!("[{}, {:?}]", c.freq_khz, round(c.offset_rad.value, 5)))
        .collect();
    let _ = writeln!(s, "channel_phi0_rad = [{}]", items.join(", "));
    if let Some((table, below)) = r.near_field {
        let rows: Vec<String> = table
            .iter()
            .map(|&(d, rr, p)| {
                format!("[{:?}, {:?}, {:?}]", round(d, 5), round(rr, 3), round(p, 5))
            })
            .collect();
        let _ = writeln!(s, "near_field = [{}]", rows.join(", "));
        let _ = writeln!(s, "near_field_below_m = {:?}", round(below, 5));
    }
    s
}

/// `x` to `digits` decimals (printed with `{:?}`, so always with a decimal point: a TOML float).
fn round(x: f64, digits: i32) -> f64 {
    let k = 10f64.powi(digits);
    let r = (x * k).round() / k;
    if r == 0.0 {
        0.0
    } else {
        r
    }
}

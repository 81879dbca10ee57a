//! Plots of a run as one SVG (in the spirit of paper Figs. 9-10 and 18-19), four panels per
//! pair:
//!
//! 1. distance: the estimate with its ±2σ band (σ = `d_sd`) and the truth, against time;
//! 2. RSSI: the probe's reads and the model curve, against the true distance (the estimate
//!    without a truth);
//! 3. phase: the reads, each referred to the most-read channel (the model's difference between
//!    its channel and that one removed) so one curve fits them, and the model curve;
//! 4. the selected hypothesis' slot (`hyp`) over time.
//!
//! Drawn with `plotters`' SVG backend alone: no font files or system fonts (its SVG backend
//! writes text as `<text>` elements for the viewer to render, with a crude size estimate for
//! layout). Each series has its own colour ([`SERIES`]) and a legend entry with its name, which
//! is how a reader (and `tests/plot.rs`) tells them apart. Scatter series are thinned to at most
//! [`MAX_SCATTER`] points and lines to [`MAX_LINE`] so that long runs stay viewable.

use plotters::coord::Shift;
use plotters::prelude::*;

use crate::model::{wrap_mod_pi, Model};
use crate::series::DistPoint;
use crate::sim::trajectory::Trajectory;

/// The series, by legend name, and their colours.
pub const SERIES: [(&str, RGBColor); 8] = [
    ("estimate", RGBColor(31, 119, 180)),
    ("estimate +-2 sd", RGBColor(158, 202, 225)),
    ("truth", RGBColor(214, 39, 40)),
    ("RSSI reads", RGBColor(44, 160, 44)),
    ("RSSI model", RGBColor(255, 127, 14)),
    ("phase reads", RGBColor(148, 103, 189)),
    ("phase model", RGBColor(140, 86, 75)),
    ("hypothesis", RGBColor(23, 190, 207)),
];

/// With `eval --compare-near-field`: the run without the near-field table, in the distance
/// panel beside the estimate (not in [`SERIES`]: only drawn when asked for).
pub const COMPARE_SERIES: (&str, RGBColor) =
    ("estimate without near field", RGBColor(127, 127, 127));

/// Most points drawn per scatter series, and per line.
pub const MAX_SCATTER: usize = 5000;
pub const MAX_LINE: usize = 20000;

fn color(name: &str) -> RGBColor {
    SERIES
        .iter()
        .find(|s| s.0 == name)
        .map(|s| s.1)
        .expect("a listed series")
}

/// One pair to draw.
#[derive(Debug, Clone, Copy)]
pub struct PairPlot<'a> {
    pub name: &'a str,
    pub points: &'a [DistPoint],
    /// The truth, when known.
    pub truth: Option<&'a Trajectory>,
    /// The pair's model (the model curves, and the phase referral between channels).
    pub model: &'a Model,
    /// Another run's estimates to draw beside these ([`COMPARE_SERIES`]).
    pub compare: Option<&'a [DistPoint]>,
}

/// Why nothing was drawn.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum PlotError {
    #[error("nothing to plot: no pair has an estimate")]
    Empty,
    #[error("drawing: {0}")]
    Draw(String),
}

fn draw_err<E: std::fmt::Debug>(e: E) -> PlotError {
    PlotError::Draw(format!("{e:?}"))
}

/// Every `k`-th element so that at most `max` remain.
fn thin<T: Copy>(xs: &[T], max: usize) -> Vec<T> {
    let k = xs.len().div_ceil(max.max(1)).max(1);
    xs.iter().step_by(k).copied().collect()
}

/// `(lo, hi)` of the values, widened by 5 % (and to at least `min_span`).
fn range(values: impl Iterator<Item = f64>, min_span: f64) -> (f64, f64) {
    let (lo, hi) = values
        .filter(|v| v.is_finite())
        .fold((f64::MAX, f64::MIN), |(a, b), v| (a.min(v), b.max(v)));
    if lo > hi {
        return (0.0, 1.0);
    }
    let pad = ((hi - lo) * 0.05).max(0.5 * (min_span - (hi - lo)).max(0.0));
    (lo - pad, hi + pad.max(1e-9))
}

/// The SVG of `pairs` (four panels each, stacked) under `title` (the capture it draws).
pub fn render_svg(title: &str, pairs: &[PairPlot]) -> Result<String, PlotError> {
    let pairs: Vec<&PairPlot> = pairs.iter().filter(|p| !p.points.is_empty()).collect();
    if pairs.is_empty() {
        return Err(PlotError::Empty);
    }
    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, (1000, 40 + 1200 * pairs.len() as u32))
            .into_drawing_area();
        root.fill(&WHITE).map_err(draw_err)?;
        let body = root.titled(title, ("sans-serif", 22)).map_err(draw_err)?;
        let panels = body.split_evenly((4 * pairs.len(), 1));
        for (k, p) in pairs.iter().enumerate() {
            distance_panel(&panels[4 * k], p)?;
            rssi_panel(&panels[4 * k + 1], p)?;
            phase_panel(&panels[4 * k + 2], p)?;
            hypothesis_panel(&panels[4 * k + 3], p)?;
        }
        root.present().map_err(draw_err)?;
    }
    Ok(svg)
}

type Area<'a, 'b> = DrawingArea<SVGBackend<'a>, Shift>;

fn legend(x: i32, y: i32, c: RGBColor) -> PathElement<(i32, i32)> {
    PathElement::new(vec![(x, y), (x + 20, y)], c.stroke_width(3))
}

fn distance_panel(area: &Area, p: &PairPlot) -> Result<(), PlotError> {
    let pts = thin(p.points, MAX_LINE);
    let (t0, t1) = range(pts.iter().map(|q| q.t_s), 1.0);
    let truth: Vec<(f64, f64)> = p.truth.map_or_else(Vec::new, |tr| {
        // The knots inside the run, and the run's ends: exact for a piecewise-linear truth.
        let mut v: Vec<(f64, f64)> = vec![(t0, tr.distance_at(t0) * 100.0)];
        v.extend(
            tr.knots()
                .iter()
                .filter(|k| k.0 > t0 && k.0 < t1)
                .map(|&(t, d)| (t, d * 100.0)),
        );
        v.push((t1, tr.distance_at(t1) * 100.0));
        v
    });
    let (d0, d1) = range(
        pts.iter()
            .flat_map(|q| {
                [
                    (q.d_m - 2.0 * q.d_sd_m) * 100.0,
                    (q.d_m + 2.0 * q.d_sd_m) * 100.0,
                ]
            })
            .chain(truth.iter().map(|x| x.1)),
        1.0,
    );
    let mut chart = ChartBuilder::on(area)
        .caption(format!("{}: distance estimate", p.name), ("sans-serif", 18))
        .margin(12)
        .x_label_area_size(35)
        .y_label_area_size(55)
        .build_cartesian_2d(t0..t1, d0.max(-5.0)..d1)
        .map_err(draw_err)?;
    chart
        .configure_mesh()
        .x_desc("t (s)")
        .y_desc("d (cm)")
        .draw()
        .map_err(draw_err)?;
    let band_c = color("estimate +-2 sd");
    let mut band: Vec<(f64, f64)> = pts
        .iter()
        .map(|q| (q.t_s, (q.d_m + 2.0 * q.d_sd_m) * 100.0))
        .collect();
    band.extend(
        pts.iter()
            .rev()
            .map(|q| (q.t_s, (q.d_m - 2.0 * q.d_sd_m) * 100.0)),
    );
    chart
        .draw_series(std::iter::once(Polygon::new(band, band_c.filled())))
        .map_err(draw_err)?
        .label("estimate +-2 sd")
        .legend(move |(x, y)| Rectangle::new([(x, y - 5), (x + 20, y + 5)], band_c.filled()));
    // Under the estimate: where the two runs agree, the estimate shows.
    if let Some(other) = p.compare {
        let c = COMPARE_SERIES.1;
        chart
            .draw_series(LineSeries::new(
                thin(other, MAX_LINE).iter().map(|q| (q.t_s, q.d_m * 100.0)),
                // Wider: it shows on both sides of the estimate where they agree.
                c.stroke_width(4),
            ))
            .map_err(draw_err)?
            .label(COMPARE_SERIES.0)
            .legend(move |(x, y)| legend(x, y, c));
    }
    let est_c = color("estimate");
    chart
        .draw_series(LineSeries::new(
            pts.iter().map(|q| (q.t_s, q.d_m * 100.0)),
            est_c.stroke_width(2),
        ))
        .map_err(draw_err)?
        .label("estimate")
        .legend(move |(x, y)| legend(x, y, est_c));
    if !truth.is_empty() {
        let tc = color("truth");
        chart
            .draw_series(LineSeries::new(truth, tc.stroke_width(2)))
            .map_err(draw_err)?
            .label("truth")
            .legend(move |(x, y)| legend(x, y, tc));
    }
    chart
        .configure_series_labels()
        .position(SeriesLabelPosition::UpperLeft)
        .background_style(WHITE.mix(0.8))
        .border_style(BLACK)
        .draw()
        .map_err(draw_err)
}

/// The distance each read is drawn at: the truth, else the estimate.
fn read_distance(p: &PairPlot, q: &DistPoint) -> f64 {
    p.truth.map_or(q.d_m, |tr| tr.distance_at(q.t_s))
}

/// The most-read channel (the phase panel's reference).
fn reference_channel(points: &[DistPoint]) -> u32 {
    let mut counts: Vec<(u32, usize)> = Vec::new();
    for q in points {
        match counts.iter_mut().find(|c| c.0 == q.freq_khz) {
            Some(c) => c.1 += 1,
            None => counts.push((q.freq_khz, 1)),
        }
    }
    counts.sort_by(|a, b| b.1.cmp(&a.1).then(a.0.cmp(&b.0)));
    counts.first().map_or(866_500, |c| c.0)
}

/// Model curve sample distances over `[lo, hi]` metres (never below the model's floor).
fn curve_ds(p: &PairPlot, lo: f64, hi: f64) -> Vec<f64> {
    let lo = lo.max(p.model.d_floor_m());
    (0..=400)
        .map(|i| lo + (hi - lo) * i as f64 / 400.0)
        .collect()
}

fn rssi_panel(area: &Area, p: &PairPlot) -> Result<(), PlotError> {
    let reads = thin(p.points, MAX_SCATTER);
    let xs: Vec<(f64, f64)> = reads
        .iter()
        .map(|q| (read_distance(p, q), f64::from(q.rssi_dbm)))
        .collect();
    let (lo, hi) = range(xs.iter().map(|x| x.0), 0.01);
    let f_ref = reference_channel(p.points);
    let curve: Vec<(f64, f64)> = curve_ds(p, lo, hi)
        .into_iter()
        .map(|d| (d * 100.0, p.model.predict(d, f_ref).rssi_dbm))
        .collect();
    let (r0, r1) = range(xs.iter().map(|x| x.1).chain(curve.iter().map(|c| c.1)), 2.0);
    let mut channels: Vec<u32> = p.points.iter().map(|q| q.freq_khz).collect();
    channels.sort_unstable();
    channels.dedup();
    let caption = if channels.len() == 1 {
        format!("{}: RSSI reads and model ({f_ref} kHz)", p.name)
    } else {
        format!(
            "{}: RSSI reads on {} channels, model at {f_ref} kHz (the most read)",
            p.name,
            channels.len()
        )
    };
    let mut chart = ChartBuilder::on(area)
        .caption(caption, ("sans-serif", 18))
        .margin(12)
        .x_label_area_size(35)
        .y_label_area_size(55)
        .build_cartesian_2d(lo.max(0.0) * 100.0..hi * 100.0, r0..r1)
        .map_err(draw_err)?;
    let x_desc = if p.truth.is_some() {
        "true d (cm)"
    } else {
        "estimated d (cm)"
    };
    chart
        .configure_mesh()
        .x_desc(x_desc)
        .y_desc("RSSI (dBm)")
        .draw()
        .map_err(draw_err)?;
    let rc = color("RSSI reads");
    chart
        .draw_series(
            xs.iter()
                .map(|&(d, r)| Circle::new((d * 100.0, r), 2, rc.mix(0.5).filled())),
        )
        .map_err(draw_err)?
        .label("RSSI reads")
        .legend(move |(x, y)| Circle::new((x + 10, y), 3, rc.filled()));
    let mc = color("RSSI model");
    chart
        .draw_series(LineSeries::new(curve, mc.stroke_width(2)))
        .map_err(draw_err)?
        .label("RSSI model")
        .legend(move |(x, y)| legend(x, y, mc));
    chart
        .configure_series_labels()
        .position(SeriesLabelPosition::UpperRight)
        .background_style(WHITE.mix(0.8))
        .border_style(BLACK)
        .draw()
        .map_err(draw_err)
}

fn phase_panel(area: &Area, p: &PairPlot) -> Result<(), PlotError> {
    let f_ref = reference_channel(p.points);
    let reads = thin(p.points, MAX_SCATTER);
    let xs: Vec<(f64, f64)> = reads
        .iter()
        .map(|q| {
            let d = read_distance(p, q);
            // Refer the read to the reference channel: remove the model's channel difference.
            let here = p.model.predict_unwrapped(d, q.freq_khz).1;
            let there = p.model.predict_unwrapped(d, f_ref).1;
            let ph = wrap_mod_pi(f64::from(q.phase_deg).to_radians() - (here - there));
            (d, ph.to_degrees())
        })
        .collect();
    let (lo, hi) = range(xs.iter().map(|x| x.0), 0.01);
    let mut chart = ChartBuilder::on(area)
        .caption(
            format!(
                "{}: phase reads (referred to {} kHz) and model",
                p.name, f_ref
            ),
            ("sans-serif", 18),
        )
        .margin(12)
        .x_label_area_size(35)
        .y_label_area_size(55)
        .build_cartesian_2d(lo.max(0.0) * 100.0..hi * 100.0, 0.0..180.0)
        .map_err(draw_err)?;
    let x_desc = if p.truth.is_some() {
        "true d (cm)"
    } else {
        "estimated d (cm)"
    };
    chart
        .configure_mesh()
        .x_desc(x_desc)
        .y_desc("phase (deg, mod 180)")
        .draw()
        .map_err(draw_err)?;
    let pc = color("phase reads");
    chart
        .draw_series(
            xs.iter()
                .map(|&(d, ph)| Circle::new((d * 100.0, ph), 2, pc.mix(0.5).filled())),
        )
        .map_err(draw_err)?
        .label("phase reads")
        .legend(move |(x, y)| Circle::new((x + 10, y), 3, pc.filled()));
    // The model's phase modulo 180°, one line per stretch between wraps.
    let mc = color("phase model");
    let mut segments: Vec<Vec<(f64, f64)>> = vec![Vec::new()];
    let mut last: Option<f64> = None;
    for d in curve_ds(p, lo, hi) {
        let ph = p.model.predict(d, f_ref).phase_rad.to_degrees();
        if last.is_some_and(|l| (ph - l).abs() > 90.0) {
            segments.push(Vec::new());
        }
        segments.last_mut().expect("one").push((d * 100.0, ph));
        last = Some(ph);
    }
    for (i, seg) in segments.into_iter().enumerate() {
        let s = chart
            .draw_series(LineSeries::new(seg, mc.stroke_width(2)))
            .map_err(draw_err)?;
        if i == 0 {
            s.label("phase model")
                .legend(move |(x, y)| legend(x, y, mc));
        }
    }
    chart
        .configure_series_labels()
        .position(SeriesLabelPosition::UpperRight)
        .background_style(WHITE.mix(0.8))
        .border_style(BLACK)
        .draw()
        .map_err(draw_err)
}

fn hypothesis_panel(area: &Area, p: &PairPlot) -> Result<(), PlotError> {
    let pts = thin(p.points, MAX_LINE);
    let (t0, t1) = range(pts.iter().map(|q| q.t_s), 1.0);
    // Slots are integers: an integer axis (labels 0, 1, 2, ... not 2.0, 4.0), with room above
    // the highest slot for the legend, so that it covers no part of the line.
    let hmax = pts.iter().map(|q| q.hyp).max().unwrap_or(0) as i32;
    let mut chart = ChartBuilder::on(area)
        .caption(
            format!("{}: selected hypothesis", p.name),
            ("sans-serif", 18),
        )
        .margin(12)
        .x_label_area_size(35)
        .y_label_area_size(55)
        .build_cartesian_2d(t0..t1, -1..hmax + 2 + (hmax / 3).max(3))
        .map_err(draw_err)?;
    chart
        .configure_mesh()
        .x_desc("t (s)")
        .y_desc("hyp (slot)")
        .draw()
        .map_err(draw_err)?;
    let hc = color("hypothesis");
    chart
        .draw_series(LineSeries::new(
            pts.iter().map(|q| (q.t_s, q.hyp as i32)),
            hc.stroke_width(2),
        ))
        .map_err(draw_err)?
        .label("hypothesis")
        .legend(move |(x, y)| legend(x, y, hc));
    chart
        .configure_series_labels()
        .position(SeriesLabelPosition::UpperRight)
        .background_style(WHITE.mix(0.8))
        .border_style(BLACK)
        .draw()
        .map_err(draw_err)
}

//! `--plot`: the SVG parses, and every named series is there with the points it should have
//! (issue 7, item 3). Series are told apart by their legend name and colour
//! (`m6e_track::plot::SERIES`).

use std::path::{Path, PathBuf};

use assert_cmd::Command;
use m6e_track::plot::SERIES;

fn fixture(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("fixtures")
        .join(name)
}

fn hex(name: &str) -> String {
    let c = SERIES.iter().find(|s| s.0 == name).unwrap().1;
    format!("#{:02X}{:02X}{:02X}", c.0, c.1, c.2)
}

/// Points of each `<polyline>` whose stroke is the series' colour.
fn polylines(doc: &roxmltree::Document, name: &str) -> Vec<usize> {
    let c = hex(name);
    doc.descendants()
        .filter(|n| n.has_tag_name("polyline") && n.attribute("stroke") == Some(c.as_str()))
        .map(|n| {
            n.attribute("points")
                .unwrap_or("")
                .split_whitespace()
                .count()
        })
        .collect()
}

/// `<circle>` elements filled with the series' colour.
fn circles(doc: &roxmltree::Document, name: &str) -> usize {
    let c = hex(name);
    doc.descendants()
        .filter(|n| n.has_tag_name("circle") && n.attribute("fill") == Some(c.as_str()))
        .count()
}

fn texts(doc: &roxmltree::Document) -> Vec<String> {
    doc.descendants()
        .filter(|n| n.has_tag_name("text"))
        .map(|n| n.text().unwrap_or("").trim().to_string())
        .collect()
}

/// DIST objects of the fixture's replay.
fn dist_count(capture: &Path) -> usize {
    let out = Command::cargo_bin("m6e-track")
        .unwrap()
        .arg("--replay")
        .arg(capture)
        .output()
        .unwrap();
    String::from_utf8(out.stdout)
        .unwrap()
        .lines()
        .filter(|l| l.contains("\"class\":\"DIST\""))
        .count()
}

#[test]
fn eval_plot_has_every_series() {
    let dir = tempfile::tempdir().unwrap();
    let svg_path = dir.path().join("mismatch.svg");
    let capture = fixture("mismatch.bin");
    let out = Command::cargo_bin("m6e-track")
        .unwrap()
        .arg("eval")
        .arg(&capture)
        .arg("--truth")
        .arg(fixture("mismatch.truth.csv"))
        .arg("--plot")
        .arg(&svg_path)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let svg = std::fs::read_to_string(&svg_path).unwrap();
    let doc = roxmltree::Document::parse(&svg).unwrap();
    let n = dist_count(&capture);
    assert!(n > 1000);

    // Legends and axis labels are text (no font needed to write them).
    let t = texts(&doc);
    for (name, _) in SERIES {
        assert!(t.iter().any(|x| x == name), "legend '{name}' missing");
    }
    for label in ["t (s)", "d (cm)", "true d (cm)", "RSSI (dBm)", "hyp (slot)"] {
        assert!(t.iter().any(|x| x == label), "axis label '{label}' missing");
    }
    // The estimate and the hypothesis index: one point per DIST (plus a 2-point legend sample).
    assert_eq!(polylines(&doc, "estimate").iter().max(), Some(&n));
    assert_eq!(polylines(&doc, "hypothesis").iter().max(), Some(&n));
    // The band: a polygon over the upper then the lower edge, 2 points per DIST.
    let band = hex("estimate +-2 sd");
    let band_pts: Vec<usize> = doc
        .descendants()
        .filter(|x| x.has_tag_name("polygon") && x.attribute("fill") == Some(band.as_str()))
        .map(|x| x.attribute("points").unwrap().split_whitespace().count())
        .collect();
    assert_eq!(band_pts, vec![2 * n]);
    // The truth: the mismatch sweep's 4 knots (held, ramp, held) inside the run, plus its ends.
    let truth = polylines(&doc, "truth");
    assert!(truth.iter().any(|&k| (4..=6).contains(&k)), "{truth:?}");
    // The reads: one circle per DIST's read in each of the RSSI and phase panels (+1 legend).
    assert_eq!(circles(&doc, "RSSI reads"), n + 1);
    assert_eq!(circles(&doc, "phase reads"), n + 1);
    // The model curves: 401 samples (the phase one split where it wraps modulo 180°).
    assert_eq!(polylines(&doc, "RSSI model").iter().max(), Some(&401));
    let phase_model: usize = polylines(&doc, "phase model")
        .iter()
        .filter(|&&k| k > 2)
        .sum();
    assert_eq!(phase_model, 401);
}

#[test]
fn replay_plot_needs_no_truth() {
    let dir = tempfile::tempdir().unwrap();
    let svg_path = dir.path().join("two.svg");
    let capture = fixture("two_pairs.bin");
    let out = Command::cargo_bin("m6e-track")
        .unwrap()
        .arg("--replay")
        .arg(&capture)
        .arg("--plot")
        .arg(&svg_path)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let svg = std::fs::read_to_string(&svg_path).unwrap();
    let doc = roxmltree::Document::parse(&svg).unwrap();
    let t = texts(&doc);
    // Both pairs, four panels each; no truth series, reads drawn at the estimate.
    for pair in ["gripper", "drawer"] {
        assert!(
            t.iter().any(|x| x == &format!("{pair}: distance estimate")),
            "{pair}"
        );
    }
    assert!(t.iter().any(|x| x == "estimated d (cm)"));
    assert!(!t.iter().any(|x| x == "truth"));
    assert!(polylines(&doc, "truth").is_empty());
    assert_eq!(
        polylines(&doc, "estimate")
            .iter()
            .filter(|&&k| k > 2)
            .count(),
        2
    );
    // --plot without --replay is a usage error.
    let bad = Command::cargo_bin("m6e-track")
        .unwrap()
        .arg("--plot")
        .arg(&svg_path)
        .output()
        .unwrap();
    assert_eq!(bad.status.code(), Some(2));
}

#[test]
fn the_plot_names_its_capture_says_where_it_went_and_draws_both_runs_compared() {
    let dir = tempfile::tempdir().unwrap();
    let svg_path = dir.path().join("cmp.svg");
    let capture = fixture("mismatch.bin");
    let out = Command::cargo_bin("m6e-track")
        .unwrap()
        .arg("eval")
        .arg(&capture)
        .arg("--truth")
        .arg(fixture("mismatch.truth.csv"))
        .arg("--compare-near-field")
        .arg("--plot")
        .arg(&svg_path)
        .output()
        .unwrap();
    assert!(out.status.success());
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(
        stderr.contains(&format!("plot written to {}", svg_path.display())),
        "{stderr}"
    );
    let svg = std::fs::read_to_string(&svg_path).unwrap();
    let doc = roxmltree::Document::parse(&svg).unwrap();
    let t = texts(&doc);
    assert!(
        t.iter()
            .any(|x| x.starts_with("m6e-track eval") && x.contains("mismatch.bin")),
        "no title naming the capture"
    );
    // The RSSI panel draws every channel's reads and says so.
    assert!(
        t.iter().any(|x| x.contains("RSSI reads on 4 channels")),
        "{t:?}"
    );
    // Both runs: the estimate and the one without the near-field table, a point per DIST.
    let n = dist_count(&capture);
    let (name, c) = m6e_track::plot::COMPARE_SERIES;
    let gray = format!("#{:02X}{:02X}{:02X}", c.0, c.1, c.2);
    let lines: Vec<usize> = doc
        .descendants()
        .filter(|x| x.has_tag_name("polyline") && x.attribute("stroke") == Some(gray.as_str()))
        .map(|x| x.attribute("points").unwrap().split_whitespace().count())
        .collect();
    assert_eq!(lines.iter().max(), Some(&n));
    assert!(t.iter().any(|x| x == name));
    assert_eq!(polylines(&doc, "estimate").iter().max(), Some(&n));
}

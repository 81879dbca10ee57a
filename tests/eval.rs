//! `m6e-track eval`: its figures agree with an independent computation from the replay's own
//! `DIST` output (`m6e-track --replay`) and the truth CSV, its `--json` has the documented
//! shape, and bad truth files are named with docs/interfaces.md's exit codes.

use std::path::{Path, PathBuf};

use assert_cmd::Command;
use serde_json::Value;

fn fixture(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("fixtures")
        .join(name)
}

fn bin() -> Command {
    Command::cargo_bin("m6e-track").unwrap()
}

/// The truth by docs/interfaces.md's rule, written here from scratch: linear between rows, held outside,
/// the later row of a repeated time after the step.
fn truth_at(rows: &[(f64, f64)], t: f64) -> f64 {
    if t <= rows[0].0 {
        return rows[0].1;
    }
    let last = rows[rows.len() - 1];
    if t >= last.0 {
        return last.1;
    }
    for w in rows.windows(2) {
        let ((t0, d0), (t1, d1)) = (w[0], w[1]);
        if t >= t0 && t < t1 {
            return d0 + (d1 - d0) * (t - t0) / (t1 - t0);
        }
    }
    unreachable!()
}

fn close(a: f64, b: f64) -> bool {
    (a - b).abs() <= 1e-9 * (1.0 + b.abs())
}

#[test]
fn figures_match_an_independent_computation_from_the_replay() {
    let capture = fixture("mismatch.bin");
    let truth = fixture("mismatch.truth.csv");
    // The replay's DIST objects, as any client sees them.
    let out = bin().arg("--replay").arg(&capture).output().unwrap();
    assert!(out.status.success());
    let mut dists: Vec<(f64, f64, u64)> = Vec::new();
    for line in String::from_utf8(out.stdout).unwrap().lines() {
        let v: Value = serde_json::from_str(line).unwrap();
        if v["class"] == "DIST" {
            assert_eq!(v["pair"], "gripper");
            dists.push((
                v["t"].as_f64().unwrap(),
                v["d"].as_f64().unwrap(),
                v["hyp"].as_u64().unwrap(),
            ));
        }
    }
    let rows: Vec<(f64, f64)> = std::fs::read_to_string(&truth)
        .unwrap()
        .lines()
        .skip(1)
        .map(|l| {
            let f: Vec<&str> = l.split(',').collect();
            (f[0].parse().unwrap(), f[2].parse().unwrap())
        })
        .collect();
    let errs: Vec<f64> = dists
        .iter()
        .map(|&(t, d, _)| (d - truth_at(&rows, t)).abs())
        .collect();
    let n = errs.len() as f64;
    let mean = errs.iter().sum::<f64>() / n;
    let rmse = (errs.iter().map(|e| e * e).sum::<f64>() / n).sqrt();
    let max = errs.iter().cloned().fold(0.0, f64::max);
    let mut sorted = errs.clone();
    sorted.sort_by(f64::total_cmp);
    let median = if sorted.len() % 2 == 1 {
        sorted[sorted.len() / 2]
    } else {
        0.5 * (sorted[sorted.len() / 2 - 1] + sorted[sorted.len() / 2])
    };
    let t_end = dists.last().unwrap().0;
    let tail: Vec<f64> = dists
        .iter()
        .zip(&errs)
        .filter(|(d, _)| d.0 >= t_end - 1.0)
        .map(|(_, e)| *e)
        .collect();
    let final_m = tail.iter().sum::<f64>() / tail.len() as f64;
    let switches = dists.windows(2).filter(|w| w[0].2 != w[1].2).count();
    // Converged at 5 cm: the estimate after the last one with an error above it (never when
    // that is the last estimate).
    let converge = match errs.iter().rposition(|&e| e > 0.05) {
        None => Some(0.0),
        Some(i) if i + 1 < dists.len() => Some(dists[i + 1].0 - dists[0].0),
        Some(_) => None,
    };
    let near: Vec<f64> = dists
        .iter()
        .zip(&errs)
        .filter(|(d, _)| truth_at(&rows, d.0) < 0.05)
        .map(|(_, e)| *e)
        .collect();

    let out = bin()
        .arg("eval")
        .arg(&capture)
        .arg("--truth")
        .arg(&truth)
        .arg("--json")
        .arg("--converge-m")
        .arg("0.05")
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let text = String::from_utf8(out.stdout).unwrap();
    assert_eq!(text.lines().count(), 1, "one JSON object: {text}");
    let v: Value = serde_json::from_str(&text).unwrap();
    assert_eq!(v["converge_m"], 0.05);
    assert_eq!(v["final_s"], 1.0);
    assert!(v["config"].as_str().unwrap().contains("capture header"));
    let pairs = v["pairs"].as_array().unwrap();
    assert_eq!(pairs.len(), 1);
    let p = &pairs[0];
    assert_eq!(p["pair"], "gripper");
    assert_eq!(p["estimates"].as_u64().unwrap() as usize, dists.len());
    for (key, want) in [
        ("mean_m", mean),
        ("median_m", median),
        ("rmse_m", rmse),
        ("max_m", max),
        ("final_m", final_m),
    ] {
        let got = p[key].as_f64().unwrap();
        assert!(close(got, want), "{key}: eval {got}, independent {want}");
    }
    assert_eq!(p["switches"].as_u64().unwrap() as usize, switches);
    match converge {
        Some(c) => assert!(close(p["converge_s"].as_f64().unwrap(), c), "{p}"),
        None => assert!(p.get("converge_s").is_none()),
    }
    // The sweep starts at 4 cm: the near-field figures cover those estimates.
    assert!(!near.is_empty());
    assert_eq!(
        p["near"]["estimates"].as_u64().unwrap() as usize,
        near.len()
    );
    let near_mean = near.iter().sum::<f64>() / near.len() as f64;
    assert!(close(p["near"]["mean_m"].as_f64().unwrap(), near_mean));
    // The mismatched fixture really is off: the figures are not trivially small.
    assert!(mean > 0.005, "mean error {mean}");
}

#[test]
fn the_table_names_every_figure() {
    let out = bin()
        .arg("eval")
        .arg(fixture("run1.bin"))
        .arg("--truth")
        .arg(fixture("run1.truth.csv"))
        .output()
        .unwrap();
    assert!(out.status.success());
    let text = String::from_utf8(out.stdout).unwrap();
    for col in [
        "mean_cm", "med_cm", "rmse_cm", "max_cm", "final_cm", "converge", "switches",
    ] {
        assert!(text.contains(col), "{col}: {text}");
    }
    assert!(text.lines().any(|l| l.starts_with("gripper ")), "{text}");
}

#[test]
fn bad_truth_files_are_named() {
    let dir = tempfile::tempdir().unwrap();
    let run = |truth: &Path| {
        bin()
            .arg("eval")
            .arg(fixture("run1.bin"))
            .arg("--truth")
            .arg(truth)
            .output()
            .unwrap()
    };
    let missing = run(&dir.path().join("missing.truth.csv"));
    assert_eq!(missing.status.code(), Some(1));
    let err = String::from_utf8_lossy(&missing.stderr);
    assert!(
        err.contains("missing.truth.csv") && err.contains("cannot read"),
        "{err}"
    );

    let other = dir.path().join("other.csv");
    std::fs::write(&other, "t_s,pair,d_m\n0.0,drawer,0.1\n1.0,drawer,0.2\n").unwrap();
    let wrong = run(&other);
    assert_eq!(wrong.status.code(), Some(2));
    let err = String::from_utf8_lossy(&wrong.stderr);
    assert!(err.contains("drawer") && err.contains("gripper"), "{err}");

    let header = dir.path().join("header.csv");
    std::fs::write(&header, "time,pair,distance\n0.0,gripper,0.1\n").unwrap();
    let bad = run(&header);
    assert_eq!(bad.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&bad.stderr).contains("line 1"));

    let no_capture = bin()
        .arg("eval")
        .arg(dir.path().join("none.bin"))
        .arg("--truth")
        .arg(fixture("run1.truth.csv"))
        .output()
        .unwrap();
    assert_eq!(no_capture.status.code(), Some(1));
}

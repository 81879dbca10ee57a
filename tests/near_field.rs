//! The near-field table (issue 7, item 4): from a simulated sweep that goes below 5 cm, with a
//! known near-field correction the capture's configuration does not know, `calibrate
//! --near-field` builds a table with which the fitted model matches the true one below 5 cm,
//! and `eval --compare-near-field` on another sweep (another seed) shows what it changes.

use std::path::{Path, PathBuf};

use assert_cmd::Command;
use m6e_track::calibrate::cli::CalibrateArgs;
use m6e_track::model::{wrap_phase_residual, Model, ModelParams};
use m6e_track::sim::{simulate, write_files, Scenario};
use serde_json::Value;

/// The probe's true near-field correction (d_m, dB, rad): more coupling than the far-field
/// formula says as the tags get close, none from 5 cm on.
const TRUE_TABLE: [(f64, f64, f64); 5] = [
    (0.01, 4.0, 0.4),
    (0.02, 2.0, 0.2),
    (0.03, 0.8, 0.08),
    (0.04, 0.2, 0.02),
    (0.05, 0.0, 0.0),
];

const CHANNELS: [u32; 4] = [865_700, 866_300, 866_900, 867_500];

fn sweep(dir: &Path, seed: u64) -> (PathBuf, PathBuf) {
    let mut s = Scenario::named("near-steps").unwrap();
    s.near_field_truth = TRUE_TABLE.to_vec();
    let sim = simulate(&s, seed).unwrap();
    // The header's configuration has no near-field table: the truth is a mismatch.
    assert!(!sim.header.contains("\nnear_field ="), "{}", sim.header);
    let capture = dir.join(format!("near{seed}.bin"));
    let truth = write_files(&sim, &capture).unwrap();
    (capture, truth)
}

#[test]
fn the_built_table_recovers_the_near_field_and_eval_shows_it_helps() {
    let dir = tempfile::tempdir().unwrap();
    let (capture, truth) = sweep(dir.path(), 21);
    let args = CalibrateArgs {
        capture: capture.clone(),
        truth: truth.clone(),
        config: None,
        pair: None,
        fit_d0: false,
        near_field: true,
        near_bin_m: 0.005,
        bin_m: 0.005,
        guard_s: 0.05,
        out: None,
    };
    let cal = args.calibrate().unwrap().remove(0);
    let table = cal.near_field.clone().unwrap();
    // One row per position below 5 cm (1, 1.5, ..., 4.5 cm), then the zero row at 5 cm.
    assert_eq!(table.len(), 9, "{table:?}");
    assert_eq!(*table.last().unwrap(), (0.05, 0.0, 0.0));

    // What matters is the corrected model: at every row's distance it must predict what the
    // probe really does (the table also absorbs the far-field fit's small error there).
    let truth_model = Model::new(ModelParams {
        near_field: TRUE_TABLE.to_vec(),
        ..ModelParams::default()
    })
    .unwrap();
    let fitted = Model::new(cal.params.clone()).unwrap();
    let far_only = Model::new(ModelParams {
        near_field: Vec::new(),
        ..cal.params.clone()
    })
    .unwrap();
    eprintln!("d_cm | true offset dB, rad | table row dB, rad | corrected model error dB, deg");
    for &(d, r, p) in &table[..table.len() - 1] {
        let want = truth_model.predict_unwrapped(d, 866_900);
        let far = far_only.predict_unwrapped(d, 866_900);
        eprintln!(
            "{:>5.2} | {:>+6.3} {:>+7.4} | {:>+6.3} {:>+7.4} | {:>+6.3} {:>+6.2}",
            d * 100.0,
            want.0 - far.0,
            want.1 - far.1,
            r,
            p,
            fitted.predict_unwrapped(d, 866_900).0 - want.0,
            wrap_phase_residual(fitted.predict_unwrapped(d, 866_900).1 - want.1).to_degrees(),
        );
        for f in CHANNELS {
            let (tr, tp) = truth_model.predict_unwrapped(d, f);
            let (fr, fp) = fitted.predict_unwrapped(d, f);
            assert!((fr - tr).abs() < 0.3, "d={d} f={f}: RSSI {fr} vs {tr}");
            let e = wrap_phase_residual(fp - tp).to_degrees();
            assert!(e.abs() < 3.0, "d={d} f={f}: phase off by {e} deg");
        }
    }
    // The far-field fit alone is far off there (the test would pass for no table otherwise).
    let (tr, _) = truth_model.predict_unwrapped(0.01, 866_900);
    assert!(tr - far_only.predict_unwrapped(0.01, 866_900).0 > 3.0);

    // eval on another sweep, with the calibrated configuration, with and without the table.
    let (capture2, truth2) = sweep(dir.path(), 22);
    let config = dir.path().join("calibrated.toml");
    std::fs::write(
        &config,
        format!(
            "[[pair]]\nname = \"gripper\"\nprobe_epc = \"E28011700000020A0B0C0D01\"\nantenna = 1\n{}",
            cal.render()
        ),
    )
    .unwrap();
    let out = Command::cargo_bin("m6e-track")
        .unwrap()
        .arg("eval")
        .arg(&capture2)
        .arg("--truth")
        .arg(&truth2)
        .arg("--config")
        .arg(&config)
        .arg("--compare-near-field")
        .arg("--json")
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let v: Value = serde_json::from_slice(&out.stdout).unwrap();
    let p = &v["pairs"][0];
    let with = p["near"]["mean_m"].as_f64().unwrap();
    let without = p["without_near_field"]["near"]["mean_m"].as_f64().unwrap();
    eprintln!(
        "eval below 5 cm on seed 22: mean error {:.2} mm with the table, {:.2} mm without ({} estimates)",
        with * 1e3,
        without * 1e3,
        p["near"]["estimates"]
    );
    assert!(p["near"]["estimates"].as_u64().unwrap() > 300);
    assert!(with < 0.6 * without, "with {with} m, without {without} m");
}

//! `calibrate` and `eval` through the binary on what a new user gets wrong: several pairs
//! (one valid TOML document, a named `[[pair]]` each), a truth naming a pair the configuration
//! lacks, a truth on another clock, a truth without its header; and `--fit-d0`'s report of a
//! phase constant defined only modulo π.

use std::path::Path;
use std::process::{Command, Output};

const BIN: &str = env!("CARGO_BIN_EXE_m6e-track");
const FIXTURES: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/fixtures");

fn run(args: &[&str]) -> Output {
    Command::new(BIN)
        .args(args)
        .output()
        .expect("the binary runs")
}

fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

fn fixture(name: &str) -> String {
    format!("{FIXTURES}/{name}")
}

/// The fixture's truth rewritten by `f` (each data row), in `dir`.
fn truth_with(dir: &Path, fixture_truth: &str, f: impl Fn(f64, &str, &str) -> String) -> String {
    let text = std::fs::read_to_string(fixture(fixture_truth)).unwrap();
    let mut out = String::from("t_s,pair,d_m\n");
    for line in text.lines().skip(1) {
        let v: Vec<&str> = line.split(',').collect();
        out.push_str(&f(v[0].parse().unwrap(), v[1], v[2]));
        out.push('\n');
    }
    let path = dir.join("truth.csv");
    std::fs::write(&path, out).unwrap();
    path.display().to_string()
}

#[test]
fn calibrating_two_pairs_writes_one_named_pair_table_each() {
    let o = run(&[
        "calibrate",
        &fixture("two_pairs.bin"),
        "--truth",
        &fixture("two_pairs.truth.csv"),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let text = String::from_utf8(o.stdout).unwrap();
    let doc: toml::Value = toml::from_str(&text).unwrap_or_else(|e| panic!("{e}\n{text}"));
    let pairs = doc["pair"].as_array().expect("an array of [[pair]] tables");
    let names: Vec<&str> = pairs.iter().map(|p| p["name"].as_str().unwrap()).collect();
    assert_eq!(names, ["gripper", "drawer"]);
    for p in pairs {
        let m = &p["model"];
        assert!(m["rssi0_dbm"].as_float().is_some() && m["gamma0"].as_float().is_some());
    }
}

#[test]
fn a_truth_naming_an_unknown_pair_or_on_another_clock_is_refused_saying_which() {
    let dir = tempfile::tempdir().unwrap();
    let capture = fixture("back_and_forth.bin");
    let mistyped = truth_with(dir.path(), "back_and_forth.truth.csv", |t, _, d| {
        format!("{t},griper,{d}")
    });
    for cmd in ["calibrate", "eval"] {
        let o = run(&[cmd, &capture, "--truth", &mistyped]);
        assert_eq!(o.status.code(), Some(2), "{cmd}: {}", stderr(&o));
        assert!(
            stderr(&o).contains(
                "it names pair 'griper' that the configuration does not have (its pairs: \
                 'gripper')"
            ),
            "{cmd}: {}",
            stderr(&o)
        );
    }
    // Written on the wall clock's seconds instead of the capture's.
    let shifted = truth_with(dir.path(), "back_and_forth.truth.csv", |t, p, d| {
        format!("{},{p},{d}", t + 1000.0)
    });
    for (cmd, what) in [("calibrate", "reads of its probe"), ("eval", "estimates")] {
        let o = run(&[cmd, &capture, "--truth", &shifted]);
        assert_eq!(o.status.code(), Some(2), "{cmd}: {}", stderr(&o));
        let e = stderr(&o);
        assert!(
            e.contains("pair 'gripper': its rows span t_s = 1000 .. 1026 s")
                && e.contains(&format!("the capture's {what} are at"))
                && e.contains("none is covered"),
            "{cmd}: {e}"
        );
    }
    // A header that is not the sidecar's: quoted as written.
    let bad = dir.path().join("bad.csv");
    std::fs::write(&bad, "t_s,d_m\n0.0,0.05\n").unwrap();
    let o = run(&["calibrate", &capture, "--truth", bad.to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(1));
    assert!(
        stderr(&o).contains("line 1: expected the header 't_s,pair,d_m', got 't_s,d_m'"),
        "{}",
        stderr(&o)
    );
}

#[test]
fn with_fit_d0_the_phase_constant_gets_no_standard_deviation() {
    let o = run(&[
        "calibrate",
        &fixture("mismatch.bin"),
        "--truth",
        &fixture("mismatch.truth.csv"),
        "--fit-d0",
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let text = String::from_utf8(o.stdout).unwrap();
    let line = text
        .lines()
        .find(|l| l.starts_with("# phi0_rad"))
        .expect("a phi0 line");
    assert!(
        line.contains("(modulo pi; no sd with D0 fitted") && !line.contains(" rad "),
        "{line}"
    );
    let d0 = text.lines().find(|l| l.starts_with("# d0_m")).unwrap();
    assert!(d0.ends_with(" m"), "D0 keeps its sd: {d0}");
}

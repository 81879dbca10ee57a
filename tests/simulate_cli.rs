//! `m6e-track simulate` as a user runs it.

use assert_cmd::Command;

fn bin() -> Command {
    Command::cargo_bin("m6e-track").unwrap()
}

#[test]
fn the_binary_writes_the_committed_run1_and_its_truth() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("run1.bin");
    let assert = bin()
        .args(["simulate", "--scenario", "forward", "--seed", "1", "--out"])
        .arg(&out)
        .assert()
        .success();
    let stderr = String::from_utf8_lossy(&assert.get_output().stderr).to_string();
    assert!(stderr.contains("tag reads"), "{stderr}");
    let fixtures = concat!(env!("CARGO_MANIFEST_DIR"), "/fixtures");
    assert_eq!(
        std::fs::read(&out).unwrap(),
        std::fs::read(format!("{fixtures}/run1.bin")).unwrap()
    );
    assert_eq!(
        std::fs::read(dir.path().join("run1.truth.csv")).unwrap(),
        std::fs::read(format!("{fixtures}/run1.truth.csv")).unwrap()
    );
}

#[test]
fn bad_options_exit_2_and_say_why() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("x.bin");
    for (args, says) in [
        (&["--scenario", "sideways"][..], "known: forward"),
        (&["--scenario", "forward", "--probe-rate", "900"], "baud"),
        (
            &["--scenario", "forward", "--region", "MARS"],
            "unknown region",
        ),
        (&["--scenario", "forward", "--latency-us", "5"], "MIN,MAX"),
    ] {
        let a = bin()
            .arg("simulate")
            .args(args)
            .arg("--out")
            .arg(&out)
            .assert()
            .code(2);
        let stderr = String::from_utf8_lossy(&a.get_output().stderr).to_string();
        assert!(stderr.contains(says), "{args:?}: {stderr}");
    }
    assert!(!out.exists());
}

#[test]
fn an_unwritable_output_is_a_runtime_failure() {
    let a = bin()
        .args([
            "simulate",
            "--scenario",
            "stationary",
            "--out",
            "/nonexistent/dir/x.bin",
        ])
        .assert()
        .code(1);
    let stderr = String::from_utf8_lossy(&a.get_output().stderr).to_string();
    assert!(stderr.contains("/nonexistent/dir/x.bin"), "{stderr}");
}

#[test]
fn help_explains_scenarios_and_options() {
    let a = bin().args(["simulate", "--help"]).assert().success();
    let help = String::from_utf8_lossy(&a.get_output().stdout).to_string();
    for (name, _) in m6e_track::sim::SCENARIOS {
        assert!(help.contains(name), "{name}");
    }
    for opt in [
        "--seed",
        "--probe-rate",
        "--target-rate",
        "--strays",
        "--jitter",
        "--channels",
        "--hop-ms",
        "--cycle-ms",
        "--sigma-rssi",
        "--sigma-phase",
        "--corrupt-rate",
        "--latency-us",
        "--read-max",
        "--started-unix-us",
    ] {
        assert!(help.contains(opt), "{opt}");
    }
}

//! `ports`, `info` and `tags` through the binary; `info` and `tags` against `fake-reader`,
//! whose answers are known: its version bytes, serial number, limits and ports per module, the
//! state it starts in, its baud rate, and the tags of its scenario at their rates.

#[path = "common/child.rs"]
mod child;

use std::path::Path;
use std::process::Output;
use std::time::Duration;

use child::{spawn, terminate, Guard, Lines, BIN};
use serde_json::Value;

const SHIPPED_CONFIG: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/config/m6e-track.toml");

fn run(args: &[&str]) -> Output {
    std::process::Command::new(BIN)
        .args(args)
        .output()
        .expect("the binary runs")
}

fn stdout(o: &Output) -> String {
    String::from_utf8(o.stdout.clone()).unwrap()
}

/// The fake reader at `dir/m6e` with `flags`, once its pty is there.
fn fake(dir: &Path, flags: &[&str]) -> Guard {
    let link = dir.join("m6e");
    let mut args = vec!["fake-reader", "--link", link.to_str().unwrap()];
    args.extend_from_slice(flags);
    let mut child = spawn(&args);
    let mut lines = Lines::of(&mut child);
    lines.next_matching("the pty's path", Duration::from_secs(10), |_| true);
    Guard(Some(child))
}

fn stop(mut g: Guard) {
    assert!(terminate(g.child()).success());
    g.0 = None;
}

#[test]
fn ports_prints_a_well_formed_list() {
    // A pseudo-terminal is not a listed port, so the list may well be empty here.
    let o = run(&["ports", "--all", "--json"]);
    assert!(o.status.success());
    let v: Value = serde_json::from_str(&stdout(&o)).unwrap();
    let ports = v.as_array().expect("an array");
    for p in ports {
        assert!(p["path"].as_str().unwrap().starts_with("/dev/"), "{p}");
        assert!(["usb", "pci", "bluetooth", "unknown"].contains(&p["kind"].as_str().unwrap()));
    }
    // USB first.
    let kinds: Vec<bool> = ports.iter().map(|p| p["kind"] == "usb").collect();
    assert!(kinds.windows(2).all(|w| w[0] >= w[1]), "{v}");
    // Without --all, no built-in UART; the text has one line per port, each starting with it.
    let o = run(&["ports"]);
    assert!(o.status.success());
    let text = stdout(&o);
    let listed: Vec<&str> = ports
        .iter()
        .map(|p| p["path"].as_str().unwrap())
        .filter(|p| !p.starts_with("/dev/ttyS"))
        .collect();
    let lines: Vec<&str> = text.lines().collect();
    assert_eq!(lines.len(), listed.len(), "{text}");
    for (line, path) in lines.iter().zip(&listed) {
        assert!(line.starts_with(path), "{line}");
    }
    if text.is_empty() {
        assert!(String::from_utf8_lossy(&o.stderr).contains("no serial ports found"));
    }
}

fn info(dir: &Path) -> Value {
    let o = run(&[
        "info",
        "--port",
        dir.join("m6e").to_str().unwrap(),
        "--json",
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    serde_json::from_str(&stdout(&o)).unwrap()
}

#[test]
fn info_tells_the_fake_modules_known_answers() {
    let dir = tempfile::tempdir().unwrap();
    let f = fake(dir.path(), &[]);
    let v = info(dir.path());
    assert_eq!(v["model"], "M6e");
    assert_eq!(v["hardware"], "18.00.00.01");
    assert_eq!(v["firmware"], "01.21.01.19");
    assert_eq!(v["firmware_date"], "2017-05-12");
    assert_eq!(v["serial_number"], "FAKE0000M6E00001");
    assert_eq!(v["region"], "none");
    assert_eq!(
        (v["min_power_dbm"].as_f64(), v["max_power_dbm"].as_f64()),
        (Some(0.0), Some(31.5))
    );
    assert_eq!(v["antenna_ports"], 4);
    assert_eq!(v["antennas_detected"], serde_json::json!([1, 2, 3, 4]));
    assert_eq!(v["reports_phase"], true);
    assert_eq!(
        (v["baud"].as_u64(), &v["was_streaming"]),
        (Some(115_200), &Value::Bool(false))
    );
    // The text form says the same to a person.
    let o = run(&["info", "--port", dir.path().join("m6e").to_str().unwrap()]);
    let text = stdout(&o);
    assert!(
        text.contains("model        M6e (hardware 18.00.00.01)"),
        "{text}"
    );
    assert!(text.contains("read power   23.00 dBm now, the module allows 0.00..=31.50 dBm"));
    stop(f);

    // A Nano at 9600 baud, left in its bootloader: found, booted, told as it is.
    let f = fake(
        dir.path(),
        &[
            "--module",
            "nano",
            "--baud",
            "9600",
            "--start",
            "bootloader",
        ],
    );
    let v = info(dir.path());
    assert_eq!(v["model"], "M6e Nano");
    assert_eq!(v["firmware"], "01.07.01.02");
    assert_eq!(
        (v["max_power_dbm"].as_f64(), &v["antenna_ports"]),
        (Some(27.0), &Value::from(1))
    );
    assert_eq!(
        (&v["reports_phase"], v["baud"].as_u64()),
        (&Value::Bool(false), Some(9600))
    );
    assert_eq!(v["booted_firmware"], true);
    stop(f);

    // Left streaming at 57600 baud by an earlier host (in EU3): garbage at the host's first
    // rates, then found, stopped, and the region is told.
    let f = fake(dir.path(), &["--start", "streaming", "--baud", "57600"]);
    let v = info(dir.path());
    assert_eq!(
        (&v["was_streaming"], &v["region"]),
        (&Value::Bool(true), &Value::from("EU3"))
    );
    assert_eq!(v["baud"], 57_600);
    stop(f);

    // Nothing at the port: exit 1 and the reason.
    let o = run(&["info", "--port", dir.path().join("m6e").to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&o.stderr).contains("cannot open"));
}

#[test]
fn tags_lists_the_fields_tags_and_prints_a_pair_for_the_configuration() {
    let dir = tempfile::tempdir().unwrap();
    let port = dir.path().join("m6e");
    let port = port.to_str().unwrap();
    // No region: refused before anything is opened (it would transmit).
    let o = run(&["tags", "--port", port]);
    assert_eq!(o.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&o.stderr).contains("a region is required"));

    let f = fake(dir.path(), &["--rate", "80"]);
    let o = run(&[
        "tags",
        "--port",
        port,
        "--region",
        "EU3",
        "--seconds",
        "1.5",
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let text = stdout(&o);
    let rows: Vec<Vec<&str>> = text
        .lines()
        .skip(1)
        .map(|l| l.split_whitespace().collect())
        .collect();
    let epcs: Vec<&str> = rows.iter().map(|r| r[0]).collect();
    // Strongest first: the probe (near the antenna), its target, the two strays.
    assert_eq!(
        epcs,
        [
            "E28011700000020A0B0C0D01",
            "E28011700000020A0B0C0D02",
            "E2801170000002FF00000011",
            "E2801170000002FF00000012"
        ],
        "{text}"
    );
    let count = |i: usize| rows[i][1].parse::<f64>().unwrap();
    // The fake shares each cycle's slots 80 : 25 : 10 : 10.
    assert!((count(0) / count(1) - 3.2).abs() < 0.3, "{text}");
    assert!(rows.iter().all(|r| r[5] == "1" && r[6] == "yes"), "{text}");

    // --toml: a [[pair]] that a configuration takes as it is (here after a [reader] section);
    // the shipped configuration names the port and has a pair already (so this one is pair1).
    let o = run(&[
        "tags",
        "--config",
        SHIPPED_CONFIG,
        "--port",
        port,
        "--seconds",
        "1",
        "--toml",
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let snippet = stdout(&o);
    let v: toml::Value = toml::from_str(&snippet).unwrap();
    assert_eq!(v["pair"][0]["name"].as_str(), Some("pair1"), "{snippet}");
    assert_eq!(
        v["pair"][0]["probe_epc"].as_str(),
        Some("E28011700000020A0B0C0D01")
    );
    assert_eq!(
        v["pair"][0]["target_epc"].as_str(),
        Some("E28011700000020A0B0C0D02")
    );
    let cfg = dir.path().join("with-pair.toml");
    std::fs::write(&cfg, format!("[reader]\nregion = \"EU3\"\n\n{snippet}")).unwrap();
    let o = run(&["--config", cfg.to_str().unwrap(), "--check-config"]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    stop(f);
}

#[test]
fn completions_and_the_manual_page_come_from_the_command_line() {
    let o = run(&["completions", "bash"]);
    assert!(o.status.success());
    let bash = stdout(&o);
    assert!(bash.contains("complete -F _m6e__track"), "{bash}");
    for sub in [
        "fake-reader",
        "ports",
        "info",
        "tags",
        "calibrate",
        "--port",
    ] {
        assert!(bash.contains(sub), "no {sub} in the bash completions");
    }
    let o = run(&["completions", "zsh"]);
    assert!(o.status.success() && stdout(&o).starts_with("#compdef m6e-track"));
    assert_eq!(run(&["completions", "tcsh"]).status.code(), Some(2));
    let o = run(&["man"]);
    assert!(o.status.success());
    let man = stdout(&o);
    assert!(man.contains(".TH m6e-track 1"), "{man}");
    assert!(man.contains("fake\\-reader") && man.contains("\\-\\-port"));
}

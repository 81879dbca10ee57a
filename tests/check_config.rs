//! `--check-config`: exit 0 for a valid file, 2 with `file:line: ...` on stderr for a bad one.

use assert_cmd::Command;

fn m6e() -> Command {
    Command::cargo_bin("m6e-track").unwrap()
}

#[test]
fn shipped_configuration_checks_valid() {
    let shipped = concat!(env!("CARGO_MANIFEST_DIR"), "/config/m6e-track.toml");
    let out = m6e()
        .args(["--check-config", "--config", shipped])
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(0), "{out:?}");
    assert!(String::from_utf8_lossy(&out.stdout).contains("configuration is valid"));
}

#[test]
fn bad_configuration_exits_2_naming_file_and_line() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("bad.toml");
    std::fs::write(&path, "[reader]\nregion = \"EU3\"\npower_dbm = 45.0\n").unwrap();
    let out = m6e()
        .args(["--check-config", "--config"])
        .arg(&path)
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2));
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(
        stderr.contains(&format!("{}:3:", path.display())) && stderr.contains("power_dbm"),
        "{stderr}"
    );
}

#[test]
fn live_check_requires_a_region_but_replay_does_not() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("noregion.toml");
    std::fs::write(&path, "[serial]\nbaud = 115200\n").unwrap();
    let out = m6e()
        .args(["--check-config", "--config"])
        .arg(&path)
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("reader.region"));
    let out = m6e()
        .args(["--check-config", "--replay", "/nonexistent.bin", "--config"])
        .arg(&path)
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(0), "{out:?}");
}

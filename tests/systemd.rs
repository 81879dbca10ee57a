//! The systemd units and the systemd integration, without systemd as PID 1:
//! - the units pass `systemd-analyze verify` (with `ExecStart=` pointing at the built binary) with
//!   no output at all, and the service's `systemd-analyze security` exposure is <= 1.5;
//! - the service sends stdout (the estimates) to null and stderr (the log) to the journal;
//! - socket activation by name with `systemd-socket-activate`, and `READY=1` to a fake
//!   `NOTIFY_SOCKET` the test owns (the child is this test binary, re-run).
//!
//! Where a systemd tool is absent the test says so and skips; `.ci/run` installs systemd.

use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

const UNITS: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/systemd");

fn tool(name: &str) -> Option<PathBuf> {
    std::env::var_os("PATH")?
        .to_str()?
        .split(':')
        .map(|d| Path::new(d).join(name))
        .find(|p| p.is_file())
}

fn skip(what: &str) {
    eprintln!("SKIPPED: {what} is not installed (.ci/run installs systemd)");
}

/// The service and socket units in a temporary directory, `ExecStart=` on the built binary.
fn units_copy() -> tempfile::TempDir {
    let dir = tempfile::tempdir().unwrap();
    let service = std::fs::read_to_string(format!("{UNITS}/m6e-track.service")).unwrap();
    assert!(service.contains("ExecStart=/usr/bin/m6e-track "));
    let service = service.replace(
        "ExecStart=/usr/bin/m6e-track ",
        &format!("ExecStart={} ", env!("CARGO_BIN_EXE_m6e-track")),
    );
    std::fs::write(dir.path().join("m6e-track.service"), service).unwrap();
    std::fs::copy(
        format!("{UNITS}/m6e-track.socket"),
        dir.path().join("m6e-track.socket"),
    )
    .unwrap();
    dir
}

#[test]
fn units_pass_systemd_analyze_verify_silently() {
    let Some(analyze) = tool("systemd-analyze") else {
        return skip("systemd-analyze");
    };
    let dir = units_copy();
    let out = Command::new(analyze)
        .current_dir(dir.path())
        .args([
            "verify",
            "--man=no",
            "./m6e-track.socket",
            "./m6e-track.service",
        ])
        .output()
        .unwrap();
    // verify exits 0 on warnings: any output at all is a failure.
    assert!(
        out.status.success() && out.stdout.is_empty() && out.stderr.is_empty(),
        "systemd-analyze verify: {}\n{}{}",
        out.status,
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
}

#[test]
fn service_hardening_exposure_is_at_most_1_5() {
    let Some(analyze) = tool("systemd-analyze") else {
        return skip("systemd-analyze");
    };
    let dir = units_copy();
    let out = Command::new(analyze)
        .current_dir(dir.path())
        .args(["security", "--offline=yes", "./m6e-track.service"])
        .output()
        .unwrap();
    let text = String::from_utf8_lossy(&out.stdout);
    let line = text
        .lines()
        .find(|l| l.contains("Overall exposure level"))
        .unwrap_or_else(|| panic!("no exposure level in:\n{text}"));
    let score: f64 = line
        .split(':')
        .nth(1)
        .and_then(|s| s.split_whitespace().next())
        .and_then(|s| s.parse().ok())
        .unwrap_or_else(|| panic!("cannot read the score in {line:?}"));
    eprintln!("systemd-analyze security --offline=yes: {}", line.trim());
    assert!(score <= 1.5, "{line}");
}

#[test]
fn sysusers_file_creates_the_user() {
    let Some(sysusers) = tool("systemd-sysusers") else {
        return skip("systemd-sysusers");
    };
    let root = tempfile::tempdir().unwrap();
    std::fs::create_dir(root.path().join("etc")).unwrap();
    std::fs::write(root.path().join("etc/group"), "dialout:x:20:\n").unwrap();
    let out = Command::new(sysusers)
        .arg(format!("--root={}", root.path().display()))
        .arg("--dry-run")
        .arg(format!("{UNITS}/m6e-track.sysusers.conf"))
        .output()
        .unwrap();
    let text =
        String::from_utf8_lossy(&out.stdout).into_owned() + &String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{text}");
    assert!(text.contains("Creating user 'm6e-track'"), "{text}");
    assert!(
        !text.contains("dialout' with"),
        "dialout is used, not created: {text}"
    );
}

/// The value a unit file gives `key` (its last assignment, as systemd reads it), comments skipped.
fn unit_setting<'a>(unit: &'a str, key: &str) -> Option<&'a str> {
    unit.lines()
        .rev()
        .map(str::trim)
        .filter(|l| !l.starts_with('#') && !l.starts_with(';'))
        .filter_map(|l| l.split_once('='))
        .find(|(k, _)| k.trim() == key)
        .map(|(_, v)| v.trim())
}

/// Under the service the estimates go to socket clients only: stdout (a DIST line per read) must
/// not fill the journal, while stderr (the log) must still reach it. systemd's default for
/// StandardError= is to follow StandardOutput=, so both are checked.
#[test]
fn service_keeps_the_estimates_out_of_the_journal_and_the_log_in_it() {
    let service = std::fs::read_to_string(format!("{UNITS}/m6e-track.service")).unwrap();
    assert_eq!(unit_setting(&service, "StandardOutput"), Some("null"));
    assert_eq!(unit_setting(&service, "StandardError"), Some("journal"));
    assert_eq!(unit_setting("A=1\n# A=2\nA = 3\n", "A"), Some("3"));
}

const CHILD: &str = "M6E_TRACK_TEST_ACTIVATION_CHILD";

/// Run twice: as the test (parent), and by `systemd-socket-activate` as the service (child).
#[test]
fn socket_activation_by_name_and_ready_notification() {
    if std::env::var_os(CHILD).is_some() {
        return activated_child();
    }
    let Some(activate) = tool("systemd-socket-activate") else {
        return skip("systemd-socket-activate");
    };
    let dir = tempfile::tempdir().unwrap();
    let sock = dir.path().join("m6e.sock");
    let notify_path = dir.path().join("notify");
    let notify = std::os::unix::net::UnixDatagram::bind(&notify_path).unwrap();
    notify
        .set_read_timeout(Some(Duration::from_secs(20)))
        .unwrap();
    let mut child = Command::new(activate)
        .arg("-l")
        .arg(&sock)
        .arg("--fdname=m6e-track")
        .arg(format!("-E{CHILD}=1"))
        .arg(format!("-ENOTIFY_SOCKET={}", notify_path.display()))
        .arg(std::env::current_exe().unwrap())
        .args([
            "--exact",
            "socket_activation_by_name_and_ready_notification",
            "--nocapture",
            "--test-threads=1",
        ])
        .stdout(Stdio::null())
        .spawn()
        .unwrap();
    // systemd-socket-activate binds the socket, then starts the child at the first connection.
    let start = Instant::now();
    let stream = loop {
        match std::os::unix::net::UnixStream::connect(&sock) {
            Ok(s) => break s,
            Err(_) if start.elapsed() < Duration::from_secs(20) => {
                std::thread::sleep(Duration::from_millis(20))
            }
            Err(e) => panic!("{}: {e}", sock.display()),
        }
    };
    stream
        .set_read_timeout(Some(Duration::from_secs(20)))
        .unwrap();
    use std::io::BufRead;
    let mut lines = std::io::BufReader::new(stream).lines();
    let banner = lines.next().expect("banner").unwrap();
    assert!(banner.starts_with(r#"{"class":"VERSION""#), "{banner}");
    let status = lines.next().expect("STATUS").unwrap();
    assert!(
        status.contains(r#""message":"activated by name""#),
        "{status}"
    );
    let mut buf = [0u8; 64];
    let n = notify
        .recv(&mut buf)
        .expect("READY=1 on the fake NOTIFY_SOCKET");
    assert_eq!(buf[..n].trim_ascii_end(), b"READY=1");
    assert!(
        child.wait().unwrap().success(),
        "the activated child failed"
    );
}

/// The service side: take the listener named m6e-track, notify READY=1, serve one client.
fn activated_child() {
    let rt = tokio::runtime::Runtime::new().unwrap();
    rt.block_on(async {
        let server = m6e_track::output::Server::from_systemd(
            m6e_track::output::socket::FD_NAME,
            Default::default(),
        )
        .expect("activation environment")
        .expect("socket-activated");
        m6e_track::systemd::Notifier::from_env().ready().unwrap();
        let start = Instant::now();
        while server.clients() == 0 {
            assert!(start.elapsed() < Duration::from_secs(20), "no client came");
            tokio::time::sleep(Duration::from_millis(10)).await;
        }
        // The client is subscribed once counted (subscription comes first).
        server.publish(&m6e_track::output::Object::Status(
            m6e_track::output::objects::Status {
                t: 0.0,
                code: 0,
                name: "test".into(),
                message: "activated by name".into(),
            },
        ));
        tokio::time::sleep(Duration::from_millis(300)).await;
        server.shutdown().await;
    });
}

/// The MQTT bridge's unit (README "Many readers"): it verifies silently beside the daemon's
/// units, is as hardened as the daemon's but for the network, runs after the socket in the
/// socket's group, and does not loop on a refused configuration.
#[test]
fn mqtt_bridge_unit_verifies_and_is_hardened() {
    let unit = std::fs::read_to_string(format!("{UNITS}/m6e-track-mqtt.service")).unwrap();
    assert!(unit_setting(&unit, "After").is_some_and(|a| a.contains("m6e-track.socket")));
    assert_eq!(
        unit_setting(&unit, "SupplementaryGroups"),
        Some("m6e-track")
    );
    assert_eq!(unit_setting(&unit, "RestartPreventExitStatus"), Some("2"));
    assert!(unit_setting(&unit, "ExecStart").is_some_and(|e| e.contains(" mqtt ")));
    let Some(analyze) = tool("systemd-analyze") else {
        return skip("systemd-analyze");
    };
    let dir = units_copy();
    assert!(unit.contains("ExecStart=/usr/bin/m6e-track "));
    let unit = unit.replace(
        "ExecStart=/usr/bin/m6e-track ",
        &format!("ExecStart={} ", env!("CARGO_BIN_EXE_m6e-track")),
    );
    std::fs::write(dir.path().join("m6e-track-mqtt.service"), unit).unwrap();
    let out = Command::new(&analyze)
        .current_dir(dir.path())
        .args([
            "verify",
            "--man=no",
            "./m6e-track.socket",
            "./m6e-track.service",
            "./m6e-track-mqtt.service",
        ])
        .output()
        .unwrap();
    assert!(
        out.status.success() && out.stdout.is_empty() && out.stderr.is_empty(),
        "systemd-analyze verify: {}\n{}{}",
        out.status,
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    let out = Command::new(&analyze)
        .current_dir(dir.path())
        .args(["security", "--offline=yes", "./m6e-track-mqtt.service"])
        .output()
        .unwrap();
    let text = String::from_utf8_lossy(&out.stdout);
    let line = text
        .lines()
        .find(|l| l.contains("Overall exposure level"))
        .unwrap_or_else(|| panic!("no exposure level in:\n{text}"));
    let score: f64 = line
        .split(':')
        .nth(1)
        .and_then(|s| s.split_whitespace().next())
        .and_then(|s| s.parse().ok())
        .unwrap_or_else(|| panic!("cannot read the score in {line:?}"));
    // The network alone costs about 1 point of exposure.
    assert!(score <= 1.5, "{line}");
}

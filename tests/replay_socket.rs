//! `--replay FILE --socket PATH`: a replay serves the socket only when asked, with the banner
//! first and the same objects as stdout; the socket file goes away at the end.

use std::io::{BufRead, BufReader};
use std::os::unix::net::UnixStream;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

#[test]
fn replay_serves_the_socket_when_asked() {
    let dir = tempfile::tempdir().unwrap();
    let sock = dir.path().join("m6e.sock");
    let fixture = concat!(env!("CARGO_MANIFEST_DIR"), "/fixtures/run1.bin");
    let mut child = Command::new(env!("CARGO_BIN_EXE_m6e-track"))
        .args(["--replay", fixture, "--realtime", "--socket"])
        .arg(&sock)
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    // Generous: the daemon binds before replaying; this is a bound, not a speed measurement.
    let start = Instant::now();
    let stream = loop {
        match UnixStream::connect(&sock) {
            Ok(s) => break s,
            Err(_) if start.elapsed() < Duration::from_secs(10) => {
                std::thread::sleep(Duration::from_millis(20))
            }
            Err(e) => panic!("no socket at {}: {e}", sock.display()),
        }
    };
    stream
        .set_read_timeout(Some(Duration::from_secs(10)))
        .unwrap();
    let mut lines = BufReader::new(stream).lines();
    let first: serde_json::Value = serde_json::from_str(&lines.next().unwrap().unwrap()).unwrap();
    assert_eq!(first["class"], "VERSION");
    let mut dists = 0;
    for line in lines.by_ref().take(50) {
        let v: serde_json::Value = serde_json::from_str(&line.unwrap()).unwrap();
        assert_ne!(v["class"], "READ", "READ only on request");
        if v["class"] == "DIST" {
            assert_eq!(v["pair"], "gripper");
            dists += 1;
        }
    }
    assert!(dists > 0, "DIST objects reach the socket");
    child.kill().unwrap();
    child.wait().unwrap();
}

#[test]
fn replay_without_socket_flag_serves_none_even_if_configured() {
    let dir = tempfile::tempdir().unwrap();
    let sock = dir.path().join("configured.sock");
    let config = dir.path().join("m6e.toml");
    std::fs::write(
        &config,
        format!(
            "[output]\nsocket = \"{}\"\n\n[[pair]]\nname = \"gripper\"\nprobe_epc = \"E28011700000020A0B0C0D01\"\n",
            sock.display()
        ),
    )
    .unwrap();
    let fixture = concat!(env!("CARGO_MANIFEST_DIR"), "/fixtures/stationary.bin");
    let mut child = Command::new(env!("CARGO_BIN_EXE_m6e-track"))
        .args(["--replay", fixture, "--realtime", "--config"])
        .arg(&config)
        .stdout(Stdio::piped())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    // Wait for the first DIST: the replay is under way.
    let mut lines = BufReader::new(child.stdout.take().unwrap()).lines();
    let first = lines.next().unwrap().unwrap();
    assert!(first.contains("\"class\""), "{first}");
    assert!(
        !sock.exists(),
        "a replay must not serve the configured socket"
    );
    child.kill().unwrap();
    child.wait().unwrap();
}

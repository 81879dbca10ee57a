//! `m6e-track fake-reader` and the daemon, both the real binary, as the README's "Try it live"
//! runs them: the fake prints its pty and links it; the daemon with the shipped configuration
//! and `--port` attaches (`DEVICE` true), estimates (`DIST` on the socket), sees the fake go
//! (`DEVICE` false with a reason, on stdout and in `?DEVICES;`), and attaches again within
//! 3 s of the fake's restart.

#[path = "common/child.rs"]
mod child;

use std::io::{BufRead, BufReader, Write};
use std::os::unix::net::UnixStream;
use std::path::Path;
use std::time::{Duration, Instant};

use child::{spawn, terminate, Guard, Lines};
use serde_json::Value;

const SHIPPED_CONFIG: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/config/m6e-track.toml");

/// The fake reader at `link`, once it has printed its pty's path (returned).
fn start_fake(link: &Path, extra: &[&str]) -> (Guard, String) {
    let mut args = vec!["fake-reader", "--link", link.to_str().unwrap()];
    args.extend_from_slice(extra);
    let mut fake = spawn(&args);
    let mut lines = Lines::of(&mut fake);
    let pty = lines.next_matching("the pty's path", Duration::from_secs(10), |_| true);
    assert!(pty.starts_with("/dev/pts/"), "first line: {pty}");
    assert_eq!(
        std::fs::read_link(link).unwrap().to_str().unwrap(),
        pty,
        "the link points at the pty"
    );
    (Guard(Some(fake)), pty)
}

fn json(line: &str) -> Value {
    serde_json::from_str(line).unwrap_or_else(|e| panic!("{line}: {e}"))
}

fn is_device(line: &str, activated: bool) -> bool {
    let v = json(line);
    v["class"] == "DEVICE" && v["activated"] == activated
}

/// Connects to the daemon's socket (it may still be coming up).
fn connect(path: &Path) -> UnixStream {
    let until = Instant::now() + Duration::from_secs(10);
    loop {
        match UnixStream::connect(path) {
            Ok(s) => {
                s.set_read_timeout(Some(Duration::from_secs(10))).unwrap();
                return s;
            }
            Err(e) if Instant::now() > until => panic!("{}: {e}", path.display()),
            Err(_) => std::thread::sleep(Duration::from_millis(50)),
        }
    }
}

/// The next line on the socket whose class is `class`.
fn next_of_class(r: &mut BufReader<UnixStream>, class: &str) -> Value {
    for _ in 0..10_000 {
        let mut line = String::new();
        assert!(r.read_line(&mut line).unwrap() > 0, "the socket closed");
        let v = json(&line);
        if v["class"] == class {
            return v;
        }
    }
    panic!("no {class} on the socket");
}

#[test]
fn the_daemon_attaches_to_the_fake_reader_loses_it_and_attaches_again() {
    let dir = tempfile::tempdir().unwrap();
    let link = dir.path().join("m6e");
    let sock = dir.path().join("m6e.sock");
    let (mut fake, _) = start_fake(&link, &[]);
    let mut daemon = Guard(Some(spawn(&[
        "--config",
        SHIPPED_CONFIG,
        "--port",
        link.to_str().unwrap(),
        "--socket",
        sock.to_str().unwrap(),
    ])));
    let mut out = Lines::of(daemon.child());
    let attached = out.next_matching("DEVICE true", Duration::from_secs(15), |l| {
        is_device(l, true)
    });
    let attached = json(&attached);
    assert_eq!(attached["path"], link.to_str().unwrap());
    assert_eq!(attached["model"], "M6e");
    assert_eq!(attached["firmware"], "01.21.01.19");

    // The shipped configuration's pair is the fake's probe: its estimates reach the socket.
    let mut socket = BufReader::new(connect(&sock));
    let dist = next_of_class(&mut socket, "DIST");
    assert_eq!(dist["pair"], "gripper");
    let d = dist["d"].as_f64().unwrap();
    assert!((0.0..1.0).contains(&d), "{dist}");

    // The fake goes: the stream is lost, then the port is missing.
    assert!(terminate(fake.child()).success());
    fake.0 = None;
    let lost = json(
        &out.next_matching("DEVICE false", Duration::from_secs(10), |l| {
            is_device(l, false)
        }),
    );
    assert!(!lost["reason"].as_str().unwrap().is_empty(), "{lost}");
    let missing = json(&out.next_matching(
        "DEVICE false for the missing port",
        Duration::from_secs(10),
        |l| is_device(l, false) && l.contains("cannot open"),
    ));
    assert_eq!(missing["path"], link.to_str().unwrap());
    assert!(
        missing["reason"]
            .as_str()
            .unwrap()
            .contains("No such file or directory"),
        "{missing}"
    );
    // A client asking meanwhile hears the same.
    let mut ask = connect(&sock);
    ask.write_all(b"?DEVICES;\n").unwrap();
    let devices = next_of_class(&mut BufReader::new(ask), "DEVICES");
    assert_eq!(devices["devices"][0]["activated"], false, "{devices}");
    assert_eq!(devices["devices"][0]["reason"], missing["reason"]);

    // Two seconds of retries later, still one DEVICE for the missing port (once per change of
    // reason, not per retry); then the fake is back and so is the reader.
    std::thread::sleep(Duration::from_secs(2));
    let (_fake, _) = start_fake(&link, &[]);
    let back = Instant::now();
    out.next_matching("DEVICE true again", Duration::from_secs(3), |l| {
        is_device(l, true)
    });
    assert!(back.elapsed() <= Duration::from_secs(3));
    let missing_lines = out
        .seen
        .iter()
        .filter(|l| is_device(l, false) && l.contains("cannot open"))
        .count();
    assert_eq!(missing_lines, 1, "{:#?}", out.seen);
    assert!(terminate(daemon.child()).success());
    daemon.0 = None;
}

//! Hardening (issue 28), on the real binary: inputs bounded before they are read (capture
//! header, configuration files), value ranges and totals refused by `--check-config` with
//! file:line, a replay that stops cleanly on a signal or a closed stdout, a stderr that cannot
//! be written, `--realtime` waits capped, the socket's admission limits, its mode while it is
//! bound, `READ` on request in a replay, exit status 2 for refused paths, and `--record`
//! refusing to overwrite or to follow a symlink.

use std::io::{BufRead, BufReader, Read, Write};
use std::os::unix::fs::PermissionsExt;
use std::os::unix::net::UnixStream;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Output, Stdio};
use std::time::{Duration, Instant};

const BIN: &str = env!("CARGO_BIN_EXE_m6e-track");
const RUN1: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/fixtures/run1.bin");
const PROBE: &str = "E28011700000020A0B0C0D01";

/// The binary, stdout and stderr piped unless the test says otherwise.
fn m6e() -> Command {
    let mut c = Command::new(BIN);
    c.env("M6E_TRACK_LOG", "info")
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped());
    c
}

/// Runs to the end, killed after `limit` (a bound for a hang, not a speed measurement).
fn run_bounded(cmd: &mut Command, limit: Duration) -> Output {
    let mut child = cmd.spawn().unwrap();
    let drain = |r: Option<Box<dyn Read + Send>>| {
        std::thread::spawn(move || {
            let mut v = Vec::new();
            if let Some(mut r) = r {
                let _ = r.read_to_end(&mut v);
            }
            v
        })
    };
    let out = drain(child.stdout.take().map(|s| Box::new(s) as _));
    let err = drain(child.stderr.take().map(|s| Box::new(s) as _));
    let start = Instant::now();
    let status = loop {
        if let Some(s) = child.try_wait().unwrap() {
            break s;
        }
        if start.elapsed() > limit {
            child.kill().unwrap();
            panic!("still running after {limit:?}: {cmd:?}");
        }
        std::thread::sleep(Duration::from_millis(20));
    };
    Output {
        status,
        stdout: out.join().unwrap(),
        stderr: err.join().unwrap(),
    }
}

fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

/// A capture with `header` and records `(t_us, dir, bytes)`.
fn capture(path: &Path, header: &str, records: &[(u64, u8, &[u8])]) {
    let mut b = b"M6ECAP01".to_vec();
    b.extend_from_slice(&(header.len() as u32).to_le_bytes());
    b.extend_from_slice(header.as_bytes());
    for (t, d, bytes) in records {
        b.extend_from_slice(&t.to_le_bytes());
        b.push(*d);
        b.extend_from_slice(&(bytes.len() as u16).to_le_bytes());
        b.extend_from_slice(bytes);
    }
    std::fs::write(path, b).unwrap();
}

fn wait_for(what: &str, limit: Duration, mut f: impl FnMut() -> bool) {
    let start = Instant::now();
    while !f() {
        assert!(start.elapsed() < limit, "timed out waiting for {what}");
        std::thread::sleep(Duration::from_millis(10));
    }
}

fn connect(sock: &Path) -> BufReader<UnixStream> {
    let mut s = None;
    wait_for("the socket", Duration::from_secs(10), || {
        s = UnixStream::connect(sock).ok();
        s.is_some()
    });
    let s = s.unwrap();
    s.set_read_timeout(Some(Duration::from_secs(10))).unwrap();
    BufReader::new(s)
}

fn line(r: &mut BufReader<UnixStream>) -> serde_json::Value {
    let mut l = String::new();
    r.read_line(&mut l).unwrap();
    serde_json::from_str(&l).unwrap_or_else(|e| panic!("{e}: {l:?}"))
}

fn signal(child: &Child, sig: i32) {
    // SAFETY: kill(2) on our own child's pid.
    assert_eq!(unsafe { libc::kill(child.id() as i32, sig) }, 0);
}

fn replay_with_socket(dir: &Path, extra: &[&str]) -> (Child, PathBuf) {
    let sock = dir.join("m6e.sock");
    let child = m6e()
        .args(["--replay", RUN1, "--realtime", "--socket"])
        .arg(&sock)
        .args(extra)
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    (child, sock)
}

#[test]
fn a_huge_capture_header_is_refused_before_it_is_read() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("huge.bin");
    let mut b = b"M6ECAP01".to_vec();
    b.extend_from_slice(&u32::MAX.to_le_bytes());
    b.extend_from_slice(&[0; 4096]);
    std::fs::write(&path, &b).unwrap();
    for args in [vec!["--replay"], vec!["--check-config", "--replay"]] {
        let o = run_bounded(m6e().args(&args).arg(&path), Duration::from_secs(10));
        assert_eq!(o.status.code(), Some(1), "{args:?}: {}", stderr(&o));
        assert!(
            stderr(&o).contains("header_len is 4294967295 bytes, more than the 1048576"),
            "{}",
            stderr(&o)
        );
    }
    // From a pipe that never ends: refused at once all the same.
    let mut child = m6e()
        .args(["--replay", "/dev/stdin"])
        .stdin(Stdio::piped())
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let mut stdin = child.stdin.take().unwrap();
    let writer = std::thread::spawn(move || {
        let _ = stdin.write_all(&b);
        let zeros = [0u8; 65536];
        // Until the daemon has gone (EPIPE), at most 64 MiB.
        for _ in 0..1024 {
            if stdin.write_all(&zeros).is_err() {
                break;
            }
        }
    });
    let start = Instant::now();
    while child.try_wait().unwrap().is_none() {
        assert!(
            start.elapsed() < Duration::from_secs(10),
            "still reading the pipe"
        );
        std::thread::sleep(Duration::from_millis(20));
    }
    let o = child.wait_with_output().unwrap();
    writer.join().unwrap();
    assert_eq!(o.status.code(), Some(1), "{}", stderr(&o));
}

#[test]
fn only_regular_configuration_files_of_bounded_size_are_read() {
    let dir = tempfile::tempdir().unwrap();
    let fifo = dir.path().join("fifo");
    let fifo_c = std::ffi::CString::new(fifo.to_str().unwrap()).unwrap();
    // SAFETY: mkfifo(3) on a NUL-terminated path.
    assert_eq!(unsafe { libc::mkfifo(fifo_c.as_ptr(), 0o600) }, 0);
    let big = dir.path().join("big.toml");
    std::fs::write(&big, "# padding\n".repeat(110_000)).unwrap();
    for (path, expect) in [
        (
            Path::new("/dev/zero"),
            "is a device: a configuration must be a regular file",
        ),
        (
            fifo.as_path(),
            "is a FIFO: a configuration must be a regular file",
        ),
        (dir.path(), "is a directory"),
        (big.as_path(), "is 1100000 bytes, more than the 1048576"),
    ] {
        let o = run_bounded(
            m6e().arg("--config").arg(path).arg("--check-config"),
            Duration::from_secs(10),
        );
        assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
        assert!(stderr(&o).contains(expect), "{}", stderr(&o));
    }
}

/// The values, each refused at its line, in a file and in a capture header alike.
#[test]
fn check_config_refuses_what_the_runtime_would_with_file_and_line() {
    let dir = tempfile::tempdir().unwrap();
    let body = format!(
        "[reader]\nregion = \"EU3\"\nfrequencies_khz = [915000]\n\n[[pair]]\nname = \"a\"\n\
         probe_epc = \"{PROBE}\"\nstale_after_s = 1e-300\n[pair.model]\nd0_m = 1e308\n\
         [pair.filter]\nhypotheses = 4097\nsigma_rssi_db = 1e308\n"
    );
    let cfg = dir.path().join("bad.toml");
    std::fs::write(&cfg, &body).unwrap();
    let o = run_bounded(
        m6e().arg("--config").arg(&cfg).arg("--check-config"),
        Duration::from_secs(10),
    );
    assert_eq!(o.status.code(), Some(2));
    let err = stderr(&o);
    let f = cfg.display();
    for expect in [
        format!("{f}:3:20: reader.frequencies_khz[0]: 915000 kHz is not a channel of region EU3"),
        format!("{f}:8:17: pair[0].stale_after_s: expected 0.05..=3600 s, got 1e-300"),
        format!("{f}:10:8: pair[0].model.d0_m: expected 0.01..=30 m, got 1e308"),
        format!("{f}:12:14: pair[0].filter.hypotheses: expected at most 4096 hypotheses"),
        format!("{f}:13:17: pair[0].filter.sigma_rssi_db: expected 0.01..=30 dB, got 1e308"),
    ] {
        assert!(err.contains(&expect), "missing {expect:?} in:\n{err}");
    }

    // The same limit on pairs in a capture header, with the header's line.
    let pairs: String = (0..=256)
        .map(|i| format!("[[config.pair]]\nname = \"p{i}\"\nprobe_epc = \"{i:024X}\"\n"))
        .collect();
    let header = format!("started_unix_us = 0\n\n{pairs}");
    let cap = dir.path().join("many_pairs.bin");
    capture(&cap, &header, &[]);
    for args in [vec!["--check-config", "--replay"], vec!["--replay"]] {
        let o = run_bounded(m6e().args(&args).arg(&cap), Duration::from_secs(10));
        assert_eq!(o.status.code(), Some(2), "{args:?}: {}", stderr(&o));
        let want = format!(
            "{} (capture header):{}:1: pair[256]: at most 256 pairs, got 257",
            cap.display(),
            3 + 256 * 3
        );
        assert!(stderr(&o).contains(&want), "{want:?} in {}", stderr(&o));
    }
}

#[test]
fn an_unwritable_stderr_or_a_closed_pipe_is_no_panic() {
    let full = std::fs::OpenOptions::new()
        .write(true)
        .open("/dev/full")
        .unwrap();
    let o = run_bounded(
        m6e()
            .args(["--replay", RUN1])
            .stderr(Stdio::from(full))
            .stdout(Stdio::null()),
        Duration::from_secs(30),
    );
    assert_eq!(o.status.code(), Some(0), "stderr to /dev/full");

    // `--realtime | head -1`: the replay ends when its reader goes, not at the capture's end
    // 14 s later.
    let start = Instant::now();
    let mut child = m6e()
        .args(["--replay", RUN1, "--realtime"])
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let mut first = String::new();
    BufReader::new(child.stdout.take().unwrap())
        .read_line(&mut first)
        .unwrap();
    assert!(first.starts_with('{'), "{first}");
    // The pipe's reader is dropped here.
    let o = child.wait_with_output().unwrap();
    assert!(
        start.elapsed() < Duration::from_secs(8),
        "replayed on after stdout went: {:?}",
        start.elapsed()
    );
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    assert!(stderr(&o).contains("stopped before the end of the capture"));
}

#[test]
fn stopping_signals_end_a_replay_cleanly() {
    for sig in [libc::SIGTERM, libc::SIGINT, libc::SIGQUIT, libc::SIGHUP] {
        let dir = tempfile::tempdir().unwrap();
        let (child, sock) = replay_with_socket(dir.path(), &[]);
        let mut c = connect(&sock);
        assert_eq!(line(&mut c)["class"], "VERSION");
        signal(&child, sig);
        let o = child.wait_with_output().unwrap();
        let err = stderr(&o);
        assert_eq!(o.status.code(), Some(0), "signal {sig}: {err}");
        assert!(err.contains("replay stopped"), "{err}");
        assert!(err.contains("tracker: "), "no summary: {err}");
        assert!(!sock.exists(), "socket file left behind after signal {sig}");
    }
}

/// A `t_us` far ahead (here u64::MAX) is not waited for: logged and skipped.
#[test]
fn realtime_waits_are_capped() {
    let dir = tempfile::tempdir().unwrap();
    let cap = dir.path().join("jump.bin");
    capture(
        &cap,
        "started_unix_us = 0\n",
        &[(0, 0, &[0xFF]), (u64::MAX, 0, &[0xFF]), (5, 0, &[0xFF])],
    );
    let o = run_bounded(
        m6e().args(["--realtime", "--replay"]).arg(&cap),
        Duration::from_secs(10),
    );
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    let err = stderr(&o);
    assert!(err.contains("not waited for"), "{err}");
    assert!(err.contains("1 time jumps over 5 s skipped"), "{err}");
    assert!(err.contains("replay: 3 records"), "{err}");
}

#[test]
fn refused_paths_exit_2_in_a_replay_too() {
    let dir = tempfile::tempdir().unwrap();
    let missing = dir.path().join("nowhere").join("m6e.sock");
    let o = run_bounded(
        m6e().args(["--replay", RUN1, "--socket"]).arg(&missing),
        Duration::from_secs(10),
    );
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    assert!(
        stderr(&o).contains(&format!(
            "the socket's directory {} does not exist",
            missing.parent().unwrap().display()
        )),
        "{}",
        stderr(&o)
    );
    let link = dir.path().join("link.sock");
    std::os::unix::fs::symlink("/tmp/elsewhere.sock", &link).unwrap();
    let o = run_bounded(
        m6e().args(["--replay", RUN1, "--socket"]).arg(&link),
        Duration::from_secs(10),
    );
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    assert!(stderr(&o).contains("symbolic link"), "{}", stderr(&o));
}

#[test]
fn a_replay_sends_read_objects_to_a_client_that_asks() {
    let dir = tempfile::tempdir().unwrap();
    let (mut child, sock) = replay_with_socket(dir.path(), &[]);
    let mut c = connect(&sock);
    assert_eq!(line(&mut c)["class"], "VERSION");
    c.get_mut().write_all(b"?WATCH={\"reads\":true}\n").unwrap();
    let mut reads = 0;
    for _ in 0..400 {
        if line(&mut c)["class"] == "READ" {
            reads += 1;
            if reads == 3 {
                break;
            }
        }
    }
    assert_eq!(reads, 3, "READ objects in a replay without --reads");
    child.kill().unwrap();
    child.wait().unwrap();
}

#[test]
fn socket_clients_are_limited_in_all_and_per_account() {
    let dir = tempfile::tempdir().unwrap();
    for (limits, refusal) in [
        (
            "max_clients = 2\nmax_clients_per_uid = 2\n",
            "too many clients (at most 2)",
        ),
        (
            "max_clients = 8\nmax_clients_per_uid = 2\n",
            "at most 2 per account",
        ),
    ] {
        let cfg = dir.path().join("limits.toml");
        std::fs::write(
            &cfg,
            format!("[output]\n{limits}\n[[pair]]\nname = \"gripper\"\nprobe_epc = \"{PROBE}\"\n"),
        )
        .unwrap();
        let (mut child, sock) =
            replay_with_socket(dir.path(), &["--config", cfg.to_str().unwrap()]);
        let mut a = connect(&sock);
        let mut b = connect(&sock);
        assert_eq!(line(&mut a)["class"], "VERSION");
        assert_eq!(line(&mut b)["class"], "VERSION");
        // The third: one ERROR line, then closed.
        let mut c = connect(&sock);
        let e = line(&mut c);
        assert_eq!(e["class"], "ERROR", "{e}");
        assert!(e["message"].as_str().unwrap().contains(refusal), "{e}");
        let mut rest = String::new();
        assert_eq!(
            c.read_to_string(&mut rest).unwrap(),
            0,
            "closed after the ERROR"
        );
        // A place given back is taken again.
        drop(a);
        let mut served = false;
        wait_for("a place given back", Duration::from_secs(5), || {
            let mut d = connect(&sock);
            served = line(&mut d)["class"] == "VERSION";
            served
        });
        // The clients admitted still get the stream.
        assert!((0..200).any(|_| line(&mut b)["class"] == "DIST"));
        child.kill().unwrap();
        child.wait().unwrap();
        let _ = std::fs::remove_file(&sock);
    }
}

/// Under umask 000 the socket is never seen with a mode wider than 0660, and no temporary name
/// is left beside it.
#[test]
fn the_socket_is_never_visible_with_a_wider_mode() {
    use std::os::unix::process::CommandExt;
    let dir = tempfile::tempdir().unwrap();
    let sock = dir.path().join("m6e.sock");
    let mut cmd = m6e();
    cmd.args(["--replay", RUN1, "--realtime", "--socket"])
        .arg(&sock)
        .stdout(Stdio::null())
        .stderr(Stdio::null());
    // SAFETY: umask(2) only, between fork and exec.
    unsafe {
        cmd.pre_exec(|| {
            libc::umask(0);
            Ok(())
        });
    }
    let mut child = cmd.spawn().unwrap();
    let start = Instant::now();
    let mut seen = Vec::new();
    // Look as often as we can while it starts: every socket seen, under any name.
    while start.elapsed() < Duration::from_secs(10) && !sock.exists() {
        for e in walk(dir.path()) {
            if let Ok(m) = std::fs::symlink_metadata(&e) {
                use std::os::unix::fs::FileTypeExt;
                if m.file_type().is_socket() {
                    seen.push((e, m.permissions().mode() & 0o777));
                }
            }
        }
    }
    assert!(sock.exists());
    let mode = std::fs::metadata(&sock).unwrap().permissions().mode() & 0o777;
    assert_eq!(mode, 0o660);
    for (path, mode) in &seen {
        assert_eq!(
            *mode & !0o660,
            0,
            "{} seen with mode {mode:o}",
            path.display()
        );
    }
    // The private directory it was bound in goes right after the rename (the daemon removes it
    // a moment after the socket appears under its name).
    let names = || -> Vec<_> {
        std::fs::read_dir(dir.path())
            .unwrap()
            .map(|e| e.unwrap().file_name())
            .collect()
    };
    let until = Instant::now() + Duration::from_secs(5);
    while names().len() > 1 && Instant::now() < until {
        std::thread::sleep(Duration::from_millis(10));
    }
    assert_eq!(names(), vec![std::ffi::OsString::from("m6e.sock")]);
    child.kill().unwrap();
    child.wait().unwrap();
}

fn walk(dir: &Path) -> Vec<PathBuf> {
    let mut out = Vec::new();
    if let Ok(rd) = std::fs::read_dir(dir) {
        for e in rd.flatten() {
            let p = e.path();
            if p.is_dir() {
                out.extend(walk(&p));
            }
            out.push(p);
        }
    }
    out
}

/// `--record` onto an existing file or a symlink is refused with status 2 before anything
/// runs; `--force` overwrites a file but never writes through a symlink.
#[test]
fn record_refuses_an_existing_path_or_a_symlink() {
    let dir = tempfile::tempdir().unwrap();
    let cfg = dir.path().join("live.toml");
    std::fs::write(
        &cfg,
        format!(
            "[serial]\nport = \"{}\"\n[reader]\nregion = \"EU3\"\n",
            dir.path().join("no-such-tty").display()
        ),
    )
    .unwrap();
    let existing = dir.path().join("old.bin");
    std::fs::write(&existing, b"precious").unwrap();
    let target = dir.path().join("target");
    std::fs::write(&target, b"precious").unwrap();
    let link = dir.path().join("link.bin");
    std::os::unix::fs::symlink(&target, &link).unwrap();
    let live = |record: &Path, force: bool| {
        let mut c = m6e();
        c.arg("--config")
            .arg(&cfg)
            .arg("--no-socket")
            .arg("--record")
            .arg(record);
        if force {
            c.arg("--force");
        }
        c
    };
    for (path, force, expect) in [
        (&existing, false, "exists; refusing to overwrite it"),
        (&link, false, "exists; refusing to overwrite it"),
        (
            &link,
            true,
            "is a symbolic link; refusing to write through it",
        ),
    ] {
        let o = run_bounded(&mut live(path, force), Duration::from_secs(10));
        assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
        assert!(stderr(&o).contains(expect), "{}", stderr(&o));
    }
    assert_eq!(std::fs::read(&existing).unwrap(), b"precious");
    assert_eq!(std::fs::read(&target).unwrap(), b"precious");
    // --force on a regular file: the daemon starts recording (and waits for its reader).
    let mut child = live(&existing, true)
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    wait_for("the recording's header", Duration::from_secs(10), || {
        std::fs::read(&existing).unwrap().starts_with(b"M6ECAP01")
    });
    signal(&child, libc::SIGTERM);
    assert_eq!(child.wait().unwrap().code(), Some(0));
    let _ = child
        .stdout
        .take()
        .map(|mut s| s.read_to_end(&mut Vec::new()));
}

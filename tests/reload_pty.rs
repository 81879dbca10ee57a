//! SIGHUP in the live daemon (issue 28), on the real binary against the fake module on a pty:
//! an added pair takes effect, an unchanged one keeps its filter state (no fresh start: its
//! first state is announced once), a `[reader]` change is logged as needing a restart, the
//! recording goes on in `NAME.1.bin` whose header holds the new pairs, a bad configuration is
//! refused and the running one kept; SIGQUIT then stops it cleanly (exit 0, socket removed).
//! And outputs that fail live: a closed stdout is said once, an unwritable stderr is no panic.

use std::io::BufRead;
use std::os::fd::AsRawFd;
use std::path::Path;
use std::process::{Command, Stdio};
use std::sync::mpsc;
use std::time::{Duration, Instant};

use m6e_track::mercury::Epc;
use m6e_track::sim::fake_module::{FakeModule, FakeOptions};
use tokio_serial::{SerialPort, SerialStream};

const PROBE: &str = "E28011700000020A0B0C0D01";
const BIN: &str = env!("CARGO_BIN_EXE_m6e-track");

/// The fake module behind a pty, reachable at `link`.
fn plug(link: &Path) -> (tokio::task::JoinHandle<()>, SerialStream) {
    let (master, slave) = SerialStream::pair().expect("a pseudo-terminal");
    for fd in [master.as_raw_fd(), slave.as_raw_fd()] {
        // SAFETY: fcntl on descriptors we own; the daemon must not inherit them.
        assert_eq!(
            unsafe { libc::fcntl(fd, libc::F_SETFD, libc::FD_CLOEXEC) },
            0
        );
    }
    std::os::unix::fs::symlink(slave.name().unwrap(), link).unwrap();
    let mut fake = FakeModule::new(FakeOptions::stationary(PROBE.parse::<Epc>().unwrap(), 0.1));
    let task = tokio::spawn(async move {
        fake.serve(master, None).await;
    });
    (task, slave)
}

/// Lines of a child's stream, gathered on a thread.
struct Lines {
    rx: mpsc::Receiver<String>,
    seen: Vec<String>,
}

impl Lines {
    fn of(r: impl std::io::Read + Send + 'static) -> Lines {
        let (tx, rx) = mpsc::channel();
        std::thread::spawn(move || {
            for line in std::io::BufReader::new(r).lines() {
                let Ok(line) = line else { break };
                if tx.send(line).is_err() {
                    break;
                }
            }
        });
        Lines {
            rx,
            seen: Vec::new(),
        }
    }

    async fn until(&mut self, what: &str, f: impl Fn(&[String]) -> bool) {
        let start = Instant::now();
        while !f(&self.seen) {
            while let Ok(l) = self.rx.try_recv() {
                self.seen.push(l);
            }
            assert!(
                start.elapsed() < Duration::from_secs(20),
                "timed out waiting for {what}; seen:\n{}",
                self.seen.join("\n")
            );
            tokio::time::sleep(Duration::from_millis(20)).await;
        }
    }

    fn count(&self, needle: &str) -> usize {
        self.seen.iter().filter(|l| l.contains(needle)).count()
    }
}

fn config(link: &Path, power_dbm: f64, pairs: &str) -> String {
    format!(
        "[serial]\nport = \"{}\"\n[reader]\nregion = \"NA2\"\npower_dbm = {power_dbm}\n\n\
         [[pair]]\nname = \"gripper\"\nprobe_epc = \"{PROBE}\"\nstale_after_s = 30.0\n{pairs}",
        link.display()
    )
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn sighup_reloads_pairs_and_log_keeps_the_rest_and_splits_the_recording() {
    let dir = tempfile::tempdir().unwrap();
    let link = dir.path().join("m6e");
    let (_task, _slave) = plug(&link);
    let cfg = dir.path().join("m6e-track.toml");
    std::fs::write(&cfg, config(&link, 20.0, "")).unwrap();
    let rec = dir.path().join("run.bin");
    let sock = dir.path().join("m6e.sock");
    let mut child = Command::new(BIN)
        .arg("--config")
        .arg(&cfg)
        .arg("--socket")
        .arg(&sock)
        .arg("--record")
        .arg(&rec)
        .env("M6E_TRACK_LOG", "info")
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let mut out = Lines::of(child.stdout.take().unwrap());
    let mut err = Lines::of(child.stderr.take().unwrap());
    out.until("DIST lines", |l| {
        l.iter().filter(|l| l.contains(r#""class":"DIST""#)).count() >= 20
    })
    .await;

    // A second pair, the reader's power changed, the log more verbose.
    let second = "\n[[pair]]\nname = \"second\"\nprobe_epc = \"E28011700000020A0B0C0DFF\"\n";
    std::fs::write(
        &cfg,
        config(
            &link,
            21.0,
            &format!("{second}\n[log]\nlevel = \"debug\"\n"),
        ),
    )
    .unwrap();
    let hup = |sig| {
        // SAFETY: kill(2) on our own child.
        assert_eq!(unsafe { libc::kill(child.id() as i32, sig) }, 0);
    };
    hup(libc::SIGHUP);
    err.until("the reload", |l| {
        l.iter().any(|l| l.contains("recording continues in"))
    })
    .await;
    assert_eq!(err.count("[reader] changed in"), 1, "{:#?}", err.seen);
    assert_eq!(err.count("needs a restart"), 1);
    assert_eq!(
        err.count(
            r#"pairs added ["second"], removed [], changed (started afresh) [], kept ["gripper"]"#
        ),
        1,
        "{:#?}",
        err.seen
    );
    let part = dir.path().join("run.1.bin");
    assert!(err.count(&part.display().to_string()) >= 1);
    let before = out.count(r#""class":"DIST""#);
    out.until("DIST lines after the reload", |l| {
        l.iter().filter(|l| l.contains(r#""class":"DIST""#)).count() >= before + 20
    })
    .await;

    // A bad configuration: refused, the running one kept.
    std::fs::write(&cfg, "[reader]\nregion = \"nowhere\"\n").unwrap();
    hup(libc::SIGHUP);
    err.until("the refusal", |l| {
        l.iter()
            .any(|l| l.contains("configuration refused; the running one is kept"))
    })
    .await;
    assert!(err.count("reader.region") >= 1, "{:#?}", err.seen);
    let before = out.count(r#""class":"DIST""#);
    out.until("DIST lines after the refusal", |l| {
        l.iter().filter(|l| l.contains(r#""class":"DIST""#)).count() >= before + 10
    })
    .await;

    hup(libc::SIGQUIT);
    let status = child.wait().unwrap();
    assert_eq!(status.code(), Some(0), "{:#?}", err.seen);
    err.until("the summary", |l| l.iter().any(|l| l.starts_with("live: ")))
        .await;
    assert!(!sock.exists(), "socket removed");
    while let Ok(l) = out.rx.recv_timeout(Duration::from_secs(2)) {
        out.seen.push(l);
    }
    // The unchanged pair was never restarted: a fresh bank announces its first state in a
    // PAIR object, and gripper's came once, at the start.
    let first_states: Vec<_> = out
        .seen
        .iter()
        .filter(|l| l.contains(r#""class":"PAIR""#) && l.contains(r#""pair":"gripper""#))
        .filter(|l| l.contains(r#""state":"converging""#))
        .collect();
    assert_eq!(first_states.len(), 1, "{first_states:#?}");

    // Each part replays with the configuration it ran with.
    let header = |p: &Path| {
        m6e_track::capture::CaptureReader::new(std::fs::File::open(p).unwrap())
            .unwrap()
            .header()
            .text
            .clone()
    };
    assert!(!header(&rec).contains("second"));
    let h1 = header(&part);
    assert!(h1.contains("name = \"second\""), "{h1}");
    assert!(
        h1.contains("power_dbm = 20.0"),
        "the running power, not the unapplied one: {h1}"
    );
    let replayed = Command::new(BIN)
        .arg("--replay")
        .arg(&part)
        .output()
        .unwrap();
    assert_eq!(replayed.status.code(), Some(0));
    let text = String::from_utf8_lossy(&replayed.stdout);
    assert!(
        text.contains(r#""pair":"gripper""#),
        "the second part replays"
    );
}

/// Live, a stdout whose reader has gone is said once in the log and the socket goes on; a
/// stderr that cannot be written does not stop the daemon either, and SIGTERM still ends it
/// with status 0.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn live_outputs_that_fail_do_not_stop_the_daemon() {
    let dir = tempfile::tempdir().unwrap();
    let link = dir.path().join("m6e");
    let (_task, _slave) = plug(&link);
    let cfg = dir.path().join("m6e-track.toml");
    std::fs::write(&cfg, config(&link, 20.0, "")).unwrap();
    let sock = dir.path().join("m6e.sock");
    let daemon = |stdout: Stdio, stderr: Stdio| {
        Command::new(BIN)
            .arg("--config")
            .arg(&cfg)
            .arg("--socket")
            .arg(&sock)
            .env("M6E_TRACK_LOG", "info")
            .stdout(stdout)
            .stderr(stderr)
            .spawn()
            .unwrap()
    };
    let dists_on_socket = |n: usize| {
        let mut s = None;
        let start = Instant::now();
        while s.is_none() {
            assert!(start.elapsed() < Duration::from_secs(10), "no socket");
            s = std::os::unix::net::UnixStream::connect(&sock).ok();
            std::thread::sleep(Duration::from_millis(20));
        }
        let s = s.unwrap();
        s.set_read_timeout(Some(Duration::from_secs(10))).unwrap();
        let got = std::io::BufReader::new(s)
            .lines()
            .map_while(Result::ok)
            .filter(|l| l.contains(r#""class":"DIST""#))
            .take(n)
            .count();
        assert_eq!(got, n, "DIST on the socket");
    };

    // Stdout: a pipe whose reader is gone at once.
    let mut child = daemon(Stdio::piped(), Stdio::piped());
    drop(child.stdout.take());
    let mut err = Lines::of(child.stderr.take().unwrap());
    dists_on_socket(50);
    // SAFETY: kill(2) on our own child.
    assert_eq!(unsafe { libc::kill(child.id() as i32, libc::SIGTERM) }, 0);
    assert_eq!(child.wait().unwrap().code(), Some(0));
    err.until("the summary", |l| l.iter().any(|l| l.starts_with("live: ")))
        .await;
    assert_eq!(err.count("writing stdout"), 1, "{:#?}", err.seen);
    assert!(!sock.exists());

    // Stderr: a full device.
    let full = std::fs::OpenOptions::new()
        .write(true)
        .open("/dev/full")
        .unwrap();
    let mut child = daemon(Stdio::null(), Stdio::from(full));
    dists_on_socket(20);
    // SAFETY: kill(2) on our own child.
    assert_eq!(unsafe { libc::kill(child.id() as i32, libc::SIGTERM) }, 0);
    assert_eq!(child.wait().unwrap().code(), Some(0), "no panic on stderr");
    assert!(!sock.exists());
}

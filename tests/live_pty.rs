//! The real binary against the fake M6e on a pseudo-terminal (tokio-serial's `pair()`, no
//! socat): the daemon opens the port by path (a symlink, as udev's `/dev/m6e`), boots and
//! streams with `--record`; the pty is closed (unplug: EOF at once) and, after a failed
//! retry, a new one put behind the symlink (replug) with the module power-cycled, as a USB
//! reader is (it announces its boot with a 0x04 frame); SIGTERM stops the reader with its
//! acknowledgement and exits 0. Then `--replay` of the recording must print exactly the same
//! READ and DIST lines as the live run: live and replay share the decoder and the clock.

use std::io::BufRead;
use std::os::fd::AsRawFd;
use std::path::Path;
use std::process::{Child, Command, Stdio};
use std::sync::{mpsc, Arc};
use std::time::{Duration, Instant};

use m6e_track::mercury::commands::Command as Cmd;
use m6e_track::mercury::Epc;
use m6e_track::sim::fake_module::{FakeModule, FakeOptions};
use tokio_serial::{SerialPort, SerialStream};

const PROBE: &str = "E28011700000020A0B0C0D01";
const BIN: &str = env!("CARGO_BIN_EXE_m6e-track");

type Fake = Arc<tokio::sync::Mutex<FakeModule>>;

/// A new pty with the fake module on its master side; the symlink points at its slave.
fn plug(fake: &Fake, link: &Path) -> (tokio::task::JoinHandle<()>, SerialStream) {
    let (master, slave) = SerialStream::pair().expect("a pseudo-terminal");
    // Not inherited by the daemon: it must see the line go away when the master closes.
    for fd in [master.as_raw_fd(), slave.as_raw_fd()] {
        assert_eq!(
            unsafe { libc::fcntl(fd, libc::F_SETFD, libc::FD_CLOEXEC) },
            0
        );
    }
    let name = slave.name().expect("the slave's path");
    let _ = std::fs::remove_file(link);
    std::os::unix::fs::symlink(&name, link).unwrap();
    let fake = fake.clone();
    let task = tokio::spawn(async move {
        let mut f = fake.lock().await;
        f.serve(master, None).await;
    });
    (task, slave)
}

struct Lines {
    rx: mpsc::Receiver<(Instant, String)>,
    seen: Vec<(Instant, String)>,
}

impl Lines {
    fn of(child: &mut Child) -> Lines {
        let stdout = child.stdout.take().unwrap();
        let (tx, rx) = mpsc::channel();
        std::thread::spawn(move || {
            for line in std::io::BufReader::new(stdout).lines() {
                let Ok(line) = line else { break };
                if tx.send((Instant::now(), line)).is_err() {
                    break;
                }
            }
        });
        Lines {
            rx,
            seen: Vec::new(),
        }
    }

    /// Collects lines until `done` holds; panics after `limit`.
    async fn until(
        &mut self,
        what: &str,
        limit: Duration,
        done: impl Fn(&[(Instant, String)]) -> bool,
    ) {
        let start = Instant::now();
        while !done(&self.seen) {
            while let Ok(l) = self.rx.try_recv() {
                self.seen.push(l);
            }
            assert!(start.elapsed() < limit, "timed out waiting for {what}");
            tokio::time::sleep(Duration::from_millis(20)).await;
        }
    }

    fn rest(&mut self) {
        while let Ok(l) = self.rx.recv_timeout(Duration::from_secs(5)) {
            self.seen.push(l);
        }
    }
}

/// A daemon started with its stdout and stderr piped, once it streams (5 `DIST` lines): the
/// child, its whole stderr (read on a thread until it closes) and its stdout lines.
trait SpawnStreaming {
    async fn spawn_streaming(&mut self) -> (Child, std::thread::JoinHandle<String>, Lines);
}

impl SpawnStreaming for Command {
    async fn spawn_streaming(&mut self) -> (Child, std::thread::JoinHandle<String>, Lines) {
        let mut child = self
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .unwrap();
        let mut stderr = child.stderr.take().unwrap();
        let stderr = std::thread::spawn(move || {
            let mut text = String::new();
            std::io::Read::read_to_string(&mut stderr, &mut text).unwrap();
            text
        });
        let mut out = Lines::of(&mut child);
        out.until("DIST lines", Duration::from_secs(20), |l| {
            count(l, r#""class":"DIST""#) >= 5
        })
        .await;
        (child, stderr, out)
    }
}

fn count(lines: &[(Instant, String)], needle: &str) -> usize {
    lines.iter().filter(|(_, l)| l.contains(needle)).count()
}

fn data_lines(lines: impl Iterator<Item = String>) -> Vec<String> {
    lines
        .filter(|l| l.starts_with(r#"{"class":"READ""#) || l.starts_with(r#"{"class":"DIST""#))
        .collect()
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn pty_stream_unplug_replug_sigterm_and_replay_agree() {
    let dir = tempfile::tempdir().unwrap();
    let link = dir.path().join("m6e");
    let rec = dir.path().join("live.bin");
    let cfg = dir.path().join("m6e-track.toml");
    std::fs::write(
        &cfg,
        format!(
            r#"
[serial]
port = "{}"
baud = 115200
[reader]
region = "EU3"
power_dbm = 27.0
frequencies_khz = [865700, 866900]
[[pair]]
name = "gripper"
probe_epc = "{PROBE}"
stale_after_s = 30.0
"#,
            link.display()
        ),
    )
    .unwrap();
    let mut opts = FakeOptions::stationary(PROBE.parse::<Epc>().unwrap(), 0.08);
    opts.reads_per_s = 80.0;
    let fake: Fake = Arc::new(tokio::sync::Mutex::new(FakeModule::new(opts)));
    let log = fake.lock().await.log();
    let (task, slave) = plug(&fake, &link);

    let sock = dir.path().join("m6e.sock");
    let notify_path = dir.path().join("notify");
    let notify = std::os::unix::net::UnixDatagram::bind(&notify_path).unwrap();
    notify
        .set_read_timeout(Some(Duration::from_secs(10)))
        .unwrap();
    let mut child = Command::new(BIN)
        .arg("--config")
        .arg(&cfg)
        .arg("--socket")
        .arg(&sock)
        .args(["--reads", "--record"])
        .arg(&rec)
        .env("M6E_TRACK_LOG", "info")
        .env("NOTIFY_SOCKET", &notify_path)
        .stdout(Stdio::piped())
        .spawn()
        .unwrap();
    let mut out = Lines::of(&mut child);
    out.until("first DIST lines", Duration::from_secs(20), |l| {
        count(l, r#""class":"DIST""#) >= 80
    })
    .await;
    let first = out
        .seen
        .iter()
        .find(|(_, l)| l.contains(r#""class":"DEVICE""#))
        .unwrap()
        .1
        .clone();
    assert!(first.contains(r#""activated":true"#), "{first}");
    assert!(
        first.contains(&format!(r#""path":"{}""#, link.display())),
        "{first}"
    );
    assert!(first.contains(r#""model":"M6e""#), "{first}");

    // The service manager heard READY=1 and the reader state.
    let mut buf = [0u8; 512];
    let n = notify.recv(&mut buf).unwrap();
    assert_eq!(buf[..n].trim_ascii_end(), b"READY=1");
    let n = notify.recv(&mut buf).unwrap();
    let status = String::from_utf8_lossy(buf[..n].trim_ascii_end()).to_string();
    assert!(status.starts_with("STATUS=streaming from "), "{status}");

    // A socket client: the banner, then ?DEVICES; lists the reader as activated.
    {
        use std::io::Write;
        let client = std::os::unix::net::UnixStream::connect(&sock).unwrap();
        client
            .set_read_timeout(Some(Duration::from_secs(5)))
            .unwrap();
        let mut lines = std::io::BufReader::new(client.try_clone().unwrap()).lines();
        let banner = lines.next().unwrap().unwrap();
        assert!(banner.starts_with(r#"{"class":"VERSION""#), "{banner}");
        (&client).write_all(b"?DEVICES;\n").unwrap();
        let devices = lines
            .map(|l| l.unwrap())
            .find(|l| l.starts_with(r#"{"class":"DEVICES""#))
            .unwrap();
        assert!(devices.contains(r#""activated":true"#), "{devices}");
        assert!(devices.contains(&link.display().to_string()), "{devices}");
    }

    // Unplug: the pty goes away with the module still streaming.
    task.abort();
    let _ = task.await;
    drop(slave);
    let unplugged = Instant::now();
    out.until("DEVICE activated false", Duration::from_secs(10), |l| {
        count(l, r#""activated":false"#) >= 1
    })
    .await;
    let lost = out
        .seen
        .iter()
        .find(|(_, l)| l.contains(r#""activated":false"#))
        .unwrap()
        .0;
    println!(
        "unplug: DEVICE activated false {:?} after closing the pty",
        lost - unplugged
    );

    // Replug behind the same path, after the daemon's first retry failed to open it. A USB
    // reader loses power with its cable: it boots afresh and announces it (0x04 frame).
    tokio::time::sleep(Duration::from_millis(2500)).await;
    fake.lock().await.power_cycle();
    let (task, slave) = plug(&fake, &link);
    let replugged = Instant::now();
    out.until(
        "DEVICE activated true again",
        Duration::from_secs(15),
        |l| count(l, r#""activated":true"#) >= 2,
    )
    .await;
    let back = out
        .seen
        .iter()
        .filter(|(_, l)| l.contains(r#""activated":true"#))
        .nth(1)
        .unwrap()
        .0;
    println!(
        "replug: DEVICE activated true {:?} after the new pty",
        back - replugged
    );
    assert!(back - replugged < Duration::from_secs(6));
    let dists_before = count(&out.seen, r#""class":"DIST""#);
    out.until(
        "DIST lines after the replug",
        Duration::from_secs(20),
        |l| count(l, r#""class":"DIST""#) >= dists_before + 40,
    )
    .await;

    // SIGTERM: stop, wait for the acknowledgement, exit 0.
    let stops_before = log.lock().unwrap().stop_acks;
    let term = Instant::now();
    unsafe {
        libc::kill(child.id() as i32, libc::SIGTERM);
    }
    let status = loop {
        if let Some(s) = child.try_wait().unwrap() {
            break s;
        }
        assert!(
            term.elapsed() < Duration::from_secs(10),
            "no exit after SIGTERM"
        );
        tokio::time::sleep(Duration::from_millis(20)).await;
    };
    println!("SIGTERM: exited in {:?}", term.elapsed());
    assert!(status.success(), "{status:?}");
    out.rest();
    let mut heard = Vec::new();
    notify.set_nonblocking(true).unwrap();
    while let Ok(n) = notify.recv(&mut buf) {
        heard.push(String::from_utf8_lossy(buf[..n].trim_ascii_end()).to_string());
    }
    assert!(heard.iter().any(|m| m == "STOPPING=1"), "{heard:?}");
    assert!(!sock.exists(), "the socket file is removed at exit");
    {
        let log = log.lock().unwrap();
        assert_eq!(log.commands.last(), Some(&Cmd::StopContinuousRead));
        assert_eq!(
            log.stop_acks,
            stops_before + 1,
            "the shutdown stop was acknowledged"
        );
        // The power-up boot frame, and the whole sequence run again.
        assert_eq!(log.resets, 1);
        assert_eq!(log.count(|c| matches!(c, Cmd::SetRegion { .. })), 2);
        assert_eq!(log.crc_errors, 0);
    }
    assert!(out.seen.last().unwrap().1.contains(r#""activated":false"#));
    drop(slave);
    task.abort();

    // The recording replays to the same READ and DIST lines, with its own [config].
    let live = data_lines(out.seen.iter().map(|(_, l)| l.clone()));
    let replay = Command::new(BIN)
        .arg("--replay")
        .arg(&rec)
        .arg("--reads")
        .output()
        .unwrap();
    assert!(
        replay.status.success(),
        "{}",
        String::from_utf8_lossy(&replay.stderr)
    );
    let replayed = data_lines(
        String::from_utf8(replay.stdout)
            .unwrap()
            .lines()
            .map(str::to_string),
    );
    println!(
        "live: {} READ/DIST lines, replay: {}",
        live.len(),
        replayed.len()
    );
    if let Ok(d) = std::env::var("LIVE_PTY_DUMP") {
        std::fs::write(format!("{d}/live.txt"), live.join("\n")).unwrap();
        std::fs::write(format!("{d}/replay.txt"), replayed.join("\n")).unwrap();
        std::fs::copy(&rec, format!("{d}/live.bin")).unwrap();
    }
    assert!(live.len() > 200);
    assert_eq!(live.len(), replayed.len());
    for (i, (a, b)) in live.iter().zip(&replayed).enumerate() {
        assert_eq!(a, b, "line {i} differs");
    }
}

/// `m6e-track.toml` in `dir`: the reader at `link` (NA2, 20 dBm), one pair on [`PROBE`];
/// `serial_extra`: more lines for `[serial]`.
fn one_pair_config(dir: &Path, link: &Path, serial_extra: &str) -> std::path::PathBuf {
    let cfg = dir.join("m6e-track.toml");
    std::fs::write(
        &cfg,
        format!(
            "[serial]\nport = \"{}\"\n{serial_extra}\n[reader]\nregion = \"NA2\"\n\
             power_dbm = 20.0\n[[pair]]\nname = \"gripper\"\nprobe_epc = \"{PROBE}\"\n",
            link.display()
        ),
    )
    .unwrap();
    cfg
}

/// A fake module with the probe at `d_m` from its target, still.
fn stationary_fake(d_m: f64) -> Fake {
    Arc::new(tokio::sync::Mutex::new(FakeModule::new(
        FakeOptions::stationary(PROBE.parse::<Epc>().unwrap(), d_m),
    )))
}

/// What the tests below start from: a fresh directory, the stationary fake (probe 0.1 m from
/// its target) plugged in at a link there, and a one-pair configuration for that link.
struct Rig {
    dir: tempfile::TempDir,
    cfg: std::path::PathBuf,
    fake_task: tokio::task::JoinHandle<()>,
    _slave: SerialStream,
}

impl Rig {
    fn stationary() -> Rig {
        Rig::stationary_with("")
    }

    /// The same with more lines for the configuration's `[serial]`.
    fn stationary_with(serial_extra: &str) -> Rig {
        let dir = tempfile::tempdir().unwrap();
        let link = dir.path().join("m6e");
        let cfg = one_pair_config(dir.path(), &link, serial_extra);
        let (fake_task, _slave) = plug(&stationary_fake(0.1), &link);
        Rig {
            dir,
            cfg,
            fake_task,
            _slave,
        }
    }

    fn path(&self, name: &str) -> std::path::PathBuf {
        self.dir.path().join(name)
    }

    /// The daemon's command, with `--config` for the link.
    fn daemon(&self) -> Command {
        let mut c = Command::new(BIN);
        c.arg("--config").arg(&self.cfg);
        c
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_killed_daemon_leaves_a_readable_recording() {
    let rig = Rig::stationary();
    let rec = rig.path("crash.bin");
    let mut child = rig
        .daemon()
        .args(["--no-socket", "--record"])
        .arg(&rec)
        .stdout(Stdio::piped())
        .spawn()
        .unwrap();
    let mut out = Lines::of(&mut child);
    out.until("DIST lines", Duration::from_secs(20), |l| {
        count(l, r#""class":"DIST""#) >= 60
    })
    .await;
    // No goodbye: SIGKILL. What was flushed (at most ~100 ms old) must read back.
    child.kill().unwrap();
    child.wait().unwrap();
    rig.fake_task.abort();
    let live_dists = count(&out.seen, r#""class":"DIST""#);
    let replay = Command::new(BIN)
        .arg("--replay")
        .arg(&rec)
        .output()
        .unwrap();
    assert!(
        replay.status.success(),
        "{}",
        String::from_utf8_lossy(&replay.stderr)
    );
    let replayed = String::from_utf8(replay.stdout)
        .unwrap()
        .lines()
        .filter(|l| l.starts_with(r#"{"class":"DIST""#))
        .count();
    println!("killed: {live_dists} DIST lines live, {replayed} from the recording");
    // The region's hop table (no frequencies configured) and the header's [config] are used.
    assert!(
        replayed >= 40 && replayed <= live_dists + 40,
        "{replayed} vs {live_dists}"
    );
}

/// A socket client gets `READ` objects exactly while it asks for them: the daemon makes them
/// only then (it asks the server before each read), not for every read in case someone does.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_socket_client_gets_reads_only_while_it_asks_for_them() {
    use tokio::io::{AsyncBufReadExt, AsyncWriteExt};
    let rig = Rig::stationary();
    let sock = rig.path("m6e.sock");
    let mut child = rig
        .daemon()
        .arg("--socket")
        .arg(&sock)
        .stdout(Stdio::null())
        .spawn()
        .unwrap();
    let start = Instant::now();
    let stream = loop {
        match tokio::net::UnixStream::connect(&sock).await {
            Ok(s) => break s,
            Err(_) if start.elapsed() < Duration::from_secs(10) => {
                tokio::time::sleep(Duration::from_millis(20)).await
            }
            Err(e) => panic!("connecting: {e}"),
        }
    };
    let (rd, mut wr) = stream.into_split();
    let mut lines = tokio::io::BufReader::new(rd).lines();
    // Classes of the next `n` DIST lines' worth of objects, up to and including the n-th DIST.
    async fn until_dists(
        lines: &mut tokio::io::Lines<tokio::io::BufReader<tokio::net::unix::OwnedReadHalf>>,
        n: usize,
    ) -> Vec<String> {
        let mut classes = Vec::new();
        let mut dists = 0;
        while dists < n {
            let line = tokio::time::timeout(Duration::from_secs(10), lines.next_line())
                .await
                .expect("an object within 10 s")
                .unwrap()
                .expect("the daemon keeps the socket open");
            let v: serde_json::Value = serde_json::from_str(&line).unwrap();
            let class = v["class"].as_str().unwrap().to_string();
            dists += usize::from(class == "DIST");
            classes.push(class);
        }
        classes
    }
    let count = |c: &[String], k: &str| c.iter().filter(|x| *x == k).count();
    let before = until_dists(&mut lines, 20).await;
    assert_eq!(count(&before, "READ"), 0, "{before:?}");
    wr.write_all(b"?WATCH={\"reads\":true}\n").await.unwrap();
    let asked = until_dists(&mut lines, 20).await;
    let watch = asked
        .iter()
        .position(|c| c == "WATCH")
        .expect("a WATCH reply");
    // Every probe read is a READ and a DIST; the READ comes first.
    assert!(count(&asked[watch..], "READ") >= 19, "{asked:?}");
    wr.write_all(b"?WATCH={\"reads\":false}\n").await.unwrap();
    let stopped = until_dists(&mut lines, 20).await;
    let watch = stopped
        .iter()
        .position(|c| c == "WATCH")
        .expect("a WATCH reply");
    assert_eq!(count(&stopped[watch..], "READ"), 0, "{stopped:?}");
    unsafe { libc::kill(child.id() as i32, libc::SIGTERM) };
    child.wait().unwrap();
    rig.fake_task.abort();
}

/// While streaming, the runtime still runs the timer: the watchdog keeps being pinged with
/// a frame every 17 ms.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_watchdog_is_pinged_while_streaming() {
    let rig = Rig::stationary();
    let notify_path = rig.path("notify");
    let notify = std::os::unix::net::UnixDatagram::bind(&notify_path).unwrap();
    notify
        .set_read_timeout(Some(Duration::from_millis(100)))
        .unwrap();
    let (mut child, _stderr, mut out) = rig
        .daemon()
        .arg("--no-socket")
        .env("NOTIFY_SOCKET", &notify_path)
        // Pinged every 200 ms (half of it).
        .env("WATCHDOG_USEC", "400000")
        .spawn_streaming()
        .await;
    // Two seconds of streaming: the pings in them, and the DIST lines to show it streamed.
    let pings = tokio::task::spawn_blocking(move || {
        let start = Instant::now();
        let mut pings = 0;
        let mut buf = [0u8; 256];
        while start.elapsed() < Duration::from_secs(2) {
            if let Ok(n) = notify.recv(&mut buf) {
                pings += usize::from(buf[..n].trim_ascii_end() == b"WATCHDOG=1");
            }
        }
        pings
    })
    .await
    .unwrap();
    let dists_before = count(&out.seen, r#""class":"DIST""#);
    out.until("DIST lines after the pings", Duration::from_secs(5), |l| {
        count(l, r#""class":"DIST""#) > dists_before
    })
    .await;
    unsafe { libc::kill(child.id() as i32, libc::SIGTERM) };
    assert!(child.wait().unwrap().success());
    rig.fake_task.abort();
    out.rest();
    let dists = count(&out.seen, r#""class":"DIST""#);
    // 8 in two runs (every 200 ms, seen by a 100 ms timer); at 60 reads/s about 130 DIST.
    assert!(
        pings >= 6,
        "{pings} WATCHDOG=1 in 2 s of streaming ({dists} DIST in all)"
    );
    assert!(dists >= 100, "{dists} DIST: the stream did not go on");
}

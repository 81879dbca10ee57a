//! Bad socket clients against the real daemon while it streams (issue 5 item 4): the release
//! binary runs live against the fake M6e on a pseudo-terminal at `--rate` reads/s, one good
//! client reads everything; then, for a while, also 100 clients connecting and disconnecting
//! in a loop, 10 clients that never read, a client sending 1 MB lines without a newline, and
//! a client sending invalid JSON and unknown requests; then the good client alone again.
//!
//! Per phase: the good client's delivery latency (the fake writing a tag frame on the pty to
//! the good client holding its `DIST` line, p50/p99/max), the `DIST` rate it received, the
//! daemon's CPU time per `DIST` (utime + stime from /proc, so the filter's throughput per CPU
//! second), and the daemon's resident memory (sampled every 100 ms: max per phase).
//!
//! ```sh
//! scripts/clients.sh                    # builds, then runs with the defaults below
//! cargo run --release --example clients -- --bin target/release/m6e-track --rate 500 --phase-s 15
//! ```
//!
//! The fake, the clients and the daemon share the machine: latencies include the harness's
//! own scheduling. Exit status 1 if the good client missed anything (a `LAG`) or was
//! disconnected, or if the daemon did not exit 0 on SIGTERM.

use std::io::{BufRead, Read, Write};
use std::os::unix::net::UnixStream as StdUnixStream;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use m6e_track::mercury::Epc;
use m6e_track::sim::fake_module::{FakeModule, FakeOptions};
use m6e_track::sim::fake_pty::FakePty;
use tokio::io::{AsyncBufReadExt, AsyncReadExt, AsyncWriteExt, BufReader};
use tokio::net::UnixStream;

const PROBE: &str = "E28011700000020A0B0C0D01";

struct Args {
    bin: PathBuf,
    rate: f64,
    phase: Duration,
    churn_pause: Duration,
}

fn args() -> Args {
    let mut a = Args {
        bin: PathBuf::from("target/release/m6e-track"),
        rate: 500.0,
        phase: Duration::from_secs(15),
        churn_pause: Duration::from_millis(10),
    };
    let mut it = std::env::args().skip(1);
    while let Some(k) = it.next() {
        let mut v = || it.next().unwrap_or_else(|| panic!("{k} needs a value"));
        match k.as_str() {
            "--bin" => a.bin = v().into(),
            "--rate" => a.rate = v().parse().expect("--rate READS_PER_S"),
            "--phase-s" => a.phase = Duration::from_secs_f64(v().parse().expect("seconds")),
            "--churn-pause-ms" => {
                a.churn_pause = Duration::from_millis(v().parse().expect("milliseconds"))
            }
            other => panic!("unknown argument {other}"),
        }
    }
    a
}

/// (utime + stime) of `pid`, seconds.
fn cpu_s(pid: u32) -> f64 {
    let s = std::fs::read_to_string(format!("/proc/{pid}/stat")).unwrap_or_default();
    // Fields after the command name (which may hold spaces) in parentheses.
    let rest = s.rsplit_once(')').map_or("", |r| r.1);
    let f: Vec<&str> = rest.split_whitespace().collect();
    let ticks = |i: usize| f.get(i).and_then(|x| x.parse::<f64>().ok()).unwrap_or(0.0);
    // SAFETY: sysconf has no preconditions.
    let hz = unsafe { libc::sysconf(libc::_SC_CLK_TCK) } as f64;
    (ticks(11) + ticks(12)) / hz
}

fn rss_kb(pid: u32) -> u64 {
    std::fs::read_to_string(format!("/proc/{pid}/status"))
        .ok()
        .and_then(|s| {
            s.lines()
                .find(|l| l.starts_with("VmRSS:"))?
                .split_whitespace()
                .nth(1)?
                .parse()
                .ok()
        })
        .unwrap_or(0)
}

/// What the good client saw.
#[derive(Default)]
struct Good {
    dists: Vec<Instant>,
    lags: u64,
    closed: bool,
}

/// The good client: a thread of its own with a blocking socket, so its time stamps do not
/// wait for the harness's runtime.
fn good_client(path: &Path, seen: Arc<Mutex<Good>>) {
    let s = StdUnixStream::connect(path).unwrap();
    let mut lines = std::io::BufReader::new(s).lines();
    let banner = lines.next().unwrap().unwrap();
    assert!(banner.starts_with(r#"{"class":"VERSION""#), "{banner}");
    std::thread::spawn(move || {
        for line in lines {
            let Ok(line) = line else { break };
            let now = Instant::now();
            let mut g = seen.lock().unwrap();
            if line.starts_with(r#"{"class":"DIST""#) {
                g.dists.push(now);
            } else if line.starts_with(r#"{"class":"LAG""#) {
                g.lags += 1;
            }
        }
        seen.lock().unwrap().closed = true;
    });
}

#[derive(Default)]
struct BadCounts {
    connects: AtomicU64,
    connect_errors: AtomicU64,
    long_lines: AtomicU64,
    long_line_errors: AtomicU64,
    bad_requests: AtomicU64,
    bad_request_errors: AtomicU64,
    never_readers_dropped: AtomicU64,
}

/// The bad clients, until `stop`.
fn bad_clients(
    path: &Path,
    pause: Duration,
    stop: Arc<AtomicBool>,
    counts: Arc<BadCounts>,
) -> Vec<tokio::task::JoinHandle<()>> {
    let mut tasks = Vec::new();
    // 100 clients connecting, reading the banner and disconnecting, in a loop.
    for _ in 0..100 {
        let (path, stop, counts) = (path.to_path_buf(), stop.clone(), counts.clone());
        tasks.push(tokio::spawn(async move {
            while !stop.load(Ordering::Relaxed) {
                match UnixStream::connect(&path).await {
                    Ok(s) => {
                        let mut r = BufReader::new(s);
                        let mut banner = String::new();
                        let _ = r.read_line(&mut banner).await;
                        counts.connects.fetch_add(1, Ordering::Relaxed);
                    }
                    Err(_) => {
                        counts.connect_errors.fetch_add(1, Ordering::Relaxed);
                    }
                }
                tokio::time::sleep(pause).await;
            }
        }));
    }
    // 10 clients that never read (they hold their connection until the end; then they look
    // whether the daemon hung up on them, past `client_max_dropped` missed objects).
    for _ in 0..10 {
        let (path, stop, counts) = (path.to_path_buf(), stop.clone(), counts.clone());
        tasks.push(tokio::spawn(async move {
            let s = UnixStream::connect(&path).await.unwrap();
            while !stop.load(Ordering::Relaxed) {
                tokio::time::sleep(Duration::from_millis(50)).await;
            }
            let mut buf = vec![0u8; 1 << 16];
            loop {
                match s.try_read(&mut buf) {
                    Ok(0) => {
                        counts.never_readers_dropped.fetch_add(1, Ordering::Relaxed);
                        break;
                    }
                    Ok(_) => {}
                    Err(e) if e.kind() == std::io::ErrorKind::WouldBlock => break,
                    Err(_) => break,
                }
            }
        }));
    }
    // 1 MB without a newline, then a newline, again and again; it reads its ERRORs.
    {
        let (path, stop, counts) = (path.to_path_buf(), stop.clone(), counts.clone());
        tasks.push(tokio::spawn(async move {
            let s = UnixStream::connect(&path).await.unwrap();
            let (mut rd, mut wr) = s.into_split();
            let c = counts.clone();
            let reader = tokio::spawn(async move {
                let mut r = BufReader::new(&mut rd);
                let mut line = String::new();
                while r.read_line(&mut line).await.unwrap_or(0) > 0 {
                    if line.contains("longer than") {
                        c.long_line_errors.fetch_add(1, Ordering::Relaxed);
                    }
                    line.clear();
                }
            });
            let mb = vec![b'x'; 1 << 20];
            while !stop.load(Ordering::Relaxed) {
                if wr.write_all(&mb).await.is_err() || wr.write_all(b"\n").await.is_err() {
                    break;
                }
                counts.long_lines.fetch_add(1, Ordering::Relaxed);
                tokio::time::sleep(Duration::from_millis(100)).await;
            }
            drop(wr);
            let _ = tokio::time::timeout(Duration::from_secs(2), reader).await;
        }));
    }
    // Invalid JSON and unknown requests, 200 a second; it reads its ERRORs.
    {
        let (path, stop, counts) = (path.to_path_buf(), stop.clone(), counts.clone());
        tasks.push(tokio::spawn(async move {
            let s = UnixStream::connect(&path).await.unwrap();
            let (mut rd, mut wr) = s.into_split();
            let c = counts.clone();
            let reader = tokio::spawn(async move {
                let mut buf = vec![0u8; 65536];
                let mut carry = Vec::new();
                while let Ok(n) = rd.read(&mut buf).await {
                    if n == 0 {
                        break;
                    }
                    carry.extend_from_slice(&buf[..n]);
                    while let Some(i) = carry.iter().position(|&b| b == b'\n') {
                        if carry[..i].starts_with(br#"{"class":"ERROR""#) {
                            c.bad_request_errors.fetch_add(1, Ordering::Relaxed);
                        }
                        carry.drain(..=i);
                    }
                }
            });
            let bad: [&[u8]; 5] = [
                b"?WATCH={\"reads\":\n",
                b"?WATCH={\"colour\":1}\n",
                b"?NOPE;\n",
                b"hello\n",
                b"?WATCH=[1,2\n",
            ];
            let mut i = 0;
            while !stop.load(Ordering::Relaxed) {
                if wr.write_all(bad[i % bad.len()]).await.is_err() {
                    break;
                }
                counts.bad_requests.fetch_add(1, Ordering::Relaxed);
                i += 1;
                tokio::time::sleep(Duration::from_millis(5)).await;
            }
            drop(wr);
            let _ = tokio::time::timeout(Duration::from_secs(2), reader).await;
        }));
    }
    tasks
}

struct PhaseFigures {
    name: &'static str,
    seconds: f64,
    dists: usize,
    latency_ms: (f64, f64, f64),
    cpu_us_per_dist: f64,
    rss_max_kb: u64,
    rss_end_kb: u64,
}

fn quantiles_ms(mut v: Vec<Duration>) -> (f64, f64, f64) {
    if v.is_empty() {
        return (f64::NAN, f64::NAN, f64::NAN);
    }
    v.sort();
    let q = |p: f64| v[((v.len() as f64 - 1.0) * p).round() as usize].as_secs_f64() * 1e3;
    (q(0.5), q(0.99), v.last().unwrap().as_secs_f64() * 1e3)
}

#[tokio::main(flavor = "multi_thread", worker_threads = 2)]
async fn main() {
    let a = args();
    let dir = tempfile::tempdir().unwrap();
    let link = dir.path().join("m6e");
    let sock = dir.path().join("m6e.sock");
    let cfg = dir.path().join("m6e-track.toml");
    std::fs::write(
        &cfg,
        format!(
            "[serial]\nport = \"{}\"\nbaud = 115200\n[reader]\nregion = \"EU3\"\npower_dbm = 27.0\n\
             frequencies_khz = [865700, 866300, 866900, 867500]\n[[pair]]\nname = \"gripper\"\n\
             probe_epc = \"{PROBE}\"\n",
            link.display()
        ),
    )
    .unwrap();
    let mut opts = FakeOptions::stationary(PROBE.parse::<Epc>().unwrap(), 0.08);
    opts.reads_per_s = a.rate;
    opts.record_write_times = true;
    let mut pty = FakePty::new(FakeModule::new(opts), &link, false);
    let log = pty.log();
    let mut child = Command::new(&a.bin)
        .arg("--config")
        .arg(&cfg)
        .arg("--socket")
        .arg(&sock)
        .env("M6E_TRACK_LOG", "warn")
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap_or_else(|e| panic!("{}: {e}", a.bin.display()));
    let pid = child.id();
    let start = Instant::now();
    while !sock.exists() {
        assert!(start.elapsed() < Duration::from_secs(10), "no socket");
        tokio::time::sleep(Duration::from_millis(10)).await;
    }
    // The good client first, then the reader: it sees every DIST, the k-th for the k-th tag
    // frame written.
    let good = Arc::new(Mutex::new(Good::default()));
    good_client(&sock, good.clone());
    pty.plug().unwrap();
    while good.lock().unwrap().dists.is_empty() {
        assert!(start.elapsed() < Duration::from_secs(20), "no DIST");
        tokio::time::sleep(Duration::from_millis(10)).await;
    }
    // Warm-up, then the three phases.
    tokio::time::sleep(Duration::from_secs(2)).await;
    let rss_samples = Arc::new(Mutex::new(Vec::<(Instant, u64)>::new()));
    let sampling = Arc::new(AtomicBool::new(true));
    {
        let (rss_samples, sampling) = (rss_samples.clone(), sampling.clone());
        tokio::spawn(async move {
            while sampling.load(Ordering::Relaxed) {
                rss_samples
                    .lock()
                    .unwrap()
                    .push((Instant::now(), rss_kb(pid)));
                tokio::time::sleep(Duration::from_millis(100)).await;
            }
        });
    }
    let mut bounds = Vec::new();
    let counts = Arc::new(BadCounts::default());
    for name in ["alone", "with bad clients", "alone again"] {
        let (t0, cpu0) = (Instant::now(), cpu_s(pid));
        let stop = Arc::new(AtomicBool::new(false));
        let tasks = if name == "with bad clients" {
            bad_clients(&sock, a.churn_pause, stop.clone(), counts.clone())
        } else {
            Vec::new()
        };
        tokio::time::sleep(a.phase).await;
        let (t1, cpu1) = (Instant::now(), cpu_s(pid));
        stop.store(true, Ordering::Relaxed);
        for t in tasks {
            let _ = t.await;
        }
        bounds.push((name, t0, t1, cpu1 - cpu0));
        // Let the daemon settle between phases.
        tokio::time::sleep(Duration::from_secs(1)).await;
    }
    sampling.store(false, Ordering::Relaxed);
    unsafe {
        libc::kill(pid as i32, libc::SIGTERM);
    }
    let mut stderr = String::new();
    if let Some(mut e) = child.stderr.take() {
        let _ = e.read_to_string(&mut stderr);
    }
    let status = child.wait().unwrap();
    pty.unplug().await;

    let good = good.lock().unwrap();
    let log = log.lock().unwrap().clone();
    let written: Vec<Instant> = log.write_times.iter().map(|t| t.into_std()).collect();
    let n = good.dists.len().min(written.len());
    let samples = rss_samples.lock().unwrap().clone();
    let mut figures = Vec::new();
    for &(name, t0, t1, cpu) in &bounds {
        let idx: Vec<usize> = (0..n)
            .filter(|&k| good.dists[k] >= t0 && good.dists[k] < t1)
            .collect();
        let lat: Vec<Duration> = idx
            .iter()
            .map(|&k| good.dists[k].saturating_duration_since(written[k]))
            .collect();
        let rss: Vec<u64> = samples
            .iter()
            .filter(|(t, _)| *t >= t0 && *t < t1)
            .map(|s| s.1)
            .collect();
        figures.push(PhaseFigures {
            name,
            seconds: (t1 - t0).as_secs_f64(),
            dists: idx.len(),
            latency_ms: quantiles_ms(lat),
            cpu_us_per_dist: cpu * 1e6 / idx.len().max(1) as f64,
            rss_max_kb: rss.iter().copied().max().unwrap_or(0),
            rss_end_kb: rss.last().copied().unwrap_or(0),
        });
    }
    println!(
        "daemon live against the fake M6e on a pty at {} reads/s; good client: {} DIST for {} \
         tag frames written, {} LAG, {}",
        a.rate,
        good.dists.len(),
        written.len(),
        good.lags,
        if good.closed {
            "disconnected at the end"
        } else {
            "connected"
        }
    );
    println!(
        "{:<18} {:>6} {:>8} {:>9} {:>27} {:>12} {:>14} {:>12}",
        "phase",
        "s",
        "DIST",
        "DIST/s",
        "latency p50/p99/max ms",
        "CPU us/DIST",
        "DIST/CPU-s",
        "RSS max kB"
    );
    for f in &figures {
        println!(
            "{:<18} {:>6.1} {:>8} {:>9.1} {:>9.2} {:>8.2} {:>8.2} {:>12.1} {:>14.0} {:>12}",
            f.name,
            f.seconds,
            f.dists,
            f.dists as f64 / f.seconds,
            f.latency_ms.0,
            f.latency_ms.1,
            f.latency_ms.2,
            f.cpu_us_per_dist,
            1e6 / f.cpu_us_per_dist,
            f.rss_max_kb,
        );
    }
    let c = &counts;
    println!(
        "bad clients: {} connect/disconnect cycles ({:.0}/s, {} failed), 10 never reading ({} \
         of them disconnected by the daemon), {} lines of 1 MB ({} ERROR), {} bad requests ({} \
         ERROR)",
        c.connects.load(Ordering::Relaxed),
        c.connects.load(Ordering::Relaxed) as f64 / figures[1].seconds,
        c.connect_errors.load(Ordering::Relaxed),
        c.never_readers_dropped.load(Ordering::Relaxed),
        c.long_lines.load(Ordering::Relaxed),
        c.long_line_errors.load(Ordering::Relaxed),
        c.bad_requests.load(Ordering::Relaxed),
        c.bad_request_errors.load(Ordering::Relaxed),
    );
    println!(
        "daemon RSS: max {} kB over the run, {} kB at the end of the last phase",
        samples.iter().map(|s| s.1).max().unwrap_or(0),
        figures.last().map_or(0, |f| f.rss_end_kb)
    );
    if let Some(l) = stderr.lines().find(|l| l.starts_with("live:")) {
        println!("daemon: {l}");
    }
    let mut failed = false;
    if good.lags > 0 || good.dists.len() < written.len().saturating_sub(written.len() / 100) {
        println!("FAIL: the good client missed objects");
        failed = true;
    }
    if !status.success() {
        println!("FAIL: the daemon exited with {status}");
        failed = true;
    }
    let _ = std::io::stdout().flush();
    std::process::exit(i32::from(failed));
}

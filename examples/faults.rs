//! Unplug/replug cycles of the real daemon against the fake M6e on a pseudo-terminal
//! (issue 5 item 3), with the figures: per cycle, how long the daemon took to notice the unplug
//! (`DEVICE` activated false) and to be streaming again after the replug (`DEVICE` activated
//! true), p50/p99/max; and whether the filter survived (the first `DIST` after the replug
//! continues from the last one before it, no pair re-initialised).
//!
//! ```sh
//! scripts/faults.sh                     # builds the release binary, 100 cycles
//! cargo run --release --example faults -- --bin target/release/m6e-track --cycles 100
//! ```
//!
//! The module's power: even cycles power-cycle it (a USB reader loses power with its cable: it
//! announces its boot), odd cycles keep it streaming (its own supply: the daemon finds it
//! streaming and stops it first). The time unplugged varies from 0.2 to 2.9 s so that the
//! replug falls at every phase of the daemon's reconnection backoff. Exit status 1 if any
//! reconnection took longer than `--max-reconnect-s` (3 s), if any estimate jumped by more
//! than 1 cm across a replug, if a pair was re-initialised, or if the daemon did not exit 0
//! on SIGTERM.

use std::io::BufRead;
use std::path::PathBuf;
use std::process::{Command, Stdio};
use std::sync::mpsc;
use std::time::{Duration, Instant};

use m6e_track::mercury::Epc;
use m6e_track::sim::fake_module::{FakeModule, FakeOptions};
use m6e_track::sim::fake_pty::FakePty;
use serde_json::Value;

const PROBE: &str = "E28011700000020A0B0C0D01";
const D_M: f64 = 0.08;

struct Args {
    bin: PathBuf,
    cycles: usize,
    max_reconnect: Duration,
    verbose: bool,
}

fn args() -> Args {
    let mut a = Args {
        bin: PathBuf::from("target/release/m6e-track"),
        cycles: 100,
        max_reconnect: Duration::from_secs(3),
        verbose: false,
    };
    let mut it = std::env::args().skip(1);
    while let Some(k) = it.next() {
        let mut v = || it.next().unwrap_or_else(|| panic!("{k} needs a value"));
        match k.as_str() {
            "--bin" => a.bin = v().into(),
            "--cycles" => a.cycles = v().parse().expect("--cycles N"),
            "--max-reconnect-s" => {
                a.max_reconnect = Duration::from_secs_f64(v().parse().expect("seconds"))
            }
            "--verbose" => a.verbose = true,
            other => panic!("unknown argument {other}"),
        }
    }
    a
}

/// The daemon's stdout objects with the instant each arrived.
struct Objects {
    rx: mpsc::Receiver<(Instant, Value)>,
    seen: Vec<(Instant, Value)>,
}

impl Objects {
    fn of(stdout: std::process::ChildStdout) -> Objects {
        let (tx, rx) = mpsc::channel();
        std::thread::spawn(move || {
            for line in std::io::BufReader::new(stdout).lines() {
                let Ok(line) = line else { break };
                let v: Value = serde_json::from_str(&line).unwrap_or(Value::Null);
                if tx.send((Instant::now(), v)).is_err() {
                    break;
                }
            }
        });
        Objects {
            rx,
            seen: Vec::new(),
        }
    }

    /// Waits until an object after index `from` satisfies `f`; its index.
    async fn wait(&mut self, from: usize, limit: Duration, f: impl Fn(&Value) -> bool) -> usize {
        let start = Instant::now();
        loop {
            while let Ok(o) = self.rx.try_recv() {
                self.seen.push(o);
            }
            if let Some(i) = self.seen[from.min(self.seen.len())..]
                .iter()
                .position(|(_, v)| f(v))
            {
                return from + i;
            }
            if start.elapsed() > limit {
                eprintln!("faults: timed out after {limit:?}");
                std::process::exit(1);
            }
            tokio::time::sleep(Duration::from_millis(2)).await;
        }
    }
}

fn class(v: &Value) -> &str {
    v["class"].as_str().unwrap_or("")
}

fn device(v: &Value, activated: bool) -> bool {
    class(v) == "DEVICE" && v["activated"] == activated
}

fn rss_kb(pid: u32) -> Option<u64> {
    let s = std::fs::read_to_string(format!("/proc/{pid}/status")).ok()?;
    s.lines()
        .find(|l| l.starts_with("VmRSS:"))?
        .split_whitespace()
        .nth(1)?
        .parse()
        .ok()
}

fn quantiles(v: &mut [Duration]) -> (Duration, Duration, Duration) {
    v.sort();
    let q = |p: f64| v[((v.len() as f64 - 1.0) * p).round() as usize];
    (q(0.5), q(0.99), *v.last().unwrap())
}

struct Cycle {
    unplugged: Duration,
    power_cycled: bool,
    detect: Duration,
    reconnect: Duration,
    first_dist: Duration,
    jump_m: f64,
    state_after: String,
    in_flight: u64,
}

#[tokio::main(flavor = "multi_thread", worker_threads = 2)]
async fn main() {
    let a = args();
    let dir = tempfile::tempdir().unwrap();
    let link = dir.path().join("m6e");
    let cfg = dir.path().join("m6e-track.toml");
    std::fs::write(
        &cfg,
        format!(
            "[serial]\nport = \"{}\"\nbaud = 115200\n[reader]\nregion = \"EU3\"\npower_dbm = 27.0\n\
             frequencies_khz = [865700, 866300, 866900, 867500]\n[[pair]]\nname = \"gripper\"\n\
             probe_epc = \"{PROBE}\"\n# The default stale_after_s (2 s): shorter than most unplugs, which are\n\
             # outages of the reader, not absences of the probe.\n",
            link.display()
        ),
    )
    .unwrap();
    let mut opts = FakeOptions::stationary(PROBE.parse::<Epc>().unwrap(), D_M);
    opts.reads_per_s = 100.0;
    let mut pty = FakePty::new(FakeModule::new(opts), &link, true);
    pty.plug().unwrap();
    let stderr_path = dir.path().join("stderr.txt");
    let mut child = Command::new(&a.bin)
        .arg("--config")
        .arg(&cfg)
        .arg("--no-socket")
        .env("M6E_TRACK_LOG", "warn")
        .stdout(Stdio::piped())
        .stderr(std::fs::File::create(&stderr_path).unwrap())
        .spawn()
        .unwrap_or_else(|e| panic!("{}: {e}", a.bin.display()));
    let pid = child.id();
    let mut out = Objects::of(child.stdout.take().unwrap());
    let limit = Duration::from_secs(20);
    let mut at = out.wait(0, limit, |v| device(v, true)).await;
    let rss_start = rss_kb(pid);
    let mut cycles = Vec::new();
    let log = pty.log();
    let mut lost_so_far = 0u64;
    let run_start = Instant::now();
    for i in 0..a.cycles {
        // Streaming steadily: 30 estimates since the (re)attach.
        let mut k = at;
        for _ in 0..30 {
            k = out.wait(k + 1, limit, |v| class(v) == "DIST").await;
        }
        let unplug = Instant::now();
        pty.unplug().await;
        let written_before = log.lock().unwrap().tag_frames_written;
        let lost = out.wait(k + 1, limit, |v| device(v, false)).await;
        let dists_before = out.seen[..lost]
            .iter()
            .filter(|(_, v)| class(v) == "DIST")
            .count() as u64;
        // Written by the module but never estimated: in the pty when it closed.
        let in_flight = written_before.saturating_sub(dists_before + lost_so_far);
        lost_so_far += in_flight;
        let detect = out.seen[lost].0 - unplug;
        let before = out.seen[..lost]
            .iter()
            .rev()
            .find(|(_, v)| class(v) == "DIST")
            .map(|(_, v)| v["d"].as_f64().unwrap())
            .unwrap();
        let unplugged = Duration::from_millis(200 + (i as u64 * 7 % 10) * 300);
        tokio::time::sleep_until((unplug + unplugged).into()).await;
        let power_cycled = i % 2 == 0;
        if power_cycled {
            pty.power_cycle().await;
        }
        let plug = Instant::now();
        pty.plug().unwrap();
        at = out.wait(lost + 1, limit, |v| device(v, true)).await;
        let reconnect = out.seen[at].0 - plug;
        let first = out.wait(at + 1, limit, |v| class(v) == "DIST").await;
        let (t, v) = &out.seen[first];
        let c = Cycle {
            unplugged,
            power_cycled,
            detect,
            reconnect,
            first_dist: *t - plug,
            jump_m: (v["d"].as_f64().unwrap() - before).abs(),
            state_after: v["state"].as_str().unwrap_or("").to_string(),
            in_flight,
        };
        if a.verbose {
            println!(
                "cycle {i:3}: unplugged {:5} ms{}, lost after {:6.1} ms, streaming {:7.1} ms \
                 after the replug, first DIST {:7.1} ms, |d jump| {:.4} m, {}, {} reads in \
                 flight at the unplug",
                c.unplugged.as_millis(),
                if c.power_cycled {
                    " (power-cycled)"
                } else {
                    ""
                },
                c.detect.as_secs_f64() * 1e3,
                c.reconnect.as_secs_f64() * 1e3,
                c.first_dist.as_secs_f64() * 1e3,
                c.jump_m,
                c.state_after,
                c.in_flight
            );
        }
        cycles.push(c);
    }
    let elapsed = run_start.elapsed();
    let rss_end = rss_kb(pid);
    unsafe {
        libc::kill(pid as i32, libc::SIGTERM);
    }
    let status = child.wait().unwrap();
    while let Ok(o) = out.rx.recv_timeout(Duration::from_secs(2)) {
        out.seen.push(o);
    }
    pty.unplug().await;
    let stderr = std::fs::read_to_string(&stderr_path).unwrap_or_default();

    let ms = |d: Duration| d.as_secs_f64() * 1e3;
    let (d50, d99, dmax) = quantiles(&mut cycles.iter().map(|c| c.detect).collect::<Vec<_>>());
    let (r50, r99, rmax) = quantiles(&mut cycles.iter().map(|c| c.reconnect).collect::<Vec<_>>());
    let (f50, f99, fmax) = quantiles(&mut cycles.iter().map(|c| c.first_dist).collect::<Vec<_>>());
    let jump_max = cycles.iter().map(|c| c.jump_m).fold(0.0, f64::max);
    let not_tracking = cycles
        .iter()
        .filter(|c| c.state_after != "tracking")
        .count();
    let reinit = out
        .seen
        .iter()
        .filter(|(_, v)| {
            class(v) == "PAIR" && v["reason"].as_str().unwrap_or("").contains("re-init")
        })
        .count();
    let dists = out.seen.iter().filter(|(_, v)| class(v) == "DIST").count();
    let log = log.lock().unwrap().clone();
    let in_flight: u64 = cycles.iter().map(|c| c.in_flight).sum();
    println!(
        "  reads written by the module and not estimated: {} in total, {in_flight} of them in \
         the pty when it was unplugged (in {} cycles)",
        log.tag_frames_written.saturating_sub(dists as u64),
        cycles.iter().filter(|c| c.in_flight > 0).count()
    );
    println!(
        "{} unplug/replug cycles in {:.1} s ({} power-cycled), the module at {D_M} m, 100 reads/s:",
        cycles.len(),
        elapsed.as_secs_f64(),
        cycles.iter().filter(|c| c.power_cycled).count()
    );
    println!(
        "  unplug -> DEVICE activated false:  p50 {:7.1} ms  p99 {:7.1} ms  max {:7.1} ms",
        ms(d50),
        ms(d99),
        ms(dmax)
    );
    println!(
        "  replug -> DEVICE activated true:   p50 {:7.1} ms  p99 {:7.1} ms  max {:7.1} ms",
        ms(r50),
        ms(r99),
        ms(rmax)
    );
    println!(
        "  replug -> first DIST:              p50 {:7.1} ms  p99 {:7.1} ms  max {:7.1} ms",
        ms(f50),
        ms(f99),
        ms(fmax)
    );
    println!(
        "  filter: max |d after - d before| = {:.4} m; first DIST after a replug not tracking: {}; \
         pairs re-initialised: {reinit}",
        jump_max, not_tracking
    );
    println!(
        "  {dists} DIST lines, fake: {} tag frames written, {} starts acknowledged, {} stops, {} \
         boot frames; daemon RSS {} kB at the first attach, {} kB after the last cycle",
        log.tag_frames_written,
        log.start_acks,
        log.stop_acks,
        log.resets,
        rss_start.map_or("?".into(), |k| k.to_string()),
        rss_end.map_or("?".into(), |k| k.to_string()),
    );
    if let Some(l) = stderr.lines().find(|l| l.starts_with("live:")) {
        println!("  daemon: {l}");
    }
    let mut failed = false;
    if rmax > a.max_reconnect {
        println!(
            "FAIL: a reconnection took {:?} > {:?}",
            rmax, a.max_reconnect
        );
        failed = true;
    }
    if jump_max > 0.01 || reinit > 0 {
        println!("FAIL: the filter did not survive a replug");
        failed = true;
    }
    if !status.success() {
        println!("FAIL: the daemon exited with {status} on SIGTERM");
        failed = true;
    }
    std::process::exit(i32::from(failed));
}

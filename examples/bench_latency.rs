//! Added latency of the live daemon: from the last byte of a tag frame written into a
//! pseudo-terminal serial port to the `DIST` line readable on the daemon's socket.
//!
//! The fake M6e (`sim::fake_module`) serves the master side of a pty; every write it makes goes
//! through a wrapper that decodes the bytes and notes, for the write holding the last byte of
//! each tag frame, the time just before the write() call and just after it returned. The last
//! byte is in the pty somewhere between the two, so the latency is given both ways: from the
//! call (an upper bound, and the figure the target is judged on) and from the return (a lower
//! bound; on one core the daemon and the client sometimes run inside the call, when the write
//! wakes the pty's worker, and such a DIST counts 0). The real binary (`target/release/m6e-track`, or the
//! path given) runs on the slave side with n_f = 200 and `--socket`; a client thread notes the
//! time each `DIST` line is read. Every probe read gives exactly one `DIST`, in order, so the
//! k-th tag frame pairs with the k-th `DIST`; after the last one the fake's writes are dropped
//! and the counts are checked equal (else the pairing would be wrong: the run fails).
//!
//! `cargo run --release --example bench_latency -- [READS [READS_PER_S [BIN]]]`
//! (defaults 10000 reads at 170/s: about a minute). Prints p50 / p99 / max.
//! `BENCH_LATENCY_APPEND=FILE` appends each timed read's two latencies (µs) to FILE;
//! `BENCH_FAKE_NICE` (default 19) is the fake module's nice value (see `main`), `BENCH_NF` n_f;
//! `BENCH_CLIENT_CPU=N` a client polling the socket
//! from CPU N (the line when it is readable) instead of one asleep on this core, and
//! `BENCH_BURN_CPU=N` a spinner alone on CPU N (`common/line_client.rs`).

#[path = "common/cpu_time.rs"]
mod cpu_time;
#[path = "common/latency_append.rs"]
mod latency_append;
#[path = "common/line_client.rs"]
mod line_client;

use std::io::{Read, Write};
use std::os::fd::AsRawFd;
use std::pin::Pin;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::task::{Context, Poll};
use std::time::{Duration, Instant};

use m6e_track::mercury::Epc;
use m6e_track::mercury::{Decoder, StreamMessage};
use m6e_track::sim::fake_module::{FakeModule, FakeOptions};
use m6e_track::sim::trajectory::Trajectory;
use std::os::fd::OwnedFd;
use tokio::io::unix::AsyncFd;
use tokio::io::{AsyncRead, AsyncWrite, Interest, ReadBuf};
use tokio_serial::{SerialPort, SerialStream};

const PROBE: &str = "E28011700000020A0B0C0D01";
/// Reads not timed at the start (boot, the bank's first steps with all hypotheses live).
const WARMUP: usize = 200;

/// The pty's master side, registered for readability only, written directly. (Through a
/// `SerialStream` it would be registered for writability too, and then every read the daemon
/// makes on the slave would wake this process for nothing: on one core, in the middle of the
/// daemon's work on the frame being timed.)
struct Master {
    fd: AsyncFd<std::fs::File>,
}

impl AsyncRead for Master {
    fn poll_read(
        self: Pin<&mut Self>,
        cx: &mut Context<'_>,
        buf: &mut ReadBuf<'_>,
    ) -> Poll<std::io::Result<()>> {
        loop {
            let mut guard = std::task::ready!(self.fd.poll_read_ready(cx))?;
            let unfilled = buf.initialize_unfilled();
            let r = guard.try_io(|f| f.get_ref().read(unfilled));
            match r {
                Ok(Ok(n)) => {
                    buf.advance(n);
                    return Poll::Ready(Ok(()));
                }
                Ok(Err(e)) => return Poll::Ready(Err(e)),
                Err(_would_block) => continue,
            }
        }
    }
}

impl AsyncWrite for Master {
    fn poll_write(
        self: Pin<&mut Self>,
        cx: &mut Context<'_>,
        buf: &[u8],
    ) -> Poll<std::io::Result<usize>> {
        match self.fd.get_ref().write(buf) {
            Err(e) if e.kind() == std::io::ErrorKind::WouldBlock => {
                // The pty's buffer is full (the daemon stalled): try again on the next turn.
                cx.waker().wake_by_ref();
                Poll::Pending
            }
            r => Poll::Ready(r),
        }
    }

    fn poll_flush(self: Pin<&mut Self>, _: &mut Context<'_>) -> Poll<std::io::Result<()>> {
        Poll::Ready(Ok(()))
    }

    fn poll_shutdown(self: Pin<&mut Self>, _: &mut Context<'_>) -> Poll<std::io::Result<()>> {
        Poll::Ready(Ok(()))
    }
}

/// The master side of the pty, noting when each tag frame's last byte has been written.
struct Stamped {
    io: Master,
    decoder: Decoder,
    /// Per tag frame: just before the write() call, just after it returned.
    frames: Arc<Mutex<Vec<(Instant, Instant)>>>,
    /// Once set, writes of tag frames are dropped (so no frame is left in flight at the end).
    mute: Arc<AtomicBool>,
}

impl AsyncRead for Stamped {
    fn poll_read(
        mut self: Pin<&mut Self>,
        cx: &mut Context<'_>,
        buf: &mut ReadBuf<'_>,
    ) -> Poll<std::io::Result<()>> {
        Pin::new(&mut self.io).poll_read(cx, buf)
    }
}

impl AsyncWrite for Stamped {
    fn poll_write(
        mut self: Pin<&mut Self>,
        cx: &mut Context<'_>,
        buf: &[u8],
    ) -> Poll<std::io::Result<usize>> {
        // Whether this write ends tag frames is found out before the write, so that the
        // harness's own decoding is not in the window it measures. (The fake writes whole
        // frames; a short write, never seen, would be decoded again after it.)
        let this = &mut *self;
        let mut probe = this.decoder.clone();
        probe.feed(buf);
        let mut tags = 0;
        while let Some(f) = probe.next_frame() {
            tags += usize::from(matches!(
                StreamMessage::parse(&f),
                Ok(StreamMessage::Tag(_))
            ));
        }
        if this.mute.load(Ordering::SeqCst) {
            // Muted, tag frames are dropped; anything else (the stop's acknowledgement at the
            // end) still goes out, so that the daemon stops at once instead of after its 2 s
            // wait for the acknowledgement.
            this.decoder = probe;
            if tags > 0 {
                return Poll::Ready(Ok(buf.len()));
            }
            return Pin::new(&mut this.io).poll_write(cx, buf);
        }
        let called = Instant::now();
        let r = Pin::new(&mut this.io).poll_write(cx, buf);
        let returned = Instant::now();
        if let Poll::Ready(Ok(n)) = r {
            if n == buf.len() {
                this.decoder = probe;
            } else {
                tags = 0;
                this.decoder.feed(&buf[..n]);
                while let Some(f) = this.decoder.next_frame() {
                    tags += usize::from(matches!(
                        StreamMessage::parse(&f),
                        Ok(StreamMessage::Tag(_))
                    ));
                }
            }
            let mut frames = this.frames.lock().unwrap();
            for _ in 0..tags {
                frames.push((called, returned));
            }
        }
        r
    }

    fn poll_flush(mut self: Pin<&mut Self>, cx: &mut Context<'_>) -> Poll<std::io::Result<()>> {
        Pin::new(&mut self.io).poll_flush(cx)
    }

    fn poll_shutdown(mut self: Pin<&mut Self>, cx: &mut Context<'_>) -> Poll<std::io::Result<()>> {
        Pin::new(&mut self.io).poll_shutdown(cx)
    }
}

/// With `BENCH_LATENCY_DUMP=FILE`: one line per timed read, the frame's and the DIST's times on
/// CLOCK_MONOTONIC in ns (the clock `perf record -k CLOCK_MONOTONIC` stamps events with), to
/// look up what ran on the core during the slow ones.
fn dump(path: &str, frames: &[Instant], dists: &[Instant]) {
    let now = Instant::now();
    let mut ts = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: clock_gettime writes the struct given.
    unsafe { libc::clock_gettime(libc::CLOCK_MONOTONIC, &mut ts) };
    let now_ns = ts.tv_sec as i128 * 1_000_000_000 + ts.tv_nsec as i128;
    let mono = |t: &Instant| now_ns - now.duration_since(*t).as_nanos() as i128;
    let mut out = String::new();
    for (f, d) in frames.iter().zip(dists) {
        out += &format!("{} {}\n", mono(f), mono(d));
    }
    std::fs::write(path, out).expect("writing BENCH_LATENCY_DUMP");
}

fn percentile(sorted: &[f64], p: f64) -> f64 {
    let i = ((sorted.len() as f64 - 1.0) * p).round() as usize;
    sorted[i]
}

#[tokio::main(flavor = "current_thread")]
async fn main() {
    let mut args = std::env::args().skip(1);
    let reads: usize = args.next().map_or(10_000, |s| s.parse().expect("READS"));
    let rate: f64 = args
        .next()
        .map_or(170.0, |s| s.parse().expect("READS_PER_S"));
    let bin = args.next().map_or_else(
        || {
            let exe = std::env::current_exe().unwrap();
            // target/release/examples/bench_latency -> target/release/m6e-track
            exe.parent().unwrap().parent().unwrap().join("m6e-track")
        },
        std::path::PathBuf::from,
    );
    let dir = tempfile::tempdir().expect("a temporary directory");
    // BENCH_NF: the bank's size (default 200, the issue's).
    let n_f: usize = std::env::var("BENCH_NF").map_or(200, |s| s.parse().expect("BENCH_NF"));

    let (master, slave) = SerialStream::pair().expect("a pseudo-terminal");
    for fd in [master.as_raw_fd(), slave.as_raw_fd()] {
        // SAFETY: fcntl on an fd this process owns.
        assert_eq!(
            unsafe { libc::fcntl(fd, libc::F_SETFD, libc::FD_CLOEXEC) },
            0
        );
    }
    let port = slave.name().expect("the slave's path");
    let cfg = dir.path().join("m6e-track.toml");
    std::fs::write(
        &cfg,
        format!(
            r#"
[serial]
port = "{port}"
baud = 115200
[reader]
region = "EU3"
power_dbm = 27.0
frequencies_khz = [865700, 866300, 866900, 867500]
[[pair]]
name = "gripper"
probe_epc = "{PROBE}"
stale_after_s = 30.0
[pair.filter]
hypotheses = {n_f}
"#
        ),
    )
    .unwrap();

    let mut opts = FakeOptions::stationary(PROBE.parse::<Epc>().unwrap(), 0.04);
    opts.reads_per_s = rate;
    let mut tr = Trajectory::starting_at(0.0, 0.04);
    for _ in 0..200 {
        tr = tr
            .hold(1.0)
            .move_to(0.28, 0.02)
            .move_to(0.04, 0.02)
            .hold(1.0);
    }
    opts.trajectory = tr.build().unwrap();
    let frames = Arc::new(Mutex::new(Vec::with_capacity(reads + 2 * WARMUP)));
    let mute = Arc::new(AtomicBool::new(false));
    // The master's descriptor, duplicated, for [`Master`]; the SerialStream is dropped.
    // SAFETY: dup of a descriptor this process owns; the new one is owned by the OwnedFd.
    let master_fd = unsafe {
        let fd = libc::fcntl(master.as_raw_fd(), libc::F_DUPFD_CLOEXEC, 0);
        assert!(fd >= 0, "a duplicate of the master");
        <OwnedFd as std::os::fd::FromRawFd>::from_raw_fd(fd)
    };
    drop(master);
    let master = Master {
        // SAFETY: the File stays open inside the AsyncFd.
        fd: unsafe {
            AsyncFd::register_with_interest(std::fs::File::from(master_fd), Interest::READABLE)
        }
        .expect("registering the master"),
    };
    let stamped = Stamped {
        io: master,
        decoder: Decoder::module_to_host(),
        frames: frames.clone(),
        mute: mute.clone(),
    };
    let fake = tokio::spawn(async move {
        let mut f = FakeModule::new(opts);
        f.serve(stamped, None).await;
    });

    let sock = dir.path().join("m6e.sock");
    let mut child = std::process::Command::new(&bin)
        .arg("--config")
        .arg(&cfg)
        .arg("--socket")
        .arg(&sock)
        .stdout(std::process::Stdio::null())
        .spawn()
        .unwrap_or_else(|e| panic!("{}: {e}", bin.display()));

    // The client: connects as soon as the socket exists, notes when each DIST line is read.
    let dists = Arc::new(Mutex::new(Vec::with_capacity(reads + 2 * WARMUP)));
    let wait = line_client::ClientWait::from_env();
    let burner = line_client::burn_from_env();
    let client = {
        let dists = dists.clone();
        let sock = sock.clone();
        std::thread::spawn(move || {
            let t0 = Instant::now();
            let stream = loop {
                match std::os::unix::net::UnixStream::connect(&sock) {
                    Ok(s) => break s,
                    Err(_) if t0.elapsed() < Duration::from_secs(10) => {
                        std::thread::sleep(Duration::from_millis(1))
                    }
                    Err(e) => panic!("connecting to the socket: {e}"),
                }
            };
            line_client::read_lines(stream, wait, Duration::from_secs(2), |line, at| {
                if line.starts_with(br#"{"class":"DIST""#) {
                    dists.lock().unwrap().push(at);
                }
                false
            });
            cpu_time::thread_cpu_s()
        })
    };

    // BENCH_FAKE_NICE (default 19): the nice value of this thread, which runs the fake module
    // (the client thread and the daemon were started before and keep 0). The fake stands for
    // the reader, which in a deployment does not share the daemon's core: at 19 the pty's
    // worker and the daemon take the core as soon as a frame is written, instead of waiting
    // for the fake's own bookkeeping after the write (its timers and runtime, about 10 µs
    // here). They then run inside the write() call, so only the upper bound means anything.
    let fake_nice: i32 =
        std::env::var("BENCH_FAKE_NICE").map_or(19, |s| s.parse().expect("BENCH_FAKE_NICE"));
    if fake_nice != 0 {
        // SAFETY: setpriority on this thread's own id (Linux: per thread).
        let r = unsafe {
            libc::setpriority(libc::PRIO_PROCESS, libc::gettid() as libc::id_t, fake_nice)
        };
        assert_eq!(r, 0, "setpriority: {}", std::io::Error::last_os_error());
    }

    let want = reads + WARMUP;
    let started = Instant::now();
    let limit = Duration::from_secs_f64(want as f64 / rate * 2.0 + 30.0);
    while frames.lock().unwrap().len() < want {
        assert!(started.elapsed() < limit, "timed out");
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
    mute.store(true, Ordering::SeqCst);
    // Let the frames in flight come out as DIST lines.
    tokio::time::sleep(Duration::from_millis(500)).await;
    // The daemon's peak resident memory, before it exits.
    let hwm = std::fs::read_to_string(format!("/proc/{}/status", child.id()))
        .ok()
        .and_then(|s| {
            s.lines()
                .find(|l| l.starts_with("VmHWM:"))
                .map(|l| l["VmHWM:".len()..].trim().to_string())
        })
        .unwrap_or_else(|| "unknown".into());
    let daemon_cpu_s = cpu_time::proc_cpu_s(child.id());
    let dists_so_far = dists.lock().unwrap().len();
    // SAFETY: kill on the child's own pid.
    unsafe { libc::kill(child.id() as i32, libc::SIGTERM) };
    // Waited for without blocking the runtime: the fake must still answer the daemon's stop.
    while matches!(child.try_wait(), Ok(None)) {
        tokio::time::sleep(Duration::from_millis(10)).await;
    }
    let client_cpu_s = client.join().unwrap_or(0.0);
    fake.abort();
    drop(slave);

    let frames = frames.lock().unwrap().clone();
    let dists = dists.lock().unwrap().clone();
    if frames.len() != dists.len() {
        eprintln!(
            "bench_latency: {} tag frames written but {} DIST lines read: cannot pair them",
            frames.len(),
            dists.len()
        );
        std::process::exit(1);
    }
    let us = |from: &Instant, to: &Instant| {
        if to >= from {
            to.duration_since(*from).as_secs_f64() * 1e6
        } else {
            -(from.duration_since(*to).as_secs_f64() * 1e6)
        }
    };
    let timed: Vec<((Instant, Instant), Instant)> = frames
        .iter()
        .copied()
        .zip(dists.iter().copied())
        .skip(WARMUP)
        .collect();
    // A DIST read before its frame's write() was even called can only be a pairing off by one
    // (which would make about every DIST early or late by a whole read interval).
    let before_call = timed.iter().filter(|((c, _), d)| d < c).count();
    if before_call > 0 {
        eprintln!(
            "bench_latency: {before_call} of {} DIST lines read before their frame was written: \
             the pairing is wrong",
            timed.len()
        );
        std::process::exit(1);
    }
    if let Ok(path) = std::env::var("BENCH_LATENCY_DUMP") {
        let calls: Vec<Instant> = frames.iter().map(|f| f.0).collect();
        dump(&path, &calls[WARMUP..], &dists[WARMUP..]);
    }
    let sorted = |mut v: Vec<f64>| {
        v.sort_by(|a, b| a.partial_cmp(b).unwrap());
        v
    };
    let from_call = sorted(timed.iter().map(|((c, _), d)| us(c, d)).collect());
    let from_return_signed: Vec<f64> = timed.iter().map(|((_, r), d)| us(r, d)).collect();
    let inside_call = from_return_signed.iter().filter(|&&x| x < 0.0).count();
    let from_return = sorted(from_return_signed.iter().map(|&x| x.max(0.0)).collect());
    let write_call = sorted(timed.iter().map(|((c, r), _)| us(c, r)).collect());
    latency_append::append(
        timed
            .iter()
            .map(|((c, r), d)| (us(c, d), us(r, d).max(0.0))),
    );
    println!(
        "added latency, tag frame's last byte into the pty -> DIST line read on the socket \
         (n_f = {n_f}, {rate:.0} reads/s, {} reads timed after {WARMUP} warm-up): \
         p50 {:.0} µs, p99 {:.0} µs, max {:.0} µs, from the fake's write() call (upper bound; \
         fake at nice {fake_nice}; {}{})",
        from_call.len(),
        percentile(&from_call, 0.5),
        percentile(&from_call, 0.99),
        from_call.last().unwrap(),
        wait.describe(),
        std::env::var("BENCH_CPU_LATENCY_US")
            .map(|us| format!("; the daemon holding the CPUs' wake-up latency at {us} µs"))
            .unwrap_or_default(),
    );
    println!(
        "  from the write()'s return (lower bound): p50 {:.0} µs, p99 {:.0} µs, max {:.0} µs; \
         {inside_call} DIST read inside the write() call (counted 0); the call itself took \
         p50 {:.0} µs, p99 {:.0} µs",
        percentile(&from_return, 0.5),
        percentile(&from_return, 0.99),
        from_return.last().unwrap(),
        percentile(&write_call, 0.5),
        percentile(&write_call, 0.99),
    );
    // A polling client, or a burner, spins on another CPU: its time is not the harness's
    // share of this core.
    let burnt_s = burner
        .as_ref()
        .map_or(0.0, |b| f64::from_bits(b.load(Ordering::Relaxed)));
    let harness_cpu_s = match wait {
        line_client::ClientWait::Blocking => cpu_time::self_cpu_s() - burnt_s,
        line_client::ClientWait::Polling { .. } => cpu_time::self_cpu_s() - client_cpu_s - burnt_s,
    };
    if let Some(cpu) = daemon_cpu_s {
        println!(
            "CPU per read (whole run, {dists_so_far} DIST): daemon {:.1} µs, this harness (fake \
             module + client) {:.1} µs: on one core the harness's share is part of the latency{}",
            cpu / dists_so_far as f64 * 1e6,
            harness_cpu_s / dists_so_far as f64 * 1e6,
            match (wait, burner.is_some()) {
                (line_client::ClientWait::Blocking, false) => "",
                _ => " (the spinning on the other CPU not counted)",
            }
        );
    }
    println!(
        "live daemon's peak resident memory (VmHWM, n_f = 200, socket client attached): {hwm}"
    );
}

//! The floor under `bench_latency`: the same path (bytes written into a pty's master, read by
//! another process on the slave, a line written to a UNIX socket, read by a client thread back
//! in the first process) with nothing in between: the relay reads the slave with a blocking
//! `read(2)` and writes one 200-byte line per read. What `bench_latency` measures above this is
//! the daemon's own cost (decoding, the bank step, formatting, its tasks' wake-ups).
//!
//! `cargo run --release --example bench_latency_floor -- [WRITES [WRITES_PER_S]]`
//! (defaults 10000 writes of a 60-byte frame at 170/s). Run it under the same `taskset` as
//! `bench_latency` to compare. Prints p50 / p99 / max, from the write() call (as
//! `bench_latency`'s judged figure) and from its return. `FLOOR_RELAY=tokio` relays through
//! tokio-serial on a current-thread runtime instead (what the runtime's dispatch adds);
//! `BENCH_LATENCY_APPEND=FILE` appends each write's two latencies (µs) to FILE;
//! `BENCH_CLIENT_CPU` and `BENCH_BURN_CPU` as for `bench_latency` (`common/line_client.rs`);
//! `BENCH_CPU_LATENCY_US=N` holds the CPUs' wake-up latency at N µs for the run, as the daemon
//! does with `serial.cpu_latency_us` (`m6e_track::cpu_latency`).

#[path = "common/cpu_time.rs"]
mod cpu_time;
#[path = "common/latency_append.rs"]
mod latency_append;
#[path = "common/line_client.rs"]
mod line_client;

use std::io::{Read, Write};
use std::os::fd::{FromRawFd, OwnedFd};
use std::os::unix::net::{UnixListener, UnixStream};
use std::time::{Duration, Instant};

const WARMUP: usize = 200;
const FRAME_BYTES: usize = 60;

fn percentile(sorted: &[f64], p: f64) -> f64 {
    sorted[((sorted.len() as f64 - 1.0) * p).round() as usize]
}

/// The relay: `bench_latency_floor relay SLAVE_PATH SOCKET_PATH`.
fn relay(slave: &str, sock: &str) {
    let mut port = std::fs::OpenOptions::new()
        .read(true)
        .write(true)
        .open(slave)
        .expect("the pty's slave");
    // Raw mode, as a serial driver would set it.
    // SAFETY: termios calls on an fd this process owns, with a zeroed struct filled by tcgetattr.
    unsafe {
        use std::os::fd::AsRawFd;
        let mut t: libc::termios = std::mem::zeroed();
        assert_eq!(libc::tcgetattr(port.as_raw_fd(), &mut t), 0);
        libc::cfmakeraw(&mut t);
        t.c_cc[libc::VMIN] = 1;
        t.c_cc[libc::VTIME] = 0;
        assert_eq!(libc::tcsetattr(port.as_raw_fd(), libc::TCSANOW, &t), 0);
    }
    let listener = UnixListener::bind(sock).expect("the socket");
    let (mut client, _) = listener.accept().expect("a client");
    let line = {
        let mut l = vec![b'x'; 199];
        l.push(b'\n');
        l
    };
    let mut buf = [0u8; 4096];
    let mut pending = 0usize;
    loop {
        match port.read(&mut buf) {
            Ok(0) | Err(_) => return,
            Ok(n) => {
                // One line per whole frame, as the daemon gives one DIST per tag frame.
                pending += n;
                while pending >= FRAME_BYTES {
                    pending -= FRAME_BYTES;
                    if client.write_all(&line).is_err() {
                        return;
                    }
                }
            }
        }
    }
}

/// The relay through tokio: `bench_latency_floor relay-tokio SLAVE_PATH SOCKET_PATH`. The port
/// is opened as the daemon opens it (tokio-serial, raw 8N1), the client written with a
/// non-blocking write as the daemon's socket does.
fn relay_tokio(slave: &str, sock: &str) {
    use tokio::io::AsyncReadExt;
    use tokio_serial::SerialPortBuilderExt;
    let rt = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .unwrap();
    rt.block_on(async {
        let mut port = tokio_serial::new(slave, 115_200)
            .open_native_async()
            .expect("the pty's slave");
        let listener = tokio::net::UnixListener::bind(sock).expect("the socket");
        let (client, _) = listener.accept().await.expect("a client");
        let client = client.into_std().unwrap();
        let mut line = vec![b'x'; 199];
        line.push(b'\n');
        let mut buf = [0u8; 4096];
        let mut pending = 0usize;
        loop {
            match AsyncReadExt::read(&mut port, &mut buf).await {
                Ok(0) | Err(_) => return,
                Ok(n) => {
                    pending += n;
                    while pending >= FRAME_BYTES {
                        pending -= FRAME_BYTES;
                        if (&client).write_all(&line).is_err() {
                            return;
                        }
                    }
                }
            }
        }
    });
}

fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    match args.first().map(String::as_str) {
        Some("relay") => return relay(&args[1], &args[2]),
        Some("relay-tokio") => return relay_tokio(&args[1], &args[2]),
        _ => {}
    }
    // FLOOR_RELAY=tokio: the relay reads the pty through tokio-serial on a current-thread
    // runtime, as the daemon does: what the runtime's dispatch adds to the floor.
    let tokio_relay = std::env::var("FLOOR_RELAY").is_ok_and(|v| v == "tokio");
    let writes: usize = args.first().map_or(10_000, |s| s.parse().expect("WRITES"));
    let rate: f64 = args
        .get(1)
        .map_or(170.0, |s| s.parse().expect("WRITES_PER_S"));

    // SAFETY: openpty with out-pointers to locals; the fds are then owned here.
    let (master, slave_path) = unsafe {
        let (mut m, mut s) = (0, 0);
        let mut name = [0 as libc::c_char; 128];
        assert_eq!(
            libc::openpty(
                &mut m,
                &mut s,
                name.as_mut_ptr(),
                std::ptr::null(),
                std::ptr::null()
            ),
            0
        );
        let path = std::ffi::CStr::from_ptr(name.as_ptr())
            .to_string_lossy()
            .into_owned();
        libc::close(s);
        (OwnedFd::from_raw_fd(m), path)
    };
    let mut master = std::fs::File::from(master);
    let dir = tempfile::tempdir().expect("a temporary directory");
    let sock = dir.path().join("floor.sock");
    let mut relay_cmd = match std::env::var("FLOOR_RELAY_CPUS") {
        Ok(cpus) => {
            let mut c = std::process::Command::new("taskset");
            c.arg("-c").arg(cpus).arg(std::env::current_exe().unwrap());
            c
        }
        Err(_) => std::process::Command::new(std::env::current_exe().unwrap()),
    };
    let mut child = relay_cmd
        .arg(if tokio_relay { "relay-tokio" } else { "relay" })
        .arg(&slave_path)
        .arg(&sock)
        .spawn()
        .expect("the relay");
    let t0 = Instant::now();
    let stream = loop {
        match UnixStream::connect(&sock) {
            Ok(s) => break s,
            Err(_) if t0.elapsed() < Duration::from_secs(10) => {
                std::thread::sleep(Duration::from_millis(1))
            }
            Err(e) => panic!("connecting to the relay: {e}"),
        }
    };
    let total = writes + WARMUP;
    // The daemon's request, made here for the relay (the kernel's limit is for every CPU).
    let cpu_latency = std::env::var("BENCH_CPU_LATENCY_US").ok().map(|us| {
        let us = us.parse().expect("BENCH_CPU_LATENCY_US: microseconds");
        m6e_track::cpu_latency::CpuLatencyRequest::hold(us).unwrap_or_else(|e| panic!("{e}"))
    });
    let wait = line_client::ClientWait::from_env();
    let _burner = line_client::burn_from_env();
    let reader = std::thread::spawn(move || {
        let mut at = Vec::with_capacity(total);
        line_client::read_lines(stream, wait, Duration::from_secs(10), |_, t| {
            at.push(t);
            at.len() == total
        });
        at
    });
    let frame = [0x5au8; FRAME_BYTES];
    let period = Duration::from_secs_f64(1.0 / rate);
    let mut sent = Vec::with_capacity(total);
    let start = Instant::now();
    for k in 0..total {
        let due = start + period * k as u32;
        if let Some(wait) = due.checked_duration_since(Instant::now()) {
            std::thread::sleep(wait);
        }
        let call = Instant::now();
        master.write_all(&frame).expect("writing the pty");
        sent.push((call, Instant::now()));
    }
    let got = reader.join().unwrap();
    // The relay's CPU per line (to set against the daemon's in bench_latency), before it exits.
    let relay_cpu_s = cpu_time::proc_cpu_s(child.id());
    let _ = child.kill();
    let _ = child.wait();
    assert_eq!(got.len(), sent.len(), "every write gives one line");
    let latencies = |from_call: bool| {
        let mut lat: Vec<f64> = sent
            .iter()
            .zip(&got)
            .skip(WARMUP)
            .map(|((c, r), g)| {
                let s = if from_call { c } else { r };
                g.saturating_duration_since(*s).as_secs_f64() * 1e6
            })
            .collect();
        lat.sort_by(|a, b| a.partial_cmp(b).unwrap());
        lat
    };
    let (call, ret) = (latencies(true), latencies(false));
    // As bench_latency's: per write, µs from the call and from the return (≥ 0).
    let us = |s: &Instant, g: &Instant| g.saturating_duration_since(*s).as_secs_f64() * 1e6;
    latency_append::append(
        sent.iter()
            .zip(&got)
            .skip(WARMUP)
            .map(|((c, r), g)| (us(c, g), us(r, g))),
    );
    println!(
        "floor{}: pty write -> relay process -> UNIX socket line read ({writes} writes at \
         {rate:.0}/s): p50 {:.0} µs, p99 {:.0} µs, max {:.0} µs from the write() call (as \
         bench_latency's upper bound); from its return p50 {:.0} µs, p99 {:.0} µs; {}{}",
        if tokio_relay { " (tokio relay)" } else { "" },
        percentile(&call, 0.5),
        percentile(&call, 0.99),
        call.last().unwrap(),
        percentile(&ret, 0.5),
        percentile(&ret, 0.99),
        wait.describe(),
        cpu_latency.as_ref().map_or(String::new(), |held| format!(
            "; the CPUs' wake-up latency held at {} µs",
            held.latency_us()
        )),
    );
    if let Some(cpu) = relay_cpu_s {
        println!(
            "CPU per line (whole run, {} lines): relay {:.1} µs",
            got.len(),
            cpu / got.len() as f64 * 1e6
        );
    }
}

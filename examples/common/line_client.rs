//! The socket client of the latency benchmarks (`bench_latency`, `bench_latency_floor`): reads
//! lines from a UNIX stream socket and notes when each one was read.
//!
//! Two ways, by `BENCH_CLIENT_CPU`:
//! - unset: a blocking read on the benchmark's own core (what a client that sleeps on the
//!   socket sees: the line's latency plus the client's own wake-up, on the daemon's core);
//! - `BENCH_CLIENT_CPU=N`: the client moves itself to CPU N and polls the socket without
//!   sleeping, at the lowest priority (`SCHED_IDLE`, so anything else on that CPU, the pty's
//!   worker say, runs first). It then sees a line within one poll of its becoming readable
//!   (a non-blocking read that finds nothing and the clock: 0.33 µs here, measured with a C
//!   loop of a million), and the daemon's write wakes nobody: the time to "readable on the socket" (the
//!   issue's end point), without the client's wake-up.

use std::io::{ErrorKind, Read};
use std::os::unix::net::UnixStream;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

/// How the client waits for the socket (see the module's doc).
#[derive(Debug, Clone, Copy)]
pub enum ClientWait {
    Blocking,
    Polling { cpu: usize },
}

impl ClientWait {
    /// From `BENCH_CLIENT_CPU`.
    pub fn from_env() -> ClientWait {
        match std::env::var("BENCH_CLIENT_CPU") {
            Ok(s) => ClientWait::Polling {
                cpu: s.parse().expect("BENCH_CLIENT_CPU: a CPU number"),
            },
            Err(_) => ClientWait::Blocking,
        }
    }

    /// For the benchmarks' output.
    pub fn describe(self) -> String {
        let client = match self {
            ClientWait::Blocking => "client sleeping on the socket, same core".into(),
            ClientWait::Polling { cpu } => format!("client polling the socket on CPU {cpu}"),
        };
        match std::env::var("BENCH_BURN_CPU") {
            Ok(cpu) => format!("{client}; CPU {cpu} kept busy by a burner"),
            Err(_) => client,
        }
    }
}

/// `BENCH_BURN_CPU=N`: a thread that spins on CPU N at `SCHED_IDLE` for the whole run and does
/// nothing else. A control for the polling client: it keeps the other CPU just as busy, with
/// the client asleep on the daemon's core, so that what the polling client changes by keeping
/// a CPU busy is told apart from what it changes by not sleeping.
/// Returns the burner's CPU time so far (seconds, as `f64` bits, updated every few ms), to
/// leave out of the harness's CPU per read.
pub fn burn_from_env() -> Option<Arc<AtomicU64>> {
    let s = std::env::var("BENCH_BURN_CPU").ok()?;
    let cpu: usize = s.parse().expect("BENCH_BURN_CPU: a CPU number");
    let spent = Arc::new(AtomicU64::new(0));
    let out = spent.clone();
    std::thread::spawn(move || {
        move_to_idle_on(cpu);
        loop {
            for _ in 0..1 << 16 {
                std::hint::spin_loop();
            }
            spent.store(super::cpu_time::thread_cpu_s().to_bits(), Ordering::Relaxed);
        }
    });
    Some(out)
}

/// Moves the calling thread to `cpu` at `SCHED_IDLE`.
fn move_to_idle_on(cpu: usize) {
    // SAFETY: a zeroed cpu_set_t filled with CPU_SET, and sched_* on this thread (pid 0).
    unsafe {
        let mut set: libc::cpu_set_t = std::mem::zeroed();
        libc::CPU_SET(cpu, &mut set);
        let r = libc::sched_setaffinity(0, std::mem::size_of::<libc::cpu_set_t>(), &set);
        assert_eq!(
            r,
            0,
            "moving to CPU {cpu}: {}",
            std::io::Error::last_os_error()
        );
        let param = libc::sched_param { sched_priority: 0 };
        let r = libc::sched_setscheduler(0, libc::SCHED_IDLE, &param);
        assert_eq!(r, 0, "SCHED_IDLE: {}", std::io::Error::last_os_error());
    }
}

/// Reads `stream` until end of file, an error, or `idle` without a byte, calling
/// `on_line(line, read_at)` for every whole line (without its newline) until it returns true.
/// A line is stamped when the read that completed it returned.
pub fn read_lines(
    mut stream: UnixStream,
    wait: ClientWait,
    idle: Duration,
    mut on_line: impl FnMut(&[u8], Instant) -> bool,
) {
    match wait {
        ClientWait::Blocking => stream.set_read_timeout(Some(idle)).unwrap(),
        ClientWait::Polling { cpu } => {
            move_to_idle_on(cpu);
            stream.set_nonblocking(true).unwrap();
        }
    }
    let mut buf = vec![0u8; 1 << 16];
    let mut have = 0usize;
    let mut last_byte = Instant::now();
    loop {
        if have == buf.len() {
            buf.resize(2 * buf.len(), 0);
        }
        let n = match stream.read(&mut buf[have..]) {
            Ok(0) => return,
            Ok(n) => n,
            Err(e) if e.kind() == ErrorKind::WouldBlock => {
                if last_byte.elapsed() > idle {
                    return;
                }
                std::hint::spin_loop();
                continue;
            }
            Err(e) if e.kind() == ErrorKind::Interrupted => continue,
            Err(_) => return,
        };
        let at = Instant::now();
        last_byte = at;
        let end = have + n;
        let mut start = 0;
        for i in have..end {
            if buf[i] == b'\n' {
                if on_line(&buf[start..i], at) {
                    return;
                }
                start = i + 1;
            }
        }
        buf.copy_within(start..end, 0);
        have = end - start;
    }
}

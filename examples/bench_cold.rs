//! What a read costs with cold caches, stage by stage: the live daemon sleeps about 6 ms between
//! two reads, and on this VM the core's caches have lost its working set by then (a wake-up
//! reads each line back from far away: 500 lines cost 19.7 µs after such a sleep, 0.4 µs hot;
//! benches/PERFORMANCE.md). So what a read's path costs live is mostly how much code and data
//! it touches, which the hot benchmarks do not show. This replays a capture record by record
//! four times: hot; with the core's caches (L1, L2: `EVICT_MB`, default 8) overwritten before
//! every record; and asleep `SLEEP_US` (default 5900, the gap at 170 reads/s) before every
//! record, as the live daemon is; and asleep as long but woken every `REHEARSE_US` (default
//! 1000) to rehearse the last read ([`m6e_track::pipeline::Rehearsal`], the daemon's
//! `serial.keep_warm_us`). It prints per stage the p50 / p99 µs over the records that
//! gave a `DIST`, how many took over 100 µs, and how much of the time the thread was not on the
//! CPU (wall time minus its CPU time: what the host took). The slept figures move with the
//! machine's hour as the live ones do (benches/PERFORMANCE.md, fifth round):
//!
//! - `reads`: bytes to reads-stage events (the decoder, [`m6e_track::reads::ReadPipeline`]);
//! - `pipeline`: events to output objects (the tracker, the bank step, the objects);
//! - `json`: the objects serialised, as [`m6e_track::output::socket::Server::publish`] does;
//! - `send`: the line written to a UNIX socket (a socket pair, read back after the timing).
//!
//! `cargo run --release --example bench_cold -- [CAPTURE]` (default `fixtures/run1.bin`, with
//! its header's configuration and n_f = `BENCH_NF`, default 200). Not a CI step; run it pinned
//! (`taskset -c 1`). Its figures are for comparing builds; the live figure is `bench_latency`'s.

#[path = "common/capture.rs"]
mod capture;

use std::time::Instant;

/// Per-record timings, µs: reads, pipeline, json, send.
type Stages = [f64; 4];

#[derive(Clone, Copy, PartialEq)]
enum Mode {
    /// Back to back.
    Hot,
    /// The caches overwritten before each record.
    Cold,
    /// SLEEP_US asleep before each record, as the live daemon between reads.
    Slept,
    /// The same time asleep, but woken every REHEARSE_US (default 1000) to rehearse the last
    /// read ([`m6e_track::pipeline::Rehearsal`]), as the live daemon does while streaming.
    Rehearsed,
    /// SLEEP_US asleep, then the read's working set asked for at once before the read
    /// ([`m6e_track::prefetch`]), as the live daemon does when the line becomes readable.
    Prefetched,
}

impl Mode {
    fn name(self) -> &'static str {
        match self {
            Mode::Hot => "hot",
            Mode::Cold => "cold",
            Mode::Slept => "slept",
            Mode::Rehearsed => "rehrsd",
            Mode::Prefetched => "prefch",
        }
    }
}

/// This thread's CPU time, µs (which on this VM leaves out time the host took the vCPU).
fn thread_cpu_us() -> f64 {
    let mut ts = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: a valid timespec to write into.
    let r = unsafe { libc::clock_gettime(libc::CLOCK_THREAD_CPUTIME_ID, &mut ts) };
    assert_eq!(r, 0);
    ts.tv_sec as f64 * 1e6 + ts.tv_nsec as f64 * 1e-3
}

fn percentile(sorted: &[f64], p: f64) -> f64 {
    sorted[((sorted.len() as f64 - 1.0) * p).round() as usize]
}

fn main() {
    let path = std::env::args()
        .nth(1)
        .unwrap_or_else(|| "fixtures/run1.bin".into());
    let n_f: u32 = std::env::var("BENCH_NF").map_or(200, |s| s.parse().expect("BENCH_NF"));
    let evict_mb: usize = std::env::var("EVICT_MB").map_or(8, |s| s.parse().expect("EVICT_MB"));
    let (header, cfg, records) = capture::load(&path, n_f);

    let sleep_us: u64 = std::env::var("SLEEP_US").map_or(5900, |s| s.parse().expect("SLEEP_US"));
    let mut evict = vec![0u8; evict_mb << 20];
    let mut results = Vec::new();
    let rehearse_us: u64 =
        std::env::var("REHEARSE_US").map_or(1000, |s| s.parse().expect("REHEARSE_US"));
    // The rehearsals' own cost (rehearsed mode): µs in all, and how many.
    let mut rehearsals = (0.0f64, 0u64);
    for mode in [
        Mode::Hot,
        Mode::Cold,
        Mode::Slept,
        Mode::Rehearsed,
        Mode::Prefetched,
    ] {
        let mut read_path = capture::ReadPath::new(&header, &cfg);
        let mut timed: Vec<Stages> = Vec::new();
        // Per timed record: wall time minus this thread's CPU time over the four stages, µs.
        let mut off_cpu: Vec<f64> = Vec::new();
        for (k, rec) in records.iter().enumerate() {
            if mode == Mode::Slept || mode == Mode::Prefetched {
                std::thread::sleep(std::time::Duration::from_micros(sleep_us));
            }
            if mode == Mode::Rehearsed {
                // A rehearsal after each REHEARSE_US asleep but the last stretch: the read
                // comes up to REHEARSE_US after the last rehearsal, as live (5900 = 5 x 1000 +
                // 900: 900 µs here), not right after one.
                let mut left = sleep_us;
                while left > 0 {
                    let step = left.min(rehearse_us);
                    std::thread::sleep(std::time::Duration::from_micros(step));
                    left -= step;
                    if left == 0 {
                        break;
                    }
                    let t = Instant::now();
                    read_path.rehearse();
                    rehearsals.0 += t.elapsed().as_secs_f64() * 1e6;
                    rehearsals.1 += 1;
                }
            }
            if mode == Mode::Cold {
                // Overwrite the core's caches: one write per 64-byte line, a different value
                // each time so that nothing can be skipped.
                for i in (0..evict.len()).step_by(64) {
                    evict[i] = evict[i].wrapping_add(k as u8 | 1);
                }
            }
            let cpu0 = thread_cpu_us();
            let t0 = Instant::now();
            if mode == Mode::Prefetched {
                read_path.prefetch();
            }
            read_path.reads(rec);
            let t1 = Instant::now();
            read_path.pipeline();
            let t2 = Instant::now();
            let dist = read_path.json();
            let t3 = Instant::now();
            read_path.send();
            let t4 = Instant::now();
            let cpu4 = thread_cpu_us();
            read_path.drain();
            if dist {
                let us = |a: Instant, b: Instant| b.duration_since(a).as_secs_f64() * 1e6;
                timed.push([us(t0, t1), us(t1, t2), us(t2, t3), us(t3, t4)]);
                off_cpu.push((us(t0, t4) - (cpu4 - cpu0)).max(0.0));
            }
        }
        results.push((mode, timed, off_cpu));
    }
    std::hint::black_box(&evict);

    println!(
        "cost per read that gave a DIST, µs, p50 / p99 ({path}, n_f = {n_f}, caches overwritten \
         with {evict_mb} MB before each record when cold)"
    );
    println!(
        "{:<6} {:>6} {:>15} {:>15} {:>15} {:>15} {:>15}",
        "", "reads", "reads stage", "pipeline", "json", "send", "total"
    );
    for (mode, timed, off_cpu) in &results {
        let mut cols = Vec::new();
        for s in 0..5 {
            let mut v: Vec<f64> = timed
                .iter()
                .map(|t| if s == 4 { t.iter().sum() } else { t[s] })
                .collect();
            v.sort_by(|a, b| a.partial_cmp(b).unwrap());
            cols.push(format!(
                "{:>6.2} / {:>6.2}",
                percentile(&v, 0.5),
                percentile(&v, 0.99)
            ));
        }
        println!("{:<6} {:>6} {}", mode.name(), timed.len(), cols.join(" "));
        let mut off = off_cpu.clone();
        off.sort_by(|a, b| a.partial_cmp(b).unwrap());
        let slow = timed
            .iter()
            .filter(|t| t.iter().sum::<f64>() > 100.0)
            .count();
        println!(
            "{:<6} {:>6} over 100 µs: {slow} ({:.2} %); not on the CPU (wall minus the thread's CPU time): p99 {:.1} µs, max {:.1} µs",
            "",
            "",
            100.0 * slow as f64 / timed.len().max(1) as f64,
            percentile(&off, 0.99),
            off.last().copied().unwrap_or(0.0)
        );
    }
    println!(
        "rehearsed: one every {rehearse_us} µs asleep, {} in all, {:.2} µs each (mean)",
        rehearsals.1,
        rehearsals.0 / rehearsals.1.max(1) as f64
    );
}

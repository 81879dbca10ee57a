//! What a gap between reads does to a working set on this machine, without the daemon: a chain
//! of `LINES` dependent loads (default 1100, about what a read's path touches), `PER_PAGE` lines
//! (default 13) on each 4 KiB page used, is walked once after each gap of `GAP_US` (default
//! 5900, the time between reads at 170/s), `TRIALS` times (default 400), and the walk is timed.
//! What the thread does during the gap is the variable, one line of figures each:
//!
//! - `asleep`: one sleep (the vCPU halts, as the idle daemon's does);
//! - `spinning`: a busy wait (the vCPU never halts);
//! - `ticking`: woken every `EVERY_US` (default 1000) with nothing done;
//! - `refreshed`: woken every `EVERY_US` to walk the chain (what `serial.keep_warm_us` does for
//!   the daemon's read path);
//! - `refreshed once`: one walk `EVERY_US` before the timed one.
//!
//! `cargo run --release --example bench_gap` (pinned: `taskset -c 1`). Not a CI step (about
//! 15 s). benches/PERFORMANCE.md, sixth round, has what it showed.

use std::time::{Duration, Instant};

fn env(name: &str, default: usize) -> usize {
    std::env::var(name).map_or(default, |s| s.parse().expect(name))
}

/// A random cyclic chain through `lines` cache lines, `per_page` of them on every third page
/// (so that neighbouring pages are not prefetched), in a buffer of its own.
struct Chain {
    buf: Vec<usize>,
    start: usize,
    lines: usize,
    per_page: usize,
}

impl Chain {
    fn new(lines: usize, per_page: usize) -> Chain {
        const WORDS_PER_LINE: usize = 64 / std::mem::size_of::<usize>();
        const WORDS_PER_PAGE: usize = 4096 / std::mem::size_of::<usize>();
        let slot = |i: usize| (i / per_page) * 3 * WORDS_PER_PAGE + (i % per_page) * WORDS_PER_LINE;
        let mut buf = vec![0usize; slot(lines - 1) + WORDS_PER_LINE];
        // A fixed shuffle (xorshift), so that runs compare.
        let mut order: Vec<usize> = (0..lines).collect();
        let mut x = 0x9E37_79B9_7F4A_7C15u64;
        for i in (1..lines).rev() {
            x ^= x << 13;
            x ^= x >> 7;
            x ^= x << 17;
            order.swap(i, (x % (i as u64 + 1)) as usize);
        }
        for k in 0..lines {
            buf[slot(order[k])] = slot(order[(k + 1) % lines]);
        }
        Chain {
            start: slot(order[0]),
            buf,
            lines,
            per_page,
        }
    }

    /// Asks for every line of the chain at once, in address order, without waiting for any:
    /// the misses overlap, where the walk's are one after another.
    fn prefetch(&self) {
        const WORDS_PER_LINE: usize = 64 / std::mem::size_of::<usize>();
        const WORDS_PER_PAGE: usize = 4096 / std::mem::size_of::<usize>();
        for i in 0..self.lines {
            let slot =
                (i / self.per_page) * 3 * WORDS_PER_PAGE + (i % self.per_page) * WORDS_PER_LINE;
            prefetch_line(self.buf[slot..].as_ptr().cast());
        }
    }

    fn walk(&self) -> usize {
        let mut i = self.start;
        for _ in 0..self.lines {
            i = self.buf[i];
        }
        std::hint::black_box(i)
    }
}

/// A hint that the line at `p` will be read soon; it does not wait, and it cannot fault.
#[inline(always)]
fn prefetch_line(p: *const i8) {
    #[cfg(target_arch = "x86_64")]
    // SAFETY: a prefetch is a hint: it reads nothing into the program and never faults.
    unsafe {
        std::arch::x86_64::_mm_prefetch(p, std::arch::x86_64::_MM_HINT_T0)
    };
    #[cfg(not(target_arch = "x86_64"))]
    let _ = p;
}

fn percentile(sorted: &[f64], p: f64) -> f64 {
    sorted[((sorted.len() as f64 - 1.0) * p).round() as usize]
}

fn main() {
    let lines = env("LINES", 1100);
    let per_page = env("PER_PAGE", 13).clamp(1, 64);
    let gap = Duration::from_micros(env("GAP_US", 5900) as u64);
    let every = Duration::from_micros(env("EVERY_US", 1000) as u64);
    let trials = env("TRIALS", 400);
    let chain = Chain::new(lines, per_page);
    println!(
        "a chain of {lines} dependent loads, {per_page} lines per 4 KiB page used, walked after \
         each gap of {} µs; µs per walk",
        gap.as_micros()
    );
    let modes: [(&str, &dyn Fn()); 5] = [
        ("asleep", &|| std::thread::sleep(gap)),
        ("spinning", &|| {
            let end = Instant::now() + gap;
            while Instant::now() < end {
                std::hint::spin_loop();
            }
        }),
        ("ticking", &|| {
            let end = Instant::now() + gap;
            while Instant::now() + every < end {
                std::thread::sleep(every);
            }
            std::thread::sleep(end.saturating_duration_since(Instant::now()));
        }),
        ("refreshed", &|| {
            let end = Instant::now() + gap;
            while Instant::now() + every < end {
                std::thread::sleep(every);
                chain.walk();
            }
            std::thread::sleep(end.saturating_duration_since(Instant::now()));
        }),
        ("refreshed once", &|| {
            std::thread::sleep(gap.saturating_sub(every));
            chain.walk();
            std::thread::sleep(every.min(gap));
        }),
    ];
    println!("hot (back to back): {:.1}", {
        let mut v: Vec<f64> = (0..trials)
            .map(|_| {
                let t = Instant::now();
                chain.walk();
                t.elapsed().as_secs_f64() * 1e6
            })
            .collect();
        v.sort_by(|a, b| a.partial_cmp(b).unwrap());
        percentile(&v, 0.5)
    });
    let asleep = || std::thread::sleep(gap);
    let runs = modes
        .iter()
        .map(|&(name, wait)| (name, wait, false))
        .chain([("asleep, prefetched", &asleep as &dyn Fn(), true)]);
    for (name, wait, prefetched) in runs {
        let mut v: Vec<f64> = (0..trials)
            .map(|_| {
                wait();
                let t = Instant::now();
                if prefetched {
                    chain.prefetch();
                }
                chain.walk();
                t.elapsed().as_secs_f64() * 1e6
            })
            .collect();
        v.sort_by(|a, b| a.partial_cmp(b).unwrap());
        println!(
            "{name:<19} p10 {:>7.1}  p50 {:>7.1}  p90 {:>7.1}  p99 {:>7.1}",
            percentile(&v, 0.1),
            percentile(&v, 0.5),
            percentile(&v, 0.9),
            percentile(&v, 0.99)
        );
    }
}

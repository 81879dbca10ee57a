//! `BENCH_LATENCY_APPEND=FILE` for the latency benchmarks (`bench_latency`, `bench_latency_floor`):
//! one line per timed read, µs from the write() call and µs from its return, appended so that
//! scripts/bench.sh can pool percentiles over several runs (LATENCY_ROUNDS).

use std::io::Write;

/// Appends `(from the call, from the return)` pairs, µs, to the file `BENCH_LATENCY_APPEND`
/// names, if it is set.
pub fn append(latencies_us: impl Iterator<Item = (f64, f64)>) {
    let Ok(path) = std::env::var("BENCH_LATENCY_APPEND") else {
        return;
    };
    let mut out = String::new();
    for (call, ret) in latencies_us {
        out += &format!("{call:.1} {ret:.1}\n");
    }
    std::fs::OpenOptions::new()
        .create(true)
        .append(true)
        .open(&path)
        .and_then(|mut f| f.write_all(out.as_bytes()))
        .expect("appending to BENCH_LATENCY_APPEND");
}

//! A capture replayed record by record in the benchmarks (`bench_cold`, `bench_working_set`):
//! its records, its header and its configuration with n_f set.

use std::path::Path;

use m6e_track::capture::{Header, Record};
use m6e_track::config::Config;

/// The capture at `path`, whole, with the configuration its header carries and every pair's
/// n_f set to `n_f`.
pub fn load(path: &str, n_f: u32) -> (Header, Config, Vec<Record>) {
    let mut reader = m6e_track::replay::open(Path::new(path)).expect("the capture");
    let header = reader.header().clone();
    let loaded = m6e_track::config::load_from(
        None,
        Some((path, &header.text)),
        Path::new("/nonexistent/m6e-track.toml"),
    )
    .expect("the capture's configuration");
    let mut cfg = loaded.config;
    for p in &mut cfg.pairs {
        p.filter.hypotheses = n_f;
    }
    let mut records = Vec::new();
    while let Some(r) = reader.next_record().expect("reading the capture") {
        records.push(r);
    }
    (header, cfg, records)
}

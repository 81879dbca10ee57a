//! Writes the end-to-end benchmark's capture: one probe/target pair going back and forth
//! (the paper's Sec. V-B trajectory, 4 -> 28 -> 4 cm at 2 cm/s, repeated) for an hour, the probe
//! read 170 times a second, the target 25 and two stray tags 10 each, over the simulator's
//! usual reader, noise and host timing. Beside it, two configurations for `--config`: the
//! capture's own with n_f = 200, one with the full bank (`FILE.full.toml`) and one with pruning
//! (`FILE.prune.toml`).
//!
//! `cargo run --release --example bench_capture -- FILE [SECONDS [PROBE_READS_PER_S]]`
//! (scripts/bench.sh runs it into a temporary directory).

use m6e_track::sim::schedule::TagRef;
use m6e_track::sim::trajectory::Trajectory;
use m6e_track::sim::{simulate, write_files, Scenario};

fn main() {
    let mut args = std::env::args().skip(1);
    let out = std::path::PathBuf::from(args.next().expect("usage: bench_capture FILE [S [HZ]]"));
    let seconds: f64 = args.next().map_or(3600.0, |s| s.parse().expect("SECONDS"));
    let rate: f64 = args
        .next()
        .map_or(170.0, |s| s.parse().expect("PROBE_READS_PER_S"));
    let mut scenario = Scenario::named("back-and-forth").expect("a named scenario");
    // 26 s per lap, as the named scenario.
    let mut tr = Trajectory::starting_at(0.0, 0.04);
    let mut t = 0.0;
    while t < seconds {
        tr = tr
            .hold(1.0)
            .move_to(0.28, 0.02)
            .move_to(0.04, 0.02)
            .hold(1.0);
        t += 26.0;
    }
    let pair = &mut scenario.pairs[0];
    pair.trajectory = tr.build().expect("a valid trajectory");
    pair.probe_rate_hz = rate;
    scenario.name = "bench-hour".into();
    let sim = simulate(&scenario, 1).expect("the simulation");
    write_files(&sim, &out).expect("writing the capture");
    // The header's [config.*] tables are the replay's configuration, minus the prefix.
    let config_at = sim
        .header
        .find("[config")
        .expect("a [config] in the header");
    let config = sim.header[config_at..]
        .replace("[[config.", "[[")
        .replace("[config.", "[");
    for (suffix, prune) in [("full", false), ("prune", true)] {
        let path = out.with_extension(format!("{suffix}.toml"));
        let text = format!("{config}\n[pair.filter]\nhypotheses = 200\nprune = {prune}\n");
        std::fs::write(&path, text).expect("writing a configuration");
    }
    let probe_reads = sim
        .session
        .reads
        .iter()
        .filter(|r| matches!(r.tag, TagRef::Probe(_)))
        .count();
    println!(
        "{}: {:.0} s, {} bytes, {} probe reads ({:.1}/s), {} tag reads in all",
        out.display(),
        seconds,
        sim.capture.len(),
        probe_reads,
        probe_reads as f64 / seconds,
        sim.session.reads.len()
    );
}

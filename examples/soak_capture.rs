//! Writes a long capture for the soak test (scripts/soak.sh, issue 5 item 6): `HOURS` simulated
//! hours of the two-pairs set-up at 200 tag reads/s (per pair 80 probe + 10 target reads/s,
//! one stray tag at 20/s), as back-to-back simulated sessions of `PERIOD_S` each (connect,
//! configure, stream, stop, as the daemon does after a reconnect), every session with its own
//! seed and the probes moving to and fro (both trajectories end where they start, so the
//! sessions join up). Written as it is made: memory stays at one session.
//!
//!   cargo run --release --example soak_capture -- OUT.bin HOURS [PERIOD_S [CORRUPT_RATE]]
//!
//! CORRUPT_RATE (default 0): streamed bytes flipped, inserted or deleted with this probability
//! per byte (`--corrupt-rate` of `m6e-track simulate`), to soak the decoder's resynchronisation.
//!
//! Prints the sessions, records, reads and bytes written.

use std::io::BufWriter;

use m6e_track::capture::{CaptureWriter, Dir};
use m6e_track::sim::link::DIR_HOST_TO_MODULE;
use m6e_track::sim::scenario::CorruptionSpec;
use m6e_track::sim::trajectory::Trajectory;
use m6e_track::sim::{simulate, Scenario};

/// A to-and-fro trajectory from `near` to `far` at `speed`, 1 s holds, repeated to fill `period`.
fn to_and_fro(near: f64, far: f64, speed: f64, period_s: f64) -> Trajectory {
    let leg = (far - near) / speed + 1.0;
    let mut b = Trajectory::starting_at(0.0, near);
    let mut t = 0.0;
    while t + 2.0 * leg <= period_s {
        b = b
            .hold(1.0)
            .move_to(far, speed)
            .hold(1.0)
            .move_to(near, speed);
        t += 2.0 * leg;
    }
    b.hold(period_s - t).build().expect("valid legs")
}

fn main() {
    let args: Vec<String> = std::env::args().collect();
    if args.len() < 3 {
        eprintln!("usage: soak_capture OUT.bin HOURS [PERIOD_S [CORRUPT_RATE]]");
        std::process::exit(2);
    }
    let out = &args[1];
    let hours: f64 = args[2].parse().expect("HOURS is a number");
    let period_s: f64 = args.get(3).map_or(600.0, |s| s.parse().expect("PERIOD_S"));
    let corrupt: f64 = args
        .get(4)
        .map_or(0.0, |s| s.parse().expect("CORRUPT_RATE"));

    let mut s = Scenario::named("two-pairs").unwrap();
    s.pairs[0].trajectory = to_and_fro(0.05, 0.20, 0.015, period_s);
    s.pairs[1].trajectory = to_and_fro(0.08, 0.16, 0.01, period_s);
    for p in &mut s.pairs {
        p.probe_rate_hz = 80.0;
        p.target_rate_hz = 10.0;
    }
    // The scenario's one stray tag, read more often.
    s.strays.truncate(1);
    s.strays[0].rate_hz = 20.0;
    // 200 tag frames/s of 47 bytes need 82 % of 115200 baud; the M6e also runs at 460800.
    s.reader.baud = 460_800;
    assert!((s.total_rate_hz() - 200.0).abs() < 1e-9);
    if corrupt > 0.0 {
        s.corruption = Some(CorruptionSpec {
            rate_per_byte: corrupt,
        });
    }

    let sessions = (hours * 3600.0 / period_s).ceil() as u64;
    let file = std::fs::File::create(out).expect("create OUT");
    let first = simulate(&s, 1).expect("simulate");
    let mut w = CaptureWriter::new(BufWriter::with_capacity(1 << 20, file), &first.header)
        .expect("write header");
    let (mut records, mut reads, mut bytes) = (0u64, 0u64, 0u64);
    let mut offset_us = 0u64;
    let mut sim = first;
    for k in 0..sessions {
        if k > 0 {
            sim = simulate(&s, 1 + k).expect("simulate");
        }
        let mut last = 0;
        for r in &sim.session.records {
            let dir = if r.dir == DIR_HOST_TO_MODULE {
                Dir::HostToReader
            } else {
                Dir::ReaderToHost
            };
            w.record(offset_us + r.t_us, dir, &r.bytes).expect("write");
            records += 1;
            bytes += r.bytes.len() as u64;
            last = r.t_us;
        }
        reads += sim.session.reads.len() as u64;
        // The next session connects 10 ms after this one's last byte.
        offset_us += last + 10_000;
    }
    w.flush().expect("flush");
    println!(
        "soak capture {out}: {sessions} sessions of {period_s} s ({:.2} h), {records} records, \
         {reads} tag reads sent, {bytes} bytes on the wire, corruption rate {corrupt}",
        offset_us as f64 / 3.6e9
    );
}

//! What a read's path touches: the distinct cache lines and pages of code and of data, stage
//! by stage, per record of a capture that gave a `DIST`. With the caches cold after the idle
//! between reads (benches/PERFORMANCE.md), this is what a read costs live, and unlike a time it
//! is the same on every run.
//!
//! Run it under valgrind's lackey, which prints every instruction fetch and data access:
//! `scripts/working_set.sh [CAPTURE [RECORDS [SKIP]]]` (the default: `fixtures/run1.bin`, the
//! first 700 records, the figures over those after the first 500). The stages are those of
//! `bench_cold`: the reads stage, the pipeline, the JSON, the socket write. This program marks
//! their borders with stores to `M6E_WS_MARKER` (one per border, and one to the next word when
//! the record gave a `DIST`), which the script finds in the trace. Under valgrind the kernels
//! run their baseline build (`M6E_TRACK_NO_AVX2`: valgrind 3.19 does not decode all of AVX2).

#[path = "common/capture.rs"]
mod capture;

use std::io::{Read, Write};
use std::os::unix::net::UnixStream;

use m6e_track::output::objects::Object;
use m6e_track::pipeline::Pipeline;
use m6e_track::reads::{ReadEvent, ReadPipeline};
use m6e_track::track::Tracker;

/// [0]: a store at each stage border; [1]: a store when the record gave a `DIST`.
#[no_mangle]
static mut M6E_WS_MARKER: [u64; 2] = [0; 2];

fn mark(word: usize, value: u64) {
    // SAFETY: one thread; a volatile store, for the trace to see.
    unsafe { std::ptr::write_volatile(std::ptr::addr_of_mut!(M6E_WS_MARKER[word]), value) }
}

fn main() {
    // The script reads the marker's address from here.
    println!("marker {:p}", std::ptr::addr_of!(M6E_WS_MARKER));
    let mut args = std::env::args().skip(1);
    let path = args.next().unwrap_or_else(|| "fixtures/run1.bin".into());
    let records_max: usize = args.next().map_or(700, |s| s.parse().expect("RECORDS"));
    let n_f: u32 = std::env::var("BENCH_NF").map_or(200, |s| s.parse().expect("BENCH_NF"));
    let (header, cfg, records) = capture::load(&path, n_f);
    let tracker = Tracker::from_config(&cfg).expect("a tracker");
    let mut pipeline = Pipeline::new(tracker, false, header.started_unix_us);
    let mut reads = ReadPipeline::new();
    let (mut tx, mut rx) = UnixStream::pair().expect("a socket pair");
    rx.set_nonblocking(true).unwrap();
    let mut events: Vec<ReadEvent> = Vec::new();
    let mut objects: Vec<Object> = Vec::new();
    let mut line = Vec::with_capacity(512);
    let mut sink = [0u8; 1 << 16];
    for (k, rec) in records.iter().take(records_max).enumerate() {
        let k = k as u64;
        events.clear();
        objects.clear();
        mark(0, 4 * k);
        reads.push(rec.dir.frame_direction(), rec.t_us, &rec.bytes, &mut |e| {
            events.push(e)
        });
        mark(0, 4 * k + 1);
        for e in &events {
            pipeline.on_event(e, &mut |o| objects.push(o));
        }
        mark(0, 4 * k + 2);
        for o in &objects {
            line.clear();
            o.write_json(&mut line);
            line.push(b'\n');
        }
        mark(0, 4 * k + 3);
        if !objects.is_empty() {
            tx.write_all(&line).unwrap();
        }
        if objects.iter().any(|o| matches!(o, Object::Dist(_))) {
            mark(1, k);
        }
        while rx.read(&mut sink).is_ok_and(|n| n > 0) {}
    }
    mark(0, u64::MAX);
}

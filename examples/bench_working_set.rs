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
    // With WS_PREFETCH set, a first stage asks for the read's working set as the daemon does
    // when the line becomes readable; the script then says how much of what the other stages
    // touched it asked for.
    let prefetch = std::env::var_os("WS_PREFETCH").is_some();
    let stages: &[&str] = if prefetch {
        &["prefetch", "reads stage", "pipeline", "json", "send"]
    } else {
        &["reads stage", "pipeline", "json", "send"]
    };
    println!("stages {}", stages.join(","));
    let mut args = std::env::args().skip(1);
    let path = args.next().unwrap_or_else(|| "fixtures/run1.bin".into());
    let records_max: usize = args.next().map_or(700, |s| s.parse().expect("RECORDS"));
    let n_f: u32 = std::env::var("BENCH_NF").map_or(200, |s| s.parse().expect("BENCH_NF"));
    let (header, cfg, records) = capture::load(&path, n_f);
    let mut read_path = capture::ReadPath::new(&header, &cfg);
    for r in read_path.hot_code().ranges() {
        println!("hot code {:#x} {:#x}", r.start, r.end);
    }
    let n = stages.len() as u64;
    // Feature prefetch-trace: per record, its index, how many lines the prefetch stage asked
    // for, and those lines; written to WS_PREFETCH_OUT at the end in one write, since what
    // the program does after the last marker is traced too, and formatting it line by line
    // would swell the trace a hundredfold.
    #[cfg(feature = "prefetch-trace")]
    let mut asked: Vec<u64> = Vec::new();
    for (k, rec) in records.iter().take(records_max).enumerate() {
        let k = k as u64;
        let mut border = n * k;
        if prefetch {
            mark(0, border);
            border += 1;
            read_path.prefetch();
            #[cfg(feature = "prefetch-trace")]
            {
                asked.push(k);
                asked.push(0);
                let at = asked.len();
                asked.extend(m6e_track::prefetch::take_trace().iter().map(|&l| l as u64));
                asked[at - 1] = (asked.len() - at) as u64;
            }
        }
        mark(0, border);
        read_path.reads(rec);
        mark(0, border + 1);
        read_path.pipeline();
        mark(0, border + 2);
        let dist = read_path.json();
        mark(0, border + 3);
        read_path.send();
        if dist {
            mark(1, k);
        }
        read_path.drain();
    }
    mark(0, u64::MAX);
    #[cfg(feature = "prefetch-trace")]
    if let Some(path) = std::env::var_os("WS_PREFETCH_OUT") {
        let bytes: Vec<u8> = asked.iter().flat_map(|w| w.to_le_bytes()).collect();
        std::fs::write(path, bytes).expect("WS_PREFETCH_OUT");
    }
}

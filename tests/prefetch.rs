//! Asking for a read's working set before the read (`serial.prefetch`, issue 6): the functions
//! of the read path are found in the executable, asking changes nothing the pipeline sends, and
//! the session asks the sink before each read of the port, only when told to.

#[path = "common/frames.rs"]
mod frames;
#[path = "common/run1.rs"]
mod run1;

use std::io::Write;
use std::time::Duration;

use m6e_track::output::socket::Server;
use m6e_track::output::stdout::StdoutWriter;
use m6e_track::pipeline::Pipeline;
use m6e_track::prefetch::HotCode;
use m6e_track::reader::session::{InPlace, Session};
use m6e_track::reader::{Clock, EventSink, ReaderEvent, Tap};
use m6e_track::reads::ReadPipeline;
use tokio::time::Instant;
use tokio_serial::SerialStream;

/// `fixtures/run1.bin`'s configuration's pipeline, and its records.
fn run1() -> (Pipeline, Vec<m6e_track::capture::Record>) {
    let r = run1::load();
    (r.pipeline(), r.records)
}

#[test]
fn every_function_of_the_read_path_is_found_in_the_executable() {
    let (pipeline, _) = run1();
    let mut functions = Vec::new();
    ReadPipeline::hot_functions(&mut functions);
    pipeline.hot_functions(&mut functions);
    Session::<SerialStream>::hot_functions(&mut functions);
    Server::hot_functions(&mut functions);
    StdoutWriter::hot_functions(&mut functions);
    assert!(functions.len() >= 20, "{} functions", functions.len());
    let hot = HotCode::of_functions(&functions);
    assert_eq!(hot.missing(), 0, "not found in the symbol table");
    for &f in &functions {
        assert!(
            hot.ranges().iter().any(|r| r.start <= f && f < r.end),
            "{f:#x} in no range"
        );
    }
    // Whole functions, not the executable: about what a read runs through (some 650 lines in
    // scripts/working_set.sh), with the rest of those functions.
    assert!(
        (100..4000).contains(&hot.lines()),
        "{} lines in {} ranges",
        hot.lines(),
        hot.ranges().len()
    );
}

#[test]
fn asking_before_every_chunk_changes_nothing_the_pipeline_sends() {
    let (mut plain, records) = run1();
    let (mut asked, _) = run1();
    let (mut reads_plain, mut reads_asked) = (ReadPipeline::new(), ReadPipeline::new());
    let (mut want, mut got) = (Vec::new(), Vec::new());
    for rec in &records {
        let dir = rec.dir.frame_direction();
        let mut events = Vec::new();
        reads_plain.push(dir, rec.t_us, &rec.bytes, &mut |e| events.push(e));
        for e in &events {
            plain.on_event(e, &mut |o| want.push(o.clone()));
        }
        reads_asked.prefetch();
        asked.prefetch();
        let mut events = Vec::new();
        reads_asked.push(dir, rec.t_us, &rec.bytes, &mut |e| events.push(e));
        for e in &events {
            asked.prefetch();
            asked.on_event(e, &mut |o| got.push(o.clone()));
        }
    }
    assert!(plain.counters().dists > 1000, "{:?}", plain.counters());
    assert_eq!(got.len(), want.len());
    assert!(got == want, "the objects differ");
    assert_eq!(plain.counters(), asked.counters());
    assert_eq!(plain.track_counters(), asked.track_counters());
}

/// Counts `before_read` calls and the events.
#[derive(Default)]
struct Counting {
    events: usize,
    before_reads: usize,
}

impl EventSink for Counting {
    fn event(&mut self, _: ReaderEvent) {
        self.events += 1;
    }

    fn before_read(&mut self) {
        self.before_reads += 1;
    }
}

#[tokio::test]
async fn the_session_asks_the_sink_before_reading_the_port_only_when_told_to() {
    for on in [true, false] {
        let (mut master, slave) = SerialStream::pair().unwrap();
        let mut tap = Tap::new(Clock::start(), None);
        let mut sink = Counting::default();
        {
            let mut s = Session::new(slave, &mut tap, &mut sink);
            s.set_prefetch(on);
            for _ in 0..3 {
                master.write_all(&frames::tag_frame()).unwrap();
                let far = Instant::now() + Duration::from_secs(5);
                let got = s.next_frame_in_place(far, far).unwrap();
                assert!(matches!(got, InPlace::Frame(_)), "{got:?}");
            }
            // Nothing readable: no call however long the wait.
            let got = s
                .next_frame_in_place(
                    Instant::now() + Duration::from_secs(5),
                    Instant::now() + Duration::from_millis(30),
                )
                .unwrap();
            assert!(matches!(got, InPlace::Yield), "{got:?}");
        }
        // Each frame's bytes came in one read or more: one call per read.
        let reads = tap.pipeline().rx_stats().bytes;
        assert_eq!(reads, 3 * frames::tag_frame().len() as u64);
        assert_eq!(sink.events, 3, "prefetch {on}");
        if on {
            assert!(
                (3..=3 * frames::tag_frame().len()).contains(&sink.before_reads),
                "{} calls",
                sink.before_reads
            );
        } else {
            assert_eq!(sink.before_reads, 0);
        }
    }
}

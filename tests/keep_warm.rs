//! Keeping a read's path warm between reads (`serial.keep_warm_us`, issue 6): the rehearsal
//! sends nothing and changes nothing the pipeline sends, and the session calls the sink's
//! `between_reads` at the configured rate after a tag read, until the sink says it is done.

#[path = "common/frames.rs"]
mod frames;
#[path = "common/run1.rs"]
mod run1;

use std::io::Write;
use std::time::Duration;

use m6e_track::pipeline::{Pipeline, Rehearsal};
use m6e_track::reader::session::{InPlace, Session};
use m6e_track::reader::{Clock, EventSink, ReaderEvent, Tap};
use m6e_track::reads::ReadEvent;
use tokio::time::Instant;
use tokio_serial::SerialStream;

/// `fixtures/run1.bin`'s reads-stage events and its configuration's pipeline.
fn run1() -> (Vec<ReadEvent>, Pipeline) {
    let r = run1::load();
    (r.events(), r.pipeline())
}

#[test]
fn rehearsals_between_reads_change_nothing_the_pipeline_sends() {
    let (events, mut plain) = run1();
    let (_, mut rehearsed) = run1();
    let mut rehearsal = Rehearsal::default();
    let (mut want, mut got) = (Vec::new(), Vec::new());
    let mut tag_reads = 0;
    // Before any read there is nothing to rehearse.
    rehearsal.run(&rehearsed);
    assert_eq!(rehearsal.runs, 0);
    for e in &events {
        plain.on_event(e, &mut |o| want.push(o.clone()));
        rehearsed.on_event(e, &mut |o| got.push(o.clone()));
        rehearsal.note(e);
        if matches!(e, ReadEvent::Read(_)) {
            tag_reads += 1;
            // As live at 170 reads/s with a rehearsal every millisecond.
            for _ in 0..5 {
                rehearsal.run(&rehearsed);
            }
        }
    }
    assert!(tag_reads > 1000, "{tag_reads} tag reads");
    assert_eq!(rehearsal.runs, 5 * tag_reads);
    assert_eq!(got.len(), want.len());
    assert!(got == want, "the objects differ");
    assert_eq!(plain.counters(), rehearsed.counters());
    assert_eq!(plain.track_counters(), rehearsed.track_counters());
    // The rehearsal went the whole way: its last object was a DIST, serialised.
    let line = std::str::from_utf8(rehearsal.last_line()).unwrap();
    assert!(line.starts_with(r#"{"class":"DIST""#), "{line}");
}

/// Counts `between_reads` calls; wants `wanted` of them after each tag read.
struct Counting {
    events: Vec<ReaderEvent>,
    calls: u32,
    since_read: u32,
    wanted: u32,
}

impl Counting {
    fn wanting(wanted: u32) -> Counting {
        Counting {
            events: Vec::new(),
            calls: 0,
            since_read: 0,
            wanted,
        }
    }

    fn tag_reads(&self) -> usize {
        self.events
            .iter()
            .filter(|e| matches!(e, ReaderEvent::Read(ReadEvent::Read(_))))
            .count()
    }
}

impl EventSink for Counting {
    fn event(&mut self, e: ReaderEvent) {
        if matches!(e, ReaderEvent::Read(ReadEvent::Read(_))) {
            self.since_read = 0;
        }
        self.events.push(e);
    }

    fn between_reads(&mut self) -> bool {
        self.calls += 1;
        self.since_read += 1;
        self.since_read < self.wanted
    }
}

fn end_of_cycle() -> Vec<u8> {
    let mut out = Vec::new();
    m6e_track::mercury::frame::encode_response(0x22, 0x0400, &[], &mut out).unwrap();
    out
}

/// Waits in place until `for_ms` have passed (the slice ends then), expecting no frame.
fn idle(s: &mut Session<'_, SerialStream>, for_ms: u64) {
    let far = Instant::now() + Duration::from_secs(5);
    let got = s
        .next_frame_in_place(far, Instant::now() + Duration::from_millis(for_ms))
        .unwrap();
    assert!(matches!(got, InPlace::Yield), "{got:?}");
}

fn next_frame(s: &mut Session<'_, SerialStream>) {
    let far = Instant::now() + Duration::from_secs(5);
    let got = s.next_frame_in_place(far, far).unwrap();
    assert!(matches!(got, InPlace::Frame(_)), "{got:?}");
}

#[tokio::test]
async fn the_session_calls_between_reads_after_a_tag_read_until_the_sink_is_done() {
    let (mut master, slave) = SerialStream::pair().unwrap();
    let mut tap = Tap::new(Clock::start(), None);
    let mut sink = Counting::wanting(4);
    {
        let mut s = Session::new(slave, &mut tap, &mut sink);
        s.set_keep_warm(Some(Duration::from_millis(1)));
        // A frame that is not a tag read arms nothing.
        master.write_all(&end_of_cycle()).unwrap();
        next_frame(&mut s);
        idle(&mut s, 30);
        // A tag read: four calls, one a millisecond, then none however long the wait.
        master.write_all(&frames::tag_frame()).unwrap();
        next_frame(&mut s);
        let t0 = std::time::Instant::now();
        idle(&mut s, 60);
        assert!(t0.elapsed() >= Duration::from_millis(60));
        // The next tag read arms it again.
        master.write_all(&frames::tag_frame()).unwrap();
        next_frame(&mut s);
        idle(&mut s, 60);
    }
    assert_eq!(sink.tag_reads(), 2, "{:?}", sink.events);
    assert_eq!(sink.calls, 8);
}

#[tokio::test]
async fn without_keep_warm_the_sink_is_never_called_between_reads() {
    // Not set (the default), and set to zero (as `keep_warm_us = 0` gives).
    for every in [None, Some(Duration::ZERO)] {
        let (mut master, slave) = SerialStream::pair().unwrap();
        let mut tap = Tap::new(Clock::start(), None);
        let mut sink = Counting::wanting(u32::MAX);
        {
            let mut s = Session::new(slave, &mut tap, &mut sink);
            if let Some(d) = every {
                s.set_keep_warm(Some(d));
            }
            master.write_all(&frames::tag_frame()).unwrap();
            next_frame(&mut s);
            idle(&mut s, 30);
        }
        assert_eq!(sink.tag_reads(), 1, "{every:?}: {:?}", sink.events);
        assert_eq!(sink.calls, 0, "{every:?}");
    }
}

//! Reading the serial port in place (`Session::next_frame_in_place`, what the live daemon does
//! while streaming) on a real pseudo-terminal pair: the same framing as the runtime's path, the
//! frame gap kept across the slices the thread is handed back in, the reads stage's events out
//! before the frame, silence and hang-up told apart, and the runtime given the thread back
//! every slice however often frames come.

use std::io::Write;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::Duration;

use m6e_track::mercury::frame::encode_response;
use m6e_track::reader::session::{InPlace, Session, FRAME_GAP};
use m6e_track::reader::stream::{self, Stopped};
use m6e_track::reader::{Clock, ReaderError, ReaderEvent, Tap, TransportError};
use m6e_track::reads::ReadEvent;
use tokio::time::Instant;
use tokio_serial::SerialStream;

/// An end-of-cycle frame (0x22, status 0x0400): the reads stage makes a `CycleEnd` of it.
fn end_of_cycle() -> Vec<u8> {
    let mut out = Vec::new();
    encode_response(0x22, 0x0400, &[], &mut out).unwrap();
    out
}

fn pair() -> (SerialStream, SerialStream) {
    SerialStream::pair().expect("a pseudo-terminal pair")
}

#[tokio::test]
async fn a_false_start_is_given_up_after_the_gap_even_across_short_slices() {
    let (mut master, slave) = pair();
    let mut tap = Tap::new(Clock::start(), None);
    let mut events = Vec::new();
    let mut sink = |e: ReaderEvent| events.push(e);
    let mut s = Session::new(slave, &mut tap, &mut sink);
    assert!(s.can_read_in_place());
    // A header and a length byte that promise 39 bytes, then a whole frame, then nothing: the
    // frame is behind a false start, and only giving the start up finds it.
    let mut bytes = vec![0xFF, 0x20, 0x22];
    bytes.extend(end_of_cycle());
    master.write_all(&bytes).unwrap();
    let written = Instant::now();
    let deadline = written + Duration::from_secs(2);
    let mut yields = 0;
    let frame = loop {
        // Slices of 10 ms, five to a frame gap.
        match s
            .next_frame_in_place(deadline, Instant::now() + Duration::from_millis(10))
            .unwrap()
        {
            InPlace::Frame(f) => break f,
            InPlace::Yield => yields += 1,
            InPlace::Silence => panic!("silence after {yields} slices: the gap never passed"),
        }
    };
    let waited = written.elapsed();
    assert_eq!(frame.as_bytes(), end_of_cycle().as_slice());
    assert!(
        waited >= FRAME_GAP && waited < Duration::from_secs(1),
        "{waited:?}"
    );
    assert!(yields >= 3, "{yields} slices");
}

#[tokio::test]
async fn the_reads_stage_events_are_out_before_the_frame_is() {
    let (mut master, slave) = pair();
    let mut tap = Tap::new(Clock::start(), None);
    let mut events = Vec::new();
    {
        let mut sink = |e: ReaderEvent| events.push(e);
        let mut s = Session::new(slave, &mut tap, &mut sink);
        master.write_all(&end_of_cycle()).unwrap();
        let far = Instant::now() + Duration::from_secs(2);
        let got = s.next_frame_in_place(far, far).unwrap();
        assert!(matches!(got, InPlace::Frame(_)), "{got:?}");
        // Nothing forwarded after the frame came back: it was done before.
    }
    assert!(
        matches!(
            events.as_slice(),
            [ReaderEvent::Read(ReadEvent::CycleEnd { .. })]
        ),
        "{events:?}"
    );
}

#[tokio::test]
async fn silence_at_the_deadline_and_a_hang_up_is_an_error() {
    let (master, slave) = pair();
    let mut tap = Tap::new(Clock::start(), None);
    let mut sink = |_: ReaderEvent| {};
    let mut s = Session::new(slave, &mut tap, &mut sink);
    let t0 = Instant::now();
    let deadline = t0 + Duration::from_millis(60);
    let got = s
        .next_frame_in_place(deadline, t0 + Duration::from_secs(5))
        .unwrap();
    assert!(matches!(got, InPlace::Silence), "{got:?}");
    assert!(t0.elapsed() >= Duration::from_millis(60));
    // The other side closed: EOF or EIO (as a USB adapter pulled out), not silence.
    drop(master);
    let far = Instant::now() + Duration::from_secs(5);
    let t1 = Instant::now();
    match s.next_frame_in_place(far, far) {
        Err(ReaderError::Transport(TransportError::Eof | TransportError::Io { .. })) => {}
        other => panic!("{other:?}"),
    }
    assert!(t1.elapsed() < Duration::from_secs(1));
}

/// A stream that never pauses (a frame every 5 ms, shorter than a slice) still hands the
/// thread back to the runtime every slice: the shutdown, set by another task of the same
/// runtime, is seen and the stop sent while the frames keep coming.
#[tokio::test]
async fn a_stream_that_never_pauses_still_lets_the_runtime_run() {
    let (mut master, slave) = pair();
    let streaming = Arc::new(AtomicBool::new(true));
    let writer = {
        let streaming = streaming.clone();
        std::thread::spawn(move || {
            let frame = end_of_cycle();
            let t0 = std::time::Instant::now();
            while streaming.load(Ordering::SeqCst) && t0.elapsed() < Duration::from_secs(5) {
                if master.write_all(&frame).is_err() {
                    break;
                }
                std::thread::sleep(Duration::from_millis(5));
            }
            master
        })
    };
    let (stop_tx, mut stop_rx) = tokio::sync::watch::channel(false);
    tokio::spawn(async move {
        tokio::time::sleep(Duration::from_millis(100)).await;
        let _ = stop_tx.send(true);
        // Kept until the end: a dropped sender reads as "never".
        std::future::pending::<()>().await;
    });
    let mut tap = Tap::new(Clock::start(), None);
    let mut frames = 0usize;
    let mut sink = |e: ReaderEvent| {
        if matches!(e, ReaderEvent::Read(ReadEvent::CycleEnd { .. })) {
            frames += 1;
        }
    };
    let t0 = Instant::now();
    let stopped = {
        let mut s = Session::new(slave, &mut tap, &mut sink);
        stream::run(
            &mut s,
            Duration::from_secs(3),
            Duration::from_millis(100),
            &mut stop_rx,
            true,
        )
        .await
    };
    let took = t0.elapsed();
    streaming.store(false, Ordering::SeqCst);
    drop(writer.join().unwrap());
    // No stop acknowledgement from this writer: the stop's wait ends after its timeout.
    assert!(
        matches!(stopped, Ok(Stopped { acked: false })),
        "{stopped:?}"
    );
    assert!(took < Duration::from_secs(1), "{took:?}");
    assert!(frames >= 10, "{frames} frames before the stop");
}

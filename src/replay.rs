//! Replay: a capture file through the same decoder and reads stage as the serial path.
//!
//! `dir = 1` bytes go through the module -> host decoder, `dir = 0` bytes through the command
//! decoder (only for time bases: when each synchronous read was sent). Events go to a sink so
//! the tracker can be plugged in behind the same call; `realtime` paces records by `t_us`.
//!
//! [`replay_until`] can be stopped between records (a signal, a closed stdout), also in the
//! middle of a `realtime` wait; no single wait is longer than [`MAX_REALTIME_WAIT`]: a capture
//! whose time jumps further ahead (a pause while recording, a damaged `t_us`) has the jump
//! logged and skipped.

use std::fs::File;
use std::io::{self, BufReader, Read};
use std::path::Path;
use std::time::{Duration, Instant};

use crate::capture::{CaptureError, CaptureReader, Damage, Header};
use crate::mercury::decoder::DecoderStats;
use crate::reads::{ReadEvent, ReadPipeline, ReadStats};

/// Longest a `realtime` replay waits for one record; a longer jump forward in `t_us` is
/// skipped (the records after it keep their spacing).
pub const MAX_REALTIME_WAIT: Duration = Duration::from_secs(5);
/// A `realtime` wait is slept in slices this long, to see a stop request meanwhile.
const WAIT_SLICE: Duration = Duration::from_millis(50);

/// How to replay.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct ReplayOptions {
    /// Sleep until each record's `t_us` (relative to the replay's start) before feeding it.
    pub realtime: bool,
}

/// What a replay saw, for the summary on stderr.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct ReplaySummary {
    /// Intact records read.
    pub records: u64,
    /// Module -> host decoder counters (frames, CRC errors, skipped bytes...).
    pub rx: DecoderStats,
    /// Host -> module decoder counters.
    pub tx: DecoderStats,
    pub reads: ReadStats,
    /// Where the capture is damaged, if it is.
    pub damage: Option<Damage>,
    /// Why the header was ignored, if it was.
    pub header_problem: Option<String>,
    /// Last record's `t_us`.
    pub last_t_us: u64,
    /// `realtime`: jumps forward longer than [`MAX_REALTIME_WAIT`] skipped.
    pub jumps_skipped: u64,
    /// Stopped before the end of the capture ([`replay_until`]).
    pub stopped: bool,
}

impl ReplaySummary {
    /// One line for stderr.
    pub fn line(&self) -> String {
        let mut s = format!(
            "replay: {} records, frames {} (rx {} / tx {}), CRC errors {}, skipped bytes {}, \
             reads {} (stream {}, buffer {}), bad records {}, end-of-cycle {}, \
             start/stop acks {}/{}, lost cycle starts {}",
            self.records,
            self.rx.frames + self.tx.frames,
            self.rx.frames,
            self.tx.frames,
            self.rx.crc_errors + self.tx.crc_errors,
            self.rx.skipped_bytes + self.tx.skipped_bytes,
            self.reads.reads(),
            self.reads.stream_reads,
            self.reads.buffer_reads,
            self.reads.bad_records,
            self.reads.end_of_cycles,
            self.reads.start_acks,
            self.reads.stop_acks,
            self.reads.lost_cycle_starts,
        );
        if self.jumps_skipped > 0 {
            s.push_str(&format!(
                "; {} time jumps over {} s skipped",
                self.jumps_skipped,
                MAX_REALTIME_WAIT.as_secs()
            ));
        }
        if self.stopped {
            s.push_str("; stopped before the end of the capture");
        }
        if let Some(p) = &self.header_problem {
            s.push_str(&format!("; {p}"));
        }
        if let Some(d) = &self.damage {
            s.push_str(&format!("; {d}"));
        }
        s
    }
}

/// Replays an open capture: every event goes to `sink` in capture order.
pub fn replay<R: Read>(
    reader: &mut CaptureReader<R>,
    options: ReplayOptions,
    sink: &mut impl FnMut(ReadEvent),
) -> io::Result<ReplaySummary> {
    replay_until(reader, options, &|| false, sink)
}

/// [`replay`], stopping as soon as `stop()` says so: it is asked before each record and, in a
/// `realtime` replay, every [`WAIT_SLICE`] of a wait.
pub fn replay_until<R: Read>(
    reader: &mut CaptureReader<R>,
    options: ReplayOptions,
    stop: &dyn Fn() -> bool,
    sink: &mut impl FnMut(ReadEvent),
) -> io::Result<ReplaySummary> {
    let mut pipeline = ReadPipeline::new();
    let started = Instant::now();
    // Time skipped over long jumps: record `t_us` is due at `started + t_us - skipped`.
    let mut skipped = Duration::ZERO;
    let mut jumps_skipped = 0;
    let mut stopped = false;
    let mut last_t_us = 0;
    while let Some(rec) = reader.next_record()? {
        if stop() {
            stopped = true;
            break;
        }
        if options.realtime {
            let due = Duration::from_micros(rec.t_us).saturating_sub(skipped);
            let mut wait = due.saturating_sub(started.elapsed());
            if wait > MAX_REALTIME_WAIT {
                tracing::warn!(
                    "capture time jumps {:.1} s ahead at record {} (t_us {}); not waited for",
                    wait.as_secs_f64(),
                    reader.records(),
                    rec.t_us
                );
                skipped += wait;
                jumps_skipped += 1;
                wait = Duration::ZERO;
            }
            let until = Instant::now() + wait;
            loop {
                let left = until.saturating_duration_since(Instant::now());
                if left.is_zero() {
                    break;
                }
                if stop() {
                    stopped = true;
                    break;
                }
                std::thread::sleep(left.min(WAIT_SLICE));
            }
            if stopped {
                break;
            }
        }
        last_t_us = rec.t_us;
        pipeline.push(rec.dir.frame_direction(), rec.t_us, &rec.bytes, sink);
    }
    pipeline.finish(sink);
    Ok(ReplaySummary {
        jumps_skipped,
        stopped,
        records: reader.records(),
        rx: pipeline.rx_stats(),
        tx: pipeline.tx_stats(),
        reads: pipeline.read_stats(),
        damage: reader.damage().cloned(),
        header_problem: reader.header().problem.clone(),
        last_t_us,
    })
}

/// Opens `path` as a capture (the error says whether it is not a capture or unreadable).
pub fn open(path: &Path) -> Result<CaptureReader<BufReader<File>>, CaptureError> {
    let f = File::open(path)?;
    CaptureReader::new(BufReader::new(f))
}

/// Opens and replays `path`; returns its header and the summary.
pub fn replay_file(
    path: &Path,
    options: ReplayOptions,
    sink: &mut impl FnMut(ReadEvent),
) -> Result<(Header, ReplaySummary), CaptureError> {
    let mut reader = open(path)?;
    let summary = replay(&mut reader, options, sink)?;
    Ok((reader.header().clone(), summary))
}

//! Replay: a capture file through the same decoder and reads stage as the serial path.
//!
//! `dir = 1` bytes go through the module -> host decoder, `dir = 0` bytes through the command
//! decoder (only for time bases: when each synchronous read was sent). Events go to a sink so
//! the tracker can be plugged in behind the same call; `realtime` paces records by `t_us`.

use std::fs::File;
use std::io::{self, BufReader, Read};
use std::path::Path;
use std::time::{Duration, Instant};

use crate::capture::{CaptureError, CaptureReader, Damage, Header};
use crate::mercury::decoder::DecoderStats;
use crate::reads::{ReadEvent, ReadPipeline, ReadStats};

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
    let mut pipeline = ReadPipeline::new();
    let started = Instant::now();
    let mut last_t_us = 0;
    while let Some(rec) = reader.next_record()? {
        if options.realtime {
            let due = Duration::from_micros(rec.t_us);
            if let Some(wait) = due.checked_sub(started.elapsed()) {
                std::thread::sleep(wait);
            }
        }
        last_t_us = rec.t_us;
        pipeline.push(rec.dir.frame_direction(), rec.t_us, &rec.bytes, sink);
    }
    pipeline.finish(sink);
    Ok(ReplaySummary {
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

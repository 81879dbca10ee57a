//! The reads stage: stream messages from the reader become [`TagRead`]s with real times.
//!
//! Pure: host time stamps come in with the bytes (capture `t_us`, or the live clock), nothing
//! here reads a clock. Time reconstruction follows docs/interfaces.md "Field conventions" (`t`) and
//! docs/protocol.md 6.3: a streamed read's time is the start of its search cycle plus the record's
//! millisecond offset.

use crate::mercury::decoder::{Decoder, DecoderStats};
use crate::mercury::epc::Epc;
use crate::mercury::frame::{Direction, Frame};
use crate::mercury::opcode;
use crate::mercury::responses::{ResponseData, ResponseError, TagBuffer, VersionInfo};
use crate::mercury::status::Status;
use crate::mercury::stream::{StreamError, StreamMessage};
use crate::mercury::tag::{tx_port, TagRecord};

/// Where a read came from.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ReadSource {
    /// A streamed 0x22 tag frame during continuous reading.
    Stream,
    /// A record of a 0x29 get-tag-buffer reply (synchronous inventory).
    Buffer,
}

/// One tag read, as the estimator and the outputs see it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TagRead {
    /// Reconstructed time of the read on the run's clock, microseconds (docs/interfaces.md `t`).
    pub t_us: u64,
    pub epc: Epc,
    /// Logical antenna: the TX port, 1-based (the record's high nibble; 0 means port 16).
    pub antenna: u8,
    /// The record's raw TX/RX antenna byte (high nibble TX, low nibble RX).
    pub antenna_byte: u8,
    /// Integer dBm as reported (s8 on the wire).
    pub rssi_dbm: i8,
    /// Integer degrees as reported (0..180 on an M6e; meaningless on an M6e Nano).
    pub phase_deg: u16,
    /// Carrier frequency of the read, kHz.
    pub freq_khz: u32,
    /// The record's own millisecond time stamp (cycle- or command-relative, docs/protocol.md 6.3).
    pub timestamp_ms: u32,
    pub source: ReadSource,
}

/// Why a tag record that arrived in a good frame did not become a read.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum BadRead {
    #[error("streamed tag frame: {0}")]
    Stream(#[from] StreamError),
    #[error("tag-buffer reply: {0}")]
    Buffer(#[from] ResponseError),
    #[error("tag record lacks the {0} metadata a read needs")]
    MissingMetadata(&'static str),
    /// The record's tag CRC does not match its PC + EPC: a damaged frame whose frame CRC passed
    /// by chance (docs/protocol.md 6.2); its EPC and metadata cannot be trusted.
    #[error("tag record's CRC 0x{0:04X} does not match its PC and EPC")]
    TagCrc(u16),
}

/// What the reads stage produces, in input order.
#[derive(Debug, Clone, PartialEq)]
pub enum ReadEvent {
    Read(TagRead),
    /// The host probed the module (a Get Version frame it sent): it is (re)connecting. Reads
    /// from before are from another attachment of the reader.
    HostProbe {
        t_us: u64,
    },
    /// A search cycle ended normally (an end-of-cycle frame with status 0x0400): the reader is
    /// reading, whether or not it saw any tag. What staleness is measured against.
    CycleEnd {
        t_us: u64,
    },
    /// A condition the reader reports in the stream: an end-of-cycle frame with a status other
    /// than 0x0400 (0x0504 temperature, 0x0505 return loss, ...). `t_us` is the frame's time.
    Status {
        t_us: u64,
        status: Status,
    },
    /// A tag record that is not a read (reported, never turned into one).
    BadRecord {
        t_us: u64,
        error: BadRead,
    },
    /// The module announced a (re)boot with its version (unsolicited 0x04 frame).
    Boot {
        t_us: u64,
        version: VersionInfo,
    },
    /// The module answered Get Version (the host's probe at connect).
    Version {
        t_us: u64,
        version: VersionInfo,
    },
    /// Continuous reading started (start acknowledgement).
    StreamStarted {
        t_us: u64,
    },
    /// Continuous reading stopped (stop acknowledgement).
    StreamStopped {
        t_us: u64,
    },
    /// A stats report with a temperature, deg C.
    Temperature {
        t_us: u64,
        celsius: i8,
    },
}

/// Counts of what the reads stage saw.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct ReadStats {
    pub stream_reads: u64,
    pub buffer_reads: u64,
    pub end_of_cycles: u64,
    pub start_acks: u64,
    pub stop_acks: u64,
    pub stats_frames: u64,
    pub bad_records: u64,
    /// Streamed records whose time stamp went backwards within a cycle: the cycle's end frame
    /// was lost, so the reads up to the next one have frame times.
    pub lost_cycle_starts: u64,
}

impl ReadStats {
    pub fn reads(&self) -> u64 {
        self.stream_reads + self.buffer_reads
    }
}

/// Turns decoded frames of both directions, each with the host time of the record that
/// completed it, into [`ReadEvent`]s with reconstructed read times (docs/interfaces.md `t`):
///
/// * a streamed read: start of its search cycle + the record's ms offset. A cycle starts at
///   the start acknowledgement (first cycle) or the previous end-of-cycle frame. With no cycle
///   start known (capture began mid-stream; after a stop acknowledgement until the next start)
///   the read's time is its frame's time.
/// * a tag-buffer (0x29) read: time of the preceding synchronous 0x22 command (host -> module)
///   + the record's ms offset; without one, its frame's time (no offset added).
#[derive(Debug, Clone, Default)]
pub struct ReadBuilder {
    cycle_start_us: Option<u64>,
    /// Time stamp of the last streamed record since the cycle started: record times only grow
    /// within a cycle, so a smaller one means the cycle's end frame was lost.
    last_stream_ms: Option<u32>,
    stopped: bool,
    sync_command_us: Option<u64>,
    /// The last 0x29 request had no data: its reply is buffer indices, not records.
    buffer_count_request: bool,
    stats: ReadStats,
}

impl ReadBuilder {
    pub fn new() -> ReadBuilder {
        ReadBuilder::default()
    }

    pub fn stats(&self) -> ReadStats {
        self.stats
    }

    /// Start of the current search cycle, if known (microseconds on the run's clock).
    pub fn cycle_start_us(&self) -> Option<u64> {
        self.cycle_start_us
    }

    /// A host -> module frame the host sent at `t_us` (time of the record carrying its last
    /// byte). Synchronous 0x22 commands are the 0x29 reads' time base; a Get Version is the
    /// host (re)connecting, an event.
    pub fn host_frame(&mut self, frame: &Frame<'_>, t_us: u64, sink: &mut dyn FnMut(ReadEvent)) {
        match frame.opcode() {
            opcode::READ_TAG_MULTIPLE => self.sync_command_us = Some(t_us),
            opcode::GET_TAG_BUFFER => self.buffer_count_request = frame.data().is_empty(),
            // The host is (re)connecting and probing: whatever cycle it knew of is gone. A module
            // still streaming from before gets frame times until its next cycle starts, the same
            // live and in a replay of the recording.
            opcode::GET_VERSION => {
                self.new_cycle(None);
                sink(ReadEvent::HostProbe { t_us });
            }
            _ => {}
        }
    }

    /// A module -> host frame completed at `t_us`; events go to `sink` in order.
    pub fn module_frame(&mut self, frame: &Frame<'_>, t_us: u64, sink: &mut dyn FnMut(ReadEvent)) {
        if frame.opcode() == opcode::GET_TAG_BUFFER {
            self.tag_buffer(frame, t_us, sink);
            return;
        }
        if frame.opcode() == opcode::GET_VERSION {
            // The version reply says which module this is (e.g. a Nano, which has no phase).
            if frame.status().is_some_and(|s| s.is_success()) {
                if let Ok(version) = VersionInfo::parse(frame.data()) {
                    sink(ReadEvent::Version { t_us, version });
                }
            }
            return;
        }
        let msg = match StreamMessage::parse(frame) {
            Ok(m) => m,
            Err(e) => {
                self.bad(t_us, BadRead::Stream(e), sink);
                return;
            }
        };
        match msg {
            StreamMessage::Tag(tag) => {
                if let (Some(ms), Some(last)) = (tag.record.timestamp_ms, self.last_stream_ms) {
                    if ms < last {
                        // A new cycle began without its end-of-cycle frame (damaged on the
                        // line): its start is unknown, so frame times until the next one
                        // (docs/interfaces.md `t`) rather than times a whole cycle early.
                        self.stats.lost_cycle_starts += 1;
                        self.cycle_start_us = None;
                    }
                }
                if tag.record.timestamp_ms.is_some() && tag.record.tag_crc_matches() {
                    self.last_stream_ms = tag.record.timestamp_ms;
                }
                match tag_read(&tag.record, self.cycle_start_us, t_us, ReadSource::Stream) {
                    Ok(read) => {
                        self.stats.stream_reads += 1;
                        sink(ReadEvent::Read(read));
                    }
                    Err(e) => self.bad(t_us, e, sink),
                }
            }
            StreamMessage::EndOfCycle(eoc) => {
                self.stats.end_of_cycles += 1;
                if !self.stopped {
                    self.new_cycle(Some(t_us));
                }
                if eoc.status == Status::NO_TAGS_FOUND {
                    sink(ReadEvent::CycleEnd { t_us });
                } else {
                    sink(ReadEvent::Status {
                        t_us,
                        status: eoc.status,
                    });
                }
            }
            StreamMessage::StartAck { .. } => {
                self.stats.start_acks += 1;
                self.stopped = false;
                self.new_cycle(Some(t_us));
                sink(ReadEvent::StreamStarted { t_us });
            }
            StreamMessage::StopAck { .. } => {
                self.stats.stop_acks += 1;
                self.stopped = true;
                self.new_cycle(None);
                sink(ReadEvent::StreamStopped { t_us });
            }
            StreamMessage::Stats(s) => {
                self.stats.stats_frames += 1;
                if let Some(celsius) = s.temperature_c() {
                    sink(ReadEvent::Temperature { t_us, celsius });
                }
            }
            StreamMessage::Boot(version) => {
                // A reset ends any streaming the host knew of.
                self.new_cycle(None);
                sink(ReadEvent::Boot { t_us, version });
            }
            StreamMessage::SearchComplete { .. }
            | StreamMessage::Autonomous { .. }
            | StreamMessage::Other => {}
        }
    }

    fn tag_buffer(&mut self, frame: &Frame<'_>, t_us: u64, sink: &mut dyn FnMut(ReadEvent)) {
        if !frame.status().is_some_and(|s| s.is_success()) {
            return;
        }
        let data = frame.data();
        // 0x29 with no request data answers two u16 indices, not records (docs/protocol.md 4.12).
        if self.buffer_count_request {
            return;
        }
        let buffer = match TagBuffer::parse(data) {
            Ok(b) => b,
            Err(e) => {
                self.bad(t_us, BadRead::Buffer(e), sink);
                return;
            }
        };
        for record in &buffer.records {
            match tag_read(record, self.sync_command_us, t_us, ReadSource::Buffer) {
                Ok(read) => {
                    self.stats.buffer_reads += 1;
                    sink(ReadEvent::Read(read));
                }
                Err(e) => self.bad(t_us, e, sink),
            }
        }
    }

    fn new_cycle(&mut self, start_us: Option<u64>) {
        self.cycle_start_us = start_us;
        self.last_stream_ms = None;
    }

    fn bad(&mut self, t_us: u64, error: BadRead, sink: &mut dyn FnMut(ReadEvent)) {
        self.stats.bad_records += 1;
        sink(ReadEvent::BadRecord { t_us, error });
    }
}

/// Bytes of both directions with host time stamps -> frames -> [`ReadEvent`]s: the two
/// decoders and the [`ReadBuilder`] wired together, as the replay and the live reader use them.
/// Each chunk is the bytes of one read() or write(); a frame that spans chunks has the time of
/// the chunk that completed it.
#[derive(Debug, Clone)]
pub struct ReadPipeline {
    rx: Decoder,
    tx: Decoder,
    builder: ReadBuilder,
    last_t_us: u64,
}

impl Default for ReadPipeline {
    fn default() -> ReadPipeline {
        ReadPipeline::new()
    }
}

impl ReadPipeline {
    pub fn new() -> ReadPipeline {
        ReadPipeline {
            rx: Decoder::module_to_host(),
            tx: Decoder::host_to_module(),
            builder: ReadBuilder::new(),
            last_t_us: 0,
        }
    }

    /// Feeds one chunk travelling in `dir`, taken at host time `t_us`.
    pub fn push(
        &mut self,
        dir: Direction,
        t_us: u64,
        bytes: &[u8],
        sink: &mut dyn FnMut(ReadEvent),
    ) {
        self.last_t_us = t_us;
        match dir {
            Direction::ModuleToHost => {
                self.rx.feed(bytes);
                self.drain_rx(t_us, sink);
            }
            Direction::HostToModule => {
                self.tx.feed(bytes);
                self.drain_tx(t_us, sink);
            }
        }
    }

    /// End of input: incomplete tails are resolved (frames behind a false start come out with
    /// the last chunk's time).
    pub fn finish(&mut self, sink: &mut dyn FnMut(ReadEvent)) {
        let t = self.last_t_us;
        self.tx.finish();
        self.drain_tx(t, sink);
        self.rx.finish();
        self.drain_rx(t, sink);
    }

    fn drain_rx(&mut self, t_us: u64, sink: &mut dyn FnMut(ReadEvent)) {
        while let Some(f) = self.rx.next_frame() {
            self.builder.module_frame(&f, t_us, sink);
        }
    }

    fn drain_tx(&mut self, t_us: u64, sink: &mut dyn FnMut(ReadEvent)) {
        while let Some(f) = self.tx.next_frame() {
            self.builder.host_frame(&f, t_us, sink);
        }
    }

    /// Module -> host decoder counters.
    pub fn rx_stats(&self) -> DecoderStats {
        self.rx.stats()
    }

    /// Host -> module decoder counters.
    pub fn tx_stats(&self) -> DecoderStats {
        self.tx.stats()
    }

    pub fn read_stats(&self) -> ReadStats {
        self.builder.stats()
    }
}

/// A read from a record: `base_us` + the record's ms offset; with no base (or no offset in
/// the record) the time of the frame, `frame_us`.
fn tag_read(
    r: &TagRecord,
    base_us: Option<u64>,
    frame_us: u64,
    source: ReadSource,
) -> Result<TagRead, BadRead> {
    if !r.tag_crc_matches() {
        return Err(BadRead::TagCrc(r.tag_crc));
    }
    let rssi_dbm = r.rssi_dbm.ok_or(BadRead::MissingMetadata("RSSI"))?;
    let antenna_byte = r.antenna.ok_or(BadRead::MissingMetadata("antenna"))?;
    let freq_khz = r.freq_khz.ok_or(BadRead::MissingMetadata("frequency"))?;
    let t_us = match (base_us, r.timestamp_ms) {
        (Some(base), Some(ms)) => base + u64::from(ms) * 1000,
        _ => frame_us,
    };
    Ok(TagRead {
        t_us,
        epc: r.epc,
        antenna: tx_port(antenna_byte),
        antenna_byte,
        rssi_dbm,
        phase_deg: r.phase_deg.unwrap_or(0),
        freq_khz,
        timestamp_ms: r.timestamp_ms.unwrap_or(0),
        source,
    })
}

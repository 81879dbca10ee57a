//! What crosses the wire in a simulated session, both directions, with times: the host's boot
//! and configuration commands (docs/protocol.md 8) and the module's replies, the start command and its
//! acknowledgement, one 0x22 tag frame per read (5.2, metadata 0x01FF as real modules send), an
//! end-of-cycle frame per search cycle (5.3), and at the end the stop command, the module's
//! flush (an end of cycle) and the stop acknowledgement (5.6).
//!
//! The frames come from the protocol library's encoders ([`crate::mercury`]); the link model
//! ([`crate::sim::link`]) turns them into capture records.

use crate::mercury::commands::{region, Command, ContinuousRead};
use crate::mercury::frame::encode_response;
use crate::mercury::responses::{ResponseData, VersionInfo};
use crate::mercury::stream::{StreamMessage, StreamedTag};
use crate::mercury::tag::TagRecord;
use crate::mercury::Epc;
use crate::model::ModelError;
use crate::sim::corrupt::{corrupt, CorruptionCounts};
use crate::sim::link::{Link, Record};
use crate::sim::measure::Measurer;
use crate::sim::rng::{SimRng, Stream};
use crate::sim::scenario::{Scenario, ScenarioError};
use crate::sim::schedule::{plan, Planned, PlannedRead, TagRef};

/// The Gen2 tag CRC (StoredCRC over PC + EPC): CRC-16/GENIBUS. Matches the tag CRCs of the real
/// records in docs/protocol.md 5.2 and 6.2 (PC 3000, EPC E200206490090045180059A4 -> 492A).
pub fn gen2_tag_crc(pc: u16, epc: &Epc) -> u16 {
    crate::mercury::tag::gen2_crc(pc, epc.as_bytes())
}

/// The simulated module's version reply: an M6e (model 0x18) with firmware 01.21.01.19, which
/// reports phase and accepts commands while streaming (docs/protocol.md 5.5, 9); protocols Gen2,
/// ISO18000-6B, IPX64 and IPX256 (bits of ids 3, 5, 7, 8).
pub const SIM_VERSION: VersionInfo = VersionInfo {
    bootloader: [0x12, 0x11, 0x00, 0x00],
    hardware: [0x18, 0x00, 0x00, 0x01],
    firmware_date: [0x20, 0x17, 0x05, 0x12],
    firmware: [0x01, 0x21, 0x01, 0x19],
    protocols: 0x0000_00D4,
};

/// Current-program reply in application mode, as real modules answer (docs/protocol.md 4.2).
pub const SIM_CURRENT_PROGRAM: u8 = 0x52;

/// GPIO byte of every record (all pins low).
const SIM_GPIO: u8 = 0x00;

/// When the host writes its first command, µs after the capture was opened.
const FIRST_COMMAND_US: f64 = 10_000.0;
/// The module answers a command this long after receiving it (uniform, µs).
pub(crate) const REPLY_DELAY_US: (f64, f64) = (300.0, 2_000.0);
/// Setting the region or the hop table takes the module longer (its synthesizer), µs.
pub(crate) const SLOW_REPLY_DELAY_US: (f64, f64) = (5_000.0, 15_000.0);
/// The host sends its next command this long after the reply's last read() (uniform, µs).
const HOST_GAP_US: (f64, f64) = (100.0, 600.0);
/// A tag frame goes on the line this long after its read, µs.
pub(crate) const FRAME_PREP_US: f64 = 300.0;

/// A read the module put on the wire, with what the simulator knows about it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EmittedRead {
    /// True time of the read, µs on the capture clock.
    pub t_us: f64,
    pub tag: TagRef,
    pub epc: Epc,
    /// Antenna byte (TX high nibble, RX low nibble).
    pub antenna_byte: u8,
    pub freq_khz: u32,
    pub timestamp_ms: u32,
    pub rssi_dbm: i8,
    pub phase_deg: u16,
    /// Probe reads: the model's noise-free RSSI (dBm) and phase (rad); `NaN` otherwise.
    pub model_rssi_dbm: f64,
    pub model_phase_rad: f64,
    /// Probe reads: the true distance, m; `NaN` otherwise.
    pub d_m: f64,
    /// Whether injected corruption touched this read's frame.
    pub corrupted: bool,
}

/// Counts of what a simulation put on the wire.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct WireCounts {
    /// Frames the host wrote (dir 0).
    pub host_frames: u64,
    /// Frames the module sent (dir 1), all kinds.
    pub module_frames: u64,
    /// Of those: 0x22 tag frames (one per read).
    pub tag_frames: u64,
    /// Of those: end-of-cycle frames (status 0x0400), including the one the stop flushes.
    pub end_of_cycle_frames: u64,
    /// Of the module's frames, how many injected corruption touched.
    pub corrupted_frames: u64,
    pub corruption: CorruptionCounts,
    /// Bytes the module sent after corruption (dir 1 total).
    pub module_bytes: u64,
}

/// A simulated session: the capture records and what went into them.
#[derive(Debug, Clone)]
pub struct Session {
    pub records: Vec<Record>,
    pub reads: Vec<EmittedRead>,
    pub counts: WireCounts,
}

/// Why a session could not be simulated.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum SimError {
    #[error(transparent)]
    Scenario(#[from] ScenarioError),
    #[error("pair model: {0}")]
    Model(#[from] ModelError),
    #[error("unknown region '{0}' (docs/protocol.md 4.4 names, e.g. EU3, NA2)")]
    UnknownRegion(String),
    #[error("read power {0} dBm does not fit the command's centi-dBm field")]
    BadPower(f64),
    #[error("frame encoding failed: {0}")]
    Frame(String),
}

/// The host's boot and configuration commands, docs/protocol.md 8's minimum sequence plus the hop
/// table, ending with the start of continuous reading. (The Gen2 session/target the daemon may
/// also set, 4.10, are left at the module's defaults S0 / A: the configuration's defaults.)
pub fn boot_commands(scenario: &Scenario) -> Result<Vec<Command>, SimError> {
    let r = &scenario.reader;
    let code =
        region::from_name(&r.region).ok_or_else(|| SimError::UnknownRegion(r.region.clone()))?;
    let cdbm = (r.power_dbm * 100.0).round();
    if !(i16::MIN as f64..=i16::MAX as f64).contains(&cdbm) {
        return Err(SimError::BadPower(r.power_dbm));
    }
    Ok(vec![
        Command::GetVersion,
        Command::GetCurrentProgram,
        Command::SetRegion { region: code },
        Command::SetProtocol {
            protocol: crate::mercury::commands::PROTOCOL_GEN2,
        },
        Command::SetAntennaSearchList {
            ports: r.antennas.iter().map(|&a| (a, a)).collect(),
        },
        Command::SetReadPower { cdbm: cdbm as i16 },
        Command::SetFrequencyHopTable {
            freqs_khz: r.frequencies_khz.clone(),
        },
        Command::set_read_filter(false),
        Command::StartContinuousRead(ContinuousRead {
            cycle_ms: r.cycle_ms,
            ..ContinuousRead::default()
        }),
    ])
}

pub(crate) fn frame_err(e: impl std::fmt::Display) -> SimError {
    SimError::Frame(e.to_string())
}

/// The module's reply to a boot command, and whether it is one of the slow ones.
pub(crate) fn reply_to(cmd: &Command) -> Result<(Vec<u8>, bool), SimError> {
    let mut out = Vec::new();
    let slow = matches!(
        cmd,
        Command::SetRegion { .. } | Command::SetFrequencyHopTable { .. }
    );
    match cmd {
        Command::GetVersion => SIM_VERSION.encode_frame(cmd.opcode(), &mut out),
        Command::GetCurrentProgram => {
            encode_response(cmd.opcode(), 0, &[SIM_CURRENT_PROGRAM], &mut out)
        }
        Command::StartContinuousRead(_) => StreamMessage::start_ack().encode(&mut out),
        // Every set command of the sequence answers with an empty success reply.
        _ => encode_response(cmd.opcode(), 0, &[], &mut out),
    }
    .map_err(frame_err)?;
    Ok((out, slow))
}

/// The 0x22 tag frame of a planned read (docs/protocol.md 5.2, metadata 0x01FF), and what went in.
pub fn encode_read(
    scenario: &Scenario,
    measurer: &mut Measurer<'_>,
    r: &PlannedRead,
) -> Result<(Vec<u8>, EmittedRead), SimError> {
    let epc = match r.tag {
        TagRef::Probe(i) => scenario.pairs[i].probe_epc,
        TagRef::Target(i) => scenario.pairs[i]
            .target_epc
            .expect("planned only with a target"),
        TagRef::Stray(i) => scenario.strays[i].epc,
    };
    let m = measurer.measure(r);
    // Mono-static: TX port = RX port.
    let antenna_byte = ((r.antenna & 0x0F) << 4) | (r.antenna & 0x0F);
    let mut record = TagRecord::streamed(
        epc,
        m.rssi_dbm,
        antenna_byte,
        r.freq_khz,
        r.timestamp_ms,
        m.phase_deg,
        SIM_GPIO,
    );
    record.tag_crc = gen2_tag_crc(record.pc, &epc);
    let mut frame = Vec::with_capacity(48);
    StreamedTag {
        option: crate::mercury::stream::OPTION_METADATA,
        search_flags: ContinuousRead::default().search_flags,
        record,
    }
    .encode(&mut frame)
    .map_err(frame_err)?;
    let read = EmittedRead {
        t_us: r.t_us,
        tag: r.tag,
        epc,
        antenna_byte,
        freq_khz: r.freq_khz,
        timestamp_ms: r.timestamp_ms,
        rssi_dbm: m.rssi_dbm,
        phase_deg: m.phase_deg,
        model_rssi_dbm: m.model_rssi_dbm,
        model_phase_rad: m.model_phase_rad,
        d_m: m.d_m,
        corrupted: false,
    };
    Ok((frame, read))
}

/// Simulates the whole session of `scenario` with `seed`.
pub fn simulate_session(scenario: &Scenario, seed: u64) -> Result<Session, SimError> {
    scenario.validate()?;
    let commands = boot_commands(scenario)?;
    let h = &scenario.host;
    let mut link = Link::new(
        scenario.reader.baud,
        h.read_latency_us,
        h.read_max_bytes,
        SimRng::new(seed, Stream::Timing),
    );
    let mut module_rng = SimRng::new(seed, Stream::ModuleDelay);
    let mut counts = WireCounts::default();

    // Boot and configuration: command, reply, next command once the reply is read.
    let mut t = FIRST_COMMAND_US;
    let mut start_us = 0.0;
    for cmd in &commands {
        let bytes = cmd.to_frame_bytes().map_err(frame_err)?;
        let t_write = link.host_write(&bytes, t) as f64;
        counts.host_frames += 1;
        let received = t_write + bytes.len() as f64 * link.byte_us();
        let (reply, slow) = reply_to(cmd)?;
        let (lo, hi) = if slow {
            SLOW_REPLY_DELAY_US
        } else {
            REPLY_DELAY_US
        };
        let ready = received + module_rng.uniform_in(lo, hi);
        link.module_send(&reply, ready);
        counts.module_frames += 1;
        counts.module_bytes += reply.len() as u64;
        if let Command::StartContinuousRead(_) = cmd {
            // The first search cycle starts when the module acknowledges (docs/protocol.md 5.1).
            start_us = ready;
        }
        t = link.host_reads_all() + module_rng.uniform_in(HOST_GAP_US.0, HOST_GAP_US.1);
    }

    // Streaming until the host stops at the end of the trajectories.
    let stop = Command::StopContinuousRead
        .to_frame_bytes()
        .map_err(frame_err)?;
    let t_stop = (scenario.end_s() * 1e6).max(t);
    let stop_received = t_stop + stop.len() as f64 * link.byte_us();
    let mut measurer = Measurer::new(scenario, seed)?;
    let mut corrupt_rng = SimRng::new(seed, Stream::Corruption);
    let mut reads = Vec::new();
    let mut eoc = Vec::new();
    StreamMessage::end_of_cycle()
        .encode(&mut eoc)
        .map_err(frame_err)?;
    for item in plan(scenario, seed, start_us, stop_received) {
        let (frame, ready, read) = match item {
            Planned::Read(r) => {
                let (frame, read) = encode_read(scenario, &mut measurer, &r)?;
                counts.tag_frames += 1;
                (frame, r.t_us + FRAME_PREP_US, Some(read))
            }
            Planned::EndOfCycle { t_us } => {
                counts.end_of_cycle_frames += 1;
                (eoc.clone(), t_us, None)
            }
        };
        let mut touched = false;
        let frame = match scenario.corruption {
            Some(c) if c.rate_per_byte > 0.0 => {
                let before = counts.corruption.total();
                let f = corrupt(
                    &frame,
                    c.rate_per_byte,
                    &mut corrupt_rng,
                    &mut counts.corruption,
                );
                touched = counts.corruption.total() > before;
                f
            }
            _ => frame,
        };
        if touched {
            counts.corrupted_frames += 1;
        }
        if let Some(mut read) = read {
            read.corrupted = touched;
            reads.push(read);
        }
        counts.module_frames += 1;
        counts.module_bytes += frame.len() as u64;
        link.module_send(&frame, ready);
    }

    // Stop: the module flushes an end of cycle, then acknowledges (docs/protocol.md 5.6).
    link.host_write(&stop, t_stop);
    counts.host_frames += 1;
    let flush_at = stop_received + module_rng.uniform_in(REPLY_DELAY_US.0, REPLY_DELAY_US.1);
    link.module_send(&eoc, flush_at);
    let mut ack = Vec::new();
    StreamMessage::stop_ack()
        .encode(&mut ack)
        .map_err(frame_err)?;
    link.module_send(&ack, flush_at);
    counts.module_frames += 2;
    counts.end_of_cycle_frames += 1;
    counts.module_bytes += (eoc.len() + ack.len()) as u64;
    link.host_reads_all();

    Ok(Session {
        records: link.into_records(),
        reads,
        counts,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mercury::{Decoder, Direction, Frame};

    #[test]
    fn tag_crc_matches_real_tags() {
        let epc: Epc = "E200206490090045180059A4".parse().unwrap();
        assert_eq!(gen2_tag_crc(0x3000, &epc), 0x492A);
        let epc: Epc = "E2000015860E01801080AFCF".parse().unwrap();
        assert_eq!(gen2_tag_crc(0x3000, &epc), 0x1B98);
    }

    #[test]
    fn boot_sequence_is_mercury_md_8() {
        let s = Scenario::named("forward").unwrap();
        let hex: Vec<String> = boot_commands(&s)
            .unwrap()
            .iter()
            .map(|c| {
                c.to_frame_bytes()
                    .unwrap()
                    .iter()
                    .map(|b| format!("{b:02X}"))
                    .collect::<Vec<_>>()
                    .join(" ")
            })
            .collect();
        assert_eq!(hex[0], "FF 00 03 1D 0C");
        assert_eq!(hex[1], "FF 00 0C 1D 03");
        assert_eq!(hex[2], "FF 01 97 08 4B B5");
        assert_eq!(hex[3], "FF 02 93 00 05 51 7D");
        assert_eq!(hex[4], "FF 03 91 02 01 01 42 C5");
        assert_eq!(hex[5], "FF 02 92 0A 8C 4B D5");
        assert!(hex[6].starts_with("FF 10 95 00 0D 35 A4 00 0D 37 FC"));
        assert_eq!(hex[7], "FF 03 9A 01 0C 00 A3 5D");
        assert_eq!(
            hex[8],
            "FF 10 2F 00 00 01 22 00 00 05 07 22 10 00 1B 03 E8 01 FF DD 2B"
        );
    }

    /// Every module frame of a session, decoded from the records' dir-1 bytes.
    fn module_frames(session: &Session) -> (Vec<Vec<u8>>, crate::mercury::DecoderStats) {
        let mut dec = Decoder::new(Direction::ModuleToHost);
        let mut frames = Vec::new();
        for r in session.records.iter().filter(|r| r.dir == 1) {
            dec.feed(&r.bytes);
            while let Some(f) = dec.next_frame() {
                frames.push(f.as_bytes().to_vec());
            }
        }
        dec.finish();
        (frames, dec.stats())
    }

    #[test]
    fn session_frames_are_what_an_m6e_sends() {
        let s = Scenario::named("stationary").unwrap();
        let session = simulate_session(&s, 1).unwrap();
        let (frames, stats) = module_frames(&session);
        assert_eq!(frames.len() as u64, session.counts.module_frames);
        assert_eq!(stats.crc_errors, 0);
        // Version reply first: an M6e.
        let f = Frame::parse(Direction::ModuleToHost, &frames[0]).unwrap();
        let v = VersionInfo::parse(f.data()).unwrap();
        assert_eq!(v.hardware[0], 0x18);
        // The start ack, then tag frames and end of cycles, then flush + stop ack.
        assert_eq!(
            frames[8],
            [0xFF, 0x04, 0x2F, 0x00, 0x00, 0x01, 0x22, 0x00, 0x00, 0x6D, 0xC3]
        );
        let n = frames.len();
        assert_eq!(frames[n - 2], [0xFF, 0x00, 0x22, 0x04, 0x00, 0x84, 0xE0]);
        assert_eq!(
            frames[n - 1],
            [0xFF, 0x01, 0x2F, 0x00, 0x00, 0x02, 0x30, 0xE6]
        );
        let eoc = frames
            .iter()
            .filter(|f| f[..] == [0xFF, 0x00, 0x22, 0x04, 0x00, 0x84, 0xE0])
            .count() as u64;
        assert_eq!(eoc, session.counts.end_of_cycle_frames);
        // 10 s of 1 s cycles: 9 ends of cycle plus the stop's flush.
        assert_eq!(eoc, 10);
        let tags = frames
            .iter()
            .filter(|f| f[2] == 0x22 && f[1] == 0x28)
            .count() as u64;
        assert_eq!(tags, session.counts.tag_frames);
        assert_eq!(tags, session.reads.len() as u64);
        // Host frames: 9 boot commands and the stop.
        assert_eq!(session.records.iter().filter(|r| r.dir == 0).count(), 10);
        // Records in time order, each at most 255 bytes and non-empty.
        assert!(session.records.windows(2).all(|w| w[0].t_us <= w[1].t_us));
        assert!(session
            .records
            .iter()
            .all(|r| (1..=255).contains(&r.bytes.len())));
        // Some frames span records.
        assert!(session
            .records
            .iter()
            .any(|r| r.dir == 1 && r.bytes[0] != 0xFF));
    }
}

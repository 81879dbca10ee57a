//! Messages the module sends while streaming, and unsolicited frames (docs/protocol.md 2.4, 5).
//!
//! [`StreamMessage::parse`] classifies one checked module -> host frame. Frames it has no
//! use for come back as [`StreamMessage::Other`]; a tag frame whose record is bad is an error
//! ([`StreamError::BadTagRecord`]) and never a read.

use super::frame::{encode_response, Frame, FrameError};
use super::opcode as op;
use super::responses::{ResponseData, ResponseError, VersionInfo};
use super::status::Status;
use super::tag::{TagRecord, TagRecordError};

/// Option bit: a metadata-flags field follows the search flags.
pub const OPTION_METADATA: u8 = 0x10;
/// Response type: a tag record follows.
pub const RESPONSE_TAG: u8 = 0x01;
/// Response type: stats / status report.
pub const RESPONSE_STATS: u8 = 0x02;
/// Stats flag: temperature (docs/protocol.md 5.4).
pub const STATS_TEMPERATURE: u32 = 0x0100;

/// Why a message frame (CRC fine) is refused.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum StreamError {
    #[error("bad tag record in streamed frame: {0}")]
    BadTagRecord(#[from] TagRecordError),
    #[error("bad boot frame: {0}")]
    BadBoot(ResponseError),
    #[error("malformed {what} frame: {why}")]
    Malformed {
        what: &'static str,
        why: &'static str,
    },
}

/// A streamed tag read: one 0x22 frame, status 0, response type 0x01 (docs/protocol.md 5.2).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct StreamedTag {
    /// Option echo (0x10 = metadata flags present).
    pub option: u8,
    pub search_flags: u16,
    pub record: TagRecord,
}

impl StreamedTag {
    /// Appends the complete 0x22 frame (metadata flags from the record).
    pub fn encode(&self, out: &mut Vec<u8>) -> Result<(), FrameError> {
        let mut d = Vec::with_capacity(64);
        d.push(self.option | OPTION_METADATA);
        d.extend_from_slice(&self.search_flags.to_be_bytes());
        d.extend_from_slice(&self.record.metadata_flags().to_be_bytes());
        d.push(RESPONSE_TAG);
        self.record.encode(&mut d);
        encode_response(op::READ_TAG_MULTIPLE, 0, &d, out)
    }
}

/// One entry of a stats report: EBV flag, then its value bytes.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct StatsEntry {
    pub flag: u32,
    pub value: Vec<u8>,
}

/// A stats / status report: 0x22 status 0, response type 0x02 (docs/protocol.md 5.4).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct StatsReport {
    pub option: u8,
    pub search_flags: u16,
    /// The EBV of all flags present.
    pub flags: u32,
    pub entries: Vec<StatsEntry>,
}

impl StatsReport {
    /// The temperature entry, deg C.
    pub fn temperature_c(&self) -> Option<i8> {
        self.entries
            .iter()
            .find(|e| e.flag == STATS_TEMPERATURE)
            .and_then(|e| e.value.first())
            .map(|&b| b as i8)
    }

    /// Appends the complete 0x22 frame (option without 0x10: no metadata-flags field).
    pub fn encode(&self, out: &mut Vec<u8>) -> Result<(), FrameError> {
        let mut d = Vec::with_capacity(32);
        d.push(self.option & !OPTION_METADATA);
        d.extend_from_slice(&self.search_flags.to_be_bytes());
        d.push(RESPONSE_STATS);
        encode_ebv(self.flags, &mut d);
        for e in &self.entries {
            encode_ebv(e.flag, &mut d);
            d.push(e.value.len() as u8);
            d.extend_from_slice(&e.value);
        }
        encode_response(op::READ_TAG_MULTIPLE, 0, &d, out)
    }
}

/// End of a search cycle: a 0x22 frame with a non-zero status and no tag record (docs/protocol.md
/// 5.3): 0x0400 normally, 0x0504 / 0x0505 / others for conditions; short (LEN 0) or long form.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct EndOfCycle {
    pub status: Status,
    /// The long form's data (option, flags, counters...), kept raw; empty for the short form.
    pub data: Vec<u8>,
}

impl EndOfCycle {
    pub fn encode(&self, out: &mut Vec<u8>) -> Result<(), FrameError> {
        encode_response(op::READ_TAG_MULTIPLE, self.status.0, &self.data, out)
    }
}

/// One classified module -> host frame.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum StreamMessage {
    Tag(StreamedTag),
    EndOfCycle(EndOfCycle),
    Stats(StatsReport),
    /// 0x22 status 0 with a tag count (synchronous reply or stop-on-N completion).
    SearchComplete {
        option: u8,
        search_flags: u16,
        tag_count: u32,
    },
    /// 0x2F, status 0, data[0] = 0x01: continuous reading started (data echoed raw).
    StartAck {
        data: Vec<u8>,
    },
    /// 0x2F with data[0] = 0x02, or 0x2F with status 0x0100 (the API accepts both).
    StopAck {
        status: Status,
    },
    /// Opcode 0x04 (unsolicited after a reset, or the boot-firmware reply).
    Boot(VersionInfo),
    /// Opcode 0x9D autonomous-read notification.
    Autonomous {
        data: Vec<u8>,
    },
    /// Anything else (command replies and the like).
    Other,
}

impl StreamMessage {
    /// Classifies a module -> host frame.
    pub fn parse(frame: &Frame<'_>) -> Result<StreamMessage, StreamError> {
        let status = frame.status().unwrap_or(Status::SUCCESS);
        let d = frame.data();
        match frame.opcode() {
            op::READ_TAG_MULTIPLE => parse_22(status, d),
            op::MULTI_PROTOCOL_TAG_OP => Ok(match d.first() {
                _ if status == Status::WRONG_DATA_LENGTH => StreamMessage::StopAck { status },
                Some(&0x01) if status.is_success() => StreamMessage::StartAck { data: d.to_vec() },
                Some(&0x02) => StreamMessage::StopAck { status },
                _ => StreamMessage::Other,
            }),
            op::BOOT_FIRMWARE if status.is_success() => VersionInfo::parse(d)
                .map(StreamMessage::Boot)
                .map_err(StreamError::BadBoot),
            op::AUTONOMOUS_READ => Ok(StreamMessage::Autonomous { data: d.to_vec() }),
            _ => Ok(StreamMessage::Other),
        }
    }

    /// Appends the complete frame of a message (for simulators and fake readers). `Other` has
    /// no frame of its own and writes nothing.
    pub fn encode(&self, out: &mut Vec<u8>) -> Result<(), FrameError> {
        match self {
            StreamMessage::Tag(t) => t.encode(out),
            StreamMessage::EndOfCycle(e) => e.encode(out),
            StreamMessage::Stats(s) => s.encode(out),
            StreamMessage::SearchComplete {
                option,
                search_flags,
                tag_count,
            } => {
                let mut d = vec![*option];
                d.extend_from_slice(&search_flags.to_be_bytes());
                d.extend_from_slice(&tag_count.to_be_bytes());
                encode_response(op::READ_TAG_MULTIPLE, 0, &d, out)
            }
            StreamMessage::StartAck { data } => {
                encode_response(op::MULTI_PROTOCOL_TAG_OP, 0, data, out)
            }
            StreamMessage::StopAck { status } => {
                encode_response(op::MULTI_PROTOCOL_TAG_OP, status.0, &[0x02], out)
            }
            StreamMessage::Boot(v) => v.encode_frame(op::BOOT_FIRMWARE, out),
            StreamMessage::Autonomous { data } => {
                encode_response(op::AUTONOMOUS_READ, 0, data, out)
            }
            StreamMessage::Other => Ok(()),
        }
    }

    /// The start acknowledgement URA and the API see: `FF 04 2F 00 00 01 22 00 00 6D C3`.
    pub fn start_ack() -> StreamMessage {
        StreamMessage::StartAck {
            data: vec![0x01, op::READ_TAG_MULTIPLE, 0x00, 0x00],
        }
    }

    /// The stop acknowledgement: `FF 01 2F 00 00 02 30 E6`.
    pub fn stop_ack() -> StreamMessage {
        StreamMessage::StopAck {
            status: Status::SUCCESS,
        }
    }

    /// The normal end-of-cycle frame `FF 00 22 04 00 84 E0`.
    pub fn end_of_cycle() -> StreamMessage {
        StreamMessage::EndOfCycle(EndOfCycle {
            status: Status::NO_TAGS_FOUND,
            data: Vec::new(),
        })
    }
}

fn parse_22(status: Status, d: &[u8]) -> Result<StreamMessage, StreamError> {
    if !status.is_success() {
        // Any non-zero status on 0x22 carries no tag record: end of cycle (or, outside
        // streaming, the synchronous "no tags found" reply, which looks the same).
        return Ok(StreamMessage::EndOfCycle(EndOfCycle {
            status,
            data: d.to_vec(),
        }));
    }
    let malformed = |why| StreamError::Malformed { what: "0x22", why };
    if d.is_empty() {
        // `FF 00 22 00 00`: how ISO protocols end a cycle (docs/protocol.md 5.3); nothing to read.
        return Ok(StreamMessage::Other);
    }
    if d.len() < 4 {
        return Err(malformed("shorter than option, search flags and type"));
    }
    let option = d[0];
    let search_flags = u16::from_be_bytes([d[1], d[2]]);
    // With option bit 0x10 the metadata flags sit at data 3..5 and the type at 5.
    if option & OPTION_METADATA != 0 && d.len() >= 6 && d[5] == RESPONSE_TAG {
        let metadata_flags = u16::from_be_bytes([d[3], d[4]]);
        let record = TagRecord::parse(metadata_flags, &d[6..])?;
        return Ok(StreamMessage::Tag(StreamedTag {
            option,
            search_flags,
            record,
        }));
    }
    if option & OPTION_METADATA == 0 && d[3] == RESPONSE_STATS && d.len() > 4 {
        return parse_stats(option, search_flags, &d[4..]).map(StreamMessage::Stats);
    }
    // option, flags, count (u8 or u32): the synchronous reply / stop-on-N completion.
    match d.len() {
        4 => Ok(StreamMessage::SearchComplete {
            option,
            search_flags,
            tag_count: u32::from(d[3]),
        }),
        7 => Ok(StreamMessage::SearchComplete {
            option,
            search_flags,
            tag_count: u32::from_be_bytes([d[3], d[4], d[5], d[6]]),
        }),
        _ => Ok(StreamMessage::Other),
    }
}

fn parse_stats(option: u8, search_flags: u16, b: &[u8]) -> Result<StatsReport, StreamError> {
    let malformed = |why| StreamError::Malformed { what: "stats", why };
    let (flags, mut pos) = decode_ebv(b).ok_or(malformed("bad EBV flags"))?;
    let mut entries = Vec::new();
    while pos < b.len() {
        let (flag, n) = decode_ebv(&b[pos..]).ok_or(malformed("bad EBV entry flag"))?;
        pos += n;
        let len = usize::from(*b.get(pos).ok_or(malformed("entry without length"))?);
        pos += 1;
        let value = b
            .get(pos..pos + len)
            .ok_or(malformed("entry value truncated"))?;
        pos += len;
        entries.push(StatsEntry {
            flag,
            value: value.to_vec(),
        });
    }
    Ok(StatsReport {
        option,
        search_flags,
        flags,
        entries,
    })
}

/// Decodes an extensible bit vector: 7 bits per byte, top bit = another byte follows, most
/// significant group first (`82 00` = 0x100). Returns the value and the bytes used.
pub fn decode_ebv(b: &[u8]) -> Option<(u32, usize)> {
    let mut v: u64 = 0;
    for (i, &byte) in b.iter().enumerate().take(5) {
        v = v << 7 | u64::from(byte & 0x7F);
        if byte & 0x80 == 0 {
            return u32::try_from(v).ok().map(|v| (v, i + 1));
        }
    }
    None
}

/// Appends the EBV of `v` (shortest form).
pub fn encode_ebv(v: u32, out: &mut Vec<u8>) {
    let mut groups = [0u8; 5];
    let mut n = 0;
    let mut x = v;
    loop {
        groups[n] = (x & 0x7F) as u8;
        n += 1;
        x >>= 7;
        if x == 0 {
            break;
        }
    }
    for i in (0..n).rev() {
        out.push(groups[i] | if i > 0 { 0x80 } else { 0 });
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ebv_examples_of_mercury_md_5_4() {
        assert_eq!(decode_ebv(&[0x82, 0x00]), Some((0x100, 2)));
        assert_eq!(decode_ebv(&[0x9F, 0x41]), Some((0x0FC1, 2)));
        assert_eq!(decode_ebv(&[0x80, 0x80, 0x80, 0x80, 0x80]), None);
        assert_eq!(
            decode_ebv(&[0x8F, 0xFF, 0xFF, 0xFF, 0x7F]),
            Some((u32::MAX, 5))
        );
        assert_eq!(
            decode_ebv(&[0x90, 0x80, 0x80, 0x80, 0x00]),
            None,
            "over 32 bits"
        );
        let mut v = Vec::new();
        encode_ebv(0x0FC1, &mut v);
        assert_eq!(v, [0x9F, 0x41]);
        v.clear();
        encode_ebv(5, &mut v);
        assert_eq!(v, [5]);
    }

    #[test]
    fn short_0x22_frames_with_success_status() {
        let parse = |data: &[u8]| {
            let mut v = Vec::new();
            encode_response(0x22, 0, data, &mut v).unwrap();
            let f = Frame::parse(super::super::frame::Direction::ModuleToHost, &v).unwrap();
            StreamMessage::parse(&f)
        };
        assert_eq!(parse(&[]), Ok(StreamMessage::Other), "ISO end of cycle");
        assert!(matches!(
            parse(&[0x10, 0x00]),
            Err(StreamError::Malformed { .. })
        ));
    }

    #[test]
    fn canned_frames_are_byte_exact() {
        let mut v = Vec::new();
        StreamMessage::start_ack().encode(&mut v).unwrap();
        assert_eq!(v, [0xFF, 0x04, 0x2F, 0, 0, 0x01, 0x22, 0, 0, 0x6D, 0xC3]);
        v.clear();
        StreamMessage::stop_ack().encode(&mut v).unwrap();
        assert_eq!(v, [0xFF, 0x01, 0x2F, 0, 0, 0x02, 0x30, 0xE6]);
        v.clear();
        StreamMessage::end_of_cycle().encode(&mut v).unwrap();
        assert_eq!(v, [0xFF, 0x00, 0x22, 0x04, 0x00, 0x84, 0xE0]);
    }
}

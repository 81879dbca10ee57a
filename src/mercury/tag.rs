//! The tag record: metadata fields (docs/protocol.md 6.1) then the EPC part (6.2).
//!
//! Fields are present exactly when their bit is set in the echoed metadata flags, in ascending
//! bit order. The EPC part is `<u16 length in bits, counting PC + XPC + EPC + tag CRC>`, the PC
//! word, an XPC_W1 word if PC byte 0 has bit 0x02, an XPC_W2 word if XPC_W1 byte 0 has bit 0x80,
//! the EPC, and the 2-byte tag CRC (as received; the API does not check it, the reads stage
//! does: [`TagRecord::tag_crc_matches`], so garbage that passed the frame CRC is not a read).

use crate::mercury::epc::{Epc, EPC_MAX_BYTES};

/// Metadata flag bits (docs/protocol.md 6.1, API `tmr_tag_data.h`).
pub mod flags {
    pub const READ_COUNT: u16 = 0x0001;
    pub const RSSI: u16 = 0x0002;
    pub const ANTENNA_ID: u16 = 0x0004;
    pub const FREQUENCY: u16 = 0x0008;
    pub const TIMESTAMP: u16 = 0x0010;
    pub const PHASE: u16 = 0x0020;
    pub const PROTOCOL: u16 = 0x0040;
    pub const DATA: u16 = 0x0080;
    pub const GPIO_STATUS: u16 = 0x0100;
    pub const GEN2_Q: u16 = 0x0200;
    pub const GEN2_LF: u16 = 0x0400;
    pub const GEN2_TARGET: u16 = 0x0800;
    pub const BRAND_IDENTIFIER: u16 = 0x1000;
    /// HF/LF tag type (M3e only, EBV-encoded): not supported here.
    pub const TAGTYPE: u16 = 0x2000;
    /// What URA (2016) and API ~1.27 request, and what real modules send in the captures.
    pub const URA_DEFAULT: u16 = 0x01FF;
    /// API 1.35's default (all of 0x0001..=0x0800).
    pub const API_DEFAULT: u16 = 0x0FFF;
    /// Every flag this decoder understands.
    pub const SUPPORTED: u16 = 0x1FFF;
}

/// Gen2 protocol id in the PROTOCOL field.
pub const PROTOCOL_GEN2: u8 = 0x05;
/// Embedded-data length value that marks a failed embedded operation (docs/protocol.md 6.1).
pub const DATA_FAILED: u16 = 0x8000;

/// The Gen2 tag CRC over PC + EPC: CRC-16/GENIBUS (poly 0x1021, preset 0xFFFF, inverted).
/// Matches the real records of docs/protocol.md 5.2 and 6.2.
pub fn gen2_crc(pc: u16, epc: &[u8]) -> u16 {
    const GEN2: crc::Crc<u16> = crc::Crc::<u16>::new(&crc::CRC_16_GENIBUS);
    let mut d = GEN2.digest();
    d.update(&pc.to_be_bytes());
    d.update(epc);
    d.finalize()
}

/// Why a tag record is refused. The frame itself was fine (its CRC passed); the record inside
/// is not a read and must not become one.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum TagRecordError {
    #[error("tag record ends inside the {0} field")]
    Truncated(&'static str),
    #[error("metadata flags 0x{0:04X} include fields this decoder cannot parse")]
    UnsupportedFlags(u16),
    #[error("EPC length {bits} bits is not a whole number of bytes")]
    EpcLengthNotBytes { bits: u16 },
    #[error("EPC length {bits} bits is too short for PC{xpc} and tag CRC ({need} bytes)")]
    EpcTooShort {
        bits: u16,
        need: usize,
        xpc: &'static str,
    },
    #[error("EPC of {0} bytes is longer than the 62 a Gen2 tag can hold")]
    EpcTooLong(usize),
    #[error("{0} bytes left over after the tag record")]
    TrailingBytes(usize),
}

/// Embedded tag-operation data carried in the DATA field.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct EmbeddedData {
    /// The length field as sent: bits of data, or with bit 0x8000 set, a failed operation.
    pub bits: u16,
    /// ceil((bits & 0x7FFF) / 8) bytes; empty when the operation failed.
    pub bytes: Vec<u8>,
}

impl EmbeddedData {
    pub fn failed(&self) -> bool {
        self.bits & DATA_FAILED != 0
    }

    fn byte_len(bits: u16) -> usize {
        // A failed operation carries no data bytes (docs/protocol.md 6.1; confidence L).
        if bits & DATA_FAILED != 0 {
            0
        } else {
            usize::from(bits).div_ceil(8)
        }
    }
}

/// One tag record with its metadata. A field is `Some` exactly when its flag is set; the flags
/// a record is encoded with are [`TagRecord::metadata_flags`].
#[derive(Debug, Clone, PartialEq, Eq, Default)]
pub struct TagRecord {
    /// Times seen (tag buffer / synchronous reads; 1 while streaming with the filter off).
    pub read_count: Option<u8>,
    /// Signed dBm.
    pub rssi_dbm: Option<i8>,
    /// High nibble TX port, low nibble RX port (0 = port 16).
    pub antenna: Option<u8>,
    /// Carrier frequency, kHz (u24 on the wire).
    pub freq_khz: Option<u32>,
    /// Milliseconds, relative to the search cycle (streaming) or the 0x22 command (0x29 buffer).
    pub timestamp_ms: Option<u32>,
    /// Degrees as reported (0..180 on an M6e; junk or 0 on a Nano).
    pub phase_deg: Option<u16>,
    /// Protocol id (0x05 Gen2).
    pub protocol: Option<u8>,
    pub data: Option<EmbeddedData>,
    pub gpio: Option<u8>,
    pub gen2_q: Option<u8>,
    /// Link frequency code: 0x00 250 kHz, 0x02 320 kHz, 0x04 640 kHz.
    pub gen2_lf: Option<u8>,
    /// 0x00 A, 0x01 B.
    pub gen2_target: Option<u8>,
    pub brand_id: Option<u16>,
    /// The Gen2 PC word.
    pub pc: u16,
    /// XPC_W1, present when PC byte 0 has bit 0x02.
    pub xpc_w1: Option<u16>,
    /// XPC_W2, present when XPC_W1 byte 0 has bit 0x80.
    pub xpc_w2: Option<u16>,
    pub epc: Epc,
    /// The tag's CRC as received.
    pub tag_crc: u16,
}

struct Cursor<'a> {
    bytes: &'a [u8],
    pos: usize,
}

impl<'a> Cursor<'a> {
    fn take(&mut self, n: usize, field: &'static str) -> Result<&'a [u8], TagRecordError> {
        let end = self.pos.checked_add(n).filter(|&e| e <= self.bytes.len());
        let end = end.ok_or(TagRecordError::Truncated(field))?;
        let s = &self.bytes[self.pos..end];
        self.pos = end;
        Ok(s)
    }
    fn u8(&mut self, field: &'static str) -> Result<u8, TagRecordError> {
        Ok(self.take(1, field)?[0])
    }
    fn u16(&mut self, field: &'static str) -> Result<u16, TagRecordError> {
        let b = self.take(2, field)?;
        Ok(u16::from_be_bytes([b[0], b[1]]))
    }
}

impl TagRecord {
    /// The metadata flags this record carries (one bit per `Some` field).
    pub fn metadata_flags(&self) -> u16 {
        let mut f = 0;
        let mut set = |present: bool, bit: u16| {
            if present {
                f |= bit;
            }
        };
        set(self.read_count.is_some(), flags::READ_COUNT);
        set(self.rssi_dbm.is_some(), flags::RSSI);
        set(self.antenna.is_some(), flags::ANTENNA_ID);
        set(self.freq_khz.is_some(), flags::FREQUENCY);
        set(self.timestamp_ms.is_some(), flags::TIMESTAMP);
        set(self.phase_deg.is_some(), flags::PHASE);
        set(self.protocol.is_some(), flags::PROTOCOL);
        set(self.data.is_some(), flags::DATA);
        set(self.gpio.is_some(), flags::GPIO_STATUS);
        set(self.gen2_q.is_some(), flags::GEN2_Q);
        set(self.gen2_lf.is_some(), flags::GEN2_LF);
        set(self.gen2_target.is_some(), flags::GEN2_TARGET);
        set(self.brand_id.is_some(), flags::BRAND_IDENTIFIER);
        f
    }

    /// The EPC length field: bits of PC + XPC words + EPC + tag CRC.
    pub fn epc_len_bits(&self) -> u16 {
        let words = 2 + self.xpc_w1.map_or(0, |_| 2) + self.xpc_w2.map_or(0, |_| 2);
        ((words + self.epc.as_bytes().len() + 2) * 8) as u16
    }

    /// Parses one record laid out per `metadata_flags`; returns it and the bytes it used.
    pub fn parse_prefix(
        metadata_flags: u16,
        bytes: &[u8],
    ) -> Result<(TagRecord, usize), TagRecordError> {
        if metadata_flags & !flags::SUPPORTED != 0 {
            return Err(TagRecordError::UnsupportedFlags(metadata_flags));
        }
        let has = |bit: u16| metadata_flags & bit != 0;
        let mut c = Cursor { bytes, pos: 0 };
        let mut r = TagRecord::default();
        if has(flags::READ_COUNT) {
            r.read_count = Some(c.u8("read count")?);
        }
        if has(flags::RSSI) {
            r.rssi_dbm = Some(c.u8("RSSI")? as i8);
        }
        if has(flags::ANTENNA_ID) {
            r.antenna = Some(c.u8("antenna")?);
        }
        if has(flags::FREQUENCY) {
            let b = c.take(3, "frequency")?;
            r.freq_khz = Some(u32::from_be_bytes([0, b[0], b[1], b[2]]));
        }
        if has(flags::TIMESTAMP) {
            let b = c.take(4, "timestamp")?;
            r.timestamp_ms = Some(u32::from_be_bytes([b[0], b[1], b[2], b[3]]));
        }
        if has(flags::PHASE) {
            r.phase_deg = Some(c.u16("phase")?);
        }
        if has(flags::PROTOCOL) {
            r.protocol = Some(c.u8("protocol")?);
        }
        if has(flags::DATA) {
            let bits = c.u16("data length")?;
            let bytes = c.take(EmbeddedData::byte_len(bits), "data")?.to_vec();
            r.data = Some(EmbeddedData { bits, bytes });
        }
        if has(flags::GPIO_STATUS) {
            r.gpio = Some(c.u8("GPIO status")?);
        }
        if has(flags::GEN2_Q) {
            r.gen2_q = Some(c.u8("Gen2 Q")?);
        }
        if has(flags::GEN2_LF) {
            r.gen2_lf = Some(c.u8("Gen2 link frequency")?);
        }
        if has(flags::GEN2_TARGET) {
            r.gen2_target = Some(c.u8("Gen2 target")?);
        }
        if has(flags::BRAND_IDENTIFIER) {
            r.brand_id = Some(c.u16("brand identifier")?);
        }

        // EPC part (docs/protocol.md 6.2).
        let bits = c.u16("EPC length")?;
        if bits % 8 != 0 {
            return Err(TagRecordError::EpcLengthNotBytes { bits });
        }
        let total = usize::from(bits / 8);
        let short =
            |need: usize, xpc: &'static str| TagRecordError::EpcTooShort { bits, need, xpc };
        if total < 4 {
            return Err(short(4, ""));
        }
        let mut need = 4;
        r.pc = c.u16("PC word")?;
        if r.pc >> 8 & 0x02 != 0 {
            need += 2;
            if total < need {
                return Err(short(need, " + XPC_W1"));
            }
            let w1 = c.u16("XPC_W1")?;
            r.xpc_w1 = Some(w1);
            if w1 >> 8 & 0x80 != 0 {
                need += 2;
                if total < need {
                    return Err(short(need, " + XPC_W1 + XPC_W2"));
                }
                r.xpc_w2 = Some(c.u16("XPC_W2")?);
            }
        }
        let epc_len = total - need;
        if epc_len > EPC_MAX_BYTES {
            return Err(TagRecordError::EpcTooLong(epc_len));
        }
        r.epc = Epc::from_slice(c.take(epc_len, "EPC")?).expect("length checked");
        r.tag_crc = c.u16("tag CRC")?;
        Ok((r, c.pos))
    }

    /// Parses a record that must fill `bytes` exactly (a streamed frame holds exactly one).
    pub fn parse(metadata_flags: u16, bytes: &[u8]) -> Result<TagRecord, TagRecordError> {
        let (r, used) = TagRecord::parse_prefix(metadata_flags, bytes)?;
        if used != bytes.len() {
            return Err(TagRecordError::TrailingBytes(bytes.len() - used));
        }
        Ok(r)
    }

    /// Appends the record's bytes (metadata per [`TagRecord::metadata_flags`], then the EPC
    /// part). The caller writes the flags into the frame. PC/XPC bits are written as given: keep
    /// `pc`'s XPC bit consistent with `xpc_w1` (and XPC_W1's with `xpc_w2`) or the record will
    /// not parse back the same.
    pub fn encode(&self, out: &mut Vec<u8>) {
        if let Some(v) = self.read_count {
            out.push(v);
        }
        if let Some(v) = self.rssi_dbm {
            out.push(v as u8);
        }
        if let Some(v) = self.antenna {
            out.push(v);
        }
        if let Some(v) = self.freq_khz {
            out.extend_from_slice(&v.to_be_bytes()[1..]);
        }
        if let Some(v) = self.timestamp_ms {
            out.extend_from_slice(&v.to_be_bytes());
        }
        if let Some(v) = self.phase_deg {
            out.extend_from_slice(&v.to_be_bytes());
        }
        if let Some(v) = self.protocol {
            out.push(v);
        }
        if let Some(d) = &self.data {
            out.extend_from_slice(&d.bits.to_be_bytes());
            out.extend_from_slice(&d.bytes);
        }
        for v in [self.gpio, self.gen2_q, self.gen2_lf, self.gen2_target]
            .into_iter()
            .flatten()
        {
            out.push(v);
        }
        if let Some(v) = self.brand_id {
            out.extend_from_slice(&v.to_be_bytes());
        }
        out.extend_from_slice(&self.epc_len_bits().to_be_bytes());
        out.extend_from_slice(&self.pc.to_be_bytes());
        for w in [self.xpc_w1, self.xpc_w2].into_iter().flatten() {
            out.extend_from_slice(&w.to_be_bytes());
        }
        out.extend_from_slice(self.epc.as_bytes());
        out.extend_from_slice(&self.tag_crc.to_be_bytes());
    }

    /// Whether the tag CRC is the Gen2 CRC-16 of the PC word and EPC (as a real tag's StoredCRC
    /// is, and the simulator's). A record that fails came from a damaged frame whose frame CRC
    /// passed by chance (2^-16 per false start): its EPC and metadata are junk. Records with XPC
    /// words carry a PacketCRC over other words; they are not checked (`true`).
    pub fn tag_crc_matches(&self) -> bool {
        self.xpc_w1.is_some() || gen2_crc(self.pc, self.epc.as_bytes()) == self.tag_crc
    }

    /// Logical antenna: the TX port, 1-based (high nibble; 0 means port 16).
    pub fn tx_port(&self) -> Option<u8> {
        self.antenna.map(tx_port)
    }

    /// A record as a streaming M6e sends it with metadata 0x01FF (the simulator's form): read
    /// count 1, protocol Gen2, no embedded data, GPIO `gpio`, PC for the EPC's length, and the
    /// tag CRC a real tag sends with them.
    pub fn streamed(
        epc: Epc,
        rssi_dbm: i8,
        antenna: u8,
        freq_khz: u32,
        timestamp_ms: u32,
        phase_deg: u16,
        gpio: u8,
    ) -> TagRecord {
        let pc = pc_for_epc_len(epc.as_bytes().len());
        TagRecord {
            read_count: Some(1),
            rssi_dbm: Some(rssi_dbm),
            antenna: Some(antenna),
            freq_khz: Some(freq_khz),
            timestamp_ms: Some(timestamp_ms),
            phase_deg: Some(phase_deg),
            protocol: Some(PROTOCOL_GEN2),
            data: Some(EmbeddedData {
                bits: 0,
                bytes: Vec::new(),
            }),
            gpio: Some(gpio),
            pc,
            tag_crc: gen2_crc(pc, epc.as_bytes()),
            epc,
            ..TagRecord::default()
        }
    }
}

/// The PC word a tag with an EPC of `epc_bytes` bytes carries (length in words in the top 5
/// bits, no XPC, no UMI, numbering 0): 12 bytes -> 0x3000.
pub fn pc_for_epc_len(epc_bytes: usize) -> u16 {
    (((epc_bytes.div_ceil(2)) as u16) & 0x1F) << 11
}

/// TX port of an antenna byte, 1-based (high nibble; 0 means port 16).
pub fn tx_port(antenna_byte: u8) -> u8 {
    match antenna_byte >> 4 {
        0 => 16,
        p => p,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mercury::hex;

    #[test]
    fn the_hs_record_of_mercury_md_6_2_decodes_to_the_api_values() {
        let b = hex("0A D4 11 0E 13 E8 00 00 03 34 00 AE 05 00 00 00 00 80 30 00 E2 00 00 15 86 0E 01 80 10 80 AF CF 1B 98");
        let r = TagRecord::parse(0x01FF, &b).unwrap();
        assert_eq!(r.read_count, Some(10));
        assert_eq!(r.rssi_dbm, Some(-44));
        assert_eq!(r.antenna, Some(0x11));
        assert_eq!(r.freq_khz, Some(922_600));
        assert_eq!(r.timestamp_ms, Some(820));
        assert_eq!(r.phase_deg, Some(174));
        assert_eq!(r.protocol, Some(5));
        assert_eq!(r.gpio, Some(0));
        assert_eq!(r.pc, 0x3000);
        assert_eq!(r.epc.to_hex(), "E2000015860E01801080AFCF");
        assert_eq!(r.tag_crc, 0x1B98);
        assert!(r.tag_crc_matches());
        let mut back = Vec::new();
        r.encode(&mut back);
        assert_eq!(back, b);
        assert_eq!(r.metadata_flags(), 0x01FF);
    }

    #[test]
    fn a_damaged_epc_fails_the_tag_crc() {
        let epc: Epc = "E200206490090045180059A4".parse().unwrap();
        assert_eq!(gen2_crc(0x3000, epc.as_bytes()), 0x492A);
        let mut r = TagRecord::streamed(epc, -58, 0x11, 920_200, 629, 0, 0x0F);
        assert_eq!(r.tag_crc, 0x492A);
        assert!(r.tag_crc_matches());
        r.epc = "E200206490090045180059A5".parse().unwrap();
        assert!(!r.tag_crc_matches());
    }

    #[test]
    fn xpc_bit_with_too_short_an_epc_is_refused() {
        // vectors.md, API source frame 4: EPC length 0x0020 with PC 0x0218 (XPC bit set).
        let b = hex("01 d9 22 0d c6 5e 00 00 00 14 00 b1 05 00 00 00 00 20 02 18 17 ab");
        assert_eq!(
            TagRecord::parse(0x01FF, &b),
            Err(TagRecordError::EpcTooShort {
                bits: 32,
                need: 6,
                xpc: " + XPC_W1"
            })
        );
    }

    #[test]
    fn xpc_words_are_read_when_flagged() {
        let r = TagRecord {
            pc: 0x3200,
            xpc_w1: Some(0x8001),
            xpc_w2: Some(0x1234),
            epc: Epc::from_slice(&[1, 2, 3, 4]).unwrap(),
            tag_crc: 0xBEEF,
            ..TagRecord::default()
        };
        let mut b = Vec::new();
        r.encode(&mut b);
        assert_eq!(&b[..2], &[0x00, 0x60]);
        assert_eq!(TagRecord::parse(0, &b), Ok(r));
    }

    #[test]
    fn truncation_names_the_field() {
        assert_eq!(
            TagRecord::parse(0x01FF, &[1, 0xC4, 0x11, 0x0E]),
            Err(TagRecordError::Truncated("frequency"))
        );
        assert_eq!(
            TagRecord::parse(0x2000, &[]),
            Err(TagRecordError::UnsupportedFlags(0x2000))
        );
    }

    #[test]
    fn antenna_zero_nibble_is_port_16() {
        assert_eq!(tx_port(0x11), 1);
        assert_eq!(tx_port(0x22), 2);
        assert_eq!(tx_port(0x01), 16);
        assert_eq!(pc_for_epc_len(12), 0x3000);
        assert_eq!(pc_for_epc_len(2), 0x0800);
    }
}

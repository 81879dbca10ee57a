//! Typed response payloads (module -> host data after the status word), docs/protocol.md 4.
//!
//! Each type parses the data of a successful reply and encodes it back (simulators and fake
//! readers produce them). A reply's status word is checked first with [`expect_reply`], which
//! keeps the device's refusal ([`DeviceError`]) apart from a malformed reply ([`ResponseError`]).

use super::frame::{encode_response, Frame, FrameError};
use super::status::{DeviceError, Status};
use super::tag::{TagRecord, TagRecordError};

/// A successful reply's data could not be understood.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum ResponseError {
    #[error("{what} reply has {got} data bytes, expected {want}")]
    WrongLength {
        what: &'static str,
        got: usize,
        want: &'static str,
    },
    #[error("{what} reply echoes option 0x{got:02X}, expected 0x{want:02X}")]
    WrongOption {
        what: &'static str,
        got: u8,
        want: u8,
    },
    #[error("bad tag record {index} in tag-buffer reply: {error}")]
    BadTagRecord { index: usize, error: TagRecordError },
}

/// Why a reply is not the answer to a command.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum ReplyError {
    #[error(transparent)]
    Device(#[from] DeviceError),
    #[error("expected a reply to opcode 0x{want:02X}, got opcode 0x{got:02X}")]
    UnexpectedOpcode { want: u8, got: u8 },
    #[error(transparent)]
    Response(#[from] ResponseError),
}

/// The data of a reply to `opcode`, or the device error its status word carries.
pub fn expect_reply<'a>(frame: &Frame<'a>, opcode: u8) -> Result<&'a [u8], ReplyError> {
    if frame.opcode() != opcode {
        return Err(ReplyError::UnexpectedOpcode {
            want: opcode,
            got: frame.opcode(),
        });
    }
    let status = frame.status().unwrap_or(Status::SUCCESS);
    if !status.is_success() {
        return Err(DeviceError { opcode, status }.into());
    }
    Ok(frame.data())
}

/// A response payload that can be parsed and encoded.
pub trait ResponseData: Sized {
    /// Parses the data bytes of a successful reply.
    fn parse(data: &[u8]) -> Result<Self, ResponseError>;
    /// Appends the data bytes.
    fn encode_data(&self, out: &mut Vec<u8>);
    /// Appends a complete success frame (status 0) for `opcode`.
    fn encode_frame(&self, opcode: u8, out: &mut Vec<u8>) -> Result<(), FrameError> {
        let mut d = Vec::with_capacity(32);
        self.encode_data(&mut d);
        encode_response(opcode, 0, &d, out)
    }
}

fn exact<'a>(
    data: &'a [u8],
    n: usize,
    what: &'static str,
    want: &'static str,
) -> Result<&'a [u8], ResponseError> {
    if data.len() != n {
        return Err(ResponseError::WrongLength {
            what,
            got: data.len(),
            want,
        });
    }
    Ok(data)
}

fn be16(b: &[u8]) -> u16 {
    u16::from_be_bytes([b[0], b[1]])
}

/// Module family from the first hardware-version byte (docs/protocol.md 4.1).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Model {
    M5e,
    M5eCompact,
    M5eI,
    M4e,
    M6e,
    M6eI,
    M6eMicro,
    M6eNano,
    M3e,
    Unknown(u8),
}

impl Model {
    pub fn from_hardware_byte(b: u8) -> Model {
        match b {
            0x00 => Model::M5e,
            0x01 => Model::M5eCompact,
            0x02 => Model::M5eI,
            0x03 => Model::M4e,
            0x18 => Model::M6e,
            0x19 => Model::M6eI,
            0x20 => Model::M6eMicro,
            0x30 => Model::M6eNano,
            0x80 => Model::M3e,
            other => Model::Unknown(other),
        }
    }

    /// Name for the `DEVICE` object's `model`.
    pub fn name(self) -> &'static str {
        match self {
            Model::M5e => "M5e",
            Model::M5eCompact => "M5e-Compact",
            Model::M5eI => "M5e-I",
            Model::M4e => "M4e",
            Model::M6e => "M6e",
            Model::M6eI => "M6e-I",
            Model::M6eMicro => "M6e Micro",
            Model::M6eNano => "M6e Nano",
            Model::M3e => "M3e",
            Model::Unknown(_) => "unknown",
        }
    }

    /// The M6e Nano reports no usable phase (docs/protocol.md 6.4).
    pub fn reports_phase(self) -> bool {
        !matches!(self, Model::M6eNano)
    }
}

/// Version payload of 0x03, 0x04 and the unsolicited boot frame (docs/protocol.md 4.1), 20 bytes.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct VersionInfo {
    pub bootloader: [u8; 4],
    /// Byte 0 is the model ([`Model`]).
    pub hardware: [u8; 4],
    /// BCD-like `YY YY MM DD`.
    pub firmware_date: [u8; 4],
    pub firmware: [u8; 4],
    /// Bit n-1 set = protocol id n supported (`0x10` = Gen2 only).
    pub protocols: u32,
}

fn dotted(b: [u8; 4]) -> String {
    format!("{:02X}.{:02X}.{:02X}.{:02X}", b[0], b[1], b[2], b[3])
}

impl VersionInfo {
    pub fn model(&self) -> Model {
        Model::from_hardware_byte(self.hardware[0])
    }

    /// `01.03.01.47`, as the `DEVICE` object's `firmware`.
    pub fn firmware_string(&self) -> String {
        dotted(self.firmware)
    }

    pub fn hardware_string(&self) -> String {
        dotted(self.hardware)
    }

    pub fn bootloader_string(&self) -> String {
        dotted(self.bootloader)
    }

    /// `2015-03-10` from the BCD-like date bytes.
    pub fn firmware_date_string(&self) -> String {
        let d = self.firmware_date;
        format!("{:02X}{:02X}-{:02X}-{:02X}", d[0], d[1], d[2], d[3])
    }

    /// Whether protocol id `protocol` (e.g. 5 = Gen2) is in the supported set.
    pub fn supports_protocol(&self, protocol: u8) -> bool {
        (1..=32).contains(&protocol) && self.protocols & (1 << (protocol - 1)) != 0
    }
}

impl ResponseData for VersionInfo {
    fn parse(data: &[u8]) -> Result<VersionInfo, ResponseError> {
        let d = exact(data, 20, "version", "20")?;
        let q = |i: usize| [d[i], d[i + 1], d[i + 2], d[i + 3]];
        Ok(VersionInfo {
            bootloader: q(0),
            hardware: q(4),
            firmware_date: q(8),
            firmware: q(12),
            protocols: u32::from_be_bytes(q(16)),
        })
    }

    fn encode_data(&self, out: &mut Vec<u8>) {
        out.extend_from_slice(&self.bootloader);
        out.extend_from_slice(&self.hardware);
        out.extend_from_slice(&self.firmware_date);
        out.extend_from_slice(&self.firmware);
        out.extend_from_slice(&self.protocols.to_be_bytes());
    }
}

/// 0x0C reply: which program runs.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct CurrentProgram(pub u8);

impl CurrentProgram {
    /// The API boots the firmware (0x04) when this is true (`value & 3 == 1`).
    pub fn in_bootloader(self) -> bool {
        self.0 & 0x03 == 1
    }
}

impl ResponseData for CurrentProgram {
    fn parse(data: &[u8]) -> Result<CurrentProgram, ResponseError> {
        Ok(CurrentProgram(exact(data, 1, "current program", "1")?[0]))
    }
    fn encode_data(&self, out: &mut Vec<u8>) {
        out.push(self.0);
    }
}

/// 0x67 reply: the region code (0x00 = none set yet).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct RegionReply(pub u8);

impl ResponseData for RegionReply {
    fn parse(data: &[u8]) -> Result<RegionReply, ResponseError> {
        Ok(RegionReply(exact(data, 1, "region", "1")?[0]))
    }
    fn encode_data(&self, out: &mut Vec<u8>) {
        out.push(self.0);
    }
}

/// 0x63 reply: current protocol id.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ProtocolReply(pub u16);

impl ResponseData for ProtocolReply {
    fn parse(data: &[u8]) -> Result<ProtocolReply, ResponseError> {
        Ok(ProtocolReply(be16(exact(data, 2, "protocol", "2")?)))
    }
    fn encode_data(&self, out: &mut Vec<u8>) {
        out.extend_from_slice(&self.0.to_be_bytes());
    }
}

/// 0x61 05 reply: per port, whether an antenna was detected.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct AntennaDetection {
    pub ports: Vec<(u8, bool)>,
}

impl AntennaDetection {
    pub fn connected_ports(&self) -> impl Iterator<Item = u8> + '_ {
        self.ports.iter().filter(|p| p.1).map(|p| p.0)
    }
}

impl ResponseData for AntennaDetection {
    fn parse(data: &[u8]) -> Result<AntennaDetection, ResponseError> {
        if data.is_empty() || data.len() % 2 != 1 {
            return Err(ResponseError::WrongLength {
                what: "antenna detection",
                got: data.len(),
                want: "1 + 2 per port",
            });
        }
        if data[0] != 0x05 {
            return Err(ResponseError::WrongOption {
                what: "antenna detection",
                got: data[0],
                want: 0x05,
            });
        }
        Ok(AntennaDetection {
            ports: data[1..].chunks(2).map(|p| (p[0], p[1] != 0)).collect(),
        })
    }
    fn encode_data(&self, out: &mut Vec<u8>) {
        out.push(0x05);
        for &(port, det) in &self.ports {
            out.extend_from_slice(&[port, u8::from(det)]);
        }
    }
}

/// 0x61 00 reply: current TX and RX port.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct AntennaPorts {
    pub tx: u8,
    pub rx: u8,
}

impl ResponseData for AntennaPorts {
    fn parse(data: &[u8]) -> Result<AntennaPorts, ResponseError> {
        let d = exact(data, 2, "antenna ports", "2")?;
        Ok(AntennaPorts { tx: d[0], rx: d[1] })
    }
    fn encode_data(&self, out: &mut Vec<u8>) {
        out.extend_from_slice(&[self.tx, self.rx]);
    }
}

/// 0x62 00 reply: read power, centi-dBm.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ReadPower {
    pub cdbm: i16,
}

impl ResponseData for ReadPower {
    fn parse(data: &[u8]) -> Result<ReadPower, ResponseError> {
        let d = exact(data, 3, "read power", "3")?;
        if d[0] != 0x00 {
            return Err(ResponseError::WrongOption {
                what: "read power",
                got: d[0],
                want: 0x00,
            });
        }
        Ok(ReadPower {
            cdbm: be16(&d[1..]) as i16,
        })
    }
    fn encode_data(&self, out: &mut Vec<u8>) {
        out.push(0x00);
        out.extend_from_slice(&self.cdbm.to_be_bytes());
    }
}

/// 0x62 01 reply: set power and the module's limits, centi-dBm (Nano: 2700, 2700, 0).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct PowerLimits {
    pub set_cdbm: i16,
    pub max_cdbm: i16,
    pub min_cdbm: i16,
}

impl PowerLimits {
    /// Whether `dbm` lies within [min, max].
    pub fn allows_dbm(&self, dbm: f64) -> bool {
        let c = dbm * 100.0;
        c >= f64::from(self.min_cdbm) && c <= f64::from(self.max_cdbm)
    }
}

impl ResponseData for PowerLimits {
    fn parse(data: &[u8]) -> Result<PowerLimits, ResponseError> {
        let d = exact(data, 7, "power limits", "7")?;
        if d[0] != 0x01 {
            return Err(ResponseError::WrongOption {
                what: "power limits",
                got: d[0],
                want: 0x01,
            });
        }
        Ok(PowerLimits {
            set_cdbm: be16(&d[1..]) as i16,
            max_cdbm: be16(&d[3..]) as i16,
            min_cdbm: be16(&d[5..]) as i16,
        })
    }
    fn encode_data(&self, out: &mut Vec<u8>) {
        out.push(0x01);
        for v in [self.set_cdbm, self.max_cdbm, self.min_cdbm] {
            out.extend_from_slice(&v.to_be_bytes());
        }
    }
}

/// 0x65 reply: hop table, kHz.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct HopTable {
    pub freqs_khz: Vec<u32>,
}

impl ResponseData for HopTable {
    fn parse(data: &[u8]) -> Result<HopTable, ResponseError> {
        if !data.len().is_multiple_of(4) {
            return Err(ResponseError::WrongLength {
                what: "hop table",
                got: data.len(),
                want: "4 per entry",
            });
        }
        Ok(HopTable {
            freqs_khz: data
                .chunks(4)
                .map(|c| u32::from_be_bytes([c[0], c[1], c[2], c[3]]))
                .collect(),
        })
    }
    fn encode_data(&self, out: &mut Vec<u8>) {
        for f in &self.freqs_khz {
            out.extend_from_slice(&f.to_be_bytes());
        }
    }
}

/// 0x6A 01 key reply: `01 key value...`.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ReaderConfigValue {
    pub key: u8,
    pub value: Vec<u8>,
}

impl ResponseData for ReaderConfigValue {
    fn parse(data: &[u8]) -> Result<ReaderConfigValue, ResponseError> {
        if data.len() < 2 {
            return Err(ResponseError::WrongLength {
                what: "reader config",
                got: data.len(),
                want: "at least 2",
            });
        }
        if data[0] != 0x01 {
            return Err(ResponseError::WrongOption {
                what: "reader config",
                got: data[0],
                want: 0x01,
            });
        }
        Ok(ReaderConfigValue {
            key: data[1],
            value: data[2..].to_vec(),
        })
    }
    fn encode_data(&self, out: &mut Vec<u8>) {
        out.extend_from_slice(&[0x01, self.key]);
        out.extend_from_slice(&self.value);
    }
}

/// 0x6B protocol key reply: `protocol key value...`.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ProtocolParamValue {
    pub protocol: u8,
    pub key: u8,
    pub value: Vec<u8>,
}

impl ResponseData for ProtocolParamValue {
    fn parse(data: &[u8]) -> Result<ProtocolParamValue, ResponseError> {
        if data.len() < 2 {
            return Err(ResponseError::WrongLength {
                what: "protocol param",
                got: data.len(),
                want: "at least 2",
            });
        }
        Ok(ProtocolParamValue {
            protocol: data[0],
            key: data[1],
            value: data[2..].to_vec(),
        })
    }
    fn encode_data(&self, out: &mut Vec<u8>) {
        out.extend_from_slice(&[self.protocol, self.key]);
        out.extend_from_slice(&self.value);
    }
}

/// 0x72 reply: temperature, deg C.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Temperature {
    pub celsius: i8,
}

impl ResponseData for Temperature {
    fn parse(data: &[u8]) -> Result<Temperature, ResponseError> {
        Ok(Temperature {
            celsius: exact(data, 1, "temperature", "1")?[0] as i8,
        })
    }
    fn encode_data(&self, out: &mut Vec<u8>) {
        out.push(self.celsius as u8);
    }
}

/// Synchronous 0x22 reply: `option, search flags, tag count` with a u8 count (old firmware,
/// 4 bytes) or a u32 count (large population, 7 bytes) (docs/protocol.md 4.12).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ReadTagMultipleReply {
    pub option: u8,
    pub search_flags: u16,
    pub tag_count: u32,
    /// The count was sent as u32.
    pub wide_count: bool,
}

impl ResponseData for ReadTagMultipleReply {
    fn parse(data: &[u8]) -> Result<ReadTagMultipleReply, ResponseError> {
        let (tag_count, wide_count) = match data.len() {
            4 => (u32::from(data[3]), false),
            7 => (
                u32::from_be_bytes([data[3], data[4], data[5], data[6]]),
                true,
            ),
            n => {
                return Err(ResponseError::WrongLength {
                    what: "read tag multiple",
                    got: n,
                    want: "4 or 7",
                })
            }
        };
        Ok(ReadTagMultipleReply {
            option: data[0],
            search_flags: be16(&data[1..]),
            tag_count,
            wide_count,
        })
    }
    fn encode_data(&self, out: &mut Vec<u8>) {
        out.push(self.option);
        out.extend_from_slice(&self.search_flags.to_be_bytes());
        if self.wide_count {
            out.extend_from_slice(&self.tag_count.to_be_bytes());
        } else {
            out.push(self.tag_count as u8);
        }
    }
}

/// 0x29 reply: `metadata flags u16, read option, record count`, then the records.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct TagBuffer {
    pub metadata_flags: u16,
    pub read_option: u8,
    /// Each record must carry exactly `metadata_flags` (the encoder writes what it is given).
    pub records: Vec<TagRecord>,
}

impl ResponseData for TagBuffer {
    fn parse(data: &[u8]) -> Result<TagBuffer, ResponseError> {
        if data.len() < 4 {
            return Err(ResponseError::WrongLength {
                what: "tag buffer",
                got: data.len(),
                want: "at least 4",
            });
        }
        let metadata_flags = be16(data);
        let count = usize::from(data[3]);
        let mut rest = &data[4..];
        let mut records = Vec::with_capacity(count);
        for index in 0..count {
            let (r, used) = TagRecord::parse_prefix(metadata_flags, rest)
                .map_err(|error| ResponseError::BadTagRecord { index, error })?;
            records.push(r);
            rest = &rest[used..];
        }
        if !rest.is_empty() {
            return Err(ResponseError::BadTagRecord {
                index: count,
                error: TagRecordError::TrailingBytes(rest.len()),
            });
        }
        Ok(TagBuffer {
            metadata_flags,
            read_option: data[2],
            records,
        })
    }
    fn encode_data(&self, out: &mut Vec<u8>) {
        out.extend_from_slice(&self.metadata_flags.to_be_bytes());
        out.push(self.read_option);
        out.push(self.records.len() as u8);
        for r in &self.records {
            r.encode(out);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mercury::frame::Direction;
    use crate::mercury::hex;
    use crate::mercury::opcode as op;

    #[test]
    fn nano_version_replies_of_mercury_md_4_1() {
        let b =
            hex("FF 14 03 00 00 14 12 08 00 30 00 00 02 20 15 03 10 01 03 01 47 00 00 00 10 EB FF");
        let f = Frame::parse(Direction::ModuleToHost, &b).unwrap();
        let v = VersionInfo::parse(expect_reply(&f, op::GET_VERSION).unwrap()).unwrap();
        assert_eq!(v.model(), Model::M6eNano);
        assert_eq!(v.firmware_string(), "01.03.01.47");
        assert_eq!(v.bootloader_string(), "14.12.08.00");
        assert_eq!(v.firmware_date_string(), "2015-03-10");
        assert!(v.supports_protocol(5));
        assert!(!v.supports_protocol(3));
        let mut back = Vec::new();
        v.encode_frame(op::GET_VERSION, &mut back).unwrap();
        assert_eq!(back, b);
    }

    #[test]
    fn device_error_is_not_a_parse_error() {
        let mut b = Vec::new();
        encode_response(0x22, 0x0405, &[], &mut b).unwrap();
        let f = Frame::parse(Direction::ModuleToHost, &b).unwrap();
        assert_eq!(
            expect_reply(&f, 0x22),
            Err(ReplyError::Device(DeviceError {
                opcode: 0x22,
                status: Status::AFE_NOT_ON
            }))
        );
        assert_eq!(
            expect_reply(&f, 0x29),
            Err(ReplyError::UnexpectedOpcode {
                want: 0x29,
                got: 0x22
            })
        );
    }

    #[test]
    fn nano_power_limits_and_detection() {
        let p = PowerLimits::parse(&hex("01 0A 8C 0A 8C 00 00")).unwrap();
        assert_eq!(
            p,
            PowerLimits {
                set_cdbm: 2700,
                max_cdbm: 2700,
                min_cdbm: 0
            }
        );
        assert!(p.allows_dbm(27.0) && !p.allows_dbm(27.5));
        let a = AntennaDetection::parse(&hex("05 01 00")).unwrap();
        assert_eq!(a.ports, vec![(1, false)]);
        assert_eq!(
            ReadTagMultipleReply::parse(&hex("00 00 13 00 00 00 10"))
                .unwrap()
                .tag_count,
            16
        );
    }
}

/// The typed reply to a [`Command`](super::commands::Command), see [`Reply::parse_for`].
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Reply {
    /// 0x03 / 0x04.
    Version(VersionInfo),
    CurrentProgram(CurrentProgram),
    Region(RegionReply),
    Protocol(ProtocolReply),
    AntennaPorts(AntennaPorts),
    AntennaDetection(AntennaDetection),
    ReadPower(ReadPower),
    PowerLimits(PowerLimits),
    HopTable(HopTable),
    ReaderConfig(ReaderConfigValue),
    ProtocolParam(ProtocolParamValue),
    ReadTagMultiple(ReadTagMultipleReply),
    TagBuffer(TagBuffer),
    /// A set command or clear buffer: success, no payload expected (any data kept).
    Ack(Vec<u8>),
    /// A reply this module does not type (e.g. to `Command::Other`): the data, verbatim.
    Raw(Vec<u8>),
}

impl Reply {
    /// Checks that `frame` answers `cmd` (opcode, status) and parses its data by the command.
    /// A non-zero status is [`ReplyError::Device`]; for a synchronous read, "no tags found"
    /// (0x0400) is a device status too, which callers usually treat as zero tags.
    pub fn parse_for(
        cmd: &super::commands::Command,
        frame: &Frame<'_>,
    ) -> Result<Reply, ReplyError> {
        use super::commands::Command as C;
        let d = expect_reply(frame, cmd.opcode())?;
        Ok(match cmd {
            C::GetVersion | C::BootFirmware => Reply::Version(VersionInfo::parse(d)?),
            C::GetCurrentProgram => Reply::CurrentProgram(CurrentProgram::parse(d)?),
            C::GetRegion => Reply::Region(RegionReply::parse(d)?),
            C::GetProtocol => Reply::Protocol(ProtocolReply::parse(d)?),
            C::GetAntennaPort { option: 0x00 } => Reply::AntennaPorts(AntennaPorts::parse(d)?),
            C::GetAntennaPort { option: 0x05 } => {
                Reply::AntennaDetection(AntennaDetection::parse(d)?)
            }
            C::GetReadPower => Reply::ReadPower(ReadPower::parse(d)?),
            C::GetReadPowerLimits => Reply::PowerLimits(PowerLimits::parse(d)?),
            C::GetFrequencyHopTable => Reply::HopTable(HopTable::parse(d)?),
            C::GetReaderConfig { .. } => Reply::ReaderConfig(ReaderConfigValue::parse(d)?),
            C::GetProtocolParam { .. } => Reply::ProtocolParam(ProtocolParamValue::parse(d)?),
            C::ReadTagMultiple { .. } => Reply::ReadTagMultiple(ReadTagMultipleReply::parse(d)?),
            C::GetTagBuffer { .. } => Reply::TagBuffer(TagBuffer::parse(d)?),
            C::SetBaudRate { .. }
            | C::SetRegion { .. }
            | C::SetProtocol { .. }
            | C::SetAntennaPort { .. }
            | C::SetAntennaSearchList { .. }
            | C::SetReadPower { .. }
            | C::SetFrequencyHopTable { .. }
            | C::SetReaderConfig { .. }
            | C::SetProtocolParam { .. }
            | C::StartContinuousRead(_)
            | C::ClearTagBuffer => Reply::Ack(d.to_vec()),
            C::GetAntennaPort { .. } | C::StopContinuousRead | C::Other { .. } => {
                Reply::Raw(d.to_vec())
            }
        })
    }
}

#[cfg(test)]
mod reply_tests {
    use super::*;
    use crate::mercury::commands::Command;
    use crate::mercury::frame::Direction;

    fn frame_of(opcode: u8, status: u16, data: &[u8]) -> Vec<u8> {
        let mut v = Vec::new();
        encode_response(opcode, status, data, &mut v).unwrap();
        v
    }

    #[test]
    fn replies_are_typed_by_their_command() {
        let b = frame_of(0x62, 0, &[0x01, 0x0A, 0x8C, 0x0A, 0x8C, 0x00, 0x00]);
        let f = Frame::parse(Direction::ModuleToHost, &b).unwrap();
        assert_eq!(
            Reply::parse_for(&Command::GetReadPowerLimits, &f),
            Ok(Reply::PowerLimits(PowerLimits {
                set_cdbm: 2700,
                max_cdbm: 2700,
                min_cdbm: 0
            }))
        );
        assert!(matches!(
            Reply::parse_for(&Command::GetReadPower, &f),
            Err(ReplyError::Response(ResponseError::WrongLength { .. }))
        ));
        let b = frame_of(0x61, 0, &[0x05, 0x01, 0x01]);
        let f = Frame::parse(Direction::ModuleToHost, &b).unwrap();
        let Ok(Reply::AntennaDetection(a)) = Reply::parse_for(&Command::antenna_detect(), &f)
        else {
            panic!()
        };
        assert_eq!(a.connected_ports().collect::<Vec<_>>(), vec![1]);
        let b = frame_of(0x97, 0x010B, &[]);
        let f = Frame::parse(Direction::ModuleToHost, &b).unwrap();
        assert_eq!(
            Reply::parse_for(&Command::SetRegion { region: 0x08 }, &f),
            Err(ReplyError::Device(DeviceError {
                opcode: 0x97,
                status: Status(0x010B)
            }))
        );
    }
}

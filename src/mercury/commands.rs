//! Typed requests (host -> module), docs/protocol.md 4, 5 and 8.
//!
//! [`Command::encode`] appends a complete frame; [`Command::parse`] turns a checked host ->
//! module frame back into a `Command` (what a fake reader and a replay's time base need).
//! Forms this module does not model come back as [`Command::Other`].

use super::frame::{encode_command, Frame, FrameError};
use super::opcode as op;
use super::tag::flags as meta;

/// Gen2 protocol id (docs/protocol.md 4.6).
pub const PROTOCOL_GEN2: u16 = 0x0005;

/// Region codes (docs/protocol.md 4.4, `tmr_region.h`).
pub mod region {
    pub const NONE: u8 = 0x00;
    pub const NA: u8 = 0x01;
    pub const EU: u8 = 0x02;
    pub const KR: u8 = 0x03;
    pub const IN: u8 = 0x04;
    pub const JP: u8 = 0x05;
    pub const PRC: u8 = 0x06;
    pub const EU2: u8 = 0x07;
    pub const EU3: u8 = 0x08;
    pub const KR2: u8 = 0x09;
    pub const PRC2: u8 = 0x0A;
    pub const AU: u8 = 0x0B;
    pub const NZ: u8 = 0x0C;
    pub const NA2: u8 = 0x0D;
    pub const NA3: u8 = 0x0E;
    pub const OPEN: u8 = 0xFF;

    /// Region names as the configuration spells them (`[reader] region`), with their codes:
    /// every region the Mercury API names (`OPEN-EXTENDED` is the M6e+'s 0xFE).
    pub const NAMES: &[(&str, u8)] = &[
        ("NONE", NONE),
        ("NA", NA),
        ("EU", EU),
        ("KR", KR),
        ("IN", IN),
        ("JP", JP),
        ("PRC", PRC),
        ("EU2", EU2),
        ("EU3", EU3),
        ("KR2", KR2),
        ("PRC2", PRC2),
        ("AU", AU),
        ("NZ", NZ),
        ("NA2", NA2),
        ("NA3", NA3),
        ("IS", 0x0F),
        ("MY", 0x10),
        ("ID", 0x11),
        ("PH", 0x12),
        ("TW", 0x13),
        ("MO", 0x14),
        ("RU", 0x15),
        ("SG", 0x16),
        ("JP2", 0x17),
        ("JP3", 0x18),
        ("VN", 0x19),
        ("TH", 0x1A),
        ("AR", 0x1B),
        ("HK", 0x1C),
        ("BD", 0x1D),
        ("EU4", 0x1E),
        ("UNIVERSAL", 0x1F),
        ("IS2", 0x20),
        ("NA4", 0x21),
        ("OPEN-EXTENDED", 0xFE),
        ("OPEN", OPEN),
    ];

    /// Channel plans of the regions docs/protocol.md 4.4 gives (kHz, inclusive, from the Nano's
    /// release notes): the firmware refuses a channel outside its region's bands (0x0104 /
    /// 0x0105). Regions not listed are not checked.
    pub const BANDS_KHZ: &[(&str, &[(u32, u32)])] = &[
        ("EU3", &[(865_600, 867_600)]),
        ("IN", &[(865_000, 867_000)]),
        ("NA2", &[(917_400, 927_200)]),
        ("NA3", &[(917_500, 922_500)]),
        ("JP", &[(916_800, 923_400)]),
        ("PRC", &[(920_125, 924_875)]),
        ("KR2", &[(917_000, 923_500)]),
        ("AU", &[(920_000, 926_000)]),
        ("NZ", &[(922_000, 927_500)]),
        ("OPEN", &[(859_000, 873_000), (915_000, 930_000)]),
    ];

    /// The bands of a region name (case-insensitive), if its channel plan is known.
    pub fn bands_khz(name: &str) -> Option<&'static [(u32, u32)]> {
        BANDS_KHZ
            .iter()
            .find(|(n, _)| n.eq_ignore_ascii_case(name))
            .map(|&(_, b)| b)
    }

    /// `Err` with the region's bands spelt out when `freq_khz` lies outside them; `Ok` when it
    /// lies inside, or when the region's plan is not known.
    pub fn check_channel(name: &str, freq_khz: u32) -> Result<(), String> {
        match bands_khz(name) {
            Some(bands) if !bands.iter().any(|&(lo, hi)| (lo..=hi).contains(&freq_khz)) => {
                let spelt: Vec<String> = bands
                    .iter()
                    .map(|(lo, hi)| format!("{lo}..={hi} kHz"))
                    .collect();
                Err(spelt.join(", "))
            }
            _ => Ok(()),
        }
    }

    /// Code of a region name, case-insensitive.
    pub fn from_name(name: &str) -> Option<u8> {
        NAMES
            .iter()
            .find(|(n, _)| n.eq_ignore_ascii_case(name))
            .map(|&(_, c)| c)
    }

    pub fn name(code: u8) -> Option<&'static str> {
        NAMES.iter().find(|&&(_, c)| c == code).map(|&(n, _)| n)
    }
}

/// Reader configuration keys (docs/protocol.md 4.9).
pub mod config_key {
    pub const UNIQUE_BY_ANTENNA: u8 = 0x00;
    pub const TRANSMIT_POWER_SAVE: u8 = 0x01;
    pub const EXTENDED_EPC: u8 = 0x02;
    pub const SAFETY_ANTENNA_CHECK: u8 = 0x04;
    pub const SAFETY_TEMPERATURE_CHECK: u8 = 0x05;
    pub const RECORD_HIGHEST_RSSI: u8 = 0x06;
    pub const UNIQUE_BY_DATA: u8 = 0x08;
    pub const ENABLE_READ_FILTER: u8 = 0x0C;
    pub const READ_FILTER_TIMEOUT: u8 = 0x0D;
    pub const MESSAGE_TRANSPORT: u8 = 0x0E;
    pub const PRODUCT_GROUP_ID: u8 = 0x12;
    pub const PRODUCT_ID: u8 = 0x13;
    pub const SEND_CRC: u8 = 0x1B;
}

/// Gen2 protocol parameter keys (docs/protocol.md 4.10).
pub mod gen2_key {
    pub const SESSION: u8 = 0x00;
    pub const TARGET: u8 = 0x01;
    pub const TAG_ENCODING: u8 = 0x02;
    pub const BLF: u8 = 0x10;
    pub const TARI: u8 = 0x11;
    pub const Q: u8 = 0x12;
}

/// Search flags of read tag multiple (docs/protocol.md 4.12).
pub mod search {
    pub const CONFIGURED_LIST: u16 = 0x0003;
    pub const EMBEDDED_COMMAND: u16 = 0x0004;
    pub const TAG_STREAMING: u16 = 0x0008;
    pub const LARGE_TAG_POPULATION: u16 = 0x0010;
    pub const STATUS_REPORT_STREAMING: u16 = 0x0020;
    pub const RETURN_ON_N_TAGS: u16 = 0x0040;
    pub const STATS_REPORT_STREAMING: u16 = 0x0100;
    pub const GPI_TRIGGER: u16 = 0x0200;
    /// What URA/SparkFun stream with: configured list + streaming + large population.
    pub const STREAMING_DEFAULT: u16 = CONFIGURED_LIST | TAG_STREAMING | LARGE_TAG_POPULATION;
}

/// 0x2F option bytes (docs/protocol.md 5.1, 5.6).
pub const CONTINUOUS_START: u8 = 0x01;
pub const CONTINUOUS_STOP: u8 = 0x02;

/// Gen2 inventory target (docs/protocol.md 4.10, key 0x01).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Gen2Target {
    A,
    B,
    AB,
    BA,
}

impl Gen2Target {
    pub fn to_wire(self) -> [u8; 2] {
        match self {
            Gen2Target::A => [0x01, 0x00],
            Gen2Target::B => [0x01, 0x01],
            Gen2Target::AB => [0x00, 0x00],
            Gen2Target::BA => [0x00, 0x01],
        }
    }

    pub fn from_wire(b: [u8; 2]) -> Option<Gen2Target> {
        Some(match b {
            [0x01, 0x00] => Gen2Target::A,
            [0x01, 0x01] => Gen2Target::B,
            [0x00, 0x00] => Gen2Target::AB,
            [0x00, 0x01] => Gen2Target::BA,
            _ => return None,
        })
    }
}

/// 0x2F start-continuous-read parameters (docs/protocol.md 5.1) for a Gen2 embedded 0x22.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ContinuousRead {
    /// Search flags of the embedded 0x22 (e.g. [`search::STREAMING_DEFAULT`] = 0x001B).
    pub search_flags: u16,
    /// Search cycle length, ms: how often the end-of-cycle frame comes.
    pub cycle_ms: u16,
    /// Metadata wanted in each record (0x01FF as URA, 0x0FFF with newer API defaults).
    pub metadata_flags: u16,
}

impl Default for ContinuousRead {
    /// The URA/SparkFun form: flags 0x001B, 1000 ms cycles, metadata 0x01FF.
    fn default() -> ContinuousRead {
        ContinuousRead {
            search_flags: search::STREAMING_DEFAULT,
            cycle_ms: 1000,
            metadata_flags: meta::URA_DEFAULT,
        }
    }
}

/// A request the daemon (or a fake host) sends.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Command {
    /// 0x03, the baud-rate probe.
    GetVersion,
    /// 0x0C: bootloader or application?
    GetCurrentProgram,
    /// 0x04: leave the bootloader.
    BootFirmware,
    /// 0x06 u32 baud.
    SetBaudRate { baud: u32 },
    /// 0x97 region code (short form).
    SetRegion { region: u8 },
    /// 0x67.
    GetRegion,
    /// 0x93 u16 protocol id.
    SetProtocol { protocol: u16 },
    /// 0x63.
    GetProtocol,
    /// 0x91 tx rx: current TX/RX port.
    SetAntennaPort { tx: u8, rx: u8 },
    /// 0x91 02 (tx rx)*: antenna search list.
    SetAntennaSearchList { ports: Vec<(u8, u8)> },
    /// 0x61 option: 0x00 current ports, 0x05 antenna detection, ...
    GetAntennaPort { option: u8 },
    /// 0x92 s16 centi-dBm.
    SetReadPower { cdbm: i16 },
    /// 0x62 00.
    GetReadPower,
    /// 0x62 01: power with limits.
    GetReadPowerLimits,
    /// 0x95 list of u32 kHz; one entry = fixed frequency.
    SetFrequencyHopTable { freqs_khz: Vec<u32> },
    /// 0x65.
    GetFrequencyHopTable,
    /// 0x9A 01 key value.
    SetReaderConfig { key: u8, value: Vec<u8> },
    /// 0x6A 01 key.
    GetReaderConfig { key: u8 },
    /// 0x9B protocol key value.
    SetProtocolParam {
        protocol: u8,
        key: u8,
        value: Vec<u8>,
    },
    /// 0x6B protocol key.
    GetProtocolParam { protocol: u8, key: u8 },
    /// 0x2F 00 00 01 22 ...: start continuous reading.
    StartContinuousRead(ContinuousRead),
    /// 0x2F 00 00 02: stop continuous reading.
    StopContinuousRead,
    /// 0x22 synchronous inventory, modern form: option, search flags, timeout, and metadata
    /// flags when option bit 0x10 is set.
    ReadTagMultiple {
        option: u8,
        search_flags: u16,
        timeout_ms: u16,
        metadata_flags: Option<u16>,
    },
    /// 0x29 metadata flags, read option.
    GetTagBuffer {
        metadata_flags: u16,
        read_option: u8,
    },
    /// 0x2A.
    ClearTagBuffer,
    /// Anything else, kept verbatim.
    Other { opcode: u8, data: Vec<u8> },
}

impl Command {
    /// `9A 01 0C 00`: read filter off (required for streaming), or on (`.. 01`) for sync reads.
    pub fn set_read_filter(enabled: bool) -> Command {
        Command::SetReaderConfig {
            key: config_key::ENABLE_READ_FILTER,
            value: vec![u8::from(enabled)],
        }
    }

    /// `9B 05 00 s`: Gen2 session S0..S3.
    pub fn set_gen2_session(session: u8) -> Command {
        Command::SetProtocolParam {
            protocol: PROTOCOL_GEN2 as u8,
            key: gen2_key::SESSION,
            value: vec![session],
        }
    }

    /// `9B 05 01 ..`: Gen2 target.
    pub fn set_gen2_target(target: Gen2Target) -> Command {
        Command::SetProtocolParam {
            protocol: PROTOCOL_GEN2 as u8,
            key: gen2_key::TARGET,
            value: target.to_wire().to_vec(),
        }
    }

    /// `93 00 05`.
    pub fn set_protocol_gen2() -> Command {
        Command::SetProtocol {
            protocol: PROTOCOL_GEN2,
        }
    }

    /// `61 05`: which ports have an antenna.
    pub fn antenna_detect() -> Command {
        Command::GetAntennaPort { option: 0x05 }
    }

    /// Read power from dBm, rounded to centi-dBm.
    pub fn set_read_power_dbm(dbm: f64) -> Command {
        Command::SetReadPower {
            cdbm: (dbm * 100.0).round() as i16,
        }
    }

    pub fn opcode(&self) -> u8 {
        match self {
            Command::GetVersion => op::GET_VERSION,
            Command::GetCurrentProgram => op::GET_CURRENT_PROGRAM,
            Command::BootFirmware => op::BOOT_FIRMWARE,
            Command::SetBaudRate { .. } => op::SET_BAUD_RATE,
            Command::SetRegion { .. } => op::SET_REGION,
            Command::GetRegion => op::GET_REGION,
            Command::SetProtocol { .. } => op::SET_TAG_PROTOCOL,
            Command::GetProtocol => op::GET_TAG_PROTOCOL,
            Command::SetAntennaPort { .. } | Command::SetAntennaSearchList { .. } => {
                op::SET_ANTENNA_PORT
            }
            Command::GetAntennaPort { .. } => op::GET_ANTENNA_PORT,
            Command::SetReadPower { .. } => op::SET_READ_TX_POWER,
            Command::GetReadPower | Command::GetReadPowerLimits => op::GET_READ_TX_POWER,
            Command::SetFrequencyHopTable { .. } => op::SET_FREQUENCY_HOP_TABLE,
            Command::GetFrequencyHopTable => op::GET_FREQUENCY_HOP_TABLE,
            Command::SetReaderConfig { .. } => op::SET_READER_CONFIG,
            Command::GetReaderConfig { .. } => op::GET_READER_CONFIG,
            Command::SetProtocolParam { .. } => op::SET_PROTOCOL_PARAM,
            Command::GetProtocolParam { .. } => op::GET_PROTOCOL_PARAM,
            Command::StartContinuousRead(_) | Command::StopContinuousRead => {
                op::MULTI_PROTOCOL_TAG_OP
            }
            Command::ReadTagMultiple { .. } => op::READ_TAG_MULTIPLE,
            Command::GetTagBuffer { .. } => op::GET_TAG_BUFFER,
            Command::ClearTagBuffer => op::CLEAR_TAG_BUFFER,
            Command::Other { opcode, .. } => *opcode,
        }
    }

    /// Appends the data bytes (after the opcode).
    pub fn encode_data(&self, out: &mut Vec<u8>) {
        match self {
            Command::GetVersion
            | Command::GetCurrentProgram
            | Command::BootFirmware
            | Command::GetRegion
            | Command::GetProtocol
            | Command::GetFrequencyHopTable
            | Command::ClearTagBuffer => {}
            Command::SetBaudRate { baud } => out.extend_from_slice(&baud.to_be_bytes()),
            Command::SetRegion { region } => out.push(*region),
            Command::SetProtocol { protocol } => out.extend_from_slice(&protocol.to_be_bytes()),
            Command::SetAntennaPort { tx, rx } => out.extend_from_slice(&[*tx, *rx]),
            Command::SetAntennaSearchList { ports } => {
                out.push(0x02);
                for (tx, rx) in ports {
                    out.extend_from_slice(&[*tx, *rx]);
                }
            }
            Command::GetAntennaPort { option } => out.push(*option),
            Command::SetReadPower { cdbm } => out.extend_from_slice(&cdbm.to_be_bytes()),
            Command::GetReadPower => out.push(0x00),
            Command::GetReadPowerLimits => out.push(0x01),
            Command::SetFrequencyHopTable { freqs_khz } => {
                for f in freqs_khz {
                    out.extend_from_slice(&f.to_be_bytes());
                }
            }
            Command::SetReaderConfig { key, value } => {
                out.extend_from_slice(&[0x01, *key]);
                out.extend_from_slice(value);
            }
            Command::GetReaderConfig { key } => out.extend_from_slice(&[0x01, *key]),
            Command::SetProtocolParam {
                protocol,
                key,
                value,
            } => {
                out.extend_from_slice(&[*protocol, *key]);
                out.extend_from_slice(value);
            }
            Command::GetProtocolParam { protocol, key } => {
                out.extend_from_slice(&[*protocol, *key])
            }
            Command::StartContinuousRead(c) => {
                // timeout 0, option start, sub-opcode 0x22, wrapper search flags 0, Gen2, PLEN,
                // then the embedded 0x22 (docs/protocol.md 5.1; PLEN excludes the embedded opcode).
                out.extend_from_slice(&[0x00, 0x00, CONTINUOUS_START, op::READ_TAG_MULTIPLE]);
                out.extend_from_slice(&[0x00, 0x00, PROTOCOL_GEN2 as u8, 0x07]);
                out.extend_from_slice(&[op::READ_TAG_MULTIPLE, 0x10]);
                out.extend_from_slice(&c.search_flags.to_be_bytes());
                out.extend_from_slice(&c.cycle_ms.to_be_bytes());
                out.extend_from_slice(&c.metadata_flags.to_be_bytes());
            }
            Command::StopContinuousRead => out.extend_from_slice(&[0x00, 0x00, CONTINUOUS_STOP]),
            Command::ReadTagMultiple {
                option,
                search_flags,
                timeout_ms,
                metadata_flags,
            } => {
                out.push(*option);
                out.extend_from_slice(&search_flags.to_be_bytes());
                out.extend_from_slice(&timeout_ms.to_be_bytes());
                if let Some(m) = metadata_flags {
                    out.extend_from_slice(&m.to_be_bytes());
                }
            }
            Command::GetTagBuffer {
                metadata_flags,
                read_option,
            } => {
                out.extend_from_slice(&metadata_flags.to_be_bytes());
                out.push(*read_option);
            }
            Command::Other { data, .. } => out.extend_from_slice(data),
        }
    }

    /// Appends the complete frame. Errors only when the data exceed 250 bytes (a hop table of
    /// more than 62 entries, an over-long `Other`).
    pub fn encode(&self, out: &mut Vec<u8>) -> Result<(), FrameError> {
        let mut data = Vec::with_capacity(32);
        self.encode_data(&mut data);
        encode_command(self.opcode(), &data, out)
    }

    /// The complete frame as a new vector.
    pub fn to_frame_bytes(&self) -> Result<Vec<u8>, FrameError> {
        let mut v = Vec::new();
        self.encode(&mut v)?;
        Ok(v)
    }

    /// The typed command of a host -> module frame; unmodelled forms become `Other`.
    pub fn parse(frame: &Frame<'_>) -> Command {
        Command::from_parts(frame.opcode(), frame.data())
    }

    /// The typed command of an opcode and its data bytes.
    pub fn from_parts(opcode: u8, d: &[u8]) -> Command {
        let be16 = |b: &[u8]| u16::from_be_bytes([b[0], b[1]]);
        let parsed = match (opcode, d.len()) {
            (op::GET_VERSION, 0) => Some(Command::GetVersion),
            (op::GET_CURRENT_PROGRAM, 0) => Some(Command::GetCurrentProgram),
            (op::BOOT_FIRMWARE, 0) => Some(Command::BootFirmware),
            (op::SET_BAUD_RATE, 4) => Some(Command::SetBaudRate {
                baud: u32::from_be_bytes([d[0], d[1], d[2], d[3]]),
            }),
            (op::SET_REGION, 1) => Some(Command::SetRegion { region: d[0] }),
            (op::GET_REGION, 0) => Some(Command::GetRegion),
            (op::SET_TAG_PROTOCOL, 2) => Some(Command::SetProtocol { protocol: be16(d) }),
            (op::GET_TAG_PROTOCOL, 0) => Some(Command::GetProtocol),
            // Two bytes are always `tx rx`; option forms (02 list, 04 powers) are longer.
            (op::SET_ANTENNA_PORT, 2) => Some(Command::SetAntennaPort { tx: d[0], rx: d[1] }),
            (op::SET_ANTENNA_PORT, n) if n >= 3 && n % 2 == 1 && d[0] == 0x02 => {
                Some(Command::SetAntennaSearchList {
                    ports: d[1..].chunks(2).map(|p| (p[0], p[1])).collect(),
                })
            }
            (op::GET_ANTENNA_PORT, 1) => Some(Command::GetAntennaPort { option: d[0] }),
            (op::SET_READ_TX_POWER, 2) => Some(Command::SetReadPower {
                cdbm: be16(d) as i16,
            }),
            (op::GET_READ_TX_POWER, 1) if d[0] == 0x00 => Some(Command::GetReadPower),
            (op::GET_READ_TX_POWER, 1) if d[0] == 0x01 => Some(Command::GetReadPowerLimits),
            // A hop table is a whole number of u32 kHz; 0x95 0x01.. option forms are 5 bytes
            // starting with a small option byte, and stay `Other`.
            (op::SET_FREQUENCY_HOP_TABLE, n) if n > 0 && n % 4 == 0 => {
                Some(Command::SetFrequencyHopTable {
                    freqs_khz: d
                        .chunks(4)
                        .map(|c| u32::from_be_bytes([c[0], c[1], c[2], c[3]]))
                        .collect(),
                })
            }
            (op::GET_FREQUENCY_HOP_TABLE, 0) => Some(Command::GetFrequencyHopTable),
            (op::SET_READER_CONFIG, n) if n >= 2 && d[0] == 0x01 => {
                Some(Command::SetReaderConfig {
                    key: d[1],
                    value: d[2..].to_vec(),
                })
            }
            (op::GET_READER_CONFIG, 2) if d[0] == 0x01 => {
                Some(Command::GetReaderConfig { key: d[1] })
            }
            (op::SET_PROTOCOL_PARAM, n) if n >= 2 => Some(Command::SetProtocolParam {
                protocol: d[0],
                key: d[1],
                value: d[2..].to_vec(),
            }),
            (op::GET_PROTOCOL_PARAM, 2) => Some(Command::GetProtocolParam {
                protocol: d[0],
                key: d[1],
            }),
            (op::MULTI_PROTOCOL_TAG_OP, 3) if d == [0x00, 0x00, CONTINUOUS_STOP] => {
                Some(Command::StopContinuousRead)
            }
            (op::MULTI_PROTOCOL_TAG_OP, 16)
                if d[..10]
                    == [
                        0x00,
                        0x00,
                        CONTINUOUS_START,
                        0x22,
                        0x00,
                        0x00,
                        0x05,
                        0x07,
                        0x22,
                        0x10,
                    ] =>
            {
                Some(Command::StartContinuousRead(ContinuousRead {
                    search_flags: be16(&d[10..]),
                    cycle_ms: be16(&d[12..]),
                    metadata_flags: be16(&d[14..]),
                }))
            }
            (op::READ_TAG_MULTIPLE, 5) if d[0] & 0x10 == 0 => Some(Command::ReadTagMultiple {
                option: d[0],
                search_flags: be16(&d[1..]),
                timeout_ms: be16(&d[3..]),
                metadata_flags: None,
            }),
            (op::READ_TAG_MULTIPLE, 7) if d[0] & 0x10 != 0 => Some(Command::ReadTagMultiple {
                option: d[0],
                search_flags: be16(&d[1..]),
                timeout_ms: be16(&d[3..]),
                metadata_flags: Some(be16(&d[5..])),
            }),
            (op::GET_TAG_BUFFER, 3) => Some(Command::GetTagBuffer {
                metadata_flags: be16(d),
                read_option: d[2],
            }),
            (op::CLEAR_TAG_BUFFER, 0) => Some(Command::ClearTagBuffer),
            _ => None,
        };
        parsed.unwrap_or_else(|| Command::Other {
            opcode,
            data: d.to_vec(),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mercury::hex;

    #[test]
    fn channels_are_checked_against_the_region_plan() {
        assert_eq!(region::check_channel("eu3", 867_500), Ok(()));
        assert_eq!(
            region::check_channel("EU3", 915_000),
            Err("865600..=867600 kHz".to_string())
        );
        assert!(region::check_channel("OPEN", 920_000).is_ok());
        assert!(region::check_channel("OPEN", 900_000).is_err());
        // No plan known: not checked here (the module itself answers).
        assert_eq!(region::check_channel("RU", 915_000), Ok(()));
    }

    /// The minimum streaming sequence of docs/protocol.md 8 and the other frames of section 4.
    #[test]
    fn section_8_sequence_is_byte_exact() {
        let cases = [
            (Command::GetVersion, "FF 00 03 1D 0C"),
            (Command::GetCurrentProgram, "FF 00 0C 1D 03"),
            (Command::BootFirmware, "FF 00 04 1D 0B"),
            (
                Command::SetBaudRate { baud: 115_200 },
                "FF 04 06 00 01 C2 00 A4 60",
            ),
            (
                Command::SetRegion {
                    region: region::EU3,
                },
                "FF 01 97 08 4B B5",
            ),
            (
                Command::SetRegion {
                    region: region::NA2,
                },
                "FF 01 97 0D 4B B0",
            ),
            (Command::set_protocol_gen2(), "FF 02 93 00 05 51 7D"),
            (
                Command::SetAntennaPort { tx: 1, rx: 1 },
                "FF 02 91 01 01 70 3B",
            ),
            (
                Command::SetAntennaSearchList {
                    ports: vec![(1, 1)],
                },
                "FF 03 91 02 01 01 42 C5",
            ),
            (Command::set_read_power_dbm(27.0), "FF 02 92 0A 8C 4B D5"),
            (Command::SetReadPower { cdbm: 2200 }, "FF 02 92 08 98 49 C1"),
            (Command::set_read_filter(false), "FF 03 9A 01 0C 00 A3 5D"),
            (Command::set_read_filter(true), "FF 03 9A 01 0C 01 A3 5C"),
            (
                Command::StartContinuousRead(ContinuousRead::default()),
                "FF 10 2F 00 00 01 22 00 00 05 07 22 10 00 1B 03 E8 01 FF DD 2B",
            ),
            (Command::StopContinuousRead, "FF 03 2F 00 00 02 5E 86"),
            (
                Command::ReadTagMultiple {
                    option: 0,
                    search_flags: 0x0013,
                    timeout_ms: 1000,
                    metadata_flags: None,
                },
                "FF 05 22 00 00 13 03 E8 29 05",
            ),
            (
                Command::GetTagBuffer {
                    metadata_flags: 0x01FF,
                    read_option: 0,
                },
                "FF 03 29 01 FF 00 1B 03",
            ),
            (Command::ClearTagBuffer, "FF 00 2A 1D 25"),
        ];
        for (cmd, want) in cases {
            let bytes = cmd.to_frame_bytes().unwrap();
            assert_eq!(bytes, hex(want), "{cmd:?}");
            let f = Frame::parse(super::super::frame::Direction::HostToModule, &bytes).unwrap();
            assert_eq!(Command::parse(&f), cmd);
        }
    }

    #[test]
    fn gen2_session_target_and_detect_forms() {
        let mut d = Vec::new();
        Command::set_gen2_session(0).encode_data(&mut d);
        assert_eq!(d, [0x05, 0x00, 0x00]);
        d.clear();
        Command::set_gen2_target(Gen2Target::A).encode_data(&mut d);
        assert_eq!(d, [0x05, 0x01, 0x01, 0x00]);
        d.clear();
        Command::antenna_detect().encode_data(&mut d);
        assert_eq!(d, [0x05]);
        d.clear();
        Command::SetFrequencyHopTable {
            freqs_khz: vec![867_500],
        }
        .encode_data(&mut d);
        assert_eq!(d, 867_500u32.to_be_bytes());
        assert_eq!(region::from_name("eu3"), Some(0x08));
        assert_eq!(region::name(0x0D), Some("NA2"));
    }
}

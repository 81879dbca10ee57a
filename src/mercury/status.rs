//! Status words (docs/protocol.md 7) and the device error they make.
//!
//! A status word is what the *module* says about a command; it is never a framing problem.
//! Framing problems are [`crate::mercury::frame::FrameError`] and decoder counters.

use std::fmt;

/// The 16-bit status word at offset 3 of every module -> host frame (big-endian).
#[derive(Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub struct Status(pub u16);

impl Status {
    pub const SUCCESS: Status = Status(0x0000);
    pub const WRONG_DATA_LENGTH: Status = Status(0x0100);
    pub const INVALID_OPCODE: Status = Status(0x0101);
    pub const NO_TAGS_FOUND: Status = Status(0x0400);
    pub const AFE_NOT_ON: Status = Status(0x0405);
    pub const ANTENNA_NOT_CONNECTED: Status = Status(0x0503);
    pub const TEMPERATURE_EXCEEDS_LIMITS: Status = Status(0x0504);
    pub const HIGH_RETURN_LOSS: Status = Status(0x0505);
    pub const TAG_BUFFER_FULL: Status = Status(0x0601);

    pub fn is_success(self) -> bool {
        self.0 == 0
    }

    /// The code's name from docs/protocol.md 7 (the API's `tmr_status.h`), if known.
    pub fn name(self) -> Option<&'static str> {
        Some(match self.0 {
            0x0000 => "success",
            0x0100 => "wrong number of data bytes",
            0x0101 => "invalid opcode",
            0x0102 => "opcode not supported",
            0x0103 => "requested power too high",
            0x0104 => "frequency outside allowed range",
            0x0105 => "parameter value invalid",
            0x0106 => "requested power too low",
            0x0109 => "unimplemented feature",
            0x010A => "invalid baud rate",
            0x010B => "invalid region",
            0x010C => "invalid license key",
            0x0200 => "firmware image CRC bad",
            0x0201 => "invalid application end address",
            0x0300..=0x0306 => "flash error",
            0x0400 => "no tags found",
            0x0401 => "no protocol defined",
            0x0402 => "invalid protocol specified",
            0x0403 => "write ok but lock failed",
            0x0404 => "no data could be read",
            0x0405 => "AFE not on (region not set)",
            0x0406 => "tag write failed",
            0x0407 => "not implemented for this protocol",
            0x0408 => "invalid write data",
            0x0409 => "invalid address",
            0x040A => "general tag error",
            0x040B => "data too large",
            0x040C => "invalid kill password",
            0x040E => "kill failed",
            0x040F..=0x0413 => "internal protocol error",
            0x0420 => "Gen2 tag error: other",
            0x0423 => "Gen2 tag error: memory overrun (bad PC)",
            0x0424 => "Gen2 tag error: memory locked",
            0x0425 => "Gen2V2 authenticate error",
            0x0426 => "Gen2V2 untraceable error",
            0x042B => "Gen2 tag error: insufficient power",
            0x042F => "Gen2 tag error: non-specific",
            0x0430 => "Gen2 tag error: unknown",
            0x04A7 => "Gen2V2 authentication failed",
            0x0500 => "frequency outside range",
            0x0501 => "channel occupied (LBT)",
            0x0502 => "transmitter on",
            0x0503 => "antenna not connected",
            0x0504 => "temperature exceeds limits",
            0x0505 => "high return loss",
            0x0507 => "invalid antenna configuration",
            0x0509 => "input voltage out of range",
            0x0600 => "not enough tags in buffer",
            0x0601 => "tag ID buffer full",
            0x0602 => "repeated tag ID",
            0x0603 => "too many tags requested",
            0x0604 => "tag operation needs host authentication data",
            0x7F00 => "unknown system error",
            0x7F01 => "firmware assert",
            _ => return None,
        })
    }
}

impl fmt::Display for Status {
    /// `0x0504 temperature exceeds limits`, or `0x1234 unknown status` for codes not in the table.
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(
            f,
            "0x{:04X} {}",
            self.0,
            self.name().unwrap_or("unknown status")
        )
    }
}

impl fmt::Debug for Status {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "Status({self})")
    }
}

/// The module refused or failed a command: its opcode and the non-zero status word it sent.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
#[error("module answered opcode 0x{opcode:02X} with status {status}")]
pub struct DeviceError {
    pub opcode: u8,
    pub status: Status,
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn display_carries_code_and_name() {
        assert_eq!(
            Status(0x0504).to_string(),
            "0x0504 temperature exceeds limits"
        );
        assert_eq!(Status(0x0400).to_string(), "0x0400 no tags found");
        assert_eq!(Status(0x0302).name(), Some("flash error"));
        assert_eq!(Status(0x1234).to_string(), "0x1234 unknown status");
        let e = DeviceError {
            opcode: 0x22,
            status: Status::AFE_NOT_ON,
        };
        assert_eq!(
            e.to_string(),
            "module answered opcode 0x22 with status 0x0405 AFE not on (region not set)"
        );
    }
}

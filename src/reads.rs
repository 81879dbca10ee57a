//! The reads stage: stream messages from the reader become [`TagRead`]s with real times.
//!
//! Pure: host time stamps come in with the bytes (capture `t_us`, or the live clock), nothing
//! here reads a clock. Time reconstruction follows DESIGN.md "Field conventions" (`t`) and
//! mercury.md 6.3: a streamed read's time is the start of its search cycle plus the record's
//! millisecond offset.

use std::fmt;
use std::str::FromStr;

/// Longest EPC the protocol can carry in a tag record: 496 bits (the Gen2 EPC bank maximum).
pub const EPC_MAX_BYTES: usize = 62;

/// An EPC (the tag's identifier, without PC, XPC or tag CRC), stored inline so a read is `Copy`
/// and routing it allocates nothing.
#[derive(Clone, Copy, PartialEq, Eq, Hash)]
pub struct Epc {
    len: u8,
    bytes: [u8; EPC_MAX_BYTES],
}

impl Epc {
    /// `None` when `bytes` is longer than [`EPC_MAX_BYTES`].
    pub fn from_slice(bytes: &[u8]) -> Option<Epc> {
        if bytes.len() > EPC_MAX_BYTES {
            return None;
        }
        let mut epc = Epc {
            len: bytes.len() as u8,
            bytes: [0; EPC_MAX_BYTES],
        };
        epc.bytes[..bytes.len()].copy_from_slice(bytes);
        Some(epc)
    }

    pub fn as_bytes(&self) -> &[u8] {
        &self.bytes[..self.len as usize]
    }

    /// Upper-case hex, as in the `READ` object's `epc` field.
    pub fn to_hex(&self) -> String {
        self.to_string()
    }
}

impl fmt::Display for Epc {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        for b in self.as_bytes() {
            write!(f, "{b:02X}")?;
        }
        Ok(())
    }
}

impl fmt::Debug for Epc {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "Epc({self})")
    }
}

/// Why a hex EPC string was refused.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum EpcParseError {
    #[error("an EPC needs an even number of hex digits, got {0}")]
    OddLength(usize),
    #[error("'{0}' is not a hex digit")]
    NotHex(char),
    #[error("an EPC is at most 62 bytes (124 hex digits), got {0} bytes")]
    TooLong(usize),
    #[error("an EPC cannot be empty")]
    Empty,
}

impl FromStr for Epc {
    type Err = EpcParseError;

    /// Hex, case-insensitive, as in the configuration's `probe_epc`.
    fn from_str(s: &str) -> Result<Epc, EpcParseError> {
        let s = s.trim();
        if s.is_empty() {
            return Err(EpcParseError::Empty);
        }
        if let Some(c) = s.chars().find(|c| !c.is_ascii_hexdigit()) {
            return Err(EpcParseError::NotHex(c));
        }
        if s.len() % 2 != 0 {
            return Err(EpcParseError::OddLength(s.len()));
        }
        let n = s.len() / 2;
        if n > EPC_MAX_BYTES {
            return Err(EpcParseError::TooLong(n));
        }
        let mut bytes = [0u8; EPC_MAX_BYTES];
        for (i, b) in bytes.iter_mut().enumerate().take(n) {
            *b = u8::from_str_radix(&s[2 * i..2 * i + 2], 16).expect("checked hex digits");
        }
        Ok(Epc {
            len: n as u8,
            bytes,
        })
    }
}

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
    /// Reconstructed time of the read on the run's clock, microseconds (DESIGN.md `t`).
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
    /// The record's own millisecond time stamp (cycle- or command-relative, mercury.md 6.3).
    pub timestamp_ms: u32,
    pub source: ReadSource,
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn epc_parses_case_insensitively_and_prints_upper_case() {
        let epc: Epc = "e28011700000020a0b0c0d01".parse().unwrap();
        assert_eq!(epc.as_bytes().len(), 12);
        assert_eq!(epc.to_hex(), "E28011700000020A0B0C0D01");
    }

    #[test]
    fn epc_parse_errors_say_what_is_wrong() {
        assert_eq!("abc".parse::<Epc>(), Err(EpcParseError::OddLength(3)));
        assert_eq!("zz".parse::<Epc>(), Err(EpcParseError::NotHex('z')));
        assert_eq!("".parse::<Epc>(), Err(EpcParseError::Empty));
        assert_eq!(
            "00".repeat(63).parse::<Epc>(),
            Err(EpcParseError::TooLong(63))
        );
    }
}

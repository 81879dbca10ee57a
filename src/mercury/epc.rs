//! The EPC, a tag's identifier as a tag record carries it (docs/protocol.md 6).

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
        self.hex(&mut [0; 2 * EPC_MAX_BYTES]).to_string()
    }

    /// The hex in `buf`, by table, not `format!` per byte: this runs for every `READ` object.
    fn hex<'b>(&self, buf: &'b mut [u8; 2 * EPC_MAX_BYTES]) -> &'b str {
        const HEX: &[u8; 16] = b"0123456789ABCDEF";
        let bytes = self.as_bytes();
        for (pair, &b) in buf.chunks_exact_mut(2).zip(bytes) {
            pair[0] = HEX[usize::from(b >> 4)];
            pair[1] = HEX[usize::from(b & 0x0F)];
        }
        std::str::from_utf8(&buf[..2 * bytes.len()]).expect("hex digits")
    }
}

impl Default for Epc {
    /// The empty EPC.
    fn default() -> Epc {
        Epc {
            len: 0,
            bytes: [0; EPC_MAX_BYTES],
        }
    }
}

impl fmt::Display for Epc {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.hex(&mut [0; 2 * EPC_MAX_BYTES]))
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
        if !s.len().is_multiple_of(2) {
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
    fn epc_hex_and_hash_cover_every_byte_value_and_length() {
        use std::collections::hash_map::DefaultHasher;
        use std::hash::{Hash, Hasher};
        let hash = |e: &Epc| {
            let mut h = DefaultHasher::new();
            e.hash(&mut h);
            h.finish()
        };
        let all: Vec<u8> = (0..=255).collect();
        for chunk in all
            .chunks(EPC_MAX_BYTES)
            .chain([&[][..], &[0u8; EPC_MAX_BYTES][..]])
        {
            let epc = Epc::from_slice(chunk).unwrap();
            let want: String = chunk.iter().map(|b| format!("{b:02X}")).collect();
            assert_eq!(epc.to_hex(), want);
            assert_eq!(epc.to_string(), want);
            if !chunk.is_empty() {
                let again: Epc = want.parse().unwrap();
                assert_eq!(again, epc);
                assert_eq!(hash(&again), hash(&epc));
            }
        }
        // A shorter EPC that is a prefix of a longer one is another EPC.
        let (a, b) = (
            Epc::from_slice(&[1, 2]).unwrap(),
            Epc::from_slice(&[1, 2, 0]).unwrap(),
        );
        assert_ne!(a, b);
        assert_ne!(hash(&a), hash(&b));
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

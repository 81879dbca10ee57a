//! Frame encoding and the zero-copy frame view (docs/protocol.md 2.1, 2.2).
//!
//! Host -> module (command): `FF LEN OP DATA[LEN] CRC_HI CRC_LO`, total LEN + 5.
//! Module -> host (response / streamed message): `FF LEN OP ST_HI ST_LO DATA[LEN] CRC_HI CRC_LO`,
//! total LEN + 7: LEN never counts the status word, so the direction decides how long a frame is.

use super::crc::mercury_crc;
use super::status::Status;

/// Every frame starts with this byte.
pub const HEADER: u8 = 0xFF;
/// Largest LEN of a command (docs/protocol.md 2.1).
pub const MAX_COMMAND_LEN: usize = 250;
/// Largest LEN of a response; the API refuses byte 1 > 0xF8 (docs/protocol.md 2.2).
pub const MAX_RESPONSE_LEN: usize = 248;
/// Longest frame in either direction, bytes.
pub const MAX_FRAME_BYTES: usize = MAX_COMMAND_LEN + 5;

/// Which way a frame travels; it decides what LEN means.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Direction {
    /// Host -> module: a command, total LEN + 5.
    HostToModule,
    /// Module -> host: a response or streamed message, total LEN + 7.
    ModuleToHost,
}

impl Direction {
    /// Bytes besides the data: header, LEN, opcode, CRC, and the status word module -> host.
    pub const fn overhead(self) -> usize {
        match self {
            Direction::HostToModule => 5,
            Direction::ModuleToHost => 7,
        }
    }

    /// Largest LEN this direction allows.
    pub const fn max_len(self) -> usize {
        match self {
            Direction::HostToModule => MAX_COMMAND_LEN,
            Direction::ModuleToHost => MAX_RESPONSE_LEN,
        }
    }

    /// Total frame length for a LEN byte, or `None` when LEN is impossible for this direction.
    pub const fn frame_len(self, len_byte: u8) -> Option<usize> {
        let len = len_byte as usize;
        if len > self.max_len() {
            None
        } else {
            Some(len + self.overhead())
        }
    }
}

/// Why bytes are not a frame, or a frame could not be built. Transport-level: kept apart from
/// the device's own status word ([`crate::mercury::status::DeviceError`]).
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum FrameError {
    #[error("frame does not start with 0xFF (got 0x{0:02X})")]
    BadHeader(u8),
    #[error("impossible LEN {len} for a {dir:?} frame (at most {max})")]
    BadLength {
        dir: Direction,
        len: usize,
        max: usize,
    },
    #[error("frame is {got} bytes, LEN says {want}")]
    WrongSize { got: usize, want: usize },
    #[error("CRC mismatch: frame carries 0x{carried:04X}, bytes give 0x{computed:04X}")]
    BadCrc { carried: u16, computed: u16 },
}

/// Appends a complete command frame (host -> module) to `out`. Errors only when `data` is longer
/// than [`MAX_COMMAND_LEN`].
pub fn encode_command(opcode: u8, data: &[u8], out: &mut Vec<u8>) -> Result<(), FrameError> {
    if data.len() > MAX_COMMAND_LEN {
        return Err(FrameError::BadLength {
            dir: Direction::HostToModule,
            len: data.len(),
            max: MAX_COMMAND_LEN,
        });
    }
    let start = out.len();
    out.push(HEADER);
    out.push(data.len() as u8);
    out.push(opcode);
    out.extend_from_slice(data);
    let crc = mercury_crc(&out[start + 1..]);
    out.extend_from_slice(&crc.to_be_bytes());
    Ok(())
}

/// Appends a complete response frame (module -> host) with status word `status` to `out`.
/// Errors only when `data` is longer than [`MAX_RESPONSE_LEN`].
pub fn encode_response(
    opcode: u8,
    status: u16,
    data: &[u8],
    out: &mut Vec<u8>,
) -> Result<(), FrameError> {
    if data.len() > MAX_RESPONSE_LEN {
        return Err(FrameError::BadLength {
            dir: Direction::ModuleToHost,
            len: data.len(),
            max: MAX_RESPONSE_LEN,
        });
    }
    let start = out.len();
    out.push(HEADER);
    out.push(data.len() as u8);
    out.push(opcode);
    out.extend_from_slice(&status.to_be_bytes());
    out.extend_from_slice(data);
    let crc = mercury_crc(&out[start + 1..]);
    out.extend_from_slice(&crc.to_be_bytes());
    Ok(())
}

/// A checked frame borrowed from a byte buffer: accessors read the fields in place.
#[derive(Clone, Copy, PartialEq, Eq)]
pub struct Frame<'a> {
    dir: Direction,
    bytes: &'a [u8],
}

impl<'a> Frame<'a> {
    /// Checks that `bytes` is exactly one frame of direction `dir` (header, LEN, CRC).
    pub fn parse(dir: Direction, bytes: &'a [u8]) -> Result<Frame<'a>, FrameError> {
        let Some(&first) = bytes.first() else {
            return Err(FrameError::WrongSize {
                got: 0,
                want: dir.overhead(),
            });
        };
        if first != HEADER {
            return Err(FrameError::BadHeader(first));
        }
        let Some(&len_byte) = bytes.get(1) else {
            return Err(FrameError::WrongSize {
                got: bytes.len(),
                want: dir.overhead(),
            });
        };
        let want = dir.frame_len(len_byte).ok_or(FrameError::BadLength {
            dir,
            len: usize::from(len_byte),
            max: dir.max_len(),
        })?;
        if bytes.len() != want {
            return Err(FrameError::WrongSize {
                got: bytes.len(),
                want,
            });
        }
        let computed = mercury_crc(&bytes[1..want - 2]);
        let carried = u16::from_be_bytes([bytes[want - 2], bytes[want - 1]]);
        if computed != carried {
            return Err(FrameError::BadCrc { carried, computed });
        }
        Ok(Frame { dir, bytes })
    }

    /// A frame the [`Decoder`](super::decoder::Decoder) has just checked (its header, LEN and
    /// CRC): not checked a second time, the CRC pass being the dearest part of framing.
    pub(super) fn checked(dir: Direction, bytes: &'a [u8]) -> Frame<'a> {
        debug_assert_eq!(Frame::parse(dir, bytes), Ok(Frame { dir, bytes }));
        Frame { dir, bytes }
    }

    pub fn direction(&self) -> Direction {
        self.dir
    }

    /// The whole frame, header to CRC.
    pub fn as_bytes(&self) -> &'a [u8] {
        self.bytes
    }

    /// LEN: data bytes (after the status word, module -> host).
    pub fn len_byte(&self) -> u8 {
        self.bytes[1]
    }

    pub fn opcode(&self) -> u8 {
        self.bytes[2]
    }

    /// The status word; `None` for commands (host -> module carry none).
    pub fn status(&self) -> Option<Status> {
        match self.dir {
            Direction::HostToModule => None,
            Direction::ModuleToHost => {
                Some(Status(u16::from_be_bytes([self.bytes[3], self.bytes[4]])))
            }
        }
    }

    /// The data bytes (after the opcode for commands, after the status word for responses).
    pub fn data(&self) -> &'a [u8] {
        let start = self.dir.overhead() - 2;
        &self.bytes[start..self.bytes.len() - 2]
    }

    /// The frame CRC as carried (already checked).
    pub fn crc(&self) -> u16 {
        let n = self.bytes.len();
        u16::from_be_bytes([self.bytes[n - 2], self.bytes[n - 1]])
    }

    /// An owned copy.
    pub fn to_owned_frame(&self) -> OwnedFrame {
        OwnedFrame {
            dir: self.dir,
            bytes: self.bytes.to_vec(),
        }
    }
}

impl std::fmt::Debug for Frame<'_> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "Frame({:?}, op 0x{:02X}", self.dir, self.opcode())?;
        if let Some(s) = self.status() {
            write!(f, ", status 0x{:04X}", s.0)?;
        }
        write!(f, ", data {:02X?})", self.data())
    }
}

/// An owned, checked frame (for queues and tests); [`OwnedFrame::frame`] gives the view.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct OwnedFrame {
    dir: Direction,
    bytes: Vec<u8>,
}

impl OwnedFrame {
    pub fn frame(&self) -> Frame<'_> {
        Frame {
            dir: self.dir,
            bytes: &self.bytes,
        }
    }

    pub fn as_bytes(&self) -> &[u8] {
        &self.bytes
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn command_frames_of_mercury_md_encode_byte_exact() {
        let mut out = Vec::new();
        encode_command(0x03, &[], &mut out).unwrap();
        assert_eq!(out, [0xFF, 0x00, 0x03, 0x1D, 0x0C]);
        out.clear();
        encode_command(0x97, &[0x08], &mut out).unwrap();
        assert_eq!(out, [0xFF, 0x01, 0x97, 0x08, 0x4B, 0xB5]);
    }

    #[test]
    fn response_frames_are_two_bytes_longer_for_the_same_len() {
        let mut out = Vec::new();
        encode_response(0x22, 0x0400, &[], &mut out).unwrap();
        assert_eq!(out, [0xFF, 0x00, 0x22, 0x04, 0x00, 0x84, 0xE0]);
        let f = Frame::parse(Direction::ModuleToHost, &out).unwrap();
        assert_eq!(f.status(), Some(Status(0x0400)));
        assert!(f.data().is_empty());
        assert_eq!(
            Frame::parse(Direction::HostToModule, &out),
            Err(FrameError::WrongSize { got: 7, want: 5 })
        );
    }

    #[test]
    fn parse_rejects_a_flipped_bit_and_a_long_len() {
        let mut out = Vec::new();
        encode_command(0x97, &[0x08], &mut out).unwrap();
        out[3] ^= 0x01;
        assert!(matches!(
            Frame::parse(Direction::HostToModule, &out),
            Err(FrameError::BadCrc { .. })
        ));
        assert!(matches!(
            Frame::parse(Direction::ModuleToHost, &[0xFF, 0xF9, 0x22]),
            Err(FrameError::BadLength { len: 0xF9, .. })
        ));
        assert!(encode_response(0x22, 0, &[0; 249], &mut out).is_err());
        assert!(encode_command(0x22, &[0; 251], &mut out).is_err());
    }
}

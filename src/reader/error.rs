//! The driver's errors, layered as the protocol's are (tokio-modbus style): the transport
//! (the line: I/O, end of file, timeouts, silence) is kept apart from the device (a status
//! word the module sent), from replies that make no sense, and from what the configuration
//! asks but the module or region does not allow.

use std::io;

use crate::mercury::responses::ReplyError;
use crate::mercury::status::DeviceError;

/// The line failed: nothing here says anything about the module's opinion.
#[derive(Debug, thiserror::Error)]
pub enum TransportError {
    #[error("cannot open {path}: {source}")]
    Open { path: String, source: io::Error },
    #[error("{op}: {source}")]
    Io { op: &'static str, source: io::Error },
    #[error("the port was closed (end of file)")]
    Eof,
    #[error("no reply to {what} within {ms} ms")]
    Timeout { what: String, ms: u64 },
    #[error("no frame from the module for {ms} ms while streaming")]
    Silence { ms: u64 },
    #[error("no module answers Get Version at any baud rate (tried {tried:?})")]
    NoAnswer { tried: Vec<u32> },
}

/// Why the driver left a connection.
#[derive(Debug, thiserror::Error)]
pub enum ReaderError {
    #[error(transparent)]
    Transport(#[from] TransportError),
    /// The module refused or failed a command (non-zero status word, docs/protocol.md 7).
    #[error(transparent)]
    Device(#[from] DeviceError),
    /// A reply that is not the answer to the command, or does not parse.
    #[error("{0}")]
    Protocol(String),
    /// The module (re)booted: an unsolicited 0x04 frame (docs/protocol.md 2.4).
    #[error("the module reset (unsolicited boot frame) {during}")]
    Reset { during: &'static str },
    /// Stream frames came while a command waited for its reply: the module is streaming.
    #[error("the module is streaming (0x{opcode:02X} frames) while {during}")]
    Streaming { opcode: u8, during: String },
    /// What the configuration asks is not allowed by this module or region. Retrying cannot
    /// help: the daemon exits with status 2.
    #[error("{0}")]
    Refused(String),
    /// SIGINT/SIGTERM arrived.
    #[error("shutting down")]
    Shutdown,
}

impl ReaderError {
    /// A configuration problem: stop instead of retrying.
    pub fn is_fatal(&self) -> bool {
        matches!(self, ReaderError::Refused(_))
    }
}

impl From<ReplyError> for ReaderError {
    fn from(e: ReplyError) -> ReaderError {
        match e {
            ReplyError::Device(d) => ReaderError::Device(d),
            other => ReaderError::Protocol(other.to_string()),
        }
    }
}

impl From<crate::mercury::responses::ResponseError> for ReaderError {
    fn from(e: crate::mercury::responses::ResponseError) -> ReaderError {
        ReaderError::Protocol(e.to_string())
    }
}

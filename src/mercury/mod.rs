//! The ThingMagic Mercury serial protocol of M6e-family modules (`mercury.md` in the shared
//! folder). Pure: no I/O, no clocks; bytes in, typed values out, and back.
//!
//! | module       | what                                                                 |
//! |--------------|----------------------------------------------------------------------|
//! | [`crc`]      | the frame CRC (2.3)                                                  |
//! | [`frame`]    | frame encoding both directions, the zero-copy [`frame::Frame`] view  |
//! | [`decoder`]  | streaming, resynchronising frame decoder with counters               |
//! | [`opcode`]   | opcode constants (3)                                                 |
//! | [`status`]   | status words with names (7), [`status::DeviceError`]                 |
//! | [`commands`] | typed requests (4, 5, 8): [`commands::Command`]                      |
//! | [`responses`]| typed reply payloads, parse and encode                               |
//! | [`tag`]      | the tag record (6): [`tag::TagRecord`]                               |
//! | [`stream`]   | streamed messages (5): [`stream::StreamMessage`]                     |
//!
//! Errors are layered: framing ([`frame::FrameError`], decoder counters) is the transport; a
//! non-zero status word is the device ([`status::DeviceError`]); a good frame whose payload
//! does not parse is [`responses::ResponseError`] / [`tag::TagRecordError`] /
//! [`stream::StreamError`].

pub mod commands;
pub mod crc;
pub mod decoder;
pub mod frame;
pub mod opcode;
pub mod responses;
pub mod status;
pub mod stream;
pub mod tag;

pub use commands::Command;
pub use decoder::{Decoder, DecoderStats};
pub use frame::{encode_command, encode_response, Direction, Frame, FrameError};
pub use status::{DeviceError, Status};
pub use stream::StreamMessage;
pub use tag::TagRecord;

//! The ThingMagic Mercury serial protocol of M6e-family modules (`docs/protocol.md` in the shared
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
//! | [`epc`]      | the tag identifier [`Epc`], parsed from and shown as hex             |
//! | [`tag`]      | the tag record (6): [`tag::TagRecord`]                               |
//! | [`stream`]   | streamed messages (5): [`stream::StreamMessage`]                     |
//!
//! Errors are layered: framing ([`frame::FrameError`], decoder counters) is the transport; a
//! non-zero status word is the device ([`status::DeviceError`]); a good frame whose payload
//! does not parse is [`responses::ResponseError`] / [`tag::TagRecordError`] /
//! [`stream::StreamError`].

//! Encoding what a module streams, and decoding it back:
//!
//! ```
//! use m6e_track::mercury::{Decoder, StreamMessage, TagRecord};
//! use m6e_track::mercury::stream::StreamedTag;
//!
//! let epc = "E200206490090045180059A4".parse().unwrap();
//! let mut wire = Vec::new();
//! StreamMessage::start_ack().encode(&mut wire).unwrap();
//! // One read: RSSI -58 dBm, antenna TX1/RX1, 920.2 MHz, 629 ms into the cycle, phase 0.
//! let record = TagRecord::streamed(epc, -58, 0x11, 920_200, 629, 0, 0x0F);
//! StreamMessage::Tag(StreamedTag { option: 0x10, search_flags: 0x001B, record })
//!     .encode(&mut wire)
//!     .unwrap();
//! StreamMessage::end_of_cycle().encode(&mut wire).unwrap();
//!
//! let mut decoder = Decoder::module_to_host();
//! decoder.feed(&wire);
//! let mut kinds = Vec::new();
//! while let Some(frame) = decoder.next_frame() {
//!     kinds.push(match StreamMessage::parse(&frame).unwrap() {
//!         StreamMessage::StartAck { .. } => "start",
//!         StreamMessage::Tag(t) => { assert_eq!(t.record.rssi_dbm, Some(-58)); "tag" }
//!         StreamMessage::EndOfCycle(_) => "end of cycle",
//!         _ => "other",
//!     });
//! }
//! assert_eq!(kinds, ["start", "tag", "end of cycle"]);
//! assert_eq!(decoder.stats().frames, 3);
//! ```

pub mod commands;
pub mod crc;
pub mod decoder;
pub mod epc;
pub mod frame;
pub mod opcode;
pub mod responses;
pub mod status;
pub mod stream;
pub mod tag;

pub use commands::Command;
pub use decoder::{Decoder, DecoderStats};
pub use epc::Epc;
pub use frame::{encode_command, encode_response, Direction, Frame, FrameError};
pub use status::{DeviceError, Status};
pub use stream::StreamMessage;
pub use tag::TagRecord;

/// Hex-string frames for the unit tests of this module's files (docs/protocol.md quotes frames so).
#[cfg(test)]
pub(crate) fn hex(s: &str) -> Vec<u8> {
    s.split_whitespace()
        .map(|b| u8::from_str_radix(b, 16).unwrap())
        .collect()
}

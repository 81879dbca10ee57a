//! Frames for the tests that drive a session over a pty: a probe's streamed tag read.

use m6e_track::mercury::stream::{StreamedTag, OPTION_METADATA};
use m6e_track::mercury::tag::TagRecord;
use m6e_track::mercury::Epc;

/// A streamed tag read of EPC E28011700000020A0B0C0D01 (-50 dBm, 867.5 MHz), its tag CRC right.
pub fn tag_frame() -> Vec<u8> {
    let epc: Epc = "E28011700000020A0B0C0D01".parse().unwrap();
    let mut record = TagRecord::streamed(epc, -50, 0x11, 867_500, 10, 90, 0);
    record.tag_crc = m6e_track::sim::stream::gen2_tag_crc(record.pc, &epc);
    let mut frame = Vec::new();
    StreamedTag {
        option: OPTION_METADATA,
        search_flags: 0,
        record,
    }
    .encode(&mut frame)
    .unwrap();
    frame
}

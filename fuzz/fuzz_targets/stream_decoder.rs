//! Stream decoder + message parsers + reads stage on arbitrary bytes in arbitrary chunks.
//! The first byte picks chunk sizes; every byte must end in a frame or be counted as skipped.
#![no_main]

use libfuzzer_sys::fuzz_target;
use m6e_track::mercury::frame::Direction;
use m6e_track::mercury::{Command, Decoder, StreamMessage};
use m6e_track::reads::ReadPipeline;

fuzz_target!(|data: &[u8]| {
    let Some((&seed, bytes)) = data.split_first() else {
        return;
    };
    let chunk = usize::from(seed % 97) + 1;
    for dir in [Direction::ModuleToHost, Direction::HostToModule] {
        let mut d = Decoder::new(dir);
        let mut in_frames = 0u64;
        for c in bytes.chunks(chunk) {
            d.feed(c);
            while let Some(f) = d.next_frame() {
                in_frames += f.as_bytes().len() as u64;
                let _ = StreamMessage::parse(&f);
                let _ = Command::parse(&f);
            }
        }
        d.finish();
        while let Some(f) = d.next_frame() {
            in_frames += f.as_bytes().len() as u64;
        }
        let s = d.stats();
        assert_eq!(s.skipped_bytes + in_frames, bytes.len() as u64);
    }
    // Both directions interleaved through the reads stage (time stamps from the chunk index).
    let mut p = ReadPipeline::new();
    let mut n = 0u64;
    for (i, c) in bytes.chunks(chunk).enumerate() {
        let dir = if c[0] & 1 == 0 {
            Direction::ModuleToHost
        } else {
            Direction::HostToModule
        };
        p.push(dir, i as u64 * 1000, c, &mut |_| n += 1);
    }
    p.finish(&mut |_| n += 1);
});

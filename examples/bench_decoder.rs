//! Throughput of the stream decoder and the reads stage on simulated streaming traffic.
//! Run: `cargo run --release --example bench_decoder` (prints MB/s, frames/s and reads/s).

use std::time::Instant;

use m6e_track::mercury::frame::Direction;
use m6e_track::mercury::stream::StreamedTag;
use m6e_track::mercury::{Decoder, StreamMessage, TagRecord};
use m6e_track::reads::{ReadEvent, ReadPipeline};

fn main() {
    let epc = "E200206490090045180059A4".parse().unwrap();
    let mut one_cycle = Vec::new();
    for i in 0..100u32 {
        StreamMessage::Tag(StreamedTag {
            option: 0x10,
            search_flags: 0x001B,
            record: TagRecord::streamed(epc, -50 - (i % 10) as i8, 0x11, 920_200, i * 9, 90, 0x0F),
        })
        .encode(&mut one_cycle)
        .unwrap();
    }
    StreamMessage::end_of_cycle()
        .encode(&mut one_cycle)
        .unwrap();
    let cycles = 2_000;
    let stream: Vec<u8> = one_cycle.repeat(cycles);
    let mb = stream.len() as f64 / 1e6;

    for chunk in [64usize, 4096] {
        let t0 = Instant::now();
        let mut d = Decoder::new(Direction::ModuleToHost);
        let mut frames = 0u64;
        for c in stream.chunks(chunk) {
            d.feed(c);
            while let Some(f) = d.next_frame() {
                frames += u64::from(f.opcode() == 0x22);
            }
        }
        let s = t0.elapsed().as_secs_f64();
        println!(
            "decoder, {chunk:>4}-byte chunks: {frames} 0x22 frames, {mb:.1} MB in {s:.3} s = {:.0} MB/s, {:.2} M frames/s",
            mb / s,
            frames as f64 / s / 1e6
        );

        let t0 = Instant::now();
        let mut p = ReadPipeline::new();
        let mut reads = 0u64;
        for (i, c) in stream.chunks(chunk).enumerate() {
            p.push(Direction::ModuleToHost, i as u64 * 100, c, &mut |e| {
                reads += u64::from(matches!(e, ReadEvent::Read(_)))
            });
        }
        let s = t0.elapsed().as_secs_f64();
        println!(
            "decoder + reads stage, {chunk:>4}-byte chunks: {reads} reads in {s:.3} s = {:.2} M reads/s",
            reads as f64 / s / 1e6
        );
    }
}

//! Streaming frame decoder with resynchronisation (docs/protocol.md 2.2, 10).
//!
//! Bytes go in with [`Decoder::feed`] in chunks of any size; checked frames come out of
//! [`Decoder::next_frame`], borrowed from the decoder's buffer. Anything that is not a frame is
//! skipped and counted: bytes before a 0xFF, a 0xFF with an impossible LEN, and a candidate whose
//! CRC fails. After a bad CRC the decoder moves on by one byte only (the API slides to the next
//! 0xFF the same way), so an intact frame hidden behind a false start is still found.
//!
//! Work per `next_frame` call is bounded: it examines at most the buffered bytes, and each
//! candidate costs at most one CRC over [`MAX_FRAME_BYTES`]; nothing here can panic on input.

use super::crc::mercury_crc;
use super::frame::{Direction, Frame, HEADER, MAX_FRAME_BYTES};

/// What the decoder has seen so far.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct DecoderStats {
    /// Bytes fed in.
    pub bytes: u64,
    /// Frames that passed LEN and CRC checks.
    pub frames: u64,
    /// Candidates (0xFF, possible LEN, full length present) whose CRC failed.
    pub crc_errors: u64,
    /// 0xFF bytes followed by an impossible LEN.
    pub bad_lengths: u64,
    /// Bytes not part of any good frame (garbage, false starts, bad frames), including an
    /// incomplete tail dropped by [`Decoder::finish`].
    pub skipped_bytes: u64,
}

/// A resynchronising decoder for one direction.
#[derive(Debug, Clone)]
pub struct Decoder {
    dir: Direction,
    buf: Vec<u8>,
    /// Start of the unexamined bytes in `buf`.
    pos: usize,
    /// Input ended: an incomplete candidate at the end is a false start, not a frame in flight.
    finished: bool,
    stats: DecoderStats,
}

impl Decoder {
    /// A decoder for frames travelling in `dir`.
    pub fn new(dir: Direction) -> Decoder {
        Decoder {
            dir,
            buf: Vec::with_capacity(4 * MAX_FRAME_BYTES),
            pos: 0,
            finished: false,
            stats: DecoderStats::default(),
        }
    }

    /// Module -> host: responses and streamed messages.
    pub fn module_to_host() -> Decoder {
        Decoder::new(Direction::ModuleToHost)
    }

    /// Host -> module: commands (for `dir = 0` capture records and fake readers).
    pub fn host_to_module() -> Decoder {
        Decoder::new(Direction::HostToModule)
    }

    pub fn direction(&self) -> Direction {
        self.dir
    }

    pub fn stats(&self) -> DecoderStats {
        self.stats
    }

    /// Bytes buffered but not yet part of a frame or skipped.
    pub fn pending(&self) -> usize {
        self.buf.len() - self.pos
    }

    /// Appends input bytes. Drop the frames you got before feeding more (the borrow checker
    /// makes you).
    pub fn feed(&mut self, bytes: &[u8]) {
        // Compact so the buffer holds at most the unexamined bytes plus this chunk.
        if self.pos > 0 {
            self.buf.drain(..self.pos);
            self.pos = 0;
        }
        self.buf.extend_from_slice(bytes);
        self.stats.bytes += bytes.len() as u64;
        self.finished = false;
    }

    /// Marks the end of input: the incomplete tail (if any) is resolved as garbage and any
    /// frame behind a false start in it becomes available to [`Decoder::next_frame`].
    pub fn finish(&mut self) {
        self.finished = true;
    }

    /// The next good frame, if the buffered bytes hold one.
    pub fn next_frame(&mut self) -> Option<Frame<'_>> {
        let overhead = self.dir.overhead();
        loop {
            let rest = &self.buf[self.pos..];
            // Skip to the next header byte.
            let Some(off) = rest.iter().position(|&b| b == HEADER) else {
                if self.finished || !rest.is_empty() {
                    self.skip(rest.len());
                }
                return None;
            };
            self.skip(off);
            let rest = &self.buf[self.pos..];
            let Some(&len_byte) = rest.get(1) else {
                if self.finished {
                    self.skip(rest.len());
                }
                return None;
            };
            let Some(total) = self.dir.frame_len(len_byte) else {
                self.stats.bad_lengths += 1;
                self.skip(1);
                continue;
            };
            debug_assert!(total >= overhead && total <= MAX_FRAME_BYTES + 2);
            if rest.len() < total {
                if self.finished {
                    // Never completed: a false start. Look for frames behind it.
                    self.skip(1);
                    continue;
                }
                return None;
            }
            let computed = mercury_crc(&rest[1..total - 2]);
            let carried = u16::from_be_bytes([rest[total - 2], rest[total - 1]]);
            if computed != carried {
                self.stats.crc_errors += 1;
                self.skip(1);
                continue;
            }
            let start = self.pos;
            self.pos += total;
            self.stats.frames += 1;
            let bytes = &self.buf[start..start + total];
            return Some(Frame::checked(self.dir, bytes));
        }
    }

    fn skip(&mut self, n: usize) {
        self.pos += n;
        self.stats.skipped_bytes += n as u64;
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mercury::frame::{encode_command, encode_response};

    fn frames_of(d: &mut Decoder) -> Vec<Vec<u8>> {
        let mut v = Vec::new();
        while let Some(f) = d.next_frame() {
            v.push(f.as_bytes().to_vec());
        }
        v
    }

    #[test]
    fn junk_bad_length_and_bad_crc_are_skipped_and_counted() {
        let mut good = Vec::new();
        encode_response(0x22, 0x0400, &[], &mut good).unwrap();
        let mut bad = good.clone();
        bad[6] ^= 0x40;
        let mut input = vec![0x00, 0x12, 0xFF, 0xFA];
        input.extend_from_slice(&bad);
        input.extend_from_slice(&good);
        let mut d = Decoder::module_to_host();
        d.feed(&input);
        assert_eq!(frames_of(&mut d), vec![good.clone()]);
        let s = d.stats();
        assert_eq!(s.frames, 1);
        assert_eq!(s.crc_errors, 1);
        assert_eq!(s.bad_lengths, 1);
        assert_eq!(s.skipped_bytes, 4 + 7);
        assert_eq!(d.pending(), 0);
    }

    #[test]
    fn a_frame_split_byte_by_byte_arrives_once() {
        let mut f = Vec::new();
        encode_command(0x97, &[0x08], &mut f).unwrap();
        let mut d = Decoder::host_to_module();
        let mut got = Vec::new();
        for b in &f {
            d.feed(std::slice::from_ref(b));
            got.extend(frames_of(&mut d));
        }
        assert_eq!(got, vec![f]);
        assert_eq!(d.stats().skipped_bytes, 0);
    }

    #[test]
    fn a_false_start_at_the_end_releases_the_frame_behind_it_on_finish() {
        let mut good = Vec::new();
        encode_response(0x2F, 0, &[0x02], &mut good).unwrap();
        let mut input = vec![0xFF, 0x40];
        input.extend_from_slice(&good);
        let mut d = Decoder::module_to_host();
        d.feed(&input);
        assert!(d.next_frame().is_none(), "waits for 0x40 + 7 bytes");
        d.finish();
        assert_eq!(frames_of(&mut d), vec![good]);
        assert_eq!(d.stats().skipped_bytes, 2);
    }

    #[test]
    fn wake_up_filler_is_skipped() {
        let mut input = vec![0xFF; 8];
        encode_command(0x03, &[], &mut input).unwrap();
        let mut d = Decoder::host_to_module();
        d.feed(&input);
        let got = frames_of(&mut d);
        assert_eq!(got, vec![vec![0xFF, 0x00, 0x03, 0x1D, 0x0C]]);
        assert_eq!(d.stats().skipped_bytes, 8);
    }
}

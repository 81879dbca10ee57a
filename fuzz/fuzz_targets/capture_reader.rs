//! Capture reader and replay on arbitrary files: never panics; damage is reported, not fatal;
//! every record before the damage comes back, byte for byte (the same property as
//! `capture_reader_keeps_every_record_before_damage` in tests/proptests.rs).
#![no_main]

use libfuzzer_sys::fuzz_target;
use m6e_track::capture::{CaptureReader, CaptureWriter};
use m6e_track::replay::{replay, ReplayOptions};

fuzz_target!(|data: &[u8]| {
    // Arbitrary bytes, and the same bytes behind a valid magic so records get exercised.
    let mut with_magic = b"M6ECAP01\x00\x00\x00\x00".to_vec();
    with_magic.extend_from_slice(data);
    for input in [data, &with_magic[..]] {
        let Ok(mut r) = CaptureReader::new(input) else {
            continue;
        };
        let header_len = u32::from_le_bytes(input[8..12].try_into().unwrap()) as usize;
        let start = 12 + header_len;
        // The records, written again, are the input's record bytes from its start, in order.
        let mut w = CaptureWriter::resume(Vec::new());
        while let Some(rec) = r.next_record().expect("in-memory reads cannot fail") {
            w.record(rec.t_us, rec.dir, &rec.bytes).unwrap();
        }
        let again = w.into_inner();
        assert_eq!(&input[start..start + again.len()], &again[..]);
        match r.damage() {
            // Intact: the records are the whole file.
            None => assert_eq!(start + again.len(), input.len()),
            // Damaged: it begins right after the last good record, where a record header
            // is impossible or a record is cut short.
            Some(_) => assert!(input.len() > start + again.len()),
        }
        let mut r = CaptureReader::new(input).unwrap();
        let mut reads = 0u64;
        let s = replay(&mut r, ReplayOptions::default(), &mut |_| reads += 1)
            .expect("in-memory reads cannot fail");
        assert_eq!(s.records, r.records());
    }
});

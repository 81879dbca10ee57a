//! Capture reader and replay on arbitrary files: never panics; damage is reported, not fatal.
#![no_main]

use libfuzzer_sys::fuzz_target;
use m6e_track::capture::CaptureReader;
use m6e_track::replay::{replay, ReplayOptions};

fuzz_target!(|data: &[u8]| {
    // Arbitrary bytes, and the same bytes behind a valid magic so records get exercised.
    let mut with_magic = b"M6ECAP01\x00\x00\x00\x00".to_vec();
    with_magic.extend_from_slice(data);
    for input in [data, &with_magic[..]] {
        if let Ok(mut r) = CaptureReader::new(input) {
            let mut reads = 0u64;
            let s = replay(&mut r, ReplayOptions::default(), &mut |_| reads += 1)
                .expect("in-memory reads cannot fail");
            assert_eq!(s.records, r.records());
        }
    }
});

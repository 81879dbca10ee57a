//! Capture format v1: writer/reader round trip, damage handling, and the CLI's exit codes.

use assert_cmd::Command;
use m6e_track::capture::{
    CaptureError, CaptureReader, CaptureWriter, Damage, Dir, HeaderFields, Record,
};
use m6e_track::mercury::stream::{StreamMessage, StreamedTag};
use m6e_track::mercury::tag::TagRecord;

fn read_all(bytes: &[u8]) -> (Vec<Record>, Option<Damage>) {
    let mut r = CaptureReader::new(bytes).unwrap();
    let mut v = Vec::new();
    while let Some(rec) = r.next_record().unwrap() {
        v.push(rec);
    }
    (v, r.damage().cloned())
}

fn header() -> String {
    HeaderFields {
        started_unix_us: Some(1_475_681_572_856_000),
        source: Some("simulator".into()),
        tool: Some("test".into()),
        baud: Some(115_200),
        config: None,
    }
    .to_text()
}

fn tag_frame(ts: u32) -> Vec<u8> {
    let mut v = Vec::new();
    StreamMessage::Tag(StreamedTag {
        option: 0x10,
        search_flags: 0x1B,
        record: TagRecord::streamed(
            "E28011700000020A0B0C0D01".parse().unwrap(),
            -50,
            0x11,
            867_500,
            ts,
            90,
            0,
        ),
    })
    .encode(&mut v)
    .unwrap();
    v
}

#[test]
fn records_round_trip_and_long_chunks_split_with_the_same_time() {
    let big: Vec<u8> = (0..150_000u32).map(|i| (i % 251) as u8).collect();
    let mut w = CaptureWriter::new(Vec::new(), &header()).unwrap();
    w.record(0, Dir::HostToReader, &[0xFF, 0x00, 0x03, 0x1D, 0x0C])
        .unwrap();
    w.record(7, Dir::ReaderToHost, &big).unwrap();
    w.record(9, Dir::ReaderToHost, &[]).unwrap();
    w.record(9, Dir::ReaderToHost, &[1, 2, 3]).unwrap();
    let bytes = w.into_inner();
    let (recs, damage) = read_all(&bytes);
    assert_eq!(damage, None);
    let lens: Vec<(u64, usize)> = recs.iter().map(|r| (r.t_us, r.bytes.len())).collect();
    assert_eq!(
        lens,
        vec![
            (0, 5),
            (7, 65535),
            (7, 65535),
            (7, 150_000 - 2 * 65535),
            (9, 3)
        ]
    );
    let joined: Vec<u8> = recs[1..4].iter().flat_map(|r| r.bytes.clone()).collect();
    assert_eq!(joined, big);
    assert_eq!(recs[0].dir, Dir::HostToReader);
}

fn three_records() -> (Vec<u8>, Vec<usize>) {
    let mut w = CaptureWriter::new(Vec::new(), &header()).unwrap();
    let mut ends = Vec::new();
    for i in 0..3u64 {
        w.record(i * 1000, Dir::ReaderToHost, &tag_frame(i as u32))
            .unwrap();
        ends.push(w.get_ref().len());
    }
    (w.into_inner(), ends)
}

#[test]
fn a_record_with_len_zero_or_a_bad_dir_ends_the_file_there() {
    let (good, ends) = three_records();
    for (offset, value) in [(9usize, 0u8), (8, 7)] {
        let mut b = good.clone();
        // Damage record 1: its len (bytes 9..11 of the record) or its dir (byte 8).
        let at = ends[0] + offset;
        b[at] = value;
        if offset == 9 {
            b[at + 1] = 0;
        }
        let (recs, damage) = read_all(&b);
        assert_eq!(recs.len(), 1, "record 0 is kept");
        match damage {
            Some(Damage::BadRecord { index, offset, .. }) => {
                assert_eq!(index, 1);
                assert_eq!(offset as usize, ends[0]);
            }
            other => panic!("{other:?}"),
        }
    }
}

#[test]
fn a_truncated_last_record_is_reported_and_ignored() {
    let (good, ends) = three_records();
    for cut in [ends[1] + 5, ends[1] + 11, ends[2] - 1] {
        let (recs, damage) = read_all(&good[..cut]);
        assert_eq!(recs.len(), 2, "cut at {cut}");
        assert!(
            matches!(damage, Some(Damage::Truncated { index: 2, .. })),
            "{damage:?}"
        );
    }
    let (recs, damage) = read_all(&good);
    assert_eq!((recs.len(), damage), (3, None));
}

#[test]
fn no_magic_is_an_error() {
    assert!(matches!(
        CaptureReader::new(&b"M6ECAP02\0\0\0\0"[..]),
        Err(CaptureError::NotACapture)
    ));
    assert!(matches!(
        CaptureReader::new(&b"M6E"[..]),
        Err(CaptureError::NotACapture)
    ));
    let mut b = b"M6ECAP01".to_vec();
    b.extend_from_slice(&100u32.to_le_bytes());
    b.extend_from_slice(b"x = 1");
    assert!(matches!(
        CaptureReader::new(&b[..]),
        Err(CaptureError::TruncatedHeader { want: 100, have: 5 })
    ));
}

#[test]
fn a_header_that_is_not_toml_is_reported_and_the_records_still_read() {
    let mut w = CaptureWriter::new(Vec::new(), "this is [not toml").unwrap();
    w.record(1, Dir::ReaderToHost, &tag_frame(1)).unwrap();
    let b = w.into_inner();
    let mut r = CaptureReader::new(&b[..]).unwrap();
    assert!(r.header().problem.as_deref().unwrap().contains("TOML"));
    assert_eq!(r.header().started_unix_us, None);
    assert!(r.next_record().unwrap().is_some());
}

fn bin() -> Command {
    Command::cargo_bin("m6e-track").unwrap()
}

#[test]
fn cli_a_file_that_is_not_a_capture_exits_1() {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("not.bin");
    std::fs::write(&p, b"hello world, not a capture").unwrap();
    let out = bin().arg("--replay").arg(&p).output().unwrap();
    assert_eq!(out.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&out.stderr).contains("not a capture"));
    let out = bin()
        .arg("--replay")
        .arg(dir.path().join("missing.bin"))
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(1));
}

#[test]
fn cli_bad_usage_exits_2() {
    let out = bin().arg("--realtime").output().unwrap();
    assert_eq!(out.status.code(), Some(2));
    let out = bin().arg("--replay").output().unwrap();
    assert_eq!(out.status.code(), Some(2));
}

#[test]
fn cli_damaged_capture_keeps_the_reads_before_the_damage_and_exits_0() {
    let (good, ends) = three_records();
    let truncated = good[..ends[2] - 3].to_vec();
    let mut bad_dir = good.clone();
    bad_dir[ends[1] + 8] = 2;
    for (b, what) in [(truncated, "truncated"), (bad_dir, "damaged from record 2")] {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("cut.bin");
        std::fs::write(&p, &b).unwrap();
        let out = bin()
            .arg("--replay")
            .arg(&p)
            .arg("--reads")
            .output()
            .unwrap();
        assert_eq!(out.status.code(), Some(0));
        let stdout = String::from_utf8(out.stdout).unwrap();
        let lines: Vec<&str> = stdout.lines().collect();
        assert_eq!(lines.len(), 2, "{stdout}");
        // started_unix_us gives `time`; a read with no cycle start has its record's time.
        assert_eq!(
            lines[1],
            "{\"class\":\"READ\",\"t\":0.001,\"time\":\"2016-10-05T15:32:52.857000Z\",\
             \"epc\":\"E28011700000020A0B0C0D01\",\"rssi\":-50,\"phase\":90,\"freq\":867500,\"ant\":1}"
        );
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert!(stderr.contains(what), "{stderr}");
        assert!(stderr.contains("reads 2"), "{stderr}");
    }
}

#[test]
fn cli_realtime_paces_records_by_their_time_stamps() {
    let mut w = CaptureWriter::new(Vec::new(), &header()).unwrap();
    w.record(0, Dir::ReaderToHost, &tag_frame(1)).unwrap();
    w.record(400_000, Dir::ReaderToHost, &tag_frame(2)).unwrap();
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("paced.bin");
    std::fs::write(&p, w.into_inner()).unwrap();
    let t0 = std::time::Instant::now();
    let out = bin()
        .arg("--replay")
        .arg(&p)
        .arg("--reads")
        .arg("--realtime")
        .output()
        .unwrap();
    // A lower bound only: the second record is not fed before 0.4 s have passed.
    assert!(t0.elapsed() >= std::time::Duration::from_millis(400));
    assert!(out.status.success());
    assert_eq!(String::from_utf8(out.stdout).unwrap().lines().count(), 2);
}

#[test]
fn cli_prints_status_objects_for_conditions_in_the_stream() {
    use m6e_track::mercury::status::Status;
    use m6e_track::mercury::stream::EndOfCycle;
    let mut hot = Vec::new();
    StreamMessage::EndOfCycle(EndOfCycle {
        status: Status(0x0504),
        data: vec![],
    })
    .encode(&mut hot)
    .unwrap();
    let mut normal = Vec::new();
    StreamMessage::end_of_cycle().encode(&mut normal).unwrap();
    let mut w = CaptureWriter::new(Vec::new(), "").unwrap();
    w.record(1_000, Dir::ReaderToHost, &normal).unwrap();
    w.record(2_500_000, Dir::ReaderToHost, &hot).unwrap();
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("hot.bin");
    std::fs::write(&p, w.into_inner()).unwrap();
    let out = bin().arg("--replay").arg(&p).output().unwrap();
    assert!(out.status.success());
    let stdout = String::from_utf8(out.stdout).unwrap();
    assert_eq!(
        stdout.lines().count(),
        1,
        "only the 0x0504 frame is worth a STATUS: {stdout}"
    );
    let v: serde_json::Value = serde_json::from_str(stdout.trim()).unwrap();
    assert_eq!(v["class"], "STATUS");
    assert_eq!(v["t"], 2.5);
    assert_eq!(v["code"], 1284);
    assert_eq!(v["name"], "temperature exceeds limits");
    assert!(v["message"].as_str().unwrap().contains("temperature"));
}

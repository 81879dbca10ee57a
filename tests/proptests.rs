//! Property tests: every message that can be encoded round-trips (one generator per message),
//! and the stream decoder survives anything and loses no intact frame.
//!
//! Cases: `CASES` per property (proptest's default is 256); override with PROPTEST_CASES.

use m6e_track::mercury::commands::{Command, ContinuousRead};
use m6e_track::mercury::frame::{Direction, Frame};
use m6e_track::mercury::opcode as op;
use m6e_track::mercury::responses::*;
use m6e_track::mercury::status::Status;
use m6e_track::mercury::stream::{EndOfCycle, StatsEntry, StatsReport, StreamMessage, StreamedTag};
use m6e_track::mercury::tag::{EmbeddedData, TagRecord, DATA_FAILED};
use m6e_track::mercury::Decoder;
use m6e_track::mercury::Epc;
use proptest::collection::vec;
use proptest::prelude::*;

const CASES: u32 = 512;

fn config() -> ProptestConfig {
    ProptestConfig {
        cases: std::env::var("PROPTEST_CASES")
            .ok()
            .and_then(|s| s.parse().ok())
            .unwrap_or(CASES),
        ..ProptestConfig::default()
    }
}

// ---------------------------------------------------------------- generators

fn arb_epc(max: usize) -> impl Strategy<Value = Epc> {
    vec(any::<u8>(), 0..=max).prop_map(|b| Epc::from_slice(&b).unwrap())
}

fn arb_data(max: usize) -> impl Strategy<Value = EmbeddedData> {
    prop_oneof![
        (0u16..=(max as u16 * 8)).prop_flat_map(|bits| {
            vec(any::<u8>(), usize::from(bits).div_ceil(8))
                .prop_map(move |bytes| EmbeddedData { bits, bytes })
        }),
        (0u16..0x8000).prop_map(|b| EmbeddedData {
            bits: DATA_FAILED | b,
            bytes: vec![],
        }),
    ]
}

/// A tag record carrying exactly the fields of `flags` (bits 0x0001..=0x1000).
fn arb_record_with(
    flags: u16,
    epc_max: usize,
    data_max: usize,
) -> impl Strategy<Value = TagRecord> {
    let f = move |bit: u16| flags & bit != 0;
    let opt = |on: bool, s: BoxedStrategy<u64>| {
        if on {
            s.prop_map(Some).boxed()
        } else {
            Just(None).boxed()
        }
    };
    let u8s = || any::<u8>().prop_map(u64::from).boxed();
    let meta = (
        opt(f(0x0001), u8s()),
        opt(f(0x0002), u8s()),
        opt(f(0x0004), u8s()),
        opt(f(0x0008), (0u64..1 << 24).boxed()),
        opt(f(0x0010), any::<u32>().prop_map(u64::from).boxed()),
        opt(f(0x0020), any::<u16>().prop_map(u64::from).boxed()),
        opt(f(0x0040), u8s()),
        opt(f(0x0100), u8s()),
        opt(f(0x0200), u8s()),
        opt(f(0x0400), u8s()),
        opt(f(0x0800), u8s()),
        opt(f(0x1000), any::<u16>().prop_map(u64::from).boxed()),
    );
    let data = if f(0x0080) {
        arb_data(data_max).prop_map(Some).boxed()
    } else {
        Just(None).boxed()
    };
    // PC: XPC bit (byte 0, 0x02) iff XPC_W1; XPC_W1 byte 0 bit 0x80 iff XPC_W2.
    let epc_part = (
        any::<u16>(),
        prop::option::of(any::<u16>()),
        prop::option::of(any::<u16>()),
        arb_epc(epc_max),
        any::<u16>(),
    )
        .prop_map(|(pc, w1, w2, epc, crc)| {
            let (pc, w1, w2) = match w1 {
                None => (pc & !0x0200, None, None),
                Some(w1) => match w2 {
                    None => (pc | 0x0200, Some(w1 & !0x8000), None),
                    Some(w2) => (pc | 0x0200, Some(w1 | 0x8000), Some(w2)),
                },
            };
            (pc, w1, w2, epc, crc)
        });
    (meta, data, epc_part).prop_map(
        |(
            (rc, rssi, ant, freq, ts, ph, proto, gpio, q, lf, tgt, brand),
            data,
            (pc, w1, w2, epc, crc),
        )| {
            TagRecord {
                read_count: rc.map(|v| v as u8),
                rssi_dbm: rssi.map(|v| v as u8 as i8),
                antenna: ant.map(|v| v as u8),
                freq_khz: freq.map(|v| v as u32),
                timestamp_ms: ts.map(|v| v as u32),
                phase_deg: ph.map(|v| v as u16),
                protocol: proto.map(|v| v as u8),
                data,
                gpio: gpio.map(|v| v as u8),
                gen2_q: q.map(|v| v as u8),
                gen2_lf: lf.map(|v| v as u8),
                gen2_target: tgt.map(|v| v as u8),
                brand_id: brand.map(|v| v as u16),
                pc,
                xpc_w1: w1,
                xpc_w2: w2,
                epc,
                tag_crc: crc,
            }
        },
    )
}

fn arb_record(epc_max: usize, data_max: usize) -> impl Strategy<Value = TagRecord> {
    (0u16..0x2000).prop_flat_map(move |flags| arb_record_with(flags, epc_max, data_max))
}

fn arb_status_nonzero() -> impl Strategy<Value = Status> {
    (1u16..=u16::MAX).prop_map(Status)
}

fn arb_stream_message() -> impl Strategy<Value = StreamMessage> {
    prop_oneof![
        (any::<u8>(), any::<u16>(), arb_record(62, 32)).prop_map(|(o, s, record)| {
            StreamMessage::Tag(StreamedTag {
                option: o | 0x10,
                search_flags: s,
                record,
            })
        }),
        (arb_status_nonzero(), vec(any::<u8>(), 0..=40))
            .prop_map(|(status, data)| StreamMessage::EndOfCycle(EndOfCycle { status, data })),
        (
            any::<u8>(),
            any::<u16>(),
            any::<u32>(),
            vec((any::<u32>(), vec(any::<u8>(), 0..8)), 0..6)
        )
            .prop_map(|(o, s, flags, e)| StreamMessage::Stats(StatsReport {
                option: o & !0x10,
                search_flags: s,
                flags,
                entries: e
                    .into_iter()
                    .map(|(flag, value)| StatsEntry { flag, value })
                    .collect(),
            })),
        // option without 0x10 and a count below 2^24: other forms are the protocol's own
        // ambiguity (the count's bytes would read as a response type).
        (any::<u8>(), any::<u16>(), 0u32..1 << 24).prop_map(|(o, s, n)| {
            StreamMessage::SearchComplete {
                option: o & !0x10,
                search_flags: s,
                tag_count: n,
            }
        }),
        vec(any::<u8>(), 0..10).prop_map(|mut d| {
            d.insert(0, 0x01);
            StreamMessage::StartAck { data: d }
        }),
        any::<u16>().prop_map(|s| StreamMessage::StopAck { status: Status(s) }),
        arb_version().prop_map(StreamMessage::Boot),
        vec(any::<u8>(), 0..20).prop_map(|data| StreamMessage::Autonomous { data }),
    ]
}

fn arb_version() -> impl Strategy<Value = VersionInfo> {
    (
        any::<[u8; 4]>(),
        any::<[u8; 4]>(),
        any::<[u8; 4]>(),
        any::<[u8; 4]>(),
        any::<u32>(),
    )
        .prop_map(|(b, h, d, f, p)| VersionInfo {
            bootloader: b,
            hardware: h,
            firmware_date: d,
            firmware: f,
            protocols: p,
        })
}

/// Opcodes `Command` does not model: they must come back as `Other`.
const OTHER_OPCODES: &[u8] = &[
    0x09, 0x10, 0x21, 0x23, 0x24, 0x25, 0x26, 0x28, 0x2D, 0x2E, 0x64, 0x66, 0x68, 0x6C, 0x70, 0x71,
    0x72, 0x94, 0x96, 0x98, 0x99, 0xC1, 0xC3,
];

fn arb_command() -> impl Strategy<Value = Command> {
    let bytes = |n| vec(any::<u8>(), 0..=n);
    prop_oneof![
        Just(Command::GetVersion),
        Just(Command::GetCurrentProgram),
        Just(Command::BootFirmware),
        any::<u32>().prop_map(|baud| Command::SetBaudRate { baud }),
        any::<u8>().prop_map(|region| Command::SetRegion { region }),
        Just(Command::GetRegion),
        any::<u16>().prop_map(|protocol| Command::SetProtocol { protocol }),
        Just(Command::GetProtocol),
        (any::<u8>(), any::<u8>()).prop_map(|(tx, rx)| Command::SetAntennaPort { tx, rx }),
        vec(any::<(u8, u8)>(), 1..=100).prop_map(|ports| Command::SetAntennaSearchList { ports }),
        any::<u8>().prop_map(|option| Command::GetAntennaPort { option }),
        any::<i16>().prop_map(|cdbm| Command::SetReadPower { cdbm }),
        Just(Command::GetReadPower),
        Just(Command::GetReadPowerLimits),
        vec(any::<u32>(), 1..=62).prop_map(|freqs_khz| Command::SetFrequencyHopTable { freqs_khz }),
        Just(Command::GetFrequencyHopTable),
        (any::<u8>(), bytes(200)).prop_map(|(key, value)| Command::SetReaderConfig { key, value }),
        any::<u8>().prop_map(|key| Command::GetReaderConfig { key }),
        (any::<u8>(), any::<u8>(), bytes(200)).prop_map(|(protocol, key, value)| {
            Command::SetProtocolParam {
                protocol,
                key,
                value,
            }
        }),
        (any::<u8>(), any::<u8>())
            .prop_map(|(protocol, key)| Command::GetProtocolParam { protocol, key }),
        (any::<u16>(), any::<u16>(), any::<u16>()).prop_map(|(s, c, m)| {
            Command::StartContinuousRead(ContinuousRead {
                search_flags: s,
                cycle_ms: c,
                metadata_flags: m,
            })
        }),
        Just(Command::StopContinuousRead),
        (
            any::<u8>(),
            any::<u16>(),
            any::<u16>(),
            any::<u16>(),
            any::<bool>()
        )
            .prop_map(|(o, s, t, m, with)| Command::ReadTagMultiple {
                option: if with { o | 0x10 } else { o & !0x10 },
                search_flags: s,
                timeout_ms: t,
                metadata_flags: with.then_some(m),
            }),
        (any::<u16>(), any::<u8>()).prop_map(|(metadata_flags, read_option)| {
            Command::GetTagBuffer {
                metadata_flags,
                read_option,
            }
        }),
        Just(Command::ClearTagBuffer),
        (prop::sample::select(OTHER_OPCODES), bytes(250))
            .prop_map(|(opcode, data)| Command::Other { opcode, data }),
    ]
}

fn frame_bytes(dir: Direction, opcode: u8, status: u16, data: &[u8]) -> Vec<u8> {
    let mut v = Vec::new();
    match dir {
        Direction::HostToModule => m6e_track::mercury::encode_command(opcode, data, &mut v),
        Direction::ModuleToHost => {
            m6e_track::mercury::encode_response(opcode, status, data, &mut v)
        }
    }
    .unwrap();
    v
}

/// A valid module -> host byte stream: a sequence of encoded stream messages.
fn arb_frames() -> impl Strategy<Value = Vec<Vec<u8>>> {
    vec(arb_stream_message(), 1..30).prop_map(|msgs| {
        msgs.iter()
            .map(|m| {
                let mut v = Vec::new();
                m.encode(&mut v).unwrap();
                v
            })
            .collect()
    })
}

fn decode_chunks(dir: Direction, chunks: &[&[u8]]) -> (Vec<Vec<u8>>, Decoder) {
    let mut d = Decoder::new(dir);
    let mut out = Vec::new();
    for c in chunks {
        d.feed(c);
        while let Some(f) = d.next_frame() {
            out.push(f.as_bytes().to_vec());
        }
    }
    d.finish();
    while let Some(f) = d.next_frame() {
        out.push(f.as_bytes().to_vec());
    }
    (out, d)
}

fn roundtrip<T: ResponseData + PartialEq + std::fmt::Debug>(v: &T, opcode: u8) {
    let mut b = Vec::new();
    v.encode_frame(opcode, &mut b).unwrap();
    let f = Frame::parse(Direction::ModuleToHost, &b).unwrap();
    let back = T::parse(expect_reply(&f, opcode).unwrap()).unwrap();
    assert_eq!(&back, v);
}

// ---------------------------------------------------------------- round trips

proptest! {
    #![proptest_config(config())]

    #[test]
    fn tag_records_round_trip(r in arb_record(62, 64)) {
        let mut b = Vec::new();
        r.encode(&mut b);
        prop_assert_eq!(TagRecord::parse(r.metadata_flags(), &b), Ok(r));
    }

    #[test]
    fn stream_messages_round_trip_through_frame_and_decoder(m in arb_stream_message()) {
        let mut b = Vec::new();
        m.encode(&mut b).unwrap();
        let (frames, _) = decode_chunks(Direction::ModuleToHost, &[&b]);
        prop_assert_eq!(frames.len(), 1);
        let f = Frame::parse(Direction::ModuleToHost, &frames[0]).unwrap();
        prop_assert_eq!(StreamMessage::parse(&f), Ok(m));
    }

    #[test]
    fn commands_round_trip(c in arb_command()) {
        let b = c.to_frame_bytes().unwrap();
        let f = Frame::parse(Direction::HostToModule, &b).unwrap();
        prop_assert_eq!(Command::parse(&f), c);
    }

    #[test]
    fn responses_round_trip(
        v in arb_version(),
        prog in any::<u8>(),
        region in any::<u8>(),
        proto in any::<u16>(),
        ports in vec(any::<(u8, bool)>(), 0..100),
        (tx, rx) in any::<(u8, u8)>(),
        (p, max, min) in any::<(i16, i16, i16)>(),
        hops in vec(any::<u32>(), 0..=62),
        (key, value) in (any::<u8>(), vec(any::<u8>(), 0..100)),
        pk in any::<(u8, u8)>(),
        temp in any::<i8>(),
        (o, s, n, wide) in (any::<u8>(), any::<u16>(), any::<u32>(), any::<bool>()),
    ) {
        roundtrip(&v, op::GET_VERSION);
        roundtrip(&v, op::BOOT_FIRMWARE);
        roundtrip(&CurrentProgram(prog), op::GET_CURRENT_PROGRAM);
        roundtrip(&RegionReply(region), op::GET_REGION);
        roundtrip(&ProtocolReply(proto), op::GET_TAG_PROTOCOL);
        roundtrip(&AntennaDetection { ports }, op::GET_ANTENNA_PORT);
        roundtrip(&AntennaPorts { tx, rx }, op::GET_ANTENNA_PORT);
        roundtrip(&ReadPower { cdbm: p }, op::GET_READ_TX_POWER);
        roundtrip(&PowerLimits { set_cdbm: p, max_cdbm: max, min_cdbm: min }, op::GET_READ_TX_POWER);
        roundtrip(&HopTable { freqs_khz: hops }, op::GET_FREQUENCY_HOP_TABLE);
        roundtrip(&ReaderConfigValue { key, value: value.clone() }, op::GET_READER_CONFIG);
        roundtrip(&ProtocolParamValue { protocol: pk.0, key: pk.1, value }, op::GET_PROTOCOL_PARAM);
        roundtrip(&Temperature { celsius: temp }, op::GET_TEMPERATURE);
        let tag_count = if wide { n } else { n & 0xFF };
        roundtrip(&ReadTagMultipleReply { option: o, search_flags: s, tag_count, wide_count: wide }, op::READ_TAG_MULTIPLE);
    }

    #[test]
    fn tag_buffer_replies_round_trip(
        (flags, records) in (0u16..0x2000).prop_flat_map(|f| {
            (Just(f), vec(arb_record_with(f, 12, 8), 0..=4))
        }),
        read_option in any::<u8>(),
    ) {
        let tb = TagBuffer { metadata_flags: flags, read_option, records };
        let mut d = Vec::new();
        tb.encode_data(&mut d);
        prop_assume!(d.len() <= 248);
        roundtrip(&tb, op::GET_TAG_BUFFER);
    }
}

// ---------------------------------------------------------------- decoder

proptest! {
    #![proptest_config(config())]

    /// Arbitrary bytes in arbitrary chunks: no panic, and every byte is accounted for, either
    /// in a frame or as skipped.
    #[test]
    fn decoder_survives_arbitrary_bytes(
        bytes in vec(any::<u8>(), 0..3000),
        cuts in vec(1usize..300, 0..40),
        to_module in any::<bool>(),
    ) {
        let dir = if to_module { Direction::HostToModule } else { Direction::ModuleToHost };
        let mut chunks = Vec::new();
        let mut rest = &bytes[..];
        for c in cuts {
            let c = c.min(rest.len());
            let (a, b) = rest.split_at(c);
            chunks.push(a);
            rest = b;
        }
        chunks.push(rest);
        let (frames, d) = decode_chunks(dir, &chunks);
        let s = d.stats();
        let in_frames: usize = frames.iter().map(|f| f.len()).sum();
        prop_assert_eq!(s.bytes, bytes.len() as u64);
        prop_assert_eq!(s.skipped_bytes + in_frames as u64, s.bytes);
        prop_assert_eq!(d.pending(), 0);
        for f in &frames {
            prop_assert!(Frame::parse(dir, f).is_ok());
            // Every message parser accepts or refuses a good frame without panicking.
            let fr = Frame::parse(dir, f).unwrap();
            let _ = StreamMessage::parse(&fr);
            let _ = Command::parse(&fr);
        }
    }

    /// A valid stream cut into chunks of 1..100 bytes decodes exactly as the whole stream.
    #[test]
    fn chunking_does_not_change_the_decode(
        frames in arb_frames(),
        sizes in vec(1usize..100, 1..200),
    ) {
        let stream: Vec<u8> = frames.concat();
        let (whole, _) = decode_chunks(Direction::ModuleToHost, &[&stream]);
        prop_assert_eq!(&whole, &frames);
        let mut chunks = Vec::new();
        let mut rest = &stream[..];
        let mut i = 0;
        while !rest.is_empty() {
            let n = sizes[i % sizes.len()].min(rest.len());
            let (a, b) = rest.split_at(n);
            chunks.push(a);
            rest = b;
            i += 1;
        }
        let (split, d) = decode_chunks(Direction::ModuleToHost, &chunks);
        prop_assert_eq!(split, whole);
        prop_assert_eq!(d.stats().skipped_bytes, 0);
        prop_assert_eq!(d.stats().crc_errors, 0);
    }

    /// Garbage without 0xFF between frames: exactly the frames come out, and exactly the
    /// garbage is counted as skipped.
    #[test]
    fn garbage_without_header_bytes_is_skipped_exactly(
        frames in arb_frames(),
        garbage in vec(vec(0u8..0xFF, 0..30), 31),
    ) {
        let mut stream = Vec::new();
        let mut n_garbage = 0;
        for (i, f) in frames.iter().enumerate() {
            stream.extend_from_slice(&garbage[i]);
            n_garbage += garbage[i].len();
            stream.extend_from_slice(f);
        }
        stream.extend_from_slice(&garbage[30]);
        n_garbage += garbage[30].len();
        let (got, d) = decode_chunks(Direction::ModuleToHost, &[&stream]);
        prop_assert_eq!(got, frames);
        prop_assert_eq!(d.stats().skipped_bytes, n_garbage as u64);
    }
}

/// Decodes `chunks`; each frame with its offset in the concatenated input.
fn decode_with_offsets(dir: Direction, chunks: &[&[u8]]) -> Vec<(u64, Vec<u8>)> {
    let mut d = Decoder::new(dir);
    let mut out = Vec::new();
    let mut in_frames = 0u64;
    let mut take = |d: &mut Decoder, out: &mut Vec<(u64, Vec<u8>)>| {
        while let Some(f) = d.next_frame() {
            let b = f.as_bytes().to_vec();
            // Every byte before this frame was either in an earlier frame or skipped.
            let at = d.stats().skipped_bytes + in_frames;
            in_frames += b.len() as u64;
            out.push((at, b));
        }
    };
    for c in chunks {
        d.feed(c);
        take(&mut d, &mut out);
    }
    d.finish();
    take(&mut d, &mut out);
    out
}

proptest! {
    #![proptest_config(config())]

    /// Arbitrary garbage (0xFF-heavy: false starts, impossible lengths, bad CRCs) between
    /// frames loses no intact frame, except where the garbage itself forms a frame that passes
    /// the 16-bit CRC (chance 2^-16 per false start; no decoder can tell it from a real one)
    /// and overlaps the intact frame. Everything else comes out at its own offset, in order.
    #[test]
    fn garbage_between_frames_loses_no_intact_frame(
        frames in arb_frames(),
        garbage in vec(vec(prop_oneof![Just(0xFFu8), any::<u8>()], 0..40), 31),
        sizes in vec(1usize..100, 1..50),
    ) {
        let mut stream = Vec::new();
        let mut intact = Vec::new();
        for (i, f) in frames.iter().enumerate() {
            stream.extend_from_slice(&garbage[i]);
            intact.push((stream.len() as u64, f.clone()));
            stream.extend_from_slice(f);
        }
        stream.extend_from_slice(&garbage[30]);
        let mut chunks = Vec::new();
        let mut rest = &stream[..];
        let mut i = 0;
        while !rest.is_empty() {
            let n = sizes[i % sizes.len()].min(rest.len());
            let (a, b) = rest.split_at(n);
            chunks.push(a);
            rest = b;
            i += 1;
        }
        let got = decode_with_offsets(Direction::ModuleToHost, &chunks);
        let false_frames: Vec<&(u64, Vec<u8>)> =
            got.iter().filter(|g| !intact.contains(g)).collect();
        for (at, f) in &intact {
            if got.iter().any(|(g_at, g)| g_at == at && g == f) {
                continue;
            }
            let end = at + f.len() as u64;
            let swallowed = false_frames
                .iter()
                .any(|(g_at, g)| *g_at < end && g_at + g.len() as u64 > *at);
            prop_assert!(swallowed, "intact frame at {} lost without a false frame over it", at);
        }
        // Offsets strictly increase: frames come out in stream order, never overlapping.
        for w in got.windows(2) {
            prop_assert!(w[0].0 + w[0].1.len() as u64 <= w[1].0);
        }
    }

    /// One corrupted frame costs only that frame (counted as a CRC error or skipped).
    #[test]
    fn a_corrupted_frame_costs_only_itself(
        frames in arb_frames(),
        which in any::<prop::sample::Index>(),
        bit in 0u32..8,
        pos in any::<prop::sample::Index>(),
    ) {
        let k = which.index(frames.len());
        let mut bad = frames[k].clone();
        let p = 1 + pos.index(bad.len() - 1); // keep the 0xFF header
        bad[p] ^= 1 << bit;
        let mut stream = Vec::new();
        for (i, f) in frames.iter().enumerate() {
            stream.extend_from_slice(if i == k { &bad } else { f });
        }
        let (got, d) = decode_chunks(Direction::ModuleToHost, &[&stream]);
        let want: Vec<Vec<u8>> = frames.iter().enumerate().filter(|(i, _)| *i != k).map(|(_, f)| f.clone()).collect();
        let mut it = got.iter();
        for f in &want {
            prop_assert!(it.any(|g| g == f), "frame lost");
        }
        prop_assert!(!got.contains(&bad) || Frame::parse(Direction::ModuleToHost, &bad).is_ok());
        prop_assert!(d.stats().skipped_bytes > 0);
    }
}

#[test]
fn frame_bytes_helper_builds_valid_frames_both_ways() {
    let c = frame_bytes(Direction::HostToModule, 0x03, 0, &[]);
    assert_eq!(c, [0xFF, 0x00, 0x03, 0x1D, 0x0C]);
    let r = frame_bytes(Direction::ModuleToHost, 0x22, 0x0400, &[]);
    assert_eq!(r, [0xFF, 0x00, 0x22, 0x04, 0x00, 0x84, 0xE0]);
}

// ---------------------------------------------------------------- reads stage and capture reader
// The same properties as the cargo-fuzz targets (fuzz/fuzz_targets), at CI size.

use m6e_track::capture::{CaptureReader, CaptureWriter, Dir};
use m6e_track::reads::ReadPipeline;

/// What `CaptureReader` returns from `input`, written again; `None` when it is not a capture.
fn records_again(input: &[u8]) -> Option<(Vec<u8>, bool)> {
    let mut r = CaptureReader::new(input).ok()?;
    let mut w = CaptureWriter::resume(Vec::new());
    while let Some(rec) = r.next_record().unwrap() {
        w.record(rec.t_us, rec.dir, &rec.bytes).unwrap();
    }
    Some((w.into_inner(), r.damage().is_some()))
}

proptest! {
    #![proptest_config(config())]

    /// Both directions' bytes in arbitrary chunks through the decoders and the reads stage:
    /// no panic, and every byte of each direction is in a frame or counted as skipped.
    #[test]
    fn read_pipeline_survives_arbitrary_bytes(
        chunks in vec((any::<bool>(), any::<u32>(), vec(prop_oneof![Just(0xFFu8), any::<u8>()], 1..300)), 0..40),
        frames in arb_frames(),
    ) {
        let mut p = ReadPipeline::new();
        let mut events = 0u64;
        let mut t = 0u64;
        let mut fed = [0u64; 2];
        // Valid frames first, so a cycle is open when the junk arrives.
        for f in &frames {
            p.push(Direction::ModuleToHost, t, f, &mut |_| events += 1);
            fed[1] += f.len() as u64;
        }
        for (to_module, dt, bytes) in &chunks {
            t += u64::from(*dt);
            let dir = if *to_module { Direction::HostToModule } else { Direction::ModuleToHost };
            p.push(dir, t, bytes, &mut |_| events += 1);
            fed[usize::from(!*to_module)] += bytes.len() as u64;
        }
        p.finish(&mut |_| events += 1);
        let (tx, rx) = (p.tx_stats(), p.rx_stats());
        prop_assert_eq!(tx.bytes, fed[0]);
        prop_assert_eq!(rx.bytes, fed[1]);
        prop_assert!(rx.skipped_bytes <= rx.bytes && tx.skipped_bytes <= tx.bytes);
        let s = p.read_stats();
        prop_assert!(s.reads() + s.bad_records + s.end_of_cycles <= rx.frames);
    }

    /// Arbitrary bytes behind a valid magic: no panic, and the records that come back are the
    /// file's own bytes from the first record on, in order, up to the damage (or the end).
    #[test]
    fn capture_reader_survives_arbitrary_bytes(
        header in vec(any::<u8>(), 0..40),
        body in vec(prop_oneof![Just(0u8), Just(1u8), any::<u8>()], 0..2000),
    ) {
        let mut input = b"M6ECAP01".to_vec();
        input.extend_from_slice(&(header.len() as u32).to_le_bytes());
        input.extend_from_slice(&header);
        let start = input.len();
        input.extend_from_slice(&body);
        let (again, damaged) = records_again(&input).expect("a valid magic and header");
        prop_assert_eq!(&input[start..start + again.len()], &again[..]);
        prop_assert_eq!(damaged, start + again.len() < input.len());
        // Without the magic it is not a capture, whatever follows.
        prop_assert!(records_again(&body).is_none() || body.starts_with(b"M6ECAP01"));
    }

    /// A capture of valid records, then damage from some byte on (cut short, or overwritten
    /// with junk): every record wholly before the damage comes back, unchanged.
    #[test]
    fn capture_reader_keeps_every_record_before_damage(
        records in vec((any::<u32>(), any::<bool>(), vec(any::<u8>(), 1..200)), 1..30),
        at in any::<prop::sample::Index>(),
        junk in prop::option::of(vec(any::<u8>(), 1..50)),
    ) {
        let mut w = CaptureWriter::new(Vec::new(), "tool = \"proptest\"\n").unwrap();
        let mut ends = Vec::new();
        for (t, d, b) in &records {
            let dir = if *d { Dir::ReaderToHost } else { Dir::HostToReader };
            w.record(u64::from(*t), dir, b).unwrap();
            ends.push(w.get_ref().len());
        }
        let mut file = w.into_inner();
        let first = ends[0] - (11 + records[0].2.len());
        let cut = first + at.index(file.len() - first);
        match &junk {
            None => file.truncate(cut),
            Some(j) => {
                let n = j.len().min(file.len() - cut);
                file[cut..cut + n].copy_from_slice(&j[..n]);
            }
        }
        let mut r = CaptureReader::new(&file[..]).unwrap();
        let mut got = Vec::new();
        while let Some(rec) = r.next_record().unwrap() {
            got.push(rec);
        }
        let whole = ends.iter().filter(|&&e| e <= cut).count();
        prop_assert!(got.len() >= whole);
        for (rec, (t, d, b)) in got.iter().zip(&records).take(whole) {
            prop_assert_eq!(rec.t_us, u64::from(*t));
            prop_assert_eq!(rec.dir == Dir::ReaderToHost, *d);
            prop_assert_eq!(&rec.bytes, b);
        }
        if junk.is_none() {
            prop_assert_eq!(got.len(), whole);
            prop_assert_eq!(r.damage().is_some(), !ends.contains(&cut) && cut != first);
        }
    }
}

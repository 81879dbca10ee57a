//! Known-answer frames of docs/protocol.md and vectors.md: each decodes to the values stated beside
//! it in those documents (quoted in the comments).

use m6e_track::mercury::commands::{region, Command, ContinuousRead};
use m6e_track::mercury::frame::{Direction, Frame};
use m6e_track::mercury::opcode as op;
use m6e_track::mercury::responses::{
    expect_reply, Model, PowerLimits, ReadTagMultipleReply, ResponseData, VersionInfo,
};
use m6e_track::mercury::status::Status;
use m6e_track::mercury::stream::{StreamError, StreamMessage};
use m6e_track::mercury::tag::TagRecordError;
use m6e_track::mercury::Decoder;
use m6e_track::reads::{BadRead, ReadEvent, ReadPipeline, ReadSource};

fn hex(s: &str) -> Vec<u8> {
    s.split_whitespace()
        .map(|b| u8::from_str_radix(b, 16).unwrap())
        .collect()
}

fn rx(s: &str) -> Vec<u8> {
    let b = hex(s);
    Frame::parse(Direction::ModuleToHost, &b).unwrap_or_else(|e| panic!("{s}: {e}"));
    b
}

fn msg(b: &[u8]) -> Result<StreamMessage, StreamError> {
    StreamMessage::parse(&Frame::parse(Direction::ModuleToHost, b).unwrap())
}

fn tag(s: &str) -> m6e_track::mercury::stream::StreamedTag {
    match msg(&rx(s)).unwrap() {
        StreamMessage::Tag(t) => t,
        other => panic!("not a tag frame: {other:?}"),
    }
}

/// docs/protocol.md 5.2: "read count 1, RSSI -58 dBm, antenna 0x11, 920200 kHz, t = 629 ms, phase 0,
/// Gen2, no data, GPIO 0x0F, 128-bit EPC field, PC 3000, EPC E200206490090045180059A4, tag CRC
/// 492A".
#[test]
fn streamed_tag_frame_of_mercury_md_5_2() {
    let t = tag("FF 28 22 00 00 10 00 1B 01 FF 01 01 C6 11 0E 0A 88 00 00 02 75 00 00 05 00 00 0F 00 80 30 00 E2 00 20 64 90 09 00 45 18 00 59 A4 49 2A 47 5F");
    let r = &t.record;
    assert_eq!(t.search_flags, 0x001B);
    assert_eq!(r.metadata_flags(), 0x01FF);
    assert_eq!(r.read_count, Some(1));
    assert_eq!(r.rssi_dbm, Some(-58));
    assert_eq!(r.antenna, Some(0x11));
    assert_eq!(r.freq_khz, Some(920_200));
    assert_eq!(r.timestamp_ms, Some(629));
    assert_eq!(r.phase_deg, Some(0));
    assert_eq!(r.protocol, Some(5));
    assert_eq!(r.data.as_ref().map(|d| d.bits), Some(0));
    assert_eq!(r.gpio, Some(0x0F));
    assert_eq!(r.epc_len_bits(), 128);
    assert_eq!(r.pc, 0x3000);
    assert_eq!(r.epc.to_hex(), "E200206490090045180059A4");
    assert_eq!(r.tag_crc, 0x492A);
    let mut back = Vec::new();
    t.encode(&mut back).unwrap();
    assert_eq!(back, hex("FF 28 22 00 00 10 00 1B 01 FF 01 01 C6 11 0E 0A 88 00 00 02 75 00 00 05 00 00 0F 00 80 30 00 E2 00 20 64 90 09 00 45 18 00 59 A4 49 2A 47 5F"));
}

/// vectors.md ACT-UG 1: "RSSI 0xE4 = -28 dBm, antenna 0x11, 0x0E1A5A = 924250 kHz, t = 16 ms,
/// phase 0x00A0 = 160, Gen2, GPIO byte 0x01, EPC length 0x0080, PC 3030, EPC
/// AAAABBBBCCCCDDDDEEEEFFFF, tag CRC 7187", search flags 0x031B, metadata 0x01FF.
#[test]
fn vendor_tag_frame_with_phase_160() {
    let t = tag("ff 28 22 00 00 10 03 1b 01 ff 01 01 e4 11 0e 1a 5a 00 00 00 10 00 a0 05 00 00 01 00 80 30 30 aa aa bb bb cc cc dd dd ee ee ff ff 71 87 6e 3f");
    let r = &t.record;
    assert_eq!(t.search_flags, 0x031B);
    assert_eq!(r.metadata_flags(), 0x01FF);
    assert_eq!(r.rssi_dbm, Some(-28));
    assert_eq!(r.antenna, Some(0x11));
    assert_eq!(r.freq_khz, Some(924_250));
    assert_eq!(r.timestamp_ms, Some(16));
    assert_eq!(r.phase_deg, Some(160));
    assert_eq!(r.protocol, Some(5));
    assert_eq!(r.gpio, Some(0x01));
    assert_eq!(r.epc_len_bits(), 0x80);
    assert_eq!(r.pc, 0x3030);
    assert_eq!(r.epc.to_hex(), "AAAABBBBCCCCDDDDEEEEFFFF");
    assert_eq!(r.tag_crc, 0x7187);
}

/// vectors.md ACT-UG 2: "search flags 0x031F; RSSI 0xEB = -21 dBm, antenna 0x22 (TX2/RX2),
/// 0x0E0ABA = 920250 kHz, t = 17 ms, phase 0x005F = 95, Gen2, data length 0x0060 bits, GPIO
/// byte 0x01, EPC length 0x0030 = 48 bits, PC 0830 (1-word EPC), EPC 4444, tag CRC F211", data
/// = TID E2801104 2000228D FC990000.
#[test]
fn vendor_tag_frame_with_phase_95_and_embedded_data() {
    let t = tag("ff 2a 22 00 00 10 03 1f 01 ff 01 01 eb 22 0e 0a ba 00 00 00 11 00 5f 05 00 60 e2 80 11 04 20 00 22 8d fc 99 00 00 01 00 30 08 30 44 44 f2 11 99 aa");
    let r = &t.record;
    assert_eq!(t.search_flags, 0x031F);
    assert_eq!(r.rssi_dbm, Some(-21));
    assert_eq!(r.antenna, Some(0x22));
    assert_eq!(r.tx_port(), Some(2));
    assert_eq!(r.freq_khz, Some(920_250));
    assert_eq!(r.timestamp_ms, Some(17));
    assert_eq!(r.phase_deg, Some(95));
    let d = r.data.as_ref().unwrap();
    assert_eq!(d.bits, 0x60);
    assert_eq!(d.bytes, hex("E2 80 11 04 20 00 22 8D FC 99 00 00"));
    assert_eq!(r.gpio, Some(0x01));
    assert_eq!(r.epc_len_bits(), 48);
    assert_eq!(r.pc, 0x0830);
    assert_eq!(r.epc.to_hex(), "4444");
    assert_eq!(r.tag_crc, 0xF211);
}

/// vectors.md ACT-UG 3: "option 0x00, search flags 0x031B, response type 0x02 (stats), EBV
/// content flags 82 00 (=0x0100 temperature), entry 82 00 / len 01 / value 0x1D = 29 C".
#[test]
fn vendor_temperature_stats_frame() {
    let b = rx("ff 0a 22 00 00 00 03 1b 02 82 00 82 00 01 1d b7 71");
    let StreamMessage::Stats(s) = msg(&b).unwrap() else {
        panic!("not stats")
    };
    assert_eq!(s.option, 0);
    assert_eq!(s.search_flags, 0x031B);
    assert_eq!(s.flags, 0x0100);
    assert_eq!(s.entries.len(), 1);
    assert_eq!(s.temperature_c(), Some(29));
    let mut back = Vec::new();
    s.encode(&mut back).unwrap();
    assert_eq!(back, b);
}

/// vectors.md ACT-UG 4 and 5, docs/protocol.md 5.3: end of cycle 0x0400 and 0x0504 (short form).
#[test]
fn end_of_cycle_frames_0400_and_0504() {
    for (s, code, name) in [
        ("ff 00 22 04 00 84 e0", 0x0400, "no tags found"),
        ("ff 00 22 05 04 85 e4", 0x0504, "temperature exceeds limits"),
    ] {
        let StreamMessage::EndOfCycle(e) = msg(&rx(s)).unwrap() else {
            panic!("{s} not an end of cycle")
        };
        assert_eq!(e.status, Status(code));
        assert!(e.data.is_empty());
        assert_eq!(e.status.name(), Some(name));
    }
}

/// vectors.md API 2 / docs/protocol.md 5.1: start acknowledgement; docs/protocol.md 5.6: stop acknowledgement.
#[test]
fn start_and_stop_acknowledgements() {
    assert_eq!(
        msg(&rx("ff 04 2f 00 00 01 22 00 00 6d c3")).unwrap(),
        StreamMessage::StartAck {
            data: hex("01 22 00 00")
        }
    );
    assert_eq!(
        msg(&rx("FF 01 2F 00 00 02 30 E6")).unwrap(),
        StreamMessage::StopAck {
            status: Status::SUCCESS
        }
    );
}

/// vectors.md API 1: 0x9D autonomous notification; API 3: stop-on-N completion, "option 0x01,
/// search flags 0x0040, total tag count 5".
#[test]
fn autonomous_notification_and_stop_on_n_completion() {
    assert_eq!(
        msg(&rx("ff 02 9d 00 00 02 01 db 11")).unwrap(),
        StreamMessage::Autonomous {
            data: vec![0x02, 0x01]
        }
    );
    assert_eq!(
        msg(&rx("ff 07 22 00 00 01 00 40 00 00 00 05 26 93")).unwrap(),
        StreamMessage::SearchComplete {
            option: 0x01,
            search_flags: 0x0040,
            tag_count: 5
        }
    );
}

/// vectors.md API 4: the record the Mercury API rejects is a bad tag record, not a read.
#[test]
fn rejected_record_is_a_bad_tag_record_not_a_read() {
    let b = rx("ff 1c 22 00 00 10 00 1b 01 ff 01 01 d9 22 0d c6 5e 00 00 00 14 00 b1 05 00 00 00 00 20 02 18 17 ab 13 36");
    assert!(matches!(
        msg(&b),
        Err(StreamError::BadTagRecord(TagRecordError::EpcTooShort {
            bits: 32,
            ..
        }))
    ));
    let mut events = Vec::new();
    let mut p = ReadPipeline::new();
    p.push(Direction::ModuleToHost, 7, &b, &mut |e| events.push(e));
    assert_eq!(p.read_stats().reads(), 0);
    assert_eq!(p.read_stats().bad_records, 1);
    assert!(matches!(
        events.as_slice(),
        [ReadEvent::BadRecord {
            t_us: 7,
            error: BadRead::Stream(_)
        }]
    ));
}

/// vectors.md SparkFun 1: "readcount 1, RSSI 0xC4=-60 dBm, antenna 0x11, freq 923200 kHz,
/// timestamp 295 ms, phase 0, Gen2, GPIO 0x0F, EPC len 128 bits, PC 3000, EPC
/// 000000000000000000001545, tag CRC e94a".
#[test]
fn sparkfun_streamed_record() {
    let t = tag("ff 28 22 00 00 10 00 1b 01 ff 01 01 c4 11 0e 16 40 00 00 01 27 00 00 05 00 00 0f 00 80 30 00 00 00 00 00 00 00 00 00 00 00 15 45 e9 4a 56 1d");
    let r = &t.record;
    assert_eq!(r.rssi_dbm, Some(-60));
    assert_eq!(r.freq_khz, Some(923_200));
    assert_eq!(r.timestamp_ms, Some(295));
    assert_eq!(r.gpio, Some(0x0F));
    assert_eq!(r.epc.to_hex(), "000000000000000000001545");
    assert_eq!(r.tag_crc, 0xE94A);
    // The same record through the reads stage becomes one streamed read on antenna 1.
    let mut reads = Vec::new();
    let mut p = ReadPipeline::new();
    let bytes = hex("ff 28 22 00 00 10 00 1b 01 ff 01 01 c4 11 0e 16 40 00 00 01 27 00 00 05 00 00 0f 00 80 30 00 00 00 00 00 00 00 00 00 00 00 15 45 e9 4a 56 1d");
    p.push(Direction::ModuleToHost, 1_000, &bytes, &mut |e| {
        if let ReadEvent::Read(r) = e {
            reads.push(r)
        }
    });
    assert_eq!(reads.len(), 1);
    assert_eq!(reads[0].antenna, 1);
    assert_eq!(reads[0].source, ReadSource::Stream);
}

/// vectors.md SparkFun 2: a write-tag-data command, crc OK (host -> module length).
#[test]
fn sparkfun_write_tag_data_command() {
    let b = hex("ff 0a 24 03 e8 00 00 00 00 00 03 00 ee 58 9d");
    let f = Frame::parse(Direction::HostToModule, &b).unwrap();
    assert_eq!(f.opcode(), op::WRITE_TAG_DATA);
    assert_eq!(f.data(), &hex("03 e8 00 00 00 00 00 03 00 ee")[..]);
}

/// docs/protocol.md 4.1: "Nano fw 01.03.01.47" version reply.
#[test]
fn version_reply() {
    let b = rx("FF 14 03 00 00 14 12 08 00 30 00 00 02 20 15 03 10 01 03 01 47 00 00 00 10 EB FF");
    let f = Frame::parse(Direction::ModuleToHost, &b).unwrap();
    let v = VersionInfo::parse(expect_reply(&f, op::GET_VERSION).unwrap()).unwrap();
    assert_eq!(v.model(), Model::M6eNano);
    assert_eq!(v.hardware_string(), "30.00.00.02");
    assert_eq!(v.firmware_string(), "01.03.01.47");
    assert_eq!(v.protocols, 0x10);
    // The HS version (01.07.01.02) is quoted without its first bytes; rebuild it from the
    // same bootloader/hardware and check the quoted tail and CRC.
    let hs = VersionInfo {
        firmware_date: [0x20, 0x16, 0x12, 0x13],
        firmware: [0x01, 0x07, 0x01, 0x02],
        ..v
    };
    let mut out = Vec::new();
    hs.encode_frame(op::GET_VERSION, &mut out).unwrap();
    assert_eq!(
        &out[out.len() - 18..],
        &hex("30 00 00 02 20 16 12 13 01 07 01 02 00 00 00 10 1B 05")[..]
    );
}

/// docs/protocol.md 4.3-4.12 replies quoted with their values.
#[test]
fn section_4_replies() {
    // Set baud rate reply, clear-buffer reply: success, no data.
    for (s, opc) in [
        ("FF 00 06 00 00 E4 06", op::SET_BAUD_RATE),
        ("FF 00 2A 00 00 01 E8", op::CLEAR_TAG_BUFFER),
    ] {
        let b = rx(s);
        let f = Frame::parse(Direction::ModuleToHost, &b).unwrap();
        assert_eq!(expect_reply(&f, opc).unwrap(), &[] as &[u8]);
    }
    // "FF 07 22 00 00 00 00 13 00 00 00 10 8B 49 = 16 unique tags".
    let b = rx("FF 07 22 00 00 00 00 13 00 00 00 10 8B 49");
    let f = Frame::parse(Direction::ModuleToHost, &b).unwrap();
    let r = ReadTagMultipleReply::parse(expect_reply(&f, op::READ_TAG_MULTIPLE).unwrap()).unwrap();
    assert_eq!((r.search_flags, r.tag_count), (0x0013, 16));
    // "Nano replies 01 0A 8C 0A 8C 00 00 (27.00 dBm, max 27.00, min 0.00)".
    let p = PowerLimits::parse(&hex("01 0A 8C 0A 8C 00 00")).unwrap();
    assert_eq!((p.set_cdbm, p.max_cdbm, p.min_cdbm), (2700, 2700, 0));
}

/// docs/protocol.md 4 and 8: commands with their CRCs.
#[test]
fn commands_with_their_crcs() {
    let cases: Vec<(Command, &str)> = vec![
        (Command::GetVersion, "FF 00 03 1D 0C"),
        (Command::GetCurrentProgram, "FF 00 0C 1D 03"),
        (Command::BootFirmware, "FF 00 04 1D 0B"),
        (
            Command::SetBaudRate { baud: 115_200 },
            "FF 04 06 00 01 C2 00 A4 60",
        ),
        (
            Command::SetRegion {
                region: region::EU3,
            },
            "FF 01 97 08 4B B5",
        ),
        (
            Command::SetRegion {
                region: region::NA2,
            },
            "FF 01 97 0D 4B B0",
        ),
        (Command::set_protocol_gen2(), "FF 02 93 00 05 51 7D"),
        (
            Command::SetAntennaPort { tx: 1, rx: 1 },
            "FF 02 91 01 01 70 3B",
        ),
        (
            Command::SetAntennaSearchList {
                ports: vec![(1, 1)],
            },
            "FF 03 91 02 01 01 42 C5",
        ),
        (Command::SetReadPower { cdbm: 2700 }, "FF 02 92 0A 8C 4B D5"),
        (Command::SetReadPower { cdbm: 2200 }, "FF 02 92 08 98 49 C1"),
        (Command::set_read_filter(false), "FF 03 9A 01 0C 00 A3 5D"),
        (
            Command::StartContinuousRead(ContinuousRead::default()),
            "FF 10 2F 00 00 01 22 00 00 05 07 22 10 00 1B 03 E8 01 FF DD 2B",
        ),
        (Command::StopContinuousRead, "FF 03 2F 00 00 02 5E 86"),
        (
            Command::ReadTagMultiple {
                option: 0,
                search_flags: 0x0013,
                timeout_ms: 500,
                metadata_flags: None,
            },
            "FF 05 22 00 00 13 01 F4 2B 19",
        ),
        (
            Command::GetTagBuffer {
                metadata_flags: 0x01FF,
                read_option: 0,
            },
            "FF 03 29 01 FF 00 1B 03",
        ),
        (Command::ClearTagBuffer, "FF 00 2A 1D 25"),
        (
            Command::Other {
                opcode: op::SET_POWER_MODE,
                data: vec![0x03],
            },
            "FF 01 98 03 44 BE",
        ),
        (
            Command::Other {
                opcode: op::READER_STATS,
                data: vec![0x01, 0x9F, 0x41],
            },
            "FF 03 6C 01 9F 41 89 7B",
        ),
        (
            Command::Other {
                opcode: op::HARDWARE_VERSION,
                data: vec![0x00, 0x40],
            },
            "FF 02 10 00 40 F0 D3",
        ),
    ];
    for (cmd, want) in cases {
        assert_eq!(cmd.to_frame_bytes().unwrap(), hex(want), "{cmd:?}");
        let mut d = Decoder::host_to_module();
        d.feed(&hex(want));
        let f = d.next_frame().expect("decodes");
        assert_eq!(Command::parse(&f), cmd);
    }
}

/// docs/protocol.md 2.4: the unsolicited boot frame (0x04) carries the version payload.
#[test]
fn boot_frame_is_classified_with_its_version() {
    // sparkfun issue 29: bootloader 14.12.08.00, hardware 30.00.00.02, fw date 2022-08-04,
    // fw 01.0B.01.25, protocols 0x10 (its CRC was not printed: the frame is rebuilt here).
    let v = VersionInfo {
        bootloader: [0x14, 0x12, 0x08, 0x00],
        hardware: [0x30, 0x00, 0x00, 0x02],
        firmware_date: [0x20, 0x22, 0x08, 0x04],
        firmware: [0x01, 0x0B, 0x01, 0x25],
        protocols: 0x10,
    };
    let mut b = Vec::new();
    StreamMessage::Boot(v).encode(&mut b).unwrap();
    assert_eq!(b[2], 0x04);
    let StreamMessage::Boot(got) = msg(&b).unwrap() else {
        panic!("not boot")
    };
    assert_eq!(got.firmware_string(), "01.0B.01.25");
    assert_eq!(got.firmware_date_string(), "2022-08-04");
}

/// Every complete frame written in the shared documents passes the CRC in one direction
/// (a guard that the list above misses nothing that would fail). Skips when absent.
#[test]
fn every_complete_frame_in_the_shared_documents_passes_its_crc() {
    let dir = concat!(env!("CARGO_MANIFEST_DIR"), "/../shared/protocol");
    let mut checked = 0;
    for name in ["docs/protocol.md", "vectors.md"] {
        let Ok(text) = std::fs::read_to_string(format!("{dir}/{name}")) else {
            eprintln!("SKIP: {dir}/{name} not found");
            return;
        };
        for line in text.lines() {
            let (dir_hint, body) = if let Some(b) = line.strip_prefix("RX: ") {
                (Some(Direction::ModuleToHost), b)
            } else if let Some(b) = line.strip_prefix("TX: ") {
                (Some(Direction::HostToModule), b)
            } else {
                (None, line)
            };
            // Backquoted hex runs starting with FF, or the whole RX:/TX: line.
            let runs: Vec<&str> = if dir_hint.is_some() {
                vec![body]
            } else {
                body.split('`').skip(1).step_by(2).collect()
            };
            for run in runs {
                let toks: Vec<&str> = run.split_whitespace().collect();
                if toks.len() < 5
                    || !toks[0].eq_ignore_ascii_case("ff")
                    || toks
                        .iter()
                        .any(|t| t.len() != 2 || u8::from_str_radix(t, 16).is_err())
                {
                    continue;
                }
                // Responses SparkFun's printer quoted without their CRC (docs/protocol.md 2.2, 5.4 say
                // so beside them): 5 bytes short, so their length looks like a command's.
                const TRUNCATED: [&str; 2] = [
                    "FF 00 98 00 00",
                    "FF 0A 22 00 00 00 01 1F 02 82 00 82 00 01 1A",
                ];
                if TRUNCATED.iter().any(|t| t.eq_ignore_ascii_case(run.trim())) {
                    continue;
                }
                let b: Vec<u8> = toks
                    .iter()
                    .map(|t| u8::from_str_radix(t, 16).unwrap())
                    .collect();
                let len = usize::from(b[1]);
                let complete_as = [Direction::HostToModule, Direction::ModuleToHost]
                    .into_iter()
                    .filter(|d| dir_hint.is_none_or(|h| h == *d))
                    .find(|d| b.len() == len + d.overhead());
                let Some(d) = complete_as else { continue };
                assert!(Frame::parse(d, &b).is_ok(), "{name}: {run} fails as {d:?}");
                checked += 1;
            }
        }
    }
    assert!(checked >= 40, "only {checked} frames found");
    eprintln!("{checked} complete frames in the shared documents pass their CRC");
}

/// Long form of a 0x22 frame with status 0x0400 (embedded operation in use), from the real
/// hs-mercury-api kill log (captures/logs/hsmercury_kill.txt frame 50): no tag record, the
/// option/flags/counters kept as data; for the reads stage it is an end of cycle.
#[test]
fn long_form_no_tags_frame_from_a_real_log() {
    let b = rx("ff 0d 22 04 00 01 00 17 00 00 00 00 01 28 00 00 00 00 d8 88");
    let StreamMessage::EndOfCycle(e) = msg(&b).unwrap() else {
        panic!("not an end of cycle")
    };
    assert_eq!(e.status, Status::NO_TAGS_FOUND);
    assert_eq!(e.data.len(), 13);
    assert_eq!(&e.data[..3], &[0x01, 0x00, 0x17]);
    let mut back = Vec::new();
    e.encode(&mut back).unwrap();
    assert_eq!(back, b);
}

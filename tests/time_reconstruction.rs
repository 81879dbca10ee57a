//! Read times per docs/interfaces.md "Field conventions" `t`, through the pure reads stage.

use m6e_track::mercury::commands::{Command, ContinuousRead};
use m6e_track::mercury::frame::Direction::{HostToModule as TX, ModuleToHost as RX};
use m6e_track::mercury::opcode as op;
use m6e_track::mercury::responses::{ResponseData, TagBuffer};
use m6e_track::mercury::status::Status;
use m6e_track::mercury::stream::{EndOfCycle, StreamMessage, StreamedTag};
use m6e_track::mercury::tag::TagRecord;
use m6e_track::mercury::Epc;
use m6e_track::reads::{ReadEvent, ReadPipeline, ReadSource, TagRead};

fn epc() -> Epc {
    "E200206490090045180059A4".parse().unwrap()
}

fn tag_frame(ts_ms: u32, antenna: u8) -> Vec<u8> {
    let mut v = Vec::new();
    StreamMessage::Tag(StreamedTag {
        option: 0x10,
        search_flags: 0x001B,
        record: TagRecord::streamed(epc(), -58, antenna, 920_200, ts_ms, 0, 0x0F),
    })
    .encode(&mut v)
    .unwrap();
    v
}

fn msg(m: StreamMessage) -> Vec<u8> {
    let mut v = Vec::new();
    m.encode(&mut v).unwrap();
    v
}

fn cmd(c: Command) -> Vec<u8> {
    c.to_frame_bytes().unwrap()
}

struct Run {
    p: ReadPipeline,
    events: Vec<ReadEvent>,
}

impl Run {
    fn new() -> Run {
        Run {
            p: ReadPipeline::new(),
            events: Vec::new(),
        }
    }
    fn rx(&mut self, t: u64, b: &[u8]) -> &mut Run {
        let ev = &mut self.events;
        self.p.push(RX, t, b, &mut |e| ev.push(e));
        self
    }
    fn tx(&mut self, t: u64, b: &[u8]) -> &mut Run {
        let ev = &mut self.events;
        self.p.push(TX, t, b, &mut |e| ev.push(e));
        self
    }
    fn reads(&self) -> Vec<TagRead> {
        self.events
            .iter()
            .filter_map(|e| match e {
                ReadEvent::Read(r) => Some(*r),
                _ => None,
            })
            .collect()
    }
    fn times(&self) -> Vec<u64> {
        self.reads().iter().map(|r| r.t_us).collect()
    }
}

#[test]
fn first_cycle_starts_at_the_start_ack_later_ones_at_each_end_of_cycle() {
    let mut r = Run::new();
    r.tx(
        500,
        &cmd(Command::StartContinuousRead(ContinuousRead::default())),
    )
    .rx(1_000, &msg(StreamMessage::start_ack()))
    .rx(60_000, &tag_frame(50, 0x11))
    .rx(1_001_000, &msg(StreamMessage::end_of_cycle()))
    .rx(1_020_000, &tag_frame(9, 0x11))
    .rx(1_030_000, &tag_frame(41, 0x11));
    assert_eq!(r.times(), vec![51_000, 1_010_000, 1_042_000]);
    assert!(r.reads().iter().all(|x| x.source == ReadSource::Stream));
}

#[test]
fn mid_stream_without_a_cycle_start_uses_the_frame_time_until_an_end_of_cycle() {
    let mut r = Run::new();
    r.rx(5_000, &tag_frame(700, 0x11))
        .rx(6_000, &msg(StreamMessage::end_of_cycle()))
        .rx(20_000, &tag_frame(10, 0x11));
    assert_eq!(r.times(), vec![5_000, 16_000]);
}

#[test]
fn after_a_stop_ack_there_is_no_cycle_start_until_the_next_start() {
    let mut r = Run::new();
    r.rx(1_000, &msg(StreamMessage::start_ack()))
        .rx(2_000, &msg(StreamMessage::stop_ack()))
        .rx(3_000, &tag_frame(999, 0x11))
        .rx(4_000, &msg(StreamMessage::end_of_cycle()))
        .rx(5_000, &tag_frame(999, 0x11))
        .rx(10_000, &msg(StreamMessage::start_ack()))
        .rx(11_000, &tag_frame(3, 0x11));
    assert_eq!(r.times(), vec![3_000, 5_000, 13_000]);
}

#[test]
fn tag_buffer_reads_are_timed_from_the_synchronous_read_command() {
    let read_cmd = cmd(Command::ReadTagMultiple {
        option: 0,
        search_flags: 0x0013,
        timeout_ms: 1000,
        metadata_flags: None,
    });
    let (a, b) = read_cmd.split_at(4);
    let mut rec = TagRecord::streamed(epc(), -44, 0x11, 922_600, 820, 174, 0);
    rec.read_count = Some(10);
    let mut reply = Vec::new();
    TagBuffer {
        metadata_flags: 0x01FF,
        read_option: 0,
        records: vec![
            rec.clone(),
            TagRecord {
                timestamp_ms: Some(803),
                ..rec
            },
        ],
    }
    .encode_frame(op::GET_TAG_BUFFER, &mut reply)
    .unwrap();
    let mut r = Run::new();
    // The command's last byte goes out in the record at t = 150: that is the time base.
    r.tx(100, a)
        .tx(150, b)
        .rx(
            1_100_000,
            &msg(StreamMessage::SearchComplete {
                option: 0,
                search_flags: 0x13,
                tag_count: 2,
            }),
        )
        .tx(
            1_101_000,
            &cmd(Command::GetTagBuffer {
                metadata_flags: 0x01FF,
                read_option: 0,
            }),
        )
        .rx(1_110_000, &reply);
    assert_eq!(r.times(), vec![150 + 820_000, 150 + 803_000]);
    assert!(r.reads().iter().all(|x| x.source == ReadSource::Buffer));
}

#[test]
fn tag_buffer_without_a_preceding_read_command_uses_the_frame_time() {
    let mut reply = Vec::new();
    TagBuffer {
        metadata_flags: 0x01FF,
        read_option: 0,
        records: vec![TagRecord::streamed(epc(), -44, 0x11, 922_600, 820, 174, 0)],
    }
    .encode_frame(op::GET_TAG_BUFFER, &mut reply)
    .unwrap();
    let mut r = Run::new();
    r.rx(7_000, &reply);
    assert_eq!(r.times(), vec![7_000]);
}

#[test]
fn a_frame_spanning_records_has_the_time_of_the_record_that_completed_it() {
    let f = tag_frame(100, 0x11);
    let mut r = Run::new();
    r.rx(10, &f[..20]).rx(20, &f[20..]);
    assert_eq!(
        r.times(),
        vec![20],
        "no cycle start known: the frame's time"
    );
    // Likewise the start ack that begins the first cycle.
    let ack = msg(StreamMessage::start_ack());
    let mut r = Run::new();
    r.rx(1_000, &ack[..3])
        .rx(2_000, &ack[3..])
        .rx(3_000, &tag_frame(5, 0x11));
    assert_eq!(r.times(), vec![7_000]);
}

#[test]
fn logical_antenna_is_the_tx_port_with_zero_meaning_16() {
    let mut r = Run::new();
    r.rx(1, &tag_frame(0, 0x11))
        .rx(2, &tag_frame(0, 0x21))
        .rx(3, &tag_frame(0, 0x03));
    let ants: Vec<(u8, u8)> = r
        .reads()
        .iter()
        .map(|x| (x.antenna, x.antenna_byte))
        .collect();
    assert_eq!(ants, vec![(1, 0x11), (2, 0x21), (16, 0x03)]);
}

#[test]
fn conditions_in_end_of_cycle_frames_are_reported_and_still_start_a_cycle() {
    let mut r = Run::new();
    let hot = msg(StreamMessage::EndOfCycle(EndOfCycle {
        status: Status(0x0504),
        data: vec![],
    }));
    r.rx(1_000, &msg(StreamMessage::start_ack()))
        .rx(2_000, &hot)
        .rx(2_500, &tag_frame(1, 0x11));
    assert!(r.events.contains(&ReadEvent::Status {
        t_us: 2_000,
        status: Status(0x0504)
    }));
    assert_eq!(r.times(), vec![3_000]);
    assert_eq!(r.p.read_stats().end_of_cycles, 1);
}

#[test]
fn a_version_probe_forgets_the_cycle_and_the_reply_says_which_module() {
    use m6e_track::sim::stream::SIM_VERSION;
    let mut version_reply = Vec::new();
    SIM_VERSION
        .encode_frame(op::GET_VERSION, &mut version_reply)
        .unwrap();
    let mut r = Run::new();
    r.rx(1_000_000, &msg(StreamMessage::start_ack()))
        .rx(1_100_000, &tag_frame(50, 0x11))
        // The host reconnects and probes while the module is still streaming from before.
        .tx(5_000_000, &cmd(Command::GetVersion))
        .rx(5_010_000, &tag_frame(700, 0x11))
        .rx(5_020_000, &version_reply);
    let reads = r.reads();
    assert_eq!(reads[0].t_us, 1_050_000, "cycle start + offset");
    assert_eq!(
        reads[1].t_us, 5_010_000,
        "after a probe no cycle start is known: the frame's own time"
    );
    let versions: Vec<_> = r
        .events
        .iter()
        .filter_map(|e| match e {
            ReadEvent::Version { t_us, version } => Some((*t_us, *version)),
            _ => None,
        })
        .collect();
    assert_eq!(versions, vec![(5_020_000, SIM_VERSION)]);
}

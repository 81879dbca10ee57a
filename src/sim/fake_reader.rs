//! A fake M6e that answers the host's commands and streams the scenario's reads, for end-to-end
//! tests of a reader driver (DESIGN.md `src/sim/`: "a fake reader that answers commands").
//!
//! Pure and clock-free like the rest of the simulator: the caller says when bytes reach the
//! module ([`FakeReader::host_bytes`]) and collects what the module has ready by a time
//! ([`FakeReader::poll`]); wiring it to a pty or an in-memory pipe with real time is the test
//! harness's job. It answers the boot and configuration commands of mercury.md 8 (and their
//! `Get` forms) as the simulated M6e of [`crate::sim::stream`], streams after a start command
//! with the cycle length the command asks for and over the hop table the host set (else the
//! scenario's), and on stop flushes an end of cycle and acknowledges (5.6). A command it does
//! not model gets status 0x0101 (invalid opcode); bytes that are not a good frame are ignored,
//! as a module ignores them.

use std::collections::VecDeque;

use crate::mercury::commands::Command;
use crate::mercury::frame::encode_response;
use crate::mercury::opcode as op;
use crate::mercury::responses::{
    AntennaDetection, HopTable, PowerLimits, ProtocolParamValue, ReadPower, ReaderConfigValue,
    ResponseData,
};
use crate::mercury::stream::StreamMessage;
use crate::mercury::{Decoder, Direction, Status};
use crate::sim::measure::Measurer;
use crate::sim::rng::{SimRng, Stream};
use crate::sim::scenario::Scenario;
use crate::sim::schedule::{plan, Planned};
use crate::sim::stream::{
    encode_read, frame_err, reply_to, EmittedRead, SimError, FRAME_PREP_US, REPLY_DELAY_US,
    SIM_VERSION, SLOW_REPLY_DELAY_US,
};

/// Read power limits the fake M6e reports (`62 01`), centi-dBm: 0 .. 31.50 dBm (mercury.md 9).
pub const FAKE_MAX_POWER_CDBM: i16 = 3150;
/// Antenna ports of an M6e (mercury.md 9).
pub const FAKE_PORTS: u8 = 4;

/// One frame the module sends, with the time its first byte goes on the wire, µs.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ModuleFrame {
    /// µs on the caller's clock (the clock of [`FakeReader::host_bytes`]).
    pub ready_us: u64,
    pub bytes: Vec<u8>,
}

/// The fake module's state.
pub struct FakeReader {
    scenario: Scenario,
    seed: u64,
    decoder: Decoder,
    delays: SimRng,
    region: u8,
    protocol: u16,
    power_cdbm: i16,
    hop_table_khz: Vec<u32>,
    /// Frames waiting to go out, in `ready_us` order.
    out: VecDeque<ModuleFrame>,
    streaming: bool,
    /// Streaming sessions started so far (each gets its own read schedule).
    sessions: u64,
    /// How long a session streams at most after the scenario's end, µs.
    tail_us: f64,
    emitted: Vec<EmittedRead>,
}

/// A session streams until the host stops it, but at most this long past the scenario's end.
pub const DEFAULT_STREAM_TAIL_S: f64 = 10.0;

impl FakeReader {
    /// A fake M6e holding the tags of `scenario` (validated); `seed` makes it deterministic.
    pub fn new(scenario: Scenario, seed: u64) -> Result<FakeReader, SimError> {
        scenario.validate()?;
        Ok(FakeReader {
            scenario,
            seed,
            decoder: Decoder::new(Direction::HostToModule),
            delays: SimRng::new(seed, Stream::ModuleDelay),
            region: 0,
            protocol: 0,
            power_cdbm: 2300,
            hop_table_khz: Vec::new(),
            out: VecDeque::new(),
            streaming: false,
            sessions: 0,
            tail_us: DEFAULT_STREAM_TAIL_S * 1e6,
            emitted: Vec::new(),
        })
    }

    /// Streams at most `tail_s` past the end of the scenario's trajectories (default 10 s).
    pub fn with_stream_tail_s(mut self, tail_s: f64) -> FakeReader {
        self.tail_us = tail_s.max(0.0) * 1e6;
        self
    }

    /// Whether a continuous read is running.
    pub fn is_streaming(&self) -> bool {
        self.streaming
    }

    /// Every read streamed so far (also those still waiting in [`FakeReader::poll`]'s queue).
    pub fn emitted(&self) -> &[EmittedRead] {
        &self.emitted
    }

    /// When the next frame is ready, µs.
    pub fn next_ready_us(&self) -> Option<u64> {
        self.out.front().map(|f| f.ready_us)
    }

    /// The frames ready by `until_us`, in order.
    pub fn poll(&mut self, until_us: u64) -> Vec<ModuleFrame> {
        let mut v = Vec::new();
        while self.out.front().is_some_and(|f| f.ready_us <= until_us) {
            v.extend(self.out.pop_front());
        }
        v
    }

    /// Bytes from the host that reached the module by `t_us` (any split; garbage is skipped).
    /// Replies are queued for [`FakeReader::poll`].
    pub fn host_bytes(&mut self, t_us: u64, bytes: &[u8]) -> Result<(), SimError> {
        self.decoder.feed(bytes);
        let mut commands = Vec::new();
        while let Some(f) = self.decoder.next_frame() {
            commands.push(Command::parse(&f));
        }
        for cmd in commands {
            self.command(t_us as f64, &cmd)?;
        }
        Ok(())
    }

    /// Inserts a frame keeping `out` in time order (equal times keep their queueing order).
    fn enqueue(&mut self, ready_us: f64, bytes: Vec<u8>) {
        let ready_us = ready_us.round() as u64;
        let i = self.out.partition_point(|f| f.ready_us <= ready_us);
        self.out.insert(i, ModuleFrame { ready_us, bytes });
    }

    fn command(&mut self, t: f64, cmd: &Command) -> Result<(), SimError> {
        let (lo, hi) = match cmd {
            Command::SetRegion { .. } | Command::SetFrequencyHopTable { .. } => SLOW_REPLY_DELAY_US,
            _ => REPLY_DELAY_US,
        };
        let ready = t + self.delays.uniform_in(lo, hi);
        let opcode = cmd.opcode();
        let mut out = Vec::new();
        let ok = |d: &dyn Fn(&mut Vec<u8>), out: &mut Vec<u8>| {
            let mut data = Vec::new();
            d(&mut data);
            encode_response(opcode, 0, &data, out)
        };
        match cmd {
            Command::StartContinuousRead(cr) => {
                let (ack, _) = reply_to(cmd)?;
                self.enqueue(ready, ack);
                self.start_streaming(ready, cr.cycle_ms)?;
                return Ok(());
            }
            Command::StopContinuousRead => {
                self.stop_streaming(t, ready)?;
                return Ok(());
            }
            Command::BootFirmware => SIM_VERSION.encode_frame(op::BOOT_FIRMWARE, &mut out),
            Command::SetRegion { region } => {
                self.region = *region;
                ok(&|_| {}, &mut out)
            }
            Command::GetRegion => ok(&|d| d.push(self.region), &mut out),
            Command::SetProtocol { protocol } => {
                self.protocol = *protocol;
                ok(&|_| {}, &mut out)
            }
            Command::GetProtocol => ok(&|d| d.extend(self.protocol.to_be_bytes()), &mut out),
            Command::SetReadPower { cdbm } if (0..=FAKE_MAX_POWER_CDBM).contains(cdbm) => {
                self.power_cdbm = *cdbm;
                ok(&|_| {}, &mut out)
            }
            Command::SetReadPower { .. } => {
                // Out of the module's range: "message parameter invalid" style refusal.
                encode_response(opcode, 0x0105, &[], &mut out)
            }
            Command::GetReadPower => ReadPower {
                cdbm: self.power_cdbm,
            }
            .encode_frame(opcode, &mut out),
            Command::GetReadPowerLimits => PowerLimits {
                set_cdbm: self.power_cdbm,
                max_cdbm: FAKE_MAX_POWER_CDBM,
                min_cdbm: 0,
            }
            .encode_frame(opcode, &mut out),
            Command::SetFrequencyHopTable { freqs_khz } => {
                self.hop_table_khz = freqs_khz.clone();
                ok(&|_| {}, &mut out)
            }
            Command::GetFrequencyHopTable => HopTable {
                freqs_khz: self.hop_table_khz.clone(),
            }
            .encode_frame(opcode, &mut out),
            Command::GetAntennaPort { option: 0x05 } => AntennaDetection {
                ports: (1..=FAKE_PORTS)
                    .map(|p| (p, self.scenario.reader.antennas.contains(&p)))
                    .collect(),
            }
            .encode_frame(opcode, &mut out),
            Command::GetReaderConfig { key } => ReaderConfigValue {
                key: *key,
                value: vec![0x00],
            }
            .encode_frame(opcode, &mut out),
            Command::GetProtocolParam { protocol, key } => ProtocolParamValue {
                protocol: *protocol,
                key: *key,
                value: vec![0x00],
            }
            .encode_frame(opcode, &mut out),
            Command::GetVersion
            | Command::GetCurrentProgram
            | Command::SetBaudRate { .. }
            | Command::SetAntennaPort { .. }
            | Command::SetAntennaSearchList { .. }
            | Command::SetReaderConfig { .. }
            | Command::SetProtocolParam { .. }
            | Command::ClearTagBuffer => {
                out = reply_to(cmd)?.0;
                Ok(())
            }
            _ => encode_response(opcode, Status::INVALID_OPCODE.0, &[], &mut out),
        }
        .map_err(frame_err)?;
        self.enqueue(ready, out);
        Ok(())
    }

    fn start_streaming(&mut self, start_us: f64, cycle_ms: u16) -> Result<(), SimError> {
        let mut s = self.scenario.clone();
        if !self.hop_table_khz.is_empty() {
            s.reader.frequencies_khz = self.hop_table_khz.clone();
        }
        s.reader.cycle_ms = cycle_ms.max(10);
        if s.validate().is_err() {
            // The host's hop table does not suit the scenario's region: keep the scenario's.
            s.reader.frequencies_khz = self.scenario.reader.frequencies_khz.clone();
        }
        s.validate()?;
        // Each session its own schedule and noise, still fixed by the seed.
        let seed = self
            .seed
            .wrapping_add(self.sessions.wrapping_mul(0x9E37_79B9_7F4A_7C15));
        self.sessions += 1;
        let horizon = (s.end_s() * 1e6).max(start_us) + self.tail_us;
        let mut measurer = Measurer::new(&s, seed)?;
        let mut eoc = Vec::new();
        StreamMessage::end_of_cycle()
            .encode(&mut eoc)
            .map_err(frame_err)?;
        for item in plan(&s, seed, start_us, horizon) {
            match item {
                Planned::Read(r) => {
                    let (frame, read) = encode_read(&s, &mut measurer, &r)?;
                    self.emitted.push(read);
                    self.enqueue(r.t_us + FRAME_PREP_US, frame);
                }
                Planned::EndOfCycle { t_us } => self.enqueue(t_us, eoc.clone()),
            }
        }
        self.streaming = true;
        Ok(())
    }

    fn stop_streaming(&mut self, t: f64, ready: f64) -> Result<(), SimError> {
        if self.streaming {
            // Nothing planned after the stop arrived is made; what is queued before goes out.
            let t_us = t.round() as u64;
            let cut = self.out.partition_point(|f| f.ready_us <= t_us);
            self.out.truncate(cut);
            self.emitted.retain(|r| r.t_us + FRAME_PREP_US <= t);
            let mut eoc = Vec::new();
            StreamMessage::end_of_cycle()
                .encode(&mut eoc)
                .map_err(frame_err)?;
            self.enqueue(ready, eoc);
            self.streaming = false;
        }
        let mut ack = Vec::new();
        StreamMessage::stop_ack()
            .encode(&mut ack)
            .map_err(frame_err)?;
        self.enqueue(ready, ack);
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mercury::responses::{expect_reply, VersionInfo};
    use crate::mercury::Frame;
    use crate::sim::stream::boot_commands;

    /// Drives the fake like a host: writes one command, collects the reply frames.
    struct Host {
        fake: FakeReader,
        rx: Decoder,
        t: u64,
    }

    impl Host {
        fn new(scenario: &str) -> Host {
            let s = Scenario::named(scenario).unwrap();
            Host {
                fake: FakeReader::new(s, 7).unwrap(),
                rx: Decoder::new(Direction::ModuleToHost),
                t: 10_000,
            }
        }

        /// Frames the module sent by `until`, decoded.
        fn frames_until(&mut self, until: u64) -> Vec<Vec<u8>> {
            let mut v = Vec::new();
            for f in self.fake.poll(until) {
                self.rx.feed(&f.bytes);
                while let Some(fr) = self.rx.next_frame() {
                    v.push(fr.as_bytes().to_vec());
                }
            }
            v
        }

        fn send(&mut self, cmd: &Command) -> Vec<u8> {
            self.fake
                .host_bytes(self.t, &cmd.to_frame_bytes().unwrap())
                .unwrap();
            let ready = self.fake.next_ready_us().expect("a reply");
            self.t = ready + 1000;
            let mut f = self.frames_until(ready);
            assert_eq!(f.len(), 1, "{cmd:?}");
            f.remove(0)
        }
    }

    fn data(frame: &[u8], opcode: u8) -> Vec<u8> {
        let f = Frame::parse(Direction::ModuleToHost, frame).unwrap();
        expect_reply(&f, opcode).unwrap().to_vec()
    }

    #[test]
    fn answers_the_boot_sequence_and_streams_on_the_hosts_hop_table() {
        let mut h = Host::new("stationary");
        let mut cmds = boot_commands(&h.fake.scenario).unwrap();
        // The host configures one fixed frequency and 250 ms cycles.
        for c in &mut cmds {
            match c {
                Command::SetFrequencyHopTable { freqs_khz } => *freqs_khz = vec![866_900],
                Command::StartContinuousRead(cr) => cr.cycle_ms = 250,
                _ => {}
            }
        }
        let start = cmds.pop().unwrap();
        for c in &cmds {
            let reply = h.send(c);
            let d = data(&reply, c.opcode());
            if let Command::GetVersion = c {
                assert_eq!(VersionInfo::parse(&d).unwrap().hardware[0], 0x18);
            }
        }
        assert_eq!(
            data(&h.send(&Command::GetFrequencyHopTable), 0x65),
            vec![0x00, 0x0D, 0x3A, 0x54]
        );
        assert_eq!(data(&h.send(&Command::GetRegion), 0x67), vec![0x08]);
        assert!(!h.fake.is_streaming());
        let ack = h.send(&start);
        assert_eq!(
            ack,
            [0xFF, 0x04, 0x2F, 0x00, 0x00, 0x01, 0x22, 0x00, 0x00, 0x6D, 0xC3]
        );
        assert!(h.fake.is_streaming());
        // Two seconds of streaming: ~8 ends of cycle, every read at 866.9 MHz.
        let t0 = h.t;
        let frames = h.frames_until(t0 + 2_000_000);
        let eoc = frames
            .iter()
            .filter(|f| f[..] == [0xFF, 0x00, 0x22, 0x04, 0x00, 0x84, 0xE0])
            .count();
        assert!((7..=9).contains(&eoc), "{eoc} ends of cycle");
        let tags: Vec<_> = frames
            .iter()
            .filter_map(|f| {
                match StreamMessage::parse(&Frame::parse(Direction::ModuleToHost, f).unwrap()) {
                    Ok(StreamMessage::Tag(t)) => Some(t.record),
                    _ => None,
                }
            })
            .collect();
        assert!(tags.len() > 250, "{} reads in 2 s", tags.len());
        assert!(tags.iter().all(|r| r.freq_khz == Some(866_900)));
        assert!(tags.iter().all(|r| r.timestamp_ms.unwrap() < 250));
        // Stop: an end of cycle, then the ack, then silence.
        h.t = t0 + 2_000_000;
        h.fake
            .host_bytes(h.t, &Command::StopContinuousRead.to_frame_bytes().unwrap())
            .unwrap();
        let rest = h.frames_until(u64::MAX);
        let n = rest.len();
        assert!(n >= 2);
        assert_eq!(rest[n - 2], [0xFF, 0x00, 0x22, 0x04, 0x00, 0x84, 0xE0]);
        assert_eq!(
            rest[n - 1],
            [0xFF, 0x01, 0x2F, 0x00, 0x00, 0x02, 0x30, 0xE6]
        );
        assert!(!h.fake.is_streaming());
        assert!(h.fake.next_ready_us().is_none());
        // What it says it emitted is what went out.
        let all_tags = tags.len() + rest.iter().filter(|f| f[2] == 0x22 && f.len() > 7).count();
        assert_eq!(h.fake.emitted().len(), all_tags);
    }

    #[test]
    fn split_commands_garbage_and_unknown_opcodes() {
        let mut h = Host::new("forward");
        // Junk, including a short frame with a bad CRC (a long LEN would make any receiver wait
        // for that many bytes: a real module's inter-byte timeout is not modelled).
        let mut bytes = vec![0x00, 0x13, 0xFF, 0x00, 0x07, 0x12, 0x34];
        bytes.extend(Command::GetVersion.to_frame_bytes().unwrap());
        let (a, b) = bytes.split_at(9);
        h.fake.host_bytes(1000, a).unwrap();
        assert!(
            h.fake.next_ready_us().is_none(),
            "no reply to half a command"
        );
        h.fake.host_bytes(1100, b).unwrap();
        assert_eq!(h.frames_until(u64::MAX).len(), 1);
        // A command it does not model: invalid opcode, not silence.
        let reply = h.send(&Command::Other {
            opcode: 0x72,
            data: vec![],
        });
        let f = Frame::parse(Direction::ModuleToHost, &reply).unwrap();
        assert_eq!(f.status(), Some(Status::INVALID_OPCODE));
        // Power outside the M6e's range is refused; inside it is kept.
        let f = h.send(&Command::SetReadPower { cdbm: 4000 });
        assert_ne!(
            Frame::parse(Direction::ModuleToHost, &f).unwrap().status(),
            Some(Status::SUCCESS)
        );
        h.send(&Command::SetReadPower { cdbm: 2500 });
        assert_eq!(
            data(&h.send(&Command::GetReadPower), 0x62),
            vec![0x00, 0x09, 0xC4]
        );
        // A stop while idle is still acknowledged (the daemon's "already streaming?" probe).
        let ack = h.send(&Command::StopContinuousRead);
        assert_eq!(ack, [0xFF, 0x01, 0x2F, 0x00, 0x00, 0x02, 0x30, 0xE6]);
    }

    #[test]
    fn sessions_are_deterministic_and_differ_from_each_other() {
        let run = || {
            let mut h = Host::new("stationary");
            let start = Command::StartContinuousRead(Default::default());
            h.send(&start);
            let a = h.frames_until(h.t + 500_000);
            h.t += 500_000;
            h.fake
                .host_bytes(h.t, &Command::StopContinuousRead.to_frame_bytes().unwrap())
                .unwrap();
            h.frames_until(u64::MAX);
            h.t += 10_000;
            h.send(&start);
            let b = h.frames_until(h.t + 500_000);
            (a, b)
        };
        let (a1, b1) = run();
        let (a2, b2) = run();
        assert_eq!(a1, a2);
        assert_eq!(b1, b2);
        assert_ne!(a1, b1);
    }
}

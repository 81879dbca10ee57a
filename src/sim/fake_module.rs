//! A fake M6e-family module in real time (tokio) for end-to-end tests of the live driver: a
//! real counterpart, not a canned byte stream. It frames every command with the protocol's
//! decoder (a bad CRC is counted and not answered), answers per docs/protocol.md 4 (refusing what a module refuses: power outside its
//! limits, channels outside the region, start without a region, set commands in the
//! bootloader), streams tag frames and end-of-cycle frames in real time only after a start
//! command, and sends the stop acknowledgement only after a stop (after flushing an end of
//! cycle, 5.6). Probe reads follow a trajectory through the paper's model plus noise, quantized
//! as the reader does.
//!
//! It can misbehave ([`FakeOptions`]): start in the bootloader or already streaming, reset mid
//! stream (unsolicited 0x04), go silent, close the line, end cycles with 0x0504/0x0505/0x0503,
//! be a Nano (no phase), run at another baud rate than the host's (over an in-memory line or a
//! pseudo-terminal: [`PtyBaud`]), put garbage on the line between frames.
//!
//! The module's state outlives a connection, as a real module outlives its cable: [`serve`]
//! runs one connection; [`FakeConnector`] hands the driver a new in-memory line per connect
//! and serves it with the same module.
//!
//! [`serve`]: FakeModule::serve

use std::io;
use std::pin::Pin;
use std::sync::atomic::{AtomicU32, Ordering};
use std::sync::{Arc, Mutex};
use std::task::{Context, Poll};
use std::time::Duration;

use tokio::io::{AsyncRead, AsyncReadExt, AsyncWrite, AsyncWriteExt, DuplexStream, ReadBuf};
use tokio::time::Instant;

use crate::mercury::commands::{region, Command, ContinuousRead, PROTOCOL_GEN2};
use crate::mercury::decoder::Decoder;
use crate::mercury::frame::encode_response;
use crate::mercury::responses::{PowerLimits, ResponseData, VersionInfo};
use crate::mercury::status::Status;
use crate::mercury::stream::{EndOfCycle, StreamMessage, StreamedTag};
use crate::mercury::tag::TagRecord;
use crate::mercury::Epc;
use crate::model::{Model, ModelParams};
use crate::reader::{Connect, Port, TransportError};
use crate::sim::fake_field::{
    dwell_channel, garbled, ping_pong_s, strip_preamble, FakeSignal, FakeTag, Signal, SlotPicker,
};
use crate::sim::measure::{quantize_phase_deg, quantize_rssi_dbm};
use crate::sim::rng::{SimRng, Stream};
use crate::sim::trajectory::Trajectory;

/// The module family the fake claims to be.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum FakeModel {
    /// An M6e (model 0x18), 4 ports, 31.5 dBm, reports phase.
    M6e,
    /// An M6e Nano (model 0x30), 1 port, 27 dBm, phase always 0 (docs/protocol.md 6.4).
    Nano,
}

impl FakeModel {
    pub fn version(self) -> VersionInfo {
        let mut v = crate::sim::stream::SIM_VERSION;
        if self == FakeModel::Nano {
            // Nano fw 01.07.01.02 (docs/protocol.md 4.1), Gen2 only.
            v.hardware = [0x30, 0x00, 0x00, 0x02];
            v.firmware = [0x01, 0x07, 0x01, 0x02];
            v.firmware_date = [0x20, 0x16, 0x12, 0x13];
            v.protocols = 0x10;
        }
        v
    }

    pub fn ports(self) -> u8 {
        match self {
            FakeModel::M6e => 4,
            FakeModel::Nano => 1,
        }
    }

    pub fn max_cdbm(self) -> i16 {
        match self {
            FakeModel::M6e => 3150,
            FakeModel::Nano => 2700,
        }
    }
}

/// How the module starts out.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum FakeStart {
    /// Application running, nothing configured (region none).
    Idle,
    /// In the bootloader: only Get Version, Get Current Program and Boot Firmware work.
    Bootloader,
    /// Left streaming by a previous host (region EU3, 1000 ms cycles).
    Streaming,
}

/// What the fake module is and does.
#[derive(Debug, Clone)]
pub struct FakeOptions {
    pub model: FakeModel,
    /// The module's baud rate at power-up.
    pub baud: u32,
    pub start: FakeStart,
    pub probe_epc: Epc,
    /// Probe-target distance over time; t = 0 when the fake was made.
    pub trajectory: Trajectory,
    pub model_params: ModelParams,
    /// Probe reads per second while streaming.
    pub reads_per_s: f64,
    pub sigma_rssi_db: f64,
    pub sigma_phase_deg: f64,
    pub seed: u64,
    /// After this many tag frames (counted over all connections): an unsolicited 0x04 boot
    /// frame, and the module is back to [`FakeStart::Idle`].
    pub reset_after_frames: Option<u64>,
    /// After this many tag frames: nothing more on this connection, no reply to anything.
    pub silent_after_frames: Option<u64>,
    /// How long a silent module stays hung before its watchdog resets it (an unsolicited boot
    /// frame, then idle, on the same line); `None`: until the host closes the line.
    pub silent_for: Option<Duration>,
    /// After this many tag frames: the module closes the line (the host reads EOF); it keeps
    /// streaming, as a module does when its cable goes.
    pub close_after_frames: Option<u64>,
    /// Statuses of the end-of-cycle frames of the first cycles (e.g. 0x0504, 0x0505, 0x0503);
    /// later cycles end with 0x0400.
    pub cycle_statuses: Vec<u16>,
    /// After every this many tag frames: a burst of line noise before the next frame (random
    /// bytes, a tag frame with a broken CRC, a false frame start), see [`garbage`].
    pub garbage_every_frames: Option<u64>,
    /// Keep the instant each tag frame was written ([`FakeLog::write_times`]), to measure the
    /// host's latency from the wire to its output.
    pub record_write_times: bool,
    /// More tags in the field (targets, strays, more probes), sharing the search cycle's read
    /// slots with the first probe in proportion to their rates.
    pub others: Vec<FakeTag>,
    /// How long the module stays on each channel of its hop table, as a hopping reader does;
    /// `None`: the next channel at every read.
    pub dwell: Option<Duration>,
    /// Play the probes' trajectories back and forth for ever instead of holding at their end.
    pub ping_pong: bool,
    /// While the host's baud rate differs from the module's, what the module sends reaches the
    /// host as garbage (as on a UART) instead of not at all.
    pub garbage_at_wrong_baud: bool,
    /// The serial number the module reports (hardware version command 0x10).
    pub serial_number: String,
}

/// The serial number a fake module reports unless told otherwise.
pub const FAKE_SERIAL_NUMBER: &str = "FAKE0000M6E00001";

impl FakeOptions {
    /// An M6e at 115200 baud, idle; the probe holds at `d_m` with 60 reads/s.
    pub fn stationary(probe_epc: Epc, d_m: f64) -> FakeOptions {
        FakeOptions {
            model: FakeModel::M6e,
            baud: 115_200,
            start: FakeStart::Idle,
            probe_epc,
            trajectory: Trajectory::from_knots(vec![(0.0, d_m), (3600.0, d_m)])
                .expect("a valid trajectory"),
            model_params: ModelParams::default(),
            reads_per_s: 60.0,
            sigma_rssi_db: 0.5,
            sigma_phase_deg: 3.0,
            seed: 1,
            reset_after_frames: None,
            silent_after_frames: None,
            silent_for: None,
            close_after_frames: None,
            cycle_statuses: Vec::new(),
            garbage_every_frames: None,
            record_write_times: false,
            others: Vec::new(),
            dwell: None,
            ping_pong: false,
            garbage_at_wrong_baud: false,
            serial_number: FAKE_SERIAL_NUMBER.to_string(),
        }
    }
}

/// What the fake saw and did, shared with the test.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct FakeLog {
    /// Every command it received intact, in order.
    pub commands: Vec<Command>,
    /// Command frames with a bad CRC (not answered).
    pub crc_errors: u64,
    /// Connections served.
    pub serves: u32,
    pub tag_frames: u64,
    pub end_of_cycles: u64,
    pub start_acks: u64,
    /// Stop acknowledgements sent after a stop while streaming.
    pub stop_acks: u64,
    /// Unsolicited boot frames sent.
    pub resets: u64,
    /// Times the host wrote at the wrong baud rate (bytes the module could not read).
    pub garbled_writes: u64,
    /// Bursts of garbage put on the line, and their bytes (`garbage_every_frames`).
    pub garbage_bursts: u64,
    pub garbage_bytes: u64,
    /// Tag frames actually written to the host (not lost to a baud mismatch or silence).
    pub tag_frames_written: u64,
    /// With `record_write_times`: when each written tag frame was written, in order.
    pub write_times: Vec<Instant>,
    /// Commands answered while streaming (wrapped in 0x2F option 0x04, docs/protocol.md 5.5).
    pub wrapped_commands: u64,
    /// Bytes of wake-up preamble ignored.
    pub preamble_bytes: u64,
    /// Tag frames per EPC (hex), every tag of the field.
    pub frames_by_epc: std::collections::BTreeMap<String, u64>,
}

impl FakeLog {
    pub fn count(&self, f: impl Fn(&Command) -> bool) -> usize {
        self.commands.iter().filter(|c| f(c)).count()
    }
}

#[derive(Debug, Clone)]
struct Streaming {
    read: ContinuousRead,
    cycle_start: Instant,
    next_read: u32,
    reads_in_cycle: u32,
}

#[derive(Debug, Clone)]
struct ModuleState {
    bootloader: bool,
    region: u8,
    power_cdbm: i16,
    hop_khz: Vec<u32>,
    antennas: Vec<(u8, u8)>,
    streaming: Option<Streaming>,
}

/// Why [`FakeModule::serve`] returned.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ServeEnd {
    /// The host closed the line.
    HostClosed,
    /// The module closed it (`close_after_frames`).
    ModuleClosed,
    /// Writing failed (the host went away).
    WriteFailed,
}

/// The fake module.
pub struct FakeModule {
    opts: FakeOptions,
    state: ModuleState,
    baud: u32,
    origin: Instant,
    model: Model,
    rng: SimRng,
    log: Arc<Mutex<FakeLog>>,
    cycle_index: usize,
    channel: usize,
    /// A baud rate to switch to once the current reply is out.
    pending_baud: Option<u32>,
    /// Powered up since the last connection: announce it with the boot frame.
    boot_pending: bool,
    garbage_rng: SimRng,
    /// Tag frames in the output buffer not yet written.
    tags_in_out: u64,
    /// Read slots: 0 the first probe, then `opts.others` in order.
    picker: SlotPicker,
    others: Vec<Signal>,
    others_rng: SimRng,
}

fn idle_state() -> ModuleState {
    ModuleState {
        bootloader: false,
        region: region::NONE,
        power_cdbm: 2300,
        hop_khz: Vec::new(),
        antennas: vec![(1, 1)],
        streaming: None,
    }
}

/// Search cycles of a module left streaming.
const LEFT_STREAMING_CYCLE_MS: u16 = 1000;

impl FakeModule {
    pub fn new(opts: FakeOptions) -> FakeModule {
        let now = Instant::now();
        let mut state = idle_state();
        match opts.start {
            FakeStart::Idle => {}
            FakeStart::Bootloader => state.bootloader = true,
            FakeStart::Streaming => {
                state.region = region::EU3;
                state.streaming = Some(Streaming {
                    read: ContinuousRead {
                        cycle_ms: LEFT_STREAMING_CYCLE_MS,
                        ..ContinuousRead::default()
                    },
                    cycle_start: now,
                    next_read: 0,
                    reads_in_cycle: 0,
                });
            }
        }
        let model = Model::new(opts.model_params.clone()).expect("valid model parameters");
        let rng = SimRng::new(opts.seed, Stream::ProbeNoise);
        let garbage_rng = SimRng::new(opts.seed, Stream::Corruption);
        let picker = SlotPicker::new(
            std::iter::once(opts.reads_per_s)
                .chain(opts.others.iter().map(|t| t.reads_per_s))
                .collect(),
        );
        let others = opts.others.iter().map(|t| Signal::new(&t.signal)).collect();
        let others_rng = SimRng::new(opts.seed, Stream::OtherTags);
        let mut f = FakeModule {
            picker,
            others,
            others_rng,
            baud: opts.baud,
            opts,
            state,
            origin: now,
            model,
            rng,
            log: Arc::new(Mutex::new(FakeLog::default())),
            cycle_index: 0,
            channel: 0,
            pending_baud: None,
            boot_pending: false,
            garbage_rng,
            tags_in_out: 0,
        };
        let rate = f.picker.total();
        if let Some(s) = &mut f.state.streaming {
            s.reads_in_cycle = reads_per_cycle(rate, s.read.cycle_ms);
        }
        f
    }

    /// The shared log (clone the `Arc` before moving the reader into a task).
    pub fn log(&self) -> Arc<Mutex<FakeLog>> {
        self.log.clone()
    }

    /// Power off and on (a USB reader unplugged and plugged back): back to [`FakeStart::Idle`]
    /// at its power-up baud rate; the next connection first gets the unsolicited boot frame
    /// (docs/protocol.md 2.4).
    pub fn power_cycle(&mut self) {
        self.state = idle_state();
        self.baud = self.opts.baud;
        self.boot_pending = true;
    }

    /// What a module streaming without a line does: the reads due meanwhile went nowhere.
    /// Its stream goes on from now (a new search cycle), instead of catching up in a burst.
    pub fn skip_lost_time(&mut self) {
        let n = reads_per_cycle(self.picker.total(), self.cycle_ms());
        if let Some(s) = &mut self.state.streaming {
            s.cycle_start = Instant::now();
            s.next_read = 0;
            s.reads_in_cycle = n;
        }
    }

    fn cycle_ms(&self) -> u16 {
        self.state.streaming.as_ref().map_or(0, |s| s.read.cycle_ms)
    }

    /// Whether it is streaming now.
    pub fn is_streaming(&self) -> bool {
        self.state.streaming.is_some()
    }

    /// The module's current baud rate.
    pub fn baud(&self) -> u32 {
        self.baud
    }

    fn log_mut(&self) -> std::sync::MutexGuard<'_, FakeLog> {
        self.log.lock().expect("fake log")
    }

    /// Serves one connection until it ends. `host_baud`: the host side's baud rate, if the
    /// line models one; while it differs from the module's, neither side understands the other.
    pub async fn serve<S: AsyncRead + AsyncWrite + Unpin>(
        &mut self,
        mut io: S,
        host_baud: Option<Arc<dyn HostBaud>>,
    ) -> ServeEnd {
        self.log_mut().serves += 1;
        let mut decoder = Decoder::host_to_module();
        let mut buf = vec![0u8; 1024];
        let mut out = Vec::new();
        let mut silent = false;
        let matched = |b: &Option<Arc<dyn HostBaud>>, mine: u32| {
            b.as_ref().is_none_or(|h| h.host_baud() == Some(mine))
        };
        if std::mem::take(&mut self.boot_pending) {
            // ~200 ms after power-up at 115200 (docs/protocol.md 2.4); the host may already be
            // probing.
            tokio::time::sleep(Duration::from_millis(20)).await;
            let mut boot = Vec::new();
            StreamMessage::Boot(self.opts.model.version())
                .encode(&mut boot)
                .expect("a boot frame fits");
            if matched(&host_baud, self.baud) && io.write_all(&boot).await.is_err() {
                return ServeEnd::WriteFailed;
            }
            self.log_mut().resets += 1;
        }
        let mut silent_until: Option<Instant> = None;
        let end = loop {
            let due = if silent { None } else { self.next_due() };
            tokio::select! {
                () = sleep_until_opt(silent_until), if silent_until.is_some() => {
                    // The watchdog: back with a boot frame, unconfigured.
                    silent_until = None;
                    silent = false;
                    self.reset(&mut out);
                }
                r = io.read(&mut buf) => {
                    let n = match r {
                        Ok(0) | Err(_) => break ServeEnd::HostClosed,
                        Ok(n) => n,
                    };
                    if silent {
                        continue;
                    }
                    if !matched(&host_baud, self.baud) {
                        self.log_mut().garbled_writes += 1;
                        continue;
                    }
                    let bytes = if decoder.pending() == 0 {
                        strip_preamble(&buf[..n])
                    } else {
                        &buf[..n]
                    };
                    self.log_mut().preamble_bytes += (n - bytes.len()) as u64;
                    decoder.feed(bytes);
                    while let Some(f) = decoder.next_frame() {
                        let cmd = Command::parse(&f);
                        self.log_mut().commands.push(cmd.clone());
                        self.answer(&cmd, &mut out);
                    }
                    self.log_mut().crc_errors = decoder.stats().crc_errors;
                }
                () = sleep_until_opt(due), if due.is_some() => {
                    self.stream_event(&mut out);
                }
            }
            // The reply to Set Baud Rate goes out at the old rate (docs/protocol.md 4.3).
            let old_baud = self.baud;
            let pending_baud = self.pending_baud.take();
            let write = !out.is_empty() && matched(&host_baud, old_baud) && !silent;
            if write && (io.write_all(&out).await.is_err() || io.flush().await.is_err()) {
                break ServeEnd::WriteFailed;
            }
            let host_rate = host_baud.as_ref().and_then(|h| h.host_baud());
            if let (false, true, Some(host_rate)) = (
                write || out.is_empty() || silent,
                self.opts.garbage_at_wrong_baud,
                host_rate,
            ) {
                let noise = garbled(&out, old_baud, host_rate, &mut self.garbage_rng);
                if io.write_all(&noise).await.is_err() || io.flush().await.is_err() {
                    break ServeEnd::WriteFailed;
                }
            }
            if write {
                let n = std::mem::take(&mut self.tags_in_out);
                let record = self.opts.record_write_times;
                let mut log = self.log_mut();
                log.tag_frames_written += n;
                if record {
                    let now = Instant::now();
                    log.write_times.extend(std::iter::repeat_n(now, n as usize));
                }
            }
            self.tags_in_out = 0;
            out.clear();
            if let Some(b) = pending_baud {
                self.baud = b;
            }
            let frames = self.log_mut().tag_frames;
            if self.opts.silent_after_frames.is_some_and(|n| frames >= n) && !silent {
                self.opts.silent_after_frames = None;
                silent = true;
                silent_until = self.opts.silent_for.map(|d| Instant::now() + d);
            }
            if self.opts.close_after_frames.is_some_and(|n| frames >= n) {
                self.opts.close_after_frames = None;
                break ServeEnd::ModuleClosed;
            }
        };
        if silent {
            // A hung module comes back after its own watchdog reset.
            self.state = idle_state();
        }
        end
    }

    fn next_due(&self) -> Option<Instant> {
        let s = self.state.streaming.as_ref()?;
        let cycle = Duration::from_millis(u64::from(s.read.cycle_ms));
        Some(if s.next_read < s.reads_in_cycle {
            s.cycle_start + read_offset(s.next_read, s.reads_in_cycle, cycle)
        } else {
            s.cycle_start + cycle
        })
    }

    fn freq_khz(&mut self, at: Instant) -> u32 {
        if let (Some(dwell), false) = (self.opts.dwell, self.state.hop_khz.is_empty()) {
            return dwell_channel(&self.state.hop_khz, dwell, at - self.origin);
        }
        if !self.state.hop_khz.is_empty() {
            self.channel = (self.channel + 1) % self.state.hop_khz.len();
            return self.state.hop_khz[self.channel];
        }
        let name = region::name(self.state.region).unwrap_or("OPEN");
        region::bands_khz(name).map_or(915_000, |b| (b[0].0 + b[0].1) / 2)
    }

    /// The next tag frame or end-of-cycle frame of the stream.
    fn stream_event(&mut self, out: &mut Vec<u8>) {
        let Some(s) = self.state.streaming.clone() else {
            return;
        };
        let cycle = Duration::from_millis(u64::from(s.read.cycle_ms));
        if s.next_read < s.reads_in_cycle {
            let offset = read_offset(s.next_read, s.reads_in_cycle, cycle);
            let at = s.cycle_start + offset;
            let slot = self.picker.next_slot();
            let Some((epc, (tx, rx), rssi, phase, freq_khz)) = self.measure_slot(slot, at) else {
                // That tag's antenna is not in the search list: nothing read in this slot.
                if let Some(st) = &mut self.state.streaming {
                    st.next_read += 1;
                }
                return;
            };
            let phase = if self.opts.model == FakeModel::Nano {
                0
            } else {
                phase
            };
            let record = TagRecord::streamed(
                epc,
                rssi,
                (tx << 4) | (rx & 0x0F),
                freq_khz,
                offset.as_millis() as u32,
                phase,
                0,
            );
            let mut record = record;
            record.tag_crc = crate::sim::stream::gen2_tag_crc(record.pc, &record.epc);
            let tag = StreamedTag {
                option: 0x10,
                search_flags: s.read.search_flags,
                record,
            };
            tag.encode(out).expect("a tag frame fits");
            self.tags_in_out += 1;
            if let Some(st) = &mut self.state.streaming {
                st.next_read += 1;
            }
            let frames = {
                let mut log = self.log_mut();
                log.tag_frames += 1;
                *log.frames_by_epc.entry(epc.to_hex()).or_default() += 1;
                log.tag_frames
            };
            if self
                .opts
                .garbage_every_frames
                .is_some_and(|n| n > 0 && frames % n == 0)
            {
                let at = out.len();
                garbage(&mut self.garbage_rng, &tag, out);
                let mut log = self.log_mut();
                log.garbage_bursts += 1;
                log.garbage_bytes += (out.len() - at) as u64;
            }
            if self.opts.reset_after_frames.is_some_and(|n| frames >= n) {
                self.opts.reset_after_frames = None;
                self.reset(out);
            }
        } else {
            let status = self
                .opts
                .cycle_statuses
                .get(self.cycle_index)
                .copied()
                .unwrap_or(Status::NO_TAGS_FOUND.0);
            self.cycle_index += 1;
            EndOfCycle {
                status: Status(status),
                data: Vec::new(),
            }
            .encode(out)
            .expect("an end-of-cycle frame fits");
            self.log_mut().end_of_cycles += 1;
            let n = reads_per_cycle(self.picker.total(), s.read.cycle_ms);
            if let Some(st) = &mut self.state.streaming {
                st.cycle_start += cycle;
                st.next_read = 0;
                st.reads_in_cycle = n;
            }
        }
    }

    /// The tag of read slot `slot` at `at`: its EPC, TX/RX ports, RSSI, phase and channel;
    /// `None` when its antenna is not in the search list.
    #[allow(clippy::type_complexity)]
    fn measure_slot(&mut self, slot: usize, at: Instant) -> Option<(Epc, (u8, u8), i8, u16, u32)> {
        let t_s = (at - self.origin).as_secs_f64();
        let freq_khz = self.freq_khz(at);
        if slot == 0 {
            let t_s = if self.opts.ping_pong {
                ping_pong_s(t_s, self.opts.trajectory.end_s())
            } else {
                t_s
            };
            let d_m = self.opts.trajectory.distance_at(t_s);
            let p = self.model.predict(d_m, freq_khz);
            let rssi = quantize_rssi_dbm(self.rng.gaussian(p.rssi_dbm, self.opts.sigma_rssi_db));
            let phase = quantize_phase_deg(
                self.rng
                    .gaussian(p.phase_rad, self.opts.sigma_phase_deg.to_radians()),
            );
            let ports = self.state.antennas.first().copied().unwrap_or((1, 1));
            return Some((self.opts.probe_epc, ports, rssi, phase, freq_khz));
        }
        let tag = &self.opts.others[slot - 1];
        let ports = *self.state.antennas.iter().find(|p| p.0 == tag.antenna)?;
        let t_s = match (&tag.signal, self.opts.ping_pong) {
            (FakeSignal::Probe { trajectory, .. }, true) => ping_pong_s(t_s, trajectory.end_s()),
            _ => t_s,
        };
        let noise = (self.opts.sigma_rssi_db, self.opts.sigma_phase_deg);
        let (rssi, phase) =
            self.others[slot - 1].measure(&tag.epc, t_s, freq_khz, noise, &mut self.others_rng);
        Some((tag.epc, ports, rssi, phase, freq_khz))
    }

    /// A reset: the unsolicited boot frame, then an unconfigured application.
    fn reset(&mut self, out: &mut Vec<u8>) {
        self.state = idle_state();
        StreamMessage::Boot(self.opts.model.version())
            .encode(out)
            .expect("a boot frame fits");
        self.log_mut().resets += 1;
    }

    fn answer(&mut self, cmd: &Command, out: &mut Vec<u8>) {
        let version = self.opts.model.version();
        if self.state.streaming.is_some() {
            // Firmware that takes commands while streaming takes them wrapped in 0x2F option
            // 0x04 and answers in the same wrapper (docs/protocol.md 5.5); anything else but the
            // stop goes unanswered, as on older firmware.
            if let Some(inner) = wrapped_command(cmd) {
                if accepts_commands_while_streaming(&version) {
                    self.answer_wrapped(&inner, out);
                }
                return;
            }
            if let Command::StopContinuousRead = cmd {
                // Flush: an end of cycle, then the acknowledgement (docs/protocol.md 5.6).
                StreamMessage::end_of_cycle()
                    .encode(out)
                    .expect("end of cycle fits");
                StreamMessage::stop_ack()
                    .encode(out)
                    .expect("stop ack fits");
                self.state.streaming = None;
                let mut log = self.log_mut();
                log.end_of_cycles += 1;
                log.stop_acks += 1;
            }
            return;
        }
        self.answer_command(cmd, out);
    }

    /// The reply to a command wrapped in 0x2F option 0x04 while streaming: the inner reply's
    /// status, then `04`, the inner opcode and its data. Starting, stopping or changing the
    /// baud rate that way is refused.
    fn answer_wrapped(&mut self, inner: &Command, out: &mut Vec<u8>) {
        self.log_mut().wrapped_commands += 1;
        let (status, data) = if matches!(
            inner,
            Command::StartContinuousRead(_)
                | Command::StopContinuousRead
                | Command::SetBaudRate { .. }
                | Command::BootFirmware
        ) {
            (0x0105, Vec::new())
        } else {
            let mut reply = Vec::new();
            self.answer_command(inner, &mut reply);
            let mut d = Decoder::module_to_host();
            d.feed(&reply);
            match d.next_frame() {
                Some(f) => (f.status().map_or(0, |s| s.0), f.data().to_vec()),
                None => (Status::INVALID_OPCODE.0, Vec::new()),
            }
        };
        let mut wrapped = vec![WRAPPED_COMMAND, inner.opcode()];
        wrapped.extend_from_slice(&data);
        encode_response(0x2F, status, &wrapped, out).expect("a wrapped reply fits");
    }

    /// A command outside streaming (or wrapped while streaming).
    fn answer_command(&mut self, cmd: &Command, out: &mut Vec<u8>) {
        let opcode = cmd.opcode();
        let reply = |out: &mut Vec<u8>, status: u16, data: &[u8]| {
            encode_response(opcode, status, data, out).expect("a reply fits");
        };
        let version = self.opts.model.version();
        let mut vdata = Vec::new();
        version.encode_data(&mut vdata);
        let bootloader_ok = matches!(
            cmd,
            Command::GetVersion | Command::GetCurrentProgram | Command::BootFirmware
        ) || matches!(
            cmd,
            Command::Other {
                opcode: HARDWARE_VERSION,
                ..
            }
        );
        if self.state.bootloader && !bootloader_ok {
            reply(out, Status::INVALID_OPCODE.0, &[]);
            return;
        }
        match cmd {
            Command::GetRegion => reply(out, 0, &[self.state.region]),
            Command::GetProtocol => reply(out, 0, &PROTOCOL_GEN2.to_be_bytes()),
            Command::GetReadPower => {
                let mut d = vec![0x00];
                d.extend_from_slice(&self.state.power_cdbm.to_be_bytes());
                reply(out, 0, &d);
            }
            Command::GetFrequencyHopTable => {
                let d: Vec<u8> = self
                    .state
                    .hop_khz
                    .iter()
                    .flat_map(|f| f.to_be_bytes())
                    .collect();
                reply(out, 0, &d);
            }
            Command::GetAntennaPort { option: 0x00 } => {
                let (tx, rx) = self.state.antennas.first().copied().unwrap_or((1, 1));
                reply(out, 0, &[tx, rx]);
            }
            // Antenna detection: every port of the model has an antenna.
            Command::GetAntennaPort { option: 0x05 } => {
                let mut d = Vec::new();
                crate::mercury::responses::AntennaDetection {
                    ports: (1..=self.opts.model.ports()).map(|p| (p, true)).collect(),
                }
                .encode_data(&mut d);
                reply(out, 0, &d);
            }
            Command::Other {
                opcode: HARDWARE_VERSION,
                data,
            } if data.as_slice() == [0x00, 0x40] => {
                let serial = self.opts.serial_number.as_bytes();
                let mut d = vec![0x00, 0x40, 0x40, serial.len() as u8];
                d.extend_from_slice(serial);
                reply(out, 0, &d);
            }
            Command::GetVersion => reply(out, 0, &vdata),
            Command::GetCurrentProgram => {
                reply(out, 0, &[if self.state.bootloader { 0x51 } else { 0x52 }])
            }
            Command::BootFirmware => {
                self.state.bootloader = false;
                reply(out, 0, &vdata);
            }
            Command::SetBaudRate { baud } => {
                if crate::config::BAUD_RATES.contains(baud) {
                    reply(out, 0, &[]);
                    self.pending_baud = Some(*baud);
                } else {
                    reply(out, 0x010A, &[]);
                }
            }
            Command::SetRegion { region: r } => {
                if *r != region::NONE && region::name(*r).is_some() {
                    self.state.region = *r;
                    self.state.hop_khz.clear();
                    reply(out, 0, &[]);
                } else {
                    reply(out, 0x010B, &[]);
                }
            }
            Command::SetProtocol { protocol } => reply(
                out,
                if *protocol == PROTOCOL_GEN2 {
                    0
                } else {
                    0x0402
                },
                &[],
            ),
            Command::SetAntennaSearchList { ports } => {
                let n = self.opts.model.ports();
                if ports
                    .iter()
                    .all(|&(t, r)| (1..=n).contains(&t) && (1..=n).contains(&r))
                {
                    self.state.antennas = ports.clone();
                    reply(out, 0, &[]);
                } else {
                    reply(out, 0x0507, &[]);
                }
            }
            Command::SetReadPower { cdbm } => {
                if *cdbm > self.opts.model.max_cdbm() {
                    reply(out, 0x0103, &[]);
                } else if *cdbm < 0 {
                    reply(out, 0x0106, &[]);
                } else {
                    self.state.power_cdbm = *cdbm;
                    reply(out, 0, &[]);
                }
            }
            Command::GetReadPowerLimits => {
                let mut d = Vec::new();
                PowerLimits {
                    set_cdbm: self.state.power_cdbm,
                    max_cdbm: self.opts.model.max_cdbm(),
                    min_cdbm: 0,
                }
                .encode_data(&mut d);
                reply(out, 0, &d);
            }
            Command::SetFrequencyHopTable { freqs_khz } => {
                let name = region::name(self.state.region).unwrap_or("NONE");
                let inside = |f: u32| region::check_channel(name, f).is_ok();
                if self.state.region == region::NONE {
                    reply(out, 0x0105, &[]);
                } else if freqs_khz.iter().all(|&f| inside(f)) {
                    self.state.hop_khz = freqs_khz.clone();
                    reply(out, 0, &[]);
                } else {
                    reply(out, 0x0104, &[]);
                }
            }
            Command::SetReaderConfig { .. } | Command::SetProtocolParam { .. } => {
                reply(out, 0, &[])
            }
            Command::StartContinuousRead(read) => {
                if self.state.region == region::NONE {
                    reply(out, Status::AFE_NOT_ON.0, &[]);
                    return;
                }
                StreamMessage::start_ack()
                    .encode(out)
                    .expect("start ack fits");
                self.state.streaming = Some(Streaming {
                    read: *read,
                    cycle_start: Instant::now(),
                    next_read: 0,
                    reads_in_cycle: reads_per_cycle(self.picker.total(), read.cycle_ms),
                });
                self.log_mut().start_acks += 1;
            }
            Command::StopContinuousRead => {
                // Not streaming: nothing to stop; the module echoes the option.
                StreamMessage::stop_ack()
                    .encode(out)
                    .expect("stop ack fits");
            }
            _ => reply(out, Status::INVALID_OPCODE.0, &[]),
        }
    }
}

/// Hardware version / serial number (docs/protocol.md 4.14).
const HARDWARE_VERSION: u8 = 0x10;
/// The 0x2F option of a command wrapped while streaming (docs/protocol.md 5.5).
const WRAPPED_COMMAND: u8 = 0x04;

/// The command inside `2F 00 00 04 <inner LEN> <inner opcode> <inner data>`.
fn wrapped_command(cmd: &Command) -> Option<Command> {
    let Command::Other { opcode: 0x2F, data } = cmd else {
        return None;
    };
    match data.as_slice() {
        [0x00, 0x00, WRAPPED_COMMAND, len, op, inner @ ..] if usize::from(*len) == inner.len() => {
            Some(Command::from_parts(*op, inner))
        }
        _ => None,
    }
}

/// Whether this firmware answers commands wrapped while streaming: M6e from 01.21.01.19,
/// Micro from 01.09.00.14, Nano from 01.07.00.0E (docs/protocol.md 9).
pub fn accepts_commands_while_streaming(v: &VersionInfo) -> bool {
    use crate::mercury::responses::Model;
    let since = match v.model() {
        Model::M6e | Model::M6eI => [0x01, 0x21, 0x01, 0x19],
        Model::M6eMicro => [0x01, 0x09, 0x00, 0x14],
        Model::M6eNano => [0x01, 0x07, 0x00, 0x0E],
        _ => return false,
    };
    v.firmware >= since
}

fn reads_per_cycle(reads_per_s: f64, cycle_ms: u16) -> u32 {
    (reads_per_s * f64::from(cycle_ms) / 1000.0)
        .round()
        .max(0.0) as u32
}

/// Reads spread evenly over the first 95 % of the cycle.
fn read_offset(i: u32, n: u32, cycle: Duration) -> Duration {
    cycle.mul_f64(0.95 * (f64::from(i) + 0.5) / f64::from(n.max(1)))
}

async fn sleep_until_opt(due: Option<Instant>) {
    match due {
        Some(t) => tokio::time::sleep_until(t).await,
        None => std::future::pending().await,
    }
}

/// A burst of line noise as a flaky cable or a module glitch makes: random bytes, then a copy
/// of `tag`'s frame with its CRC broken, then a frame start (0xFF and a length) that the next
/// real frame's bytes do not complete. A decoder must skip all of it and lose no real frame.
pub fn garbage(rng: &mut SimRng, tag: &StreamedTag, out: &mut Vec<u8>) {
    let n = 3 + (rng.next_u64() % 20) as usize;
    for _ in 0..n {
        out.push((rng.next_u64() & 0xFF) as u8);
    }
    let mut frame = Vec::new();
    tag.encode(&mut frame).expect("a tag frame fits");
    let last = frame.len() - 1;
    frame[last] ^= 0x5A;
    out.extend_from_slice(&frame);
    out.extend_from_slice(&[0xFF, 0x30, 0x22, 0x00]);
}

/// The host side's baud rate as the fake module sees it: `None` when it cannot tell.
pub trait HostBaud: Send + Sync {
    fn host_baud(&self) -> Option<u32>;
}

impl HostBaud for AtomicU32 {
    fn host_baud(&self) -> Option<u32> {
        Some(self.load(Ordering::SeqCst))
    }
}

/// The baud rate the host set on a pseudo-terminal, read from its master side (on Linux the
/// master's termios requests act on the slave's settings; serialport sets arbitrary rates with
/// `TCSETS2`, so they are read back with `TCGETS2`).
#[derive(Debug, Clone, Copy)]
pub struct PtyBaud(pub std::os::fd::RawFd);

impl HostBaud for PtyBaud {
    fn host_baud(&self) -> Option<u32> {
        // SAFETY: TCGETS2 fills a termios2 for a terminal descriptor; a bad descriptor fails.
        let mut t: libc::termios2 = unsafe { std::mem::zeroed() };
        let r = unsafe { libc::ioctl(self.0, libc::TCGETS2, &mut t) };
        (r == 0).then_some(t.c_ospeed)
    }
}

/// The host's end of an in-memory line with a baud rate the fake module can compare with its
/// own (what a UART at the wrong rate does: nothing understood either way).
#[derive(Debug)]
pub struct SimPort {
    io: DuplexStream,
    baud: Arc<AtomicU32>,
}

impl AsyncRead for SimPort {
    fn poll_read(
        mut self: Pin<&mut Self>,
        cx: &mut Context<'_>,
        buf: &mut ReadBuf<'_>,
    ) -> Poll<io::Result<()>> {
        Pin::new(&mut self.io).poll_read(cx, buf)
    }
}

impl AsyncWrite for SimPort {
    fn poll_write(
        mut self: Pin<&mut Self>,
        cx: &mut Context<'_>,
        buf: &[u8],
    ) -> Poll<io::Result<usize>> {
        Pin::new(&mut self.io).poll_write(cx, buf)
    }

    fn poll_flush(mut self: Pin<&mut Self>, cx: &mut Context<'_>) -> Poll<io::Result<()>> {
        Pin::new(&mut self.io).poll_flush(cx)
    }

    fn poll_shutdown(mut self: Pin<&mut Self>, cx: &mut Context<'_>) -> Poll<io::Result<()>> {
        Pin::new(&mut self.io).poll_shutdown(cx)
    }
}

impl Port for SimPort {
    fn set_baud(&mut self, baud: u32) -> io::Result<()> {
        self.baud.store(baud, Ordering::SeqCst);
        Ok(())
    }
}

/// Connects the driver to one fake module over a fresh in-memory line per connect; the module
/// serves each line in a task of its own. Must be used inside a tokio runtime.
pub struct FakeConnector {
    reader: Arc<tokio::sync::Mutex<FakeModule>>,
    log: Arc<Mutex<FakeLog>>,
    /// The baud rate the host opens the port at.
    pub open_baud: u32,
    pub path: String,
}

impl FakeConnector {
    pub fn new(reader: FakeModule, open_baud: u32) -> FakeConnector {
        FakeConnector {
            log: reader.log(),
            reader: Arc::new(tokio::sync::Mutex::new(reader)),
            open_baud,
            path: "fake:m6e".into(),
        }
    }

    pub fn log(&self) -> Arc<Mutex<FakeLog>> {
        self.log.clone()
    }

    pub fn reader(&self) -> Arc<tokio::sync::Mutex<FakeModule>> {
        self.reader.clone()
    }
}

impl Connect for FakeConnector {
    type Port = SimPort;

    fn path(&self) -> String {
        self.path.clone()
    }

    async fn connect(&mut self) -> Result<SimPort, TransportError> {
        let (host, module) = tokio::io::duplex(64 * 1024);
        let baud = Arc::new(AtomicU32::new(self.open_baud));
        let reader = self.reader.clone();
        let line_baud = baud.clone();
        tokio::spawn(async move {
            let mut r = reader.lock().await;
            r.serve(module, Some(line_baud as Arc<dyn HostBaud>)).await
        });
        Ok(SimPort { io: host, baud })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mercury::frame::{Direction, Frame};

    /// Module -> host frames in `bytes`.
    fn frames(bytes: &[u8]) -> Vec<(u8, u16, Vec<u8>)> {
        let mut d = Decoder::module_to_host();
        d.feed(bytes);
        let mut v = Vec::new();
        while let Some(f) = d.next_frame() {
            v.push((f.opcode(), f.status().unwrap().0, f.data().to_vec()));
        }
        v
    }

    async fn exchange(host: &mut DuplexStream, cmd: &[u8], wait_ms: u64) -> Vec<u8> {
        host.write_all(cmd).await.unwrap();
        let mut got = Vec::new();
        let mut buf = [0u8; 4096];
        let deadline = Instant::now() + Duration::from_millis(wait_ms);
        while let Ok(Ok(n)) = tokio::time::timeout_at(deadline, host.read(&mut buf)).await {
            if n == 0 {
                break;
            }
            got.extend_from_slice(&buf[..n]);
        }
        got
    }

    fn frame_of(cmd: &Command) -> Vec<u8> {
        cmd.to_frame_bytes().unwrap()
    }

    #[tokio::test]
    async fn checks_crc_streams_only_after_start_and_acks_only_a_stop() {
        let epc: Epc = "E28011700000020A0B0C0D01".parse().unwrap();
        let mut fake = FakeModule::new(FakeOptions::stationary(epc, 0.1));
        let log = fake.log();
        let (mut host, module) = tokio::io::duplex(64 * 1024);
        let task = tokio::spawn(async move { fake.serve(module, None).await });

        // A flipped CRC bit: counted, not answered.
        let mut bad = frame_of(&Command::GetVersion);
        bad[4] ^= 0x01;
        assert!(exchange(&mut host, &bad, 100).await.is_empty());
        assert_eq!(log.lock().unwrap().crc_errors, 1);
        let got = frames(&exchange(&mut host, &frame_of(&Command::GetVersion), 100).await);
        assert_eq!(got.len(), 1);
        assert_eq!((got[0].0, got[0].1), (0x03, 0));
        assert_eq!(
            VersionInfo::parse(&got[0].2).unwrap(),
            FakeModel::M6e.version()
        );

        // Idle: nothing streams; a start without a region is refused (AFE not on).
        let start = frame_of(&Command::StartContinuousRead(ContinuousRead {
            cycle_ms: 100,
            ..ContinuousRead::default()
        }));
        let got = frames(&exchange(&mut host, &start, 300).await);
        assert_eq!(got, vec![(0x2F, 0x0405, vec![])]);
        let region = Command::SetRegion {
            region: region::EU3,
        };
        assert_eq!(
            frames(&exchange(&mut host, &frame_of(&region), 50).await),
            vec![(0x97, 0, vec![])]
        );
        // A channel outside EU3 and a power beyond the M6e's 31.5 dBm are refused.
        let hop = Command::SetFrequencyHopTable {
            freqs_khz: vec![915_000],
        };
        assert_eq!(
            frames(&exchange(&mut host, &frame_of(&hop), 50).await)[0].1,
            0x0104
        );
        let power = Command::SetReadPower { cdbm: 3200 };
        assert_eq!(
            frames(&exchange(&mut host, &frame_of(&power), 50).await)[0].1,
            0x0103
        );

        // Started: the ack, then tag frames and one end of cycle per 100 ms.
        let got = frames(&exchange(&mut host, &start, 350).await);
        assert_eq!(got[0], (0x2F, 0, vec![0x01, 0x22, 0x00, 0x00]));
        let tags = got.iter().filter(|f| f.0 == 0x22 && f.1 == 0).count();
        let cycles = got.iter().filter(|f| f.0 == 0x22 && f.1 == 0x0400).count();
        assert!(
            tags >= 12 && (2..=4).contains(&cycles),
            "{tags} tags, {cycles} cycles"
        );
        assert_eq!(log.lock().unwrap().stop_acks, 0);
        // Stop: a flushed end of cycle, then the acknowledgement, then silence.
        let got = frames(&exchange(&mut host, &frame_of(&Command::StopContinuousRead), 250).await);
        let n = got.len();
        assert_eq!(got[n - 1], (0x2F, 0, vec![0x02]));
        assert_eq!(got[n - 2], (0x22, 0x0400, vec![]));
        assert_eq!(log.lock().unwrap().stop_acks, 1);
        drop(host);
        assert_eq!(task.await.unwrap(), ServeEnd::HostClosed);
        let f = Frame::parse(Direction::HostToModule, &start).unwrap();
        assert_eq!(log.lock().unwrap().count(|c| *c == Command::parse(&f)), 2);
    }

    #[tokio::test]
    async fn every_tag_of_the_field_dwelling_and_commands_wrapped_while_streaming() {
        use crate::sim::fake_field::{FakeSignal, FakeTag};
        let epc = |h: &str| h.parse::<Epc>().unwrap();
        let mut o = FakeOptions::stationary(epc("E28011700000020A0B0C0D01"), 0.1);
        o.reads_per_s = 100.0;
        o.dwell = Some(Duration::from_millis(100));
        let steady = FakeSignal::Steady { rssi_dbm: -60.0 };
        o.others = vec![
            FakeTag {
                epc: epc("E28011700000020A0B0C0D02"),
                antenna: 1,
                reads_per_s: 50.0,
                signal: steady.clone(),
            },
            // On a port the host does not search: never read.
            FakeTag {
                epc: epc("E2801170000002FF00000011"),
                antenna: 2,
                reads_per_s: 50.0,
                signal: steady,
            },
        ];
        let mut fake = FakeModule::new(o);
        let log = fake.log();
        let (mut host, module) = tokio::io::duplex(64 * 1024);
        tokio::spawn(async move { fake.serve(module, None).await });
        let setup = [
            Command::SetRegion {
                region: region::EU3,
            },
            Command::SetFrequencyHopTable {
                freqs_khz: vec![865_700, 866_300],
            },
        ];
        for c in &setup {
            assert_eq!(frames(&exchange(&mut host, &frame_of(c), 50).await)[0].1, 0);
        }
        // A preamble first, as the API sends to a module that may sleep: ignored.
        let mut start = vec![0xFF; 16];
        start.extend(frame_of(&Command::StartContinuousRead(ContinuousRead {
            cycle_ms: 100,
            ..ContinuousRead::default()
        })));
        let bytes = exchange(&mut host, &start, 450).await;
        let mut d = Decoder::module_to_host();
        d.feed(&bytes);
        let mut tags = Vec::new();
        while let Some(f) = d.next_frame() {
            if let Ok(StreamMessage::Tag(t)) = StreamMessage::parse(&f) {
                tags.push(t.record);
            }
        }
        let of = |h: &str| tags.iter().filter(|t| t.epc == epc(h)).count() as f64;
        let (probe, target) = (
            of("E28011700000020A0B0C0D01"),
            of("E28011700000020A0B0C0D02"),
        );
        assert!(
            probe > 20.0 && (probe / target - 2.0).abs() < 0.3,
            "{probe} {target}"
        );
        assert_eq!(of("E2801170000002FF00000011"), 0.0);
        // 100 ms on each channel: the channel changes between runs of reads, not at each.
        let changes = tags
            .windows(2)
            .filter(|w| w[0].freq_khz != w[1].freq_khz)
            .count();
        assert!(
            (2..=6).contains(&changes),
            "{changes} channel changes in {}",
            tags.len()
        );
        assert_eq!(log.lock().unwrap().preamble_bytes, 16);

        // While streaming: a plain Get Version goes unanswered, a wrapped one is answered in
        // the wrapper.
        let plain = frames(&exchange(&mut host, &frame_of(&Command::GetVersion), 120).await);
        assert!(plain.iter().all(|f| f.0 == 0x22), "{plain:?}");
        let wrapped = Command::Other {
            opcode: 0x2F,
            data: vec![0x00, 0x00, 0x04, 0x00, 0x03],
        };
        let got = frames(&exchange(&mut host, &frame_of(&wrapped), 120).await);
        let reply = got.iter().find(|f| f.0 == 0x2F).expect("a wrapped reply");
        assert_eq!((reply.1, &reply.2[..2]), (0, &[0x04, 0x03][..]));
        assert_eq!(
            VersionInfo::parse(&reply.2[2..]).unwrap(),
            FakeModel::M6e.version()
        );
        let log = log.lock().unwrap();
        assert_eq!((log.wrapped_commands, log.frames_by_epc.len()), (1, 2));
    }

    #[tokio::test]
    async fn the_bootloader_refuses_set_commands_until_booted() {
        let epc: Epc = "E28011700000020A0B0C0D01".parse().unwrap();
        let mut o = FakeOptions::stationary(epc, 0.1);
        o.start = FakeStart::Bootloader;
        let mut fake = FakeModule::new(o);
        let (mut host, module) = tokio::io::duplex(64 * 1024);
        tokio::spawn(async move { fake.serve(module, None).await });
        let region = frame_of(&Command::SetRegion {
            region: region::EU3,
        });
        let program = frame_of(&Command::GetCurrentProgram);
        assert_eq!(
            frames(&exchange(&mut host, &program, 50).await)[0].2,
            [0x51]
        );
        assert_eq!(frames(&exchange(&mut host, &region, 50).await)[0].1, 0x0101);
        let booted = frames(&exchange(&mut host, &frame_of(&Command::BootFirmware), 50).await);
        assert_eq!((booted[0].0, booted[0].1), (0x04, 0));
        assert_eq!(
            frames(&exchange(&mut host, &program, 50).await)[0].2,
            [0x52]
        );
        assert_eq!(frames(&exchange(&mut host, &region, 50).await)[0].1, 0);
    }
}

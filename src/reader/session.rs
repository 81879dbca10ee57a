//! One connection's command/response exchange: frames written through the [`Tap`], replies
//! framed by a module -> host [`Decoder`] of its own, timeouts per command, and the reads-stage
//! events forwarded to the daemon as they complete.
//!
//! The API's rules for a reply (mercury.md 2.2, 2.4): the expected opcode is the reply; an
//! opcode 0x04 frame instead means the module was reset; 0x22 / 0x2F / 0x9D frames instead mean
//! it is streaming. Anything else is a late reply to an earlier command and is skipped.

use std::pin::Pin;
use std::time::Duration;

use tokio::io::{AsyncReadExt, AsyncWriteExt};
use tokio::time::{Instant, Sleep};

use super::error::{ReaderError, TransportError};
use super::link::{wait_readable, Port, Tap};
use super::{EventSink, ReaderEvent};
use crate::mercury::commands::{Command, CONTINUOUS_STOP};
use crate::mercury::decoder::Decoder;
use crate::mercury::frame::OwnedFrame;
use crate::mercury::opcode as op;
use crate::mercury::status::Status;

/// Bytes asked of one read(): more than a UART delivers between two polls.
const READ_BUF_BYTES: usize = 4096;

/// A frame whose remaining bytes do not come within this long was a false start (line noise:
/// 0xFF and a length). A longest frame takes 22 ms at 115200 baud, and a module sends a frame
/// in one go. Past the gap, the bytes behind it are looked at: a boot frame there, after which
/// a reset module sends nothing, must not wait for bytes that never come.
pub const FRAME_GAP: Duration = Duration::from_millis(50);

/// A short name of a command for messages: `Get Version (0x03)`.
pub fn command_name(cmd: &Command) -> String {
    let name = match cmd {
        Command::GetVersion => "Get Version",
        Command::GetCurrentProgram => "Get Current Program",
        Command::BootFirmware => "Boot Firmware",
        Command::SetBaudRate { .. } => "Set Baud Rate",
        Command::SetRegion { .. } => "Set Region",
        Command::SetProtocol { .. } => "Set Tag Protocol",
        Command::SetAntennaSearchList { .. } | Command::SetAntennaPort { .. } => "Set Antenna",
        Command::SetReadPower { .. } => "Set Read Power",
        Command::GetReadPowerLimits | Command::GetReadPower => "Get Read Power",
        Command::SetFrequencyHopTable { .. } => "Set Hop Table",
        Command::SetReaderConfig { .. } => "Set Reader Configuration",
        Command::SetProtocolParam { .. } => "Set Gen2 Parameter",
        Command::StartContinuousRead(_) => "Start Continuous Reading",
        Command::StopContinuousRead => "Stop Continuous Reading",
        _ => "command",
    };
    format!("{name} (0x{:02X})", cmd.opcode())
}

/// Whether a module -> host frame is the stop acknowledgement (mercury.md 5.6: 0x2F with
/// data[0] = 0x02, or 0x2F with status 0x0100).
pub fn is_stop_ack(frame: &OwnedFrame) -> bool {
    let f = frame.frame();
    f.opcode() == op::MULTI_PROTOCOL_TAG_OP
        && (f.data().first() == Some(&CONTINUOUS_STOP)
            || f.status() == Some(Status::WRONG_DATA_LENGTH))
}

/// One read(): EOF and I/O errors (EIO when a USB adapter goes away) are transport errors.
/// Cancel-safe: the bytes are handled after the only await.
async fn read_chunk<P: Port>(
    port: &mut P,
    buf: &mut [u8],
    tap: &mut Tap,
    decoder: &mut Decoder,
) -> Result<(), ReaderError> {
    let n = port
        .read(buf)
        .await
        .map_err(|source| TransportError::Io { op: "read", source })?;
    if n == 0 {
        return Err(TransportError::Eof.into());
    }
    let bytes = &buf[..n];
    tap.on_read(bytes);
    decoder.feed(bytes);
    Ok(())
}

/// How a wait of [`Session::next_frame_in_place`] ended.
#[derive(Debug)]
pub enum InPlace {
    Frame(OwnedFrame),
    /// The deadline passed with no complete frame.
    Silence,
    /// Time to hand the thread back to the runtime; no frame yet.
    Yield,
}

/// One open connection to the module.
pub struct Session<'a, P: Port> {
    port: P,
    tap: &'a mut Tap,
    out: &'a mut dyn EventSink,
    decoder: Decoder,
    buf: Box<[u8]>,
    last_frame_at: Instant,
    /// One timer for every wait of this session (a reply, the silence, a frame's gap), set
    /// again only when a wait must end before the time it is set for (`armed`): while
    /// streaming, the silence deadline moves with every frame, and a timer made and dropped
    /// per read cost the read path more than decoding it (issue 6).
    timer: Pin<Box<Sleep>>,
    armed: Instant,
    /// Reading in place: when the incomplete frame in the decoder is given up (FRAME_GAP after
    /// the read that brought its last byte).
    gap_until: Option<Instant>,
    /// A start command went out on this connection (a shutdown then sends a stop).
    pub(crate) start_sent: bool,
    /// Reading in place: how often to call the sink's `between_reads` after a tag read.
    keep_warm: Option<Duration>,
    /// A tag read went to the sink since `between_reads` last returned false.
    warm: bool,
    /// Reading in place: prefetch before each read of the port.
    prefetch: bool,
}

impl<'a, P: Port> Session<'a, P> {
    pub fn new(port: P, tap: &'a mut Tap, out: &'a mut dyn EventSink) -> Self {
        // Far enough for any wait; the first wait sets it.
        let armed = Instant::now() + Duration::from_secs(24 * 3600);
        Session {
            timer: Box::pin(tokio::time::sleep_until(armed)),
            armed,
            port,
            tap,
            out,
            decoder: Decoder::module_to_host(),
            buf: vec![0; READ_BUF_BYTES].into_boxed_slice(),
            last_frame_at: Instant::now(),
            gap_until: None,
            start_sent: false,
            keep_warm: None,
            warm: false,
            prefetch: false,
        }
    }

    /// See [`crate::reader::DriverOptions::prefetch`].
    pub fn set_prefetch(&mut self, on: bool) {
        self.prefetch = on;
    }

    /// Asks for what reading and framing the next chunk touches here: the read buffer's head,
    /// this session's decoder, the tap's reads stage; then the sink's share.
    fn prefetch(&mut self) {
        crate::prefetch::value(self);
        crate::prefetch::first(&self.buf, 2 * crate::mercury::frame::MAX_FRAME_BYTES);
        self.tap.prefetch();
        self.decoder.prefetch();
        self.out.before_read();
    }

    /// The functions a tag read's bytes run through in this session, from the port becoming
    /// readable to the sink ([`crate::prefetch::HotCode`]; the reads stage's are
    /// [`crate::reads::ReadPipeline::hot_functions`]).
    pub fn hot_functions(out: &mut Vec<usize>) {
        type NextInPlace<S> = fn(&mut S, Instant, Instant) -> Result<InPlace, ReaderError>;
        out.extend([
            Self::next_frame_in_place as NextInPlace<Self> as usize,
            Self::forward_events as fn(&mut Self) as usize,
            Tap::on_read as fn(&mut Tap, &[u8]) -> u64 as usize,
        ]);
    }

    /// See [`crate::reader::DriverOptions::keep_warm`].
    pub fn set_keep_warm(&mut self, every: Option<Duration>) {
        self.keep_warm = every.filter(|d| !d.is_zero());
    }

    pub fn port_mut(&mut self) -> &mut P {
        &mut self.port
    }

    pub fn tap(&self) -> &Tap {
        self.tap
    }

    /// When the last complete frame arrived.
    pub fn last_frame_at(&self) -> Instant {
        self.last_frame_at
    }

    /// Writes one command frame (recorded and fed to the reads stage first).
    pub async fn send(&mut self, cmd: &Command) -> Result<(), ReaderError> {
        let bytes = cmd
            .to_frame_bytes()
            .map_err(|e| ReaderError::Refused(format!("{}: {e}", command_name(cmd))))?;
        if matches!(cmd, Command::StartContinuousRead(_)) {
            self.start_sent = true;
        }
        self.tap.on_write(&bytes);
        let io = |source| TransportError::Io {
            op: "write",
            source,
        };
        self.port.write_all(&bytes).await.map_err(io)?;
        self.port.flush().await.map_err(io)?;
        Ok(())
    }

    /// The next complete frame, or `None` when `deadline` passes first. Cancel-safe.
    ///
    /// Only this session's framing gives up an incomplete frame after [`FRAME_GAP`]; the reads
    /// stage (the tap) sees the same bytes as a replay of the recording does.
    pub async fn next_frame(
        &mut self,
        deadline: Instant,
    ) -> Result<Option<OwnedFrame>, ReaderError> {
        loop {
            if let Some(f) = self.decoder.next_frame() {
                self.last_frame_at = Instant::now();
                return Ok(Some(f.to_owned_frame()));
            }
            let gap = (self.decoder.pending() > 0).then(|| Instant::now() + FRAME_GAP);
            let until = gap.map_or(deadline, |g| g.min(deadline));
            if self.armed > until {
                self.arm(until);
            }
            let Session {
                port,
                tap,
                decoder,
                buf,
                timer,
                ..
            } = self;
            tokio::select! {
                biased;
                r = read_chunk(port, buf, tap, decoder) => r?,
                () = timer.as_mut() => {
                    if Instant::now() < until {
                        // Set for an earlier wait: this one goes on.
                        self.arm(until);
                    } else if gap.is_some_and(|g| g <= deadline) {
                        self.decoder.finish();
                    } else {
                        return Ok(None);
                    }
                }
            }
        }
    }

    /// Whether [`Session::next_frame_in_place`] can read this port.
    pub fn can_read_in_place(&self) -> bool {
        self.port.poll_fd().is_some()
    }

    /// [`Session::next_frame`] outside the runtime: waits in poll(2) on the port's own
    /// descriptor and reads it there, so that a frame goes from the kernel to the sink with no
    /// event loop in between (issue 6: from `epoll_wait` returning to the frame's `read`, tokio's
    /// wake-up and dispatch took 12 of a read's 66 µs at p50, 59 at p99, in a trace). Blocks
    /// the calling thread until a frame, `deadline` (silence)
    /// or `yield_at`, whichever comes first: the caller hands the thread back to its runtime
    /// then. Same framing as `next_frame`, [`FRAME_GAP`] included. Needs
    /// [`Session::can_read_in_place`].
    pub fn next_frame_in_place(
        &mut self,
        deadline: Instant,
        yield_at: Instant,
    ) -> Result<InPlace, ReaderError> {
        let fd = self.port.poll_fd().expect("a port with a descriptor");
        // Until when an incomplete frame may still complete: from the read of its last byte,
        // across calls (a slice is shorter than the gap).
        if self.decoder.pending() == 0 {
            self.gap_until = None;
        } else if self.gap_until.is_none() {
            self.gap_until = Some(Instant::now() + FRAME_GAP);
        }
        loop {
            if let Some(f) = self.decoder.next_frame() {
                self.last_frame_at = Instant::now();
                return Ok(InPlace::Frame(f.to_owned_frame()));
            }
            let now = Instant::now();
            let gap = self.gap_until;
            if gap.is_some_and(|g| now >= g && g <= deadline) {
                self.decoder.finish();
                self.gap_until = None;
                continue;
            }
            if now >= deadline {
                return Ok(InPlace::Silence);
            }
            if now >= yield_at {
                return Ok(InPlace::Yield);
            }
            let mut wake = gap.map_or(deadline, |g| g.min(deadline)).min(yield_at);
            let rehearse_at = self
                .keep_warm
                .filter(|_| self.warm)
                .map(|every| now + every);
            if let Some(r) = rehearse_at {
                wake = wake.min(r);
            }
            let ready = wait_readable(fd, wake - now)
                .map_err(|source| TransportError::Io { op: "poll", source })?;
            if !ready {
                if rehearse_at.is_some_and(|r| Instant::now() >= r) {
                    self.warm = self.out.between_reads();
                }
                continue;
            }
            if self.prefetch {
                self.prefetch();
            }
            let n = match self.port.read_now(&mut self.buf) {
                Ok(0) => return Err(TransportError::Eof.into()),
                Ok(n) => n,
                Err(e) if e.kind() == std::io::ErrorKind::WouldBlock => continue,
                Err(source) => return Err(TransportError::Io { op: "read", source }.into()),
            };
            let bytes = &self.buf[..n];
            self.tap.on_read(bytes);
            self.decoder.feed(bytes);
            // The reads stage's events (a tag read: its DIST) go out before this session
            // frames the same bytes for itself: its framing only steers the stream.
            self.forward_events();
            self.gap_until = (self.decoder.pending() > 0).then(|| Instant::now() + FRAME_GAP);
        }
    }

    fn arm(&mut self, at: Instant) {
        self.timer.as_mut().reset(at);
        self.armed = at;
    }

    /// Hands an event to the daemon there and then (the sink runs the pipeline: a tag read is
    /// estimated and published before the port is read again).
    pub fn event(&mut self, e: ReaderEvent) {
        self.out.event(e);
    }

    /// The reads-stage events, oldest first, to the sink (see [`Session::event`]).
    pub fn forward_events(&mut self) {
        while let Some(e) = self.tap.next_event() {
            self.warm |= matches!(e, crate::reads::ReadEvent::Read(_));
            self.out.event(ReaderEvent::Read(e));
        }
    }

    /// Drops unread input (the port's and the decoder's), as before each probe attempt.
    pub fn clear_input(&mut self) -> Result<(), ReaderError> {
        self.port
            .clear_input()
            .map_err(|source| TransportError::Io {
                op: "flush input",
                source,
            })?;
        self.decoder = Decoder::module_to_host();
        Ok(())
    }

    /// Sends `cmd` and waits up to `timeout` for the frame that answers it (any status: the
    /// caller checks it with `expect_reply`).
    pub async fn command(
        &mut self,
        cmd: &Command,
        timeout: Duration,
    ) -> Result<OwnedFrame, ReaderError> {
        let want = cmd.opcode();
        self.send(cmd).await?;
        let deadline = Instant::now() + timeout;
        loop {
            let frame = self.next_frame(deadline).await;
            self.forward_events();
            let Some(frame) = frame? else {
                return Err(TransportError::Timeout {
                    what: command_name(cmd),
                    ms: timeout.as_millis() as u64,
                }
                .into());
            };
            let got = frame.frame().opcode();
            if got == want {
                return Ok(frame);
            }
            match got {
                op::BOOT_FIRMWARE => {
                    return Err(ReaderError::Reset {
                        during: "while waiting for a reply",
                    })
                }
                op::READ_TAG_MULTIPLE | op::MULTI_PROTOCOL_TAG_OP | op::AUTONOMOUS_READ => {
                    return Err(ReaderError::Streaming {
                        opcode: got,
                        during: format!("waiting for the reply to {}", command_name(cmd)),
                    })
                }
                _ => tracing::debug!(
                    "skipped a 0x{got:02X} frame while waiting for {}",
                    command_name(cmd)
                ),
            }
        }
    }

    /// Sends the stop command and reads until the stop acknowledgement, at most `timeout`;
    /// everything before it (buffered reads, a last end of cycle) goes to the reads stage.
    /// `Ok(true)`: acknowledged; `Ok(false)`: no acknowledgement in time.
    pub async fn stop_and_drain(&mut self, timeout: Duration) -> Result<bool, ReaderError> {
        self.send(&Command::StopContinuousRead).await?;
        let deadline = Instant::now() + timeout;
        loop {
            let frame = self.next_frame(deadline).await;
            self.forward_events();
            match frame? {
                None => return Ok(false),
                Some(f) if is_stop_ack(&f) => {
                    self.start_sent = false;
                    return Ok(true);
                }
                Some(_) => {}
            }
        }
    }
}

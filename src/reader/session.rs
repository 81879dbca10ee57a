//! One connection's command/response exchange: frames written through the [`Tap`], replies
//! framed by a module -> host [`Decoder`] of its own, timeouts per command, and the reads-stage
//! events forwarded to the daemon as they complete.
//!
//! The API's rules for a reply (docs/protocol.md 2.2, 2.4): the expected opcode is the reply; an
//! opcode 0x04 frame instead means the module was reset; 0x22 / 0x2F / 0x9D frames instead mean
//! it is streaming. Anything else is a late reply to an earlier command and is skipped.

use std::time::Duration;

use tokio::io::{AsyncReadExt, AsyncWriteExt};
use tokio::time::Instant;

use super::error::{ReaderError, TransportError};
use super::link::{Port, Tap};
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

/// Whether a module -> host frame is the stop acknowledgement (docs/protocol.md 5.6: 0x2F with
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

/// One open connection to the module.
pub struct Session<'a, P: Port> {
    port: P,
    tap: &'a mut Tap,
    out: &'a mut dyn EventSink,
    decoder: Decoder,
    buf: Box<[u8]>,
    last_frame_at: Instant,
    /// A start command went out on this connection (a shutdown then sends a stop).
    pub(crate) start_sent: bool,
}

impl<'a, P: Port> Session<'a, P> {
    pub fn new(port: P, tap: &'a mut Tap, out: &'a mut dyn EventSink) -> Self {
        Session {
            port,
            tap,
            out,
            decoder: Decoder::module_to_host(),
            buf: vec![0; READ_BUF_BYTES].into_boxed_slice(),
            last_frame_at: Instant::now(),
            start_sent: false,
        }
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
            let Session {
                port,
                tap,
                decoder,
                buf,
                ..
            } = self;
            match tokio::time::timeout_at(until, read_chunk(port, buf, tap, decoder)).await {
                Ok(read) => read?,
                // The frame's gap passed before the silence: give up the incomplete frame and
                // look at the bytes behind it.
                Err(_) if gap.is_some_and(|g| g <= deadline) => self.decoder.finish(),
                Err(_) => return Ok(None),
            }
        }
    }

    /// Hands an event to the daemon there and then (the sink runs the pipeline: a tag read is
    /// estimated and published before the port is read again).
    pub fn event(&mut self, e: ReaderEvent) {
        self.out.event(e);
    }

    /// The reads-stage events, oldest first, to the sink (see [`Session::event`]).
    pub fn forward_events(&mut self) {
        while let Some(e) = self.tap.next_event() {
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

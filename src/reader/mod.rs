//! The async reader driver (docs/architecture.md; docs/protocol.md 1, 2.4, 4, 5, 8, 10): open the
//! port, probe the baud rate, boot, configure, stream, stop; on loss, reconnect and start again.
//!
//! Generic over any [`Port`] (tokio-serial's `SerialStream`, a pseudo-terminal, an in-memory
//! `tokio::io::DuplexStream`) through [`Connect`], which (re)opens the line.
//!
//! | module      | what                                                                     |
//! |-------------|--------------------------------------------------------------------------|
//! | [`link`]    | [`Port`] (baud, input flush), the run's [`Clock`], the [`Tap`]: recording + reads stage |
//! | [`session`] | command/response with timeouts, reset and streaming detection, stop + drain |
//! | [`boot`]    | probe, bootloader, power limits, configuration checks, configure, start   |
//! | [`stream`]  | streaming until reset, silence, EOF/EIO or shutdown                      |
//! | [`error`]   | transport / device / protocol / refused errors, kept apart               |
//!
//! The [`Driver`] sends [`ReaderEvent`]s to the daemon: every reads-stage event in order (the
//! same events a replay of the recording produces), plus attach and loss.

pub mod boot;
pub mod error;
pub mod link;
pub mod session;
pub mod stream;

use std::future::Future;
use std::path::PathBuf;
use std::time::Duration;

use tokio::sync::watch;

pub use boot::{StartPlan, Started};
pub use error::{ReaderError, TransportError};
pub use link::{Clock, NextRecording, Port, Recorder, Tap};
pub use session::Session;

use crate::mercury::commands::ContinuousRead;
use crate::mercury::responses::{PowerLimits, VersionInfo};
use crate::reads::ReadEvent;

/// Timeouts and intervals of the driver. The defaults follow the Mercury API where it has one.
#[derive(Debug, Clone, PartialEq)]
pub struct DriverOptions {
    /// Per Get Version try while probing the baud rate (the API: 100 ms).
    pub probe_timeout: Duration,
    /// Per command otherwise.
    pub command_timeout: Duration,
    /// Boot Firmware: the application may take 1.5 s on its first boot after an update.
    pub boot_timeout: Duration,
    /// Waiting for the stop acknowledgement (DESIGN: about 2 s).
    pub stop_timeout: Duration,
    /// The first reconnection attempt after a loss or failure; each failed attempt in a row
    /// doubles the wait, up to `retry_interval`. A replugged reader is found quickly, an absent
    /// one costs an open() every `retry_interval`.
    pub retry_first: Duration,
    /// The longest wait between reconnection attempts.
    pub retry_interval: Duration,
    /// Search cycle length asked for in the start command, ms (one end-of-cycle frame each).
    pub cycle_ms: u16,
    /// Silence = no frame for this many search cycles (plus `silence_margin`).
    pub silence_cycles: u32,
    pub silence_margin: Duration,
    /// Rates tried after the configured one (the API's list).
    pub probe_bauds: Vec<u32>,
    /// Metadata asked for in each record (0x01FF: what URA requests and modules send).
    pub metadata_flags: u16,
}

impl Default for DriverOptions {
    fn default() -> Self {
        DriverOptions {
            probe_timeout: Duration::from_millis(100),
            command_timeout: Duration::from_millis(1000),
            boot_timeout: Duration::from_millis(3000),
            stop_timeout: Duration::from_millis(2000),
            retry_first: Duration::from_millis(250),
            retry_interval: Duration::from_millis(2000),
            cycle_ms: ContinuousRead::default().cycle_ms,
            silence_cycles: 3,
            silence_margin: Duration::from_millis(500),
            probe_bauds: boot::PROBE_BAUDS.to_vec(),
            metadata_flags: ContinuousRead::default().metadata_flags,
        }
    }
}

impl DriverOptions {
    /// The wait before reconnection attempt `n` (0-based) in a row: `retry_first` doubled `n`
    /// times, at most `retry_interval` (and never below it if `retry_first` is larger).
    pub fn retry_delay(&self, n: u32) -> Duration {
        let first = self.retry_first.min(self.retry_interval);
        first
            .saturating_mul(1u32 << n.min(16))
            .min(self.retry_interval)
    }

    /// No frame for this long while streaming: the module or the line is gone.
    pub fn silence(&self) -> Duration {
        Duration::from_millis(u64::from(self.cycle_ms) * u64::from(self.silence_cycles))
            + self.silence_margin
    }
}

/// The module the driver is streaming from.
#[derive(Debug, Clone, PartialEq)]
pub struct DeviceInfo {
    pub path: String,
    pub version: VersionInfo,
    pub limits: PowerLimits,
    pub baud: u32,
}

/// What the driver tells the daemon, in order.
#[derive(Debug, Clone, PartialEq)]
pub enum ReaderEvent {
    /// A reads-stage event (tag read, cycle status, boot, start/stop...).
    Read(ReadEvent),
    /// Streaming started on a module.
    Attached(DeviceInfo),
    /// The module the daemon streamed from is gone (or was stopped at shutdown).
    Lost {
        device: DeviceInfo,
        t_us: u64,
        reason: String,
    },
    /// Opening or starting failed; the driver retries.
    Waiting { path: String, reason: String },
}

/// Where the driver hands its events, in order, as they happen. Synchronous: the daemon's
/// pipeline runs inside it, so a tag read is estimated and its `DIST` published before the
/// driver reads the port again.
pub trait EventSink {
    fn event(&mut self, e: ReaderEvent);
}

impl<F: FnMut(ReaderEvent)> EventSink for F {
    fn event(&mut self, e: ReaderEvent) {
        self(e)
    }
}

/// (Re)opens the line to the module.
pub trait Connect {
    type Port: Port;
    /// The path for `DEVICE` objects and messages.
    fn path(&self) -> String;
    fn connect(&mut self) -> impl Future<Output = Result<Self::Port, TransportError>>;
}

/// The real serial port: 8N1, no flow control, at `baud` first (docs/protocol.md 1).
#[derive(Debug, Clone)]
pub struct SerialConnector {
    pub path: PathBuf,
    pub baud: u32,
}

impl Connect for SerialConnector {
    type Port = tokio_serial::SerialStream;

    fn path(&self) -> String {
        self.path.display().to_string()
    }

    async fn connect(&mut self) -> Result<tokio_serial::SerialStream, TransportError> {
        use tokio_serial::SerialPortBuilderExt;
        tokio_serial::new(self.path.to_string_lossy(), self.baud)
            .data_bits(tokio_serial::DataBits::Eight)
            .parity(tokio_serial::Parity::None)
            .stop_bits(tokio_serial::StopBits::One)
            .flow_control(tokio_serial::FlowControl::None)
            .open_native_async()
            .map_err(|e| TransportError::Open {
                path: self.path(),
                source: std::io::Error::from(e),
            })
    }
}

/// What a driver run did.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct DriverSummary {
    /// Ports opened.
    pub connections: u32,
    /// Successful starts (streaming began).
    pub starts: u32,
    /// Streams lost (reset, silence, EOF, EIO...).
    pub losses: u32,
    /// At shutdown while streaming: whether the stop was acknowledged.
    pub stop_acked: Option<bool>,
    pub bytes_read: u64,
    pub bytes_written: u64,
    /// The reads stage's module -> host decoder over the whole run: bad CRCs and bytes skipped
    /// as line noise (never a read).
    pub rx: crate::mercury::decoder::DecoderStats,
}

/// The driver: one [`Tap`] (clock, recording, reads stage) for the whole run, connections come
/// and go.
pub struct Driver<C: Connect, S: EventSink> {
    connector: C,
    plan: StartPlan,
    opts: DriverOptions,
    tap: Tap,
    out: S,
    shutdown: watch::Receiver<bool>,
}

impl<C: Connect, S: EventSink> Driver<C, S> {
    pub fn new(
        connector: C,
        plan: StartPlan,
        opts: DriverOptions,
        tap: Tap,
        out: S,
        shutdown: watch::Receiver<bool>,
    ) -> Self {
        Driver {
            connector,
            plan,
            opts,
            tap,
            out,
            shutdown,
        }
    }

    /// Waits `d`, or less if a shutdown comes; `true` if it did.
    async fn pause(shutdown: &mut watch::Receiver<bool>, d: Duration) -> bool {
        tokio::select! {
            () = stream::wait_shutdown(shutdown) => true,
            () = tokio::time::sleep(d) => false,
        }
    }

    /// After a failed attempt: logs it (a warning the first time in a row, then quietly), tells
    /// the daemon it is waiting, flushes the recording, and pauses until the next try. `true`
    /// when a shutdown came meanwhile.
    async fn wait_to_retry(
        &mut self,
        failures_in_a_row: &mut u32,
        path: &str,
        what: String,
        reason: String,
    ) -> bool {
        if *failures_in_a_row == 0 {
            tracing::warn!("{what}");
        } else {
            tracing::debug!("{what}");
        }
        let delay = self.opts.retry_delay(*failures_in_a_row);
        *failures_in_a_row += 1;
        self.out.event(ReaderEvent::Waiting {
            path: path.to_string(),
            reason,
        });
        self.tap.flush_recording();
        Self::pause(&mut self.shutdown, delay).await
    }

    /// Runs until shutdown (`Ok`) or a configuration the module refuses (`Err`, fatal).
    /// Every other failure closes the port, reports it, and starts over after the retry
    /// interval, keeping the tap (and so the reads stage and the recording).
    pub async fn run(mut self) -> Result<DriverSummary, ReaderError> {
        let mut summary = DriverSummary::default();
        let mut failures_in_a_row = 0u32;
        let path = self.connector.path();
        let result = loop {
            if *self.shutdown.borrow() {
                break Ok(());
            }
            let port = tokio::select! {
                biased;
                () = stream::wait_shutdown(&mut self.shutdown) => break Ok(()),
                p = self.connector.connect() => p,
            };
            let port = match port {
                Ok(p) => p,
                Err(e) => {
                    let what = format!(
                        "{e}; retrying, at most every {:?}",
                        self.opts.retry_interval
                    );
                    if self
                        .wait_to_retry(&mut failures_in_a_row, &path, what, e.to_string())
                        .await
                    {
                        break Ok(());
                    }
                    continue;
                }
            };
            summary.connections += 1;
            let mut s = Session::new(port, &mut self.tap, &mut self.out);
            let started = tokio::select! {
                biased;
                () = stream::wait_shutdown(&mut self.shutdown) => Err(ReaderError::Shutdown),
                r = boot::start(&mut s, &self.plan, &self.opts) => r,
            };
            let started = match started {
                Ok(st) => st,
                Err(ReaderError::Shutdown) => {
                    if s.start_sent {
                        let _ = s.stop_and_drain(self.opts.stop_timeout).await;
                    }
                    s.forward_events();
                    break Ok(());
                }
                Err(e) if e.is_fatal() => {
                    s.forward_events();
                    break Err(e);
                }
                Err(e) => {
                    s.forward_events();
                    drop(s);
                    let what = format!("{path}: could not start the reader: {e}");
                    if self
                        .wait_to_retry(&mut failures_in_a_row, &path, what, e.to_string())
                        .await
                    {
                        break Ok(());
                    }
                    continue;
                }
            };
            summary.starts += 1;
            let device = DeviceInfo {
                path: path.clone(),
                version: started.version,
                limits: started.limits,
                baud: started.baud,
            };
            tracing::info!(
                "{path}: streaming from {} firmware {} at {} baud{}{}",
                device.version.model().name(),
                device.version.firmware_string(),
                started.baud,
                if started.booted_firmware {
                    " (booted from its bootloader)"
                } else {
                    ""
                },
                if started.was_streaming {
                    " (it was already streaming: stopped first)"
                } else {
                    ""
                },
            );
            s.forward_events();
            s.event(ReaderEvent::Attached(device.clone()));
            let ended = stream::run(
                &mut s,
                self.opts.silence(),
                self.opts.stop_timeout,
                &mut self.shutdown,
            )
            .await;
            s.forward_events();
            let t_us = s.tap().clock().now_us();
            drop(s);
            self.tap.flush_recording();
            match ended {
                Ok(stopped) => {
                    summary.stop_acked = Some(stopped.acked);
                    if stopped.acked {
                        tracing::info!("{path}: reader stopped");
                    } else {
                        tracing::warn!(
                            "{path}: no stop acknowledgement within {:?}",
                            self.opts.stop_timeout
                        );
                    }
                    self.out.event(ReaderEvent::Lost {
                        device,
                        t_us,
                        reason: "stopped at shutdown".into(),
                    });
                    break Ok(());
                }
                Err(e) => {
                    summary.losses += 1;
                    let delay = self.opts.retry_delay(0);
                    tracing::warn!("{path}: lost the reader: {e}; reconnecting in {delay:?}");
                    self.out.event(ReaderEvent::Lost {
                        device,
                        t_us,
                        reason: e.to_string(),
                    });
                    // A new series of attempts: the next failure waits twice as long.
                    failures_in_a_row = 1;
                    if Self::pause(&mut self.shutdown, delay).await {
                        break Ok(());
                    }
                }
            }
        };
        self.tap.finish();
        while let Some(e) = self.tap.next_event() {
            self.out.event(ReaderEvent::Read(e));
        }
        summary.bytes_read = self.tap.bytes_read();
        summary.bytes_written = self.tap.bytes_written();
        summary.rx = self.tap.pipeline().rx_stats();
        result.map(|()| summary)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn reconnection_backs_off_from_the_first_delay_to_the_interval() {
        let o = DriverOptions::default();
        let ms: Vec<u128> = (0..7).map(|n| o.retry_delay(n).as_millis()).collect();
        assert_eq!(ms, [250, 500, 1000, 2000, 2000, 2000, 2000]);
        assert_eq!(o.retry_delay(u32::MAX), Duration::from_secs(2));
        let slow = DriverOptions {
            retry_first: Duration::from_secs(5),
            ..DriverOptions::default()
        };
        assert_eq!(slow.retry_delay(0), Duration::from_secs(2));
    }
}

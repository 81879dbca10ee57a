//! The transport: what a serial port can do beyond reading and writing bytes ([`Port`]), the
//! daemon's monotonic clock ([`Clock`]), and the tap every byte crosses ([`Tap`]): each read()
//! and write() is stamped with the clock, written to the recording (`--record`, docs/interfaces.md
//! "Capture file format") and fed to the same [`ReadPipeline`] a replay uses, so live and
//! replay share the decoder and the time reconstruction exactly.

use std::collections::VecDeque;
use std::fs::File;
use std::io::{self, BufWriter};
use std::path::Path;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Mutex;
use std::time::{Duration, SystemTime, UNIX_EPOCH};

use tokio::io::{AsyncRead, AsyncWrite};
use tokio::time::Instant;

use crate::capture::{CaptureWriter, Dir, HeaderFields};
use crate::mercury::frame::Direction;
use crate::reads::{ReadEvent, ReadPipeline};

/// A byte stream to the module. Serial ports set their baud rate and drop unread input; pipes,
/// pseudo-terminals used as pipes and in-memory streams do nothing (the default methods).
pub trait Port: AsyncRead + AsyncWrite + Unpin {
    /// Switches the host side of the line to `baud` (docs/protocol.md 1, 4.3).
    fn set_baud(&mut self, _baud: u32) -> io::Result<()> {
        Ok(())
    }

    /// Discards input received but not yet read (the Mercury API flushes before each probe
    /// attempt, docs/protocol.md 8 step 1). Discarded bytes were never read, so they are not recorded.
    fn clear_input(&mut self) -> io::Result<()> {
        Ok(())
    }
}

impl Port for tokio_serial::SerialStream {
    fn set_baud(&mut self, baud: u32) -> io::Result<()> {
        tokio_serial::SerialPort::set_baud_rate(self, baud).map_err(io::Error::from)
    }

    fn clear_input(&mut self) -> io::Result<()> {
        tokio_serial::SerialPort::clear(self, tokio_serial::ClearBuffer::Input)
            .map_err(io::Error::from)
    }
}

impl Port for tokio::io::DuplexStream {}

/// The run's clock: microseconds since the daemon started, monotonic. Live `t` values and a
/// recording's `t_us` both come from it (docs/interfaces.md: "a recording and its replay agree to the
/// microsecond").
#[derive(Debug, Clone, Copy)]
pub struct Clock {
    origin: Instant,
    started_unix_us: i64,
}

impl Clock {
    /// Starts now.
    pub fn start() -> Clock {
        let unix = SystemTime::now()
            .duration_since(UNIX_EPOCH)
            .map_or(0, |d| d.as_micros() as i64);
        Clock {
            origin: Instant::now(),
            started_unix_us: unix,
        }
    }

    /// Microseconds since the start.
    pub fn now_us(&self) -> u64 {
        self.origin.elapsed().as_micros() as u64
    }

    /// The instant of `t_us` on this clock.
    pub fn instant_at(&self, t_us: u64) -> Instant {
        self.origin + Duration::from_micros(t_us)
    }

    /// Wall clock at `t = 0`, µs since the Unix epoch (the header's `started_unix_us`, the
    /// objects' `time`).
    pub fn started_unix_us(&self) -> i64 {
        self.started_unix_us
    }
}

/// How often the recording is flushed to the file at most: a crash loses less than this.
pub const RECORD_FLUSH_INTERVAL: Duration = Duration::from_millis(100);

/// `--record FILE`: a capture of everything that crosses the wire.
#[derive(Debug)]
pub struct Recorder {
    writer: CaptureWriter<BufWriter<File>>,
    /// The run's time at this capture's `t_us = 0` (a later part of a recording starts at 0).
    t0_us: u64,
    last_flush: Instant,
    /// The first write error; recording stops then, the daemon goes on.
    failed: Option<io::Error>,
    records: u64,
}

impl Recorder {
    /// Creates `path` with the header of docs/interfaces.md: `started_unix_us`, `source`,
    /// `tool`, `baud` and the running configuration as `[config]`. An existing `path` is refused
    /// unless `overwrite`, and a symbolic link always ([`crate::capture::create_file`]).
    pub fn create(
        path: &Path,
        overwrite: bool,
        clock: &Clock,
        source: &str,
        baud: u32,
        config: &crate::config::Config,
    ) -> io::Result<Recorder> {
        Recorder::create_part(path, overwrite, clock, source, baud, config, 0)
    }

    /// A capture that continues a recording from the run's time `t0_us` (its `t_us = 0` and
    /// `started_unix_us`), e.g. after a reload changed the configuration in its header.
    pub fn create_part(
        path: &Path,
        overwrite: bool,
        clock: &Clock,
        source: &str,
        baud: u32,
        config: &crate::config::Config,
        t0_us: u64,
    ) -> io::Result<Recorder> {
        let config: toml::Table = toml::from_str(&config.to_toml_string())
            .map_err(|e| io::Error::other(format!("configuration as TOML: {e}")))?;
        let header = HeaderFields {
            started_unix_us: Some(clock.started_unix_us() + t0_us as i64),
            source: Some(source.to_string()),
            tool: Some(format!("m6e-track {}", env!("CARGO_PKG_VERSION"))),
            baud: Some(baud),
            config: Some(config),
        };
        let file = crate::capture::create_file(path, overwrite)?;
        let mut writer = CaptureWriter::new(BufWriter::new(file), &header.to_text())?;
        writer.flush()?;
        Ok(Recorder {
            writer,
            t0_us,
            last_flush: Instant::now(),
            failed: None,
            records: 0,
        })
    }

    fn record(&mut self, t_us: u64, dir: Dir, bytes: &[u8]) {
        if self.failed.is_some() {
            return;
        }
        let t_us = t_us.saturating_sub(self.t0_us);
        let r = self.writer.record(t_us, dir, bytes).and_then(|()| {
            if self.last_flush.elapsed() >= RECORD_FLUSH_INTERVAL {
                self.last_flush = Instant::now();
                self.writer.flush()
            } else {
                Ok(())
            }
        });
        match r {
            Ok(()) => self.records += 1,
            Err(e) => {
                tracing::error!("recording stopped: {e}");
                self.failed = Some(e);
            }
        }
    }

    /// Writes buffered records to the file.
    pub fn flush(&mut self) {
        if self.failed.is_none() {
            if let Err(e) = self.writer.flush() {
                tracing::error!("recording stopped: {e}");
                self.failed = Some(e);
            }
        }
        self.last_flush = Instant::now();
    }

    /// Records written.
    pub fn records(&self) -> u64 {
        self.records
    }

    /// Why recording stopped, if it did.
    pub fn error(&self) -> Option<&io::Error> {
        self.failed.as_ref()
    }
}

/// A recorder to take over from the running one at the tap's next bytes (a reload changed the
/// configuration: the recording goes on in a new part). Shared by the tap and whoever
/// switches.
#[derive(Debug, Clone, Default)]
pub struct NextRecording(std::sync::Arc<(AtomicBool, Mutex<Option<Recorder>>)>);

impl NextRecording {
    /// From the next bytes on, record into `r` (the running recording is flushed and closed).
    pub fn switch_to(&self, r: Recorder) {
        *self.0 .1.lock().expect("recording lock") = Some(r);
        self.0 .0.store(true, Ordering::Release);
    }

    fn take(&self) -> Option<Recorder> {
        // One load per chunk of bytes; the lock only when a switch is waiting.
        if !self.0 .0.swap(false, Ordering::Acquire) {
            return None;
        }
        self.0 .1.lock().expect("recording lock").take()
    }
}

/// Where every byte of every connection goes, for the whole run: the recording and the reads
/// stage. One `Tap` lives across reconnects, as one replay reads one capture.
#[derive(Debug)]
pub struct Tap {
    clock: Clock,
    pipeline: ReadPipeline,
    recorder: Option<Recorder>,
    next_recording: NextRecording,
    pending: VecDeque<ReadEvent>,
    bytes_read: u64,
    bytes_written: u64,
}

impl Tap {
    pub fn new(clock: Clock, recorder: Option<Recorder>) -> Tap {
        Tap {
            clock,
            pipeline: ReadPipeline::new(),
            recorder,
            next_recording: NextRecording::default(),
            pending: VecDeque::new(),
            bytes_read: 0,
            bytes_written: 0,
        }
    }

    pub fn clock(&self) -> &Clock {
        &self.clock
    }

    /// Where to hand a recorder that takes over from the running one.
    pub fn next_recording(&self) -> NextRecording {
        self.next_recording.clone()
    }

    fn switch_recording(&mut self) {
        if let Some(next) = self.next_recording.take() {
            if let Some(old) = &mut self.recorder {
                old.flush();
            }
            self.recorder = Some(next);
        }
    }

    /// Bytes a read() returned, stamped when it returned.
    pub fn on_read(&mut self, bytes: &[u8]) -> u64 {
        self.switch_recording();
        let t_us = self.clock.now_us();
        self.bytes_read += bytes.len() as u64;
        if let Some(r) = &mut self.recorder {
            r.record(t_us, Dir::ReaderToHost, bytes);
        }
        let pending = &mut self.pending;
        self.pipeline
            .push(Direction::ModuleToHost, t_us, bytes, &mut |e| {
                pending.push_back(e)
            });
        t_us
    }

    /// Bytes about to be written, stamped just before the write().
    pub fn on_write(&mut self, bytes: &[u8]) -> u64 {
        self.switch_recording();
        let t_us = self.clock.now_us();
        self.bytes_written += bytes.len() as u64;
        if let Some(r) = &mut self.recorder {
            r.record(t_us, Dir::HostToReader, bytes);
        }
        let pending = &mut self.pending;
        self.pipeline
            .push(Direction::HostToModule, t_us, bytes, &mut |e| {
                pending.push_back(e)
            });
        t_us
    }

    /// The oldest reads-stage event not yet taken.
    pub fn next_event(&mut self) -> Option<ReadEvent> {
        self.pending.pop_front()
    }

    /// End of the run: incomplete tails resolved as a replay's end does, the recording flushed.
    pub fn finish(&mut self) {
        let pending = &mut self.pending;
        self.pipeline.finish(&mut |e| pending.push_back(e));
        self.flush_recording();
    }

    pub fn flush_recording(&mut self) {
        if let Some(r) = &mut self.recorder {
            r.flush();
        }
    }

    pub fn pipeline(&self) -> &ReadPipeline {
        &self.pipeline
    }

    pub fn recorder(&self) -> Option<&Recorder> {
        self.recorder.as_ref()
    }

    pub fn bytes_read(&self) -> u64 {
        self.bytes_read
    }

    pub fn bytes_written(&self) -> u64 {
        self.bytes_written
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::capture::CaptureReader;

    #[test]
    fn recording_reads_back_with_header_and_both_directions() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("rec.bin");
        let clock = Clock::start();
        let mut cfg = crate::config::Config::default();
        cfg.reader.region = Some("EU3".into());
        let rec = Recorder::create(&path, false, &clock, "/dev/ttyX", 115_200, &cfg).unwrap();
        let mut tap = Tap::new(clock, Some(rec));
        let t0 = tap.on_write(&[0xFF, 0x00, 0x03, 0x1D, 0x0C]);
        let t1 = tap.on_read(&[0xFF, 0x00, 0x22, 0x04, 0x00, 0x84]);
        let t2 = tap.on_read(&[0xE0]);
        tap.finish();
        assert!(t0 <= t1 && t1 <= t2);
        let mut r = CaptureReader::new(std::fs::File::open(&path).unwrap()).unwrap();
        let h = r.header().clone();
        assert_eq!(h.source.as_deref(), Some("/dev/ttyX"));
        assert_eq!(h.baud, Some(115_200));
        assert_eq!(h.started_unix_us, Some(clock.started_unix_us()));
        assert!(h.tool.unwrap().starts_with("m6e-track "));
        let none = dir.path().join("no-system-file");
        let loaded = crate::config::load_from(None, Some(("rec", &h.text)), &none).unwrap();
        assert_eq!(loaded.config, cfg);
        let recs: Vec<_> = std::iter::from_fn(|| r.next_record().unwrap()).collect();
        assert_eq!(recs.len(), 3);
        assert_eq!((recs[0].t_us, recs[0].dir), (t0, Dir::HostToReader));
        assert_eq!((recs[2].t_us, recs[2].dir), (t2, Dir::ReaderToHost));
        assert_eq!(recs[2].bytes, [0xE0]);
        // The end-of-cycle frame completed in the second read went through the reads stage.
        assert_eq!(tap.pipeline().read_stats().end_of_cycles, 1);
    }
}

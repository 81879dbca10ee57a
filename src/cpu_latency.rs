//! The CPUs' wake-up latency, held low while the daemon streams from a reader
//! (`serial.cpu_latency_us`).
//!
//! Between two reads (about 6 ms apart at 170 reads/s) the daemon sleeps, and an idle CPU goes
//! into an idle state: a C-state on bare metal, a halt on a virtual machine, where the host then
//! takes the CPU back. The next read's bytes wait for the CPU to come out of it, and on a VM for
//! the host to run it again. The kernel's CPU latency QoS lets a process cap that: write the
//! longest wake-up latency it accepts, in µs, as a native-endian `i32` to
//! `/dev/cpu_dma_latency` and keep the file open, and the idle governor picks only idle states
//! whose exit latency is within it, on every CPU (0: the idle loop polls, and never halts). The
//! kernel drops the request when the file is closed, so a crash cannot leave it behind.
//! Reading the device gives the limit in force: the lowest request held, or 2,000,000,000 with
//! none (Linux, Documentation/power/pm_qos_interface.rst).
//!
//! The cost is power, and on a VM the host's CPU: idle CPUs stay awake. On the VM it was
//! measured on, 0 halved the typical added latency in fast and medium hours; in slow ones it
//! took from nothing to 116 µs off the p99 (benches/PERFORMANCE.md, eleventh round).

use std::fs::File;
use std::io::{Read, Write};
use std::path::{Path, PathBuf};

/// The kernel's CPU latency QoS device.
pub const DEVICE: &str = "/dev/cpu_dma_latency";

/// Why a request could not be made.
#[derive(Debug, thiserror::Error)]
#[error("cannot hold the CPUs' wake-up latency at {latency_us} µs: {}: {source}", .path.display())]
pub struct CpuLatencyError {
    pub latency_us: u32,
    pub path: PathBuf,
    #[source]
    pub source: std::io::Error,
}

/// A wake-up latency request, in force until this is dropped.
#[derive(Debug)]
pub struct CpuLatencyRequest {
    _device: File,
    latency_us: u32,
}

impl CpuLatencyRequest {
    /// Asks the kernel ([`DEVICE`]) to keep every CPU within `latency_us` of waking.
    pub fn hold(latency_us: u32) -> Result<Self, CpuLatencyError> {
        Self::hold_at(Path::new(DEVICE), latency_us)
    }

    /// The same through the device (or a file standing for it) at `path`.
    pub fn hold_at(path: &Path, latency_us: u32) -> Result<Self, CpuLatencyError> {
        let err = |source| CpuLatencyError {
            latency_us,
            path: path.to_path_buf(),
            source,
        };
        // The kernel takes an s32; the configuration's range keeps the value well inside it.
        let value = i32::try_from(latency_us).map_err(|_| {
            err(std::io::Error::new(
                std::io::ErrorKind::InvalidInput,
                "more than the kernel takes",
            ))
        })?;
        let mut device = std::fs::OpenOptions::new()
            .write(true)
            .open(path)
            .map_err(err)?;
        // One write of the four bytes: the kernel reads the value from a single write.
        device.write_all(&value.to_ne_bytes()).map_err(err)?;
        Ok(CpuLatencyRequest {
            _device: device,
            latency_us,
        })
    }

    /// The latency asked for, µs.
    pub fn latency_us(&self) -> u32 {
        self.latency_us
    }
}

/// `serial.cpu_latency_us` over a daemon's life: the request is held while a reader streams
/// (from its `DEVICE` with `activated: true` to its loss), so that a daemon waiting for an
/// unplugged reader does not keep the CPUs awake. A request that cannot be made is reported
/// once, as a warning, and the daemon runs without it.
#[derive(Debug)]
pub struct StreamingHold {
    latency_us: u32,
    device: PathBuf,
    held: Option<CpuLatencyRequest>,
    /// Whether the outcome was logged (at info or warn) yet: later ones go to debug.
    told: bool,
}

impl StreamingHold {
    /// `latency_us` through [`DEVICE`], nothing held until a reader streams.
    pub fn new(latency_us: u32) -> Self {
        Self::with_device(latency_us, Path::new(DEVICE))
    }

    /// The same through the device (or a file standing for it) at `path`.
    pub fn with_device(latency_us: u32, path: &Path) -> Self {
        StreamingHold {
            latency_us,
            device: path.to_path_buf(),
            held: None,
            told: false,
        }
    }

    /// A reader started (`true`) or stopped (`false`) streaming.
    pub fn streaming(&mut self, on: bool) {
        if !on {
            self.held = None;
            return;
        }
        if self.held.is_some() {
            return;
        }
        let told = std::mem::replace(&mut self.told, true);
        match CpuLatencyRequest::hold_at(&self.device, self.latency_us) {
            Ok(held) => {
                if told {
                    tracing::debug!(
                        "holding the CPUs' wake-up latency at {} µs",
                        self.latency_us
                    );
                } else {
                    tracing::info!(
                        "holding the CPUs' wake-up latency at {} µs ({}) while the reader streams",
                        self.latency_us,
                        self.device.display()
                    );
                }
                self.held = Some(held);
            }
            Err(e) if told => tracing::debug!("serial.cpu_latency_us: {e}"),
            Err(e) => tracing::warn!("serial.cpu_latency_us: {e}; running without it"),
        }
    }

    /// Whether the request is in force now.
    pub fn is_held(&self) -> bool {
        self.held.is_some()
    }
}

/// The limit in force, µs (reading [`DEVICE`]: the lowest request any process holds).
pub fn limit_in_force_us() -> std::io::Result<i32> {
    let mut value = [0u8; 4];
    File::open(DEVICE)?.read_exact(&mut value)?;
    Ok(i32::from_ne_bytes(value))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_request_is_the_latency_as_a_native_i32() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("cpu_dma_latency");
        std::fs::write(&path, b"").unwrap();
        let held = CpuLatencyRequest::hold_at(&path, 20).unwrap();
        assert_eq!(held.latency_us(), 20);
        assert_eq!(std::fs::read(&path).unwrap(), 20i32.to_ne_bytes());
    }

    #[test]
    fn a_device_that_cannot_be_opened_is_named_in_the_error() {
        let path = Path::new("/nonexistent-m6e/cpu_dma_latency");
        let e = CpuLatencyRequest::hold_at(path, 0).unwrap_err();
        assert_eq!(e.source.kind(), std::io::ErrorKind::NotFound);
        let msg = e.to_string();
        assert!(
            msg.starts_with(
                "cannot hold the CPUs' wake-up latency at 0 µs: /nonexistent-m6e/cpu_dma_latency: "
            ),
            "{msg}"
        );
    }

    #[test]
    fn the_hold_follows_the_stream_and_survives_a_device_it_cannot_open() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("cpu_dma_latency");
        std::fs::write(&path, b"").unwrap();
        let mut hold = StreamingHold::with_device(0, &path);
        assert!(!hold.is_held(), "nothing held before a reader streams");
        hold.streaming(true);
        assert!(hold.is_held());
        assert_eq!(std::fs::read(&path).unwrap(), 0i32.to_ne_bytes());
        hold.streaming(true); // a second DEVICE: still the one request
        assert!(hold.is_held());
        hold.streaming(false);
        assert!(!hold.is_held(), "released when the reader is lost");
        hold.streaming(true);
        assert!(hold.is_held(), "held again at the next stream");

        let mut hold = StreamingHold::with_device(0, Path::new("/nonexistent-m6e/x"));
        hold.streaming(true);
        hold.streaming(true);
        assert!(!hold.is_held(), "the daemon goes on without it");
    }

    #[test]
    fn a_latency_beyond_the_kernels_s32_is_refused_before_opening() {
        let e = CpuLatencyRequest::hold_at(Path::new("/nonexistent-m6e/x"), u32::MAX).unwrap_err();
        assert_eq!(e.source.kind(), std::io::ErrorKind::InvalidInput);
    }
}

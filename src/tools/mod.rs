//! What a user runs to find the reader and its tags before the daemon (`ports`, `info`,
//! `tags`): each opens the line with the daemon's own driver ([`crate::reader`]), once, and
//! says what it found or why it could not.
//!
//! | module    | command                                                                  |
//! |-----------|--------------------------------------------------------------------------|
//! | [`ports`] | `m6e-track ports`: the serial ports, USB first, with vendor/product/serial |
//! | [`info`]  | `m6e-track info`: the module's model, versions, serial, region, power, antennas |
//! | [`tags`]  | `m6e-track tags`: a short inventory, per EPC, and a `[[pair]]` table     |

pub mod info;
pub mod ports;
pub mod tags;

use std::path::{Path, PathBuf};

use crate::config::Config;
use crate::reader::{Clock, Connect, ReaderEvent, SerialConnector, Session, Tap};

/// Exit codes (docs/interfaces.md): 1 runtime failure, 2 bad usage or configuration.
pub const EXIT_RUNTIME: u8 = 1;
pub const EXIT_USAGE: u8 = 2;

/// Why a tool stopped: its message and exit code.
#[derive(Debug)]
pub struct ToolError {
    pub message: String,
    pub code: u8,
}

impl ToolError {
    pub fn usage(message: impl Into<String>) -> ToolError {
        ToolError {
            message: message.into(),
            code: EXIT_USAGE,
        }
    }

    pub fn runtime(message: impl Into<String>) -> ToolError {
        ToolError {
            message: message.into(),
            code: EXIT_RUNTIME,
        }
    }
}

/// The configuration as the daemon would load it (`--config`, else the system file, else the
/// defaults) with `--port` over its `[serial] port`.
pub fn load_config(config: Option<&Path>, port: Option<&Path>) -> Result<Config, ToolError> {
    let loaded = crate::config::load(config, None).map_err(|e| ToolError::usage(e.to_string()))?;
    if let Some(w) = &loaded.warning {
        tracing::warn!("{w}");
    }
    let mut cfg = loaded.config;
    if let Some(p) = port {
        cfg.serial.port = p.to_path_buf();
    }
    Ok(cfg)
}

/// A current-thread runtime for one tool run.
pub fn runtime() -> Result<tokio::runtime::Runtime, ToolError> {
    tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .map_err(|e| ToolError::runtime(format!("cannot start the runtime: {e}")))
}

/// The serial port of `cfg`, opened as the daemon opens it.
pub async fn open(
    cfg: &Config,
) -> Result<(PathBuf, <SerialConnector as Connect>::Port), ToolError> {
    let mut c = SerialConnector {
        path: cfg.serial.port.clone(),
        baud: cfg.serial.baud,
    };
    let port = c
        .connect()
        .await
        .map_err(|e| ToolError::runtime(e.to_string()))?;
    Ok((cfg.serial.port.clone(), port))
}

/// A tap for one tool run: no recording.
pub fn tap() -> Tap {
    Tap::new(Clock::start(), None)
}

/// A session whose reads-stage events go to `sink`.
pub fn session<'a, P: crate::reader::Port>(
    port: P,
    tap: &'a mut Tap,
    sink: &'a mut dyn crate::reader::EventSink,
) -> Session<'a, P> {
    Session::new(port, tap, sink)
}

/// A sink that drops every event (the tools that only ask).
pub fn ignore_events(_: ReaderEvent) {}

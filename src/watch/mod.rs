//! `m6e-track watch`: a live terminal view of every pair, a client of the daemon's UNIX socket
//! (gpsd's `cgps` for this daemon).
//!
//! - [`wire`]: the socket's lines parsed to objects, the requests sent (pure);
//! - [`state`]: the view state, objects and connection events in (pure);
//! - [`render`]: the screen drawn from the state (pure, ratatui);
//! - [`connection`]: the socket thread, reconnecting with backoff;
//! - [`terminal`]: the full-screen loop (keys, redraws); [`plain`]: the `--format text` lines
//!   when stdout is not a terminal.

use std::io::IsTerminal;
use std::path::PathBuf;
use std::process::ExitCode;

use clap::Args;

pub mod connection;
pub mod plain;
pub mod render;
#[cfg(test)]
mod render_tests;
pub mod state;
pub mod terminal;
pub mod wire;

const AFTER_HELP: &str = "\
Keys: q quits, p pauses the chart, Tab / arrows switch pairs, r toggles the raw READ objects of
all tags (for finding EPCs; sends ?WATCH={\"reads\":true}).

The screen: the connection, the reader (DEVICE state, firmware, reads/s, the last STATUS notice,
LAG if this view fell behind), the selected pair (distance ±1σ in cm, velocity, state, reads/s,
time since its last estimate, its last RSSI/phase reads), one row per other pair, and the
selected pair's distance over the last 30 s with its ±2σ band. Works in 80x24, without a mouse.

When the daemon goes away (a replay's end, a restart), the screen keeps the last values, says
since when the daemon is gone, and reconnects after 0.25, 0.5, 1, then every 2 s.

When stdout is not a terminal, it prints one --format text line per object instead (with
--pair: that pair's only), and notes losing and regaining the daemon on stderr.";

/// A live terminal view of every pair: a client of the daemon's socket.
#[derive(Debug, Clone, Args)]
#[command(after_help = AFTER_HELP)]
pub struct WatchArgs {
    /// The daemon's socket. Default: `[output] socket` of /etc/m6e-track/m6e-track.toml if that
    /// file is present and valid, else /run/m6e-track.sock.
    #[arg(long, value_name = "PATH")]
    pub socket: Option<PathBuf>,

    /// The pair shown in detail first (Tab switches). Default: the first pair seen. When stdout
    /// is not a terminal: only this pair's lines.
    #[arg(long, value_name = "NAME")]
    pub pair: Option<String>,
}

impl WatchArgs {
    /// Runs the view until `q` (terminal) or until stdout closes (text).
    pub fn run(&self) -> ExitCode {
        let socket = self.socket.clone().unwrap_or_else(default_socket);
        if std::io::stdout().is_terminal() {
            terminal::run(&socket, self.pair.as_deref())
        } else {
            plain::run(&socket, self.pair.as_deref())
        }
    }
}

/// The socket the daemon serves when run without `--socket`.
fn default_socket() -> PathBuf {
    match crate::config::load(None, None) {
        Ok(loaded) => loaded.config.output.socket,
        Err(_) => crate::config::OutputConfig::default().socket,
    }
}

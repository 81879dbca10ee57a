//! Logs to stderr through `tracing`, at the configuration's `[log] level`.
//!
//! Logging starts before the configuration is read (its errors are logged too), at `info`; once
//! a configuration is loaded, [`apply_level`] switches to its level. The environment variable
//! `M6E_TRACK_LOG` (a full `tracing` filter, e.g. `m6e_track::reader=debug`) overrides both.
//!
//! A stderr that cannot be written (closed, `/dev/full`, a pipe whose reader has gone) loses
//! lines and never panics: the log ignores write errors, and the command line's own lines go
//! through [`say!`](crate::say) instead of `eprintln!`, which panics on them.

use std::sync::OnceLock;

use tracing_subscriber::layer::SubscriberExt;
use tracing_subscriber::util::SubscriberInitExt;
use tracing_subscriber::{reload, EnvFilter, Registry};

use crate::config::LogLevel;

/// The environment variable that overrides `[log] level`.
pub const ENV: &str = "M6E_TRACK_LOG";

static LEVEL: OnceLock<reload::Handle<EnvFilter, Registry>> = OnceLock::new();

/// Installs the stderr subscriber (once; later calls do nothing).
pub fn init() {
    let from_env = EnvFilter::try_from_env(ENV).ok();
    let overridden = from_env.is_some();
    let (filter, handle) = reload::Layer::new(from_env.unwrap_or_else(|| EnvFilter::new("info")));
    let fmt = tracing_subscriber::fmt::layer()
        .with_writer(std::io::stderr)
        .with_ansi(std::io::IsTerminal::is_terminal(&std::io::stderr()))
        // Else a failed write is reported with eprintln!, which panics on a broken stderr.
        .log_internal_errors(false);
    if tracing_subscriber::registry()
        .with(filter)
        .with(fmt)
        .try_init()
        .is_ok()
        && !overridden
    {
        let _ = LEVEL.set(handle);
    }
}

/// Logs at `level` from now on, unless `M6E_TRACK_LOG` chose the filter.
pub fn apply_level(level: LogLevel) {
    if let Some(handle) = LEVEL.get() {
        let _ = handle.reload(EnvFilter::new(level.as_str()));
    }
}

/// One line on stderr, as `eprintln!` writes it, except that a failed write is ignored.
pub fn line(args: std::fmt::Arguments<'_>) {
    use std::io::Write;
    let _ = writeln!(std::io::stderr().lock(), "{args}");
}

/// `eprintln!` that never panics: a line on stderr, lost if stderr cannot be written
/// ([`line`]).
#[macro_export]
macro_rules! say {
    ($($arg:tt)*) => {
        $crate::logging::line(format_args!($($arg)*))
    };
}

//! The service manager's side of the daemon, through the `sd-notify` crate:
//!
//! - socket activation: the listeners passed with `LISTEN_FDS` / `LISTEN_FDNAMES`
//!   (sd_listen_fds(3)); the server takes its own by name
//!   (the socket server's `Server::from_systemd`);
//! - notification: `READY=1`, `STATUS=...`, `WATCHDOG=1`, `STOPPING=1` to `$NOTIFY_SOCKET`
//!   (sd_notify(3)), and the watchdog interval from `WATCHDOG_USEC`. The daemon pings from
//!   the same event loop that runs the reader and the pipeline, so a stuck loop stops the pings.

use std::io;
use std::os::fd::RawFd;
use std::time::Duration;

use sd_notify::NotifyState;

/// The descriptors the service manager passed, with their `FileDescriptorName=` ("unknown"
/// when it named none). The variables are unset, so that no child inherits them.
pub fn listen_fds() -> io::Result<Vec<(RawFd, String)>> {
    Ok(sd_notify::listen_fds_with_names(true)?.collect())
}

/// The interval the service manager expects `WATCHDOG=1` within, if it watches this process
/// (`WATCHDOG_USEC`, and `WATCHDOG_PID` if set). Ping at half of it.
pub fn watchdog_interval() -> Option<Duration> {
    parse_watchdog_env(
        std::env::var("WATCHDOG_USEC").ok().as_deref(),
        std::env::var("WATCHDOG_PID").ok().as_deref(),
        std::process::id(),
    )
}

/// [`watchdog_interval`] from the variables' values, as sd_watchdog_enabled(3) reads them:
/// `WATCHDOG_PID` is optional, and when set must name `pid`. (The crate's own
/// `watchdog_enabled` requires it, so a watchdog set by hand with `WATCHDOG_USEC` alone would
/// never be pinged.)
pub fn parse_watchdog_env(usec: Option<&str>, pid_var: Option<&str>, pid: u32) -> Option<Duration> {
    if let Some(p) = pid_var {
        if p.trim().parse::<u32>().ok()? != pid {
            return None;
        }
    }
    let usec: u64 = usec?.trim().parse().ok()?;
    (usec > 0).then(|| Duration::from_micros(usec))
}

/// Sends sd_notify(3) messages; does nothing when not run by a service manager.
#[derive(Debug, Clone, Copy)]
pub struct Notifier {
    enabled: bool,
}

impl Notifier {
    /// To `$NOTIFY_SOCKET`; a no-op notifier when it is unset or empty.
    pub fn from_env() -> Notifier {
        Notifier {
            enabled: std::env::var_os("NOTIFY_SOCKET").is_some_and(|s| !s.is_empty()),
        }
    }

    /// A notifier that sends nothing.
    pub fn none() -> Notifier {
        Notifier { enabled: false }
    }

    fn send(&self, state: &[NotifyState]) -> io::Result<()> {
        if self.enabled {
            sd_notify::notify(false, state)
        } else {
            Ok(())
        }
    }

    /// `READY=1`: the socket is served and the reader task runs.
    pub fn ready(&self) -> io::Result<()> {
        self.send(&[NotifyState::Ready])
    }

    /// `STATUS=...`: one line for `systemctl status` (e.g. the reader state and reads/s).
    pub fn status(&self, status: &str) -> io::Result<()> {
        let one_line: String = status.chars().filter(|&c| c != '\n').collect();
        self.send(&[NotifyState::Status(&one_line)])
    }

    /// `WATCHDOG=1`: the event loop and the pipeline are alive.
    pub fn watchdog(&self) -> io::Result<()> {
        self.send(&[NotifyState::Watchdog])
    }

    /// `STOPPING=1`: shutting down.
    pub fn stopping(&self) -> io::Result<()> {
        self.send(&[NotifyState::Stopping])
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_watchdog_interval_follows_sd_watchdog_enabled() {
        let d = |usec, pid_var| parse_watchdog_env(usec, pid_var, 42);
        assert_eq!(d(Some("400000"), None), Some(Duration::from_millis(400)));
        assert_eq!(
            d(Some("400000"), Some("42")),
            Some(Duration::from_millis(400))
        );
        // Another process's watchdog, none, zero or junk: not ours.
        assert_eq!(d(Some("400000"), Some("43")), None);
        assert_eq!(d(None, Some("42")), None);
        assert_eq!(d(Some("0"), None), None);
        assert_eq!(d(Some("soon"), None), None);
        assert_eq!(d(Some("400000"), Some("x")), None);
    }
}

//! The systemd side of the daemon, by hand (both protocols are a few lines, and doing them here
//! lets tests aim them at sockets the tests own):
//!
//! - socket activation: `LISTEN_PID`, `LISTEN_FDS`, `LISTEN_FDNAMES` (sd_listen_fds(3)); the
//!   server takes its listener by name ([`crate::output::socket::Server::from_systemd`]);
//! - notification: `READY=1`, `STATUS=...`, `WATCHDOG=1`, `STOPPING=1` as datagrams to
//!   `$NOTIFY_SOCKET` (sd_notify(3)), and the watchdog interval from `WATCHDOG_USEC`;
//! - the watchdog: [`watchdog_task`] pings while the pipeline's [`Heartbeat`] moves.

use std::io;
use std::os::fd::RawFd;
use std::os::unix::net::UnixDatagram;
use std::path::PathBuf;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::Arc;
use std::time::Duration;

/// The first passed file descriptor (sd_listen_fds(3)).
pub const LISTEN_FDS_START: RawFd = 3;

/// A file descriptor passed by the service manager, with its `FileDescriptorName=`.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ListenFd {
    pub fd: RawFd,
    pub name: Option<String>,
}

/// The passed descriptors described by the three variables (`None` = unset), for process `pid`.
/// Descriptors meant for another process (`LISTEN_PID` differs) are not ours: empty. Pure.
pub fn parse_listen_env(
    listen_pid: Option<&str>,
    listen_fds: Option<&str>,
    listen_fdnames: Option<&str>,
    pid: u32,
) -> Result<Vec<ListenFd>, String> {
    let (Some(listen_pid), Some(listen_fds)) = (listen_pid, listen_fds) else {
        return Ok(Vec::new());
    };
    let for_pid: u32 = listen_pid
        .trim()
        .parse()
        .map_err(|_| format!("LISTEN_PID={listen_pid:?} is not a process id"))?;
    if for_pid != pid {
        return Ok(Vec::new());
    }
    let n: i32 = listen_fds
        .trim()
        .parse()
        .ok()
        .filter(|n| (0..=1024).contains(n))
        .ok_or_else(|| format!("LISTEN_FDS={listen_fds:?} is not a descriptor count"))?;
    let names: Vec<&str> = listen_fdnames.map_or(Vec::new(), |s| s.split(':').collect());
    if listen_fdnames.is_some() && names.len() != n as usize {
        return Err(format!(
            "LISTEN_FDNAMES names {} descriptors, LISTEN_FDS says {n}",
            names.len()
        ));
    }
    Ok((0..n)
        .map(|i| ListenFd {
            fd: LISTEN_FDS_START + i,
            name: names.get(i as usize).map(|s| s.to_string()),
        })
        .collect())
}

/// [`parse_listen_env`] on this process's environment.
pub fn listen_fds_from_env() -> Result<Vec<ListenFd>, String> {
    let var = |k: &str| std::env::var(k).ok();
    parse_listen_env(
        var("LISTEN_PID").as_deref(),
        var("LISTEN_FDS").as_deref(),
        var("LISTEN_FDNAMES").as_deref(),
        std::process::id(),
    )
}

/// The watchdog interval the service manager expects `WATCHDOG=1` within, if enabled for this
/// process (`WATCHDOG_USEC`, and `WATCHDOG_PID` if set). Send at half of it. Pure.
pub fn parse_watchdog_env(
    watchdog_usec: Option<&str>,
    watchdog_pid: Option<&str>,
    pid: u32,
) -> Option<Duration> {
    if let Some(p) = watchdog_pid {
        if p.trim().parse::<u32>().ok()? != pid {
            return None;
        }
    }
    let usec: u64 = watchdog_usec?.trim().parse().ok()?;
    (usec > 0).then(|| Duration::from_micros(usec))
}

/// [`parse_watchdog_env`] on this process's environment.
pub fn watchdog_interval() -> Option<Duration> {
    parse_watchdog_env(
        std::env::var("WATCHDOG_USEC").ok().as_deref(),
        std::env::var("WATCHDOG_PID").ok().as_deref(),
        std::process::id(),
    )
}

/// Sends sd_notify(3) messages; does nothing when not run by a service manager.
#[derive(Debug)]
pub struct Notifier {
    target: Option<(UnixDatagram, Target)>,
}

#[derive(Debug)]
enum Target {
    Path(PathBuf),
    /// Linux abstract socket (`NOTIFY_SOCKET=@name`).
    Abstract(Vec<u8>),
}

impl Notifier {
    /// From `$NOTIFY_SOCKET`; a no-op notifier when it is unset or empty.
    pub fn from_env() -> io::Result<Notifier> {
        match std::env::var_os("NOTIFY_SOCKET") {
            Some(s) if !s.is_empty() => Notifier::to(&s.to_string_lossy()),
            _ => Ok(Notifier::none()),
        }
    }

    /// To this socket address (a path, or `@name` for an abstract socket).
    pub fn to(addr: &str) -> io::Result<Notifier> {
        let target = match addr.strip_prefix('@') {
            Some(name) => Target::Abstract(name.as_bytes().to_vec()),
            None => Target::Path(PathBuf::from(addr)),
        };
        let sock = UnixDatagram::unbound()?;
        // Never block the event loop on a notification: a full receiver queue (10 datagrams by
        // default on Linux) makes a send fail with WouldBlock instead.
        sock.set_nonblocking(true)?;
        Ok(Notifier {
            target: Some((sock, target)),
        })
    }

    /// A notifier that sends nothing.
    pub fn none() -> Notifier {
        Notifier { target: None }
    }

    pub fn is_enabled(&self) -> bool {
        self.target.is_some()
    }

    /// Sends `state` (newline-separated `KEY=VALUE` lines) as one datagram.
    pub fn send(&self, state: &str) -> io::Result<()> {
        let Some((sock, target)) = &self.target else {
            return Ok(());
        };
        match target {
            Target::Path(p) => sock.send_to(state.as_bytes(), p).map(|_| ()),
            Target::Abstract(name) => {
                #[cfg(target_os = "linux")]
                {
                    use std::os::linux::net::SocketAddrExt;
                    let addr = std::os::unix::net::SocketAddr::from_abstract_name(name)?;
                    sock.send_to_addr(state.as_bytes(), &addr).map(|_| ())
                }
                #[cfg(not(target_os = "linux"))]
                {
                    let _ = name;
                    Err(io::Error::other("abstract sockets are Linux-only"))
                }
            }
        }
    }

    /// `READY=1`: the socket is served and the reader task runs.
    pub fn ready(&self) -> io::Result<()> {
        self.send("READY=1")
    }

    /// `STATUS=...`: one line for `systemctl status` (e.g. the reader state and reads/s).
    pub fn status(&self, status: &str) -> io::Result<()> {
        let one_line: String = status.chars().filter(|&c| c != '\n').collect();
        self.send(&format!("STATUS={one_line}"))
    }

    /// `WATCHDOG=1`: the event loop and the pipeline are alive.
    pub fn watchdog(&self) -> io::Result<()> {
        self.send("WATCHDOG=1")
    }

    /// `STOPPING=1`: shutting down.
    pub fn stopping(&self) -> io::Result<()> {
        self.send("STOPPING=1")
    }
}

/// Liveness the pipeline proves by calling [`Heartbeat::beat`] on every turn of its loop,
/// including the turns that only wait for an unplugged reader (a timer wakes those): waiting is
/// healthy, a stuck loop is not.
#[derive(Debug, Clone, Default)]
pub struct Heartbeat(Arc<AtomicU64>);

impl Heartbeat {
    pub fn beat(&self) {
        self.0.fetch_add(1, Ordering::Relaxed);
    }

    pub fn count(&self) -> u64 {
        self.0.load(Ordering::Relaxed)
    }
}

/// Decides each watchdog tick: ping only if the heartbeat moved since the previous tick.
#[derive(Debug, Default)]
pub struct WatchdogGate {
    last: Option<u64>,
}

impl WatchdogGate {
    pub fn should_ping(&mut self, count: u64) -> bool {
        let moved = self.last != Some(count);
        self.last = Some(count);
        moved
    }
}

/// Sends `WATCHDOG=1` every `interval / 2` while `heartbeat` keeps moving; when it stops, the
/// pings stop and systemd (`WatchdogSec=`) restarts the service. Runs until dropped: spawn it
/// with the interval from [`watchdog_interval`].
pub async fn watchdog_task(notifier: Arc<Notifier>, interval: Duration, heartbeat: Heartbeat) {
    let mut gate = WatchdogGate::default();
    let mut tick = tokio::time::interval((interval / 2).max(Duration::from_millis(1)));
    tick.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Delay);
    loop {
        tick.tick().await;
        if gate.should_ping(heartbeat.count()) {
            if let Err(e) = notifier.watchdog() {
                tracing::warn!("WATCHDOG=1 not sent: {e}");
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn watchdog_pings_only_when_the_pipeline_moved() {
        let hb = Heartbeat::default();
        let mut gate = WatchdogGate::default();
        assert!(gate.should_ping(hb.count()), "the first tick pings");
        assert!(!gate.should_ping(hb.count()), "no beat since: no ping");
        hb.beat();
        hb.beat();
        assert!(gate.should_ping(hb.count()));
        assert!(!gate.should_ping(hb.count()));
    }

    #[tokio::test]
    async fn watchdog_task_stops_pinging_when_the_heartbeat_stops() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("notify");
        let sink = UnixDatagram::bind(&path).unwrap();
        sink.set_nonblocking(true).unwrap();
        let notifier = Arc::new(Notifier::to(path.to_str().unwrap()).unwrap());
        let hb = Heartbeat::default();
        let task = tokio::spawn(watchdog_task(
            notifier,
            Duration::from_millis(40),
            hb.clone(),
        ));
        let drain = || {
            let mut n = 0;
            let mut buf = [0u8; 32];
            while let Ok(k) = sink.recv(&mut buf) {
                assert_eq!(&buf[..k], b"WATCHDOG=1");
                n += 1;
            }
            n
        };
        for _ in 0..30 {
            hb.beat();
            tokio::time::sleep(Duration::from_millis(10)).await;
        }
        assert!(drain() >= 1, "pings while the pipeline beats");
        tokio::time::sleep(Duration::from_millis(200)).await;
        drain(); // at most one tick may still have seen the last beat
        tokio::time::sleep(Duration::from_millis(200)).await;
        assert_eq!(drain(), 0, "no pings once the pipeline is stuck");
        task.abort();
    }

    #[test]
    fn listen_env_by_name_and_pid() {
        assert_eq!(parse_listen_env(None, None, None, 7), Ok(vec![]));
        assert_eq!(parse_listen_env(Some("8"), Some("1"), None, 7), Ok(vec![]));
        assert_eq!(
            parse_listen_env(Some("7"), Some("2"), Some("m6e-track:other"), 7),
            Ok(vec![
                ListenFd {
                    fd: 3,
                    name: Some("m6e-track".into())
                },
                ListenFd {
                    fd: 4,
                    name: Some("other".into())
                },
            ])
        );
        assert_eq!(
            parse_listen_env(Some("7"), Some("1"), None, 7),
            Ok(vec![ListenFd { fd: 3, name: None }])
        );
        assert!(parse_listen_env(Some("x"), Some("1"), None, 7).is_err());
        assert!(parse_listen_env(Some("7"), Some("-1"), None, 7).is_err());
        assert!(parse_listen_env(Some("7"), Some("2"), Some("one"), 7).is_err());
    }

    #[test]
    fn watchdog_env() {
        assert_eq!(
            parse_watchdog_env(Some("20000000"), None, 5),
            Some(Duration::from_secs(20))
        );
        assert_eq!(parse_watchdog_env(Some("20000000"), Some("6"), 5), None);
        assert_eq!(
            parse_watchdog_env(Some("1000"), Some("5"), 5),
            Some(Duration::from_millis(1))
        );
        assert_eq!(parse_watchdog_env(None, None, 5), None);
        assert_eq!(parse_watchdog_env(Some("0"), None, 5), None);
    }

    #[test]
    fn notifications_reach_a_fake_notify_socket() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("notify");
        let sink = UnixDatagram::bind(&path).unwrap();
        let n = Notifier::to(path.to_str().unwrap()).unwrap();
        assert!(n.is_enabled());
        n.ready().unwrap();
        n.status("reading, 170 reads/s\nsecond line").unwrap();
        n.watchdog().unwrap();
        n.stopping().unwrap();
        let mut got = Vec::new();
        let mut buf = [0u8; 256];
        for _ in 0..4 {
            let k = sink.recv(&mut buf).unwrap();
            got.push(String::from_utf8_lossy(&buf[..k]).into_owned());
        }
        assert_eq!(
            got,
            [
                "READY=1",
                "STATUS=reading, 170 reads/ssecond line",
                "WATCHDOG=1",
                "STOPPING=1"
            ]
        );
        Notifier::none().ready().unwrap();
    }

    #[cfg(target_os = "linux")]
    #[test]
    fn notifications_reach_an_abstract_socket() {
        use std::os::linux::net::SocketAddrExt;
        let name = format!("m6e-track-test-{}", std::process::id());
        let addr = std::os::unix::net::SocketAddr::from_abstract_name(name.as_bytes()).unwrap();
        let sink = UnixDatagram::bind_addr(&addr).unwrap();
        Notifier::to(&format!("@{name}")).unwrap().ready().unwrap();
        let mut buf = [0u8; 64];
        let k = sink.recv(&mut buf).unwrap();
        assert_eq!(&buf[..k], b"READY=1");
    }
}

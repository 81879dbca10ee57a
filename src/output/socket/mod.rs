//! The UNIX socket server: NDJSON objects to any number of clients, one-line requests back
//! (docs/interfaces.md "Output objects"; requests in [`super::request`]).
//!
//! - Every client first gets `VERSION`, then by default `DIST`, `PAIR`, `DEVICE` and `STATUS`;
//!   `READ` and a pair filter on request (`?WATCH=`); `?POLL;` answers with the last `DIST` of
//!   each pair, `?DEVICES;` with the known readers.
//! - [`Server::publish`] never waits: it serialises the object once and, for each client that
//!   wants it and has nothing queued, writes it to the socket there and then (non-blocking:
//!   the line is readable before `publish` returns, with no task in between). What does not fit goes to the client's own queue of at most
//!   `queue` objects, which the client's task writes as the socket takes it. A client that
//!   does not read fills the kernel's socket buffer and then its queue; from then on it misses
//!   objects, counted exactly, until its queue has drained to half; then it gets
//!   `LAG {"dropped":n}` and the stream resumes. A client that misses more than `max_dropped`
//!   objects in a row is disconnected. Nobody else is slowed.
//! - Requests: lines of at most [`MAX_LINE`](super::request::MAX_LINE) bytes. A longer line gets `ERROR` and is skipped up
//!   to its newline (never buffered); a bad request gets `ERROR`; the client stays. While a
//!   client's queue is full its requests are not read (so requests cannot grow the queue either).
//! - One client's connection (its socket, queue, requests and task) is in `client.rs`.
//! - At most `max_clients` clients, `max_clients_per_uid` of one account ([`admission`]); the
//!   next gets one `ERROR` line and is closed.
//! - The socket file gets mode 0660, and is never seen with a wider one: it is bound in a
//!   private directory beside its path, set to its mode there, and renamed into place.
//!   [`Server::bind`] removes a stale socket file (nobody answers a connect), refuses one a
//!   live daemon serves, and refuses symlinks and non-sockets.
//!   [`Server::from_systemd`] takes a socket-activated listener by its `FileDescriptorName=`.

use std::collections::BTreeMap;
use std::io;
use std::os::fd::{FromRawFd, RawFd};
use std::os::unix::fs::{DirBuilderExt, FileTypeExt, MetadataExt, PermissionsExt};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::{Arc, Mutex};
use std::time::Duration;

use tokio::net::UnixListener;
use tokio::sync::watch;
use tokio::task::{JoinHandle, JoinSet};

use self::admission::{Admission, Limits};
use self::client::{ClientSocket, Peer, Registered};
use super::objects::{Device, Dist, Object};
use crate::config::OutputConfig;

pub mod admission;
mod client;

/// Mode of the socket file: the daemon's user and group read and write.
pub const SOCKET_MODE: u32 = 0o660;

/// The `FileDescriptorName=` of `systemd/m6e-track.socket`.
pub const FD_NAME: &str = "m6e-track";

/// Per-client bounds.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ServerOptions {
    /// Objects queued per client before it starts missing objects.
    pub queue: usize,
    /// A client that misses more than this many objects in a row is disconnected.
    pub max_dropped: u64,
    /// Clients at once, in all and per account ([`admission`]).
    pub limits: Limits,
}

impl Default for ServerOptions {
    fn default() -> Self {
        ServerOptions::from(&OutputConfig::default())
    }
}

impl From<&OutputConfig> for ServerOptions {
    fn from(o: &OutputConfig) -> Self {
        ServerOptions {
            queue: o.client_queue.max(1),
            max_dropped: o.client_max_dropped,
            limits: Limits {
                max_clients: o.max_clients.max(1),
                max_clients_per_uid: o.max_clients_per_uid.max(1),
            },
        }
    }
}

/// Why the socket could not be served.
#[derive(Debug, thiserror::Error)]
pub enum SocketError {
    #[error("{0}: is a symbolic link; refusing to serve a socket there")]
    Symlink(PathBuf),
    #[error("{0}: exists and is not a socket; refusing to replace it")]
    NotSocket(PathBuf),
    #[error(
        "{path}: its directory {} is writable by anyone and not sticky (mode {mode:04o}): \
         anyone could replace the socket; refusing to serve it there (use a directory only \
         the daemon may write, or one with the sticky bit, as /tmp)", dir.display()
    )]
    InsecureDir {
        path: PathBuf,
        dir: PathBuf,
        mode: u32,
    },
    #[error("{path}: the socket's directory {} does not exist", dir.display())]
    NoDir { path: PathBuf, dir: PathBuf },
    #[error("{0}: a live daemon already serves this socket")]
    InUse(PathBuf),
    #[error("{path}: {source}")]
    Io { path: PathBuf, source: io::Error },
    #[error("socket activation: {0}")]
    Activation(String),
}

impl SocketError {
    /// The configured path cannot be served as it is: retrying cannot help (the daemon exits
    /// with status 2, which the service unit does not restart).
    pub fn is_config(&self) -> bool {
        matches!(
            self,
            SocketError::Symlink(_)
                | SocketError::NotSocket(_)
                | SocketError::InsecureDir { .. }
                | SocketError::NoDir { .. }
        )
    }
}

fn io_err(path: &Path) -> impl FnOnce(io::Error) -> SocketError + '_ {
    move |source| SocketError::Io {
        path: path.to_path_buf(),
        source,
    }
}

/// What the client filter needs to know about a published object.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Kind {
    Dist,
    Pair,
    Device,
    Status,
    Read,
}

/// A published object, serialised once for all clients.
#[derive(Debug)]
struct Line {
    kind: Kind,
    pair: Option<String>,
    /// Compact JSON and `\n`.
    bytes: Box<[u8]>,
}

#[derive(Default)]
struct State {
    last_dist: BTreeMap<String, Dist>,
    devices: BTreeMap<String, Device>,
}

struct Shared {
    state: Mutex<State>,
    /// The connected clients, and where [`Server::publish`] serialises under the same lock.
    peers: Mutex<Peers>,
    clients: AtomicUsize,
    /// Clients whose policy asks for `READ`: with none, reads are not even serialised (nor
    /// made, by a daemon that asks [`Server::reads_wanted`]).
    readers: Arc<AtomicUsize>,
    opts: ServerOptions,
}

#[derive(Default)]
struct Peers {
    /// In the order they connected.
    list: Vec<Arc<Peer>>,
    /// The line being published (kept: no allocation per object).
    scratch: Vec<u8>,
}

impl Shared {
    fn new(opts: ServerOptions) -> Shared {
        Shared {
            state: Mutex::new(State::default()),
            peers: Mutex::new(Peers::default()),
            clients: AtomicUsize::new(0),
            readers: Arc::new(AtomicUsize::new(0)),
            opts,
        }
    }
}

/// See [`Server::reads_wanted`].
#[derive(Debug, Clone)]
pub struct ReadsWanted(Arc<AtomicUsize>);

impl ReadsWanted {
    pub fn now(&self) -> bool {
        self.0.load(Ordering::SeqCst) > 0
    }
}

/// The running server. Dropping it stops it too; [`Server::shutdown`] also waits for the tasks.
pub struct Server {
    shared: Arc<Shared>,
    shutdown: watch::Sender<bool>,
    accept: Option<JoinHandle<()>>,
    /// The socket file we created, with its inode, to remove at shutdown if it is still ours.
    bound: Option<(PathBuf, u64, u64)>,
}

impl Server {
    /// Serves a socket at `path` (mode 0660). Must be called inside a tokio runtime.
    pub fn bind(path: &Path, opts: ServerOptions) -> Result<Server, SocketError> {
        prepare_path(path)?;
        let listener = bind_private(path)?;
        let meta = std::fs::symlink_metadata(path).map_err(io_err(path))?;
        let mut server = Server::start(listener, opts);
        server.bound = Some((path.to_path_buf(), meta.dev(), meta.ino()));
        Ok(server)
    }

    /// The listener systemd passed under `name` ([`FD_NAME`] for our socket unit); `Ok(None)`
    /// when the process was not socket-activated. A single unnamed descriptor is accepted too.
    pub fn from_systemd(name: &str, opts: ServerOptions) -> Result<Option<Server>, SocketError> {
        let fds = crate::systemd::listen_fds()
            .map_err(|e| SocketError::Activation(format!("LISTEN_FDS: {e}")))?;
        if fds.is_empty() {
            return Ok(None);
        }
        let fd = match fds.iter().find(|(_, n)| n == name) {
            Some(&(fd, _)) => fd,
            None if fds.len() == 1 && fds[0].1 == "unknown" => fds[0].0,
            None => {
                let names: Vec<_> = fds.iter().map(|(_, n)| n.clone()).collect();
                return Err(SocketError::Activation(format!(
                    "no descriptor named {name:?} (passed: {names:?}); set FileDescriptorName={name}"
                )));
            }
        };
        let listener = listener_from_fd(fd)?;
        Server::from_listener(listener, opts).map(Some)
    }

    /// Serves an already bound and listening socket (e.g. passed in by a supervisor).
    pub fn from_listener(
        listener: std::os::unix::net::UnixListener,
        opts: ServerOptions,
    ) -> Result<Server, SocketError> {
        let path = PathBuf::from("<listener>");
        listener.set_nonblocking(true).map_err(io_err(&path))?;
        let listener = UnixListener::from_std(listener).map_err(io_err(&path))?;
        Ok(Server::start(listener, opts))
    }

    fn start(listener: UnixListener, opts: ServerOptions) -> Server {
        let shared = Arc::new(Shared::new(opts));
        let (shutdown, shutdown_rx) = watch::channel(false);
        let accept = tokio::spawn(accept_loop(listener, shared.clone(), shutdown_rx));
        Server {
            shared,
            shutdown,
            accept: Some(accept),
            bound: None,
        }
    }

    /// Hands `obj` to every client that wants it, without waiting for any. Only the data classes
    /// are published (`DIST`, `PAIR`, `DEVICE`, `STATUS`, `READ`); others are ignored. The last
    /// `DIST` of each pair and every `DEVICE` are kept for `?POLL;` and `?DEVICES;`.
    pub fn publish(&self, obj: &Object) {
        let (kind, pair) = {
            let mut state = self.shared.state.lock().expect("state lock");
            match obj {
                Object::Dist(d) => {
                    match state.last_dist.get_mut(&d.pair) {
                        Some(last) => last.clone_from(d),
                        None => {
                            state.last_dist.insert(d.pair.clone(), d.clone());
                        }
                    }
                    (Kind::Dist, Some(d.pair.as_str()))
                }
                Object::Pair(p) => (Kind::Pair, Some(p.pair.as_str())),
                Object::Device(d) => {
                    state.devices.insert(d.path.clone(), d.clone());
                    (Kind::Device, None)
                }
                Object::Status(_) => (Kind::Status, None),
                Object::Read(_) => (Kind::Read, None),
                _ => return,
            }
        };
        if self.shared.clients.load(Ordering::SeqCst) == 0
            || (kind == Kind::Read && self.shared.readers.load(Ordering::SeqCst) == 0)
        {
            return;
        }
        let mut peers = self.shared.peers.lock().expect("peers lock");
        let Peers {
            list,
            scratch: bytes,
        } = &mut *peers;
        bytes.clear();
        obj.write_json(bytes);
        bytes.push(b'\n');
        let bytes: &[u8] = bytes;
        // Made once, for the clients that must queue the line.
        let mut queued: Option<Arc<Line>> = None;
        for peer in list.iter() {
            let mut c = peer.conn.lock().expect("conn lock");
            let line = || {
                queued
                    .get_or_insert_with(|| {
                        Arc::new(Line {
                            kind,
                            pair: pair.map(str::to_string),
                            bytes: bytes.into(),
                        })
                    })
                    .clone()
            };
            if c.deliver(
                &peer.stream,
                kind,
                pair,
                bytes,
                line,
                self.shared.opts.max_dropped,
            ) {
                peer.queued.notify_one();
            }
        }
    }

    /// Whether some client asks for `READ` objects now, to ask before making one: every tag
    /// read would otherwise cost a `READ` object (its EPC in hex, its time) nobody reads.
    pub fn reads_wanted(&self) -> ReadsWanted {
        ReadsWanted(self.shared.readers.clone())
    }

    /// Clients connected now.
    pub fn clients(&self) -> usize {
        self.shared.clients.load(Ordering::SeqCst)
    }

    /// The socket file this server created, if it bound one.
    pub fn path(&self) -> Option<&Path> {
        self.bound.as_ref().map(|(p, _, _)| p.as_path())
    }

    /// Stops accepting, hands each client what was published before (as far as it takes it
    /// within 0.5 s: the daemon's last `DEVICE`), disconnects the clients, waits (at most
    /// about 1 s) for the tasks, and
    /// removes the socket file if it created it and it is still the same file.
    pub async fn shutdown(mut self) {
        let _ = self.shutdown.send(true);
        if let Some(accept) = self.accept.take() {
            let _ = accept.await;
        }
        self.remove_socket_file();
    }

    fn remove_socket_file(&mut self) {
        if let Some((path, dev, ino)) = self.bound.take() {
            if let Ok(m) = std::fs::symlink_metadata(&path) {
                if m.dev() == dev && m.ino() == ino {
                    let _ = std::fs::remove_file(&path);
                }
            }
        }
    }
}

impl Drop for Server {
    fn drop(&mut self) {
        let _ = self.shutdown.send(true);
        self.remove_socket_file();
    }
}

/// Refuses a directory anyone may write that is not sticky, symlinks, non-sockets and live
/// sockets at `path`; removes a stale socket file.
fn prepare_path(path: &Path) -> Result<(), SocketError> {
    // In such a directory anyone can swap the socket for a symlink between the checks below
    // and the chmod after bind (which follows symlinks), or remove it under a running daemon.
    let dir = match path.parent() {
        Some(d) if !d.as_os_str().is_empty() => d,
        _ => Path::new("."),
    };
    let mode = match std::fs::metadata(dir) {
        Ok(m) => m.mode(),
        Err(e) if e.kind() == io::ErrorKind::NotFound => {
            return Err(SocketError::NoDir {
                path: path.to_path_buf(),
                dir: dir.to_path_buf(),
            })
        }
        Err(e) => return Err(io_err(dir)(e)),
    };
    if mode & 0o002 != 0 && mode & 0o1000 == 0 {
        return Err(SocketError::InsecureDir {
            path: path.to_path_buf(),
            dir: dir.to_path_buf(),
            mode: mode & 0o7777,
        });
    }
    let meta = match std::fs::symlink_metadata(path) {
        Ok(m) => m,
        Err(e) if e.kind() == io::ErrorKind::NotFound => return Ok(()),
        Err(e) => return Err(io_err(path)(e)),
    };
    let ft = meta.file_type();
    if ft.is_symlink() {
        return Err(SocketError::Symlink(path.to_path_buf()));
    }
    if !ft.is_socket() {
        return Err(SocketError::NotSocket(path.to_path_buf()));
    }
    match std::os::unix::net::UnixStream::connect(path) {
        Ok(_) => Err(SocketError::InUse(path.to_path_buf())),
        Err(e) if e.kind() == io::ErrorKind::ConnectionRefused => {
            tracing::info!("{}: removing a stale socket file", path.display());
            match std::fs::remove_file(path) {
                Err(e) if e.kind() != io::ErrorKind::NotFound => Err(io_err(path)(e)),
                _ => Ok(()),
            }
        }
        Err(e) => Err(io_err(path)(e)),
    }
}

/// Binds `path` so that it is never visible with a wider mode than [`SOCKET_MODE`], whatever
/// the umask (which is shared by all threads, so it is not changed): the socket is bound in a
/// new directory of mode 0700 beside `path` (on the same file system), set to its mode there,
/// and renamed into place; the directory is removed.
fn bind_private(path: &Path) -> Result<UnixListener, SocketError> {
    let dir = match path.parent() {
        Some(d) if !d.as_os_str().is_empty() => d,
        _ => Path::new("."),
    };
    let name = path.file_name().unwrap_or_default().to_string_lossy();
    let private = (0..100)
        .find_map(|i| {
            let p = dir.join(format!(".{name}.{}.{i}", std::process::id()));
            match std::fs::DirBuilder::new().mode(0o700).create(&p) {
                Ok(()) => Some(Ok(p)),
                Err(e) if e.kind() == io::ErrorKind::AlreadyExists => None,
                Err(e) => Some(Err(e)),
            }
        })
        .unwrap_or_else(|| Err(io::Error::from(io::ErrorKind::AlreadyExists)))
        .map_err(io_err(path))?;
    let inner = private.join("s");
    let bound = (|| {
        let listener = UnixListener::bind(&inner)?;
        std::fs::set_permissions(&inner, std::fs::Permissions::from_mode(SOCKET_MODE))?;
        std::fs::rename(&inner, path)?;
        Ok(listener)
    })();
    let _ = std::fs::remove_file(&inner);
    let _ = std::fs::remove_dir(&private);
    bound.map_err(io_err(path))
}

/// A passed descriptor as a listener, after checking it is a socket.
fn listener_from_fd(fd: RawFd) -> Result<std::os::unix::net::UnixListener, SocketError> {
    // SAFETY: fstat and fcntl on a descriptor number only read/modify its flags; a closed or
    // invalid one makes them fail, which is checked.
    let is_socket = unsafe {
        let mut st: libc::stat = std::mem::zeroed();
        libc::fstat(fd, &mut st) == 0 && (st.st_mode & libc::S_IFMT) == libc::S_IFSOCK
    };
    if !is_socket {
        return Err(SocketError::Activation(format!(
            "descriptor {fd} is not a socket"
        )));
    }
    // SAFETY: the service manager passed us this descriptor to own (sd_listen_fds(3)), and it
    // is taken once: the environment names it only for this process.
    Ok(unsafe { std::os::unix::net::UnixListener::from_raw_fd(fd) })
}

async fn accept_loop(
    listener: UnixListener,
    shared: Arc<Shared>,
    mut shutdown: watch::Receiver<bool>,
) {
    let mut clients = JoinSet::new();
    let admission = Admission::new(shared.opts.limits);
    let mut refused = 0u64;
    loop {
        tokio::select! {
            _ = shutdown.changed() => break,
            r = listener.accept() => match r {
                Ok((stream, _)) => {
                    if admission::gone_already(&stream) {
                        continue;
                    }
                    let uid = stream.peer_cred().ok().map(|c| c.uid());
                    let mut admitted = admission.admit(uid);
                    if admitted.is_err() {
                        // Clients that have just hung up may still hold places: let their
                        // tasks end, then ask once more.
                        while clients.try_join_next().is_some() {}
                        tokio::task::yield_now().await;
                        while clients.try_join_next().is_some() {}
                        admitted = admission.admit(uid);
                    }
                    let slot = match admitted {
                        Ok(slot) => slot,
                        Err(why) => {
                            // Logged at the 1st, 2nd, 4th, 8th... refusal: a flood does not
                            // flood the log.
                            refused += 1;
                            if refused.is_power_of_two() {
                                tracing::warn!("socket client refused: {why} ({refused} so far)");
                            }
                            admission::refuse(&stream, &why);
                            continue;
                        }
                    };
                    match ClientSocket::new(stream) {
                        Ok(stream) => {
                            let reg = Registered::new(shared.clone(), stream);
                            let shutdown = shutdown.clone();
                            clients.spawn(async move {
                                let _slot = slot;
                                client::run(reg, shutdown).await
                            });
                        }
                        Err(e) => tracing::warn!("socket client not served: {e}"),
                    }
                }
                Err(e) => {
                    // E.g. out of descriptors: keep serving the others, try again shortly.
                    tracing::warn!("socket accept failed: {e}");
                    tokio::time::sleep(Duration::from_millis(100)).await;
                }
            },
            Some(_) = clients.join_next(), if !clients.is_empty() => {}
        }
    }
    let _ = tokio::time::timeout(Duration::from_secs(1), async {
        while clients.join_next().await.is_some() {}
    })
    .await;
    clients.abort_all();
}

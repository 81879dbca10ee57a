//! The UNIX socket server: NDJSON objects to any number of clients, one-line requests back
//! (DESIGN.md "Output objects"; requests in [`super::request`]).
//!
//! - Every client first gets `VERSION`, then by default `DIST`, `PAIR`, `DEVICE` and `STATUS`;
//!   `READ` and a pair filter on request (`?WATCH=`); `?POLL;` answers with the last `DIST` of
//!   each pair, `?DEVICES;` with the known readers.
//! - [`Server::publish`] never waits: it serialises the object once and, for each client that
//!   wants it and has nothing queued, writes it to the socket there and then (non-blocking:
//!   the line is readable before `publish` returns, with no task in between; this is the
//!   latency path of issue 6). What does not fit goes to the client's own queue of at most
//!   `queue` objects, which the client's task writes as the socket takes it. A client that
//!   does not read fills the kernel's socket buffer and then its queue; from then on it misses
//!   objects, counted exactly, until its queue has drained to half; then it gets
//!   `LAG {"dropped":n}` and the stream resumes. A client that misses more than `max_dropped`
//!   objects in a row is disconnected. Nobody else is slowed.
//! - Requests: lines of at most [`MAX_LINE`] bytes. A longer line gets `ERROR` and is skipped up
//!   to its newline (never buffered); a bad request gets `ERROR`; the client stays. While a
//!   client's queue is full its requests are not read (so requests cannot grow the queue either).
//! - The socket file gets mode 0660. [`Server::bind`] removes a stale socket file (nobody answers
//!   a connect), refuses one a live daemon serves, and refuses symlinks and non-sockets.
//!   [`Server::from_systemd`] takes a socket-activated listener by its `FileDescriptorName=`.

use std::collections::{BTreeMap, VecDeque};
use std::io::{self, Read, Write};
use std::os::fd::{AsRawFd, FromRawFd, OwnedFd, RawFd};
use std::os::unix::fs::{FileTypeExt, MetadataExt, PermissionsExt};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::{Arc, Mutex};
use std::time::Duration;

use tokio::io::unix::AsyncFd;
use tokio::io::Interest;
use tokio::net::{UnixListener, UnixStream};
use tokio::sync::{watch, Notify};
use tokio::task::{JoinHandle, JoinSet};

use super::objects::{Device, Devices, Dist, ErrorObj, Lag, Object, Poll, Version};
use super::request::{self, Policy, Request, MAX_LINE};
use crate::config::OutputConfig;

/// Mode of the socket file: the daemon's user and group read and write.
pub const SOCKET_MODE: u32 = 0o660;

/// How often a client that shut its sending side is asked whether it has closed.
const HANGUP_CHECK: Duration = Duration::from_millis(100);
/// At shutdown, how long each client may take to receive what is queued for it.
const SHUTDOWN_FLUSH: Duration = Duration::from_millis(500);

/// The `FileDescriptorName=` of `systemd/m6e-track.socket`.
pub const FD_NAME: &str = "m6e-track";

/// Per-client bounds.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ServerOptions {
    /// Objects queued per client before it starts missing objects.
    pub queue: usize,
    /// A client that misses more than this many objects in a row is disconnected.
    pub max_dropped: u64,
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
            SocketError::Symlink(_) | SocketError::NotSocket(_) | SocketError::InsecureDir { .. }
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
    /// The connected clients, in the order they connected.
    peers: Mutex<Vec<Arc<Peer>>>,
    clients: AtomicUsize,
    /// Clients whose policy asks for `READ`: with none, reads are not even serialised (nor
    /// made, by a daemon that asks [`Server::reads_wanted`]).
    readers: Arc<AtomicUsize>,
    opts: ServerOptions,
    /// Where [`Server::publish`] serialises (kept: no allocation per object).
    scratch: Mutex<Vec<u8>>,
}

impl Shared {
    fn new(opts: ServerOptions) -> Shared {
        Shared {
            state: Mutex::new(State::default()),
            peers: Mutex::new(Vec::new()),
            clients: AtomicUsize::new(0),
            readers: Arc::new(AtomicUsize::new(0)),
            opts,
            scratch: Mutex::new(Vec::with_capacity(512)),
        }
    }
}

/// A client's socket. Registered with the reactor for reading only: lines go out from
/// [`Server::publish`] by a plain non-blocking write, and a registration for writing too would
/// wake the daemon each time the client has read a line (a writable edge), one wake-up per
/// object for nothing (issue 6). Only while lines wait in the client's queue does its task
/// register a second descriptor of the socket for writing ([`ClientSocket::writer`]).
struct ClientSocket {
    io: AsyncFd<std::os::unix::net::UnixStream>,
}

impl ClientSocket {
    fn new(stream: UnixStream) -> io::Result<ClientSocket> {
        let std = stream.into_std()?;
        std.set_nonblocking(true)?;
        Ok(ClientSocket {
            // SAFETY: the AsyncFd owns the stream, so the descriptor stays open as long as it
            // is registered.
            io: unsafe { AsyncFd::register_with_interest(std, Interest::READABLE) }?,
        })
    }

    fn try_write(&self, bytes: &[u8]) -> io::Result<usize> {
        self.io.get_ref().write(bytes)
    }

    /// A request's bytes; `Ok(None)` when there are none after all (readiness cleared).
    async fn read(&self, buf: &mut [u8]) -> io::Result<Option<usize>> {
        let mut guard = self.io.readable().await?;
        match guard.try_io(|s| s.get_ref().read(buf)) {
            Ok(r) => r.map(Some),
            Err(_would_block) => Ok(None),
        }
    }

    /// The same socket under a second descriptor, registered for writing only.
    fn writer(&self) -> io::Result<AsyncFd<OwnedFd>> {
        // SAFETY: F_DUPFD_CLOEXEC on a descriptor this socket keeps open; the new descriptor
        // is checked and then owned by the OwnedFd.
        let fd = unsafe { libc::fcntl(self.raw_fd(), libc::F_DUPFD_CLOEXEC, 0) };
        if fd < 0 {
            return Err(io::Error::last_os_error());
        }
        // SAFETY: `fd` was just returned by fcntl and nothing else owns it.
        let fd = unsafe { OwnedFd::from_raw_fd(fd) };
        // SAFETY: the AsyncFd owns the descriptor: open as long as it is registered.
        Ok(unsafe { AsyncFd::register_with_interest(fd, Interest::WRITABLE) }?)
    }

    fn raw_fd(&self) -> RawFd {
        self.io.get_ref().as_raw_fd()
    }
}

/// One connected client, shared by its task and [`Server::publish`].
struct Peer {
    stream: ClientSocket,
    conn: Mutex<Conn>,
    /// `publish` queued the first line after an empty queue, or the client missed too much:
    /// the task has something to do. Not signalled when a line went straight out.
    queued: Notify,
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
        let listener = UnixListener::bind(path).map_err(io_err(path))?;
        std::fs::set_permissions(path, std::fs::Permissions::from_mode(SOCKET_MODE))
            .map_err(io_err(path))?;
        let meta = std::fs::symlink_metadata(path).map_err(io_err(path))?;
        let mut server = Server::start(listener, opts);
        server.bound = Some((path.to_path_buf(), meta.dev(), meta.ino()));
        Ok(server)
    }

    /// The listener systemd passed under `name` ([`FD_NAME`] for our socket unit); `Ok(None)`
    /// when the process was not socket-activated. A single unnamed descriptor is accepted too.
    pub fn from_systemd(name: &str, opts: ServerOptions) -> Result<Option<Server>, SocketError> {
        let fds = crate::systemd::listen_fds_from_env().map_err(SocketError::Activation)?;
        if fds.is_empty() {
            return Ok(None);
        }
        let fd = match fds.iter().find(|f| f.name.as_deref() == Some(name)) {
            Some(f) => f.fd,
            None if fds.len() == 1 && fds[0].name.is_none() => fds[0].fd,
            None => {
                let names: Vec<_> = fds.iter().filter_map(|f| f.name.clone()).collect();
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
        let peers = self.shared.peers.lock().expect("peers lock");
        let mut bytes = self.shared.scratch.lock().expect("scratch lock");
        bytes.clear();
        obj.write_json(&mut bytes);
        bytes.push(b'\n');
        // Made once, for the clients that must queue the line.
        let mut queued: Option<Arc<Line>> = None;
        for peer in peers.iter() {
            let mut c = peer.conn.lock().expect("conn lock");
            let line = || {
                queued
                    .get_or_insert_with(|| {
                        Arc::new(Line {
                            kind,
                            pair: pair.map(str::to_string),
                            bytes: bytes.as_slice().into(),
                        })
                    })
                    .clone()
            };
            if c.deliver(
                &peer.stream,
                kind,
                pair,
                &bytes,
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
    let mode = std::fs::metadata(dir).map_err(io_err(dir))?.mode();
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

/// After reading end of file: did the peer close its socket, not only shut its sending side?
/// Asked of the kernel (`poll` with no wait: `POLLHUP` once both directions are shut), not of
/// tokio's cached readiness, which may not have seen the hang-up yet: a client that closed
/// would then have been kept, its task and descriptor held, until an object it wanted failed
/// to write (forever if it watched nothing).
fn peer_closed(stream: &ClientSocket) -> bool {
    let mut pfd = libc::pollfd {
        fd: stream.raw_fd(),
        events: libc::POLLOUT,
        revents: 0,
    };
    // SAFETY: one pollfd on a descriptor `stream` owns and keeps open for the call; timeout 0.
    let n = unsafe { libc::poll(&mut pfd, 1, 0) };
    n < 0 || pfd.revents & (libc::POLLHUP | libc::POLLERR) != 0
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
    unsafe {
        libc::fcntl(fd, libc::F_SETFD, libc::FD_CLOEXEC);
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
    loop {
        tokio::select! {
            _ = shutdown.changed() => break,
            r = listener.accept() => match r {
                Ok((stream, _)) => match ClientSocket::new(stream) {
                    Ok(stream) => {
                        let reg = Registered::new(shared.clone(), stream);
                        clients.spawn(client(reg, shutdown.clone()));
                    }
                    Err(e) => tracing::warn!("socket client not served: {e}"),
                },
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

/// One queued line: a published object shared by all clients, or this client's own reply.
enum Out {
    Shared(Arc<Line>),
    Own(Box<[u8]>),
}

impl Out {
    fn bytes(&self) -> &[u8] {
        match self {
            Out::Shared(l) => &l.bytes,
            Out::Own(b) => b,
        }
    }
}

struct Conn {
    out: VecDeque<Out>,
    /// Bytes of `out.front()` already written.
    off: usize,
    policy: Policy,
    /// Objects missed since the client last caught up.
    missed: u64,
    /// Missing objects until the queue has drained to half.
    lagging: bool,
    inbuf: Vec<u8>,
    /// Skipping the rest of an over-long request line.
    discarding: bool,
    /// False after the client shut down its sending side.
    reading: bool,
    /// A write from [`Server::publish`] failed (the client is gone): the task ends.
    broken: bool,
    cap: usize,
}

/// A client in the list of peers and counted in `clients` (and in `readers` while it asks for
/// reads), from its accept until this is dropped, however its task ends (or if it never ran).
struct Registered {
    shared: Arc<Shared>,
    peer: Arc<Peer>,
    reads: bool,
}

impl Registered {
    fn new(shared: Arc<Shared>, stream: ClientSocket) -> Registered {
        // The banner first: everything published from now on goes after it.
        let mut conn = Conn::new(shared.opts.queue);
        conn.push_own(&Object::Version(Version::current()));
        let peer = Arc::new(Peer {
            stream,
            conn: Mutex::new(conn),
            queued: Notify::new(),
        });
        shared.clients.fetch_add(1, Ordering::SeqCst);
        shared.peers.lock().expect("peers lock").push(peer.clone());
        Registered {
            shared,
            peer,
            reads: false,
        }
    }
}

impl Drop for Registered {
    fn drop(&mut self) {
        self.shared
            .peers
            .lock()
            .expect("peers lock")
            .retain(|p| !Arc::ptr_eq(p, &self.peer));
        self.shared.clients.fetch_sub(1, Ordering::SeqCst);
        if self.reads {
            self.shared.readers.fetch_sub(1, Ordering::SeqCst);
        }
    }
}

/// A client's task: writes what [`Server::publish`] queued for it as the socket takes it,
/// reads its requests, and hangs up on it when it is gone or misses too much.
async fn client(mut reg: Registered, mut shutdown: watch::Receiver<bool>) {
    let shared = reg.shared.clone();
    let peer = reg.peer.clone();
    let stream = &peer.stream;
    let mut buf = vec![0u8; MAX_LINE];
    let mut hangup_check: Option<tokio::time::Interval> = None;
    // Registered for writing while lines are queued (see [`ClientSocket`]).
    let mut writer: Option<AsyncFd<OwnedFd>> = None;
    loop {
        let (pending, may_read) = {
            let c = peer.conn.lock().expect("conn lock");
            if c.broken {
                break;
            }
            if c.missed > shared.opts.max_dropped {
                tracing::info!(
                    "socket client missed {} objects in a row: disconnected",
                    c.missed
                );
                break;
            }
            (!c.out.is_empty(), c.reading && c.out.len() < c.cap)
        };
        if !pending {
            writer = None;
        } else if writer.is_none() {
            match stream.writer() {
                Ok(w) => writer = Some(w),
                Err(e) => {
                    tracing::warn!("socket client: {e}: disconnected");
                    break;
                }
            }
        }
        tokio::select! {
            biased;
            _ = shutdown.changed() => {
                // Hand over what was published before the stop (the daemon's last DEVICE,
                // say) if the client takes it within a short while.
                if let Some(w) = &writer {
                    let _ = tokio::time::timeout(SHUTDOWN_FLUSH, async {
                        while !peer.conn.lock().expect("conn lock").out.is_empty() {
                            if !flush_when_writable(w, &peer).await {
                                break;
                            }
                        }
                    })
                    .await;
                }
                break;
            }
            ok = async { flush_when_writable(writer.as_ref().unwrap(), &peer).await }, if pending => {
                if !ok {
                    break;
                }
                peer.conn.lock().expect("conn lock").resume_if_caught_up();
            }
            r = stream.read(&mut buf), if may_read => match r {
                Ok(None) => {}
                Ok(Some(0)) => {
                    peer.conn.lock().expect("conn lock").reading = false;
                    // Closed, not only shut for sending (`socat` after its input ends): hang
                    // up now. Otherwise a client with nothing queued (or watching nothing)
                    // would hold its task and descriptor until the next object it wants
                    // fails to write, perhaps never.
                    if peer_closed(stream) {
                        break;
                    }
                    // Only its sending side, so far (or the close is on its way: tokio's write
                    // half shuts down before the socket is closed). Look again now and then;
                    // nothing else would wake this task for a client that watches nothing.
                    hangup_check = Some(tokio::time::interval(HANGUP_CHECK));
                }
                Ok(Some(n)) => {
                    let mut c = peer.conn.lock().expect("conn lock");
                    c.on_bytes(&buf[..n], &shared);
                    reg.reads = c.policy.reads;
                }
                Err(_) => break,
            },
            _ = async { hangup_check.as_mut().unwrap().tick().await }, if hangup_check.is_some() => {
                if peer_closed(stream) {
                    break;
                }
            }
            () = peer.queued.notified() => {}
        }
    }
}

/// Waits until the socket takes bytes, then writes what is queued as far as it goes. False
/// when the client is gone.
async fn flush_when_writable(writer: &AsyncFd<OwnedFd>, peer: &Peer) -> bool {
    let Ok(mut guard) = writer.writable().await else {
        return false;
    };
    let mut c = peer.conn.lock().expect("conn lock");
    if c.flush(&peer.stream).is_err() {
        return false;
    }
    if !c.out.is_empty() {
        // The socket would block: wait for the next writable edge.
        guard.clear_ready();
    }
    true
}

impl Conn {
    fn new(cap: usize) -> Conn {
        Conn {
            out: VecDeque::with_capacity(cap.min(4096)),
            off: 0,
            policy: Policy::default(),
            missed: 0,
            lagging: false,
            inbuf: Vec::new(),
            discarding: false,
            reading: true,
            broken: false,
            cap,
        }
    }

    fn push_own(&mut self, obj: &Object) {
        let mut bytes = obj.to_json().into_bytes();
        bytes.push(b'\n');
        self.out.push_back(Out::Own(bytes.into_boxed_slice()));
    }

    fn wants(&self, kind: Kind, pair: Option<&str>) -> bool {
        let p = &self.policy;
        p.enable
            && match kind {
                Kind::Dist | Kind::Pair => pair.map_or(true, |n| p.watches_pair(n)),
                Kind::Device | Kind::Status => true,
                Kind::Read => p.reads,
            }
    }

    /// A published line, if this client wants it: written to the socket at once when nothing
    /// is queued before it (a short write queues the rest), else queued ([`Conn::offer`]).
    /// `line` makes the shared copy to queue. Returns whether the task must be woken: its queue
    /// was empty and is not, it has missed more than `max_dropped`, or the write failed.
    fn deliver(
        &mut self,
        stream: &ClientSocket,
        kind: Kind,
        pair: Option<&str>,
        bytes: &[u8],
        line: impl FnOnce() -> Arc<Line>,
        max_dropped: u64,
    ) -> bool {
        if self.broken || !self.wants(kind, pair) {
            return false;
        }
        let was_empty = self.out.is_empty();
        if was_empty && !self.lagging {
            match stream.try_write(bytes) {
                Ok(n) if n == bytes.len() => return false,
                Ok(n) => {
                    self.out.push_back(Out::Shared(line()));
                    self.off = n;
                    return true;
                }
                Err(e) if e.kind() == io::ErrorKind::WouldBlock => {}
                Err(_) => {
                    self.broken = true;
                    return true;
                }
            }
        }
        self.offer(line());
        (was_empty && !self.out.is_empty()) || self.missed > max_dropped
    }

    fn offer(&mut self, line: Arc<Line>) {
        if !self.wants(line.kind, line.pair.as_deref()) {
            return;
        }
        if self.lagging || self.out.len() >= self.cap {
            self.lagging = true;
            self.missed += 1;
            return;
        }
        self.out.push_back(Out::Shared(line));
    }

    /// Once a lagging client's queue has drained to half: tell it what it missed, resume.
    fn resume_if_caught_up(&mut self) {
        if self.lagging && self.out.len() <= self.cap / 2 {
            let dropped = self.missed;
            self.push_own(&Object::Lag(Lag { dropped }));
            self.missed = 0;
            self.lagging = false;
        }
    }

    /// Writes queued lines until the socket would block or the queue is empty.
    fn flush(&mut self, stream: &ClientSocket) -> io::Result<()> {
        while let Some(front) = self.out.front() {
            let bytes = front.bytes();
            match stream.try_write(&bytes[self.off..]) {
                Ok(n) => {
                    self.off += n;
                    if self.off == bytes.len() {
                        self.out.pop_front();
                        self.off = 0;
                    }
                }
                Err(e) if e.kind() == io::ErrorKind::WouldBlock => return Ok(()),
                Err(e) => return Err(e),
            }
        }
        Ok(())
    }

    /// Splits received bytes into request lines of at most [`MAX_LINE`] bytes.
    fn on_bytes(&mut self, mut data: &[u8], shared: &Shared) {
        while !data.is_empty() {
            match data.iter().position(|&b| b == b'\n') {
                Some(i) => {
                    let part = &data[..i];
                    data = &data[i + 1..];
                    if self.discarding {
                        self.discarding = false;
                        continue;
                    }
                    if self.inbuf.len() + part.len() > MAX_LINE {
                        self.inbuf.clear();
                        self.too_long();
                        continue;
                    }
                    self.inbuf.extend_from_slice(part);
                    let line = std::mem::take(&mut self.inbuf);
                    self.handle(&line, shared);
                }
                None => {
                    if !self.discarding {
                        if self.inbuf.len() + data.len() > MAX_LINE {
                            self.inbuf.clear();
                            self.too_long();
                            self.discarding = true;
                        } else {
                            self.inbuf.extend_from_slice(data);
                        }
                    }
                    return;
                }
            }
        }
    }

    fn too_long(&mut self) {
        self.push_own(&Object::Error(ErrorObj {
            message: format!("request longer than {MAX_LINE} bytes: ignored up to its newline"),
        }));
    }

    fn handle(&mut self, line: &[u8], shared: &Shared) {
        let reply = match request::parse(line) {
            Ok(None) => return,
            Ok(Some(Request::Watch(change))) => {
                let was = self.policy.reads;
                self.policy.apply(&change);
                match (was, self.policy.reads) {
                    (false, true) => shared.readers.fetch_add(1, Ordering::SeqCst),
                    (true, false) => shared.readers.fetch_sub(1, Ordering::SeqCst),
                    _ => 0,
                };
                Object::Watch(self.policy.to_watch())
            }
            Ok(Some(Request::Poll)) => {
                let state = shared.state.lock().expect("state lock");
                let dists = state
                    .last_dist
                    .values()
                    .filter(|d| self.policy.watches_pair(&d.pair))
                    .cloned()
                    .collect();
                Object::Poll(Poll { dists })
            }
            Ok(Some(Request::Devices)) => {
                let state = shared.state.lock().expect("state lock");
                Object::Devices(Devices {
                    devices: state.devices.values().cloned().collect(),
                })
            }
            Err(message) => Object::Error(ErrorObj { message }),
        };
        self.push_own(&reply);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn shared(queue: usize) -> Shared {
        Shared::new(ServerOptions {
            queue,
            max_dropped: u64::MAX,
        })
    }

    /// The replies queued for `input` fed in pieces cut at `cuts`.
    fn replies(input: &[u8], cuts: &[usize]) -> Vec<String> {
        let sh = shared(1 << 20);
        let mut c = Conn::new(1 << 20);
        let mut at = 0;
        let mut cuts: Vec<usize> = cuts.iter().map(|&k| k % (input.len() + 1)).collect();
        cuts.sort_unstable();
        for k in cuts.into_iter().chain([input.len()]) {
            c.on_bytes(&input[at..k], &sh);
            at = k;
        }
        c.out
            .iter()
            .map(|o| String::from_utf8(o.bytes().to_vec()).unwrap())
            .collect()
    }

    fn line() -> impl Strategy<Value = Vec<u8>> {
        prop_oneof![
            Just(b"?POLL;".to_vec()),
            Just(b"?WATCH={\"reads\":true}".to_vec()),
            Just(b"?DEVICES".to_vec()),
            Just(b"".to_vec()),
            proptest::collection::vec(
                any::<u8>().prop_filter("no newline", |b| *b != b'\n'),
                0..50
            ),
            (4000usize..9000).prop_map(|n| vec![b'x'; n]),
        ]
    }

    proptest! {
        /// However the bytes arrive, the same requests are seen, and an over-long line costs
        /// exactly one ERROR and never more than MAX_LINE bytes of buffer.
        #[test]
        fn chunking_does_not_change_the_replies(
            lines in proptest::collection::vec(line(), 1..12),
            cuts in proptest::collection::vec(any::<usize>(), 0..20),
        ) {
            let mut input = Vec::new();
            for l in &lines {
                input.extend_from_slice(l);
                input.push(b'\n');
            }
            let whole = replies(&input, &[]);
            prop_assert_eq!(&replies(&input, &cuts), &whole);
            // One reply per non-blank line after the banner-free start.
            let expected = lines
                .iter()
                .filter(|l| l.len() > MAX_LINE || request::parse(l).map_or(true, |r| r.is_some()))
                .count();
            prop_assert_eq!(whole.len(), expected);
            let too_long = lines.iter().filter(|l| l.len() > MAX_LINE).count();
            prop_assert_eq!(whole.iter().filter(|r| r.contains("longer than 4096")).count(), too_long);
        }
    }

    #[test]
    fn inbuf_never_grows_past_a_line() {
        let sh = shared(16);
        let mut c = Conn::new(16);
        for _ in 0..100 {
            c.on_bytes(&[b'y'; 1000], &sh);
            assert!(c.inbuf.len() <= MAX_LINE);
        }
        assert_eq!(c.out.len(), 1, "one ERROR for the one long line");
        c.on_bytes(b"tail\n?POLL;\n", &sh);
        assert_eq!(c.out.len(), 2);
        assert!(String::from_utf8_lossy(c.out[1].bytes()).starts_with("{\"class\":\"POLL\""));
    }

    #[test]
    fn lag_accounting() {
        let mut c = Conn::new(4);
        let line = |t: u32| {
            Arc::new(Line {
                kind: Kind::Dist,
                pair: Some("g".into()),
                bytes: format!("{t}\n").into_bytes().into_boxed_slice(),
            })
        };
        for t in 0..10 {
            c.offer(line(t));
        }
        assert_eq!((c.out.len(), c.missed, c.lagging), (4, 6, true));
        // Draining to half resumes with a LAG for the 6 missed objects.
        c.out.pop_front();
        c.resume_if_caught_up();
        assert!(c.lagging, "3 queued > 4/2: still lagging");
        c.out.pop_front();
        c.resume_if_caught_up();
        assert!(!c.lagging);
        assert_eq!(c.missed, 0);
        assert_eq!(
            c.out.back().unwrap().bytes(),
            b"{\"class\":\"LAG\",\"dropped\":6}\n"
        );
        c.offer(line(10));
        assert_eq!(c.out.back().unwrap().bytes(), b"10\n");
    }
}

//! One client of the socket server: its socket ([`ClientSocket`], registered for reading only),
//! its queue of lines and its requests ([`Conn`]), and its task ([`run`]), which writes what
//! [`Server::publish`](super::Server::publish) could not and reads the client's requests.

use std::collections::VecDeque;
use std::io::{self, Read, Write};
use std::os::fd::{AsRawFd, RawFd};
use std::sync::atomic::Ordering;
use std::sync::{Arc, Mutex};
use std::time::Duration;

use tokio::io::unix::AsyncFd;
use tokio::io::Interest;
use tokio::net::UnixStream;
use tokio::sync::{watch, Notify};

use super::{Kind, Line, Shared};
use crate::output::objects::{Devices, ErrorObj, Lag, Object, Poll, Version};
use crate::output::request::{self, Policy, Request, MAX_LINE};

/// How often a client that shut its sending side is asked whether it has closed.
const HANGUP_CHECK: Duration = Duration::from_millis(100);

/// At shutdown, how long each client may take to receive what is queued for it.
const SHUTDOWN_FLUSH: Duration = Duration::from_millis(500);

/// A client's socket. Registered with the reactor for reading only: lines go out from
/// [`Server::publish`] by a plain non-blocking write, and a registration for writing too would
/// wake the daemon each time the client has read a line (a writable edge), one wake-up per
/// object for nothing. Only while lines wait in the client's queue does its task
/// register a second descriptor of the socket for writing ([`ClientSocket::writer`]).
pub(super) struct ClientSocket {
    io: AsyncFd<std::os::unix::net::UnixStream>,
}

impl ClientSocket {
    pub(super) fn new(stream: UnixStream) -> io::Result<ClientSocket> {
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
    fn writer(&self) -> io::Result<Writer> {
        let dup = self.io.get_ref().try_clone()?;
        // SAFETY: the AsyncFd owns the descriptor: open as long as it is registered.
        Ok(unsafe { AsyncFd::register_with_interest(dup, Interest::WRITABLE) }?)
    }

    fn raw_fd(&self) -> RawFd {
        self.io.get_ref().as_raw_fd()
    }
}

/// A second descriptor of a client's socket, registered for writing only.
type Writer = AsyncFd<std::os::unix::net::UnixStream>;

/// One connected client, shared by its task and [`Server::publish`].
pub(super) struct Peer {
    pub(super) stream: ClientSocket,
    pub(super) conn: Mutex<Conn>,
    /// `publish` queued the first line after an empty queue, or the client missed too much:
    /// the task has something to do. Not signalled when a line went straight out.
    pub(super) queued: Notify,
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

pub(super) struct Conn {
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
pub(super) struct Registered {
    shared: Arc<Shared>,
    peer: Arc<Peer>,
    reads: bool,
}

impl Registered {
    pub(super) fn new(shared: Arc<Shared>, stream: ClientSocket) -> Registered {
        // The banner first: everything published from now on goes after it.
        let mut conn = Conn::new(shared.opts.queue);
        conn.push_own(&Object::Version(Version::current()));
        let peer = Arc::new(Peer {
            stream,
            conn: Mutex::new(conn),
            queued: Notify::new(),
        });
        shared.clients.fetch_add(1, Ordering::SeqCst);
        shared
            .peers
            .lock()
            .expect("peers lock")
            .list
            .push(peer.clone());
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
            .list
            .retain(|p| !Arc::ptr_eq(p, &self.peer));
        self.shared.clients.fetch_sub(1, Ordering::SeqCst);
        if self.reads {
            self.shared.readers.fetch_sub(1, Ordering::SeqCst);
        }
    }
}

/// A client's task: writes what [`Server::publish`] queued for it as the socket takes it,
/// reads its requests, and hangs up on it when it is gone or misses too much.
pub(super) async fn run(mut reg: Registered, mut shutdown: watch::Receiver<bool>) {
    let shared = reg.shared.clone();
    let peer = reg.peer.clone();
    let stream = &peer.stream;
    let mut buf = vec![0u8; MAX_LINE];
    let mut hangup_check: Option<tokio::time::Interval> = None;
    // Registered for writing while lines are queued (see [`ClientSocket`]).
    let mut writer: Option<Writer> = None;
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
                // say) if the client takes it within a short while. It may have been queued
                // since the top of the loop, with no writer yet.
                if writer.is_none() && !peer.conn.lock().expect("conn lock").out.is_empty() {
                    writer = stream.writer().ok();
                }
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
async fn flush_when_writable(writer: &Writer, peer: &Peer) -> bool {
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
                Kind::Dist | Kind::Pair => pair.is_none_or(|n| p.watches_pair(n)),
                Kind::Device | Kind::Status => true,
                Kind::Read => p.reads,
            }
    }

    /// A published line, if this client wants it: written to the socket at once when nothing
    /// is queued before it (a short write queues the rest), else queued ([`Conn::offer`]).
    /// `line` makes the shared copy to queue. Returns whether the task must be woken: its queue
    /// was empty and is not, it has missed more than `max_dropped`, or the write failed.
    pub(super) fn deliver(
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
    use crate::output::socket::ServerOptions;
    use proptest::prelude::*;

    fn shared(queue: usize) -> Shared {
        Shared::new(ServerOptions {
            queue,
            max_dropped: u64::MAX,
            ..ServerOptions::default()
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

//! A socket client's connection, registered with the runtime for readability only.
//!
//! `tokio::net::UnixStream` registers for reading and writing at once. Epoll then reports a
//! write-space edge each time the client reads what the daemon wrote, so every line delivered
//! woke the daemon once more, to find nothing to do: on a small machine that wake-up costs more
//! CPU than the estimate it follows, and it lands on the core the client needs to read the next
//! line. Here writes go straight to the socket; only when one would block does the connection
//! register a duplicate of its descriptor for writability, dropped again once the client has
//! caught up (a slow client pays for its own wake-ups; a keeping-up one causes none).

use std::io::{self, Read, Write};
use std::os::fd::{AsFd, AsRawFd, OwnedFd};
use std::os::unix::net::UnixStream;

use tokio::io::unix::AsyncFd;
use tokio::io::Interest;

pub(super) struct ClientIo {
    read: AsyncFd<UnixStream>,
    /// A duplicate descriptor registered for writability while a write has blocked.
    write_wait: Option<AsyncFd<OwnedFd>>,
}

impl ClientIo {
    pub(super) fn new(stream: tokio::net::UnixStream) -> io::Result<ClientIo> {
        // into_std deregisters it; the descriptor stays non-blocking.
        let std = stream.into_std()?;
        Ok(ClientIo {
            // SAFETY: the UnixStream owns its descriptor, which stays open (and the same) for
            // as long as the AsyncFd that owns the stream.
            read: unsafe { AsyncFd::register_with_interest(std, Interest::READABLE)? },
            write_wait: None,
        })
    }

    pub(super) fn raw_fd(&self) -> i32 {
        self.read.get_ref().as_raw_fd()
    }

    /// Reads what the client sent; `Ok(0)` at end of file. Waits until there is something.
    pub(super) async fn read(&self, buf: &mut [u8]) -> io::Result<usize> {
        loop {
            let mut guard = self.read.readable().await?;
            match guard.try_io(|s| s.get_ref().read(buf)) {
                Ok(r) => return r,
                Err(_would_block) => continue,
            }
        }
    }

    /// Writes `bytes` without waiting: how many went, `Ok(0)` if the socket is full (then
    /// [`ClientIo::writable`] waits for space).
    pub(super) fn try_write(&mut self, bytes: &[u8]) -> io::Result<usize> {
        match self.read.get_ref().write(bytes) {
            Ok(n) => Ok(n),
            Err(e) if e.kind() == io::ErrorKind::WouldBlock => {
                if self.write_wait.is_none() {
                    let dup = self.read.get_ref().as_fd().try_clone_to_owned()?;
                    // SAFETY: as in `new`: the OwnedFd stays open inside the AsyncFd.
                    let w = unsafe { AsyncFd::register_with_interest(dup, Interest::WRITABLE)? };
                    self.write_wait = Some(w);
                }
                Ok(0)
            }
            Err(e) => Err(e),
        }
    }

    /// Whether a write has blocked and [`ClientIo::writable`] is worth waiting for.
    pub(super) fn blocked(&self) -> bool {
        self.write_wait.is_some()
    }

    /// Waits until the socket takes bytes again after a write blocked (forever if none has).
    /// The caller then writes, after [`ClientIo::stop_waiting`]: the next write finds out
    /// whether there is room, and a full socket sets the wait up again.
    pub(super) async fn writable(&self) -> io::Result<()> {
        match &self.write_wait {
            Some(w) => {
                w.writable().await?.clear_ready();
                Ok(())
            }
            None => std::future::pending().await,
        }
    }

    /// Drops the registration for writability (after [`ClientIo::writable`]).
    pub(super) fn stop_waiting(&mut self) {
        self.write_wait = None;
    }
}

//! Admission control: at most `max_clients` socket clients in all, and at most
//! `max_clients_per_uid` of one account (by the peer's credentials, `SO_PEERCRED`), so that one
//! member of the socket's group cannot take every place (nor every descriptor) from the others.
//! A client past a limit gets one `ERROR` line and is closed at once: accepting goes on.

use std::collections::HashMap;
use std::sync::{Arc, Mutex};

/// The limits (`[output] max_clients`, `max_clients_per_uid`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Limits {
    pub max_clients: usize,
    pub max_clients_per_uid: usize,
}

#[derive(Debug, Default)]
struct Counts {
    total: usize,
    /// Clients of each uid now connected; a uid with none is not kept.
    by_uid: HashMap<u32, usize>,
}

/// Counts the clients admitted and not yet gone.
#[derive(Debug, Clone)]
pub(super) struct Admission {
    limits: Limits,
    counts: Arc<Mutex<Counts>>,
}

/// A place taken by an admitted client, given back when dropped (however its task ends).
#[derive(Debug)]
pub(super) struct Slot {
    counts: Arc<Mutex<Counts>>,
    uid: Option<u32>,
}

/// Why a client was not admitted: the text of its `ERROR` line.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub(super) enum Refusal {
    #[error("too many clients (at most {0}); try again later")]
    Full(usize),
    #[error("too many clients of uid {uid} (at most {max} per account); try again later")]
    PerUid { uid: u32, max: usize },
}

impl Admission {
    pub(super) fn new(limits: Limits) -> Admission {
        Admission {
            limits,
            counts: Arc::default(),
        }
    }

    /// A place for a client of `uid` (`None`: credentials unknown, counted in the total only).
    pub(super) fn admit(&self, uid: Option<u32>) -> Result<Slot, Refusal> {
        let mut c = self.counts.lock().expect("admission lock");
        if c.total >= self.limits.max_clients {
            return Err(Refusal::Full(self.limits.max_clients));
        }
        if let Some(uid) = uid {
            let n = c.by_uid.entry(uid).or_insert(0);
            if *n >= self.limits.max_clients_per_uid {
                let max = self.limits.max_clients_per_uid;
                if *n == 0 {
                    c.by_uid.remove(&uid);
                }
                return Err(Refusal::PerUid { uid, max });
            }
            *n += 1;
        }
        c.total += 1;
        Ok(Slot {
            counts: self.counts.clone(),
            uid,
        })
    }
}

impl Drop for Slot {
    fn drop(&mut self) {
        let mut c = self.counts.lock().expect("admission lock");
        c.total -= 1;
        if let Some(uid) = self.uid {
            if let Some(n) = c.by_uid.get_mut(&uid) {
                *n -= 1;
                if *n == 0 {
                    c.by_uid.remove(&uid);
                }
            }
        }
    }
}

/// Whether the peer closed its socket before it was accepted (both directions shut: the kernel
/// says `POLLHUP`). A connect/close flood leaves such connections in the listen queue; they are
/// dropped at once instead of taking a place and a task until their end of file is read.
pub(super) fn gone_already(stream: &tokio::net::UnixStream) -> bool {
    use std::os::fd::AsRawFd;
    let mut pfd = libc::pollfd {
        fd: stream.as_raw_fd(),
        events: libc::POLLOUT,
        revents: 0,
    };
    // SAFETY: one pollfd on a descriptor `stream` owns and keeps open for the call; timeout 0.
    let n = unsafe { libc::poll(&mut pfd, 1, 0) };
    n < 0 || pfd.revents & (libc::POLLHUP | libc::POLLERR) != 0
}

/// Tells a refused client why, if its socket takes the line at once (never waits), then
/// closes it (the stream is dropped by the caller).
pub(super) fn refuse(stream: &tokio::net::UnixStream, why: &Refusal) {
    use crate::output::objects::{ErrorObj, Object};
    let mut line = Vec::new();
    Object::Error(ErrorObj {
        message: why.to_string(),
    })
    .write_json(&mut line);
    line.push(b'\n');
    let _ = stream.try_write(&line);
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn limits_in_all_and_per_account_and_places_given_back() {
        let a = Admission::new(Limits {
            max_clients: 3,
            max_clients_per_uid: 2,
        });
        let x1 = a.admit(Some(1)).unwrap();
        let x2 = a.admit(Some(1)).unwrap();
        assert_eq!(
            a.admit(Some(1)).unwrap_err(),
            Refusal::PerUid { uid: 1, max: 2 }
        );
        let y = a.admit(Some(2)).unwrap();
        assert_eq!(a.admit(Some(3)).unwrap_err(), Refusal::Full(3));
        assert_eq!(a.admit(None).unwrap_err(), Refusal::Full(3));
        drop(x1);
        // uid 1 has a place again, and the total too.
        let x3 = a.admit(Some(1)).unwrap();
        drop((x2, x3, y));
        let c = a.counts.lock().unwrap();
        assert_eq!(c.total, 0);
        assert!(c.by_uid.is_empty(), "no uid kept once its clients are gone");
    }
}

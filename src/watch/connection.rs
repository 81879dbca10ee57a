//! The connection to the daemon's socket, on a thread of its own: connect, send the watch's
//! requests, read lines, and on loss or failure try again after 0.25, 0.5, 1, then every 2 s
//! (the daemon's own reader backoff). Everything it learns goes to the I/O loop as [`Event`]s.

use std::io::{BufRead, BufReader, Write};
use std::os::unix::net::UnixStream;
use std::path::PathBuf;
use std::sync::mpsc::Sender;
use std::sync::{Arc, Mutex};
use std::time::Duration;

use super::state::LinkEvent;
use super::wire;

/// What the connection thread reports.
#[derive(Debug)]
pub enum Event {
    Link(LinkEvent),
    /// One line from the daemon, without its newline.
    Line(String),
}

/// The delay before connect attempt `attempt` (1-based) after a failure or a loss.
pub fn backoff(attempt: u32) -> Duration {
    match attempt {
        0 | 1 => Duration::from_millis(250),
        2 => Duration::from_millis(500),
        3 => Duration::from_secs(1),
        _ => Duration::from_secs(2),
    }
}

/// The requests a connection starts with, and the current connection to send later ones on.
#[derive(Debug, Default)]
struct Shared {
    writer: Option<UnixStream>,
    /// Raw `READ` objects wanted (the `r` key).
    reads: bool,
}

/// The I/O loop's handle on the connection thread.
#[derive(Debug, Clone)]
pub struct Connection {
    shared: Arc<Mutex<Shared>>,
}

/// What a connection asks for when it is made.
#[derive(Debug, Clone)]
pub struct Requests {
    /// `?POLL;` and `?DEVICES;`: the last values at once (the screen).
    pub poll: bool,
    /// Only this pair's `DIST`/`PAIR` (the text mode's `--pair`).
    pub pair: Option<String>,
}

impl Connection {
    /// Starts the thread. It runs until the process ends (the I/O loop exits the process).
    pub fn start(path: PathBuf, requests: Requests, events: Sender<Event>) -> Connection {
        let shared = Arc::new(Mutex::new(Shared::default()));
        let conn = Connection {
            shared: shared.clone(),
        };
        std::thread::Builder::new()
            .name("watch-socket".into())
            .spawn(move || run(&path, &requests, &shared, &events))
            .expect("spawning the socket thread");
        conn
    }

    /// Raw `READ` objects on or off: asked for now if connected, and on every reconnect.
    pub fn set_reads(&self, on: bool) {
        let mut shared = self.shared.lock().unwrap_or_else(|e| e.into_inner());
        shared.reads = on;
        if let Some(w) = shared.writer.as_mut() {
            // A failed write means the connection is going; the reader side reports it.
            let _ = w.write_all(wire::watch_reads(on).as_bytes());
        }
    }
}

fn run(path: &PathBuf, requests: &Requests, shared: &Mutex<Shared>, events: &Sender<Event>) {
    let mut attempt = 0u32;
    loop {
        match UnixStream::connect(path) {
            Ok(stream) => {
                attempt = 0;
                if events.send(Event::Link(LinkEvent::Connected)).is_err() {
                    return;
                }
                let reason = serve(stream, requests, shared, events);
                shared.lock().unwrap_or_else(|e| e.into_inner()).writer = None;
                if events
                    .send(Event::Link(LinkEvent::Lost { reason }))
                    .is_err()
                {
                    return;
                }
                attempt += 1;
                let wait = backoff(attempt);
                let retrying = LinkEvent::Retrying {
                    attempt,
                    retry_in_s: wait.as_secs_f64(),
                };
                if events.send(Event::Link(retrying)).is_err() {
                    return;
                }
                std::thread::sleep(wait);
            }
            Err(e) => {
                attempt += 1;
                let wait = backoff(attempt);
                let failed = LinkEvent::Failed {
                    error: io_error_text(&e),
                    attempt,
                    retry_in_s: wait.as_secs_f64(),
                };
                if events.send(Event::Link(failed)).is_err() {
                    return;
                }
                std::thread::sleep(wait);
            }
        }
    }
}

/// One connection: its requests, then its lines until it ends; why it ended.
fn serve(
    stream: UnixStream,
    requests: &Requests,
    shared: &Mutex<Shared>,
    events: &Sender<Event>,
) -> String {
    {
        let mut s = shared.lock().unwrap_or_else(|e| e.into_inner());
        let mut first = String::new();
        if s.reads {
            first.push_str(&wire::watch_reads(true));
        }
        if let Some(p) = &requests.pair {
            first.push_str(&wire::watch_pair(p));
        }
        if requests.poll {
            first.push_str(wire::POLL_AND_DEVICES);
        }
        let mut w = match stream.try_clone() {
            Ok(w) => w,
            Err(e) => return format!("cannot use the connection: {e}"),
        };
        if let Err(e) = w.write_all(first.as_bytes()) {
            return format!("sending the requests: {e}");
        }
        s.writer = Some(w);
    }
    let mut reader = BufReader::new(stream);
    let mut line = String::new();
    loop {
        line.clear();
        match reader.read_line(&mut line) {
            Ok(0) => return "closed by the daemon".into(),
            Ok(_) => {
                let text = line.trim_end_matches(['\n', '\r']).to_string();
                if events.send(Event::Line(text)).is_err() {
                    return "the watch is ending".into();
                }
            }
            Err(e) => return format!("reading: {}", io_error_text(&e)),
        }
    }
}

/// An I/O error for the screen: its words without the `(os error N)`.
fn io_error_text(e: &std::io::Error) -> String {
    let text = e.to_string();
    match text.find(" (os error") {
        Some(at) => text[..at].to_string(),
        None => text,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::os::unix::net::UnixListener;
    use std::sync::mpsc;

    #[test]
    fn backoff_grows_to_two_seconds() {
        let waits: Vec<u64> = (1..=6).map(|a| backoff(a).as_millis() as u64).collect();
        assert_eq!(waits, [250, 500, 1000, 2000, 2000, 2000]);
    }

    /// A daemon that comes, goes and comes back: the thread reports each, sends its requests
    /// on every connection (the reads wanted since), and passes the lines on.
    #[test]
    fn reconnects_and_repeats_its_requests() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("d.sock");
        let (tx, rx) = mpsc::channel();
        let conn = Connection::start(
            path.clone(),
            Requests {
                poll: true,
                pair: None,
            },
            tx,
        );
        let t = Duration::from_secs(10);
        let Event::Link(LinkEvent::Failed { attempt: 1, .. }) = rx.recv_timeout(t).unwrap() else {
            panic!("no daemon yet")
        };
        let listener = UnixListener::bind(&path).unwrap();
        let (mut server, _) = listener.accept().unwrap();
        server
            .write_all(b"{\"class\":\"LAG\",\"dropped\":1}\n")
            .unwrap();
        let mut got = Vec::new();
        while got.len() < 2 {
            match rx.recv_timeout(t).unwrap() {
                Event::Link(LinkEvent::Failed { .. }) => {}
                e => got.push(format!("{e:?}")),
            }
        }
        assert!(got[0].contains("Connected"), "{got:?}");
        assert!(got[1].contains("LAG"), "{got:?}");
        let mut first = String::new();
        BufReader::new(server.try_clone().unwrap())
            .read_line(&mut first)
            .unwrap();
        assert_eq!(first, "?POLL;\n");
        conn.set_reads(true);
        drop(server);
        assert!(matches!(
            rx.recv_timeout(t).unwrap(),
            Event::Link(LinkEvent::Lost { .. })
        ));
        assert!(matches!(
            rx.recv_timeout(t).unwrap(),
            Event::Link(LinkEvent::Retrying { attempt: 1, .. })
        ));
        let (server, _) = listener.accept().unwrap();
        assert!(matches!(
            rx.recv_timeout(t).unwrap(),
            Event::Link(LinkEvent::Connected)
        ));
        let mut first = String::new();
        BufReader::new(server).read_line(&mut first).unwrap();
        assert_eq!(first, wire::watch_reads(true), "the reads asked for before");
    }
}

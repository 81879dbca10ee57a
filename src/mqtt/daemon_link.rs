//! The daemon's side: a client of its UNIX socket, reconnected with backoff when the daemon
//! restarts, whose lines go to the bridge loop.

use std::path::PathBuf;

use tokio::io::{AsyncBufReadExt, AsyncWriteExt, BufReader};
use tokio::net::UnixStream;
use tokio::sync::mpsc;

use super::backoff::default_backoff;

/// What the socket side tells the bridge loop.
#[derive(Debug)]
pub enum FromDaemon {
    Connected,
    Line(String),
    /// The connection ended or could not be made (why, for the log).
    Lost(String),
}

/// Lines longer than this are not the daemon's (docs/interfaces.md: at most 4096 bytes a request; an
/// object is a few hundred bytes).
const MAX_LINE: usize = 64 * 1024;

/// Runs until the bridge loop drops its receiver.
pub async fn run(path: PathBuf, to_bridge: mpsc::Sender<FromDaemon>) {
    let mut backoff = default_backoff();
    let mut last_failure: Option<String> = None;
    loop {
        let why = match UnixStream::connect(&path).await {
            Ok(stream) => {
                backoff.reset();
                last_failure = None;
                if to_bridge.send(FromDaemon::Connected).await.is_err() {
                    return;
                }
                match serve(stream, &to_bridge).await {
                    Some(why) => why,
                    None => return,
                }
            }
            Err(e) => format!("cannot connect to {}: {e}", path.display()),
        };
        // One report per kind of failure, not one per retry.
        if last_failure.as_deref() != Some(why.as_str()) {
            if to_bridge.send(FromDaemon::Lost(why.clone())).await.is_err() {
                return;
            }
            last_failure = Some(why);
        }
        tokio::time::sleep(backoff.next_delay()).await;
    }
}

/// Reads one connection to its end: `Some(why)` when it ended, `None` when the bridge is gone.
async fn serve(stream: UnixStream, to_bridge: &mpsc::Sender<FromDaemon>) -> Option<String> {
    let (read, mut write) = stream.into_split();
    // The reader's state now, before its next change: for the retained device topic.
    if let Err(e) = write.write_all(b"?DEVICES;\n").await {
        return Some(format!("writing ?DEVICES;: {e}"));
    }
    let mut lines = BufReader::new(read);
    let mut line = String::new();
    loop {
        line.clear();
        match lines.read_line(&mut line).await {
            Ok(0) => return Some("the daemon closed the socket".into()),
            Ok(_) if line.len() > MAX_LINE => {
                return Some(format!("a line of {} bytes: not the daemon", line.len()))
            }
            Ok(_) => {
                let text = line.trim_end_matches(['\n', '\r']).to_string();
                if to_bridge.send(FromDaemon::Line(text)).await.is_err() {
                    return None;
                }
            }
            Err(e) => return Some(format!("reading the socket: {e}")),
        }
    }
}

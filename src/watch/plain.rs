//! `watch` with stdout not a terminal: the `--format text` line of every data object
//! ([`crate::output::text`]), as the daemon's own stdout would give them; losing and regaining
//! the daemon is said on stderr, and it reconnects as the screen does.

use std::io::Write;
use std::path::Path;
use std::process::ExitCode;
use std::sync::mpsc;

use crate::output::objects::Object;
use crate::output::text::to_text;

use super::connection::{Connection, Event, Requests};
use super::state::LinkEvent;
use super::wire;

/// Whether the text mode prints an object: the data objects and what concerns this client
/// (`LAG`, `ERROR`), not the banner.
pub fn prints(obj: &Object) -> bool {
    !matches!(
        obj,
        Object::Version(_) | Object::Watch(_) | Object::Poll(_) | Object::Devices(_)
    )
}

pub fn run(socket: &Path, pair: Option<&str>) -> ExitCode {
    let (tx, rx) = mpsc::channel();
    let _conn = Connection::start(
        socket.to_path_buf(),
        Requests {
            poll: false,
            pair: pair.map(str::to_string),
        },
        tx,
    );
    let stdout = std::io::stdout();
    let mut out = stdout.lock();
    let name = socket.display();
    let mut said_failing = false;
    for event in rx {
        let line = match event {
            Event::Line(line) => line,
            Event::Link(LinkEvent::Connected) => {
                crate::say!("m6e-track watch: connected to {name}");
                said_failing = false;
                continue;
            }
            Event::Link(LinkEvent::Lost { reason }) => {
                crate::say!("m6e-track watch: {name}: {reason}; reconnecting");
                continue;
            }
            Event::Link(LinkEvent::Failed { error, .. }) => {
                // Once per outage, not every retry.
                if !said_failing {
                    crate::say!("m6e-track watch: {name}: {error}; retrying every 2 s at most");
                    said_failing = true;
                }
                continue;
            }
            Event::Link(LinkEvent::Retrying { .. }) => continue,
        };
        match wire::parse_line(&line) {
            Ok(Some(incoming)) if prints(&incoming.object) => {
                if writeln!(out, "{}", to_text(&incoming.object))
                    .and_then(|()| out.flush())
                    .is_err()
                {
                    // stdout closed (`| head`): done.
                    return ExitCode::SUCCESS;
                }
            }
            Ok(_) => {}
            Err(e) => crate::say!("m6e-track watch: skipped a line: {e}"),
        }
    }
    ExitCode::SUCCESS
}

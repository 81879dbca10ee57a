//! The full-screen loop: the connection's events into the view, the terminal's keys into the
//! view, a redraw every 100 ms (the ages on the screen move even when nothing arrives).

use std::io;
use std::path::Path;
use std::process::ExitCode;
use std::sync::mpsc::{self, Receiver, TryRecvError};
use std::time::{Duration, Instant};

use ratatui::crossterm::event::{self, KeyCode, KeyEvent, KeyEventKind, KeyModifiers};
use ratatui::DefaultTerminal;

use super::connection::{Connection, Event, Requests};
use super::render::render;
use super::state::{Command, Key, View};
use super::wire;

/// The view's key for a terminal key, if it has one. Ctrl-C quits too (raw mode turns it into
/// a key).
pub fn key_of(k: &KeyEvent) -> Option<Key> {
    if k.kind != KeyEventKind::Press {
        return None;
    }
    Some(match k.code {
        KeyCode::Char('q') | KeyCode::Char('Q') | KeyCode::Esc => Key::Quit,
        KeyCode::Char('c') if k.modifiers.contains(KeyModifiers::CONTROL) => Key::Quit,
        KeyCode::Char('p') | KeyCode::Char('P') | KeyCode::Char(' ') => Key::PauseChart,
        KeyCode::Tab | KeyCode::Right | KeyCode::Down => Key::NextPair,
        KeyCode::BackTab | KeyCode::Left | KeyCode::Up => Key::PreviousPair,
        KeyCode::Char('r') | KeyCode::Char('R') => Key::ToggleReads,
        _ => return None,
    })
}

pub fn run(socket: &Path, pair: Option<&str>) -> ExitCode {
    let (tx, rx) = mpsc::channel();
    let conn = Connection::start(
        socket.to_path_buf(),
        Requests {
            poll: true,
            pair: None,
        },
        tx,
    );
    let mut view = View::new(&socket.display().to_string(), pair);
    // Restores the terminal on a panic too.
    let mut terminal = match ratatui::try_init() {
        Ok(t) => t,
        Err(e) => {
            crate::say!("m6e-track watch: cannot take over the terminal: {e}");
            return ExitCode::FAILURE;
        }
    };
    let result = event_loop(&mut terminal, &mut view, &rx, &conn);
    ratatui::restore();
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            crate::say!("m6e-track watch: the terminal: {e}");
            ExitCode::FAILURE
        }
    }
}

/// Everything the connection thread sent so far, into the view.
pub fn drain(view: &mut View, rx: &Receiver<Event>, now_s: f64) {
    loop {
        match rx.try_recv() {
            Ok(Event::Line(line)) => match wire::parse_line(&line) {
                Ok(Some(incoming)) => view.on_object(&incoming, now_s),
                Ok(None) => {}
                Err(e) => view.on_bad_line(&e.to_string(), now_s),
            },
            Ok(Event::Link(e)) => view.on_link(e, now_s),
            Err(TryRecvError::Empty | TryRecvError::Disconnected) => return,
        }
    }
}

fn event_loop(
    terminal: &mut DefaultTerminal,
    view: &mut View,
    rx: &Receiver<Event>,
    conn: &Connection,
) -> io::Result<()> {
    let start = Instant::now();
    loop {
        let now_s = start.elapsed().as_secs_f64();
        drain(view, rx, now_s);
        terminal.draw(|f| render(f, view, now_s))?;
        if !event::poll(Duration::from_millis(100))? {
            continue;
        }
        while event::poll(Duration::ZERO)? {
            let event::Event::Key(k) = event::read()? else {
                continue;
            };
            let Some(key) = key_of(&k) else { continue };
            match view.on_key(key, start.elapsed().as_secs_f64()) {
                Some(Command::Quit) => return Ok(()),
                Some(Command::SetReads(on)) => conn.set_reads(on),
                None => {}
            }
        }
    }
}

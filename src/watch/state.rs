//! The watch's view state: the daemon's objects and the connection's events in, what the screen
//! shows out (pure; the I/O loop passes the time in). Times called `now_s` / `*_at_s` are
//! seconds on the watch's own monotonic clock; `t` is the daemon's run clock.

use std::collections::{BTreeMap, VecDeque};

use crate::output::objects::{Device, Dist, Object, Read, TrackState};

use super::wire::Incoming;

/// Run-clock span the chart shows, s.
pub const CHART_SPAN_S: f64 = 30.0;
/// Run-clock window the reads/s rates are counted over, s.
pub const RATE_WINDOW_S: f64 = 2.0;
/// Probe reads kept per pair for the "last reads" line.
const RECENT_READS: usize = 4;
/// Notices (STATUS, ERROR, skipped lines) kept.
const NOTICES: usize = 3;
/// How long "reconnected" stays on the link line, s.
const RECONNECTED_NOTE_S: f64 = 5.0;

/// The connection to the daemon, as the screen tells it.
#[derive(Debug, Clone, PartialEq)]
pub enum Link {
    /// Not connected yet since the watch started (no daemon yet, or the first try under way).
    Connecting {
        attempt: u32,
        error: Option<String>,
        retry_at_s: Option<f64>,
    },
    Connected {
        since_s: f64,
        /// When the connection before this one was lost, if there was one.
        was_gone_at_s: Option<f64>,
    },
    /// Was connected; the daemon went away. The last values stay on the screen.
    Gone {
        at_s: f64,
        reason: String,
        attempt: u32,
        error: Option<String>,
        retry_at_s: Option<f64>,
    },
}

/// What the connection reports to the view.
#[derive(Debug, Clone, PartialEq)]
pub enum LinkEvent {
    Connected,
    /// The connection ended (EOF or an error).
    Lost {
        reason: String,
    },
    /// A connect attempt failed; the next one is in `retry_in_s`.
    Failed {
        error: String,
        attempt: u32,
        retry_in_s: f64,
    },
    /// The next connect attempt (after a loss) is in `retry_in_s`.
    Retrying {
        attempt: u32,
        retry_in_s: f64,
    },
}

/// A key the view reacts to (the I/O loop maps the terminal's keys to these).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Key {
    Quit,
    PauseChart,
    NextPair,
    PreviousPair,
    ToggleReads,
}

/// What the I/O loop must do after a key.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Command {
    Quit,
    /// Send `?WATCH={"reads":on}` (now if connected, and on every reconnect).
    SetReads(bool),
}

/// One point of a pair's distance history: run clock s, metres.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Point {
    pub t: f64,
    pub d_m: f64,
    pub d_sd_m: f64,
}

/// The probe read a `DIST` came from.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ProbeRead {
    pub rssi_dbm: i32,
    pub phase_deg: i32,
    pub freq_khz: u32,
    pub ant: u8,
}

/// One pair as the screen shows it.
#[derive(Debug, Clone, PartialEq)]
pub struct PairView {
    pub name: String,
    /// The last estimate.
    pub last: Option<Dist>,
    /// When the last estimate arrived (watch clock).
    pub last_at_s: Option<f64>,
    /// The latest state, from a `DIST` or a `PAIR` (only `PAIR` says `stale`).
    pub state: TrackState,
    /// The last `PAIR`'s reason.
    pub reason: Option<String>,
    /// The last [`CHART_SPAN_S`] of estimates, oldest first.
    pub history: VecDeque<Point>,
    /// The chart's points while it is paused.
    pub frozen: Option<Vec<Point>>,
    /// Newest first.
    pub recent: VecDeque<ProbeRead>,
}

impl PairView {
    fn new(name: &str) -> PairView {
        PairView {
            name: name.to_string(),
            last: None,
            last_at_s: None,
            state: TrackState::Converging,
            reason: None,
            history: VecDeque::new(),
            frozen: None,
            recent: VecDeque::new(),
        }
    }

    /// Estimates per second over the last [`RATE_WINDOW_S`] of the run clock (one per accepted
    /// probe read); `None` before there is a span to count over.
    pub fn reads_per_s(&self) -> Option<f64> {
        rate(self.history.iter().map(|p| p.t))
    }

    /// The points the chart draws: the frozen ones while paused.
    pub fn chart_points(&self) -> Vec<Point> {
        match &self.frozen {
            Some(points) => points.clone(),
            None => self.history.iter().copied().collect(),
        }
    }
}

/// Count per second of times over the last [`RATE_WINDOW_S`] before the newest one.
fn rate(times: impl DoubleEndedIterator<Item = f64> + Clone) -> Option<f64> {
    let newest = times.clone().next_back()?;
    let oldest = times.clone().next()?;
    let span = (newest - oldest).min(RATE_WINDOW_S);
    if span < 0.2 {
        return None;
    }
    let n = times.rev().take_while(|t| *t > newest - span).count();
    Some(n as f64 / span)
}

/// One tag seen in the raw `READ` objects.
#[derive(Debug, Clone, PartialEq)]
pub struct TagView {
    pub epc: String,
    pub count: u64,
    pub last: Read,
    pub last_at_s: f64,
    /// Run-clock times of its reads in the last [`RATE_WINDOW_S`].
    times: VecDeque<f64>,
}

impl TagView {
    pub fn reads_per_s(&self) -> Option<f64> {
        rate(self.times.iter().copied())
    }
}

/// A notice for a person: a `STATUS`, an `ERROR` reply, lines the watch could not read.
#[derive(Debug, Clone, PartialEq)]
pub struct Notice {
    pub at_s: f64,
    pub text: String,
}

/// The reader, from `DEVICE` objects and the `DEVICES` reply.
#[derive(Debug, Clone, PartialEq)]
pub struct ReaderView {
    pub device: Option<Device>,
    pub reason: Option<String>,
    pub at_s: Option<f64>,
    /// The daemon answered `?DEVICES;` (a replay knows no reader: the list is empty).
    pub devices_answered: bool,
}

/// Everything the screen shows.
#[derive(Debug, Clone, PartialEq)]
pub struct View {
    pub socket: String,
    pub link: Link,
    /// The daemon's release, from `VERSION`.
    pub release: Option<String>,
    pub pairs: BTreeMap<String, PairView>,
    /// The selected pair's name (`--pair`, else the first pair seen, until switched).
    pub selected: Option<String>,
    pub reader: ReaderView,
    /// Newest last.
    pub notices: VecDeque<Notice>,
    /// Objects the daemon said this client missed (`LAG`), in all, and when last.
    pub lag_dropped: u64,
    pub lag_at_s: Option<f64>,
    pub paused: bool,
    /// Raw `READ` objects asked for (`r`), since when.
    pub reads_on: bool,
    pub reads_asked_at_s: Option<f64>,
    /// The daemon's `WATCH` reply said `reads: true`.
    pub reads_confirmed: bool,
    pub tags: BTreeMap<String, TagView>,
    /// Run-clock times of all `READ`s in the last [`RATE_WINDOW_S`].
    read_times: VecDeque<f64>,
    /// Lines the watch could not read, in all.
    pub skipped_lines: u64,
}

impl View {
    pub fn new(socket: &str, pair: Option<&str>) -> View {
        View {
            socket: socket.to_string(),
            link: Link::Connecting {
                attempt: 0,
                error: None,
                retry_at_s: None,
            },
            release: None,
            pairs: BTreeMap::new(),
            selected: pair.map(str::to_string),
            reader: ReaderView {
                device: None,
                reason: None,
                at_s: None,
                devices_answered: false,
            },
            notices: VecDeque::new(),
            lag_dropped: 0,
            lag_at_s: None,
            paused: false,
            reads_on: false,
            reads_asked_at_s: None,
            reads_confirmed: false,
            tags: BTreeMap::new(),
            read_times: VecDeque::new(),
            skipped_lines: 0,
        }
    }

    /// The selected pair, if it has been seen.
    pub fn selected_pair(&self) -> Option<&PairView> {
        self.selected.as_ref().and_then(|n| self.pairs.get(n))
    }

    /// The pairs other than the selected one, by name.
    pub fn other_pairs(&self) -> impl Iterator<Item = &PairView> {
        self.pairs
            .values()
            .filter(move |p| Some(&p.name) != self.selected.as_ref())
    }

    /// Reads per second the screen gives for the reader: all tags' `READ`s when they come, else
    /// the pairs' accepted probe reads (what `DIST` objects show). The flag says which.
    pub fn reader_reads_per_s(&self) -> Option<(f64, bool)> {
        if self.reads_on {
            if let Some(r) = rate(self.read_times.iter().copied()) {
                return Some((r, true));
            }
        }
        let rates: Vec<f64> = self
            .pairs
            .values()
            .filter_map(PairView::reads_per_s)
            .collect();
        (!rates.is_empty()).then(|| (rates.iter().sum(), false))
    }

    pub fn is_connected(&self) -> bool {
        matches!(self.link, Link::Connected { .. })
    }

    /// The connection changed.
    pub fn on_link(&mut self, event: LinkEvent, now_s: f64) {
        self.link = match (event, &self.link) {
            (LinkEvent::Connected, Link::Gone { at_s, .. }) => Link::Connected {
                since_s: now_s,
                was_gone_at_s: Some(*at_s),
            },
            (LinkEvent::Connected, _) => Link::Connected {
                since_s: now_s,
                was_gone_at_s: None,
            },
            (LinkEvent::Lost { reason }, _) => Link::Gone {
                at_s: now_s,
                reason,
                attempt: 0,
                error: None,
                retry_at_s: None,
            },
            (
                LinkEvent::Failed {
                    error,
                    attempt,
                    retry_in_s,
                },
                Link::Gone { at_s, reason, .. },
            ) => Link::Gone {
                at_s: *at_s,
                reason: reason.clone(),
                attempt,
                error: Some(error),
                retry_at_s: Some(now_s + retry_in_s),
            },
            (
                LinkEvent::Failed {
                    error,
                    attempt,
                    retry_in_s,
                },
                _,
            ) => Link::Connecting {
                attempt,
                error: Some(error),
                retry_at_s: Some(now_s + retry_in_s),
            },
            (
                LinkEvent::Retrying {
                    attempt,
                    retry_in_s,
                },
                Link::Gone {
                    at_s,
                    reason,
                    error,
                    ..
                },
            ) => Link::Gone {
                at_s: *at_s,
                reason: reason.clone(),
                attempt,
                error: error.clone(),
                retry_at_s: Some(now_s + retry_in_s),
            },
            (LinkEvent::Retrying { .. }, link) => link.clone(),
        };
        if !self.is_connected() {
            self.reads_confirmed = false;
        }
    }

    /// "reconnected" shows for a few seconds after a connection that followed a loss.
    pub fn recently_reconnected(&self, now_s: f64) -> Option<f64> {
        match self.link {
            Link::Connected {
                since_s,
                was_gone_at_s: Some(gone),
            } if now_s - since_s < RECONNECTED_NOTE_S => Some(since_s - gone),
            _ => None,
        }
    }

    /// A line from the daemon that could not be read.
    pub fn on_bad_line(&mut self, error: &str, now_s: f64) {
        self.skipped_lines += 1;
        self.notice(now_s, format!("skipped a line it could not read ({error})"));
    }

    fn notice(&mut self, at_s: f64, text: String) {
        if self.notices.len() == NOTICES {
            self.notices.pop_front();
        }
        self.notices.push_back(Notice { at_s, text });
    }

    /// One object from the daemon.
    pub fn on_object(&mut self, incoming: &Incoming, now_s: f64) {
        match &incoming.object {
            Object::Version(v) => self.release = Some(v.release.clone()),
            Object::Dist(d) => self.on_dist(d, now_s),
            Object::Poll(p) => {
                for d in &p.dists {
                    self.on_dist(d, now_s);
                }
            }
            Object::Pair(p) => {
                let pair = self.pair_mut(&p.pair);
                pair.state = p.state;
                pair.reason = Some(p.reason.clone());
            }
            Object::Read(r) => self.on_read(r, now_s),
            Object::Device(d) => {
                self.reader.device = Some(d.clone());
                self.reader.reason = incoming.device_reason.clone();
                self.reader.at_s = Some(now_s);
            }
            Object::Devices(ds) => {
                self.reader.devices_answered = true;
                if let Some(d) = ds.devices.last() {
                    self.reader.device = Some(d.clone());
                    self.reader.at_s = Some(now_s);
                }
            }
            Object::Status(st) => self.notice(
                now_s,
                format!("STATUS 0x{:04X} {}: {}", st.code, st.name, st.message),
            ),
            Object::Lag(l) => {
                self.lag_dropped += l.dropped;
                self.lag_at_s = Some(now_s);
            }
            Object::Error(e) => self.notice(now_s, format!("the daemon said: {}", e.message)),
            Object::Watch(w) => self.reads_confirmed = w.reads,
        }
    }

    fn pair_mut(&mut self, name: &str) -> &mut PairView {
        if self.selected.is_none() {
            self.selected = Some(name.to_string());
        }
        self.pairs
            .entry(name.to_string())
            .or_insert_with(|| PairView::new(name))
    }

    fn on_dist(&mut self, d: &Dist, now_s: f64) {
        let paused = self.paused;
        let pair = self.pair_mut(&d.pair);
        if let Some(prev) = &pair.last {
            if d.t == prev.t {
                // The same estimate again (a POLL reply after a reconnect): not a new read.
                return;
            }
            if d.t < prev.t {
                // The run clock went back: a new run (a restarted daemon, another replay).
                pair.history.clear();
                pair.recent.clear();
                if paused {
                    pair.frozen = Some(Vec::new());
                }
            }
        }
        pair.history.push_back(Point {
            t: d.t,
            d_m: d.d,
            d_sd_m: d.d_sd,
        });
        while pair
            .history
            .front()
            .is_some_and(|p| p.t < d.t - CHART_SPAN_S)
        {
            pair.history.pop_front();
        }
        if pair.recent.len() == RECENT_READS {
            pair.recent.pop_back();
        }
        pair.recent.push_front(ProbeRead {
            rssi_dbm: d.rssi,
            phase_deg: d.phase,
            freq_khz: d.freq,
            ant: d.ant,
        });
        pair.state = d.state;
        pair.last = Some(d.clone());
        pair.last_at_s = Some(now_s);
    }

    fn on_read(&mut self, r: &Read, now_s: f64) {
        if self.read_times.back().is_some_and(|t| r.t < *t) {
            self.read_times.clear();
        }
        self.read_times.push_back(r.t);
        while self
            .read_times
            .front()
            .is_some_and(|t| *t < r.t - RATE_WINDOW_S)
        {
            self.read_times.pop_front();
        }
        let tag = self.tags.entry(r.epc.clone()).or_insert_with(|| TagView {
            epc: r.epc.clone(),
            count: 0,
            last: r.clone(),
            last_at_s: now_s,
            times: VecDeque::new(),
        });
        if tag.times.back().is_some_and(|t| r.t < *t) {
            tag.times.clear();
        }
        tag.count += 1;
        tag.last = r.clone();
        tag.last_at_s = now_s;
        tag.times.push_back(r.t);
        while tag.times.front().is_some_and(|t| *t < r.t - RATE_WINDOW_S) {
            tag.times.pop_front();
        }
    }

    /// A key; what the I/O loop must do about it, if anything.
    pub fn on_key(&mut self, key: Key, now_s: f64) -> Option<Command> {
        match key {
            Key::Quit => return Some(Command::Quit),
            Key::PauseChart => {
                self.paused = !self.paused;
                for pair in self.pairs.values_mut() {
                    pair.frozen = self.paused.then(|| pair.history.iter().copied().collect());
                }
            }
            Key::NextPair | Key::PreviousPair => {
                let names: Vec<&String> = self.pairs.keys().collect();
                if names.is_empty() {
                    return None;
                }
                let at = self
                    .selected
                    .as_ref()
                    .and_then(|s| names.iter().position(|n| *n == s));
                let next = match (at, key) {
                    (None, _) => 0,
                    (Some(i), Key::NextPair) => (i + 1) % names.len(),
                    (Some(i), _) => (i + names.len() - 1) % names.len(),
                };
                self.selected = Some(names[next].clone());
            }
            Key::ToggleReads => {
                self.reads_on = !self.reads_on;
                self.reads_asked_at_s = self.reads_on.then_some(now_s);
                self.reads_confirmed = false;
                if !self.reads_on {
                    self.tags.clear();
                    self.read_times.clear();
                }
                return Some(Command::SetReads(self.reads_on));
            }
        }
        None
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::output::objects::Pair;

    fn dist(pair: &str, t: f64, d: f64) -> Incoming {
        Incoming {
            object: Object::Dist(Dist {
                pair: pair.into(),
                t,
                d,
                d_sd: 0.002,
                state: TrackState::Tracking,
                rssi: -55,
                phase: 100,
                freq: 866_300,
                ant: 1,
                ..Dist::blank()
            }),
            device_reason: None,
        }
    }

    #[test]
    fn estimates_build_the_history_rates_and_the_selection() {
        let mut v = View::new("/run/m6e-track.sock", None);
        for k in 0..=400 {
            // 100 estimates per second of run clock for 4 s.
            v.on_object(&dist("gripper", k as f64 * 0.01, 0.1), 1.0);
        }
        v.on_object(&dist("drawer", 0.5, 0.2), 1.0);
        assert_eq!(v.selected.as_deref(), Some("gripper"), "first pair seen");
        let g = v.selected_pair().unwrap();
        let r = g.reads_per_s().unwrap();
        assert!((r - 100.0).abs() < 1.0, "{r}");
        assert_eq!(g.recent.len(), RECENT_READS);
        assert_eq!(
            v.other_pairs().map(|p| p.name.as_str()).collect::<Vec<_>>(),
            ["drawer"]
        );
        assert_eq!(
            v.pairs["drawer"].reads_per_s(),
            None,
            "one estimate: no rate"
        );
        let (total, all_tags) = v.reader_reads_per_s().unwrap();
        assert!(!all_tags && (total - 100.0).abs() < 1.0);
    }

    #[test]
    fn the_history_keeps_thirty_seconds_and_resets_on_a_new_run() {
        let mut v = View::new("s", None);
        for k in 0..=40 {
            v.on_object(&dist("g", k as f64, 0.1), 0.0);
        }
        let h = &v.pairs["g"].history;
        assert_eq!((h.front().unwrap().t, h.back().unwrap().t), (10.0, 40.0));
        // A POLL reply repeating the last estimate adds nothing.
        v.on_object(&dist("g", 40.0, 0.1), 1.0);
        assert_eq!(v.pairs["g"].history.len(), 31);
        v.on_object(&dist("g", 0.5, 0.3), 2.0);
        assert_eq!(v.pairs["g"].history.len(), 1, "the run clock went back");
    }

    #[test]
    fn pair_objects_set_the_state_and_pause_freezes_the_chart() {
        let mut v = View::new("s", Some("g"));
        v.on_object(&dist("g", 1.0, 0.1), 0.0);
        v.on_object(
            &Incoming {
                object: Object::Pair(Pair {
                    pair: "g".into(),
                    t: 3.0,
                    state: TrackState::Stale,
                    reason: "no probe read for 2.0 s".into(),
                }),
                device_reason: None,
            },
            2.0,
        );
        assert_eq!(v.pairs["g"].state, TrackState::Stale);
        assert_eq!(v.on_key(Key::PauseChart, 2.0), None);
        v.on_object(&dist("g", 4.0, 0.2), 3.0);
        assert_eq!(v.pairs["g"].chart_points().len(), 1, "frozen");
        assert_eq!(
            v.pairs["g"].last.as_ref().unwrap().d,
            0.2,
            "numbers still move"
        );
        v.on_key(Key::PauseChart, 4.0);
        assert_eq!(v.pairs["g"].chart_points().len(), 2);
    }

    #[test]
    fn keys_switch_pairs_and_ask_for_reads() {
        let mut v = View::new("s", None);
        assert_eq!(v.on_key(Key::NextPair, 0.0), None, "no pair yet");
        for p in ["a", "b", "c"] {
            v.on_object(&dist(p, 1.0, 0.1), 0.0);
        }
        v.on_key(Key::NextPair, 0.0);
        assert_eq!(v.selected.as_deref(), Some("b"));
        v.on_key(Key::PreviousPair, 0.0);
        v.on_key(Key::PreviousPair, 0.0);
        assert_eq!(v.selected.as_deref(), Some("c"), "wraps");
        assert_eq!(
            v.on_key(Key::ToggleReads, 1.0),
            Some(Command::SetReads(true))
        );
        assert_eq!(v.on_key(Key::Quit, 1.0), Some(Command::Quit));
    }

    #[test]
    fn the_link_remembers_when_the_daemon_went_away() {
        let mut v = View::new("s", None);
        v.on_link(
            LinkEvent::Failed {
                error: "No such file or directory".into(),
                attempt: 1,
                retry_in_s: 0.25,
            },
            0.0,
        );
        assert!(matches!(v.link, Link::Connecting { attempt: 1, .. }));
        v.on_link(LinkEvent::Connected, 1.0);
        assert_eq!(v.recently_reconnected(1.5), None, "a first connection");
        v.on_link(
            LinkEvent::Lost {
                reason: "closed".into(),
            },
            10.0,
        );
        v.on_link(
            LinkEvent::Failed {
                error: "Connection refused".into(),
                attempt: 2,
                retry_in_s: 2.0,
            },
            11.0,
        );
        let Link::Gone {
            at_s, retry_at_s, ..
        } = &v.link
        else {
            panic!("{:?}", v.link)
        };
        assert_eq!((*at_s, *retry_at_s), (10.0, Some(13.0)));
        v.on_link(LinkEvent::Connected, 14.0);
        assert_eq!(v.recently_reconnected(15.0), Some(4.0));
        assert_eq!(v.recently_reconnected(30.0), None);
    }
}

//! The watch's screen drawn from its [`View`] (pure: a frame in, no I/O). Laid out for 80×24
//! and up: title, connection, reader (2 lines), the selected pair (5), one row per other pair,
//! the raw `READ` table when asked for, the distance chart in what is left, the keys.

use ratatui::layout::{Alignment, Constraint, Layout, Rect};
use ratatui::style::{Color, Modifier, Style};
use ratatui::symbols::Marker;
use ratatui::text::{Line, Span};
use ratatui::widgets::{Axis, Block, Borders, Chart, Dataset, GraphType, Paragraph};
use ratatui::Frame;

use crate::output::objects::TrackState;

use super::state::{Link, PairView, View, CHART_SPAN_S};

/// `d = 12.3 cm ± 0.2`: the distance and its 1σ in cm, as it is read back from the screen
/// (a σ under 0.1 cm gets two decimals).
pub fn distance_text(d_m: f64, d_sd_m: f64) -> String {
    format!("d = {:.1} cm ± {}", d_m * 100.0, sd_cm(d_sd_m))
}

fn sd_cm(sd_m: f64) -> String {
    let cm = sd_m * 100.0;
    if cm < 0.1 {
        format!("{cm:.2}")
    } else {
        format!("{cm:.1}")
    }
}

/// `v = -1.2 cm/s ± 0.3`.
pub fn velocity_text(v_m_s: f64, v_sd_m_s: f64) -> String {
    format!("v = {:+.1} cm/s ± {}", v_m_s * 100.0, sd_cm(v_sd_m_s))
}

pub fn state_word(s: TrackState) -> &'static str {
    match s {
        TrackState::Converging => "converging",
        TrackState::Tracking => "tracking",
        TrackState::Lost => "lost",
        TrackState::Stale => "stale",
    }
}

fn state_style(s: TrackState) -> Style {
    let colour = match s {
        TrackState::Converging => Color::Yellow,
        TrackState::Tracking => Color::Green,
        TrackState::Lost => Color::Red,
        TrackState::Stale => Color::Magenta,
    };
    Style::default().fg(colour).add_modifier(Modifier::BOLD)
}

/// A duration for a person: `0.4 s`, `12 s`, `3 min`, `2 h`.
pub fn age_text(s: f64) -> String {
    let s = s.max(0.0);
    if s < 10.0 {
        format!("{s:.1} s")
    } else if s < 120.0 {
        format!("{s:.0} s")
    } else if s < 7200.0 {
        format!("{:.0} min", s / 60.0)
    } else {
        format!("{:.0} h", s / 3600.0)
    }
}

fn rate_text(r: Option<f64>) -> String {
    match r {
        Some(r) => format!("{r:.0}/s"),
        None => "-/s".into(),
    }
}

const DIM: Style = Style::new().fg(Color::DarkGray);

/// Draws the whole screen.
pub fn render(frame: &mut Frame, view: &View, now_s: f64) {
    let area = frame.area();
    let others = view.other_pairs().count() as u16;
    // Fixed rows: title, link, reader (2), selected pair (5), keys.
    let fixed = 10u16;
    let free = area.height.saturating_sub(fixed);
    // The chart keeps at least 5 rows; the other pairs and the READ table share the rest.
    let spare = free.saturating_sub(5);
    let others_rows = others.min(spare);
    let reads_rows = if view.reads_on {
        let want = view.tags.len().max(1) as u16 + 2;
        want.min((spare - others_rows).max(3.min(free)))
    } else {
        0
    };
    let [title, link, reader, selected, rows, reads, chart, keys] = Layout::vertical([
        Constraint::Length(1),
        Constraint::Length(1),
        Constraint::Length(2),
        Constraint::Length(5),
        Constraint::Length(others_rows),
        Constraint::Length(reads_rows),
        Constraint::Min(0),
        Constraint::Length(1),
    ])
    .areas(area);
    render_title(frame, title, view);
    render_link(frame, link, view, now_s);
    render_reader(frame, reader, view, now_s);
    render_selected(frame, selected, view, now_s);
    render_others(frame, rows, view, now_s);
    if view.reads_on {
        render_reads(frame, reads, view, now_s);
    }
    render_chart(frame, chart, view);
    render_keys(frame, keys, view);
}

fn render_title(frame: &mut Frame, area: Rect, view: &View) {
    let bar = Style::new().bg(Color::Blue).fg(Color::White);
    let mut left = format!(" m6e-track watch  {}", view.socket);
    if let Some(r) = &view.release {
        left.push_str(&format!("  daemon {r}"));
    }
    let (word, colour) = match view.link {
        Link::Connected { .. } => (" CONNECTED ", Color::Green),
        Link::Connecting { .. } => (" CONNECTING ", Color::Yellow),
        Link::Gone { .. } => (" DISCONNECTED ", Color::Red),
    };
    frame.render_widget(Paragraph::new(left).style(bar), area);
    frame.render_widget(
        Paragraph::new(Span::styled(
            word,
            Style::new()
                .bg(colour)
                .fg(Color::Black)
                .add_modifier(Modifier::BOLD),
        ))
        .alignment(Alignment::Right),
        area,
    );
}

fn retry_text(retry_at_s: Option<f64>, attempt: u32, now_s: f64) -> String {
    match retry_at_s {
        Some(at) if at > now_s => {
            format!("reconnecting in {:.1} s (try {})", at - now_s, attempt + 1)
        }
        _ => "reconnecting now".into(),
    }
}

fn render_link(frame: &mut Frame, area: Rect, view: &View, now_s: f64) {
    let line = match &view.link {
        Link::Connecting { error: None, .. } => {
            Line::styled(format!("connecting to {} ...", view.socket), DIM)
        }
        Link::Connecting {
            error: Some(e),
            attempt,
            retry_at_s,
        } => Line::styled(
            format!(
                "cannot connect: {e}; {}",
                retry_text(*retry_at_s, *attempt, now_s)
            ),
            Style::new().fg(Color::Yellow),
        ),
        Link::Connected { since_s, .. } => match view.recently_reconnected(now_s) {
            Some(away_s) => Line::styled(
                format!(
                    "reconnected: the daemon was away {}; the values are live again",
                    age_text(away_s)
                ),
                Style::new().fg(Color::Green).add_modifier(Modifier::BOLD),
            ),
            None => Line::styled(
                format!("live, connected for {}", age_text(now_s - since_s)),
                DIM,
            ),
        },
        Link::Gone {
            at_s,
            attempt,
            retry_at_s,
            ..
        } => Line::styled(
            format!(
                "daemon gone {} ago: last values shown; {}",
                age_text(now_s - at_s),
                retry_text(*retry_at_s, *attempt, now_s)
            ),
            Style::new().fg(Color::Red).add_modifier(Modifier::BOLD),
        ),
    };
    frame.render_widget(Paragraph::new(line), area);
}

fn render_reader(frame: &mut Frame, area: Rect, view: &View, now_s: f64) {
    let label = Span::styled("reader  ", Style::new().add_modifier(Modifier::BOLD));
    let mut first = vec![label];
    match &view.reader.device {
        Some(d) => {
            first.push(Span::raw(format!("{} ", d.path)));
            if d.activated {
                first.push(Span::styled("attached", Style::new().fg(Color::Green)));
            } else {
                first.push(Span::styled(
                    "LOST",
                    Style::new().fg(Color::Red).add_modifier(Modifier::BOLD),
                ));
                if let Some(r) = &view.reader.reason {
                    first.push(Span::raw(format!(": {r}")));
                }
            }
            if let Some(m) = &d.model {
                first.push(Span::raw(format!("  {m}")));
            }
            if let Some(f) = &d.firmware {
                first.push(Span::raw(format!("  fw {f}")));
            }
        }
        None if view.reader.devices_answered => {
            first.push(Span::styled("none reported (a replay has none)", DIM))
        }
        None => first.push(Span::styled("no DEVICE yet", DIM)),
    }
    match view.reader_reads_per_s() {
        Some((r, true)) => first.push(Span::raw(format!("  {r:.0} reads/s (all tags)"))),
        Some((r, false)) => first.push(Span::raw(format!("  {r:.0} reads/s (pairs' probes)"))),
        None => {}
    }
    let mut second = Vec::new();
    if let Link::Gone { reason, error, .. } = &view.link {
        let mut s = format!("connection: {reason}");
        if let Some(e) = error {
            s.push_str(&format!("; last try: {e}"));
        }
        second.push(Span::styled(s, Style::new().fg(Color::Red)));
    } else {
        if let Some(at) = view.lag_at_s {
            second.push(Span::styled(
                format!(
                    "LAG: this view fell behind, {} objects missed ({} ago)  ",
                    view.lag_dropped,
                    age_text(now_s - at)
                ),
                Style::new().fg(Color::Yellow).add_modifier(Modifier::BOLD),
            ));
        }
        match view.notices.back() {
            Some(n) => second.push(Span::raw(format!(
                "{} ({} ago)",
                n.text,
                age_text(now_s - n.at_s)
            ))),
            None if view.lag_at_s.is_none() => {
                second.push(Span::styled("no STATUS notice, no LAG", DIM))
            }
            None => {}
        }
    }
    frame.render_widget(
        Paragraph::new(vec![Line::from(first), Line::from(second)]),
        area,
    );
}

fn render_selected(frame: &mut Frame, area: Rect, view: &View, now_s: f64) {
    let Some(pair) = view.selected_pair() else {
        let title = match &view.selected {
            Some(name) => format!(" {name}: no estimate yet "),
            None => " waiting for a pair's first estimate ".into(),
        };
        frame.render_widget(
            Paragraph::new(Line::styled(
                "no DIST or PAIR object received for it yet",
                DIM,
            ))
            .block(Block::bordered().title(title)),
            area,
        );
        return;
    };
    let title = Line::from(vec![
        Span::styled(
            format!(" {} ", pair.name),
            Style::new().add_modifier(Modifier::BOLD),
        ),
        Span::styled(
            format!("{} ", state_word(pair.state)),
            state_style(pair.state),
        ),
    ]);
    let mut lines = Vec::new();
    match &pair.last {
        Some(d) => {
            lines.push(Line::from(vec![
                Span::styled(
                    distance_text(d.d, d.d_sd),
                    Style::new().add_modifier(Modifier::BOLD),
                ),
                Span::raw("   "),
                Span::raw(velocity_text(d.v, d.v_sd)),
                Span::raw(format!(
                    "   {} reads/s",
                    rate_text(pair.reads_per_s()).trim_end_matches("/s")
                )),
                Span::raw(format!(
                    "   {} ago",
                    age_text(now_s - pair.last_at_s.unwrap_or(now_s))
                )),
            ]));
            let mut second = format!(
                "t {:.2} s  hyp #{}, {} live, conf {:.2}  ant {}",
                d.t, d.hyp, d.hyps, d.conf, d.ant
            );
            if let Some(r) = &pair.reason {
                second.push_str(&format!("  PAIR: {r}"));
            }
            lines.push(Line::raw(second));
            // As many of the last probe reads as the width holds, newest first.
            let room = usize::from(area.width.saturating_sub(2));
            let mut text = String::from("reads");
            for r in &pair.recent {
                let one = format!(
                    " {} {} dBm {:>3}° {:.1} MHz",
                    if text.len() > 5 { "|" } else { "" },
                    r.rssi_dbm,
                    r.phase_deg,
                    f64::from(r.freq_khz) / 1000.0
                );
                if text.chars().count() + one.chars().count() > room {
                    break;
                }
                text.push_str(&one);
            }
            lines.push(Line::raw(text));
        }
        None => {
            lines.push(Line::styled("no estimate yet", DIM));
            if let Some(r) = &pair.reason {
                lines.push(Line::raw(format!("PAIR: {r}")));
            }
        }
    }
    frame.render_widget(
        Paragraph::new(lines).block(Block::bordered().title(title)),
        area,
    );
}

fn pair_row(pair: &PairView, now_s: f64) -> Line<'static> {
    let mut spans = vec![Span::styled(
        format!("{:<12} ", pair.name),
        Style::new().add_modifier(Modifier::BOLD),
    )];
    match &pair.last {
        Some(d) => {
            spans.push(Span::raw(format!(
                "{:<18} {:>+5.1} cm/s  ",
                distance_text(d.d, d.d_sd),
                d.v * 100.0
            )));
            spans.push(Span::styled(
                format!("{:<10}", state_word(pair.state)),
                state_style(pair.state),
            ));
            spans.push(Span::raw(format!(
                " {:>5}  {} ago",
                rate_text(pair.reads_per_s()),
                age_text(now_s - pair.last_at_s.unwrap_or(now_s))
            )));
        }
        None => {
            spans.push(Span::styled("no estimate yet  ", DIM));
            spans.push(Span::styled(
                state_word(pair.state).to_string(),
                state_style(pair.state),
            ));
        }
    }
    Line::from(spans)
}

fn render_others(frame: &mut Frame, area: Rect, view: &View, now_s: f64) {
    if area.height == 0 {
        return;
    }
    let all: Vec<&PairView> = view.other_pairs().collect();
    let fits = area.height as usize;
    let mut lines: Vec<Line> = Vec::new();
    if all.len() > fits {
        lines.extend(all[..fits - 1].iter().map(|p| pair_row(p, now_s)));
        lines.push(Line::styled(
            format!("... {} more pairs (Tab to see them)", all.len() + 1 - fits),
            DIM,
        ));
    } else {
        lines.extend(all.iter().map(|p| pair_row(p, now_s)));
    }
    frame.render_widget(Paragraph::new(lines), area);
}

fn render_reads(frame: &mut Frame, area: Rect, view: &View, now_s: f64) {
    let block = Block::new()
        .borders(Borders::TOP | Borders::BOTTOM)
        .title(" READ objects of all tags (r hides) ");
    let mut tags: Vec<_> = view.tags.values().collect();
    tags.sort_by(|a, b| b.count.cmp(&a.count).then(a.epc.cmp(&b.epc)));
    let lines: Vec<Line> = if tags.is_empty() {
        let asked = if view.is_connected() {
            "asked the daemon for them (?WATCH={\"reads\":true})"
        } else {
            "will ask the daemon for them when connected"
        };
        let answer = if view.reads_confirmed {
            "; it agreed, none yet"
        } else {
            "; none yet"
        };
        vec![Line::styled(format!("{asked}{answer}"), DIM)]
    } else {
        tags.iter()
            .map(|t| {
                Line::raw(format!(
                    "{:<24} {:>6} {:>6} {:>4} dBm {:>3}° ant {}  {} ago",
                    t.epc,
                    t.count,
                    rate_text(t.reads_per_s()),
                    t.last.rssi,
                    t.last.phase,
                    t.last.ant,
                    age_text(now_s - t.last_at_s)
                ))
            })
            .collect()
    };
    frame.render_widget(Paragraph::new(lines).block(block), area);
}

fn render_chart(frame: &mut Frame, area: Rect, view: &View) {
    if area.height < 3 {
        return;
    }
    let Some(pair) = view.selected_pair() else {
        frame.render_widget(Block::bordered().title(" distance "), area);
        return;
    };
    let points = pair.chart_points();
    let mut title = format!(" {}: d over the last {CHART_SPAN_S:.0} s, cm ", pair.name);
    // The band needs room to read as a band: a few rows of plot.
    let band = area.height >= 8;
    if band {
        title.push_str("(±2σ dotted) ");
    }
    let block = Block::bordered().title(title);
    let block = if view.paused {
        block.title(
            Line::styled(
                " PAUSED (p resumes) ",
                Style::new().fg(Color::Yellow).add_modifier(Modifier::BOLD),
            )
            .right_aligned(),
        )
    } else {
        block
    };
    let Some(last) = points.last() else {
        frame.render_widget(
            Paragraph::new(Line::styled("no estimate yet", DIM)).block(block),
            area,
        );
        return;
    };
    let (x0, x1) = (last.t - CHART_SPAN_S, last.t);
    let line: Vec<(f64, f64)> = points.iter().map(|p| (p.t, p.d_m * 100.0)).collect();
    let upper: Vec<(f64, f64)> = points
        .iter()
        .map(|p| (p.t, (p.d_m + 2.0 * p.d_sd_m) * 100.0))
        .collect();
    let lower: Vec<(f64, f64)> = points
        .iter()
        .map(|p| (p.t, ((p.d_m - 2.0 * p.d_sd_m) * 100.0).max(0.0)))
        .collect();
    let (mut lo, mut hi) = span(
        if band { &lower } else { &line },
        if band { &upper } else { &line },
    );
    if hi - lo < 1.0 {
        let mid = (hi + lo) / 2.0;
        (lo, hi) = (mid - 0.5, mid + 0.5);
    }
    let pad = (hi - lo) * 0.05;
    let (lo, hi) = ((lo - pad).max(0.0), hi + pad);
    let mut datasets = Vec::new();
    if band {
        for data in [&upper, &lower] {
            datasets.push(
                Dataset::default()
                    .marker(Marker::Dot)
                    .graph_type(GraphType::Scatter)
                    .style(Style::new().fg(Color::DarkGray))
                    .data(data),
            );
        }
    }
    datasets.push(
        Dataset::default()
            .marker(Marker::Braille)
            .graph_type(GraphType::Line)
            .style(Style::new().fg(Color::Cyan))
            .data(&line),
    );
    let chart = Chart::new(datasets)
        .block(block)
        .legend_position(None)
        .x_axis(Axis::default().bounds([x0, x1]).style(DIM).labels([
            format!("-{CHART_SPAN_S:.0} s"),
            format!("-{:.0} s", CHART_SPAN_S / 2.0),
            format!("t {x1:.1} s"),
        ]))
        .y_axis(Axis::default().bounds([lo, hi]).style(DIM).labels([
            format!("{lo:.1}"),
            format!("{:.1}", (lo + hi) / 2.0),
            format!("{hi:.1}"),
        ]));
    frame.render_widget(chart, area);
}

fn span(low: &[(f64, f64)], high: &[(f64, f64)]) -> (f64, f64) {
    let lo = low.iter().map(|p| p.1).fold(f64::INFINITY, f64::min);
    let hi = high.iter().map(|p| p.1).fold(f64::NEG_INFINITY, f64::max);
    (lo, hi)
}

fn render_keys(frame: &mut Frame, area: Rect, view: &View) {
    let key = Style::new().add_modifier(Modifier::REVERSED);
    let spans = vec![
        Span::styled(" q ", key),
        Span::raw(" quit  "),
        Span::styled(" p ", key),
        Span::raw(if view.paused {
            " resume chart  "
        } else {
            " pause chart  "
        }),
        Span::styled(" Tab/←→ ", key),
        Span::raw(" pair  "),
        Span::styled(" r ", key),
        Span::raw(if view.reads_on {
            " raw READs: on"
        } else {
            " raw READs: off"
        }),
    ];
    frame.render_widget(Paragraph::new(Line::from(spans)), area);
}

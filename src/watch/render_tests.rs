//! What a frame shows for given objects, through ratatui's test backend, at 80×24 and larger.

use ratatui::backend::TestBackend;
use ratatui::buffer::Buffer;
use ratatui::style::Color;
use ratatui::Terminal;

use super::render::{distance_text, render};
use super::state::{Key, LinkEvent, View};
use super::wire::parse_line;

/// The screen as text lines, and its cells (for colours).
fn draw(view: &View, width: u16, height: u16, now_s: f64) -> (Vec<String>, Buffer) {
    let mut terminal = Terminal::new(TestBackend::new(width, height)).unwrap();
    terminal.draw(|f| render(f, view, now_s)).unwrap();
    let buffer = terminal.backend().buffer().clone();
    let lines = (0..height)
        .map(|y| {
            (0..width)
                .map(|x| buffer[(x, y)].symbol().to_string())
                .collect::<String>()
        })
        .collect();
    (lines, buffer)
}

fn feed(view: &mut View, lines: &[&str], now_s: f64) {
    for line in lines {
        let incoming = parse_line(line).unwrap().unwrap();
        view.on_object(&incoming, now_s);
    }
}

fn dist_line(pair: &str, t: f64, d: f64, d_sd: f64, state: &str) -> String {
    format!(
        r#"{{"class":"DIST","pair":"{pair}","t":{t},"d":{d},"d_sd":{d_sd},"v":-0.012,"v_sd":0.003,"state":"{state}","hyp":3,"hyps":12,"conf":0.87,"rssi":-58,"phase":120,"freq":867500,"ant":1}}"#
    )
}

/// A connected view with two pairs, a reader and a STATUS notice, 10 s of estimates.
fn two_pairs() -> View {
    let mut v = View::new("/run/m6e-track.sock", Some("gripper"));
    v.on_link(LinkEvent::Connected, 0.0);
    feed(
        &mut v,
        &[
            r#"{"class":"VERSION","release":"0.1.0","proto_major":1,"proto_minor":0}"#,
            r#"{"class":"DEVICE","path":"/dev/m6e","activated":true,"model":"M6e","firmware":"01.21.01.19"}"#,
        ],
        0.0,
    );
    for k in 0..=500 {
        let t = k as f64 * 0.02;
        let d = 0.10 + 0.002 * t;
        feed(&mut v, &[&dist_line("gripper", t, d, 0.002, "tracking")], t);
        if k % 2 == 0 {
            feed(
                &mut v,
                &[&dist_line("drawer", t, 0.081, 0.0004, "converging")],
                t,
            );
        }
    }
    feed(
        &mut v,
        &[
            r#"{"class":"STATUS","t":9.5,"code":1284,"name":"temperature exceeds limits","message":"cool it"}"#,
        ],
        9.5,
    );
    v
}

fn find(lines: &[String], needle: &str) -> Option<(u16, u16)> {
    lines.iter().enumerate().find_map(|(y, l)| {
        l.find(needle)
            .map(|byte| (l[..byte].chars().count() as u16, y as u16))
    })
}

fn has(lines: &[String], needle: &str) -> bool {
    find(lines, needle).is_some()
}

#[test]
fn at_80x24_the_selected_pair_the_others_the_reader_and_the_chart() {
    let v = two_pairs();
    let (lines, buffer) = draw(&v, 80, 24, 10.1);
    let screen = lines.join("\n");
    // The last gripper estimate: t = 10, d = 0.12 m.
    assert!(has(&lines, "d = 12.0 cm ± 0.2"), "{screen}");
    assert!(has(&lines, "v = -1.2 cm/s ± 0.3"), "{screen}");
    assert!(has(&lines, "50 reads/s"), "{screen}");
    assert!(has(&lines, "0.1 s ago"), "{screen}");
    assert!(has(&lines, "-58 dBm 120° 867.5 MHz"), "{screen}");
    // The other pair's row, its small σ with two decimals.
    let row = lines
        .iter()
        .find(|l| l.starts_with("drawer"))
        .expect(&screen);
    assert!(row.contains("d = 8.1 cm ± 0.04"), "{row}");
    assert!(row.contains("converging") && row.contains("25/s"), "{row}");
    assert!(
        has(&lines, "/dev/m6e attached  M6e  fw 01.21.01.19"),
        "{screen}"
    );
    assert!(has(&lines, "75 reads/s (pairs' probes)"), "{screen}");
    assert!(
        has(&lines, "STATUS 0x0504 temperature exceeds limits: cool it"),
        "{screen}"
    );
    assert!(
        has(&lines, "CONNECTED") && has(&lines, "daemon 0.1.0"),
        "{screen}"
    );
    assert!(has(&lines, "gripper: d over the last 30 s"), "{screen}");
    assert!(lines[23].contains("q") && lines[23].contains("raw READs: off"));
    // The chart drew the line (braille cells) in the rows between the pair rows and the keys.
    let braille = lines[10..23]
        .iter()
        .flat_map(|l| l.chars())
        .filter(|c| ('\u{2801}'..='\u{28FF}').contains(c))
        .count();
    assert!(braille > 20, "{screen}");
    // The states in colour.
    let (x, y) = find(&lines, "tracking").unwrap();
    assert_eq!(buffer[(x, y)].fg, Color::Green);
    let (x, y) = find(&lines, "converging").unwrap();
    assert_eq!(buffer[(x, y)].fg, Color::Yellow);
}

#[test]
fn larger_terminals_get_the_band_and_more_reads() {
    let v = two_pairs();
    let (small, _) = draw(&v, 80, 24, 10.1);
    let (lines, _) = draw(&v, 132, 40, 10.1);
    let screen = lines.join("\n");
    assert!(has(&lines, "(±2σ dotted)"), "{screen}");
    let reads = |ls: &[String]| {
        ls.iter()
            .find(|l| l.contains("reads ") && l.contains("MHz"))
            .map(|l| l.matches("MHz").count())
            .unwrap()
    };
    assert!(reads(&lines) > reads(&small), "{screen}");
    // The band: dots above and below the line.
    assert!(screen.matches('•').count() > 20, "{screen}");
    assert!(has(&lines, "d = 12.0 cm ± 0.2"));
}

#[test]
fn when_the_daemon_goes_away_the_last_values_stay_and_it_says_so() {
    let mut v = two_pairs();
    v.on_link(
        LinkEvent::Lost {
            reason: "closed by the daemon".into(),
        },
        11.0,
    );
    v.on_link(
        LinkEvent::Failed {
            error: "Connection refused".into(),
            attempt: 2,
            retry_in_s: 0.5,
        },
        13.8,
    );
    let (lines, buffer) = draw(&v, 80, 24, 14.0);
    let screen = lines.join("\n");
    assert!(has(&lines, "DISCONNECTED"), "{screen}");
    assert!(
        has(
            &lines,
            "daemon gone 3.0 s ago: last values shown; reconnecting in 0.3 s (try 3)"
        ),
        "{screen}"
    );
    assert!(
        has(
            &lines,
            "connection: closed by the daemon; last try: Connection refused"
        ),
        "{screen}"
    );
    assert!(
        has(&lines, "d = 12.0 cm ± 0.2"),
        "the last value stays: {screen}"
    );
    assert!(has(&lines, "4.0 s ago"), "its age grows: {screen}");
    let (x, y) = find(&lines, "daemon gone").unwrap();
    assert_eq!(buffer[(x, y)].fg, Color::Red);

    v.on_link(LinkEvent::Connected, 15.0);
    let (lines, _) = draw(&v, 80, 24, 16.0);
    let screen = lines.join("\n");
    assert!(
        has(&lines, "reconnected: the daemon was away 4.0 s"),
        "{screen}"
    );
    assert!(has(&lines, " CONNECTED "), "{screen}");
    let (lines, _) = draw(&v, 80, 24, 30.0);
    assert!(
        has(&lines, "live, connected for 15 s"),
        "{}",
        lines.join("\n")
    );
}

#[test]
fn before_any_daemon_it_says_what_it_waits_for() {
    let mut v = View::new("/tmp/none.sock", Some("gripper"));
    let (lines, _) = draw(&v, 80, 24, 0.0);
    assert!(has(&lines, "connecting to /tmp/none.sock"));
    v.on_link(
        LinkEvent::Failed {
            error: "No such file or directory".into(),
            attempt: 1,
            retry_in_s: 0.25,
        },
        0.0,
    );
    let (lines, _) = draw(&v, 80, 24, 0.1);
    let screen = lines.join("\n");
    assert!(
        has(
            &lines,
            "cannot connect: No such file or directory; reconnecting in 0.1 s (try 2)"
        ),
        "{screen}"
    );
    assert!(has(&lines, "gripper: no estimate yet"), "{screen}");
    assert!(has(&lines, "CONNECTING"), "{screen}");
}

#[test]
fn raw_reads_list_every_tag_and_lag_is_shown() {
    let mut v = two_pairs();
    v.on_key(Key::ToggleReads, 10.0);
    let (lines, _) = draw(&v, 80, 24, 10.0);
    assert!(
        has(
            &lines,
            "asked the daemon for them (?WATCH={\"reads\":true}); none yet"
        ),
        "{}",
        lines.join("\n")
    );
    let read = |epc: &str, t: f64| {
        format!(
            r#"{{"class":"READ","t":{t},"epc":"{epc}","rssi":-61,"phase":33,"freq":865700,"ant":2}}"#
        )
    };
    for k in 0..40 {
        let t = 10.0 + k as f64 * 0.05;
        feed(&mut v, &[&read("E28011700000020A0B0C0D01", t)], t);
        if k % 4 == 0 {
            feed(&mut v, &[&read("E2801170000002FF00000001", t)], t);
        }
    }
    feed(&mut v, &[r#"{"class":"LAG","dropped":120}"#], 12.0);
    let (lines, _) = draw(&v, 80, 24, 12.0);
    let screen = lines.join("\n");
    let first = find(&lines, "E28011700000020A0B0C0D01").expect(&screen);
    let second = find(&lines, "E2801170000002FF00000001").expect(&screen);
    assert!(first.1 < second.1, "most read first: {screen}");
    assert!(
        lines[first.1 as usize].contains("40") && lines[first.1 as usize].contains("-61 dBm"),
        "{screen}"
    );
    assert!(has(&lines, "reads/s (all tags)"), "{screen}");
    assert!(
        has(&lines, "LAG: this view fell behind, 120 objects missed"),
        "{screen}"
    );
    assert!(has(&lines, "raw READs: on"), "{screen}");
    assert!(has(&lines, "d = 12.0 cm ± 0.2"), "still there: {screen}");
}

#[test]
fn many_pairs_fit_80x24_and_tab_switches() {
    let mut v = View::new("s", None);
    v.on_link(LinkEvent::Connected, 0.0);
    for p in 0..20 {
        let name = format!("pair{p:02}");
        feed(
            &mut v,
            &[&dist_line(
                &name,
                1.0,
                0.05 + p as f64 * 0.01,
                0.001,
                "lost",
            )],
            1.0,
        );
    }
    let (lines, buffer) = draw(&v, 80, 24, 1.0);
    let screen = lines.join("\n");
    assert!(has(&lines, "more pairs (Tab to see them)"), "{screen}");
    assert!(has(&lines, " pair00 lost"), "{screen}");
    let (x, y) = find(&lines, "lost").unwrap();
    assert_eq!(buffer[(x, y)].fg, Color::Red);
    assert!(lines[23].contains("raw READs"), "the keys stay: {screen}");
    v.on_key(Key::NextPair, 1.0);
    let (lines, _) = draw(&v, 80, 24, 1.0);
    assert!(has(&lines, " pair01 lost"), "{}", lines.join("\n"));
    assert!(has(&lines, &distance_text(0.06, 0.001)));
}

#[test]
fn pause_freezes_the_chart_and_says_so() {
    let mut v = two_pairs();
    v.on_key(Key::PauseChart, 10.0);
    let (before, _) = draw(&v, 80, 24, 10.0);
    for k in 1..=100 {
        let t = 10.0 + k as f64 * 0.02;
        feed(&mut v, &[&dist_line("gripper", t, 0.3, 0.002, "lost")], t);
    }
    let (after, _) = draw(&v, 80, 24, 12.0);
    let screen = after.join("\n");
    assert!(has(&after, "PAUSED (p resumes)"), "{screen}");
    assert!(
        has(&after, "d = 30.0 cm ± 0.2"),
        "the numbers move on: {screen}"
    );
    assert_eq!(
        before[11..22],
        after[11..22],
        "the chart does not:\n{}\n{screen}",
        before.join("\n")
    );
    v.on_key(Key::PauseChart, 12.0);
    let (resumed, _) = draw(&v, 80, 24, 12.0);
    assert_ne!(resumed[11..22], after[11..22]);
}

#[test]
fn small_terminals_get_what_fits_without_a_panic() {
    let mut v = two_pairs();
    v.on_key(Key::ToggleReads, 10.0);
    for (w, h) in [(1, 1), (20, 5), (40, 10), (80, 12), (80, 14)] {
        let (lines, _) = draw(&v, w, h, 10.1);
        assert_eq!(lines.len(), h as usize);
        if w >= 40 {
            assert!(
                lines[0].starts_with(" m6e-track watch"),
                "{w}x{h}:\n{}",
                lines.join("\n")
            );
        }
    }
    let (lines, _) = draw(&v, 80, 14, 10.1);
    assert!(has(&lines, "d = 12.0 cm ± 0.2"), "{}", lines.join("\n"));
}

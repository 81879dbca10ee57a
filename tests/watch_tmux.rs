//! `m6e-track watch` in a real terminal (tmux, 80×24) against a replay served on a socket: the
//! screen shows each pair's last `DIST` (distance and state) from the replay's stdout, says when
//! the replay has gone, reconnects to the next one and shows its values, lists the raw `READ`s
//! after `r`, and quits on `q`.
//!
//! Where tmux is absent the test says so and skips; `.ci/run` installs it.

use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use m6e_track::sim::trajectory::Trajectory;
use m6e_track::sim::Scenario;
use m6e_track::watch::render::{distance_text, state_word};

const BIN: &str = env!("CARGO_BIN_EXE_m6e-track");
const PROBE_EPC: &str = "E28011700000020A0B0C0D01";

/// A two-pair capture of 3 s (the two-pairs scenario, shortened: the test waits for its end).
fn short_capture(dir: &Path, seed: u64, gripper_to_m: f64) -> PathBuf {
    let mut s = Scenario::named("two-pairs").unwrap();
    s.pairs[0].trajectory = Trajectory::starting_at(0.0, 0.06)
        .move_to(gripper_to_m, 0.05)
        .build()
        .unwrap();
    s.pairs[1].trajectory = Trajectory::starting_at(0.0, 0.09)
        .hold(3.0)
        .build()
        .unwrap();
    let sim = m6e_track::sim::simulate(&s, seed).unwrap();
    let path = dir.join(format!("short{seed}.bin"));
    std::fs::write(&path, &sim.capture).unwrap();
    path
}

/// A private tmux server (its own socket name), killed at the end.
struct Tmux {
    name: String,
}

impl Tmux {
    fn cmd(&self) -> Command {
        let mut c = Command::new("tmux");
        c.args(["-L", &self.name, "-f", "/dev/null"]);
        c
    }

    fn start(&self, width: u16, height: u16, command: &str) {
        let status = self
            .cmd()
            .args(["new-session", "-d", "-s", "watch", "-x"])
            .arg(width.to_string())
            .arg("-y")
            .arg(height.to_string())
            .arg(command)
            .status()
            .unwrap();
        assert!(status.success(), "tmux new-session");
    }

    fn screen(&self) -> String {
        let out = self
            .cmd()
            .args(["capture-pane", "-p", "-t", "watch"])
            .output()
            .unwrap();
        String::from_utf8_lossy(&out.stdout).into_owned()
    }

    fn keys(&self, keys: &str) {
        let status = self
            .cmd()
            .args(["send-keys", "-t", "watch", keys])
            .status()
            .unwrap();
        assert!(status.success());
    }

    fn alive(&self) -> bool {
        self.cmd()
            .args(["has-session", "-t", "watch"])
            .stderr(Stdio::null())
            .status()
            .map(|s| s.success())
            .unwrap_or(false)
    }

    /// The screen once `pred` holds for it; panics with the last screen after `within`
    /// (a bound on behaviour, not a speed measurement).
    fn wait_for(&self, what: &str, within: Duration, pred: impl Fn(&str) -> bool) -> String {
        let start = Instant::now();
        loop {
            let screen = self.screen();
            if pred(&screen) {
                return screen;
            }
            assert!(
                start.elapsed() < within,
                "waited {within:?} for {what}; the screen:\n{screen}"
            );
            std::thread::sleep(Duration::from_millis(100));
        }
    }
}

impl Drop for Tmux {
    fn drop(&mut self) {
        let _ = self.cmd().arg("kill-server").stderr(Stdio::null()).status();
    }
}

/// A replay serving the socket, its stdout to a file.
fn replay(capture: &Path, sock: &Path, stdout: &Path) -> Child {
    let child = Command::new(BIN)
        .args(["--replay"])
        .arg(capture)
        .args(["--realtime", "--reads", "--socket"])
        .arg(sock)
        .stdout(std::fs::File::create(stdout).unwrap())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let start = Instant::now();
    while !sock.exists() {
        assert!(start.elapsed() < Duration::from_secs(10), "no socket");
        std::thread::sleep(Duration::from_millis(10));
    }
    child
}

/// What the screen must show for a pair at the end of a replay: its last DIST's distance
/// text, and its state (the last DIST's, or a later PAIR's).
fn expected(stdout: &Path, pair: &str) -> (String, &'static str) {
    let text = std::fs::read_to_string(stdout).unwrap();
    let mut last = None;
    let mut state = None;
    for line in text.lines() {
        let v: serde_json::Value = serde_json::from_str(line).unwrap();
        if v["pair"] != pair {
            continue;
        }
        if v["class"] == "DIST" {
            last = Some((v["d"].as_f64().unwrap(), v["d_sd"].as_f64().unwrap()));
        }
        if v["class"] == "DIST" || v["class"] == "PAIR" {
            state = Some(v["state"].as_str().unwrap().to_string());
        }
    }
    let (d, d_sd) = last.unwrap_or_else(|| panic!("no DIST of {pair}"));
    let state: m6e_track::output::objects::TrackState =
        serde_json::from_value(serde_json::Value::String(state.unwrap())).unwrap();
    (distance_text(d, d_sd), state_word(state))
}

fn check_pairs(screen: &str, stdout: &Path) {
    let (g_text, g_state) = expected(stdout, "gripper");
    let (d_text, d_state) = expected(stdout, "drawer");
    // The selected pair: its state in the box's title, its distance inside.
    let title = screen
        .lines()
        .find(|l| l.contains(" gripper "))
        .unwrap_or_else(|| panic!("no gripper box:\n{screen}"));
    assert!(title.contains(g_state), "gripper {g_state}:\n{screen}");
    assert!(screen.contains(&g_text), "gripper {g_text}:\n{screen}");
    let row = screen
        .lines()
        .find(|l| l.starts_with("drawer"))
        .unwrap_or_else(|| panic!("no drawer row:\n{screen}"));
    assert!(
        row.contains(&d_text) && row.contains(d_state),
        "drawer {d_text} {d_state}:\n{screen}"
    );
}

#[test]
fn watch_in_tmux_shows_the_last_dist_survives_the_daemon_and_reconnects() {
    if Command::new("tmux").arg("-V").output().is_err() {
        eprintln!("tmux is not installed: skipping (apt-get install tmux)");
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    let sock = dir.path().join("m6e.sock");
    let first = short_capture(dir.path(), 21, 0.16);
    let second = short_capture(dir.path(), 22, 0.08);
    let (out1, out2) = (
        dir.path().join("out1.ndjson"),
        dir.path().join("out2.ndjson"),
    );
    let tmux = Tmux {
        name: format!("m6e-watch-test-{}", std::process::id()),
    };

    let mut daemon = replay(&first, &sock, &out1);
    tmux.start(
        80,
        24,
        // Quoted for the shell tmux runs it in.
        &format!("'{BIN}' watch --socket '{}' --pair gripper", sock.display()),
    );
    let long = Duration::from_secs(10);
    tmux.wait_for("the first estimate", long, |s| s.contains("d = "));
    tmux.keys("r");
    tmux.wait_for("the probe's READs", long, |s| s.contains(PROBE_EPC));
    assert!(daemon.wait().unwrap().success());

    let screen = tmux.wait_for("the end of the replay", long, |s| {
        s.contains("DISCONNECTED")
    });
    assert!(
        screen.contains("daemon gone") && screen.contains("last values shown"),
        "{screen}"
    );
    assert!(screen.contains("reconnecting"), "{screen}");
    check_pairs(&screen, &out1);
    assert!(
        screen.contains(PROBE_EPC),
        "the READ table stays:\n{screen}"
    );

    // The next daemon on the same socket: the watch finds it and shows its values.
    let mut daemon = replay(&second, &sock, &out2);
    tmux.wait_for("the reconnection", long, |s| {
        s.contains("reconnected: the daemon was away")
    });
    assert!(daemon.wait().unwrap().success());
    let screen = tmux.wait_for("the second replay's end", long, |s| {
        s.contains("DISCONNECTED")
    });
    check_pairs(&screen, &out2);
    assert_ne!(
        expected(&out1, "gripper").0,
        expected(&out2, "gripper").0,
        "the second replay ends elsewhere, so the screen changed"
    );

    tmux.keys("q");
    let start = Instant::now();
    while tmux.alive() {
        assert!(start.elapsed() < long, "q did not quit:\n{}", tmux.screen());
        std::thread::sleep(Duration::from_millis(50));
    }
}

/// With stdout not a terminal, `watch` prints the `--format text` lines of the objects.
#[test]
fn watch_into_a_pipe_prints_text_lines() {
    let dir = tempfile::tempdir().unwrap();
    let sock = dir.path().join("m6e.sock");
    let capture = short_capture(dir.path(), 23, 0.12);
    let out = dir.path().join("out.ndjson");
    let mut daemon = replay(&capture, &sock, &out);
    let mut watch = Command::new(BIN)
        .args(["watch", "--pair", "drawer", "--socket"])
        .arg(&sock)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    assert!(daemon.wait().unwrap().success());
    // The replay's end is said on stderr; the watch keeps retrying until it is ended.
    std::thread::sleep(Duration::from_millis(500));
    watch.kill().unwrap();
    let got = watch.wait_with_output().unwrap();
    let text = String::from_utf8(got.stdout).unwrap();
    let lines: Vec<&str> = text.lines().collect();
    let last = lines
        .iter()
        .rev()
        .find(|l| l.contains(" DIST "))
        .unwrap_or_else(|| panic!("no DIST line: {text}"));
    assert!(last.contains(" DIST drawer d="), "{last}");
    assert!(
        lines.iter().all(|l| !l.contains("gripper")),
        "--pair drawer only: {text}"
    );
    // The same line the daemon's --format text gives for its last DIST of drawer.
    let want = std::fs::read_to_string(&out)
        .unwrap()
        .lines()
        .rev()
        .find(|l| l.contains("\"DIST\"") && l.contains("\"drawer\""))
        .map(|l| {
            let v: serde_json::Value = serde_json::from_str(l).unwrap();
            format!(
                "DIST drawer d={:.4}±{:.4} m",
                v["d"].as_f64().unwrap(),
                v["d_sd"].as_f64().unwrap()
            )
        })
        .unwrap();
    assert!(last.contains(&want), "{last} vs {want}");
    let stderr = String::from_utf8(got.stderr).unwrap();
    assert!(
        stderr.contains("connected to") && stderr.contains("closed by the daemon; reconnecting"),
        "{stderr}"
    );
}

//! `m6e-track mqtt` against a real Mosquitto: each test starts its own broker on a free loopback
//! port with a generated configuration, a `--realtime` replay serving a socket, the bridge, and
//! a subscriber (rumqttc) that collects what arrives.
//!
//! Where Mosquitto is absent the tests say so and pass, except under CI (`CI` set), where
//! `.ci/run` installs it and its absence is a failure.

use std::collections::{BTreeSet, HashMap};
use std::net::TcpStream;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use rumqttc::{Client, Event, MqttOptions, Packet, QoS};

const BIN: &str = env!("CARGO_BIN_EXE_m6e-track");
const FIXTURE: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/fixtures/stationary.bin");

fn mosquitto() -> Option<PathBuf> {
    let path = std::env::var("PATH").unwrap_or_default();
    let found = path
        .split(':')
        .chain(["/usr/sbin", "/usr/local/sbin"])
        .map(|d| Path::new(d).join("mosquitto"))
        .find(|p| p.is_file());
    if found.is_none() {
        assert!(
            std::env::var_os("CI").is_none(),
            "mosquitto is not installed (.ci/run installs it)"
        );
        eprintln!("SKIPPED: mosquitto is not installed (.ci/run installs it)");
    }
    found
}

fn free_port() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port()
}

fn wait_for(what: &str, timeout: Duration, mut ok: impl FnMut() -> bool) {
    let start = Instant::now();
    while !ok() {
        assert!(start.elapsed() < timeout, "timed out waiting for {what}");
        std::thread::sleep(Duration::from_millis(20));
    }
}

/// A Mosquitto of the test's own, stopped on drop.
struct Broker {
    exe: PathBuf,
    conf: PathBuf,
    port: u16,
    child: Option<Child>,
}

impl Broker {
    /// `listeners` is the configuration after the common part (one `listener` line or more).
    fn start(exe: PathBuf, dir: &Path, port: u16, listeners: &str) -> Broker {
        let conf = dir.join("mosquitto.conf");
        let store = dir.join("store");
        std::fs::create_dir_all(&store).unwrap();
        // Persistence and queued QoS 0 messages so that a subscriber's session (and what it
        // missed) lives through a broker restart. Started as root, mosquitto switches to the
        // user `mosquitto`, which cannot write the store in our private temporary directory:
        // the session would then be lost at the restart, and with it what the bridge sent
        // before the subscriber was back. So it stays root when we are.
        use std::os::unix::fs::MetadataExt;
        let stay_root = if std::fs::metadata(&store).unwrap().uid() == 0 {
            "user root\n"
        } else {
            ""
        };
        std::fs::write(
            &conf,
            format!(
                "{stay_root}persistence true\npersistence_location {}/\nqueue_qos0_messages true\n\
                 max_queued_messages 0\nlog_dest stderr\nlog_type error\nlog_type warning\n\
                 {listeners}\n",
                store.display()
            ),
        )
        .unwrap();
        let mut b = Broker {
            exe,
            conf,
            port,
            child: None,
        };
        b.restart();
        b
    }

    fn restart(&mut self) {
        assert!(self.child.is_none());
        let child = Command::new(&self.exe)
            .arg("-c")
            .arg(&self.conf)
            .stdout(Stdio::null())
            .spawn()
            .unwrap();
        self.child = Some(child);
        let port = self.port;
        wait_for("the broker's port", Duration::from_secs(10), || {
            TcpStream::connect(("127.0.0.1", port)).is_ok()
        });
    }

    /// SIGTERM: the broker saves its sessions and exits.
    fn stop(&mut self) {
        if let Some(mut c) = self.child.take() {
            signal(&c, "TERM");
            c.wait().unwrap();
        }
    }
}

impl Drop for Broker {
    fn drop(&mut self) {
        if let Some(mut c) = self.child.take() {
            let _ = c.kill();
            let _ = c.wait();
        }
    }
}

fn signal(child: &Child, sig: &str) {
    let ok = Command::new("kill")
        .arg(format!("-{sig}"))
        .arg(child.id().to_string())
        .status()
        .unwrap()
        .success();
    assert!(ok, "kill -{sig}");
}

/// What a subscriber received, in order.
#[derive(Clone, Default)]
struct Inbox(Arc<Mutex<Vec<(String, String, bool)>>>);

impl Inbox {
    fn on(&self, topic: &str) -> Vec<String> {
        let v = self.0.lock().unwrap();
        v.iter()
            .filter(|(t, _, _)| t == topic)
            .map(|(_, p, _)| p.clone())
            .collect()
    }

    fn last(&self, topic: &str) -> Option<String> {
        self.on(topic).pop()
    }

    fn ending(&self, suffix: &str) -> Vec<String> {
        let v = self.0.lock().unwrap();
        v.iter()
            .filter(|(t, _, _)| t.ends_with(suffix))
            .map(|(_, p, _)| p.clone())
            .collect()
    }

    /// Messages received as retained (sent on subscribing, not live).
    fn retained(&self) -> HashMap<String, String> {
        let v = self.0.lock().unwrap();
        v.iter()
            .filter(|(_, _, r)| *r)
            .map(|(t, p, _)| (t.clone(), p.clone()))
            .collect()
    }
}

/// A subscriber to `filter` (QoS 1, a session the broker keeps), reconnecting by itself;
/// `login` as (user, password).
fn subscribe(port: u16, id: &str, filter: &str, login: Option<(&str, &str)>) -> Inbox {
    let mut o = MqttOptions::new(id, "127.0.0.1", port);
    o.set_clean_session(false);
    o.set_keep_alive(Duration::from_secs(5));
    if let Some((u, p)) = login {
        o.set_credentials(u, p);
    }
    let (client, mut conn) = Client::new(o, 100);
    let inbox = Inbox::default();
    let (tx, rx) = std::sync::mpsc::channel();
    let filter = filter.to_string();
    let store = inbox.clone();
    std::thread::spawn(move || {
        let mut subscribed = false;
        for ev in conn.iter() {
            match ev {
                Ok(Event::Incoming(Packet::ConnAck(_))) => {
                    client.subscribe(&filter, QoS::AtLeastOnce).unwrap();
                }
                Ok(Event::Incoming(Packet::SubAck(_))) if !subscribed => {
                    subscribed = true;
                    let _ = tx.send(());
                }
                Ok(Event::Incoming(Packet::Publish(p))) => {
                    let payload = String::from_utf8_lossy(&p.payload).into_owned();
                    store.0.lock().unwrap().push((p.topic, payload, p.retain));
                }
                Ok(_) => {}
                Err(_) => std::thread::sleep(Duration::from_millis(50)),
            }
        }
    });
    rx.recv_timeout(Duration::from_secs(10))
        .expect("the subscriber could not subscribe");
    inbox
}

/// A `--realtime` replay of the first `seconds` of the stationary fixture, serving `socket`.
/// Returns once the socket exists. The capture is shifted 1 s later, so that the bridge started
/// next is connected before the first estimate.
fn start_replay(dir: &Path, socket: &Path, seconds: f64) -> Child {
    use m6e_track::capture::{CaptureReader, CaptureWriter};
    let short = dir.join("short.bin");
    let mut r = CaptureReader::new(std::fs::File::open(FIXTURE).unwrap()).unwrap();
    let mut w = CaptureWriter::new(
        std::fs::File::create(&short).unwrap(),
        &r.header().text.clone(),
    )
    .unwrap();
    while let Some(rec) = r.next_record().unwrap() {
        if rec.t_us as f64 > seconds * 1e6 {
            break;
        }
        w.record(rec.t_us + 1_000_000, rec.dir, &rec.bytes).unwrap();
    }
    w.flush().unwrap();
    let child = Command::new(BIN)
        .arg("--replay")
        .arg(&short)
        .arg("--realtime")
        .arg("--socket")
        .arg(socket)
        .stdout(Stdio::piped())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    wait_for("the replay's socket", Duration::from_secs(10), || {
        socket.exists()
    });
    child
}

/// The replay's stdout lines, once it has ended.
fn replay_lines(child: Child) -> Vec<String> {
    let out = child.wait_with_output().unwrap();
    assert!(out.status.success(), "replay: {:?}", out.status);
    String::from_utf8(out.stdout)
        .unwrap()
        .lines()
        .map(str::to_string)
        .collect()
}

fn class_of(lines: &[String], class: &str) -> Vec<String> {
    let tag = format!("{{\"class\":\"{class}\"");
    lines
        .iter()
        .filter(|l| l.starts_with(&tag))
        .cloned()
        .collect()
}

/// The bridge, its stderr in `dir/NAME.log`.
fn start_bridge(dir: &Path, name: &str, config: &str, args: &[&str]) -> Child {
    let conf = dir.join(format!("{name}.toml"));
    std::fs::write(&conf, config).unwrap();
    let log = std::fs::File::create(dir.join(format!("{name}.log"))).unwrap();
    Command::new(BIN)
        .arg("mqtt")
        .arg("--config")
        .arg(&conf)
        .args(args)
        .env("M6E_TRACK_LOG", "info")
        .stdout(Stdio::null())
        .stderr(log)
        .spawn()
        .unwrap()
}

fn log_of(dir: &Path, name: &str) -> String {
    std::fs::read_to_string(dir.join(format!("{name}.log"))).unwrap_or_default()
}

/// SIGTERM and the exit code.
fn stop(mut child: Child) -> Option<i32> {
    signal(&child, "TERM");
    child.wait().unwrap().code()
}

fn wait_exit(child: &mut Child, timeout: Duration) -> Option<i32> {
    let start = Instant::now();
    loop {
        if let Some(s) = child.try_wait().unwrap() {
            return s.code();
        }
        if start.elapsed() > timeout {
            let _ = child.kill();
            panic!("the bridge did not exit within {timeout:?}");
        }
        std::thread::sleep(Duration::from_millis(20));
    }
}

fn json(s: &str) -> serde_json::Value {
    serde_json::from_str(s).unwrap_or_else(|e| panic!("{s}: {e}"))
}

/// `(pair, t)` of each DIST, to count distinct ones.
fn dist_keys(lines: &[String]) -> BTreeSet<String> {
    lines
        .iter()
        .map(|l| {
            let v = json(l);
            format!("{}@{}", v["pair"], v["t"])
        })
        .collect()
}

#[test]
fn every_dist_of_a_replay_reaches_a_subscriber() {
    let Some(exe) = mosquitto() else { return };
    let dir = tempfile::tempdir().unwrap();
    let port = free_port();
    let _broker = Broker::start(
        exe,
        dir.path(),
        port,
        &format!("listener {port} 127.0.0.1\nallow_anonymous true"),
    );
    let inbox = subscribe(port, "sub-every", "t1/#", None);
    let socket = dir.path().join("m6e.sock");
    let replay = start_replay(dir.path(), &socket, 4.0);
    let bridge = start_bridge(
        dir.path(),
        "bridge",
        "[mqtt]\nprefix = \"t1\"\nreader = \"cell-1\"\n",
        &[
            "--socket",
            socket.to_str().unwrap(),
            "--broker",
            &format!("mqtt://127.0.0.1:{port}"),
        ],
    );
    let lines = replay_lines(replay);
    let dists = class_of(&lines, "DIST");
    assert!(dists.len() > 300, "{} DIST", dists.len());
    let topic = "t1/cell-1/gripper/dist";
    wait_for("every DIST", Duration::from_secs(10), || {
        inbox.on(topic).len() >= dists.len()
    });
    // Every DIST, as the daemon wrote it, in order, once.
    assert_eq!(inbox.on(topic), dists, "{}", log_of(dir.path(), "bridge"));
    let pairs = class_of(&lines, "PAIR");
    assert_eq!(inbox.on("t1/cell-1/gripper/state"), pairs);
    // The daemon's socket closed at the replay's end: the reader is offline.
    wait_for("offline", Duration::from_secs(10), || {
        inbox.last("t1/cell-1/availability").as_deref() == Some("offline")
    });
    assert_eq!(stop(bridge), Some(0));
    let state = json(&inbox.last("t1/cell-1/bridge").unwrap());
    assert_eq!(state["dropped"], 0);
}

#[test]
fn retained_state_and_the_last_will() {
    let Some(exe) = mosquitto() else { return };
    let dir = tempfile::tempdir().unwrap();
    let port = free_port();
    let _broker = Broker::start(
        exe,
        dir.path(),
        port,
        &format!("listener {port} 127.0.0.1\nallow_anonymous true"),
    );
    let live = subscribe(port, "sub-live", "t2/#", None);
    let socket = dir.path().join("m6e.sock");
    let replay = start_replay(dir.path(), &socket, 4.0);
    let config = "[mqtt]\nprefix = \"t2\"\nreader = \"cell-2\"\nkeep_alive_s = 60\n";
    let args = [
        "--socket",
        socket.to_str().unwrap(),
        "--broker",
        &format!("mqtt://127.0.0.1:{port}"),
    ];
    let mut bridge = start_bridge(dir.path(), "first", config, &args);
    let avail = "t2/cell-2/availability";
    wait_for("online and a DIST", Duration::from_secs(10), || {
        live.last(avail).as_deref() == Some("online")
            && !live.ending("/dist").is_empty()
            && !live.ending("/state").is_empty()
    });
    // A consumer that comes later gets the state at once: retained.
    let late = subscribe(port, "sub-late", "t2/#", None);
    wait_for("retained topics", Duration::from_secs(5), || {
        late.retained().len() >= 3
    });
    let r = late.retained();
    assert_eq!(r.get(avail).map(String::as_str), Some("online"), "{r:?}");
    let pair = json(&r["t2/cell-2/gripper/state"]);
    assert_eq!(pair["class"], "PAIR");
    let state = json(&r["t2/cell-2/bridge"]);
    assert!(state["connected_since"].as_str().unwrap().ends_with('Z'));
    assert!(state["daemon_since"].is_string(), "{state}");
    assert!(
        !r.keys().any(|t| t.ends_with("/dist")),
        "DIST is not retained"
    );
    // Killed without a word (the keep-alive is 60 s): the broker sends the will at once.
    bridge.kill().unwrap();
    bridge.wait().unwrap();
    let t0 = Instant::now();
    wait_for("the last will", Duration::from_secs(5), || {
        live.last(avail).as_deref() == Some("offline")
    });
    assert!(t0.elapsed() < Duration::from_secs(5));
    // Back, then stopped cleanly: online, then offline published by the bridge itself.
    let bridge = start_bridge(dir.path(), "second", config, &args);
    wait_for("online again", Duration::from_secs(10), || {
        live.last(avail).as_deref() == Some("online")
    });
    assert_eq!(stop(bridge), Some(0), "{}", log_of(dir.path(), "second"));
    wait_for("offline from the bridge", Duration::from_secs(5), || {
        live.last(avail).as_deref() == Some("offline")
    });
    let _ = replay_lines(replay);
}

#[test]
fn a_broker_restart_loses_at_most_the_queue_bound_and_says_so() {
    let Some(exe) = mosquitto() else { return };
    let dir = tempfile::tempdir().unwrap();
    let port = free_port();
    let mut broker = Broker::start(
        exe,
        dir.path(),
        port,
        &format!("listener {port} 127.0.0.1\nallow_anonymous true"),
    );
    let inbox = subscribe(port, "sub-restart", "t3/#", None);
    let socket = dir.path().join("m6e.sock");
    let replay = start_replay(dir.path(), &socket, 5.0);
    let queue = 50;
    let bridge = start_bridge(
        dir.path(),
        "bridge",
        &format!("[mqtt]\nprefix = \"t3\"\nreader = \"cell-3\"\ndist_qos = 1\nqueue = {queue}\n"),
        &[
            "--socket",
            socket.to_str().unwrap(),
            "--broker",
            &format!("mqtt://127.0.0.1:{port}"),
        ],
    );
    let topic = "t3/cell-3/gripper/dist";
    wait_for("the first DISTs", Duration::from_secs(10), || {
        inbox.on(topic).len() > 100
    });
    // Away for 1.5 s: about 220 DIST at 150 a second, four times the queue.
    broker.stop();
    std::thread::sleep(Duration::from_millis(1500));
    broker.restart();
    let lines = replay_lines(replay);
    let dists = class_of(&lines, "DIST");
    let received = || dist_keys(&inbox.on(topic)).len();
    // Settled: the bridge has reported the drops after it was back, and nothing more comes.
    wait_for("the drop report", Duration::from_secs(15), || {
        inbox
            .last("t3/cell-3/bridge")
            .is_some_and(|s| json(&s)["dropped"].as_u64() > Some(0))
    });
    let mut last = 0;
    wait_for("the queue to drain", Duration::from_secs(15), || {
        let now = received();
        let settled = now == last;
        last = now;
        std::thread::sleep(Duration::from_millis(200));
        settled
    });
    let log = log_of(dir.path(), "bridge");
    let dropped = json(&inbox.last("t3/cell-3/bridge").unwrap())["dropped"]
        .as_u64()
        .unwrap();
    let lost = dists.len() as u64 - received() as u64;
    eprintln!(
        "{} DIST, lost {lost} across the restart, the bridge reported {dropped} dropped (queue {queue})",
        dists.len()
    );
    // What was lost is what the bridge says it dropped (with dist_qos 1 nothing in flight is
    // lost): nothing silently, and nothing dropped that could have been kept.
    assert!(dropped > 0, "{log}");
    assert_eq!(lost, dropped, "{log}");
    // And it kept the queue's worth: the outage produced about dropped + queue DIST.
    assert!(
        dists.len() as u64 - dropped >= queue as u64,
        "dropped {dropped} of {}",
        dists.len()
    );
    assert!(log.contains("dropped while it was away"), "{log}");
    // PAIR states are never dropped.
    let pairs = class_of(&lines, "PAIR");
    assert_eq!(
        dist_keys(&inbox.on("t3/cell-3/gripper/state")),
        dist_keys(&pairs)
    );
    assert_eq!(stop(bridge), Some(0));
}

#[test]
fn username_and_password_work_and_a_wrong_password_exits_2() {
    let Some(exe) = mosquitto() else { return };
    let dir = tempfile::tempdir().unwrap();
    let passwd = dir.path().join("passwd");
    let ok = Command::new(exe.with_file_name("mosquitto_passwd"))
        .args(["-b", "-c"])
        .arg(&passwd)
        .args(["cell-4", "s3cret"])
        .status();
    let ok = match ok {
        Ok(s) => s.success(),
        // Debian's package puts mosquitto_passwd in /usr/bin, the broker in /usr/sbin.
        Err(_) => Command::new("mosquitto_passwd")
            .args(["-b", "-c"])
            .arg(&passwd)
            .args(["cell-4", "s3cret"])
            .status()
            .unwrap()
            .success(),
    };
    assert!(ok, "mosquitto_passwd");
    let port = free_port();
    let _broker = Broker::start(
        exe,
        dir.path(),
        port,
        &format!(
            "listener {port} 127.0.0.1\nallow_anonymous false\npassword_file {}",
            passwd.display()
        ),
    );
    let inbox = subscribe(port, "sub-login", "t4/#", Some(("cell-4", "s3cret")));
    let good = dir.path().join("good");
    std::fs::write(&good, "s3cret\n").unwrap();
    let bad = dir.path().join("bad");
    std::fs::write(&bad, "guess\n").unwrap();
    let config = |file: &Path| {
        format!(
            "[mqtt]\nbroker = \"mqtt://127.0.0.1:{port}\"\nprefix = \"t4\"\nreader = \"cell-4\"\n\
             username = \"cell-4\"\npassword_file = \"{}\"\n",
            file.display()
        )
    };
    let missing = dir.path().join("no-daemon.sock");
    let args = ["--socket", missing.to_str().unwrap()];
    // No daemon: connected to the broker, the bridge says offline and publishes its state.
    let bridge = start_bridge(dir.path(), "good", &config(&good), &args);
    wait_for("the bridge's state", Duration::from_secs(10), || {
        inbox.last("t4/cell-4/bridge").is_some()
    });
    assert_eq!(
        inbox.last("t4/cell-4/availability").as_deref(),
        Some("offline")
    );
    assert_eq!(stop(bridge), Some(0));
    let mut refused = start_bridge(dir.path(), "bad", &config(&bad), &args);
    assert_eq!(wait_exit(&mut refused, Duration::from_secs(10)), Some(2));
    let log = log_of(dir.path(), "bad");
    assert!(
        log.contains("refused") && log.contains("mqtt.password_file"),
        "{log}"
    );
}

#[test]
fn tls_with_a_generated_ca_works_and_an_unknown_ca_exits_2() {
    let Some(exe) = mosquitto() else { return };
    use rcgen::{BasicConstraints, CertificateParams, IsCa, KeyPair};
    let dir = tempfile::tempdir().unwrap();
    let ca = |name: &str| {
        let mut p = CertificateParams::new(Vec::<String>::new()).unwrap();
        p.is_ca = IsCa::Ca(BasicConstraints::Unconstrained);
        p.distinguished_name
            .push(rcgen::DnType::CommonName, name.to_string());
        let key = KeyPair::generate().unwrap();
        (p.self_signed(&key).unwrap(), key)
    };
    let ((ours, ours_key), (theirs, _)) = (ca("test CA"), ca("another CA"));
    let server_key = KeyPair::generate().unwrap();
    let server = CertificateParams::new(vec!["127.0.0.1".to_string(), "localhost".into()])
        .unwrap()
        .signed_by(&server_key, &ours, &ours_key)
        .unwrap();
    let write = |name: &str, text: String| {
        let p = dir.path().join(name);
        std::fs::write(&p, text).unwrap();
        p
    };
    let ca_file = write("ca.pem", ours.pem());
    let other_ca = write("other-ca.pem", theirs.pem());
    let cert = write("server.pem", server.pem());
    let key = write("server.key", server_key.serialize_pem());
    let (plain, tls) = (free_port(), free_port());
    let _broker = Broker::start(
        exe,
        dir.path(),
        tls,
        &format!(
            "allow_anonymous true\nlistener {plain} 127.0.0.1\nlistener {tls} 127.0.0.1\n\
         cafile {}\ncertfile {}\nkeyfile {}",
            ca_file.display(),
            cert.display(),
            key.display()
        ),
    );
    let inbox = subscribe(plain, "sub-tls", "t5/#", None);
    let config = |ca: &Path| {
        format!(
            "[mqtt]\nbroker = \"mqtts://127.0.0.1:{tls}\"\nprefix = \"t5\"\nreader = \"cell-5\"\n\
             ca_file = \"{}\"\n",
            ca.display()
        )
    };
    let missing = dir.path().join("no-daemon.sock");
    let args = ["--socket", missing.to_str().unwrap()];
    let bridge = start_bridge(dir.path(), "good", &config(&ca_file), &args);
    wait_for(
        "the bridge's state over TLS",
        Duration::from_secs(10),
        || inbox.last("t5/cell-5/bridge").is_some(),
    );
    assert_eq!(stop(bridge), Some(0), "{}", log_of(dir.path(), "good"));
    let mut refused = start_bridge(dir.path(), "bad", &config(&other_ca), &args);
    assert_eq!(wait_exit(&mut refused, Duration::from_secs(10)), Some(2));
    let log = log_of(dir.path(), "bad");
    assert!(
        log.contains("certificate") && log.contains("mqtt.ca_file"),
        "{log}"
    );
}

/// `--check-config` reads the `[mqtt]` table like the rest: a bad value is named with its line.
#[test]
fn check_config_names_a_bad_mqtt_value_with_its_line() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("bad.toml");
    std::fs::write(
        &path,
        "[reader]\nregion = \"EU3\"\n\n[mqtt]\nprefix = \"site\"\nreader = \"cell#1\"\n",
    )
    .unwrap();
    let out = Command::new(BIN)
        .args(["--check-config", "--config"])
        .arg(&path)
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2));
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(
        stderr.contains(&format!("{}:6:", path.display())) && stderr.contains("mqtt.reader"),
        "{stderr}"
    );
    // The bridge refuses it the same way before connecting anywhere.
    let out = Command::new(BIN)
        .args(["mqtt", "--config"])
        .arg(&path)
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("mqtt.reader"));
}

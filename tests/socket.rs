//! The UNIX socket server against real sockets in temporary directories. Assertions are on
//! what each client receives (counts, order, content), not on timing; a timeout only keeps a
//! broken server from hanging the test.

use std::os::unix::fs::PermissionsExt;
use std::path::Path;
use std::time::{Duration, Instant};

use m6e_track::output::objects::*;
use m6e_track::output::socket::SOCKET_MODE;
use m6e_track::output::{Object, Server, ServerOptions, SocketError};
use serde_json::Value;
use tokio::io::{AsyncBufReadExt, AsyncWriteExt, BufReader};
use tokio::net::unix::{OwnedReadHalf, OwnedWriteHalf};
use tokio::net::UnixStream;

const PATIENCE: Duration = Duration::from_secs(20);

struct Client {
    lines: tokio::io::Lines<BufReader<OwnedReadHalf>>,
    tx: OwnedWriteHalf,
}

impl Client {
    /// Connects and reads the banner, which also proves the server has subscribed the client.
    async fn connect(path: &Path) -> Client {
        let (rd, tx) = UnixStream::connect(path).await.unwrap().into_split();
        let mut c = Client {
            lines: BufReader::new(rd).lines(),
            tx,
        };
        let banner = c.next().await.expect("banner");
        assert_eq!(banner["class"], "VERSION", "{banner}");
        assert_eq!(banner["proto_major"], PROTO_MAJOR);
        assert_eq!(banner["release"], env!("CARGO_PKG_VERSION"));
        c
    }

    /// The next object, or None at EOF.
    async fn next(&mut self) -> Option<Value> {
        let line = tokio::time::timeout(PATIENCE, self.lines.next_line())
            .await
            .expect("no line within the patience time")
            .unwrap()?;
        Some(serde_json::from_str(&line).unwrap_or_else(|e| panic!("{line}: {e}")))
    }

    async fn send(&mut self, line: &[u8]) {
        self.tx.write_all(line).await.unwrap();
    }

    async fn request(&mut self, line: &str) -> Value {
        self.send(format!("{line}\n").as_bytes()).await;
        self.next().await.expect("reply")
    }
}

fn dist(pair: &str, t: f64) -> Object {
    Object::Dist(Dist {
        pair: pair.into(),
        t,
        time: None,
        d: 0.1,
        d_sd: 0.01,
        v: 0.0,
        v_sd: 0.001,
        state: TrackState::Tracking,
        hyp: 0,
        hyps: 50,
        conf: 0.9,
        rssi: -58,
        phase: 90,
        freq: 867_500,
        ant: 1,
    })
}

fn read(t: f64) -> Object {
    Object::Read(Read {
        t,
        time: None,
        epc: "E200".into(),
        rssi: -60,
        phase: 0,
        freq: 867_500,
        ant: 1,
    })
}

fn status(t: f64) -> Object {
    Object::Status(Status {
        t,
        code: 1284,
        name: "temperature exceeds limits".into(),
        message: "m".into(),
    })
}

fn device(path: &str, activated: bool) -> Object {
    Object::Device(Device {
        path: path.into(),
        activated,
        model: Some("M6e".into()),
        firmware: Some("01.21.01.02".into()),
        reason: (!activated).then(|| "the port was closed (end of file)".into()),
    })
}

fn pair_obj(pair: &str) -> Object {
    Object::Pair(Pair {
        pair: pair.into(),
        t: 1.0,
        state: TrackState::Stale,
        reason: "no probe read for 2 s".into(),
    })
}

fn serve(dir: &Path, opts: ServerOptions) -> (Server, std::path::PathBuf) {
    let path = dir.join("m6e.sock");
    (Server::bind(&path, opts).unwrap(), path)
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn banner_then_default_classes_to_every_client() {
    let dir = tempfile::tempdir().unwrap();
    let (server, path) = serve(dir.path(), ServerOptions::default());
    let mut a = Client::connect(&path).await;
    let mut b = Client::connect(&path).await;
    assert_eq!(server.clients(), 2);
    let objects = [
        dist("gripper", 1.0),
        read(1.1),
        pair_obj("gripper"),
        device("/dev/m6e", true),
        status(1.2),
        dist("door", 1.3),
        Object::Lag(Lag { dropped: 1 }), // not a published class: ignored
    ];
    for o in &objects {
        server.publish(o);
    }
    let expected: Vec<String> = [0, 2, 3, 4, 5]
        .iter()
        .map(|&i| objects[i].to_json())
        .collect();
    for c in [&mut a, &mut b] {
        for e in &expected {
            let got = c.next().await.unwrap();
            let e: Value = serde_json::from_str(e).unwrap();
            assert_eq!(got, e, "same objects, same order, no READ");
        }
    }
    server.shutdown().await;
    assert!(a.next().await.is_none(), "shutdown closes the clients");
    assert!(!path.exists(), "shutdown removes the socket file");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn watch_selects_reads_and_pairs_and_merges() {
    let dir = tempfile::tempdir().unwrap();
    let (server, path) = serve(dir.path(), ServerOptions::default());
    let mut c = Client::connect(&path).await;
    let w = c
        .request(r#"?WATCH={"reads":true,"pairs":["gripper"]}"#)
        .await;
    assert_eq!(
        w,
        serde_json::json!({"class":"WATCH","enable":true,"reads":true,"pairs":["gripper"]})
    );
    server.publish(&dist("door", 1.0));
    server.publish(&pair_obj("door"));
    server.publish(&dist("gripper", 2.0));
    server.publish(&read(3.0));
    server.publish(&pair_obj("gripper"));
    let classes: Vec<(String, f64)> = {
        let mut v = Vec::new();
        for _ in 0..3 {
            let o = c.next().await.unwrap();
            v.push((
                o["class"].as_str().unwrap().to_string(),
                o["t"].as_f64().unwrap(),
            ));
        }
        v
    };
    assert_eq!(
        classes,
        [
            ("DIST".into(), 2.0),
            ("READ".into(), 3.0),
            ("PAIR".into(), 1.0)
        ]
    );
    // ?WATCH; reports; a later ?WATCH merges (pairs kept, reads turned off).
    assert_eq!(
        c.request("?WATCH;").await["pairs"],
        serde_json::json!(["gripper"])
    );
    let w = c.request(r#"?WATCH={"reads":false}"#).await;
    assert_eq!(
        (w["reads"].clone(), w["pairs"].clone()),
        (false.into(), serde_json::json!(["gripper"]))
    );
    server.publish(&read(3.5));
    server.publish(&dist("gripper", 3.6));
    assert_eq!(
        c.next().await.unwrap()["class"],
        "DIST",
        "no READ after reads:false"
    );
    // enable:false stops the data; POLL still answers.
    c.request(r#"?WATCH={"enable":false}"#).await;
    server.publish(&dist("gripper", 4.0));
    let poll = c.request("?POLL;").await;
    assert_eq!(poll["class"], "POLL", "no DIST before the reply: {poll}");
    server.shutdown().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn poll_gives_last_dist_per_pair_and_devices_the_readers() {
    let dir = tempfile::tempdir().unwrap();
    let (server, path) = serve(dir.path(), ServerOptions::default());
    // Published before any client connects: kept for POLL / DEVICES anyway.
    server.publish(&dist("gripper", 1.0));
    server.publish(&dist("door", 1.5));
    server.publish(&dist("gripper", 2.0));
    server.publish(&device("/dev/m6e", true));
    server.publish(&device("/dev/m6e", false));
    server.publish(&device("/dev/ttyUSB1", true));
    let mut c = Client::connect(&path).await;
    let poll = c.request("?POLL;").await;
    let dists: Vec<(String, f64)> = poll["dists"]
        .as_array()
        .unwrap()
        .iter()
        .map(|d| (d["pair"].as_str().unwrap().into(), d["t"].as_f64().unwrap()))
        .collect();
    assert_eq!(dists, [("door".into(), 1.5), ("gripper".into(), 2.0)]);
    assert_eq!(
        poll["dists"][1]["class"], "DIST",
        "inner DISTs are whole DIST objects"
    );
    // POLL follows the client's pair filter.
    c.request(r#"?WATCH={"pairs":["door"]}"#).await;
    assert_eq!(
        c.request("?POLL").await["dists"].as_array().unwrap().len(),
        1
    );
    let devices = c.request("?DEVICES;").await;
    assert_eq!(devices["class"], "DEVICES");
    let list = devices["devices"].as_array().unwrap();
    assert_eq!(list.len(), 2);
    assert_eq!(list[0]["class"], "DEVICE");
    assert_eq!(list[0]["path"], "/dev/m6e");
    assert_eq!(
        list[0]["activated"], false,
        "the latest state of each device"
    );
    assert_eq!(list[1]["path"], "/dev/ttyUSB1");
    server.shutdown().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn bad_requests_get_error_and_the_client_stays() {
    let dir = tempfile::tempdir().unwrap();
    let (server, path) = serve(dir.path(), ServerOptions::default());
    let mut c = Client::connect(&path).await;
    for bad in [
        "hello",
        "?WATCH={\"reads\":",
        "?WATCH={\"colour\":1}",
        "?NOPE;",
    ] {
        let e = c.request(bad).await;
        assert_eq!(e["class"], "ERROR", "{bad}: {e}");
        assert!(!e["message"].as_str().unwrap().is_empty());
    }
    // A 10000-byte line, sent in pieces: one ERROR, then the stream is in step again.
    let mut long = vec![b'?'; 10_000];
    long.push(b'\n');
    for chunk in long.chunks(3000) {
        c.send(chunk).await;
    }
    let e = c.next().await.unwrap();
    assert_eq!(e["class"], "ERROR");
    assert!(
        e["message"].as_str().unwrap().contains("longer than 4096"),
        "{e}"
    );
    // Exactly 4096 bytes is still a line (an unknown request here, so an ERROR of its own kind).
    let mut max = vec![b'x'; 4096];
    max.push(b'\n');
    c.send(&max).await;
    let e = c.next().await.unwrap();
    assert!(
        e["message"].as_str().unwrap().contains("unknown request"),
        "{e}"
    );
    assert_eq!(c.request("?WATCH;").await["class"], "WATCH");
    server.publish(&dist("g", 1.0));
    assert_eq!(c.next().await.unwrap()["class"], "DIST");
    assert_eq!(server.clients(), 1);
    server.shutdown().await;
}

/// Publishes `n` DISTs in batches, after each batch reading them all from `fast`: the publisher
/// runs at the fast client's pace. Returns how long the fast client took.
async fn publish_paced(server: &Server, fast: &mut Client, n: usize) -> Duration {
    let start = Instant::now();
    let mut seen = 0;
    for batch in 0..n / 100 {
        for i in 0..100 {
            server.publish(&dist("g", (batch * 100 + i) as f64));
        }
        for _ in 0..100 {
            let o = fast.next().await.unwrap();
            assert_eq!(o["class"], "DIST", "the fast client never lags: {o}");
            assert_eq!(o["t"].as_f64().unwrap(), seen as f64);
            seen += 1;
        }
    }
    start.elapsed()
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_client_that_does_not_read_gets_lag_and_slows_nobody() {
    let dir = tempfile::tempdir().unwrap();
    let opts = ServerOptions {
        queue: 64,
        max_dropped: 1_000_000,
        ..ServerOptions::default()
    };
    let (server, path) = serve(dir.path(), opts);
    let mut slow = Client::connect(&path).await;
    let mut fast = Client::connect(&path).await;
    const N: usize = 20_000;
    let with_slow = publish_paced(&server, &mut fast, N).await;
    // Now the slow client reads: some DISTs, a LAG saying how many it missed, then the rest.
    let (mut dists, mut dropped, mut lags, mut last_t) = (0u64, 0u64, 0, -1.0);
    while dists + dropped < N as u64 {
        let o = slow
            .next()
            .await
            .expect("the slow client is still connected");
        match o["class"].as_str().unwrap() {
            "DIST" => {
                let t = o["t"].as_f64().unwrap();
                assert!(t > last_t, "in order, no duplicates");
                last_t = t;
                dists += 1;
            }
            "LAG" => {
                lags += 1;
                dropped += o["dropped"].as_u64().unwrap();
            }
            other => panic!("unexpected {other}"),
        }
    }
    assert_eq!(
        dists + dropped,
        N as u64,
        "every object delivered or counted in LAG"
    );
    assert!(
        lags >= 1 && dropped > 0,
        "the slow client was told it lagged"
    );
    assert!(
        dists < N as u64 / 2,
        "{dists} delivered: the queue is bounded"
    );
    // Once caught up, the slow client gets everything again.
    server.publish(&dist("g", N as f64));
    assert_eq!(slow.next().await.unwrap()["t"].as_f64().unwrap(), N as f64);
    assert_eq!(fast.next().await.unwrap()["t"].as_f64().unwrap(), N as f64);
    assert_eq!(server.clients(), 2);

    // The fast client's time for the same N objects without the slow client, for the report.
    drop(slow);
    let alone = publish_paced(&server, &mut fast, N).await;
    eprintln!(
        "slow-client test: fast client received {N} objects in {:?} with a stalled client connected, {:?} alone; the stalled client got {dists} and LAG dropped={dropped}",
        with_slow, alone
    );
    assert!(with_slow < PATIENCE, "generous bound");
    server.shutdown().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_client_that_misses_too_much_is_dropped() {
    let dir = tempfile::tempdir().unwrap();
    let opts = ServerOptions {
        queue: 16,
        max_dropped: 500,
        ..ServerOptions::default()
    };
    let (server, path) = serve(dir.path(), opts);
    let mut slow = Client::connect(&path).await;
    let mut fast = Client::connect(&path).await;
    // Enough to fill the kernel's socket buffer (~200 KB) and then miss more than 500.
    publish_paced(&server, &mut fast, 10_000).await;
    let mut got = 0;
    while let Some(o) = slow.next().await {
        assert_eq!(o["class"], "DIST", "no LAG: it never caught up");
        got += 1;
    }
    assert!(got < 10_000, "EOF after {got} objects");
    // The fast client is unaffected and the server counts one client.
    server.publish(&status(1.0));
    assert_eq!(fast.next().await.unwrap()["class"], "STATUS");
    assert_eq!(server.clients(), 1);
    server.shutdown().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn socket_file_mode_stale_live_symlink_and_not_a_socket() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("m6e.sock");

    // A stale socket file (its listener is gone) is removed and replaced.
    drop(std::os::unix::net::UnixListener::bind(&path).unwrap());
    assert!(path.exists());
    let server = Server::bind(&path, ServerOptions::default()).unwrap();
    let mode = std::fs::metadata(&path).unwrap().permissions().mode() & 0o777;
    assert_eq!(mode, SOCKET_MODE);
    assert_eq!(mode, 0o660);
    let _c = Client::connect(&path).await;

    // A live one is refused, and left alone.
    match Server::bind(&path, ServerOptions::default()) {
        Err(SocketError::InUse(p)) => assert_eq!(p, path),
        other => panic!("{:?}", other.err()),
    }
    let _c2 = Client::connect(&path).await;
    server.shutdown().await;

    // A symlink is refused, even to a stale socket.
    let target = dir.path().join("target.sock");
    drop(std::os::unix::net::UnixListener::bind(&target).unwrap());
    let link = dir.path().join("link.sock");
    std::os::unix::fs::symlink(&target, &link).unwrap();
    assert!(matches!(
        Server::bind(&link, ServerOptions::default()),
        Err(SocketError::Symlink(_))
    ));
    assert!(target.exists());

    // A regular file is not replaced.
    let file = dir.path().join("file");
    std::fs::write(&file, "keep me").unwrap();
    let e = Server::bind(&file, ServerOptions::default()).err().unwrap();
    assert!(matches!(e, SocketError::NotSocket(_)), "{e}");
    assert_eq!(std::fs::read_to_string(&file).unwrap(), "keep me");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn serves_a_listener_passed_in() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("passed.sock");
    let listener = std::os::unix::net::UnixListener::bind(&path).unwrap();
    let server = Server::from_listener(listener, ServerOptions::default()).unwrap();
    assert_eq!(server.path(), None);
    let mut c = Client::connect(&path).await;
    server.publish(&status(2.0));
    assert_eq!(c.next().await.unwrap()["class"], "STATUS");
    server.shutdown().await;
    assert!(
        path.exists(),
        "a passed-in socket file is not ours to remove"
    );
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_megabyte_without_a_newline_costs_one_error_and_slows_nobody() {
    let dir = tempfile::tempdir().unwrap();
    let (server, path) = serve(dir.path(), ServerOptions::default());
    let mut flood = Client::connect(&path).await;
    let mut good = Client::connect(&path).await;
    // 1 MB with no newline, written while the server publishes to the good client.
    let writer = {
        let mb = vec![b'x'; 1 << 20];
        let mut tx = flood.tx;
        tokio::spawn(async move {
            for chunk in mb.chunks(64 * 1024) {
                tx.write_all(chunk).await.unwrap();
            }
            tx
        })
    };
    for i in 0..2000 {
        server.publish(&dist("g", f64::from(i)));
        if i % 100 == 99 {
            for k in i - 99..=i {
                let o = good.next().await.unwrap();
                assert_eq!(o["class"], "DIST", "{o}");
                assert_eq!(o["t"].as_f64().unwrap(), f64::from(k));
            }
        }
    }
    flood.tx = writer.await.unwrap();
    // The flooding client: one ERROR for the whole line, its DISTs, and it is still served:
    // after the newline its next request is answered.
    flood.send(b"\n?POLL;\n").await;
    let (mut errors, mut dists) = (0, 0);
    loop {
        let o = flood.next().await.expect("still connected");
        match o["class"].as_str().unwrap() {
            "ERROR" => {
                assert!(o["message"].as_str().unwrap().contains("longer than 4096"));
                errors += 1;
            }
            "DIST" => dists += 1,
            "LAG" => dists += o["dropped"].as_u64().unwrap() as usize,
            "POLL" => break,
            other => panic!("unexpected {other}: {o}"),
        }
    }
    // A LAG may follow the reply (it waits for the queue to drain to half): one more DIST,
    // and everything before it is delivered or counted.
    server.publish(&dist("g", 2000.0));
    loop {
        let o = flood.next().await.expect("still connected");
        match o["class"].as_str().unwrap() {
            "DIST" if o["t"].as_f64().unwrap() == 2000.0 => break,
            "DIST" => dists += 1,
            "LAG" => dists += o["dropped"].as_u64().unwrap() as usize,
            other => panic!("unexpected {other}: {o}"),
        }
    }
    assert_eq!(errors, 1, "one ERROR for one over-long line");
    assert_eq!(dists, 2000, "every DIST delivered or counted in a LAG");
    assert_eq!(server.clients(), 2);
    server.shutdown().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn clients_connecting_and_leaving_in_a_loop_leave_nothing_behind() {
    let dir = tempfile::tempdir().unwrap();
    let (server, path) = serve(dir.path(), ServerOptions::default());
    let mut good = Client::connect(&path).await;
    let churn = {
        let path = path.clone();
        tokio::spawn(async move {
            for i in 0..300 {
                let mut c = Client::connect(&path).await;
                // Some leave at once, some after a request, some half-way through a line.
                match i % 3 {
                    0 => {}
                    1 => {
                        c.send(b"?WATCH;\n").await;
                        while c.next().await.unwrap()["class"] != "WATCH" {}
                    }
                    _ => c.send(b"?WATCH={\"rea").await,
                }
            }
        })
    };
    let mut t = 0.0;
    while !churn.is_finished() {
        server.publish(&dist("g", t));
        assert_eq!(good.next().await.unwrap()["t"].as_f64().unwrap(), t);
        t += 1.0;
    }
    churn.await.unwrap();
    // Every departed client's task ended: only the good one is counted.
    let start = Instant::now();
    while server.clients() != 1 {
        assert!(start.elapsed() < PATIENCE, "{} clients", server.clients());
        tokio::time::sleep(Duration::from_millis(10)).await;
    }
    // A client that watches nothing and leaves is let go at once too (no object would ever
    // fail to reach it), while one that only shut its sending side still gets the stream.
    let mut half = Client::connect(&path).await;
    half.tx.shutdown().await.unwrap();
    let mut idle = Client::connect(&path).await;
    assert_eq!(
        idle.request(r#"?WATCH={"enable":false}"#).await["class"],
        "WATCH"
    );
    assert_eq!(server.clients(), 3);
    drop(idle);
    let start = Instant::now();
    while server.clients() != 2 {
        assert!(start.elapsed() < PATIENCE, "{} clients", server.clients());
        tokio::time::sleep(Duration::from_millis(10)).await;
    }
    server.publish(&status(1.0));
    assert_eq!(good.next().await.unwrap()["class"], "STATUS");
    assert_eq!(half.next().await.unwrap()["class"], "STATUS");
    server.shutdown().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn at_shutdown_every_client_gets_what_was_published_before_it() {
    let dir = tempfile::tempdir().unwrap();
    let (server, path) = serve(dir.path(), ServerOptions::default());
    let mut c = Client::connect(&path).await;
    // The daemon's last objects (the final DEVICE activated false, say) are published just
    // before the server stops: a reading client must get them before its EOF.
    for i in 0..300 {
        server.publish(&dist("g", f64::from(i)));
    }
    server.publish(&device("/dev/m6e", false));
    // The client reads while the server stops (what fits its socket buffer would go anyway).
    let stopping = tokio::spawn(server.shutdown());
    dists_then_the_last_device_then_eof(&mut c, 300).await;
    stopping.await.unwrap();
}

/// The same when the objects do not all fit the client's socket buffer, and the server stops
/// before the client's task has run again: the rest waits in the client's queue, and the task
/// must still write it out at the stop (not only what it was already writing).
#[tokio::test(flavor = "current_thread")]
async fn at_shutdown_a_client_gets_what_waited_in_its_queue_too() {
    let dir = tempfile::tempdir().unwrap();
    let opts = ServerOptions {
        queue: 10_000,
        ..ServerOptions::default()
    };
    let (server, path) = serve(dir.path(), opts);
    let mut c = Client::connect(&path).await;
    // Let the client's task go idle (banner written, nothing queued).
    tokio::time::sleep(Duration::from_millis(50)).await;
    // About 700 kB: more than a UNIX socket buffer holds, so the rest is queued. No await in
    // between: the client's task does not run until the stop has been signalled (drop).
    let n = 3000;
    for i in 0..n {
        server.publish(&dist("g", f64::from(i)));
    }
    server.publish(&device("/dev/m6e", false));
    drop(server);
    dists_then_the_last_device_then_eof(&mut c, n).await;
}

/// What the two shutdown tests publish before the stop, read back: DIST objects with t = 0..n in
/// order, then the DEVICE with `activated: false`, then end of file.
async fn dists_then_the_last_device_then_eof(c: &mut Client, n: u32) {
    for i in 0..n {
        let o = c
            .next()
            .await
            .unwrap_or_else(|| panic!("EOF after {i} objects"));
        assert_eq!(o["t"].as_f64().unwrap(), f64::from(i));
    }
    assert_eq!(c.next().await.unwrap()["activated"], false);
    assert!(c.next().await.is_none(), "then EOF");
}

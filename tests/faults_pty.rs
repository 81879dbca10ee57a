//! Reader faults against the real binary, with the fake M6e on a pseudo-terminal (issue 5
//! item 3), in one run of the daemon: a module already streaming at start and at the wrong
//! baud rate (9600 for a configured 115200: nothing understood until the probe finds it),
//! garbage on the line every 25 tag frames, a reset mid-stream (unsolicited boot frame), end
//! of cycle statuses 0x0504 / 0x0505 / 0x0503 mid-stream, and a module that hangs (silent
//! without closing the line) until its watchdog resets it. After each, the daemon must be
//! streaming again with the same filter: the estimate continues where it was, the pair is not
//! re-initialised; no read is made from the garbage (one DIST per tag frame the module wrote);
//! the statuses become STATUS objects while the stream goes on. The 100 unplug/replug cycles
//! are `scripts/faults.sh`.

use std::io::BufRead;
use std::process::{Command, Stdio};
use std::sync::mpsc;
use std::time::{Duration, Instant};

use m6e_track::mercury::commands::Command as Cmd;
use m6e_track::mercury::Epc;
use m6e_track::sim::fake_module::{FakeModule, FakeOptions, FakeStart};
use m6e_track::sim::fake_pty::FakePty;
use serde_json::Value;

const PROBE: &str = "E28011700000020A0B0C0D01";
const BIN: &str = env!("CARGO_BIN_EXE_m6e-track");
const D_M: f64 = 0.08;

fn class(v: &Value) -> &str {
    v["class"].as_str().unwrap_or("")
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn every_reader_fault_on_a_pty_keeps_the_filter() {
    let dir = tempfile::tempdir().unwrap();
    let link = dir.path().join("m6e");
    let cfg = dir.path().join("m6e-track.toml");
    std::fs::write(
        &cfg,
        format!(
            "[serial]\nport = \"{}\"\nbaud = 115200\n[reader]\nregion = \"EU3\"\npower_dbm = 27.0\n\
             frequencies_khz = [865700, 866900]\n[[pair]]\nname = \"gripper\"\n\
             probe_epc = \"{PROBE}\"\n",
             // The default stale_after_s (2 s), shorter than the silent reader's outage: an
             // outage of the reader is not an absence of the probe (src/track.rs).
            link.display()
        ),
    )
    .unwrap();
    let mut o = FakeOptions::stationary(PROBE.parse::<Epc>().unwrap(), D_M);
    o.reads_per_s = 200.0;
    o.start = FakeStart::Streaming;
    o.baud = 9600;
    o.garbage_every_frames = Some(25);
    // Mid-stream: the daemon's 3rd to 5th search cycles (1 s each; around the reset).
    o.cycle_statuses = vec![0x0400, 0x0400, 0x0504, 0x0505, 0x0503];
    // A multiple of 25: the garbage burst, ending with a false frame start, comes right
    // before the boot frame (the reset must still be noticed at once, not by silence).
    o.reset_after_frames = Some(600);
    o.silent_after_frames = Some(1610);
    // Longer than the daemon's silence threshold (3 cycles + 0.5 s = 3.5 s).
    o.silent_for = Some(Duration::from_millis(4500));
    let mut pty = FakePty::new(FakeModule::new(o), &link, true);
    pty.plug().unwrap();
    let log = pty.log();

    let stderr_path = dir.path().join("stderr.txt");
    let mut child = Command::new(BIN)
        .arg("--config")
        .arg(&cfg)
        .arg("--no-socket")
        .env("M6E_TRACK_LOG", "info")
        .stdout(Stdio::piped())
        .stderr(std::fs::File::create(&stderr_path).unwrap())
        .spawn()
        .unwrap();
    let (tx, rx) = mpsc::channel::<(Instant, Value)>();
    let stdout = child.stdout.take().unwrap();
    std::thread::spawn(move || {
        for line in std::io::BufReader::new(stdout).lines() {
            let Ok(line) = line else { break };
            let _ = tx.send((Instant::now(), serde_json::from_str(&line).unwrap()));
        }
    });
    let mut seen: Vec<(Instant, Value)> = Vec::new();
    let start = Instant::now();
    // Streaming a third time (after the reset and the hang), 200 estimates on.
    loop {
        while let Ok(x) = rx.try_recv() {
            seen.push(x);
        }
        let attaches: Vec<usize> = (0..seen.len())
            .filter(|&i| class(&seen[i].1) == "DEVICE" && seen[i].1["activated"] == true)
            .collect();
        if attaches.len() >= 3
            && seen[attaches[2]..]
                .iter()
                .filter(|(_, v)| class(v) == "DIST")
                .count()
                >= 200
        {
            break;
        }
        assert!(
            start.elapsed() < Duration::from_secs(45),
            "timed out; stderr:\n{}",
            std::fs::read_to_string(&stderr_path).unwrap_or_default()
        );
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
    unsafe {
        libc::kill(child.id() as i32, libc::SIGTERM);
    }
    let status = child.wait().unwrap();
    while let Ok(x) = rx.recv_timeout(Duration::from_secs(3)) {
        seen.push(x);
    }
    pty.unplug().await;
    let stderr = std::fs::read_to_string(&stderr_path).unwrap();
    assert!(status.success(), "{status}\n{stderr}");
    let log = log.lock().unwrap().clone();
    println!(
        "faults run: {:.1} s, fake: {} tag frames written, {} garbage bursts ({} bytes), {} \
         boot frames, {} stops",
        start.elapsed().as_secs_f64(),
        log.tag_frames_written,
        log.garbage_bursts,
        log.garbage_bytes,
        log.resets,
        log.stop_acks
    );

    // Already streaming, at the wrong rate: found by the probe, stopped, set to 115200.
    assert!(
        stderr.contains("the module is already streaming"),
        "{stderr}"
    );
    assert!(log.garbled_writes >= 2, "{log:?}");
    assert!(log.commands.contains(&Cmd::SetBaudRate { baud: 115_200 }));
    // The reset and the hang, each named in the log.
    assert!(
        stderr.contains("the module reset (unsolicited boot frame) while streaming"),
        "{stderr}"
    );
    assert!(
        stderr.contains("no frame from the module for 3500 ms while streaming"),
        "{stderr}"
    );
    // Attached and lost: a DEVICE that says the same as the one before (the reader still not
    // reachable while the daemon retries, with another reason) is no change.
    let mut devices: Vec<(usize, bool)> = Vec::new();
    for i in (0..seen.len()).filter(|&i| class(&seen[i].1) == "DEVICE") {
        let activated = seen[i].1["activated"] == true;
        if devices.last().is_none_or(|d| d.1 != activated) {
            devices.push((i, activated));
        } else {
            assert!(!activated, "two attachments in a row");
            assert!(seen[i].1["reason"].is_string(), "{}", seen[i].1);
        }
    }
    let states: Vec<bool> = devices.iter().map(|d| d.1).collect();
    assert_eq!(states, [true, false, true, false, true, false], "{stderr}");

    // The filter lived through both: continuity across each loss, no re-initialisation.
    let dist_d = |v: &Value| v["d"].as_f64().unwrap();
    for k in [1, 3] {
        let (lost, back) = (devices[k].0, devices[k + 1].0);
        let before = seen[..lost]
            .iter()
            .rev()
            .find(|(_, v)| class(v) == "DIST")
            .unwrap();
        let after = seen[back..]
            .iter()
            .find(|(_, v)| class(v) == "DIST")
            .unwrap();
        println!(
            "loss {}: DEVICE false -> true in {:?}; d {:.4} m before, {:.4} m ({}) after",
            k / 2 + 1,
            seen[back].0 - seen[lost].0,
            dist_d(&before.1),
            dist_d(&after.1),
            after.1["state"]
        );
        assert!((dist_d(&before.1) - dist_d(&after.1)).abs() < 0.01);
        if k == 1 {
            // After a reset the module answers at once: the first retry (0.25 s) finds it.
            assert!(seen[back].0 - seen[lost].0 < Duration::from_millis(1500));
        }
        assert_eq!(after.1["state"], "tracking");
    }
    for (_, v) in seen.iter().filter(|(_, v)| class(v) == "PAIR") {
        println!("PAIR t={} {} ({})", v["t"], v["state"], v["reason"]);
    }
    assert!(
        !seen
            .iter()
            .any(|(_, v)| class(v) == "PAIR" && v["reason"].as_str().unwrap().contains("re-init")),
        "a pair was re-initialised"
    );

    // The cycle statuses, in order, mid-stream: estimates before and after each.
    let statuses: Vec<usize> = (0..seen.len())
        .filter(|&i| class(&seen[i].1) == "STATUS")
        .collect();
    let codes: Vec<u64> = statuses
        .iter()
        .map(|&i| seen[i].1["code"].as_u64().unwrap())
        .collect();
    assert_eq!(codes, [0x0504, 0x0505, 0x0503]);
    assert_eq!(
        seen[statuses[2]].1["name"], "antenna not connected",
        "{}",
        seen[statuses[2]].1
    );
    let dists_between = seen[statuses[0]..statuses[2]]
        .iter()
        .filter(|(_, v)| class(v) == "DIST")
        .count();
    assert!(dists_between >= 200, "the stream went on: {dists_between}");

    // Garbage: skipped and counted, no read made from it, no read lost to it.
    let summary = stderr
        .lines()
        .find(|l| l.starts_with("live:"))
        .unwrap_or_else(|| panic!("no summary in\n{stderr}"));
    println!("{summary}");
    let crc_errors: u64 = summary
        .split(", ")
        .find_map(|p| p.strip_suffix(" CRC errors"))
        .and_then(|n| n.rsplit(' ').next())
        .unwrap()
        .parse()
        .unwrap();
    assert!(
        crc_errors >= log.garbage_bursts / 2,
        "{crc_errors} CRC errors for {} bursts",
        log.garbage_bursts
    );
    let dists = seen.iter().filter(|(_, v)| class(v) == "DIST").count() as u64;
    assert_eq!(
        dists, log.tag_frames_written,
        "one DIST per tag frame written"
    );
}

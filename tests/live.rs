//! The live daemon loop against the fake M6e module over in-memory lines: boot, streaming,
//! DIST objects, stop at shutdown, and the ways a module misbehaves (already streaming,
//! bootloader, another baud rate, reset mid-stream, silence, Nano, cycle statuses, refused
//! configuration). Reconnect and detection times are printed (`cargo test --test live --
//! --nocapture`).

use std::cell::RefCell;
use std::rc::Rc;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use m6e_track::config::Config;
use m6e_track::daemon::{run_live, DaemonError, LiveOptions, LiveSummary};
use m6e_track::mercury::commands::Command;
use m6e_track::mercury::Epc;
use m6e_track::output::objects::Object;
use m6e_track::reader::DriverOptions;
use m6e_track::sim::fake_module::{
    FakeConnector, FakeLog, FakeModel, FakeModule, FakeOptions, FakeStart,
};
use m6e_track::systemd::Notifier;

const PROBE: &str = "E28011700000020A0B0C0D01";

fn config(stale_after_s: f64) -> Config {
    let text = format!(
        r#"
[serial]
port = "fake"
baud = 115200
[reader]
region = "EU3"
power_dbm = 27.0
antennas = [1]
frequencies_khz = [865700, 866300, 866900, 867500]
[[pair]]
name = "gripper"
probe_epc = "{PROBE}"
stale_after_s = {stale_after_s}
"#
    );
    Config::from_toml_str(&text, "test").unwrap()
}

fn fast_driver() -> DriverOptions {
    DriverOptions {
        // Generous for a loaded machine: the fake answers in microseconds.
        probe_timeout: Duration::from_millis(300),
        cycle_ms: 200,
        ..DriverOptions::default()
    }
}

fn fake(d_m: f64) -> FakeOptions {
    let mut o = FakeOptions::stationary(PROBE.parse::<Epc>().unwrap(), d_m);
    o.reads_per_s = 100.0;
    o
}

/// Objects with the instant they were emitted.
type Seen = Rc<RefCell<Vec<(Instant, Object)>>>;

struct Run {
    started: Instant,
    seen: Vec<(Instant, Object)>,
    result: Result<LiveSummary, DaemonError>,
    log: FakeLog,
}

/// Runs the daemon loop against `fake` until `done` says so (or `limit` passes), then shuts
/// it down as SIGTERM would.
async fn run(
    fake: FakeOptions,
    cfg: Config,
    driver: DriverOptions,
    limit: Duration,
    done: impl Fn(&[(Instant, Object)], &FakeLog) -> bool,
) -> Run {
    run_reader(FakeModule::new(fake), cfg, driver, limit, done).await
}

async fn run_reader(
    reader: FakeModule,
    cfg: Config,
    driver: DriverOptions,
    limit: Duration,
    done: impl Fn(&[(Instant, Object)], &FakeLog) -> bool,
) -> Run {
    let connector = FakeConnector::new(reader, cfg.serial.baud);
    let log: Arc<Mutex<FakeLog>> = connector.log();
    let seen: Seen = Rc::new(RefCell::new(Vec::new()));
    let started = Instant::now();
    let shutdown = {
        let seen = seen.clone();
        let log = log.clone();
        async move {
            loop {
                tokio::time::sleep(Duration::from_millis(20)).await;
                if done(&seen.borrow(), &log.lock().unwrap()) || started.elapsed() > limit {
                    return;
                }
            }
        }
    };
    let sink = seen.clone();
    let mut emit = move |o: &Object| sink.borrow_mut().push((Instant::now(), o.clone()));
    let result = run_live(
        &cfg,
        connector,
        m6e_track::reader::Clock::start(),
        LiveOptions {
            emit_reads: false,
            reads_wanted: None,
            record: None,
            record_overwrite: false,
            reload: None,
            driver,
        },
        &Notifier::none(),
        shutdown,
        &mut emit,
    )
    .await;
    let seen = seen.borrow().clone();
    let log = log.lock().unwrap().clone();
    Run {
        started,
        seen,
        result,
        log,
    }
}

fn dists(seen: &[(Instant, Object)]) -> Vec<(Instant, m6e_track::output::objects::Dist)> {
    seen.iter()
        .filter_map(|(t, o)| match o {
            Object::Dist(d) => Some((*t, d.clone())),
            _ => None,
        })
        .collect()
}

fn devices(seen: &[(Instant, Object)]) -> Vec<(Instant, m6e_track::output::objects::Device)> {
    seen.iter()
        .filter_map(|(t, o)| match o {
            Object::Device(d) => Some((*t, d.clone())),
            _ => None,
        })
        .collect()
}

fn count_dists(seen: &[(Instant, Object)]) -> usize {
    seen.iter()
        .filter(|(_, o)| matches!(o, Object::Dist(_)))
        .count()
}

/// Mean |d - truth| over the last half of the DIST objects.
fn late_error(d: &[(Instant, m6e_track::output::objects::Dist)], truth_m: f64) -> f64 {
    let late = &d[d.len() / 2..];
    late.iter().map(|(_, x)| (x.d - truth_m).abs()).sum::<f64>() / late.len() as f64
}

#[tokio::test]
async fn boots_streams_estimates_and_stops_with_the_ack() {
    let r = run(
        fake(0.08),
        config(2.0),
        fast_driver(),
        Duration::from_secs(20),
        |s, _| count_dists(s) >= 300,
    )
    .await;
    let summary = r.result.unwrap();
    let c = &r.log.commands;
    // docs/protocol.md 8: probe, program, limits, then the configuration and the start, in order.
    let expect = [
        Command::GetVersion,
        Command::GetCurrentProgram,
        Command::GetReadPowerLimits,
        Command::SetRegion { region: 0x08 },
        Command::set_protocol_gen2(),
        Command::SetAntennaSearchList {
            ports: vec![(1, 1)],
        },
        Command::SetReadPower { cdbm: 2700 },
        Command::SetFrequencyHopTable {
            freqs_khz: vec![865_700, 866_300, 866_900, 867_500],
        },
        Command::set_gen2_session(0),
        Command::set_gen2_target(m6e_track::mercury::commands::Gen2Target::A),
        Command::set_read_filter(false),
    ];
    assert_eq!(&c[..expect.len()], &expect[..]);
    assert!(
        matches!(c[expect.len()], Command::StartContinuousRead(s) if s.cycle_ms == 200 && s.metadata_flags == 0x01FF)
    );
    assert_eq!(c.last(), Some(&Command::StopContinuousRead));
    assert_eq!(r.log.crc_errors, 0);
    assert_eq!((r.log.start_acks, r.log.stop_acks), (1, 1));
    assert_eq!(summary.driver.stop_acked, Some(true));
    assert_eq!((summary.driver.starts, summary.driver.losses), (1, 0));

    let dev = devices(&r.seen);
    assert_eq!(dev.len(), 2, "{dev:?}");
    assert!(dev[0].1.activated && !dev[1].1.activated);
    assert_eq!(dev[0].1.model.as_deref(), Some("M6e"));
    assert_eq!(dev[0].1.firmware.as_deref(), Some("01.21.01.19"));
    assert_eq!(dev[0].1.path, "fake:m6e");

    let d = dists(&r.seen);
    assert!(d.len() >= 300);
    assert!(d
        .iter()
        .all(|(_, x)| x.pair == "gripper" && x.time.is_some()));
    assert!(d.windows(2).all(|w| w[0].1.t <= w[1].1.t));
    // Every read of the stream is estimated: one DIST per tag frame the fake sent.
    assert_eq!(summary.pipeline.dists, r.log.tag_frames);
    let err = late_error(&d, 0.08);
    println!("stationary 0.08 m: mean |error| over the last half = {err:.4} m");
    assert!(err < 0.02, "mean error {err} m");
}

#[tokio::test]
async fn a_module_left_streaming_is_stopped_and_drained_first() {
    let mut f = fake(0.1);
    f.start = FakeStart::Streaming;
    let r = run(
        f,
        config(2.0),
        fast_driver(),
        Duration::from_secs(20),
        |s, _| count_dists(s) >= 50,
    )
    .await;
    let summary = r.result.unwrap();
    let c = &r.log.commands;
    let stop = c
        .iter()
        .position(|c| *c == Command::StopContinuousRead)
        .unwrap();
    let region = c
        .iter()
        .position(|c| matches!(c, Command::SetRegion { .. }))
        .unwrap();
    assert!(stop < region, "stop before configuring: {c:?}");
    assert_eq!(c[0], Command::GetVersion);
    // One stop acknowledged at start, one at shutdown.
    assert_eq!(r.log.stop_acks, 2);
    assert_eq!(summary.driver.starts, 1);
    assert_eq!(summary.driver.stop_acked, Some(true));
    assert!(count_dists(&r.seen) >= 50);
}

#[tokio::test]
async fn a_module_in_its_bootloader_is_booted() {
    let mut f = fake(0.1);
    f.start = FakeStart::Bootloader;
    let r = run(
        f,
        config(2.0),
        fast_driver(),
        Duration::from_secs(20),
        |s, _| count_dists(s) >= 20,
    )
    .await;
    r.result.unwrap();
    let c = &r.log.commands;
    assert_eq!(
        &c[..3],
        &[
            Command::GetVersion,
            Command::GetCurrentProgram,
            Command::BootFirmware
        ]
    );
    assert!(devices(&r.seen)[0].1.activated);
    assert!(count_dists(&r.seen) >= 20);
}

#[tokio::test]
async fn the_baud_rate_is_probed_and_set() {
    let mut f = fake(0.1);
    f.baud = 9600;
    let connector_baud = 115_200;
    let mut cfg = config(2.0);
    cfg.serial.baud = connector_baud;
    let r = run(f, cfg, fast_driver(), Duration::from_secs(20), |s, _| {
        count_dists(s) >= 20
    })
    .await;
    r.result.unwrap();
    let c = &r.log.commands;
    // 115200 twice and nothing understood; 9600 is first in the probe list and answers.
    assert!(r.log.garbled_writes >= 2);
    assert_eq!(c[0], Command::GetVersion);
    assert!(c.contains(&Command::SetBaudRate { baud: 115_200 }));
    assert!(count_dists(&r.seen) >= 20);
}

#[tokio::test]
async fn a_reset_mid_stream_reconnects_and_keeps_the_filter() {
    let mut f = fake(0.08);
    f.reset_after_frames = Some(150);
    let r = run(
        f,
        config(30.0),
        fast_driver(),
        Duration::from_secs(30),
        |s, _| devices(s).iter().filter(|(_, d)| d.activated).count() >= 2 && count_dists(s) >= 250,
    )
    .await;
    let summary = r.result.unwrap();
    assert_eq!(r.log.resets, 1);
    assert_eq!((summary.driver.starts, summary.driver.losses), (2, 1));
    assert_eq!(
        r.log.count(|c| matches!(c, Command::SetRegion { .. })),
        2,
        "the whole sequence again"
    );
    let dev = devices(&r.seen);
    let states: Vec<bool> = dev.iter().map(|(_, d)| d.activated).collect();
    assert_eq!(states, [true, false, true, false]);
    let reconnect = dev[2].0 - dev[1].0;
    println!("reset: DEVICE false -> DEVICE true in {reconnect:?}");
    assert!(reconnect < Duration::from_secs(6));
    // The filter survived: no re-initialisation, and the first estimate after the reconnect
    // continues from the last one before it.
    let p = &summary.pairs[0];
    assert_eq!(p.resets, 0);
    let d = dists(&r.seen);
    let before = d.iter().rev().find(|(t, _)| *t < dev[1].0).unwrap();
    let after = d.iter().find(|(t, _)| *t > dev[2].0).unwrap();
    println!(
        "reset: last d before {:.4} m ({:?}), first after {:.4} m ({:?})",
        before.1.d, before.1.state, after.1.d, after.1.state
    );
    assert!((before.1.d - after.1.d).abs() < 0.01);
    assert!(!r
        .seen
        .iter()
        .any(|(_, o)| matches!(o, Object::Pair(p) if p.reason.contains("re-init"))));
}

#[tokio::test]
async fn silence_is_detected_and_the_reader_reconnected() {
    let mut f = fake(0.1);
    f.silent_after_frames = Some(60);
    let driver = fast_driver();
    let silence = driver.silence();
    let r = run(f, config(30.0), driver, Duration::from_secs(30), |s, _| {
        devices(s).iter().filter(|(_, d)| d.activated).count() >= 2
    })
    .await;
    let summary = r.result.unwrap();
    assert_eq!((summary.driver.starts, summary.driver.losses), (2, 1));
    let dev = devices(&r.seen);
    let d = dists(&r.seen);
    let last_before = d.iter().rev().find(|(t, _)| *t < dev[1].0).unwrap().0;
    let detected = dev[1].0 - last_before;
    let reconnected = dev[2].0 - last_before;
    println!(
        "silence (threshold {silence:?}): detected after {detected:?}, reconnected after \
         {reconnected:?}"
    );
    assert!(detected >= silence - Duration::from_millis(300));
    assert!(reconnected < Duration::from_secs(10));
}

#[tokio::test]
async fn a_nano_runs_on_rssi_alone_and_says_so() {
    let mut f = fake(0.08);
    f.model = FakeModel::Nano;
    let r = run(
        f,
        config(2.0),
        fast_driver(),
        Duration::from_secs(20),
        |s, _| count_dists(s) >= 100,
    )
    .await;
    let summary = r.result.unwrap();
    let status: Vec<_> = r
        .seen
        .iter()
        .filter_map(|(_, o)| match o {
            Object::Status(s) => Some(s.clone()),
            _ => None,
        })
        .collect();
    assert_eq!(status.len(), 1, "{status:?}");
    assert_eq!(status[0].name, "no phase");
    assert!(
        status[0].message.contains("M6e Nano"),
        "{}",
        status[0].message
    );
    assert!(r
        .seen
        .iter()
        .any(|(_, o)| matches!(o, Object::Pair(p) if p.reason.contains("RSSI alone"))));
    assert!(!summary.pairs[0].phase_used);
    assert_eq!(devices(&r.seen)[0].1.model.as_deref(), Some("M6e Nano"));
    assert!(count_dists(&r.seen) >= 100);
}

#[tokio::test]
async fn end_of_cycle_conditions_become_status_objects() {
    let mut f = fake(0.1);
    f.cycle_statuses = vec![0x0400, 0x0504, 0x0505, 0x0503];
    let r = run(
        f,
        config(2.0),
        fast_driver(),
        Duration::from_secs(20),
        |_, log| log.end_of_cycles >= 5,
    )
    .await;
    r.result.unwrap();
    let codes: Vec<u32> = r
        .seen
        .iter()
        .filter_map(|(_, o)| match o {
            Object::Status(s) => Some(s.code),
            _ => None,
        })
        .collect();
    assert_eq!(codes, [0x0504, 0x0505, 0x0503]);
}

#[tokio::test]
async fn power_beyond_the_module_is_refused_before_transmitting() {
    let mut f = fake(0.1);
    f.model = FakeModel::Nano;
    let mut cfg = config(2.0);
    cfg.reader.power_dbm = 30.0;
    let r = run(f, cfg, fast_driver(), Duration::from_secs(20), |_, _| false).await;
    let e = r.result.unwrap_err();
    assert_eq!(e.exit_code(), 2);
    assert_eq!(
        e.to_string(),
        "reader.power_dbm = 30 dBm is outside what this M6e Nano allows (0.00..=27.00 dBm)"
    );
    assert!(!r.log.commands.iter().any(|c| matches!(
        c,
        Command::SetRegion { .. } | Command::StartContinuousRead(_)
    )));
}

#[tokio::test]
async fn no_region_is_refused_before_any_port_is_opened() {
    let mut cfg = config(2.0);
    cfg.reader.region = None;
    let r = run(
        fake(0.1),
        cfg,
        fast_driver(),
        Duration::from_secs(5),
        |_, _| false,
    )
    .await;
    let e = r.result.unwrap_err();
    assert_eq!(e.exit_code(), 2);
    assert!(e.to_string().contains("reader.region is not set"), "{e}");
    assert_eq!(r.log.serves, 0);
}

#[tokio::test]
async fn end_of_file_reconnects_and_stops_the_module_still_streaming() {
    let mut f = fake(0.1);
    f.close_after_frames = Some(60);
    let r = run(
        f,
        config(30.0),
        fast_driver(),
        Duration::from_secs(30),
        |s, _| devices(s).iter().filter(|(_, d)| d.activated).count() >= 2 && count_dists(s) >= 100,
    )
    .await;
    let summary = r.result.unwrap();
    assert_eq!((summary.driver.starts, summary.driver.losses), (2, 1));
    assert_eq!(r.log.serves, 2);
    // The module kept streaming without its line: the second connection stopped it first
    // (one stop at the reconnect, one at shutdown).
    assert_eq!(r.log.stop_acks, 2);
    let dev = devices(&r.seen);
    let lost_after = dev[1].0
        - dists(&r.seen)
            .iter()
            .rev()
            .find(|(t, _)| *t < dev[1].0)
            .unwrap()
            .0;
    println!(
        "EOF: DEVICE false {lost_after:?} after the last DIST; reconnected {:?} later",
        dev[2].0 - dev[1].0
    );
    assert!(
        lost_after < Duration::from_millis(500),
        "EOF is noticed at once, not by silence"
    );
}

#[tokio::test]
async fn the_boot_frame_of_a_power_up_during_the_probe_is_retried() {
    let mut reader = FakeModule::new(fake(0.1));
    reader.power_cycle();
    let r = run_reader(
        reader,
        config(2.0),
        fast_driver(),
        Duration::from_secs(20),
        |s, _| count_dists(s) >= 20,
    )
    .await;
    let summary = r.result.unwrap();
    assert_eq!(r.log.resets, 1, "the fake announced its boot");
    // The 0x04 frame came instead of the first Get Version reply: asked again at that rate
    // (not after a probe timeout of 300 ms).
    assert_eq!(r.log.count(|c| *c == Command::GetVersion), 2);
    let attached = devices(&r.seen)[0].0 - r.started;
    println!("boot frame during the probe: attached after {attached:?}");
    assert!(attached < Duration::from_millis(280));
    assert_eq!((summary.driver.starts, summary.driver.losses), (1, 0));
    assert!(count_dists(&r.seen) >= 20);
}

#[tokio::test]
async fn garbage_on_the_line_is_skipped_and_counted_and_makes_no_read() {
    let mut f = fake(0.08);
    f.garbage_every_frames = Some(7);
    let r = run(
        f,
        config(30.0),
        fast_driver(),
        Duration::from_secs(20),
        |s, _| count_dists(s) >= 300,
    )
    .await;
    let summary = r.result.unwrap();
    println!(
        "garbage: {} bursts ({} bytes); decoder: {} CRC errors, {} bytes skipped; {} DIST for {} \
         tag frames",
        r.log.garbage_bursts,
        r.log.garbage_bytes,
        summary.driver.rx.crc_errors,
        summary.driver.rx.skipped_bytes,
        summary.pipeline.dists,
        r.log.tag_frames_written
    );
    assert!(r.log.garbage_bursts >= 40);
    // No read lost to the noise, none made from it (the broken copies of real tag frames).
    assert_eq!(summary.pipeline.dists, r.log.tag_frames_written);
    assert_eq!(summary.track.reads, r.log.tag_frames_written);
    // Each burst holds at least the broken copy; every garbage byte skipped.
    assert!(summary.driver.rx.crc_errors >= r.log.garbage_bursts);
    assert_eq!(summary.driver.rx.skipped_bytes, r.log.garbage_bytes);
    // The stream was never given up for it.
    assert_eq!((summary.driver.starts, summary.driver.losses), (1, 0));
    assert_eq!(summary.pairs[0].resets, 0);
    let err = late_error(&dists(&r.seen), 0.08);
    assert!(err < 0.02, "mean error {err} m");
}

#[tokio::test]
async fn a_reset_right_after_line_noise_is_noticed_at_once() {
    // The burst after tag frame 150 ends with a frame start (0xFF and a length) whose bytes
    // never come: the boot frame right behind it must not wait for them (the module, reset,
    // sends nothing more), else the reset is found only by silence.
    let mut f = fake(0.08);
    f.garbage_every_frames = Some(50);
    f.reset_after_frames = Some(150);
    let driver = fast_driver();
    let silence = driver.silence();
    let r = run(f, config(30.0), driver, Duration::from_secs(20), |s, _| {
        devices(s).iter().filter(|(_, d)| d.activated).count() >= 2 && count_dists(s) >= 200
    })
    .await;
    let summary = r.result.unwrap();
    assert_eq!(r.log.resets, 1);
    assert_eq!((summary.driver.starts, summary.driver.losses), (2, 1));
    let dev = devices(&r.seen);
    let last = dists(&r.seen)
        .iter()
        .rev()
        .find(|(t, _)| *t < dev[1].0)
        .unwrap()
        .0;
    let noticed = dev[1].0 - last;
    println!("reset behind a false frame start: noticed {noticed:?} after the last DIST (silence: {silence:?})");
    assert!(noticed < silence / 2, "{noticed:?}");
    assert_eq!(summary.pairs[0].resets, 0);
}

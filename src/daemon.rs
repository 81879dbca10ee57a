//! The live daemon: the reader driver ([`crate::reader`]) feeding the same pipeline a replay
//! uses ([`crate::pipeline`]), objects to stdout and the UNIX socket, `DEVICE` objects on attach
//! and loss, a 100 ms timer for the watchdog and status, and the service manager told how it goes
//! (`READY=1`, `STATUS=`, `WATCHDOG=1`, `STOPPING=1`).
//!
//! [`run_live`] is the loop, generic over the line ([`Connect`]) so tests drive it against the
//! fake module; [`main`] is what `m6e-track` without `--replay` runs.
//!
//! One thread, one current-thread runtime: the reader, the pipeline, stdout, the socket server,
//! the timer and the signals are all its tasks. A tag read's `DIST` is made and published inside
//! the reader's own call ([`crate::reader::EventSink`]), before the port is read again.

use std::cell::RefCell;
use std::future::Future;
use std::path::PathBuf;
use std::time::Duration;

use tokio::time::Instant;

use tokio::sync::watch;

use crate::config::{self, Config, ConfigError, Format};
use crate::output::objects::{Device, Object};
use crate::output::socket::{ReadsWanted, Server, ServerOptions, SocketError, FD_NAME};
use crate::output::stdout::StdoutWriter;
use crate::pipeline::{Pipeline, PipelineCounters};
use crate::reader::{
    Clock, Connect, DeviceInfo, Driver, DriverOptions, DriverSummary, EventSink, ReaderError,
    ReaderEvent, Recorder, SerialConnector, StartPlan, Tap,
};
use crate::systemd::Notifier;
use crate::track::{PairSummary, TrackCounters, Tracker};

/// Exit codes (docs/interfaces.md).
pub const EXIT_RUNTIME: u8 = 1;
pub const EXIT_USAGE: u8 = 2;

/// How often the loop looks at the watchdog and the status line. Not staleness: that is
/// measured in the reader's time, by the pipeline (see [`crate::track`]).
pub const TICK_INTERVAL: Duration = Duration::from_millis(100);
/// How often `STATUS=` is sent to the service manager.
const STATUS_INTERVAL: Duration = Duration::from_secs(5);

/// Why the daemon could not run.
#[derive(Debug, thiserror::Error)]
pub enum DaemonError {
    #[error("{0}")]
    Config(#[from] ConfigError),
    /// The configuration asks what the module or region does not allow.
    #[error("{0}")]
    Refused(String),
    #[error("{0}")]
    Socket(#[from] SocketError),
    #[error("--record {path}: {source}")]
    Record {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("{0}")]
    Runtime(String),
}

impl DaemonError {
    /// 2 for what the user must fix in the configuration or a path given, 1 otherwise.
    pub fn exit_code(&self) -> u8 {
        match self {
            DaemonError::Config(_) | DaemonError::Refused(_) | DaemonError::Record { .. } => {
                EXIT_USAGE
            }
            DaemonError::Socket(e) if e.is_config() => EXIT_USAGE,
            _ => EXIT_RUNTIME,
        }
    }
}

/// Options of one live run beside the configuration.
#[derive(Debug, Clone, Default)]
pub struct LiveOptions {
    /// Make `READ` objects for every tag read (stdout with `--reads`).
    pub emit_reads: bool,
    /// Make them also while a socket client asks for them.
    pub reads_wanted: Option<ReadsWanted>,
    /// `--record FILE`.
    pub record: Option<PathBuf>,
    /// `--force`: `--record` may overwrite an existing file.
    pub record_overwrite: bool,
    /// Configurations whose pairs changed (SIGHUP, [`crate::reload`]): applied as they come.
    pub reload: Option<watch::Receiver<Option<std::sync::Arc<Config>>>>,
    pub driver: DriverOptions,
}

/// What a live run did.
#[derive(Debug, Clone)]
pub struct LiveSummary {
    pub driver: DriverSummary,
    pub pipeline: PipelineCounters,
    pub track: TrackCounters,
    pub pairs: Vec<PairSummary>,
    /// `READY=1` was sent.
    pub ready: bool,
}

/// Runs live until `shutdown` resolves (then the reader is stopped, its acknowledgement
/// awaited at most the stop timeout) or the module refuses the configuration. Every object
/// goes to `emit`. The pipeline and its filters live across reconnects.
pub async fn run_live<C: Connect>(
    config: &Config,
    connector: C,
    clock: Clock,
    opts: LiveOptions,
    notifier: &Notifier,
    shutdown: impl Future<Output = ()>,
    emit: &mut dyn FnMut(&Object),
) -> Result<LiveSummary, DaemonError> {
    let plan = StartPlan::from_config(config, &opts.driver).map_err(|e| match e {
        ReaderError::Refused(m) => DaemonError::Refused(m),
        other => DaemonError::Runtime(other.to_string()),
    })?;
    let tracker = Tracker::from_config(config).map_err(|e| DaemonError::Runtime(e.to_string()))?;
    let source = connector.path();
    let recorder = match &opts.record {
        Some(path) => Some(
            Recorder::create(
                path,
                opts.record_overwrite,
                &clock,
                &source,
                config.serial.baud,
                config,
            )
            .map_err(|source| DaemonError::Record {
                path: path.clone(),
                source,
            })?,
        ),
        None => None,
    };
    let pipeline = Pipeline::new(tracker, opts.emit_reads, Some(clock.started_unix_us()));
    // The driver's events go through the pipeline inside the driver's own call (see
    // [`EventSink`]): a DIST is on the socket before the port is read again. The ticker below
    // shares this state; neither holds the borrow across an await.
    let live = RefCell::new(Live {
        pipeline,
        ready: false,
        state: String::from("connecting to the reader"),
        notifier,
        emit,
        emit_reads: opts.emit_reads,
        reads_wanted: opts.reads_wanted.clone(),
        unreachable_for: None,
    });
    let (stop_tx, stop_rx) = watch::channel(false);
    let tap = Tap::new(clock, recorder);
    let mut parts = opts.record.as_ref().map(|base| crate::reload::Parts {
        base: base.clone(),
        overwrite: opts.record_overwrite,
        next: tap.next_recording(),
        source: source.clone(),
        baud: config.serial.baud,
        written: 0,
    });
    let driver = Driver::new(
        connector,
        plan,
        opts.driver.clone(),
        tap,
        LiveSink(&live),
        stop_rx,
    );
    let mut reload = opts.reload.clone();

    let watchdog = crate::systemd::watchdog_interval().map(|w| w / 2);
    let mut tick = tokio::time::interval(TICK_INTERVAL);
    tick.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Delay);
    let mut shutdown = std::pin::pin!(shutdown);
    let mut stopping = false;
    let mut last_watchdog = Instant::now();
    let mut last_status = Instant::now();
    let mut reads_at_status = 0u64;
    let driven = {
        let mut driving = std::pin::pin!(driver.run());
        loop {
            tokio::select! {
                // The reader first: a wake-up for a tag read does that before anything else.
                biased;
                r = &mut driving => break r,
                _ = tick.tick() => {
                    if let Some(w) = watchdog {
                        if last_watchdog.elapsed() >= w {
                            last_watchdog = Instant::now();
                            let _ = notifier.watchdog();
                        }
                    }
                    if last_status.elapsed() >= STATUS_INTERVAL {
                        let live = live.borrow();
                        let reads = live.pipeline.track_counters().reads;
                        let rate = (reads - reads_at_status) as f64
                            / last_status.elapsed().as_secs_f64();
                        reads_at_status = reads;
                        last_status = Instant::now();
                        let _ = notifier.status(&format!("{}; {rate:.0} reads/s", live.state));
                    }
                }
                Ok(()) = async { reload.as_mut().expect("guarded").changed().await }, if reload.is_some() => {
                    if let Some(new) = reload.as_mut().and_then(|r| r.borrow_and_update().clone()) {
                        let pipeline = &mut live.borrow_mut().pipeline;
                        crate::reload::apply_pairs(pipeline, &new, parts.as_mut(), &clock);
                    }
                }
                () = &mut shutdown, if !stopping => {
                    stopping = true;
                    tracing::info!("shutting down: stopping the reader");
                    let _ = notifier.stopping();
                    let _ = stop_tx.send(true);
                }
            }
        }
    };
    let driver = driven.map_err(|e| match e {
        ReaderError::Refused(m) => DaemonError::Refused(m),
        other => DaemonError::Runtime(other.to_string()),
    })?;
    let live = live.into_inner();
    Ok(LiveSummary {
        driver,
        pipeline: live.pipeline.counters(),
        track: live.pipeline.track_counters(),
        pairs: live.pipeline.tracker().summaries(),
        ready: live.ready,
    })
}

/// What the driver's events change: the pipeline, and what the service manager is told.
struct Live<'a> {
    pipeline: Pipeline,
    /// `READY=1` was sent.
    ready: bool,
    /// The `STATUS=` line, without the read rate.
    state: String,
    notifier: &'a Notifier,
    emit: &'a mut dyn FnMut(&Object),
    /// Always make `READ` objects (stdout carries them).
    emit_reads: bool,
    reads_wanted: Option<ReadsWanted>,
    /// The reason of the last `DEVICE` with `activated: false`, while the reader is not
    /// streaming.
    unreachable_for: Option<String>,
}

/// The driver's sink: the events into [`Live`].
struct LiveSink<'l, 'a>(&'l RefCell<Live<'a>>);

impl EventSink for LiveSink<'_, '_> {
    fn event(&mut self, e: ReaderEvent) {
        self.0.borrow_mut().on_event(e);
    }
}

impl Live<'_> {
    fn on_event(&mut self, ev: ReaderEvent) {
        match ev {
            ReaderEvent::Read(e) => {
                self.pipeline.reads =
                    self.emit_reads || self.reads_wanted.as_ref().is_some_and(|r| r.now());
                let emit = &mut *self.emit;
                self.pipeline.on_event(&e, &mut |o| emit(o));
            }
            ReaderEvent::Attached(d) => {
                self.unreachable_for = None;
                (self.emit)(&Object::Device(device_object(&d, true, None)));
                self.state = format!(
                    "streaming from {} ({} {})",
                    d.path,
                    d.version.model().name(),
                    d.version.firmware_string()
                );
                self.set_ready();
                let _ = self.notifier.status(&self.state);
            }
            ReaderEvent::Lost { device, reason, .. } => {
                (self.emit)(&Object::Device(device_object(
                    &device,
                    false,
                    Some(reason.clone()),
                )));
                self.unreachable_for = Some(reason.clone());
                self.state = format!("reader lost: {reason}; reconnecting");
                let _ = self.notifier.status(&self.state);
            }
            ReaderEvent::Waiting { path, reason } => {
                // Once per change of reason, not per retry: a client learns why the daemon
                // waits, and that it still does, without a line every few seconds.
                if self.unreachable_for.as_deref() != Some(reason.as_str()) {
                    (self.emit)(&Object::Device(Device {
                        path: path.clone(),
                        activated: false,
                        model: None,
                        firmware: None,
                        reason: Some(reason.clone()),
                    }));
                    self.unreachable_for = Some(reason.clone());
                }
                self.state = format!("waiting for the reader at {path}: {reason}");
                // Waiting for an unplugged reader is a healthy state: the daemon is up and
                // serves its socket.
                self.set_ready();
                let _ = self.notifier.status(&self.state);
            }
        }
    }

    fn set_ready(&mut self) {
        if !self.ready {
            self.ready = true;
            let _ = self.notifier.ready();
        }
    }
}

/// The `DEVICE` object of the module the driver streams (or streamed) from; `reason` goes
/// with `activated: false`.
fn device_object(d: &DeviceInfo, activated: bool, reason: Option<String>) -> Device {
    Device {
        path: d.path.clone(),
        activated,
        model: Some(d.version.model().name().to_string()),
        firmware: Some(d.version.firmware_string()),
        reason,
    }
}

/// The command-line flags the live run takes (docs/interfaces.md "Command line").
#[derive(Debug, Clone, Default)]
pub struct DaemonArgs {
    pub config: Option<PathBuf>,
    /// `--port PATH`: the reader's device instead of the configuration's `[serial] port`.
    pub port: Option<PathBuf>,
    pub reads: bool,
    pub socket: Option<PathBuf>,
    pub no_socket: bool,
    pub format: Option<Format>,
    pub record: Option<PathBuf>,
    /// `--force`: `--record` may overwrite an existing file.
    pub force: bool,
}

/// Resolves on SIGTERM, SIGINT, SIGQUIT or SIGUSR1 (logged), which all stop the daemon
/// cleanly (SIGHUP reloads the configuration: [`crate::reload`]). The handlers are installed
/// when this is called, not when the future is first polled: from the moment the socket exists
/// a signal must stop the daemon cleanly (removing the socket), not kill it with the default
/// action.
fn signals() -> impl Future<Output = ()> {
    use tokio::signal::unix::{signal, SignalKind};
    let stopping = [
        (SignalKind::terminate(), "SIGTERM"),
        (SignalKind::interrupt(), "SIGINT"),
        (SignalKind::quit(), "SIGQUIT"),
        (SignalKind::user_defined1(), "SIGUSR1"),
    ];
    let mut watched = Vec::new();
    for (kind, name) in stopping {
        match signal(kind) {
            Ok(s) => watched.push((s, name)),
            Err(e) => tracing::warn!("cannot watch {name}: {e}"),
        }
    }
    async move {
        let name = std::future::poll_fn(|cx| {
            for (s, name) in watched.iter_mut() {
                if s.poll_recv(cx).is_ready() {
                    return std::task::Poll::Ready(*name);
                }
            }
            std::task::Poll::Pending
        })
        .await;
        tracing::info!("{name}: stopping");
    }
}

/// `m6e-track` without `--replay`: returns the exit code.
pub fn main(args: DaemonArgs) -> u8 {
    // The configuration is validated before any input is opened (docs/interfaces.md).
    let loaded = match config::load(args.config.as_deref(), None) {
        Ok(l) => l,
        Err(e) => {
            crate::say!("{e}");
            return EXIT_USAGE;
        }
    };
    if let Some(w) = &loaded.warning {
        tracing::warn!("{w}");
    }
    let source = loaded.source.to_string();
    let mut cfg = loaded.config;
    if let Some(port) = &args.port {
        cfg.serial.port = port.clone();
    }
    crate::logging::apply_level(cfg.log.level);
    if let Err(e) = cfg.validate_for_live(&source) {
        crate::say!("{e}");
        return EXIT_USAGE;
    }
    if let Err(e) = StartPlan::from_config(&cfg, &DriverOptions::default()) {
        crate::say!("m6e-track: {source}: {e}");
        return EXIT_USAGE;
    }
    if let Err(e) = Tracker::from_config(&cfg) {
        crate::say!("m6e-track: {source}: {e}");
        return EXIT_USAGE;
    }
    tracing::info!("configuration: {source}");
    let runtime = match tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
    {
        Ok(r) => r,
        Err(e) => {
            crate::say!("m6e-track: cannot start the runtime: {e}");
            return EXIT_RUNTIME;
        }
    };
    match runtime.block_on(live(args, cfg)) {
        Ok(()) => 0,
        Err(e) => {
            crate::say!("m6e-track: {e}");
            e.exit_code()
        }
    }
}

async fn live(args: DaemonArgs, cfg: Config) -> Result<(), DaemonError> {
    // Before anything another process can see (the socket).
    let stop = signals();
    let (reload_tx, reload_rx) = watch::channel(None);
    let reloader = crate::reload::on_sighup(args.config.clone(), cfg.clone(), reload_tx);
    let server_opts = ServerOptions::from(&cfg.output);
    // Socket activation first; else the configured path (or --socket); --no-socket: none.
    let server = if args.no_socket {
        None
    } else if let Some(s) = Server::from_systemd(FD_NAME, server_opts)? {
        tracing::info!("serving the socket passed by the service manager");
        Some(s)
    } else {
        let path = args
            .socket
            .clone()
            .unwrap_or_else(|| cfg.output.socket.clone());
        let s = Server::bind(&path, server_opts)?;
        tracing::info!("serving {}", path.display());
        Some(s)
    };
    let format = args.format.unwrap_or(cfg.output.format);
    let stdout_reads = args.reads || cfg.output.reads;
    let mut out = StdoutWriter::stdout(format, stdout_reads);
    let mut stdout_failed = false;
    let notifier = Notifier::from_env();
    let connector = SerialConnector {
        path: cfg.serial.port.clone(),
        baud: cfg.serial.baud,
    };
    let opts = LiveOptions {
        emit_reads: stdout_reads,
        // Socket clients may ask for READ objects at any time.
        reads_wanted: server.as_ref().map(Server::reads_wanted),
        record: args.record.clone(),
        record_overwrite: args.force,
        reload: Some(reload_rx),
        driver: DriverOptions::default(),
    };
    let clock = Clock::start();
    let mut emit = |obj: &Object| {
        if let Some(s) = &server {
            s.publish(obj);
        }
        if !stdout_failed {
            if let Err(e) = out.write(obj) {
                // Said once; the socket (and the recording) go on.
                stdout_failed = true;
                tracing::error!(
                    "writing stdout: {e}; no more objects to stdout, going on without it"
                );
            }
        }
    };
    let result = tokio::select! {
        r = run_live(&cfg, connector, clock, opts, &notifier, stop, &mut emit) => r,
        () = reloader => unreachable!("the reloader runs for the life of the daemon"),
    };
    if let Some(s) = server {
        s.shutdown().await;
    }
    let summary = result?;
    crate::say!(
        "live: {} connections, {} starts, {} losses, stop {}; {} bytes read, {} written; \
         {} frames, {} CRC errors, {} bytes skipped; {} reads, {} DIST, {} PAIR, {} STATUS ({} repeats not sent)",
        summary.driver.connections,
        summary.driver.starts,
        summary.driver.losses,
        match summary.driver.stop_acked {
            Some(true) => "acknowledged",
            Some(false) => "NOT acknowledged",
            None => "not needed",
        },
        summary.driver.bytes_read,
        summary.driver.bytes_written,
        summary.driver.rx.frames,
        summary.driver.rx.crc_errors,
        summary.driver.rx.skipped_bytes,
        summary.track.reads,
        summary.pipeline.dists,
        summary.pipeline.pair_objects,
        summary.pipeline.status_objects,
        summary.pipeline.status_repeats,
    );
    Ok(())
}

//! The `m6e-track` command line (docs/interfaces.md "Command line").

use std::path::PathBuf;
use std::process::ExitCode;

use clap::{Parser, Subcommand, ValueEnum};

/// Exit codes (docs/interfaces.md): 0 done, 1 runtime failure, 2 bad usage or configuration.
const EXIT_RUNTIME: u8 = 1;
const EXIT_USAGE: u8 = 2;

#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
enum Format {
    /// One compact JSON object per line (NDJSON).
    Json,
    /// One human-readable line per object.
    Text,
}

/// Estimates, in real time, the distance between a probe RFID tag and a target tag from the RSSI
/// and phase a ThingMagic M6e reader reports, with a multi-hypothesis unscented Kalman filter per
/// probe/target pair. Estimates go to stdout (NDJSON) and to a UNIX socket.
///
/// Without --replay it runs against the serial port named in the configuration.
#[derive(Debug, Parser)]
#[command(
    name = "m6e-track",
    version,
    about,
    long_about,
    after_long_help = "Exit status: 0 done (also when stopped by a signal), 1 runtime failure, 2 bad \
usage, a configuration that does not validate, or a refused path (--config not a regular file, \
--socket a symlink or in a missing or unsafe directory, --record existing without --force).\n\n\
Signals: SIGTERM, SIGINT and SIGQUIT stop cleanly (the summary on stderr, the socket file \
removed); live, SIGHUP reloads the configuration ([[pair]] and [log] at once; [serial], \
[reader] and [output] need a restart), in a replay it stops it too."
)]
struct Cli {
    /// Read this capture file instead of a serial port, as fast as possible, and exit at its end.
    #[arg(long, value_name = "FILE")]
    replay: Option<PathBuf>,

    /// With --replay: pace the replay by the capture's time stamps.
    #[arg(long, requires = "replay")]
    realtime: bool,

    /// The TOML configuration. Default: the one embedded in the capture (replay), else
    /// /etc/m6e-track/m6e-track.toml if present, else built-in defaults.
    #[arg(long, value_name = "FILE")]
    config: Option<PathBuf>,

    /// Validate the configuration and exit (0 valid, 2 invalid).
    #[arg(long)]
    check_config: bool,

    /// Also emit one READ object per decoded tag read (all tags, not only paired ones).
    #[arg(long)]
    reads: bool,

    /// Serve the UNIX socket at PATH (overrides the configuration). A replay serves a socket only
    /// when this is given.
    #[arg(long, value_name = "PATH", conflicts_with = "no_socket")]
    socket: Option<PathBuf>,

    /// The reader's serial device (overrides the configuration's `[serial] port`), e.g. a
    /// `fake-reader --link` path.
    #[arg(long, value_name = "PATH", conflicts_with = "replay")]
    port: Option<PathBuf>,

    /// Serve no UNIX socket.
    #[arg(long)]
    no_socket: bool,

    /// Stdout as NDJSON (default) or as a human-readable line per object.
    #[arg(long, value_enum)]
    format: Option<Format>,

    /// While running live, write everything that crosses the wire to this capture file. An
    /// existing file is refused (exit 2) unless --force is given; a symbolic link always.
    #[arg(long, value_name = "FILE", conflicts_with = "replay")]
    record: Option<PathBuf>,

    /// With --record: overwrite an existing file (e.g. in a service that restarts).
    #[arg(long, requires = "record")]
    force: bool,

    /// With --replay: draw the run to this SVG file (distance estimate with a +-2 sd band, RSSI
    /// and phase reads against the model curve at the estimated distance, the selected
    /// hypothesis over time). `m6e-track eval --plot` draws the same against a truth.
    #[arg(long, value_name = "FILE", requires = "replay")]
    plot: Option<PathBuf>,

    #[command(subcommand)]
    command: Option<Command>,
}

// Parsed once per run: the size of the largest variant does not matter.
#[allow(clippy::large_enum_variant)]
#[derive(Debug, Subcommand)]
enum Command {
    /// Write a simulated capture (and its truth sidecar) of probe/target pairs on the paper's
    /// trajectories.
    Simulate(m6e_track::sim::options::SimulateArgs),
    /// Fit a pair's model (RSSI0, Gamma0, PhiGamma0, phase offsets) to a sweep at known
    /// distances and print a [pair.model] snippet.
    Calibrate(m6e_track::calibrate::cli::CalibrateArgs),
    /// Run the estimator over a capture and score it against the truth, per pair (table or
    /// --json; --plot draws it).
    Eval(m6e_track::eval::cli::EvalArgs),
    /// A live terminal view of every pair, a client of the daemon's socket (as text lines when
    /// stdout is not a terminal).
    Watch(m6e_track::watch::WatchArgs),
    /// Publish the daemon's estimates (read from its socket) to an MQTT broker.
    Mqtt(m6e_track::mqtt::MqttArgs),
    /// A simulated M6e on a pseudo-terminal, to try the daemon live without hardware: prints
    /// the pty's path, then streams a scenario's tags to whoever drives it, until stopped.
    FakeReader(m6e_track::sim::fake_reader::FakeReaderArgs),
    /// The serial ports, USB first, with vendor/product, manufacturer and serial number: which
    /// one is the reader.
    Ports(m6e_track::tools::ports::PortsArgs),
    /// What module is on the port: model, hardware and firmware versions, serial number,
    /// region, power limits, antenna ports (does not transmit).
    Info(m6e_track::tools::info::InfoArgs),
    /// A short inventory: every EPC seen with its read count, RSSI and antenna; --toml prints
    /// a [[pair]] table of the two strongest tags (transmits: needs a region).
    Tags(m6e_track::tools::tags::TagsArgs),
    /// Print a shell completion script for SHELL to stdout (see systemd/README.md).
    Completions {
        #[arg(value_enum)]
        shell: clap_complete::Shell,
    },
    /// Print the manual page (roff) to stdout: `m6e-track man > m6e-track.1`.
    Man,
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    m6e_track::logging::init();
    if let Some(Command::Simulate(args)) = &cli.command {
        return match args.run() {
            Ok(summary) => {
                m6e_track::say!("{summary}");
                ExitCode::SUCCESS
            }
            Err(e @ m6e_track::sim::options::SimulateError::Usage(_)) => {
                m6e_track::say!("m6e-track simulate: {e}");
                ExitCode::from(EXIT_USAGE)
            }
            Err(e) => {
                m6e_track::say!("m6e-track simulate: {e}");
                ExitCode::from(EXIT_RUNTIME)
            }
        };
    }
    match &cli.command {
        Some(Command::Calibrate(args)) => return report_run("calibrate", args.run()),
        Some(Command::Eval(args)) => return report_run("eval", args.run()),
        Some(Command::Watch(args)) => return args.run(),
        Some(Command::Mqtt(args)) => return ExitCode::from(args.run()),
        Some(Command::FakeReader(args)) => return ExitCode::from(args.run()),
        Some(Command::Ports(args)) => return ExitCode::from(args.run()),
        Some(Command::Info(args)) => return report_tool("info", args.run()),
        Some(Command::Tags(args)) => return report_tool("tags", args.run()),
        Some(Command::Completions { shell }) => {
            use clap::CommandFactory;
            clap_complete::generate(
                *shell,
                &mut Cli::command(),
                "m6e-track",
                &mut std::io::stdout(),
            );
            return ExitCode::SUCCESS;
        }
        Some(Command::Man) => {
            use clap::CommandFactory;
            let man = clap_mangen::Man::new(Cli::command());
            return match man.render(&mut std::io::stdout()) {
                Ok(()) => ExitCode::SUCCESS,
                Err(e) => {
                    m6e_track::say!("m6e-track man: {e}");
                    ExitCode::from(EXIT_RUNTIME)
                }
            };
        }
        _ => {}
    }
    if cli.check_config {
        return check_config(&cli);
    }
    if let Some(path) = &cli.replay {
        return run_replay(&cli, path);
    }
    ExitCode::from(m6e_track::daemon::main(m6e_track::daemon::DaemonArgs {
        config: cli.config.clone(),
        port: cli.port.clone(),
        reads: cli.reads,
        socket: cli.socket.clone(),
        no_socket: cli.no_socket,
        format: cli.format.map(|f| match f {
            Format::Json => m6e_track::config::Format::Json,
            Format::Text => m6e_track::config::Format::Text,
        }),
        record: cli.record.clone(),
        force: cli.force,
    }))
}

/// A calibrate or eval run: its text to stdout, or its error to stderr with docs/interfaces.md's exit
/// code.
fn report_run(
    name: &str,
    result: Result<String, m6e_track::calibrate::collect::InputError>,
) -> ExitCode {
    match result {
        Ok(text) => {
            use std::io::Write;
            // A reader that went away early (`| head`) is no failure of the run.
            let _ = std::io::stdout().lock().write_all(text.as_bytes());
            ExitCode::SUCCESS
        }
        Err(e) => {
            m6e_track::say!("m6e-track {name}: {e}");
            ExitCode::from(e.exit_code())
        }
    }
}

/// An info or tags run: its text to stdout, or its error to stderr with its exit code.
fn report_tool(name: &str, result: Result<String, m6e_track::tools::ToolError>) -> ExitCode {
    match result {
        Ok(text) => {
            print!("{text}");
            ExitCode::SUCCESS
        }
        Err(e) => {
            m6e_track::say!("m6e-track {name}: {}", e.message);
            ExitCode::from(e.code)
        }
    }
}

/// `--replay FILE`: the capture through the decoder, the tracker and the outputs; a summary on
/// stderr at the end.
fn run_replay(cli: &Cli, path: &std::path::Path) -> ExitCode {
    use m6e_track::config::{self, Format as ConfigFormat};
    use m6e_track::output::stdout::StdoutWriter;
    use m6e_track::pipeline::Pipeline;
    use m6e_track::replay;
    use m6e_track::track::Tracker;

    let mut reader = match replay::open(path) {
        Ok(r) => r,
        Err(e) => {
            m6e_track::say!("m6e-track: {}: {e}", path.display());
            return ExitCode::from(EXIT_RUNTIME);
        }
    };
    let header = reader.header().clone();
    if let Some(p) = &header.problem {
        tracing::warn!("{}: {p}", path.display());
    }
    // The configuration is validated before any input is read (docs/interfaces.md).
    let name = path.display().to_string();
    let loaded = match config::load(cli.config.as_deref(), Some((&name, &header.text))) {
        Ok(l) => l,
        Err(e) => {
            m6e_track::say!("{e}");
            return ExitCode::from(EXIT_USAGE);
        }
    };
    if let Some(w) = &loaded.warning {
        tracing::warn!("{w}");
    }
    let cfg = loaded.config;
    m6e_track::logging::apply_level(cfg.log.level);
    tracing::info!("configuration: {}", loaded.source);
    let tracker = match Tracker::from_config(&cfg) {
        Ok(t) => t,
        Err(e) => {
            m6e_track::say!("m6e-track: {}: {e}", loaded.source);
            return ExitCode::from(EXIT_USAGE);
        }
    };
    let format = match cli.format {
        Some(Format::Json) => ConfigFormat::Json,
        Some(Format::Text) => ConfigFormat::Text,
        None => cfg.output.format,
    };
    let reads = cli.reads || cfg.output.reads;
    // Before the socket exists: from then on a signal must stop the replay cleanly (summary,
    // socket file removed), not kill it.
    let signals = match m6e_track::signals::Stop::install() {
        Ok(s) => s,
        Err(e) => {
            m6e_track::say!("m6e-track: cannot watch signals: {e}");
            return ExitCode::from(EXIT_RUNTIME);
        }
    };
    // A replay serves a socket only when --socket is given, so it never collides with a live
    // daemon (docs/interfaces.md).
    let socket = match cli.socket.as_deref().filter(|_| !cli.no_socket) {
        Some(path) => match SocketForReplay::bind(path, &cfg.output) {
            Ok(s) => Some(s),
            Err((e, code)) => {
                m6e_track::say!("m6e-track: {e}");
                return ExitCode::from(code);
            }
        },
        None => None,
    };
    let reads_wanted = socket.as_ref().map(|s| s.server.reads_wanted());
    let mut pipeline = Pipeline::new(tracker, reads, header.started_unix_us);
    let stdout = std::io::stdout();
    let mut out = StdoutWriter::new(std::io::BufWriter::new(stdout.lock()), format, reads);
    // As fast as it goes, no one waits for each line: one write per buffer-full.
    out.set_flush_each_line(cli.realtime);
    let mut write_failed: Option<std::io::Error> = None;
    // Nothing more to do once stdout is gone, unless a socket or a plot still takes the run.
    let stdout_gone = std::cell::Cell::new(false);
    let stdout_only = socket.is_none() && cli.plot.is_none();
    let mut plotted = cli
        .plot
        .as_ref()
        .map(|_| m6e_track::eval::Collector::default());
    let result = replay::replay_until(
        &mut reader,
        replay::ReplayOptions {
            realtime: cli.realtime,
        },
        &|| signals.caught().is_some() || stdout_gone.get(),
        &mut |ev| {
            // As live: READ objects while a socket client asks for them (?WATCH={"reads":true}).
            pipeline.reads = reads || reads_wanted.as_ref().is_some_and(|r| r.now());
            pipeline.on_event(&ev, &mut |obj| {
                if let (Some(c), m6e_track::output::objects::Object::Dist(d)) = (&mut plotted, obj)
                {
                    c.push(d);
                }
                if let Some(s) = &socket {
                    s.server.publish(obj);
                }
                if write_failed.is_none() {
                    if let Err(e) = out.write(obj) {
                        note_stdout_failure(&e, &stdout_gone, stdout_only);
                        write_failed = Some(e);
                    }
                }
            })
        },
    );
    if write_failed.is_none() {
        if let Err(e) = out.flush() {
            if e.kind() != std::io::ErrorKind::BrokenPipe {
                m6e_track::say!("m6e-track: writing stdout: {e}");
            }
            write_failed = Some(e);
        }
    }
    if let Some(s) = socket {
        s.shutdown();
    }
    let summary = match result {
        Ok(s) => s,
        Err(e) => {
            m6e_track::say!("m6e-track: {}: {e}", path.display());
            return ExitCode::from(EXIT_RUNTIME);
        }
    };
    if let Some(sig) = signals.caught() {
        m6e_track::say!(
            "m6e-track: {}: replay stopped",
            m6e_track::signals::name(sig)
        );
    }
    m6e_track::say!("{}", summary.line());
    let tc = pipeline.track_counters();
    m6e_track::say!(
        "tracker: {} reads: {} probe ({} accepted, {} refused, {} on another antenna), {} target, \
         {} other tags; {} DIST, {} PAIR, {} STATUS ({} repeats of a lasting status not sent)",
        tc.reads,
        tc.probe,
        tc.accepted,
        tc.rejected,
        tc.wrong_antenna,
        tc.target,
        tc.other,
        pipeline.counters().dists,
        pipeline.counters().pair_objects,
        pipeline.counters().status_objects,
        pipeline.counters().status_repeats,
    );
    for p in pipeline.tracker().summaries() {
        let last = p.last.map_or_else(
            || "no estimate".to_string(),
            |e| {
                format!(
                    "last d = {:.4} m ± {:.4} ({}, conf {:.2})",
                    e.d_m,
                    e.d_sd_m,
                    e.state.as_str(),
                    e.conf
                )
            },
        );
        m6e_track::say!(
            "pair {}: {} estimates, {} refused, {} re-initialisations, phase {}; {last}",
            p.name,
            p.accepted,
            p.rejected,
            p.resets,
            if p.phase_used {
                "used"
            } else {
                "not used (RSSI alone)"
            },
        );
    }
    if let (Some(path), Some(c)) = (&cli.plot, &plotted) {
        if let Err(e) = write_plot(&name, path, &cfg, c) {
            m6e_track::say!("m6e-track: --plot {}: {e}", path.display());
            return ExitCode::from(EXIT_RUNTIME);
        }
    }
    if let Some(e) = write_failed {
        if e.kind() != std::io::ErrorKind::BrokenPipe {
            return ExitCode::from(EXIT_RUNTIME);
        }
    }
    ExitCode::SUCCESS
}

/// Stdout could not be written: a reader that went away (EPIPE, e.g. `| head -1`) ends the
/// replay quietly; another failure (a closed stdout, a full disk) is said once, and ends the
/// replay when nothing else (a socket, a plot) takes its objects.
fn note_stdout_failure(e: &std::io::Error, gone: &std::cell::Cell<bool>, stdout_only: bool) {
    if e.kind() == std::io::ErrorKind::BrokenPipe {
        gone.set(true);
        return;
    }
    if stdout_only {
        m6e_track::say!("m6e-track: writing stdout: {e}; stopping the replay");
        gone.set(true);
    } else {
        m6e_track::say!("m6e-track: writing stdout: {e}; going on without it");
    }
}

/// `--replay --plot FILE`: the run's estimates drawn without a truth.
fn write_plot(
    capture: &str,
    path: &std::path::Path,
    cfg: &m6e_track::config::Config,
    runs: &m6e_track::eval::Collector,
) -> Result<(), String> {
    use m6e_track::plot::{render_svg, PairPlot};
    let models: Vec<(String, m6e_track::model::Model)> = cfg
        .pairs
        .iter()
        .map(|p| {
            let spec = m6e_track::track::PairSpec::from_config(p);
            let model = m6e_track::model::Model::new(spec.model).map_err(|e| e.to_string())?;
            Ok((spec.name, model))
        })
        .collect::<Result<_, String>>()?;
    let plots: Vec<PairPlot> = models
        .iter()
        .filter_map(|(name, model)| {
            runs.series(name).map(|s| PairPlot {
                name,
                points: &s.points,
                truth: None,
                model,
                compare: None,
            })
        })
        .collect();
    let svg =
        render_svg(&format!("m6e-track --replay {capture}"), &plots).map_err(|e| e.to_string())?;
    std::fs::write(path, svg).map_err(|e| e.to_string())?;
    m6e_track::say!("m6e-track: plot written to {}", path.display());
    Ok(())
}

/// The socket server during a (synchronous) replay: its tasks run on a small runtime of their
/// own while the replay feeds it.
struct SocketForReplay {
    runtime: tokio::runtime::Runtime,
    server: m6e_track::output::socket::Server,
}

impl SocketForReplay {
    /// Or the error and its exit code (2 for a path the daemon refuses to serve, as live).
    fn bind(
        path: &std::path::Path,
        output: &m6e_track::config::OutputConfig,
    ) -> Result<SocketForReplay, (String, u8)> {
        use m6e_track::output::socket::{Server, ServerOptions};
        let runtime = tokio::runtime::Builder::new_multi_thread()
            .worker_threads(1)
            .enable_all()
            .build()
            .map_err(|e| (format!("starting the socket server: {e}"), EXIT_RUNTIME))?;
        let server = {
            let _guard = runtime.enter();
            Server::bind(path, ServerOptions::from(output)).map_err(|e| {
                let code = if e.is_config() {
                    EXIT_USAGE
                } else {
                    EXIT_RUNTIME
                };
                (e.to_string(), code)
            })?
        };
        Ok(SocketForReplay { runtime, server })
    }

    /// Disconnects the clients and removes the socket file.
    fn shutdown(self) {
        self.runtime.block_on(self.server.shutdown());
    }
}

/// `--check-config`: load the configuration as a run would, validate it, and exit 0 (valid) or
/// 2 (invalid, the error with file:line on stderr).
fn check_config(cli: &Cli) -> ExitCode {
    // With --replay and no --config, the capture header's [config] is the configuration (with
    // --config the capture is not needed, nor opened).
    let header = match cli.replay.as_ref().filter(|_| cli.config.is_none()) {
        Some(path) => match m6e_track::replay::open(path) {
            Ok(r) => Some((path.display().to_string(), r.header().text.clone())),
            Err(e) => {
                m6e_track::say!("m6e-track: {}: {e}", path.display());
                return ExitCode::from(EXIT_RUNTIME);
            }
        },
        None => None,
    };
    let capture = header.as_ref().map(|(n, t)| (n.as_str(), t.as_str()));
    let loaded = match m6e_track::config::load(cli.config.as_deref(), capture) {
        Ok(l) => l,
        Err(e) => {
            m6e_track::say!("{e}");
            return ExitCode::from(EXIT_USAGE);
        }
    };
    if let Some(w) = &loaded.warning {
        m6e_track::say!("m6e-track: {w}");
    }
    if cli.replay.is_none() {
        if let Err(e) = loaded.config.validate_for_live(&loaded.source.to_string()) {
            m6e_track::say!("{e}");
            return ExitCode::from(EXIT_USAGE);
        }
    }
    {
        use std::io::Write;
        let _ = writeln!(
            std::io::stdout().lock(),
            "{}: configuration is valid",
            loaded.source
        );
    }
    ExitCode::SUCCESS
}

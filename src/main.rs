//! The `m6e-track` command line (DESIGN.md "Command line").

use std::path::PathBuf;
use std::process::ExitCode;

use clap::{Parser, Subcommand, ValueEnum};

/// Exit codes (DESIGN.md): 0 done, 1 runtime failure, 2 bad usage or configuration.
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
#[command(name = "m6e-track", version, about, long_about)]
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

    /// Serve no UNIX socket.
    #[arg(long)]
    no_socket: bool,

    /// Stdout as NDJSON (default) or as a human-readable line per object.
    #[arg(long, value_enum)]
    format: Option<Format>,

    /// While running live, write everything that crosses the wire to this capture file.
    #[arg(long, value_name = "FILE", conflicts_with = "replay")]
    record: Option<PathBuf>,

    #[command(subcommand)]
    command: Option<Command>,
}

#[derive(Debug, Subcommand)]
enum Command {
    /// Write a simulated capture (and its truth sidecar) of probe/target pairs on the paper's
    /// trajectories.
    Simulate(m6e_track::sim::options::SimulateArgs),
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    tracing_subscriber::fmt()
        .with_writer(std::io::stderr)
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_env("M6E_TRACK_LOG")
                .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("info")),
        )
        .init();
    if let Some(Command::Simulate(args)) = &cli.command {
        return match args.run() {
            Ok(summary) => {
                eprintln!("{summary}");
                ExitCode::SUCCESS
            }
            Err(e @ m6e_track::sim::options::SimulateError::Usage(_)) => {
                eprintln!("m6e-track simulate: {e}");
                ExitCode::from(EXIT_USAGE)
            }
            Err(e) => {
                eprintln!("m6e-track simulate: {e}");
                ExitCode::from(EXIT_RUNTIME)
            }
        };
    }
    if cli.check_config {
        return check_config(&cli);
    }
    if let Some(path) = &cli.replay {
        return run_replay(&cli, path);
    }
    eprintln!("m6e-track: not implemented yet: {cli:?}");
    ExitCode::from(EXIT_RUNTIME)
}

/// `--replay FILE`: decode the capture, print `READ` objects with `--reads`, summary on stderr.
fn run_replay(cli: &Cli, path: &std::path::Path) -> ExitCode {
    use std::io::Write;

    use m6e_track::output::objects::{Object, Read};
    use m6e_track::reads::ReadEvent;
    use m6e_track::replay;

    let mut reader = match replay::open(path) {
        Ok(r) => r,
        Err(e) => {
            eprintln!("m6e-track: {}: {e}", path.display());
            return ExitCode::from(EXIT_RUNTIME);
        }
    };
    if let Some(p) = &reader.header().problem {
        tracing::warn!("{}: {p}", path.display());
    }
    let started = reader.header().started_unix_us;
    let text = cli.format == Some(Format::Text);
    let stdout = std::io::stdout();
    let mut out = std::io::BufWriter::new(stdout.lock());
    let mut write_failed: Option<std::io::Error> = None;
    let mut sink = |ev: ReadEvent| {
        if write_failed.is_some() {
            return;
        }
        let line = match ev {
            ReadEvent::Read(r) if cli.reads => {
                let o = Read::from_tag_read(&r, started);
                if text {
                    format!(
                        "READ t={:.6} epc={} rssi={} phase={} freq={} ant={}",
                        o.t, o.epc, o.rssi, o.phase, o.freq, o.ant
                    )
                } else {
                    Object::Read(o).to_json()
                }
            }
            // DESIGN.md: stdout carries STATUS objects for reader-side conditions.
            ReadEvent::Status { t_us, status } => {
                let o = m6e_track::output::objects::Status {
                    t: m6e_track::output::objects::seconds(t_us),
                    code: u32::from(status.0),
                    name: status.name().unwrap_or("unknown status").to_string(),
                    message: format!("reader reported {status} at the end of a search cycle"),
                };
                if text {
                    format!("STATUS t={:.6} code={} {}", o.t, o.code, o.message)
                } else {
                    Object::Status(o).to_json()
                }
            }
            ReadEvent::BadRecord { t_us, error } => {
                tracing::warn!("t={:.6}s: bad tag record: {error}", t_us as f64 * 1e-6);
                return;
            }
            _ => return,
        };
        if let Err(e) = writeln!(out, "{line}") {
            write_failed = Some(e);
        }
    };
    let result = replay::replay(
        &mut reader,
        replay::ReplayOptions {
            realtime: cli.realtime,
        },
        &mut sink,
    );
    let flushed = out.flush();
    let summary = match result {
        Ok(s) => s,
        Err(e) => {
            eprintln!("m6e-track: {}: {e}", path.display());
            return ExitCode::from(EXIT_RUNTIME);
        }
    };
    eprintln!("{}", summary.line());
    if let Some(e) = write_failed.or(flushed.err()) {
        if e.kind() != std::io::ErrorKind::BrokenPipe {
            eprintln!("m6e-track: writing stdout: {e}");
            return ExitCode::from(EXIT_RUNTIME);
        }
    }
    ExitCode::SUCCESS
}

/// `--check-config`: load the configuration as a run would, validate it, and exit 0 (valid) or 2 (invalid, the error with file:line).
fn check_config(cli: &Cli) -> ExitCode {
    // With --replay and no --config, the capture header's [config] is the configuration: pass
    // `Some((capture name, header text))` here once the capture reader is wired.
    let capture: Option<(&str, &str)> = None;
    let loaded = match m6e_track::config::load(cli.config.as_deref(), capture) {
        Ok(l) => l,
        Err(e) => {
            eprintln!("{e}");
            return ExitCode::from(EXIT_USAGE);
        }
    };
    if let Some(w) = &loaded.warning {
        eprintln!("m6e-track: {w}");
    }
    if cli.replay.is_none() {
        if let Err(e) = loaded.config.validate_for_live(&loaded.source.to_string()) {
            eprintln!("{e}");
            return ExitCode::from(EXIT_USAGE);
        }
    }
    println!("{}: configuration is valid", loaded.source);
    ExitCode::SUCCESS
}

//! `m6e-track fake-reader`: the project's gpsfake. A simulated M6e ([`FakeModule`]) on a
//! pseudo-terminal ([`FakePty`]), playing one of the simulator's scenarios for ever (the
//! probes go back and forth along their trajectories), streaming every tag of the scenario
//! (probes, targets, strays: by default the EPCs of the shipped configurations' pairs) once a
//! host starts it, and answering commands as the module it claims to be would.
//!
//! The pty's path is the first line of stdout; `--link PATH` puts a symlink to it there (as
//! udev's `/dev/m6e`). It runs until SIGINT or SIGTERM, then removes the link.

use std::io::Write;
use std::path::PathBuf;
use std::time::Duration;

use clap::{Args, ValueEnum};

use super::fake_field::{FakeSignal, FakeTag};
use super::fake_module::{FakeModel, FakeModule, FakeOptions, FakeStart};
use super::fake_pty::FakePty;
use super::scenario::{Scenario, SCENARIOS};

/// The module the fake claims to be.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum ModuleArg {
    /// ThingMagic M6e: model 0x18, 4 antenna ports, 31.5 dBm, reports phase.
    M6e,
    /// ThingMagic M6e Nano: model 0x30, 1 port, 27 dBm, phase always 0.
    Nano,
}

/// What the module is doing when the fake starts.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum StartArg {
    /// Application firmware running, nothing configured.
    Idle,
    /// In its bootloader: a host must boot the application first.
    Bootloader,
    /// Left streaming by an earlier host: a host must stop it first.
    Streaming,
}

/// Mean RSSI of a target tag, dBm: weaker than its probe (which sits close to the antenna; the
/// model keeps it above -64 dBm over the scenarios' distances), as `tags --toml` expects.
const TARGET_RSSI_DBM: f64 = -66.0;
/// Mean RSSI of a stray tag somewhere in the room, dBm.
const STRAY_RSSI_DBM: f64 = -70.0;

/// Simulates an M6e reader on a pseudo-terminal, to try the daemon without hardware: prints
/// the pty's path as its first line, then serves it until stopped (Ctrl-C or SIGTERM).
#[derive(Debug, Clone, Args)]
#[command(after_help = after_help())]
pub struct FakeReaderArgs {
    /// The scenario the probes move along, back and forth for ever (see below).
    #[arg(long, value_name = "NAME", default_value = "back-and-forth")]
    pub scenario: String,

    /// Seed of the read noise (ChaCha8).
    #[arg(long, value_name = "N", default_value_t = 1)]
    pub seed: u64,

    /// The module to be.
    #[arg(long, value_enum, default_value = "m6e")]
    pub module: ModuleArg,

    /// Also make a symlink to the pty at PATH (replaced if it is a symlink already), removed
    /// on exit. Point the daemon's --port at it.
    #[arg(long, value_name = "PATH")]
    pub link: Option<PathBuf>,

    /// Reads per second of each probe tag while streaming (default: the scenario's).
    #[arg(long, value_name = "R")]
    pub rate: Option<f64>,

    /// Standard deviation of the phase noise, degrees (default: the scenario's).
    #[arg(long, value_name = "X")]
    pub phase_noise_deg: Option<f64>,

    /// The module's baud rate at power-up; a host at another rate reads garbage until it
    /// finds this one.
    #[arg(long, value_name = "BAUD", default_value_t = 115_200)]
    pub baud: u32,

    /// The module's state when the fake starts.
    #[arg(long, value_enum, default_value = "idle")]
    pub start: StartArg,
}

fn after_help() -> String {
    let mut s = String::from("Scenarios:\n");
    for (name, what) in SCENARIOS {
        s.push_str(&format!("  {name:<15} {what}\n"));
    }
    s.push_str(
        "\nTry it live (three terminals):\n  \
         m6e-track fake-reader --link ./m6e\n  \
         m6e-track --config config/m6e-track.toml --port ./m6e --socket ./m6e.sock\n  \
         socat - UNIX-CONNECT:./m6e.sock     (or: nc -U ./m6e.sock)\n",
    );
    s
}

impl FakeReaderArgs {
    /// The fake module's options from the scenario and the flags.
    pub fn options(&self) -> Result<FakeOptions, String> {
        let scenario = Scenario::named(&self.scenario).map_err(|e| e.to_string())?;
        if let Some(r) = self.rate {
            if !(r.is_finite() && r > 0.0) {
                return Err(format!("--rate must be a number > 0, got {r}"));
            }
        }
        if let Some(x) = self.phase_noise_deg {
            if !(x.is_finite() && x >= 0.0) {
                return Err(format!("--phase-noise-deg must be a number >= 0, got {x}"));
            }
        }
        if !crate::config::BAUD_RATES.contains(&self.baud) {
            return Err(format!(
                "--baud {} is not a Mercury baud rate ({:?})",
                self.baud,
                crate::config::BAUD_RATES
            ));
        }
        Ok(options_for(&scenario, self))
    }

    /// Runs the fake until SIGINT or SIGTERM; the exit code.
    pub fn run(&self) -> u8 {
        let opts = match self.options() {
            Ok(o) => o,
            Err(e) => {
                crate::say!("m6e-track fake-reader: {e}");
                return 2;
            }
        };
        let runtime = match tokio::runtime::Builder::new_current_thread()
            .enable_all()
            .build()
        {
            Ok(r) => r,
            Err(e) => {
                crate::say!("m6e-track fake-reader: cannot start the runtime: {e}");
                return 1;
            }
        };
        runtime.block_on(self.serve(opts))
    }

    async fn serve(&self, opts: FakeOptions) -> u8 {
        use tokio::signal::unix::{signal, SignalKind};
        let (Ok(mut term), Ok(mut int)) = (
            signal(SignalKind::terminate()),
            signal(SignalKind::interrupt()),
        ) else {
            crate::say!("m6e-track fake-reader: cannot watch SIGTERM and SIGINT");
            return 1;
        };
        let tags = std::iter::once(opts.probe_epc.to_hex())
            .chain(opts.others.iter().map(|t| t.epc.to_hex()))
            .collect::<Vec<_>>();
        // Without --link the pty is still behind a link of ours, in a directory removed at
        // exit (FakePty always plugs in at a path, as udev does).
        let own_dir = match &self.link {
            Some(_) => None,
            None => match tempfile_dir() {
                Ok(d) => Some(d),
                Err(e) => {
                    crate::say!("m6e-track fake-reader: {e}");
                    return 1;
                }
            },
        };
        let link = self
            .link
            .clone()
            .unwrap_or_else(|| own_dir.as_ref().expect("made above").join("m6e"));
        if let Ok(meta) = std::fs::symlink_metadata(&link) {
            if !meta.file_type().is_symlink() {
                crate::say!(
                    "m6e-track fake-reader: --link {}: exists and is not a symlink; not replacing it",
                    link.display()
                );
                return 2;
            }
        }
        let mut pty = FakePty::new(FakeModule::new(opts.clone()), &link, true);
        if let Err(e) = pty.plug() {
            crate::say!(
                "m6e-track fake-reader: cannot make a pty at {}: {e}",
                link.display()
            );
            return 1;
        }
        let path = pty.slave_path().unwrap_or_default().to_string();
        // The first line of stdout, for scripts: the pty's path.
        let mut out = std::io::stdout();
        let _ = writeln!(out, "{path}");
        let _ = out.flush();
        crate::say!(
            "m6e-track fake-reader: a fake {} (firmware {}, serial {}) on {path}{}, at {} baud, \
             {}; scenario {}, seed {}; tags {}. Stop with Ctrl-C.",
            opts.model.version().model().name(),
            opts.model.version().firmware_string(),
            opts.serial_number,
            self.link
                .as_ref()
                .map(|l| format!(" (link {})", l.display()))
                .unwrap_or_default(),
            opts.baud,
            match opts.start {
                FakeStart::Idle => "idle",
                FakeStart::Bootloader => "in its bootloader",
                FakeStart::Streaming => "already streaming",
            },
            self.scenario,
            self.seed,
            tags.join(", "),
        );
        tokio::select! {
            _ = term.recv() => {}
            _ = int.recv() => {}
        }
        let log = pty.log();
        pty.unplug().await;
        if let Some(d) = own_dir {
            let _ = std::fs::remove_dir_all(d);
        }
        let log = log.lock().expect("fake log").clone();
        crate::say!(
            "m6e-track fake-reader: stopped; {} connections, {} commands ({} bad CRC, {} at a \
             wrong baud rate, {} while streaming), {} starts, {} stops, {} tag frames sent",
            log.serves,
            log.commands.len(),
            log.crc_errors,
            log.garbled_writes,
            log.wrapped_commands,
            log.start_acks,
            log.stop_acks,
            log.tag_frames_written,
        );
        0
    }
}

/// A fresh private directory for the pty's link.
fn tempfile_dir() -> Result<PathBuf, String> {
    let base = std::env::var_os("XDG_RUNTIME_DIR")
        .map(PathBuf::from)
        .unwrap_or_else(std::env::temp_dir);
    let dir = base.join(format!("m6e-fake-{}", std::process::id()));
    std::fs::create_dir_all(&dir).map_err(|e| format!("{}: {e}", dir.display()))?;
    Ok(dir)
}

/// The fake module for `scenario`: its first pair's probe is the module's own probe, every
/// other tag (targets, other probes, strays) shares the read slots at its scenario rate.
pub fn options_for(scenario: &Scenario, args: &FakeReaderArgs) -> FakeOptions {
    let first = &scenario.pairs[0];
    let mut o = FakeOptions::stationary(first.probe_epc, 0.1);
    o.model = match args.module {
        ModuleArg::M6e => FakeModel::M6e,
        ModuleArg::Nano => FakeModel::Nano,
    };
    o.baud = args.baud;
    o.start = match args.start {
        StartArg::Idle => FakeStart::Idle,
        StartArg::Bootloader => FakeStart::Bootloader,
        StartArg::Streaming => FakeStart::Streaming,
    };
    o.seed = args.seed;
    o.trajectory = first.trajectory.clone();
    o.model_params = first.model.clone();
    o.reads_per_s = args.rate.unwrap_or(first.probe_rate_hz);
    o.sigma_rssi_db = scenario.noise.sigma_rssi_db;
    o.sigma_phase_deg = args
        .phase_noise_deg
        .unwrap_or(scenario.noise.sigma_phase_deg);
    o.dwell = Some(Duration::from_millis(u64::from(
        scenario.reader.hop_dwell_ms,
    )));
    o.ping_pong = true;
    o.garbage_at_wrong_baud = true;
    for (i, p) in scenario.pairs.iter().enumerate() {
        if i > 0 {
            o.others.push(FakeTag {
                epc: p.probe_epc,
                antenna: p.antenna,
                reads_per_s: args.rate.unwrap_or(p.probe_rate_hz),
                signal: FakeSignal::Probe {
                    trajectory: p.trajectory.clone(),
                    model: p.model.clone(),
                },
            });
        }
        if let (Some(epc), true) = (p.target_epc, p.target_rate_hz > 0.0) {
            o.others.push(FakeTag {
                epc,
                antenna: p.antenna,
                reads_per_s: p.target_rate_hz,
                signal: FakeSignal::Steady {
                    rssi_dbm: TARGET_RSSI_DBM,
                },
            });
        }
    }
    for (i, s) in scenario.strays.iter().enumerate() {
        o.others.push(FakeTag {
            epc: s.epc,
            antenna: s.antenna,
            reads_per_s: s.rate_hz,
            signal: FakeSignal::Steady {
                rssi_dbm: STRAY_RSSI_DBM - 3.0 * i as f64,
            },
        });
    }
    o
}

#[cfg(test)]
mod tests {
    use super::*;
    use clap::Parser;

    #[derive(Parser)]
    struct Cli {
        #[command(flatten)]
        args: FakeReaderArgs,
    }

    fn args(line: &[&str]) -> FakeReaderArgs {
        Cli::parse_from(std::iter::once("fake").chain(line.iter().copied())).args
    }

    #[test]
    fn every_tag_of_the_scenario_is_in_the_field() {
        let o = args(&["--scenario", "two-pairs", "--rate", "40"])
            .options()
            .unwrap();
        let epcs: Vec<String> = o.others.iter().map(|t| t.epc.to_hex()).collect();
        assert_eq!(o.probe_epc.to_hex(), super::super::scenario::PROBE_EPC);
        assert_eq!(
            epcs,
            [
                super::super::scenario::TARGET_EPC,
                super::super::scenario::PROBE2_EPC,
                super::super::scenario::TARGET2_EPC,
                super::super::scenario::STRAY_EPCS[0],
            ]
        );
        assert_eq!(o.reads_per_s, 40.0);
        assert_eq!(o.others[1].reads_per_s, 40.0);
        assert_eq!(o.others[1].antenna, 2);
        assert_eq!(o.dwell, Some(Duration::from_millis(200)));
    }

    #[test]
    fn bad_flags_are_refused_with_what_was_given() {
        let e = args(&["--scenario", "nope"]).options().unwrap_err();
        assert!(e.contains("unknown scenario 'nope'"), "{e}");
        let e = args(&["--rate=-1"]).options().unwrap_err();
        assert_eq!(e, "--rate must be a number > 0, got -1");
        let e = args(&["--baud", "1234"]).options().unwrap_err();
        assert!(
            e.starts_with("--baud 1234 is not a Mercury baud rate"),
            "{e}"
        );
    }
}

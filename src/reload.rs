//! SIGHUP in the live daemon: the configuration is read and validated again. The `[[pair]]`
//! tables take effect at once (an unchanged pair keeps its filter state,
//! [`crate::track::Tracker::reconfigure`]), and so does `[log]`; a change to `[serial]`,
//! `[reader]` or `[output]` is logged as needing a restart and not applied; a configuration
//! that is refused is logged with its errors and the running one is kept. While `--record`
//! runs, a reload that changes the pairs continues the recording in a new part
//! ([`part_path`]), whose header holds the configuration it ran with.

use std::path::{Path, PathBuf};
use std::sync::Arc;

use tokio::sync::watch;

use crate::config::{self, Config};
use crate::pipeline::Pipeline;
use crate::reader::{Clock, NextRecording, Recorder};
use crate::track::{PairSpec, Tracker};

/// What differs between the running configuration and a new one.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct Changes {
    /// Sections that changed and are applied only by a restart.
    pub need_restart: Vec<&'static str>,
    pub log: bool,
    pub pairs: bool,
}

/// Compares the sections of `old` and `new`.
pub fn compare(old: &Config, new: &Config) -> Changes {
    let mut need_restart = Vec::new();
    if old.serial != new.serial {
        need_restart.push("[serial]");
    }
    if old.reader != new.reader {
        need_restart.push("[reader]");
    }
    if old.output != new.output {
        need_restart.push("[output]");
    }
    Changes {
        need_restart,
        log: old.log != new.log,
        pairs: old.pairs != new.pairs,
    }
}

/// The configuration a reload leaves running: `running` with the new pairs and log level.
pub fn applied(running: &Config, new: &Config) -> Config {
    Config {
        pairs: new.pairs.clone(),
        log: new.log.clone(),
        ..running.clone()
    }
}

/// Part `n` (1, 2, ...) of the recording `base`: `run.bin` goes on in `run.1.bin`, `run.2.bin`;
/// a name without an extension gets `.1`, `.2`.
pub fn part_path(base: &Path, n: u32) -> PathBuf {
    match (base.file_stem(), base.extension()) {
        (Some(stem), Some(ext)) => base.with_file_name(format!(
            "{}.{n}.{}",
            stem.to_string_lossy(),
            ext.to_string_lossy()
        )),
        _ => {
            let mut s = base.as_os_str().to_owned();
            s.push(format!(".{n}"));
            PathBuf::from(s)
        }
    }
}

/// Where a `--record` goes on after a reload that changed the pairs.
#[derive(Debug)]
pub struct Parts {
    /// The `--record` path: part `n` is [`part_path`]`(base, n)`.
    pub base: PathBuf,
    /// `--force`.
    pub overwrite: bool,
    /// The running tap's hand-over ([`crate::reader::Tap::next_recording`]).
    pub next: NextRecording,
    /// The header's `source` and `baud`, as in the first part.
    pub source: String,
    pub baud: u32,
    /// Parts begun after the first.
    pub written: u32,
}

/// Applies the pairs of `new` to the running pipeline (unchanged pairs keep their state) and,
/// when they changed and a recording runs, continues it in its next part, whose header holds
/// `new` and whose time starts now. Everything is logged; a refusal leaves the pairs as they
/// were.
pub fn apply_pairs(
    pipeline: &mut Pipeline,
    new: &Config,
    parts: Option<&mut Parts>,
    clock: &Clock,
) {
    let specs = new.pairs.iter().map(PairSpec::from_config).collect();
    let done = match pipeline.tracker_mut().reconfigure(specs) {
        Ok(done) => done,
        Err(e) => {
            tracing::error!("SIGHUP: pairs refused: {e}; the running ones are kept");
            return;
        }
    };
    tracing::info!(
        "SIGHUP: pairs added {:?}, removed {:?}, changed (started afresh) {:?}, kept {:?}",
        done.added,
        done.removed,
        done.changed,
        done.kept
    );
    let Some(parts) = parts.filter(|_| done.any()) else {
        return;
    };
    let path = part_path(&parts.base, parts.written + 1);
    let t0_us = clock.now_us();
    match Recorder::create_part(
        &path,
        parts.overwrite,
        clock,
        &parts.source,
        parts.baud,
        new,
        t0_us,
    ) {
        Ok(r) => {
            parts.written += 1;
            parts.next.switch_to(r);
            tracing::info!("recording continues in {}", path.display());
        }
        Err(e) => tracing::error!(
            "--record {}: {e}; the recording goes on in the previous part",
            path.display()
        ),
    }
}

/// Loads and validates the configuration as the daemon's start does, or says why not.
fn load(config_flag: Option<&Path>) -> Result<(Config, String), String> {
    let loaded = config::load(config_flag, None).map_err(|e| e.to_string())?;
    let source = loaded.source.to_string();
    loaded
        .config
        .validate_for_live(&source)
        .map_err(|e| e.to_string())?;
    Tracker::from_config(&loaded.config).map_err(|e| format!("{source}: {e}"))?;
    Ok((loaded.config, source))
}

/// Watches SIGHUP from the moment it is called (its default action would kill the daemon).
/// The future runs for the life of the daemon: on each SIGHUP it reloads the configuration,
/// applies `[log]`, logs what needs a restart, and sends a configuration whose pairs changed
/// to `pairs` (the live loop applies them, [`crate::daemon::run_live`]).
pub fn on_sighup(
    config_flag: Option<PathBuf>,
    running: Config,
    pairs: watch::Sender<Option<Arc<Config>>>,
) -> impl std::future::Future<Output = ()> {
    use tokio::signal::unix::{signal, SignalKind};
    let hangup = signal(SignalKind::hangup());
    async move {
        let mut hangup = match hangup {
            Ok(h) => h,
            Err(e) => {
                tracing::warn!("cannot watch SIGHUP (no reload): {e}");
                return std::future::pending().await;
            }
        };
        let mut running = running;
        while hangup.recv().await.is_some() {
            let (new, source) = match load(config_flag.as_deref()) {
                Ok(c) => c,
                Err(e) => {
                    for line in e.lines() {
                        tracing::error!("SIGHUP: {line}");
                    }
                    tracing::error!("SIGHUP: configuration refused; the running one is kept");
                    continue;
                }
            };
            let changes = compare(&running, &new);
            if !changes.need_restart.is_empty() {
                tracing::warn!(
                    "SIGHUP: {} changed in {source}: not applied, needs a restart",
                    changes.need_restart.join(", ")
                );
            }
            if changes.log {
                crate::logging::apply_level(new.log.level);
                tracing::info!("SIGHUP: log level {}", new.log.level.as_str());
            }
            if changes.pairs {
                running = applied(&running, &new);
                let _ = pairs.send(Some(Arc::new(running.clone())));
            } else {
                running = applied(&running, &new);
                tracing::info!("SIGHUP: {source} reloaded; the pairs are unchanged");
            }
        }
        std::future::pending().await
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parts_are_numbered_before_the_extension() {
        assert_eq!(
            part_path(Path::new("/var/x/run.bin"), 1),
            Path::new("/var/x/run.1.bin")
        );
        assert_eq!(part_path(Path::new("run"), 2), Path::new("run.2"));
    }

    #[test]
    fn sections_that_need_a_restart_are_told_apart() {
        let old = Config::default();
        let mut new = old.clone();
        new.reader.power_dbm = 20.0;
        new.log.level = config::LogLevel::Debug;
        let c = compare(&old, &new);
        assert_eq!(c.need_restart, vec!["[reader]"]);
        assert!(c.log && !c.pairs);
        let a = applied(&old, &new);
        assert_eq!(a.reader, old.reader, "not applied");
        assert_eq!(a.log, new.log);
    }
}

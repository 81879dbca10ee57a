//! Where the configuration comes from (docs/interfaces.md "Command line", `--config`): `--config FILE`,
//! else the capture header's `[config]` table (replay), else the system file if present, else
//! built-in defaults. Every source is validated the same way; an invalid one is an error (exit 2).

use std::fmt;
use std::path::{Path, PathBuf};

use serde::Deserialize;

use super::error::ConfigError;
use super::locate::Seg;
use super::{validate, Config};

/// The system-wide configuration file.
pub const SYSTEM_PATH: &str = "/etc/m6e-track/m6e-track.toml";

/// Where a loaded configuration came from.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Source {
    /// `--config FILE`.
    File(PathBuf),
    /// The `[config]` table of this capture's header.
    CaptureHeader(String),
    /// The system file ([`SYSTEM_PATH`]).
    System(PathBuf),
    /// Built-in defaults.
    Defaults,
}

impl fmt::Display for Source {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Source::File(p) | Source::System(p) => write!(f, "{}", p.display()),
            Source::CaptureHeader(name) => write!(f, "{name} (capture header [config])"),
            Source::Defaults => write!(f, "built-in defaults"),
        }
    }
}

/// A validated configuration and where it came from.
#[derive(Debug, Clone, PartialEq)]
pub struct Loaded {
    pub config: Config,
    pub source: Source,
    /// Something the user should know that did not stop loading (a capture header that is not
    /// TOML is reported and ignored, docs/interfaces.md "Capture file format").
    pub warning: Option<String>,
}

/// Parse + validate; `prefix` is where the configuration sits inside `text` (for lines).
pub(crate) fn parse_text(text: &str, origin: &str, prefix: &[Seg]) -> Result<Config, ConfigError> {
    let table: toml::Table = toml::from_str(text).map_err(|e| de_error(origin, text, &e))?;
    if let Some(e) = too_many_pairs(&table, origin, text, prefix) {
        return Err(e);
    }
    drop(table);
    // Parsed again as the types: its errors carry the spans (lines) the table lost.
    let config: Config = toml::from_str(text).map_err(|e| de_error(origin, text, &e))?;
    checked(config, origin, Some(text), prefix, Removed::Refuse)
}

/// What a configuration that sets a removed key gets.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Removed {
    /// A configuration file: refused, the key named with its line.
    Refuse,
    /// A capture header: a warning, and the key ignored (every recording still replays).
    Warn,
}

/// More `[[pair]]` tables than [`super::MAX_PAIRS`], refused before they are made into pairs
/// (each costs far more as a `PairConfig` than as text).
fn too_many_pairs(
    table: &toml::Table,
    origin: &str,
    text: &str,
    prefix: &[Seg],
) -> Option<ConfigError> {
    let n = table.get("pair")?.as_array()?.len();
    (n > super::MAX_PAIRS).then(|| {
        ConfigError::from_problems(
            origin,
            vec![(
                vec![Seg::Key("pair"), Seg::Index(super::MAX_PAIRS)],
                format!(
                    "at most {} pairs, got {n}; the pairs past the limit are not checked",
                    super::MAX_PAIRS
                ),
            )],
            Some(text),
            prefix,
        )
    })
}

fn de_error(origin: &str, text: &str, e: &toml::de::Error) -> ConfigError {
    // toml puts "expected ..." on a second line: keep one line per problem.
    let message = e.message().trim().replace('\n', "; ");
    ConfigError::at_span(origin, text, e.span(), message)
}

fn checked(
    mut config: Config,
    origin: &str,
    text: Option<&str>,
    prefix: &[Seg],
    removed: Removed,
) -> Result<Config, ConfigError> {
    let mut problems = validate::validate(&config);
    match removed {
        Removed::Refuse => problems.extend(validate::removed_keys(&config)),
        Removed::Warn => {
            for (key, instead) in config.serial.removed_keys() {
                tracing::warn!("{origin}: serial.{key} is ignored: {instead}");
            }
            config.serial.clear_removed_keys();
        }
    }
    if problems.is_empty() {
        Ok(config)
    } else {
        Err(ConfigError::from_problems(origin, problems, text, prefix))
    }
}

/// What a capture header says about the configuration.
// Made once per run: the size of the largest variant does not matter.
#[allow(clippy::large_enum_variant)]
#[derive(Debug, Clone, PartialEq)]
pub enum HeaderConfig {
    /// The header has no `[config]` table.
    Absent,
    /// The header is not TOML: report it, use the next source.
    NotToml(String),
    Found(Config),
}

impl Config {
    /// The `[config]` table of a capture header given as text (lines are the header's lines).
    /// `capture` names the capture in errors. An invalid `[config]` is an error; a header that is
    /// not TOML at all is [`HeaderConfig::NotToml`].
    pub fn from_capture_header(header: &str, capture: &str) -> Result<HeaderConfig, ConfigError> {
        let table: toml::Table = match toml::from_str(header) {
            Ok(t) => t,
            Err(e) => return Ok(HeaderConfig::NotToml(e.message().trim().to_string())),
        };
        let Some(config) = table.get("config") else {
            return Ok(HeaderConfig::Absent);
        };
        let origin = format!("{capture} (capture header)");
        let prefix = [Seg::Key("config")];
        if let Some(e) = config
            .as_table()
            .and_then(|c| too_many_pairs(c, &origin, header, &prefix))
        {
            return Err(e);
        }
        #[derive(Deserialize)]
        struct Header {
            config: Config,
        }
        drop(table);
        let parsed: Header = toml::from_str(header).map_err(|e| de_error(&origin, header, &e))?;
        checked(parsed.config, &origin, Some(header), &prefix, Removed::Warn)
            .map(HeaderConfig::Found)
    }

    /// The `[config]` table of an already parsed capture header (no line numbers available).
    pub fn from_capture_table(
        header: &toml::Table,
        capture: &str,
    ) -> Result<HeaderConfig, ConfigError> {
        let Some(value) = header.get("config") else {
            return Ok(HeaderConfig::Absent);
        };
        let origin = format!("{capture} (capture header)");
        let config = Config::deserialize(value.clone()).map_err(|e| {
            ConfigError::single(&origin, None, format!("[config]: {}", e.message().trim()))
        })?;
        checked(config, &origin, None, &[], Removed::Warn).map(HeaderConfig::Found)
    }
}

/// The loading order of docs/interfaces.md, with the system file at [`SYSTEM_PATH`].
/// `capture` is `(name, header text)` when replaying.
pub fn load(
    config_flag: Option<&Path>,
    capture: Option<(&str, &str)>,
) -> Result<Loaded, ConfigError> {
    load_from(config_flag, capture, Path::new(SYSTEM_PATH))
}

/// [`load`] with the system file's path given (for tests).
pub fn load_from(
    config_flag: Option<&Path>,
    capture: Option<(&str, &str)>,
    system_path: &Path,
) -> Result<Loaded, ConfigError> {
    if let Some(path) = config_flag {
        return Ok(Loaded {
            config: Config::from_file(path)?,
            source: Source::File(path.to_path_buf()),
            warning: None,
        });
    }
    let mut warning = None;
    if let Some((name, header)) = capture {
        match Config::from_capture_header(header, name)? {
            HeaderConfig::Found(config) => {
                return Ok(Loaded {
                    config,
                    source: Source::CaptureHeader(name.to_string()),
                    warning: None,
                })
            }
            HeaderConfig::NotToml(why) => {
                warning = Some(format!(
                    "{name}: the capture header is not TOML, ignored: {why}"
                ))
            }
            HeaderConfig::Absent => {}
        }
    }
    if system_path.exists() {
        return Ok(Loaded {
            config: Config::from_file(system_path)?,
            source: Source::System(system_path.to_path_buf()),
            warning,
        });
    }
    Ok(Loaded {
        config: Config::default(),
        source: Source::Defaults,
        warning,
    })
}

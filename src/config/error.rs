//! Configuration errors: the file, the line, the key and what was expected.

use std::fmt;

use super::locate::{self, Seg};

/// One thing wrong with a configuration.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Problem {
    /// 1-based line in the configuration text, when the text is known.
    pub line: Option<usize>,
    /// 1-based column (characters) in that line.
    pub column: Option<usize>,
    /// Dotted key path, e.g. `pair[1].filter.d_min_m` (pairs counted from 0).
    pub key: Option<String>,
    /// What is wrong and what was expected.
    pub message: String,
}

/// A configuration that was refused: every problem found, in order of appearance.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ConfigError {
    /// The file (or capture header) the configuration came from.
    pub origin: String,
    pub problems: Vec<Problem>,
}

impl std::error::Error for ConfigError {}

impl fmt::Display for ConfigError {
    /// One line per problem: `FILE:LINE:COLUMN: KEY: MESSAGE`.
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        for (i, p) in self.problems.iter().enumerate() {
            if i > 0 {
                writeln!(f)?;
            }
            write!(f, "{}", self.origin)?;
            if let Some(line) = p.line {
                write!(f, ":{line}")?;
                if let Some(col) = p.column {
                    write!(f, ":{col}")?;
                }
            }
            write!(f, ": ")?;
            if let Some(key) = &p.key {
                write!(f, "{key}: ")?;
            }
            write!(f, "{}", p.message)?;
        }
        Ok(())
    }
}

impl ConfigError {
    pub(crate) fn single(origin: &str, line: Option<usize>, message: String) -> ConfigError {
        ConfigError {
            origin: origin.to_string(),
            problems: vec![Problem {
                line,
                column: None,
                key: None,
                message,
            }],
        }
    }

    /// A problem at a byte span of `text` (a TOML syntax or type error).
    pub(crate) fn at_span(
        origin: &str,
        text: &str,
        span: Option<std::ops::Range<usize>>,
        message: String,
    ) -> ConfigError {
        let (line, column) = match span {
            Some(s) => {
                let (l, c) = locate::line_col(text, s.start);
                (Some(l), Some(c))
            }
            None => (None, None),
        };
        ConfigError {
            origin: origin.to_string(),
            problems: vec![Problem {
                line,
                column,
                key: None,
                message,
            }],
        }
    }

    /// Validation problems, located in `text` (if known) under the key prefix `prefix`
    /// (e.g. `["config"]` for a capture header).
    pub(crate) fn from_problems(
        origin: &str,
        problems: Vec<(Vec<Seg>, String)>,
        text: Option<&str>,
        prefix: &[Seg],
    ) -> ConfigError {
        let doc = text.and_then(|t| toml_edit::ImDocument::parse(t.to_string()).ok());
        let mut out: Vec<Problem> = problems
            .into_iter()
            .map(|(path, message)| {
                let mut full = prefix.to_vec();
                full.extend(path.iter().cloned());
                let pos = match (&doc, text) {
                    (Some(doc), Some(text)) => {
                        locate::find_span(doc, &full).map(|s| locate::line_col(text, s.start))
                    }
                    _ => None,
                };
                Problem {
                    line: pos.map(|p| p.0),
                    column: pos.map(|p| p.1),
                    key: Some(locate::dotted(&path)),
                    message,
                }
            })
            .collect();
        // Problems in the order they appear in the file; those without a line last.
        out.sort_by_key(|p| (p.line.is_none(), p.line, p.column));
        ConfigError {
            origin: origin.to_string(),
            problems: out,
        }
    }

    /// The line of the first problem, if known.
    pub fn line(&self) -> Option<usize> {
        self.problems.first().and_then(|p| p.line)
    }
}

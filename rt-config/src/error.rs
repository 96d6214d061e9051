//! Configuration errors: which file, which key, why.

use std::fmt;
use std::io;
use std::path::PathBuf;

/// Position in a configuration text, 1-based.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Location {
    /// Line, counting from 1.
    pub line: usize,
    /// Column in characters, counting from 1.
    pub column: usize,
}

impl Location {
    /// The location of byte offset `offset` in `text` (clamped to the text).
    pub fn of_offset(text: &str, offset: usize) -> Self {
        let mut offset = offset.min(text.len());
        while !text.is_char_boundary(offset) {
            offset -= 1;
        }
        let before = &text[..offset];
        let line = before.matches('\n').count() + 1;
        let line_start = before.rfind('\n').map_or(0, |i| i + 1);
        let column = before[line_start..].chars().count() + 1;
        Location { line, column }
    }
}

impl fmt::Display for Location {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}:{}", self.line, self.column)
    }
}

/// One invalid value.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Issue {
    /// Key path, e.g. `robot.legs[2].joints[4].min_deg`.
    pub key: String,
    /// Why the value is invalid.
    pub reason: String,
    /// Where the key is in the file, when the file states it (`None`: the value came from the
    /// built-in defaults or is a relation between several keys).
    pub location: Option<Location>,
}

impl fmt::Display for Issue {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self.location {
            Some(loc) => write!(f, "{loc}: {}: {}", self.key, self.reason),
            None => write!(f, "{}: {}", self.key, self.reason),
        }
    }
}

/// Why a configuration could not be loaded.
#[derive(Debug)]
#[non_exhaustive]
pub enum ConfigError {
    /// The file could not be read.
    Io {
        /// The file.
        path: PathBuf,
        /// Where the path came from (`--config`, `$HEXAPOD_CONFIG`, ...).
        context: &'static str,
        /// The OS error.
        source: io::Error,
    },
    /// The text is not valid TOML, or does not fit the schema (unknown key, wrong type,
    /// missing key, wrong array length).
    Parse {
        /// File name or other origin of the text.
        origin: String,
        /// Key path of the offending value, when known.
        key: Option<String>,
        /// Where in the text, when known.
        location: Option<Location>,
        /// The parser's message.
        message: String,
    },
    /// The text parsed, but values are out of range or inconsistent.
    Invalid {
        /// File name or other origin of the text.
        origin: String,
        /// Every problem found (at least one).
        issues: Vec<Issue>,
    },
}

impl ConfigError {
    /// The file or origin the error is about.
    pub fn origin(&self) -> String {
        match self {
            ConfigError::Io { path, .. } => path.display().to_string(),
            ConfigError::Parse { origin, .. } | ConfigError::Invalid { origin, .. } => {
                origin.clone()
            }
        }
    }

    /// The validation issues (empty for I/O and parse errors).
    pub fn issues(&self) -> &[Issue] {
        match self {
            ConfigError::Invalid { issues, .. } => issues,
            _ => &[],
        }
    }

    /// The key paths the error names.
    pub fn keys(&self) -> Vec<&str> {
        match self {
            ConfigError::Io { .. } => Vec::new(),
            ConfigError::Parse { key, .. } => key.iter().map(String::as_str).collect(),
            ConfigError::Invalid { issues, .. } => issues.iter().map(|i| i.key.as_str()).collect(),
        }
    }
}

impl fmt::Display for ConfigError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            ConfigError::Io {
                path,
                context,
                source,
            } => write!(f, "{} ({context}): {source}", path.display()),
            ConfigError::Parse {
                origin,
                key,
                location,
                message,
            } => {
                write!(f, "{origin}")?;
                if let Some(loc) = location {
                    write!(f, ":{loc}")?;
                }
                if let Some(key) = key {
                    write!(f, ": {key}")?;
                }
                write!(f, ": {message}")
            }
            ConfigError::Invalid { origin, issues } => {
                let mut first = true;
                for issue in issues {
                    if !first {
                        writeln!(f)?;
                    }
                    first = false;
                    match issue.location {
                        Some(loc) => write!(f, "{origin}:{loc}: {}: {}", issue.key, issue.reason)?,
                        None => write!(f, "{origin}: {}: {}", issue.key, issue.reason)?,
                    }
                }
                Ok(())
            }
        }
    }
}

impl std::error::Error for ConfigError {
    fn source(&self) -> Option<&(dyn std::error::Error + 'static)> {
        match self {
            ConfigError::Io { source, .. } => Some(source),
            _ => None,
        }
    }
}

//! What the supervisor manages: one [`ProcessSpec`] per entry of the launch manifest.
//!
//! The specs are independent of the configuration file format: `crate::manifest` turns the
//! rt-config launch manifest into them, and tests build them by hand (for example around
//! `sleep` or `sh -c`, with [`Readiness::OnSpawn`] because such programs send no heartbeats).

use std::fmt;
use std::path::PathBuf;
use std::time::Duration;

use crate::policy::RestartPolicy;

/// The executable of a managed process.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Program {
    /// The supervisor's own executable (the `hexapod` binary), resolved once when the
    /// supervisor starts. A rebuilt binary at the same path is what the next start runs,
    /// which is what `hexapod swap teleop` without `--exec` relies on.
    OwnExecutable,
    /// Another executable, for example a new teleop build being hot-swapped in.
    Path(PathBuf),
}

impl fmt::Display for Program {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Program::OwnExecutable => f.write_str("<own executable>"),
            Program::Path(p) => write!(f, "{}", p.display()),
        }
    }
}

/// How the supervisor learns that a started process is ready.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Readiness {
    /// Ready at the first heartbeat with state *ready* (or later) from the process's PID;
    /// afterwards the heartbeats also prove liveness.
    Heartbeat,
    /// Ready as soon as it is spawned; no heartbeats expected, so no liveness check. For
    /// foreign programs that speak no heartbeat protocol.
    OnSpawn,
}

/// One managed process.
#[derive(Debug, Clone, PartialEq)]
pub struct ProcessSpec {
    /// Unique name of the entry (`bus`, `ik`, ...); the handle for `status` and `swap`.
    pub name: String,
    /// Executable to run.
    pub program: Program,
    /// Arguments, e.g. `["proc", "bus"]`.
    pub args: Vec<String>,
    /// Append `--instance NAME` (and `--config FILE` when the supervisor was given a file)
    /// after `args`. True for every hexapod process; false for foreign programs.
    pub hexapod_args: bool,
    /// When an exited instance is started again.
    pub restart: RestartPolicy,
    /// Longest wait from spawn to ready.
    pub ready_timeout: Duration,
    /// How readiness is detected.
    pub readiness: Readiness,
    /// A ready instance whose last heartbeat is older than this counts as hung: it is killed
    /// and restarted. `None` disables the check. Ignored with [`Readiness::OnSpawn`].
    pub liveness_timeout: Option<Duration>,
    /// On stop: SIGTERM, then SIGKILL after this long.
    pub stop_timeout: Duration,
}

impl ProcessSpec {
    /// A spec with the defaults of the built-in manifest: own executable, hexapod arguments,
    /// heartbeat readiness, 5 s ready timeout, 1 s liveness timeout, 2 s stop timeout.
    pub fn new(name: impl Into<String>, args: Vec<String>) -> Self {
        Self {
            name: name.into(),
            program: Program::OwnExecutable,
            args,
            hexapod_args: true,
            restart: RestartPolicy::default(),
            ready_timeout: Duration::from_secs(5),
            readiness: Readiness::Heartbeat,
            liveness_timeout: Some(Duration::from_secs(1)),
            stop_timeout: Duration::from_secs(2),
        }
    }
}

/// A launch manifest that cannot be supervised.
#[derive(Debug, Clone, PartialEq, Eq)]
#[non_exhaustive]
pub enum SpecError {
    /// Two entries share a name.
    DuplicateName(String),
    /// A name is empty or has characters other than ASCII letters, digits, `-` and `_`.
    BadName(String),
    /// An entry has no arguments and runs the own executable (which would start another
    /// supervisor).
    NoArgs(String),
}

impl fmt::Display for SpecError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            SpecError::DuplicateName(n) => write!(f, "launch manifest: process `{n}` listed twice"),
            SpecError::BadName(n) => write!(
                f,
                "launch manifest: process name `{n}` must be 1..=64 ASCII letters, digits, `-` or `_`"
            ),
            SpecError::NoArgs(n) => write!(
                f,
                "launch manifest: process `{n}` runs the hexapod executable without arguments"
            ),
        }
    }
}

impl std::error::Error for SpecError {}

/// Whether `name` is usable as a process or instance name: 1..=64 ASCII letters, digits,
/// `-` or `_` (it appears in file paths and iceoryx2 service names).
pub fn valid_name(name: &str) -> bool {
    (1..=64).contains(&name.len())
        && name
            .bytes()
            .all(|b| b.is_ascii_alphanumeric() || b == b'-' || b == b'_')
}

/// Checks a list of specs for what the supervisor relies on: unique, valid names and an
/// argument list for own-executable entries.
///
/// # Errors
/// The first problem found, as a [`SpecError`].
pub fn validate(specs: &[ProcessSpec]) -> Result<(), SpecError> {
    for (i, s) in specs.iter().enumerate() {
        if !valid_name(&s.name) {
            return Err(SpecError::BadName(s.name.clone()));
        }
        if specs[..i].iter().any(|o| o.name == s.name) {
            return Err(SpecError::DuplicateName(s.name.clone()));
        }
        if s.program == Program::OwnExecutable && s.args.is_empty() {
            return Err(SpecError::NoArgs(s.name.clone()));
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names() {
        assert!(valid_name("servo-sim"));
        assert!(valid_name("test_01"));
        assert!(!valid_name(""));
        assert!(!valid_name("a/b"));
        assert!(!valid_name("a b"));
        assert!(!valid_name(&"x".repeat(65)));
    }

    #[test]
    fn validate_rejects_duplicates_and_empty_args() {
        let a = ProcessSpec::new("a", vec!["proc".into(), "a".into()]);
        assert_eq!(validate(std::slice::from_ref(&a)), Ok(()));
        assert_eq!(
            validate(&[a.clone(), a.clone()]),
            Err(SpecError::DuplicateName("a".into()))
        );
        let empty = ProcessSpec::new("b", vec![]);
        assert_eq!(validate(&[empty]), Err(SpecError::NoArgs("b".into())));
    }
}

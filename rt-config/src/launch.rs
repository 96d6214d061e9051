//! Launch manifest of the supervisor (ARCHITECTURE.md section 10).

use std::path::PathBuf;

use serde::{Deserialize, Serialize};

use crate::rt::RtSettings;

/// The processes the supervisor starts, and how it watches them.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LaunchManifest {
    /// On stop: SIGTERM, then SIGKILL after this long, ms.
    pub stop_timeout_ms: u32,
    /// A process whose heartbeat is older than this counts as hung, ms.
    pub heartbeat_timeout_ms: u32,
    /// The processes; started in ascending `order`, stopped in reverse.
    pub processes: Vec<ProcessEntry>,
}

/// One process of the manifest.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ProcessEntry {
    /// Unique name (`bus`, `ik`, ...); also the key of its `[rt.process.<name>]` settings.
    pub name: String,
    /// Executable; `None` runs the supervisor's own executable.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub command: Option<PathBuf>,
    /// Arguments.
    #[serde(default)]
    pub args: Vec<String>,
    /// Real-time settings: the entry's own `rt` table, else `[rt.process.<name>]`, else
    /// normal scheduling (filled in when the configuration is loaded).
    #[serde(default)]
    pub rt: RtSettings,
    /// What to do when it exits.
    pub restart: RestartPolicy,
    /// Time to wait for its ready report, ms.
    pub ready_timeout_ms: u32,
    /// Start position; lower starts first. Equal orders start in manifest order.
    pub order: u32,
}

/// When to restart an exited process.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum RestartKind {
    /// Restart whenever it exits.
    Always,
    /// Restart when it exits with a failure status or by a signal.
    OnFailure,
    /// Never restart.
    Never,
}

/// Restart policy with exponential back-off.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RestartPolicy {
    /// When to restart.
    pub kind: RestartKind,
    /// Delay before the first restart, ms; doubled for each further one.
    pub backoff_initial_ms: u32,
    /// Longest delay between restarts, ms.
    pub backoff_max_ms: u32,
    /// More restarts than this within a minute: give up and stop the set.
    pub max_restarts_per_minute: u32,
}

impl RestartPolicy {
    /// Back-off before restart number `n` (0 for the first), ms:
    /// `min(backoff_initial_ms · 2^n, backoff_max_ms)`.
    pub fn backoff_ms(&self, n: u32) -> u32 {
        let factor = 1u64 << n.min(31);
        let d = u64::from(self.backoff_initial_ms).saturating_mul(factor);
        d.min(u64::from(self.backoff_max_ms)) as u32
    }
}

impl LaunchManifest {
    /// The entry named `name`.
    pub fn process(&self, name: &str) -> Option<&ProcessEntry> {
        self.processes.iter().find(|p| p.name == name)
    }

    /// The entries in start order (ascending `order`, ties in manifest order).
    pub fn start_order(&self) -> Vec<&ProcessEntry> {
        let mut v: Vec<&ProcessEntry> = self.processes.iter().collect();
        v.sort_by_key(|p| p.order);
        v
    }
}

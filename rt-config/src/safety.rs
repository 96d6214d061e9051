//! Safety limits (ARCHITECTURE.md section 11).

use serde::{Deserialize, Serialize};

/// Watchdogs of the motion chain.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SafetyConfig {
    /// Teleop commands older than this are stale: gait ramps to zero speed, ms.
    pub teleop_watchdog_ms: u32,
    /// Joint targets older than this: the bus holds the last targets, ms.
    pub joint_hold_ms: u32,
    /// Joint targets older than this: the bus turns the motors off, ms.
    pub motors_off_ms: u32,
    /// Turn the motors off after `motors_off_ms` (false: hold forever).
    pub motors_off_enabled: bool,
}

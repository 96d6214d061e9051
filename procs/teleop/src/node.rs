//! The teleop node core: what the teleop process publishes for each accepted line and for its
//! demo path, without a clock, a socket or IPC. The process (`crate::process`) drives it from
//! its TCP server on CLOCK_MONOTONIC; the replay drives it from a teleop log in virtual time.
//!
//! - A client line becomes a `TeleopCommand` ([`CommandLine::to_message`]) whose gait is the
//!   session's: the last gait a line asked for, the configured default before.
//! - With a demo path, whenever no client drives (none yet, or its last command is older than
//!   the watchdog limit), a command of the path is published every [`DEMO_PERIOD_NS`]. The
//!   path is a function of the clock, so two teleop instances overlapping during a hot swap
//!   command the same thing at the same instant.

use shm_types::{Gait, Motion, TeleopCommand};

use crate::demo::DemoPath;
use crate::protocol::CommandLine;

/// Period of the demo path's commands, ns (the remote's 20 ms).
pub const DEMO_PERIOD_NS: u64 = 20_000_000;

/// The teleop node core. See the module documentation.
#[derive(Debug, Clone)]
pub struct TeleopNode {
    gait: Gait,
    watchdog_ns: u64,
    demo: Option<DemoPath>,
    next_demo_ns: u64,
    height: f64,
    max_speed: f64,
    max_yaw_rate: f64,
    last_client: Option<(CommandLine, u64)>,
}

impl TeleopNode {
    /// The node of a configuration, with the demo path `demo` (if any).
    pub fn new(cfg: &rt_config::Config, demo: Option<DemoPath>) -> Self {
        TeleopNode {
            gait: cfg.gait.default_gait,
            watchdog_ns: u64::from(cfg.safety.teleop_watchdog_ms) * 1_000_000,
            demo,
            next_demo_ns: 0,
            height: cfg.robot.standing_height_m,
            max_speed: cfg.gait.max_speed_mps,
            max_yaw_rate: cfg.gait.max_yaw_rate_radps,
            last_client: None,
        }
    }

    /// A client's accepted line, received at `now_ns`: the message to publish (unstamped;
    /// its input time is `now_ns`).
    pub fn on_line(&mut self, now_ns: u64, line: &CommandLine) -> TeleopCommand {
        if let Some(g) = line.gait {
            self.gait = g;
        }
        self.last_client = Some((*line, now_ns));
        line.to_message(self.gait)
    }

    /// The demo path's command due at `now_ns` ([`TeleopNode::next_tick_ns`]), or `None`
    /// when there is no demo or a client drives.
    pub fn on_tick(&mut self, now_ns: u64) -> Option<TeleopCommand> {
        let path = self.demo?;
        if now_ns < self.next_demo_ns {
            return None;
        }
        self.next_demo_ns = now_ns.saturating_add(DEMO_PERIOD_NS);
        if self.client_drives(now_ns) {
            return None;
        }
        let m = path.motion(now_ns as f64 * 1e-9, self.max_speed, self.max_yaw_rate);
        let line = CommandLine {
            seq: 0,
            motion: Motion {
                vx: m.vx,
                vy: m.vy,
                yaw_rate: m.yaw_rate,
                ..Motion::stand(self.height)
            },
            gait: None,
        };
        Some(line.to_message(self.gait))
    }

    /// When [`TeleopNode::on_tick`] is next due, ns (`u64::MAX` without a demo path).
    pub fn next_tick_ns(&self) -> u64 {
        if self.demo.is_some() {
            self.next_demo_ns
        } else {
            u64::MAX
        }
    }

    /// A client's command is fresh at `now_ns` (not older than the watchdog limit).
    pub fn client_drives(&self, now_ns: u64) -> bool {
        self.last_client
            .is_some_and(|(_, t)| now_ns.saturating_sub(t) <= self.watchdog_ns)
    }

    /// The last client line and when it arrived.
    pub fn last_client(&self) -> Option<(CommandLine, u64)> {
        self.last_client
    }

    /// The session's gait.
    pub fn gait(&self) -> Gait {
        self.gait
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn line(gait: Option<Gait>) -> CommandLine {
        CommandLine {
            seq: 1,
            motion: Motion {
                vx: 0.02,
                vy: 0.0,
                yaw_rate: 0.0,
                height: 0.07,
                yaw: 0.0,
                pitch: 0.0,
                roll: 0.0,
            },
            gait,
        }
    }

    #[test]
    fn the_gait_sticks_and_the_demo_yields_to_a_client() {
        let cfg = rt_config::Config::default();
        let mut n = TeleopNode::new(&cfg, Some(DemoPath::Square));
        assert!(n.on_tick(0).is_some());
        assert_eq!(n.next_tick_ns(), DEMO_PERIOD_NS);
        assert!(n.on_tick(DEMO_PERIOD_NS / 2).is_none(), "not due yet");
        let m = n.on_line(30_000_000, &line(Some(Gait::Wave)));
        assert_eq!(m.gait, Gait::Wave.code());
        let m = n.on_line(40_000_000, &line(None));
        assert_eq!(m.gait, Gait::Wave.code(), "the session's gait sticks");
        // The client drives: no demo commands until its last one is stale.
        assert!(n.on_tick(50_000_000).is_none());
        let stale = 40_000_000 + u64::from(cfg.safety.teleop_watchdog_ms) * 1_000_000 + 1;
        assert!(n.on_tick(stale).is_some());
        assert!(TeleopNode::new(&cfg, None).on_tick(0).is_none());
    }
}

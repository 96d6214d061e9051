//! The robot's side of teleop's status lines, from what gait and the bus publish: the applied
//! velocity and gait (`FootTargets`), the bus cycle, its faults and the input-to-wire
//! percentiles of a recent window (`BusStats`).

use std::collections::VecDeque;

use iceoryx2::port::subscriber::Subscriber;
use shm_types::ipc::{self, Ipc};
use shm_types::{BusStats, FootTargets};

use crate::protocol::{CommandLine, Latency, StatusLine};
use crate::server::StatusSource;

/// Status from what gait and bus publish.
pub(crate) struct Status {
    pub(crate) feet: Subscriber<Ipc, FootTargets, ()>,
    pub(crate) bus: Subscriber<Ipc, BusStats, ()>,
    pub(crate) last_feet: Option<FootTargets>,
    pub(crate) last_bus: Option<BusStats>,
    pub(crate) latencies: VecDeque<u32>,
    pub(crate) sorted: Vec<u32>,
    pub(crate) last_command: Option<(CommandLine, u64)>,
    pub(crate) watchdog_ns: u64,
}

/// Latency samples kept for the percentiles (about 5 s of bus cycles).
pub(crate) const LATENCY_WINDOW: usize = 512;

/// The safety rule for a servo that is offline (docs/RELIABILITY.md): while the bus reports
/// one, every command teleop publishes asks for zero walking velocity (body pose and gait
/// kept), so the gait decelerates within its acceleration limit, settles its feet and
/// stands, holding; the client drives again once every servo is back. Returns whether the
/// command was changed.
pub(crate) fn hold_while_servos_offline(
    msg: &mut shm_types::TeleopCommand,
    servos_offline: u8,
) -> bool {
    if servos_offline == 0 {
        return false;
    }
    let m = &mut msg.motion;
    let moving = m.vx != 0.0 || m.vy != 0.0 || m.yaw_rate != 0.0;
    (m.vx, m.vy, m.yaw_rate) = (0.0, 0.0, 0.0);
    moving
}

impl Status {
    /// Servos the bus reports offline (its latest statistics).
    pub(crate) fn servos_offline(&mut self) -> u8 {
        self.drain();
        self.last_bus.map_or(0, |b| b.servos_offline)
    }

    fn drain(&mut self) {
        if let Ok(Some(f)) = ipc::latest(&self.feet) {
            self.last_feet = Some(f);
        }
        // BusStats samples carry the latencies of the inputs that reached the wire in their
        // cycle: read them all, not only the latest.
        for _ in 0..ipc::LATEST_MAX_DRAIN {
            match self.bus.receive() {
                Ok(Some(s)) => {
                    let s = *s.payload();
                    for (_, us) in s.inputs_on_wire() {
                        if self.latencies.len() == LATENCY_WINDOW {
                            self.latencies.pop_front();
                        }
                        self.latencies.push_back(us);
                    }
                    self.last_bus = Some(s);
                }
                _ => break,
            }
        }
    }
}

impl StatusSource for Status {
    fn status(&mut self, now_ns: u64) -> StatusLine {
        self.drain();
        let mut line = StatusLine::default();
        if let Some((c, _)) = self.last_command {
            line.applied = c.motion;
        }
        if let Some(f) = &self.last_feet {
            let v = f.velocity;
            (line.applied.vx, line.applied.vy, line.applied.yaw_rate) = (v.vx, v.vy, v.yaw_rate);
            line.gait = f
                .gait()
                .map(|g| g.name().to_string())
                .unwrap_or_else(|e| e.to_string());
        } else {
            line.faults.push("no foot targets from gait".into());
        }
        match &self.last_bus {
            Some(b) => {
                line.bus_cycle_us = b.cycle_time_last_us;
                if let Ok(state) = b.state() {
                    if state != shm_types::BusState::Running {
                        line.faults.push(format!("bus {state}"));
                    }
                }
                if b.timeouts > 0 {
                    line.faults
                        .push(format!("{} servo read timeouts", b.timeouts));
                }
                if b.rule_violations > 0 {
                    line.faults
                        .push(format!("{} bus rule violations", b.rule_violations));
                }
                if b.servos_offline > 0 {
                    line.faults.push(format!(
                        "{} servos offline: walking stopped, holding",
                        b.servos_offline
                    ));
                }
            }
            None => line.faults.push("no statistics from the bus".into()),
        }
        if !self.latencies.is_empty() {
            self.sorted.clear();
            self.sorted.extend(self.latencies.iter().copied());
            self.sorted.sort_unstable();
            let pick = |q: f64| {
                let i = ((self.sorted.len() - 1) as f64 * q).round() as usize;
                self.sorted[i.min(self.sorted.len() - 1)]
            };
            line.latency_us = Some(Latency {
                p50: pick(0.50),
                p99: pick(0.99),
            });
        }
        line.watchdog = self
            .last_command
            .is_none_or(|(_, t)| now_ns.saturating_sub(t) > self.watchdog_ns);
        line
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn walking_stops_while_a_servo_is_offline_and_the_pose_is_kept() {
        let mut msg = shm_types::TeleopCommand::default();
        msg.motion.vx = 0.06;
        msg.motion.yaw_rate = 0.2;
        msg.motion.height = 0.08;
        let before = msg;
        assert!(!hold_while_servos_offline(&mut msg, 0));
        assert_eq!(msg, before);
        assert!(hold_while_servos_offline(&mut msg, 1));
        assert_eq!(
            (msg.motion.vx, msg.motion.vy, msg.motion.yaw_rate),
            (0.0, 0.0, 0.0)
        );
        assert_eq!(msg.motion.height, 0.08);
        assert!(!hold_while_servos_offline(&mut msg, 1), "already standing");
    }
}

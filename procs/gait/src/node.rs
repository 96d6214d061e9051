//! The gait node core: what the gait process does with each message, without a clock or IPC.
//!
//! ```text
//!   TeleopCommand ──on_command(now, cmd)──┐   a changed command: step at once
//!                                         ├──► GaitPlanner::step(cmd, now − last step) ──► FootTargets
//!   next_tick_ns() ──on_tick(now)─────────┘   otherwise every T_s from the last step
//! ```
//!
//! The planner always gets the real elapsed time since its last step, so its acceleration
//! limit and swing continuity hold whether a step came from the period or from a command.
//! A command equal to the last one (the same motion and gait, e.g. a remote that repeats its
//! state every 20 ms) only refreshes the watchdog; a changed one is acted on at once, and the
//! period runs on from that step. The process shell drives this on CLOCK_MONOTONIC
//! (`crate::process`), the replay in virtual time.
//!
//! Safety (ARCHITECTURE.md section 11): a command older than the watchdog limit is stale; the
//! planner is then commanded zero velocity, which it reaches within its acceleration limit,
//! with the last body pose held.

use shm_types::{gait_flags, FootTargets, GaitState, Pose2, TeleopCommand, Twist2, LEGS};

use crate::{
    default_feet, BodyPose, GaitError, GaitOutput, GaitParams, GaitPlanner, HandoverError,
    MotionCommand,
};

/// Counts of the node beside the planner's own.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct GaitNodeCounters {
    /// Planner steps.
    pub steps: u64,
    /// Steps taken at once for a changed command (the others are periodic).
    pub command_steps: u64,
    /// Steps under the watchdog (stale or no command): zero velocity.
    pub watchdog_steps: u64,
    /// Commands refused (non-finite values or an unknown gait code).
    pub bad_commands: u64,
}

/// The gait node core. See the module documentation.
#[derive(Debug, Clone)]
pub struct GaitNode {
    planner: GaitPlanner,
    standing: MotionCommand,
    period_ns: u64,
    watchdog_ns: u64,
    last: Option<TeleopCommand>,
    last_step_ns: Option<u64>,
    next_tick_ns: u64,
    stale: bool,
    counters: GaitNodeCounters,
}

impl GaitNode {
    /// The node of a configuration: the planner of `[gait]` on the default feet of
    /// `[robot]`, standing at the standing height in the default gait, stepping every
    /// `gait.period_s`, with the teleop watchdog of `[safety]`.
    ///
    /// # Errors
    /// [`GaitError`] when the planner refuses the parameters.
    pub fn new(cfg: &rt_config::Config) -> Result<Self, GaitError> {
        let planner =
            GaitPlanner::new(GaitParams::from_config(&cfg.gait), default_feet(&cfg.robot))?;
        let mut standing = MotionCommand::stand(cfg.robot.standing_height_m);
        standing.gait = cfg.gait.default_gait;
        let period_ns = (cfg.gait.period_s * 1e9).round().max(1.0) as u64;
        Ok(GaitNode {
            planner,
            standing,
            period_ns,
            watchdog_ns: u64::from(cfg.safety.teleop_watchdog_ms) * 1_000_000,
            last: None,
            last_step_ns: None,
            next_tick_ns: 0,
            stale: true,
            counters: GaitNodeCounters::default(),
        })
    }

    /// A teleop command arrived at `now_ns`. A refused command is counted and changes nothing;
    /// a command that differs from the last one steps the planner at once (returned); an
    /// unchanged one only refreshes the watchdog (`None`).
    pub fn on_command(&mut self, now_ns: u64, cmd: &TeleopCommand) -> Option<FootTargets> {
        if !cmd.is_finite() || cmd.gait().is_err() {
            self.counters.bad_commands += 1;
            return None;
        }
        let changed = self.last.is_none_or(|l| !same_command(&l, cmd));
        self.last = Some(*cmd);
        if !changed {
            return None;
        }
        self.counters.command_steps += 1;
        let feet = self.step(now_ns);
        self.next_tick_ns = now_ns.saturating_add(self.period_ns);
        Some(feet)
    }

    /// The period is due ([`GaitNode::next_tick_ns`]): one planner step.
    pub fn on_tick(&mut self, now_ns: u64) -> FootTargets {
        let feet = self.step(now_ns);
        // Stay on the grid when on time; after a late wake-up, a full period from now.
        let next = self.next_tick_ns.saturating_add(self.period_ns);
        self.next_tick_ns = if next > now_ns {
            next
        } else {
            now_ns.saturating_add(self.period_ns)
        };
        feet
    }

    /// When the next periodic step is due, ns (0 before the first: at once).
    pub fn next_tick_ns(&self) -> u64 {
        self.next_tick_ns
    }

    /// `input_time_ns` of the command in use (0: none yet).
    pub fn input_time_ns(&self) -> u64 {
        self.last.map_or(0, |c| c.stamp.input_time_ns)
    }

    /// The last step ran under the watchdog (no command, or a stale one).
    pub fn stale(&self) -> bool {
        self.stale
    }

    /// The node's counters.
    pub fn counters(&self) -> &GaitNodeCounters {
        &self.counters
    }

    /// The planner (its counters, gait, last output).
    pub fn planner(&self) -> &GaitPlanner {
        &self.planner
    }

    /// The step period T_s, ns.
    pub fn period_ns(&self) -> u64 {
        self.period_ns
    }

    /// When the last step was taken, ns (`None` before the first).
    pub fn last_step_ns(&self) -> Option<u64> {
        self.last_step_ns
    }

    /// Writes the node's whole state (planner, last command, step times, watchdog) into `s`;
    /// its stamp, pid, role and `feet_seq` are left as they are. No allocation.
    pub fn save_state(&self, s: &mut GaitState) {
        self.planner.save_state(s);
        s.last_step_ns = self.last_step_ns.unwrap_or(0);
        s.next_tick_ns = self.next_tick_ns;
        let mut flags = s.flags & !(gait_flags::STALE | gait_flags::COMMAND | gait_flags::STEPPED);
        if self.stale {
            flags |= gait_flags::STALE;
        }
        if self.last_step_ns.is_some() {
            flags |= gait_flags::STEPPED;
        }
        match self.last {
            Some(c) => {
                flags |= gait_flags::COMMAND;
                s.command = c;
            }
            None => s.command = TeleopCommand::default(),
        }
        s.flags = flags;
    }

    /// Takes over the state `s` saved by another node of the same configuration: the next
    /// step (at `s.next_tick_ns`, or on a changed command) continues exactly where that
    /// node's would have.
    ///
    /// # Errors
    /// [`HandoverError`] when the planner refuses the state; nothing changes then.
    pub fn restore_state(&mut self, s: &GaitState) -> Result<(), HandoverError> {
        self.planner.restore_state(s)?;
        self.last = (s.flags & gait_flags::COMMAND != 0).then_some(s.command);
        self.last_step_ns = (s.flags & gait_flags::STEPPED != 0).then_some(s.last_step_ns);
        self.next_tick_ns = s.next_tick_ns;
        self.stale = s.flags & gait_flags::STALE != 0;
        Ok(())
    }

    /// Takes over `s` after a pause (its driver is gone and the bus held the targets of its
    /// last step meanwhile): as [`GaitNode::restore_state`], then every motion stopped
    /// ([`GaitPlanner::freeze`]) and the next step due at once, integrating one period (the
    /// robot did not move in between).
    ///
    /// # Errors
    /// As [`GaitNode::restore_state`].
    pub fn resume_paused(&mut self, s: &GaitState, now_ns: u64) -> Result<(), HandoverError> {
        self.restore_state(s)?;
        self.planner.freeze();
        self.last_step_ns = Some(now_ns.saturating_sub(self.period_ns));
        self.next_tick_ns = now_ns;
        Ok(())
    }

    /// Starts standing on `feet` (S0, m), e.g. forward kinematics of the last joint targets,
    /// with `command` (the latest teleop command, if any) as the last command received: the
    /// feet are taken to be under that command's pose (else the standing pose).
    /// See [`GaitPlanner::resume_from_feet`].
    pub fn resume_from_feet(
        &mut self,
        feet: &[nalgebra::Vector3<f64>; LEGS],
        command: Option<&TeleopCommand>,
    ) {
        let c = command.filter(|c| c.is_finite() && c.gait().is_ok());
        let pose = match c {
            Some(c) => BodyPose {
                height: c.motion.height,
                yaw: c.motion.yaw,
                pitch: c.motion.pitch,
                roll: c.motion.roll,
            },
            None => BodyPose {
                height: self.standing.height,
                ..BodyPose::default()
            },
        };
        self.planner.resume_from_feet(feet, pose);
        self.last = c.copied();
    }

    fn step(&mut self, now_ns: u64) -> FootTargets {
        let dt = match self.last_step_ns {
            Some(t) => now_ns.saturating_sub(t) as f64 / 1e9,
            None => self.period_ns as f64 / 1e9,
        };
        let (cmd, stale) = command_for(self.last.as_ref(), now_ns, self.watchdog_ns, self.standing);
        if stale != self.stale {
            self.stale = stale;
            // Not the real-time bus: a log line per watchdog change is fine here.
            tracing::info!(stale, "teleop watchdog");
        }
        let out = self.planner.step(&cmd, dt);
        self.last_step_ns = Some(now_ns);
        self.counters.steps += 1;
        if stale {
            self.counters.watchdog_steps += 1;
        }
        foot_targets(&out)
    }
}

/// Two commands ask for the same thing: equal motion fields and gait (stamps and the client's
/// sequence number aside).
fn same_command(a: &TeleopCommand, b: &TeleopCommand) -> bool {
    a.motion == b.motion && a.gait == b.gait
}

/// What the planner is commanded for the latest teleop command `cmd` at `now_ns`: the command
/// itself while fresh; zero velocity with the last pose once it is older than `watchdog_ns`
/// (or when there is none). Returns the command and whether the watchdog acted.
fn command_for(
    cmd: Option<&TeleopCommand>,
    now_ns: u64,
    watchdog_ns: u64,
    standing: MotionCommand,
) -> (MotionCommand, bool) {
    let Some(c) = cmd.filter(|c| c.is_finite()) else {
        return (standing, true);
    };
    let gait = c.gait().unwrap_or(standing.gait);
    let p = &c.motion;
    let mut m = MotionCommand {
        vx: p.vx,
        vy: p.vy,
        yaw_rate: p.yaw_rate,
        height: p.height,
        yaw: p.yaw,
        pitch: p.pitch,
        roll: p.roll,
        gait,
    };
    let stale = now_ns.saturating_sub(c.stamp.input_time_ns) > watchdog_ns;
    if stale {
        m.vx = 0.0;
        m.vy = 0.0;
        m.yaw_rate = 0.0;
    }
    (m, stale)
}

/// The `FootTargets` message (unstamped) of one planner step.
pub fn foot_targets(out: &GaitOutput) -> FootTargets {
    let mut msg = FootTargets {
        velocity: Twist2 {
            vx: out.body_velocity.vx,
            vy: out.body_velocity.vy,
            yaw_rate: out.body_velocity.yaw_rate,
        },
        odometry: Pose2 {
            x: out.odometry.x,
            y: out.odometry.y,
            yaw: out.odometry.yaw,
        },
        gait: out.gait.code(),
        ..FootTargets::default()
    };
    for leg in 0..LEGS {
        msg.feet[leg] = [out.feet[leg].x, out.feet[leg].y, out.feet[leg].z];
        msg.directions[leg] = [out.down.x, out.down.y, out.down.z];
        if out.stance[leg] {
            msg.stance_mask |= 1 << leg;
        }
    }
    msg
}

#[cfg(test)]
mod tests {
    use super::*;
    use shm_types::{Gait, Stamp};

    fn cmd(t_ns: u64, vx: f64) -> TeleopCommand {
        TeleopCommand {
            stamp: Stamp {
                seq: 1,
                input_time_ns: t_ns,
                publish_time_ns: t_ns,
            },
            motion: shm_types::Motion {
                vx,
                ..shm_types::Motion::stand(0.07)
            },
            gait: Gait::Tripod.code(),
            ..TeleopCommand::default()
        }
    }

    const MS: u64 = 1_000_000;

    #[test]
    fn a_changed_command_steps_at_once_and_the_period_runs_on_from_there() {
        let mut n = GaitNode::new(&rt_config::Config::default()).unwrap();
        assert_eq!(n.next_tick_ns(), 0);
        n.on_tick(0);
        assert_eq!(n.next_tick_ns(), 10 * MS);
        // A new command at 3 ms steps then (dt 3 ms) and moves the next tick to 13 ms.
        let f = n.on_command(3 * MS, &cmd(3 * MS, 0.05));
        assert!(f.is_some());
        assert_eq!(n.next_tick_ns(), 13 * MS);
        assert_eq!(n.input_time_ns(), 3 * MS);
        assert!(!n.stale());
        // The same command again only refreshes the watchdog.
        assert!(n.on_command(5 * MS, &cmd(5 * MS, 0.05)).is_none());
        assert_eq!(n.next_tick_ns(), 13 * MS);
        assert_eq!(n.input_time_ns(), 5 * MS);
        n.on_tick(13 * MS);
        assert_eq!(n.next_tick_ns(), 23 * MS);
        // Late by 15 ms: the next tick is a period after the late step.
        n.on_tick(38 * MS);
        assert_eq!(n.next_tick_ns(), 48 * MS);
        let c = n.counters();
        assert_eq!((c.steps, c.command_steps, c.bad_commands), (4, 1, 0));
    }

    #[test]
    fn bad_commands_are_counted_and_change_nothing() {
        let mut n = GaitNode::new(&rt_config::Config::default()).unwrap();
        n.on_tick(0);
        let mut bad = cmd(MS, f64::NAN);
        assert!(n.on_command(MS, &bad).is_none());
        bad.motion.vx = 0.0;
        bad.gait = 9;
        assert!(n.on_command(MS, &bad).is_none());
        assert_eq!(n.counters().bad_commands, 2);
        assert_eq!(n.input_time_ns(), 0);
    }

    #[test]
    fn a_stale_command_stops_the_robot() {
        let mut n = GaitNode::new(&rt_config::Config::default()).unwrap();
        n.on_command(0, &cmd(1, 0.05));
        let mut t = 10 * MS;
        while t < 1_000 * MS {
            n.on_tick(t);
            t += 10 * MS;
        }
        assert!(n.stale());
        let out = n.on_tick(t);
        assert!(out.velocity.vx.abs() < 1e-9, "{:?}", out.velocity);
        assert!(n.counters().watchdog_steps > 50);
    }

    /// Issue 25, defect 5: what the README may say of the watchdog. A client walks at
    /// 0.05 m/s (a changed command every 20 ms) and then stops sending; the planner steps
    /// every 10 ms in virtual time. Measured from the last command: the first step that
    /// slows (the watchdog acting, at the first period after 250 ms) and the first that
    /// stands (after the ramp at the acceleration limit).
    #[test]
    fn the_watchdog_acts_at_the_first_period_after_250_ms_then_ramps_to_a_stand() {
        let cfg = rt_config::Config::default();
        let a_m = cfg.gait.accel_max_mps2;
        for offset in [0, 3, 7, 9] {
            let mut n = GaitNode::new(&cfg).unwrap();
            n.on_tick(0);
            // The same command every 20 ms for 2 s (the first one, a change, sets the planner's
            // phase), the last one `offset` ms into a period.
            let last_cmd = 1_980 * MS + offset * MS;
            let (mut slowing, mut standing) = (None, None);
            let mut v_before = 0.0;
            let mut t = 0;
            while t < 4_000 * MS && standing.is_none() {
                if (t <= 1_980 * MS && t % (20 * MS) == 0) || t == last_cmd {
                    n.on_command(t, &cmd(t, 0.05));
                }
                if t >= n.next_tick_ns() {
                    let v = n.on_tick(t).velocity.vx;
                    if t > last_cmd {
                        if slowing.is_none() && v < v_before - 1e-9 {
                            slowing = Some(t - last_cmd);
                        }
                        if standing.is_none() && v.abs() < 1e-9 {
                            standing = Some(t - last_cmd);
                        }
                    }
                    v_before = v;
                }
                t += MS;
            }
            let (slowing, standing) = (slowing.unwrap() / MS, standing.unwrap() / MS);
            eprintln!(
                "last command at a period's offset {offset} ms: slowing {slowing} ms, \
                 standing {standing} ms after it (ramp {} ms; 0.05 m/s / a_m = {:.0} ms)",
                standing - slowing,
                0.05 / a_m * 1e3
            );
            assert!((251..=260).contains(&slowing), "{slowing} ms");
            // The ramp: v/a_m plus one period of rounding.
            let ramp_ms = (0.05 / a_m * 1e3).ceil() as u64 + 10;
            assert!(standing <= slowing + ramp_ms, "{standing} ms");
        }
    }
}

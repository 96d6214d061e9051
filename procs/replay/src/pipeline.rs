//! The controller's data path in virtual time: teleop log → gait → IK → bus scheduler →
//! simulated servos, and the bus trace it produces.
//!
//! ```text
//!  virtual µs ─────────────────────────────────────────────────────────────────────────►
//!  log        c1        c2    c3                   (TeleopCommand, stamp = arrival time)
//!  gait tick  |0        |T_s        |2T_s       |3T_s     command_for(latest, watchdog)
//!  ik           └solve    └solve      └solve      └solve  solve_sample → JointTargets
//!  bus cycle  [cycle 0 ────────][cycle 1 ──────────][cycle 2 ─────────]   back to back,
//!             ^ latest targets  ^ latest targets   ^ ...                  each begins with
//!                                                                          the latest sample
//!  servos     BusSim: 30 × servo-fw + plant, echo and responses on the 1-wire line
//! ```
//!
//! One virtual clock in µs from the start of the log drives everything; nothing reads a clock,
//! starts a thread or a process, or touches shared memory. The stages are the processes' own
//! node cores, driven exactly as the processes drive them, only in virtual time:
//!
//! - **teleop** ([`TeleopNode`]): each log command becomes the `TeleopCommand` the teleop
//!   process publishes (the session's sticky gait), stamped with the line's arrival time
//!   (`input_time_ns = t_us · 1000`, so a command at t = 0 counts as "no input time" in the
//!   latency figures, as a zero stamp does everywhere).
//! - **gait** ([`GaitNode`]): a changed command is stepped at once ([`GaitNode::on_command`]),
//!   and the node steps on its own at [`GaitNode::next_tick_ns`] (`gait.period_s` from its
//!   last step), with the teleop watchdog of `safety.teleop_watchdog_ms`.
//! - **ik** ([`IkNode`]): each foot-targets sample is solved at once.
//! - **bus** ([`BusLoop`], the bus process's loop): cycles back to back from t = 0 on a
//!   [`VirtualIo`] over the servo simulator's [`BusSim`] ([`SimLine`], with the log's line
//!   faults at their times). Before each target frame the loop asks for the latest joint
//!   targets; the pipeline first runs teleop, gait and IK up to that instant (log entries
//!   before gait ticks at the same µs). Timeouts are the configured hardware ones
//!   (`bus.response_timeout_us`): virtual time has none of the pseudo-terminal's latency that
//!   `servo_sim.host_*_timeout_us` allow for.
//!
//! Processing takes no virtual time (a sample is published at its event's instant). The
//! recording stops at the first cycle boundary at or after the end time; the trace holds every
//! frame the scheduler sent and received (its wire tap), in the format of ARCHITECTURE.md
//! section 8.
//!
//! # Determinism
//!
//! Every stage is deterministic and sans-IO, so the same log and configuration give the
//! same trace, byte for byte. Floating point is IEEE and evaluated in program order; the only
//! outside influence is the platform's `libm` (`sin`, `atan2`, ...), whose last-bit
//! differences between C libraries would have to land on a rounding boundary of a servo
//! count to change a byte.

use hexapod_bus::bus_loop::BusLoop;
use hexapod_bus::rules::Rules;
use hexapod_bus::schedule::{Counters, ScheduleConfig, ScheduleError, Scheduler, WireEvent};
use hexapod_bus::trace::{self, Dir, Record, Summary, Trace};
use hexapod_bus::virtual_time::VirtualIo;
use hexapod_gait::{GaitCounters, GaitError, GaitNode};
use hexapod_ik::node::IkNode;
use hexapod_ik::targets::IkCounters;
use hexapod_ik::BodyError;
use hexapod_servo_sim::bus::BusSim;
use hexapod_servo_sim::config::{ConfigError as SimConfigError, SimConfig};
use hexapod_teleop::node::TeleopNode;
use rt_config::{Config, EchoMode, JointConfig};
use shm_types::{FootTargets, JointTargets, Sequencer, TeleopCommand};

use crate::line::{faults_of, SimLine, UnknownServo};
use crate::log::{Event, TeleopLog};

/// Why a replay cannot run.
#[derive(Debug, Clone, PartialEq)]
#[non_exhaustive]
pub enum ReplayError {
    /// `gait.period_s` is not a usable whole number of microseconds.
    Period(f64),
    /// The gait planner refused the configured parameters.
    Gait(GaitError),
    /// The configured geometry is not a valid body.
    Ik(BodyError),
    /// The scheduler refused the configured servos.
    Schedule(ScheduleError),
    /// The servo simulator refused its configuration.
    Sim(SimConfigError),
    /// A line fault names a servo the simulator does not have.
    UnknownServo(UnknownServo),
}

impl core::fmt::Display for ReplayError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            ReplayError::Period(p) => write!(f, "gait.period_s = {p}: not a usable period"),
            ReplayError::Gait(e) => write!(f, "gait planner: {e}"),
            ReplayError::Ik(e) => write!(f, "geometry: {e}"),
            ReplayError::Schedule(e) => write!(f, "bus scheduler: {e}"),
            ReplayError::Sim(e) => write!(f, "servo simulator: {e}"),
            ReplayError::UnknownServo(e) => write!(f, "{e}"),
        }
    }
}

impl std::error::Error for ReplayError {}

/// What to record.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Options {
    /// End of the recording, µs (default: the log's [`TeleopLog::duration_us`]).
    pub end_us: Option<u64>,
    /// Comment lines written after the trace header (without the `# `).
    pub comments: Vec<String>,
}

/// Counts of a replay run, beside the scheduler's own [`Counters`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct RunStats {
    /// Teleop command lines delivered.
    pub teleop_commands: u64,
    /// Gait steps.
    pub gait_steps: u64,
    /// Gait steps whose teleop command was stale (or absent): the watchdog's zero velocity.
    pub watchdog_steps: u64,
    /// Foot-targets samples IK refused as non-finite.
    pub bad_foot_targets: u64,
    /// Joint-targets samples published.
    pub joint_samples: u64,
    /// Bus cycles completed.
    pub cycles: u64,
    /// Teleop inputs that reached the wire: each counted once, at the first target write of
    /// the first cycle whose targets derive from it.
    pub inputs_on_wire: u64,
    /// Sum of their input-to-wire latencies (arrival to that frame's start), µs.
    pub latency_sum_us: u64,
    /// Largest of them, µs.
    pub latency_max_us: u64,
}

impl RunStats {
    /// Mean input-to-wire latency, µs (`None` before any input reached the wire).
    pub fn latency_mean_us(&self) -> Option<f64> {
        (self.inputs_on_wire > 0).then(|| self.latency_sum_us as f64 / self.inputs_on_wire as f64)
    }
}

/// A recorded replay: the trace and what produced it.
#[derive(Debug, Clone, PartialEq)]
pub struct Recording {
    /// The bus trace; record line numbers are those of [`Recording::trace_text`].
    pub trace: Trace,
    /// Comment lines after the header (without the `# `).
    pub comments: Vec<String>,
    /// Virtual time the recording stopped at (end of the last cycle), µs.
    pub end_us: u64,
    /// Counts of the stages.
    pub stats: RunStats,
    /// The scheduler's counters at the end.
    pub bus: Counters,
    /// The gait planner's counters at the end.
    pub gait: GaitCounters,
    /// The IK's counters at the end.
    pub ik: IkCounters,
    /// Spacing rules the bus ran with.
    pub rules: Rules,
}

impl Recording {
    /// The trace file's text: header, comments, one frame a line, a `# cycle` mark before the
    /// first frame of each bus cycle (what the bus process writes).
    pub fn trace_text(&self) -> String {
        let mut out = Vec::with_capacity(64 * (self.trace.records.len() + 4));
        // Writing to a Vec cannot fail.
        let _ = trace::write_header(&mut out, self.trace.baud, None);
        for c in &self.comments {
            out.extend_from_slice(format!("# {c}\n").as_bytes());
        }
        for r in &self.trace.records {
            if r.cycle_start {
                let _ = trace::write_cycle_mark(&mut out);
            }
            let _ = trace::write_frame(&mut out, r.t_us, r.dir, &r.bytes);
        }
        String::from_utf8(out).unwrap_or_default()
    }

    /// The trace checked against the rules the bus ran with (what `hexapod trace check`
    /// reports for the written file).
    pub fn check(&self) -> Summary {
        trace::check(&self.trace, self.rules)
    }

    /// The host's frames (TX records).
    pub fn host_frames(&self) -> impl Iterator<Item = &Record> + '_ {
        self.trace.records.iter().filter(|r| r.dir == Dir::Tx)
    }
}

/// The scheduler settings of a replay: the configured bus and safety settings, with the
/// hardware timeouts.
pub fn schedule_config(project: &Config) -> ScheduleConfig {
    ScheduleConfig::from_config(&project.bus, &project.safety)
}

/// The simulated servos of a replay: the project's `[servo_sim]`, EEPROMs in memory (a
/// replay starts from the same servos every time).
pub fn sim_config(project: &Config) -> SimConfig {
    SimConfig {
        storage_dir: None,
        ..SimConfig::from_project(project)
    }
}

/// The node cores of teleop, gait and IK, and the latest joint targets they produced.
struct Pipeline<'a> {
    log: &'a TeleopLog,
    next_entry: usize,
    teleop: TeleopNode,
    teleop_seq: Sequencer,
    gait: GaitNode,
    gait_seq: Sequencer,
    ik: IkNode,
    ik_seq: Sequencer,
    joints: Option<JointTargets>,
    /// The newest teleop command and foot targets (for a caller that records them).
    command: Option<TeleopCommand>,
    feet: Option<FootTargets>,
    /// `seq` of the joint targets last handed to the bus.
    handed_seq: u64,
    stats: RunStats,
}

impl Pipeline<'_> {
    /// Runs teleop, gait and IK up to and including `now_us`, in time order: a log entry
    /// before a gait tick at the same instant.
    fn catch_up(&mut self, now_us: u64) {
        let now_ns = now_us * 1000;
        loop {
            let tick = self.gait.next_tick_ns();
            let entry = self.log.entries.get(self.next_entry);
            if let Some(e) = entry.filter(|e| e.t_us * 1000 <= now_ns && e.t_us * 1000 <= tick) {
                self.next_entry += 1;
                self.deliver(e.t_us * 1000, &e.event);
            } else if tick <= now_ns {
                let feet = self.gait.on_tick(tick);
                self.publish_feet(tick, feet);
            } else {
                break;
            }
        }
    }

    fn deliver(&mut self, t_ns: u64, event: &Event) {
        // Line faults act in the simulated line at their own times; hello lines do nothing.
        if let Event::Command(c) = event {
            let mut cmd = self.teleop.on_line(t_ns, c);
            cmd.stamp = self.teleop_seq.next(t_ns, t_ns);
            self.command = Some(cmd);
            self.stats.teleop_commands += 1;
            if let Some(feet) = self.gait.on_command(t_ns, &cmd) {
                self.publish_feet(t_ns, feet);
            }
        }
    }

    fn publish_feet(&mut self, t_ns: u64, mut feet: FootTargets) {
        let input_ns = self.gait.input_time_ns();
        feet.stamp = self.gait_seq.next(input_ns, t_ns);
        self.feet = Some(feet);
        if let Some(mut joints) = self.ik.on_feet(&feet) {
            joints.stamp = self.ik_seq.next(input_ns, t_ns);
            self.joints = Some(joints);
            self.stats.joint_samples += 1;
        }
    }

    /// What the bus reads at `now_us`: the newest joint targets, if new since its last read.
    fn latest(&mut self, now_us: u64) -> Option<JointTargets> {
        self.catch_up(now_us);
        let j = self.joints.filter(|j| j.stamp.seq != self.handed_seq)?;
        self.handed_seq = j.stamp.seq;
        Some(j)
    }
}

/// Replays `log` through teleop, gait, IK, the bus loop and the simulated servos of
/// `project` in virtual time and returns the bus trace.
///
/// # Errors
/// [`ReplayError`] when the configuration cannot be run or a fault names an unknown servo.
pub fn record(
    log: &TeleopLog,
    project: &Config,
    options: &Options,
) -> Result<Recording, ReplayError> {
    let mut run = Run::new(log, project, &sim_config(project), options)?;
    let end_us = options.end_us.unwrap_or_else(|| log.duration_us());
    while run.now_us() < end_us {
        run.cycle()?;
    }
    Ok(run.finish())
}

/// A replay in progress, one bus cycle at a time: what [`record`] runs, open for a caller
/// that looks at the simulated servos (and the robot's body) between cycles, as
/// `hexapod sim walk` does.
pub struct Run<'a> {
    p: Pipeline<'a>,
    io: VirtualIo<SimLine>,
    bus: BusLoop,
    sc: ScheduleConfig,
    comments: Vec<String>,
    /// Line numbers of the written file: header, comments, then frames and cycle marks.
    next_line: usize,
    records: Vec<Record>,
    keep_records: bool,
}

impl<'a> Run<'a> {
    /// Powers the simulated servos of `sim` up and readies every stage for `log` at t = 0.
    ///
    /// # Errors
    /// [`ReplayError`] when the configuration cannot be run or a fault names an unknown servo.
    pub fn new(
        log: &'a TeleopLog,
        project: &Config,
        sim: &SimConfig,
        options: &Options,
    ) -> Result<Self, ReplayError> {
        let period_s = project.gait.period_s;
        if !(1e-6..1e3).contains(&period_s) {
            return Err(ReplayError::Period(period_s));
        }
        let gait = GaitNode::new(project).map_err(ReplayError::Gait)?;
        let ik = IkNode::new(&project.robot).map_err(ReplayError::Ik)?;
        let sc = schedule_config(project);
        let joints: Vec<JointConfig> = project.robot.joints_in_bus_order().collect();
        let sched = Scheduler::new(sc, &joints).map_err(ReplayError::Schedule)?;
        let sim = BusSim::new(sim).map_err(ReplayError::Sim)?;
        let line = SimLine::with_faults(sim, sc.echo == EchoMode::Echo, &faults_of(log))
            .map_err(ReplayError::UnknownServo)?;
        Ok(Self {
            p: Pipeline {
                log,
                next_entry: 0,
                teleop: TeleopNode::new(project, None),
                teleop_seq: Sequencer::new(),
                gait,
                gait_seq: Sequencer::new(),
                ik,
                ik_seq: Sequencer::new(),
                joints: None,
                command: None,
                feet: None,
                handed_seq: 0,
                stats: RunStats::default(),
            },
            io: VirtualIo::new(line, 0),
            bus: BusLoop::new(sched, true),
            sc,
            comments: options.comments.clone(),
            next_line: 2 + options.comments.len(),
            records: Vec::new(),
            keep_records: true,
        })
    }

    /// Keeps no trace records (a long run that needs only the servos and the body).
    pub fn without_trace(mut self) -> Self {
        self.keep_records = false;
        self
    }

    /// Virtual time, µs.
    pub fn now_us(&self) -> u64 {
        self.io.now_us
    }

    /// The simulated servos (and their body).
    pub fn sim(&self) -> &BusSim {
        self.io.line.sim()
    }

    /// The simulated servos, mutable (to take the body's IMU readings).
    pub fn sim_mut(&mut self) -> &mut BusSim {
        self.io.line.sim_mut()
    }

    /// The gait planner's node.
    pub fn gait(&self) -> &GaitNode {
        &self.p.gait
    }

    /// The newest joint targets IK produced.
    pub fn joint_targets(&self) -> Option<&JointTargets> {
        self.p.joints.as_ref()
    }

    /// The newest teleop command the teleop stage produced.
    pub fn teleop_command(&self) -> Option<&TeleopCommand> {
        self.p.command.as_ref()
    }

    /// The newest foot targets gait produced.
    pub fn foot_targets(&self) -> Option<&FootTargets> {
        self.p.feet.as_ref()
    }

    /// The bus process's loop (its feedback and statistics).
    pub fn bus(&self) -> &BusLoop {
        &self.bus
    }

    /// Runs one bus cycle (and everything up to its end).
    ///
    /// # Errors
    /// [`ReplayError::Schedule`] when the scheduler fails.
    pub fn cycle(&mut self) -> Result<(), ReplayError> {
        let (p, next_line, records, keep) = (
            &mut self.p,
            &mut self.next_line,
            &mut self.records,
            self.keep_records,
        );
        let report = self
            .bus
            .run_cycle(&mut self.io, &mut |now| p.latest(now), |ev: &WireEvent| {
                if ev.cycle_start {
                    *next_line += 1;
                }
                if keep {
                    records.push(ev.record(*next_line));
                }
                *next_line += 1;
            })
            .map_err(ReplayError::Schedule)?;
        self.p.stats.cycles += 1;
        for &lat in &report.input_latency_ns
            [..usize::from(report.inputs_on_wire).min(report.input_latency_ns.len())]
        {
            let us = lat / 1000;
            self.p.stats.inputs_on_wire += 1;
            self.p.stats.latency_sum_us += us;
            self.p.stats.latency_max_us = self.p.stats.latency_max_us.max(us);
        }
        Ok(())
    }

    /// The recording so far.
    pub fn finish(mut self) -> Recording {
        let g = *self.p.gait.counters();
        self.p.stats.gait_steps = g.steps;
        self.p.stats.watchdog_steps = g.watchdog_steps;
        self.p.stats.bad_foot_targets = self.p.ik.bad_samples();
        Recording {
            trace: Trace::new(self.sc.baud, self.records),
            comments: self.comments,
            end_us: self.io.now_us,
            stats: self.p.stats,
            bus: *self.bus.scheduler().counters(),
            gait: *self.p.gait.planner().counters(),
            ik: *self.p.ik.counters(),
            rules: self.sc.rules,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::firmware::{recorded_servo_frames, servo_frames};
    use crate::line::faults_of;
    use hexapod_teleop::protocol::Limits;

    fn cmd(seq: u64, vx: f64) -> String {
        format!(
            "{{\"v\":1,\"seq\":{seq},\"vx\":{vx},\"vy\":0.0,\"yaw_rate\":0.0,\"height\":0.07,\
             \"yaw\":0.0,\"pitch\":0.0,\"roll\":0.0}}"
        )
    }

    /// Walks from 20 ms, one command every 50 ms until `until_us`, with `extra` entries
    /// (time, payload) merged in time order.
    fn walk_log(until_us: u64, extra: &[(u64, &str)]) -> TeleopLog {
        let mut entries: Vec<(u64, String)> =
            extra.iter().map(|&(t, p)| (t, p.to_owned())).collect();
        let mut t = 20_000;
        let mut seq = 1;
        while t < until_us {
            entries.push((t, cmd(seq, 0.05)));
            seq += 1;
            t += 50_000;
        }
        entries.sort_by_key(|e| e.0);
        let mut text = String::from("# hexapod-teleop-log v1\n");
        for (t, p) in entries {
            text.push_str(&format!("{t} {p}\n"));
        }
        let cfg = Config::default();
        crate::log::parse(&text, &Limits::from_config(&cfg)).unwrap()
    }

    #[test]
    fn the_same_log_gives_the_same_trace_byte_for_byte() {
        let log = walk_log(300_000, &[(300_000, "!end")]);
        let cfg = Config::default();
        let a = record(&log, &cfg, &Options::default()).unwrap();
        let b = record(&log, &cfg, &Options::default()).unwrap();
        assert_eq!(a.trace_text(), b.trace_text());
        assert!(a.end_us >= 300_000);
        // The protocol-version probe, the enabling cycle with the eight broadcast writes of
        // the built-in `[bus.gains]` (each servo is busy 2 ms after one), then 5.84 ms sync
        // cycles (sync write + sync read), one in five with a motor-enable read after them
        // (the brown-out check).
        assert!((42..=53).contains(&a.stats.cycles), "{:?}", a.stats);
        let s = a.check();
        assert!(s.passed(), "{s}");
        assert!(s.line_faults.is_empty(), "{s}");
        assert_eq!(
            a.bus.collisions + a.bus.timeouts + a.bus.crc_errors,
            0,
            "{:?}",
            a.bus
        );
        assert_eq!(a.stats.teleop_commands, 6);
        // Gait ran every 10 ms up to the start of the last cycle, and IK after each step.
        assert!((29..=31).contains(&a.stats.gait_steps), "{:?}", a.stats);
        assert_eq!(a.stats.joint_samples, a.stats.gait_steps);
        // Only the gait steps before the first command (at 0 and 10 ms) run under the
        // watchdog.
        assert_eq!(a.stats.watchdog_steps, 2);
    }

    #[test]
    fn the_written_trace_parses_back_to_the_recording() {
        let log = walk_log(100_000, &[]);
        let rec = record(
            &log,
            &Config::default(),
            &Options {
                end_us: Some(60_000),
                comments: vec!["a comment".into(), "another".into()],
            },
        )
        .unwrap();
        let text = rec.trace_text();
        assert!(text
            .starts_with("# hexapod-bus-trace v1 baud=1000000\n# a comment\n# another\n# cycle\n"));
        let parsed = hexapod_bus::trace::parse(&text).unwrap();
        assert_eq!(parsed, rec.trace);
    }

    #[test]
    fn the_bus_walks_through_its_safety_states_into_target_writes() {
        let log = walk_log(200_000, &[]);
        let mut thesis = Config::default();
        thesis.bus.protocol = rt_config::BusProtocol::Thesis;
        let rec = record(&log, &thesis, &Options::default()).unwrap();
        let s = rec.check();
        // The first gait tick is at t = 0, so cycle 0 already carries targets (enabling:
        // targets, motors still off); cycle 1 writes them again and switches every motor on
        // once; from then on every cycle writes every target.
        let writes_of = |reg: u8| {
            rec.host_frames()
                .filter(|r| r.bytes[5] == 1 && r.bytes[7] == reg)
                .count()
        };
        assert_eq!(writes_of(5), 30, "one motor-enable write per servo");
        assert!(writes_of(4) >= 30 * (s.cycles - 1));
        assert!(s.every_servo_every_cycle(), "{s}");

        // The built-in `auto` against the simulated servos: the protocol-version reads, then
        // sync writes (access 2) of all targets, one sync motor enable, a sync read (access
        // 3) of all 30 positions every cycle.
        let rec = record(&log, &Config::default(), &Options::default()).unwrap();
        let s = rec.check();
        assert!(s.passed(), "{s}");
        let frames = |access: u8, reg: u8| {
            rec.host_frames()
                .filter(|r| r.bytes[5] == access && r.bytes[7] == reg)
                .count()
        };
        assert_eq!(frames(0, 13), 30, "a protocol-version read per servo");
        assert_eq!(frames(1, 4) + frames(1, 5), 0, "no single write");
        assert_eq!(frames(2, 5), 1, "the motors switched on once");
        assert!(frames(2, 4) >= s.cycles - 1);
        assert!(frames(3, 3) >= s.cycles);
        assert_eq!(s.totals.answered_reads, s.totals.reads, "{s}");
        assert!(s.every_servo_every_cycle(), "{s}");
    }

    #[test]
    fn a_disconnected_servo_stops_answering_and_the_firmware_replay_agrees() {
        let log = walk_log(
            400_000,
            &[
                (50_000, "!disconnect 7"),
                (300_000, "!reconnect 7"),
                (400_000, "!end"),
            ],
        );
        let cfg = Config::default();
        let rec = record(&log, &cfg, &Options::default()).unwrap();
        let s = rec.check();
        assert!(s.passed(), "{s}");
        assert!(rec.bus.timeouts >= 1, "{:?}", rec.bus);
        assert!(s.totals.reads > s.totals.answered_reads, "{s}");
        // No answer from servo 7 while disconnected, answers before and after.
        let from_7: Vec<u64> = rec
            .trace
            .records
            .iter()
            .filter(|r| r.dir == Dir::Rx && r.bytes[4] == 7)
            .map(|r| r.t_us)
            .collect();
        assert!(
            from_7.iter().all(|&t| !(50_000..300_000).contains(&t)),
            "{from_7:?}"
        );
        assert!(from_7.iter().any(|&t| t >= 300_000), "{from_7:?}");
        // Replaying the host frames against fresh servos with the same fault gives the same
        // responses, and without the fault it does not.
        let frames = servo_frames(&rec.trace, &sim_config(&cfg), &faults_of(&log)).unwrap();
        assert_eq!(frames, recorded_servo_frames(&rec.trace));
        let healthy = servo_frames(&rec.trace, &sim_config(&cfg), &[]).unwrap();
        assert!(healthy.len() > frames.len());
    }

    #[test]
    fn an_unknown_servo_in_a_fault_is_an_error() {
        let log = walk_log(100_000, &[(60_000, "!disconnect 99")]);
        let e = record(&log, &Config::default(), &Options::default()).unwrap_err();
        assert!(matches!(e, ReplayError::UnknownServo(_)), "{e}");
    }

    #[test]
    fn an_unusable_period_is_an_error() {
        let mut cfg = Config::default();
        cfg.gait.period_s = 0.0;
        let e = record(&TeleopLog::default(), &cfg, &Options::default()).unwrap_err();
        assert_eq!(e, ReplayError::Period(0.0));
    }
}

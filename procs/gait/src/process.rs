//! The gait process (`hexapod proc gait`): the [`GaitNode`] on CLOCK_MONOTONIC. It wakes on
//! every new `TeleopCommand` (an iceoryx2 event; a changed command is stepped at once) and at
//! the node's next periodic step, and publishes `FootTargets`, announced to ik, and after
//! every step its whole state as a `GaitState` (role ACTIVE). The heartbeat reports
//! `Degraded` while the teleop watchdog holds the robot.
//!
//! Start and stop follow [`crate::handover`]: a fresh start gathers for up to
//! [`GATHER_NS`] what it can resume from (ik's last joint targets, the latest command; the
//! bus's measured positions when there are no joint targets and the bus drives the servos)
//! and applies the resume rule; a swap candidate (`HEXAPOD_SWAP_FROM` set) stands by, publishing only
//! a STANDBY sample, until the driving process hands over its FINAL state (or falls silent).
//! A driving process asked to stop while a standby waits publishes its FINAL state and waits
//! (at most [`HANDOVER_WAIT_NS`]) until the standby has taken over.

use hexapod_ik::Body;
use hexapod_node::{clock, Flow, NodeArgs, NodeError, Process, Wake};
use iceoryx2::port::subscriber::Subscriber;
use shm_types::ipc::{self, Ipc};
use shm_types::{
    gait_role, BusStats, FootTargets, GaitState, JointTargets, ProcessKind, ProcessState,
    ServoFeedback, TeleopCommand, Topic,
};

use crate::handover::{
    bus_view_to_resume_from, resume, ResumeInputs, Resumed, HANDOVER_WAIT_NS, STANDBY_SILENCE_NS,
};
use crate::node::GaitNode;

/// A fresh start waits at most this long for ik's last joint targets (ik's publisher hands
/// its history to a new subscriber within a heartbeat, 100 ms, even while it idles), ns.
pub const GATHER_NS: u64 = 150_000_000;

/// How often a standby looks for the driving process's FINAL state, ns.
const STANDBY_POLL_NS: u64 = 1_000_000;

/// Arguments of `hexapod proc gait`.
#[derive(Debug, Clone, clap::Args)]
pub struct GaitArgs {
    /// The arguments every process takes.
    #[command(flatten)]
    pub node: NodeArgs,
}

/// Where the process is in its life (see the module documentation).
#[derive(Debug, Clone, Copy)]
enum Phase {
    /// A fresh start collecting what to resume from, until `until` ns.
    Gathering { until: u64 },
    /// A swap candidate waiting for the driver's FINAL state; `heard` is when the driver's
    /// last state arrived (the start before any).
    Standby { heard: u64 },
    /// Driving: stepping and publishing.
    Active,
}

/// Runs the gait process until SIGTERM/SIGINT or `--duration`.
///
/// # Errors
/// Set-up failures; once running, bad commands are counted, not fatal.
pub fn run(args: GaitArgs) -> Result<(), NodeError> {
    let mut p = Process::start(ProcessKind::Gait, &args.node)?;
    let cfg = p.config().clone();
    let mut gait = GaitNode::new(&cfg).map_err(|e| NodeError::setup("gait parameters", e))?;
    let body = Body::from_config(&cfg.robot).map_err(|e| NodeError::setup("geometry", e))?;
    let max_age_ns = u64::from(cfg.safety.motors_off_ms) * 1_000_000;
    let commands = p.subscriber::<TeleopCommand>()?;
    let wake = p.listener(Topic::TeleopCommand)?;
    let mut feet_tx = p.publisher::<FootTargets>(true)?;
    let states = p.subscriber::<GaitState>()?;
    let mut state_tx = p.publisher::<GaitState>(false)?;
    let joints = p.subscriber::<JointTargets>()?;
    // The bus's view, for rule 4 of the resume; dropped once the process drives.
    let mut bus_view = Some((
        p.subscriber::<ServoFeedback>()?,
        p.subscriber::<BusStats>()?,
    ));
    let pid = std::process::id();
    let mut msg = GaitState {
        pid,
        ..GaitState::default()
    };
    let start = clock::now_ns();
    let mut phase = if hexapod_node::supervised::swap_from().is_some() {
        msg.role = gait_role::STANDBY;
        if state_tx.publish(msg, 0).is_err() {
            tracing::warn!("cannot announce the standby");
        }
        tracing::info!("gait standing by for a hand-over");
        Phase::Standby { heard: start }
    } else {
        Phase::Gathering {
            until: start.saturating_add(GATHER_NS),
        }
    };
    // Newest state of another gait process, newest joint targets and command.
    let mut other: Option<GaitState> = None;
    let mut last_joints: Option<JointTargets> = None;
    let mut standby_seen: Option<u32> = None;
    let mut other_errors = 0u64;
    tracing::info!(period_ms = cfg.gait.period_s * 1e3, "gait running");
    p.run_on_event(&wake, |w, now, health| {
        // States of other gait processes: a driver's (for a standby), a standby's
        // announcement (for the driver). Own samples come back too and are skipped.
        let mut final_state = false;
        loop {
            match states.receive() {
                Ok(Some(s)) if s.pid != pid => {
                    match s.role {
                        gait_role::STANDBY => standby_seen = Some(s.pid),
                        gait_role::FINAL => {
                            final_state = true;
                            other = Some(*s);
                        }
                        _ => other = Some(*s),
                    }
                    if let Phase::Standby { heard } = &mut phase {
                        if s.role != gait_role::STANDBY {
                            *heard = now;
                        }
                    }
                }
                Ok(Some(_)) => {}
                Ok(None) => break,
                Err(_) => {
                    other_errors += 1;
                    break;
                }
            }
        }
        let take_over = match phase {
            Phase::Gathering { until } => {
                if last_joints.is_none() {
                    last_joints = ipc::latest(&joints).ok().flatten();
                }
                last_joints.is_some() || other.is_some() || now >= until
            }
            Phase::Standby { heard } => {
                final_state || now.saturating_sub(heard) > STANDBY_SILENCE_NS
            }
            Phase::Active => false,
        };
        if take_over {
            if last_joints.is_none() {
                last_joints = ipc::latest(&joints).ok().flatten();
            }
            let command = latest_command(&commands, &mut other_errors);
            // Rules 4 and 5 (a restart while ik is down too): the targets the bus holds, or
            // where the servos are, if the bus drives them from targets it had.
            let view = match bus_view.take() {
                Some((feedback, bus_stats)) if last_joints.is_none() && other.is_none() => {
                    let stats = ipc::latest(&bus_stats).ok().flatten();
                    let fb = ipc::latest(&feedback).ok().flatten();
                    bus_view_to_resume_from(&cfg.robot, stats.as_ref(), fb.as_ref())
                }
                _ => Default::default(),
            };
            let inputs = ResumeInputs {
                state: other.as_ref(),
                joints: last_joints.as_ref(),
                bus_targets: view.targets.as_ref(),
                positions: view.positions.as_ref(),
                command: command.as_ref(),
            };
            let how = resume(&mut gait, &body, max_age_ns, now, &inputs);
            log_resume(how, now.saturating_sub(start));
            phase = Phase::Active;
            // The first own sample: the acknowledgement a handing-over driver waits for.
            msg.role = gait_role::ACTIVE;
            gait.save_state(&mut msg);
            if state_tx.publish(msg, gait.input_time_ns()).is_err() {
                other_errors += 1;
            }
            // A command that came during the hand-over is acted on now.
            if let Some(c) = command {
                if let Some(f) = gait.on_command(now, &c) {
                    publish(
                        &mut feet_tx,
                        &mut state_tx,
                        &mut msg,
                        &gait,
                        f,
                        &mut other_errors,
                    );
                }
            }
        }
        if !matches!(phase, Phase::Active) {
            *health = hexapod_node::Health {
                state: match phase {
                    Phase::Gathering { .. } => ProcessState::Starting,
                    _ => ProcessState::Ready,
                },
                errors: other_errors,
                input_time_ns: 0,
            };
            let next = match phase {
                Phase::Gathering { until } => until.min(now.saturating_add(10 * STANDBY_POLL_NS)),
                _ => now.saturating_add(STANDBY_POLL_NS),
            };
            return Flow::WakeAt(next);
        }
        let feet = match w {
            Wake::Event => match ipc::latest(&commands) {
                Ok(Some(c)) => gait.on_command(now, &c),
                Ok(None) => None,
                Err(_) => {
                    other_errors += 1;
                    None
                }
            },
            Wake::Deadline | Wake::Idle if now >= gait.next_tick_ns() => Some(gait.on_tick(now)),
            Wake::Deadline | Wake::Idle => None,
        };
        if let Some(f) = feet {
            publish(
                &mut feet_tx,
                &mut state_tx,
                &mut msg,
                &gait,
                f,
                &mut other_errors,
            );
        }
        *health = hexapod_node::Health {
            state: if gait.stale() {
                ProcessState::Degraded
            } else {
                ProcessState::Ready
            },
            errors: gait.counters().bad_commands + other_errors,
            input_time_ns: gait.input_time_ns(),
        };
        Flow::WakeAt(gait.next_tick_ns())
    })?;
    // A standby that announced itself since the last step (the supervisor may ask this
    // process to stop within a millisecond of the announcement).
    while let Ok(Some(s)) = states.receive() {
        if s.pid != pid && s.role == gait_role::STANDBY {
            standby_seen = Some(s.pid);
        }
    }
    if let (Some(standby), true) = (standby_seen, gait.last_step_ns().is_some()) {
        hand_over(&gait, &mut msg, &mut state_tx, &states, standby);
    }
    let c = *gait.counters();
    tracing::info!(
        steps = c.steps,
        command_steps = c.command_steps,
        bad_commands = c.bad_commands,
        other_errors,
        "gait stopped"
    );
    p.finish();
    Ok(())
}

/// Publishes the foot targets of a step and the state after it.
fn publish(
    feet_tx: &mut ipc::StampedPublisher<Ipc, FootTargets>,
    state_tx: &mut ipc::StampedPublisher<Ipc, GaitState>,
    msg: &mut GaitState,
    gait: &GaitNode,
    feet: FootTargets,
    errors: &mut u64,
) {
    match feet_tx.publish(feet, gait.input_time_ns()) {
        Ok(stamp) => msg.feet_seq = stamp.seq,
        Err(_) => *errors += 1,
    }
    gait.save_state(msg);
    if state_tx.publish(*msg, gait.input_time_ns()).is_err() {
        *errors += 1;
    }
}

fn latest_command(
    commands: &Subscriber<Ipc, TeleopCommand, ()>,
    errors: &mut u64,
) -> Option<TeleopCommand> {
    match ipc::latest(commands) {
        Ok(c) => c,
        Err(_) => {
            *errors += 1;
            None
        }
    }
}

fn log_resume(how: Resumed, after_ns: u64) {
    let after_ms = after_ns as f64 / 1e6;
    match how {
        Resumed::Handover { pid } => tracing::info!(from_pid = pid, after_ms, "gait took over"),
        Resumed::Paused { pid, age_ms } => {
            tracing::info!(
                from_pid = pid,
                age_ms,
                after_ms,
                "gait resumed a paused state"
            );
        }
        other => tracing::info!(from = other.as_str(), after_ms, "gait resumed"),
    }
}

/// The driver's side of a swap: publishes the FINAL state (after the last step; no step is
/// taken now) and waits until the standby `standby` has published its own, at most
/// [`HANDOVER_WAIT_NS`].
fn hand_over(
    gait: &GaitNode,
    msg: &mut GaitState,
    state_tx: &mut ipc::StampedPublisher<Ipc, GaitState>,
    states: &Subscriber<Ipc, GaitState, ()>,
    standby: u32,
) {
    msg.role = gait_role::FINAL;
    gait.save_state(msg);
    if state_tx.publish(*msg, gait.input_time_ns()).is_err() {
        tracing::warn!("cannot publish the final gait state");
        return;
    }
    let start = clock::now_ns();
    loop {
        while let Ok(Some(s)) = states.receive() {
            if s.pid == standby && s.role == gait_role::ACTIVE {
                tracing::info!(to_pid = standby, "gait handed over");
                return;
            }
        }
        if clock::now_ns().saturating_sub(start) > HANDOVER_WAIT_NS {
            tracing::warn!(to_pid = standby, "the standby did not take over in time");
            return;
        }
        clock::sleep_until_ns(clock::now_ns() + STANDBY_POLL_NS);
    }
}

//! The IK process (`hexapod proc ik`): wakes on every new `FootTargets` sample (an iceoryx2
//! event, no polling), solves the six legs and publishes `JointTargets` at once.
//!
//! A rejected leg (non-finite or otherwise refused target) keeps its last angles, so the bus
//! never receives a NaN or a jump; clamped legs are published with their clamp flags. A
//! heartbeat goes out every 100 ms; it reports `Degraded` while gait is silent.

use std::path::PathBuf;
use std::time::Duration;

use iceoryx2::prelude::*;
use nalgebra::Vector3;
use shm_types::ipc::{self, Ipc, StampedPublisher, Wake};
use shm_types::{
    clamp, FootTargets, IkStatus, Instance, JointTargets, ProcessKind, ProcessState, Topic,
    JOINTS_PER_LEG, LEGS,
};

use crate::targets::{joint_targets, IkCounters, LegStatus};
use crate::{Body, ClampReasons, IkOutcome, JointAngles};

/// Arguments of `hexapod proc ik`.
#[derive(Debug, Clone, clap::Args)]
pub struct IkArgs {
    /// Configuration file (default: the search order of rt-config).
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// iceoryx2 instance (service prefix); default $HEXAPOD_INSTANCE or "main".
    #[arg(long)]
    pub instance: Option<Instance>,
    /// Stop after this many seconds.
    #[arg(long)]
    pub duration: Option<f64>,
}

/// Failure of the IK process.
#[derive(Debug)]
#[non_exhaustive]
pub enum IkProcessError {
    /// The configuration did not load.
    Config(rt_config::ConfigError),
    /// The configured geometry is not a valid leg.
    Geometry(crate::BodyError),
    /// The instance name is invalid.
    Instance(shm_types::InstanceNameError),
    /// iceoryx2 failed.
    Ipc(ipc::IpcError),
    /// The foot-targets listener could not be attached to the waitset.
    Attach(String),
}

impl core::fmt::Display for IkProcessError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            IkProcessError::Config(e) => write!(f, "{e}"),
            IkProcessError::Geometry(e) => write!(f, "geometry: {e}"),
            IkProcessError::Instance(e) => write!(f, "invalid instance name: {e}"),
            IkProcessError::Ipc(e) => write!(f, "iceoryx2: {e}"),
            IkProcessError::Attach(e) => write!(f, "iceoryx2 waitset attach: {e}"),
        }
    }
}

impl std::error::Error for IkProcessError {}

impl From<ipc::IpcError> for IkProcessError {
    fn from(e: ipc::IpcError) -> Self {
        IkProcessError::Ipc(e)
    }
}

/// The clamp bits of the message for the IK's clamp reasons.
pub fn clamp_bits(reasons: ClampReasons) -> u8 {
    let mut bits = 0;
    if reasons.contains(ClampReasons::OUT_OF_REACH) || reasons.contains(ClampReasons::TOO_CLOSE) {
        bits |= clamp::REACH;
    }
    if reasons.contains(ClampReasons::SINGULAR) {
        bits |= clamp::DEGENERATE;
    }
    for (j, bit) in clamp::JOINT.iter().enumerate() {
        if reasons.is_joint_limited(j + 1) {
            bits |= bit;
        }
    }
    bits
}

/// Solves one `FootTargets` sample into a `JointTargets` message (unstamped), updating the
/// held angles of the legs that solved. Pure: the process and the replay tests share it.
pub fn solve_sample(
    body: &Body,
    feet: &FootTargets,
    hold: &mut [JointAngles; LEGS],
    counters: &mut IkCounters,
) -> JointTargets {
    let points: [Vector3<f64>; LEGS] = feet.feet.map(Vector3::from);
    let dirs: [Vector3<f64>; LEGS] = feet.directions.map(Vector3::from);
    let outcomes: [IkOutcome; LEGS] = body.solve_body(&points, &dirs);
    counters.record(&outcomes);
    let set = joint_targets(&outcomes, hold);
    let mut msg = JointTargets::default();
    for (leg, held) in hold.iter_mut().enumerate() {
        let q = set.leg(leg).unwrap_or(*held);
        msg.angles[leg].copy_from_slice(&q.0[..JOINTS_PER_LEG]);
        let (status, bits) = match set.status[leg] {
            LegStatus::Solved => (IkStatus::Solved, 0),
            LegStatus::Clamped(r) => (IkStatus::Clamped, clamp_bits(r)),
            LegStatus::Held(_) => (IkStatus::Rejected, 0),
        };
        if status != IkStatus::Rejected {
            *held = q;
        }
        msg.ik_status[leg] = status.code();
        msg.clamp_flags[leg] = bits;
    }
    msg
}

/// The held angles before the first sample: the standing pose (the default foot points,
/// feet straight down); a leg whose standing pose does not solve holds all zeros. Pure: the
/// process and the replay pipeline share it.
pub fn standing_hold(body: &Body, robot: &rt_config::RobotConfig) -> [JointAngles; LEGS] {
    let standing = crate::default_foot_points(robot);
    let down = Vector3::new(0.0, 0.0, -1.0);
    let outcomes = body.solve_body(&standing, &[down; LEGS]);
    core::array::from_fn(|leg| match outcomes[leg] {
        IkOutcome::Solved(q) | IkOutcome::Clamped { angles: q, .. } => q,
        IkOutcome::Rejected(_) => JointAngles([0.0; JOINTS_PER_LEG]),
    })
}

/// Runs the IK process until SIGTERM/SIGINT or `--duration`.
///
/// # Errors
/// Set-up failures; once running, bad samples are counted, not fatal.
pub fn run(args: IkArgs) -> Result<(), IkProcessError> {
    let (cfg, _) =
        rt_config::Config::resolve(args.config.as_deref()).map_err(IkProcessError::Config)?;
    let instance = match args.instance {
        Some(i) => i,
        None => ipc::instance_from_env().map_err(IkProcessError::Instance)?,
    };
    rt_config::rt::apply(&cfg.rt_for("ik"));
    let body = Body::from_config(&cfg.robot).map_err(IkProcessError::Geometry)?;
    let mut hold = standing_hold(&body, &cfg.robot);

    let node = ipc::create_node::<Ipc>(
        "ik",
        &instance,
        SignalHandlingMode::HandleTerminationRequests,
    )?;
    let feet = ipc::open_publish_subscribe::<Ipc, FootTargets>(&node, &instance)?;
    let feet_rx = ipc::subscriber(&feet)?;
    let feet_wake = ipc::open_event::<Ipc>(&node, &instance, Topic::FootTargets)?;
    let listener = ipc::listener(&feet_wake)?;
    let joints = ipc::open_publish_subscribe::<Ipc, JointTargets>(&node, &instance)?;
    let joints_wake = ipc::open_event::<Ipc>(&node, &instance, Topic::JointTargets)?;
    let mut joints_tx =
        StampedPublisher::new(ipc::publisher(&joints)?, Some(ipc::notifier(&joints_wake)?));
    let mut beats = ipc::HeartbeatTx::open(&node, &instance, ProcessKind::Ik)?;
    let waitset = ipc::waitset::<Ipc>(SignalHandlingMode::HandleTerminationRequests)?;
    let guard = waitset
        .attach_notification(&listener)
        .map_err(|e| IkProcessError::Attach(format!("{e:?}")))?;

    let mut counters = IkCounters::default();
    let mut bad_samples = 0u64;
    let mut send_errors = 0u64;
    let start = ipc::monotonic_ns();
    let end = args
        .duration
        .filter(|d| d.is_finite() && *d >= 0.0)
        .map(|d| start.saturating_add((d * 1e9) as u64));
    let mut last_sample_ns = 0u64;
    let mut last_input_ns = 0u64;
    tracing::info!(instance = %instance, "ik running");
    loop {
        let wake =
            ipc::wait_for_notification(&waitset, &guard, &listener, Duration::from_millis(100))?;
        let now = ipc::monotonic_ns();
        match wake {
            Wake::TerminationRequest | Wake::Interrupt => break,
            Wake::Notified { .. } => match ipc::latest(&feet_rx) {
                Ok(Some(f)) if f.is_finite() => {
                    let msg = solve_sample(&body, &f, &mut hold, &mut counters);
                    if joints_tx.publish(msg, f.stamp.input_time_ns).is_err() {
                        send_errors += 1;
                    }
                    last_sample_ns = now;
                    last_input_ns = f.stamp.input_time_ns;
                }
                Ok(Some(_)) => bad_samples += 1,
                Ok(None) => {}
                Err(_) => bad_samples += 1,
            },
            Wake::Timeout => {}
        }
        let fresh = now.saturating_sub(last_sample_ns) < 100_000_000;
        let state = if fresh {
            ProcessState::Ready
        } else {
            ProcessState::Degraded
        };
        let errors = bad_samples + send_errors + counters.rejected;
        beats.tick(now, state, errors, last_input_ns);
        if end.is_some_and(|e| now >= e) {
            break;
        }
    }
    beats.beat(
        ProcessState::Stopping,
        bad_samples + send_errors + counters.rejected,
        last_input_ns,
    );
    tracing::info!(
        solved = counters.solved,
        clamped = counters.clamped,
        rejected = counters.rejected,
        bad_samples,
        "ik stopped"
    );
    Ok(())
}

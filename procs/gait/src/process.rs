//! The gait process (`hexapod proc gait`): a fixed period T_s (an iceoryx2 waitset interval,
//! drift-free), one planner step per tick, `FootTargets` published and announced to ik.
//!
//! Safety (ARCHITECTURE.md section 11): a teleop command older than the watchdog limit
//! (default 250 ms) is stale; the planner is then commanded zero velocity, which it reaches
//! within its acceleration limit, and the last body pose is held. A fresh command resumes
//! walking. A heartbeat goes out every 100 ms: `Degraded` while the command is stale.

use std::path::PathBuf;
use std::time::Duration;

use iceoryx2::prelude::*;
use shm_types::ipc::{self, Ipc, StampedPublisher};
use shm_types::{
    FootTargets, Gait, Instance, Pose2, ProcessKind, ProcessState, TeleopCommand, Topic, Twist2,
    LEGS,
};

use crate::{default_feet, GaitKind, GaitOutput, GaitParams, GaitPlanner, MotionCommand};

/// Arguments of `hexapod proc gait`.
#[derive(Debug, Clone, clap::Args)]
pub struct GaitArgs {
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

/// Failure of the gait process.
#[derive(Debug)]
#[non_exhaustive]
pub enum GaitProcessError {
    /// The configuration did not load.
    Config(rt_config::ConfigError),
    /// The configured gait parameters are not usable by the planner.
    Params(String),
    /// The instance name is invalid.
    Instance(shm_types::InstanceNameError),
    /// iceoryx2 failed.
    Ipc(ipc::IpcError),
    /// The periodic tick could not be set up.
    Attach(String),
}

impl core::fmt::Display for GaitProcessError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            GaitProcessError::Config(e) => write!(f, "{e}"),
            GaitProcessError::Params(e) => write!(f, "gait parameters: {e}"),
            GaitProcessError::Instance(e) => write!(f, "invalid instance name: {e}"),
            GaitProcessError::Ipc(e) => write!(f, "iceoryx2: {e}"),
            GaitProcessError::Attach(e) => write!(f, "iceoryx2 waitset interval: {e}"),
        }
    }
}

impl std::error::Error for GaitProcessError {}

impl From<ipc::IpcError> for GaitProcessError {
    fn from(e: ipc::IpcError) -> Self {
        GaitProcessError::Ipc(e)
    }
}

fn gait_kind(g: Gait) -> GaitKind {
    match g {
        Gait::Tripod => GaitKind::Tripod,
        Gait::Ripple => GaitKind::Ripple,
        Gait::Wave => GaitKind::Wave,
    }
}

fn gait_code(g: GaitKind) -> u8 {
    match g {
        GaitKind::Tripod => Gait::Tripod.code(),
        GaitKind::Ripple => Gait::Ripple.code(),
        GaitKind::Wave => Gait::Wave.code(),
    }
}

/// What the planner is commanded for the latest teleop command `cmd` at `now_ns`: the command
/// itself while fresh; zero velocity with the last pose once it is older than `watchdog_ns`
/// (or when there is none). Pure: the process and the replay tests share it.
pub fn command_for(
    cmd: Option<&TeleopCommand>,
    now_ns: u64,
    watchdog_ns: u64,
    standing: MotionCommand,
) -> (MotionCommand, bool) {
    let Some(c) = cmd.filter(|c| c.is_finite()) else {
        return (standing, true);
    };
    let gait = c.gait().map(gait_kind).unwrap_or(standing.gait);
    let mut m = MotionCommand {
        vx: c.vx,
        vy: c.vy,
        yaw_rate: c.yaw_rate,
        height: c.height,
        yaw: c.yaw,
        pitch: c.pitch,
        roll: c.roll,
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
        gait: gait_code(out.gait),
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

/// Runs the gait process until SIGTERM/SIGINT or `--duration`.
///
/// # Errors
/// Set-up failures; once running, bad commands are counted, not fatal.
pub fn run(args: GaitArgs) -> Result<(), GaitProcessError> {
    let (cfg, _) =
        rt_config::Config::resolve(args.config.as_deref()).map_err(GaitProcessError::Config)?;
    let instance = match args.instance {
        Some(i) => i,
        None => ipc::instance_from_env().map_err(GaitProcessError::Instance)?,
    };
    rt_config::rt::apply(&cfg.rt_for("gait"));
    let params = GaitParams::from_config(&cfg.gait);
    let mut planner = GaitPlanner::new(params, default_feet(&cfg.robot))
        .map_err(|e| GaitProcessError::Params(e.to_string()))?;
    let mut standing = MotionCommand::stand(cfg.robot.standing_height_m);
    standing.gait = cfg.gait.default_gait.into();
    let period = Duration::from_secs_f64(cfg.gait.period_s);
    let dt = cfg.gait.period_s;
    let watchdog_ns = u64::from(cfg.safety.teleop_watchdog_ms) * 1_000_000;

    let node = ipc::create_node::<Ipc>(
        "gait",
        &instance,
        SignalHandlingMode::HandleTerminationRequests,
    )?;
    let teleop = ipc::open_publish_subscribe::<Ipc, TeleopCommand>(&node, &instance)?;
    let teleop_rx = ipc::subscriber(&teleop)?;
    let feet = ipc::open_publish_subscribe::<Ipc, FootTargets>(&node, &instance)?;
    let feet_wake = ipc::open_event::<Ipc>(&node, &instance, Topic::FootTargets)?;
    let mut feet_tx =
        StampedPublisher::new(ipc::publisher(&feet)?, Some(ipc::notifier(&feet_wake)?));
    let mut beats = ipc::HeartbeatTx::open(&node, &instance, ProcessKind::Gait)?;
    let waitset = ipc::waitset::<Ipc>(SignalHandlingMode::HandleTerminationRequests)?;
    let tick = waitset
        .attach_interval(period)
        .map_err(|e| GaitProcessError::Attach(format!("{e:?}")))?;

    let start = ipc::monotonic_ns();
    let end = args
        .duration
        .filter(|d| d.is_finite() && *d >= 0.0)
        .map(|d| start.saturating_add((d * 1e9) as u64));
    let mut last: Option<TeleopCommand> = None;
    let mut bad_commands = 0u64;
    let mut send_errors = 0u64;
    let mut steps = 0u64;
    let mut stale = true;
    tracing::info!(instance = %instance, period_ms = cfg.gait.period_s * 1e3, "gait running");
    let result = waitset.wait_and_process(|id| {
        if !id.has_event_from(&tick) {
            return CallbackProgression::Continue;
        }
        let now = ipc::monotonic_ns();
        match ipc::latest(&teleop_rx) {
            Ok(Some(c)) if c.is_finite() && c.gait().is_ok() => last = Some(c),
            Ok(Some(_)) | Err(_) => bad_commands += 1,
            Ok(None) => {}
        }
        let (cmd, is_stale) = command_for(last.as_ref(), now, watchdog_ns, standing);
        if is_stale != stale {
            stale = is_stale;
            // Not the real-time bus: a transition log line per watchdog change is fine here.
            tracing::info!(stale, "teleop watchdog");
        }
        let out = planner.step(&cmd, dt);
        steps += 1;
        let input = last.map(|c| c.stamp.input_time_ns).unwrap_or(0);
        if feet_tx.publish(foot_targets(&out), input).is_err() {
            send_errors += 1;
        }
        let state = if stale {
            ProcessState::Degraded
        } else {
            ProcessState::Ready
        };
        beats.tick(now, state, bad_commands + send_errors, input);
        if end.is_some_and(|e| now >= e) {
            return CallbackProgression::Stop;
        }
        CallbackProgression::Continue
    });
    if let Err(e) = result {
        tracing::warn!(error = ?e, "gait waitset ended with an error");
    }
    beats.beat(ProcessState::Stopping, bad_commands + send_errors, 0);
    tracing::info!(steps, bad_commands, send_errors, "gait stopped");
    Ok(())
}

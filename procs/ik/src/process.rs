//! The IK process (`hexapod proc ik`): the [`IkNode`] woken by every new `FootTargets` sample
//! (an iceoryx2 event, no polling); it publishes `JointTargets` at once, announced to the bus.
//! The heartbeat reports `Degraded` while gait is silent (no sample for 100 ms). While no
//! sample comes, it still hands its last joint targets to readers that start late (a
//! restarted gait resumes from them).
//!
//! # Swap (`hexapod swap ik`)
//!
//! The IK is a function of each sample; its one piece of state is the angles a leg holds
//! when its target is refused (the last accepted ones). A swap candidate
//! (`HEXAPOD_SWAP_FROM` set) starts with the old process's last joint targets as those held
//! angles, solves every sample without publishing, and watches the heartbeats for the old
//! process's `Stopping` beat (or its silence for [`PREDECESSOR_SILENCE_NS`]). Then it
//! publishes at once its solution of the newest sample, unless the old process already
//! published exactly those angles, and every sample from then on. So the bus sees no gap
//! and at most one repeated sample, and the angles are continuous (the same code solves the
//! same sample; a new build's solution takes over at one sample).

use hexapod_node::{Flow, Health, NodeArgs, NodeError, Process, Wake};
use shm_types::ipc;
use shm_types::{FootTargets, Heartbeat, JointTargets, ProcessKind, ProcessState, Topic};

use crate::node::IkNode;

/// Gait is silent after this long without a sample, ns.
const SILENT_NS: u64 = 100_000_000;

/// A standby takes over when no heartbeat of another IK process came for this long, ns
/// (three heartbeat periods).
pub const PREDECESSOR_SILENCE_NS: u64 = 300_000_000;

/// How often a standby looks at the heartbeats, ns.
const STANDBY_POLL_NS: u64 = 1_000_000;

/// Arguments of `hexapod proc ik`.
#[derive(Debug, Clone, clap::Args)]
pub struct IkArgs {
    /// The arguments every process takes.
    #[command(flatten)]
    pub node: NodeArgs,
}

/// Runs the IK process until SIGTERM/SIGINT or `--duration`.
///
/// # Errors
/// Set-up failures; once running, bad samples are counted, not fatal.
pub fn run(args: IkArgs) -> Result<(), NodeError> {
    let mut p = Process::start(ProcessKind::Ik, &args.node)?;
    let mut ik = IkNode::new(&p.config().robot).map_err(|e| NodeError::setup("geometry", e))?;
    let feet = p.subscriber::<FootTargets>()?;
    let wake = p.listener(Topic::FootTargets)?;
    let mut joints_tx = p.publisher::<JointTargets>(true)?;
    let pid = std::process::id();
    // A standby: the old process's joint targets and heartbeats.
    let mut standby = if hexapod_node::supervised::swap_from().is_some() {
        tracing::info!("ik standing by for a hand-over");
        Some(Standby {
            joints: p.subscriber::<JointTargets>()?,
            beats: p.subscriber::<Heartbeat>()?,
            heard: hexapod_node::clock::now_ns(),
            seeded: false,
        })
    } else {
        None
    };
    let (mut other_errors, mut last_sample_ns, mut input_ns) = (0u64, 0u64, 0u64);
    // The newest solution and the input time it carries, kept while standing by.
    let mut pending: Option<(JointTargets, u64)> = None;
    tracing::info!("ik running");
    p.run_on_event(&wake, |w, now, health| {
        let mut solved = None;
        if w == Wake::Event {
            match ipc::latest(&feet) {
                Ok(Some(f)) => {
                    if let Some(j) = ik.on_feet(&f) {
                        solved = Some((j, f.stamp.input_time_ns));
                        last_sample_ns = now;
                        input_ns = f.stamp.input_time_ns;
                    }
                }
                Ok(None) => {}
                Err(_) => other_errors += 1,
            }
        }
        if let Some(sb) = &mut standby {
            if solved.is_some() {
                pending = solved.take();
            }
            if sb.predecessor_gone(&mut ik, pid, now) {
                // Publish the newest solution unless the old process sent exactly it.
                let last_old = ipc::latest(&sb.joints).ok().flatten();
                if let Some((j, input)) = pending.take() {
                    if last_old.is_none_or(|o| o.angles != j.angles) {
                        solved = Some((j, input));
                    }
                }
                tracing::info!("ik took over");
                standby = None;
            }
        }
        if let Some((j, input)) = solved {
            if joints_tx.publish(j, input).is_err() {
                other_errors += 1;
            }
        } else if w == Wake::Idle && !joints_tx.update_connections() {
            other_errors += 1;
        }
        *health = Health {
            state: if standby.is_some() || now.saturating_sub(last_sample_ns) < SILENT_NS {
                ProcessState::Ready
            } else {
                ProcessState::Degraded
            },
            errors: ik.errors() + other_errors,
            input_time_ns: input_ns,
        };
        if standby.is_some() {
            Flow::WakeAt(now.saturating_add(STANDBY_POLL_NS))
        } else {
            Flow::Continue
        }
    })?;
    let c = *ik.counters();
    tracing::info!(
        solved = c.solved,
        clamped = c.clamped,
        rejected = c.rejected,
        bad_samples = ik.bad_samples(),
        "ik stopped"
    );
    p.finish();
    Ok(())
}

/// What a standing-by IK process watches.
struct Standby {
    joints: iceoryx2::port::subscriber::Subscriber<ipc::Ipc, JointTargets, ()>,
    beats: iceoryx2::port::subscriber::Subscriber<ipc::Ipc, Heartbeat, ()>,
    /// When another IK process's heartbeat last came (the start before any).
    heard: u64,
    /// The held angles were taken from the old process's joint targets.
    seeded: bool,
}

impl Standby {
    /// Reads the heartbeats (and, once, the old process's joint targets into `ik`); true when
    /// the IK process this one replaces beat `Stopping` or has been silent too long.
    fn predecessor_gone(&mut self, ik: &mut IkNode, pid: u32, now: u64) -> bool {
        if !self.seeded {
            if let Ok(Some(j)) = ipc::latest(&self.joints) {
                ik.seed(&j);
                self.seeded = true;
            }
        }
        let mut stopping = false;
        while let Ok(Some(b)) = self.beats.receive() {
            if b.pid != pid && b.kind() == Ok(ProcessKind::Ik) {
                self.heard = now;
                stopping |= b.state() == Ok(ProcessState::Stopping);
            }
        }
        stopping || now.saturating_sub(self.heard) > PREDECESSOR_SILENCE_NS
    }
}

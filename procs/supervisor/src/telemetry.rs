//! What the supervisor reads from shared memory: heartbeats (readiness and liveness), message
//! rates, bus statistics and the applied motion, plus the dead-node cleanup.
//!
//! [`Telemetry`] is the shell's interface to it; [`IceoryxTelemetry`] implements it on the
//! iceoryx2 services of one instance (through the `shm-types` helpers), [`NoTelemetry`] for
//! process sets that publish nothing (tests around plain programs).
//!
//! Rates come from sequence numbers, not from counting received samples: every publisher
//! numbers its samples 1, 2, 3, ..., so the rate over a window is `Δseq / Δpublish_time` of the
//! newest samples, exact even when the supervisor's short queues overwrite samples between two
//! reads. A sequence number going down means the publisher restarted; the window starts over.
//! Each topic's rate is attributed to the kind of process that publishes it (teleop →
//! `teleop_command`, gait → `foot_targets`, ik → `joint_targets`, bus → `servo_feedback` and
//! `bus_stats`), known from the heartbeats.

use std::collections::{BTreeMap, HashMap, VecDeque};
use std::time::{Duration, Instant};

use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::{Node, SignalHandlingMode};
use shm_types::ipc::{self, Ipc};
use shm_types::{
    BusStats, FootTargets, Heartbeat, Instance, JointTargets, Message, ProcessKind, ServoFeedback,
    TeleopCommand, JOINTS_PER_LEG, LEGS, NOT_AVAILABLE_US, NO_COUNTS,
};

use crate::control::{BusReport, JointsReport, MotionReport, TrackingReport};
use crate::engine::{Beat, BeatState};

/// The shell's view of shared memory.
pub trait Telemetry {
    /// Reads everything that arrived and hands each heartbeat (sender PID, beat) to `beats`.
    fn poll(&mut self, now: Instant, beats: &mut dyn FnMut(u32, Beat));

    /// Removes the iceoryx2 resources of dead nodes.
    fn cleanup_dead_nodes(&mut self);

    /// Message rates (topic → Hz) of what process `pid` publishes.
    fn rates(&self, _pid: u32) -> BTreeMap<String, f64> {
        BTreeMap::new()
    }

    /// Errors process `pid` reported in its last heartbeat.
    fn errors(&self, _pid: u32) -> Option<u64> {
        None
    }

    /// The latest bus statistics.
    fn bus(&self) -> Option<BusReport> {
        None
    }

    /// The motion gait last applied.
    fn motion(&self) -> Option<MotionReport> {
        None
    }

    /// Every joint's measured position.
    fn joints(&self) -> Option<JointsReport> {
        None
    }
}

/// No shared memory at all: no heartbeats, nothing to clean.
#[derive(Debug, Clone, Copy, Default)]
pub struct NoTelemetry;

impl Telemetry for NoTelemetry {
    fn poll(&mut self, _now: Instant, _beats: &mut dyn FnMut(u32, Beat)) {}

    fn cleanup_dead_nodes(&mut self) {}
}

/// Converts a heartbeat's state code into the engine's view; unknown codes are `None`.
pub fn beat_of(hb: &Heartbeat) -> Option<Beat> {
    let state = match hb.state().ok()? {
        shm_types::ProcessState::Starting => BeatState::Starting,
        shm_types::ProcessState::Ready => BeatState::Ready,
        shm_types::ProcessState::Degraded => BeatState::Degraded,
        shm_types::ProcessState::Stopping => BeatState::Stopping,
    };
    Some(Beat {
        state,
        seq: hb.stamp.seq,
    })
}

/// Window of the rate and latency estimates.
const WINDOW: Duration = Duration::from_secs(2);

/// Rate of one publisher from its sequence numbers over a sliding window.
#[derive(Debug, Clone, Default)]
pub struct SeqRate {
    /// (publish time ns, seq), oldest first.
    points: VecDeque<(u64, u64)>,
}

impl SeqRate {
    /// Records the newest sample's stamp.
    pub fn record(&mut self, publish_time_ns: u64, seq: u64) {
        if let Some(&(t, s)) = self.points.back() {
            if seq < s || publish_time_ns < t {
                self.points.clear();
            } else if seq == s {
                return;
            }
        }
        self.points.push_back((publish_time_ns, seq));
        let window_ns = u64::try_from(WINDOW.as_nanos()).unwrap_or(u64::MAX);
        while let (Some(&(t0, _)), Some(&(t1, _))) = (self.points.front(), self.points.back()) {
            if self.points.len() > 2 && t1.saturating_sub(t0) > window_ns {
                self.points.pop_front();
            } else {
                break;
            }
        }
    }

    /// Samples per second over the window, if two samples span a positive time.
    pub fn hz(&self) -> Option<f64> {
        let (&(t0, s0), &(t1, s1)) = (self.points.front()?, self.points.back()?);
        let dt = t1.checked_sub(t0).filter(|&d| d > 0)?;
        #[allow(clippy::cast_precision_loss)]
        let hz = (s1 - s0) as f64 / (dt as f64 * 1e-9);
        hz.is_finite().then_some(hz)
    }

    /// Whether the newest sample is older than `limit` at `now_ns`.
    fn stale(&self, now_ns: u64, limit: Duration) -> bool {
        let limit_ns = u64::try_from(limit.as_nanos()).unwrap_or(u64::MAX);
        self.points
            .back()
            .is_none_or(|&(t, _)| now_ns.saturating_sub(t) > limit_ns)
    }
}

/// Servo degrees per position count (48496 counts a turn, register 3).
const DEG_PER_COUNT: f64 = 360.0 / 48_496.0;
/// Most readings kept in the tracking window (30 servos at 200 Hz for 2 s is 12 000; the
/// supervisor sees only the feedback samples it polls, far fewer).
const TRACKING_MAX: usize = 16_384;

/// The tracking-error window: each position read once, against the target last written to
/// the same servo before it (see [`TrackingReport`]).
#[derive(Debug, Default)]
struct Tracking {
    last_seq: u64,
    /// (when seen, servo index, |error| degrees), oldest first.
    errors: VecDeque<(Instant, usize, f64)>,
}

impl Tracking {
    /// Takes the readings of `f` made in the bus's last cycle (`cycle_us` long): older ones
    /// were taken against an older target, or already counted.
    fn record(&mut self, now: Instant, f: &ServoFeedback, running: bool, cycle_us: u32) {
        while self
            .errors
            .front()
            .is_some_and(|&(t, _, _)| now.saturating_duration_since(t) > WINDOW)
        {
            self.errors.pop_front();
        }
        if f.stamp.seq == self.last_seq || !running || cycle_us == 0 {
            return;
        }
        self.last_seq = f.stamp.seq;
        for i in 0..f.position.len() {
            if f.position_age_us[i] >= cycle_us || f.target[i] == NO_COUNTS {
                continue;
            }
            let e = f64::from(f.position[i].abs_diff(f.target[i])) * DEG_PER_COUNT;
            if self.errors.len() == TRACKING_MAX {
                self.errors.pop_front();
            }
            self.errors.push_back((now, i, e));
        }
    }

    fn report(&self) -> Option<TrackingReport> {
        let &(_, worst_i, max_deg) = self.errors.iter().max_by(|a, b| a.2.total_cmp(&b.2))?;
        let mut v: Vec<f64> = self.errors.iter().map(|&(_, _, e)| e).collect();
        v.sort_unstable_by(f64::total_cmp);
        #[allow(
            clippy::cast_possible_truncation,
            clippy::cast_sign_loss,
            clippy::cast_precision_loss
        )]
        let at = |q: f64| v[((q * v.len() as f64).ceil() as usize).clamp(1, v.len()) - 1];
        Some(TrackingReport {
            readings: v.len(),
            window_s: WINDOW.as_secs_f64(),
            p50_deg: at(0.5),
            p90_deg: at(0.9),
            max_deg,
            worst: (worst_i / JOINTS_PER_LEG + 1, worst_i % JOINTS_PER_LEG + 1),
        })
    }
}

/// Percentile `q` (0..=1) of `values` (nearest rank); `None` when empty.
pub fn percentile(values: &mut [u32], q: f64) -> Option<u32> {
    if values.is_empty() {
        return None;
    }
    values.sort_unstable();
    #[allow(
        clippy::cast_possible_truncation,
        clippy::cast_sign_loss,
        clippy::cast_precision_loss
    )]
    let rank = ((q.clamp(0.0, 1.0) * values.len() as f64).ceil() as usize).max(1);
    values.get(rank - 1).copied()
}

struct Topic<M: Message> {
    name: &'static str,
    producer: ProcessKind,
    rx: Subscriber<Ipc, M, ()>,
    rate: SeqRate,
}

impl<M: Message> Topic<M> {
    fn open(
        node: &Node<Ipc>,
        instance: &Instance,
        name: &'static str,
        producer: ProcessKind,
    ) -> Result<Self, ipc::IpcError> {
        let service = ipc::open_publish_subscribe::<Ipc, M>(node, instance)?;
        Ok(Self {
            name,
            producer,
            rx: ipc::subscriber(&service)?,
            rate: SeqRate::default(),
        })
    }

    /// Drains the queue; records the newest stamp; returns the newest sample.
    fn poll(&mut self) -> Option<M> {
        match ipc::latest(&self.rx) {
            Ok(Some(m)) => {
                let s = m.stamp();
                self.rate.record(s.publish_time_ns, s.seq);
                Some(m)
            }
            Ok(None) | Err(_) => None,
        }
    }
}

#[derive(Debug, Clone, Copy)]
struct PidInfo {
    kind: Option<ProcessKind>,
    errors: u64,
    last_seen: Instant,
}

/// Telemetry over the iceoryx2 services of one instance.
pub struct IceoryxTelemetry {
    node: Node<Ipc>,
    heartbeats: Subscriber<Ipc, Heartbeat, ()>,
    bus_stats: Subscriber<Ipc, BusStats, ()>,
    bus_rate: SeqRate,
    teleop: Topic<TeleopCommand>,
    feet: Topic<FootTargets>,
    joints: Topic<JointTargets>,
    feedback: Topic<ServoFeedback>,
    pids: HashMap<u32, PidInfo>,
    last_bus: Option<BusStats>,
    last_bus_at: Option<Instant>,
    latency_us: VecDeque<(Instant, u32)>,
    last_feet: Option<FootTargets>,
    last_feet_at: Option<Instant>,
    last_feedback: Option<ServoFeedback>,
    tracking: Tracking,
    joint_config: Option<[[rt_config::JointConfig; JOINTS_PER_LEG]; LEGS]>,
    receive_errors: u64,
    unknown_states: u64,
}

impl std::fmt::Debug for IceoryxTelemetry {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("IceoryxTelemetry")
            .field("pids", &self.pids.len())
            .field("receive_errors", &self.receive_errors)
            .finish_non_exhaustive()
    }
}

impl IceoryxTelemetry {
    /// Converts the servos' position reads to joint angles with `robot`'s joint calibration,
    /// for [`Telemetry::joints`] (without it, no joint report).
    pub fn with_joints(mut self, robot: &rt_config::RobotConfig) -> Self {
        self.joint_config = Some(core::array::from_fn(|leg| robot.legs[leg].joints));
        self
    }

    /// Opens (or creates) the services of `instance` as the node `supervisor`. Signal handling
    /// stays with the supervisor (iceoryx2's own handlers are disabled). Must be used on the
    /// thread that created it (iceoryx2 ports are not `Send`).
    ///
    /// # Errors
    /// [`ipc::IpcError`] when a service cannot be opened (e.g. another build of the messages
    /// with a different layout holds it).
    pub fn open(instance: &Instance) -> Result<Self, ipc::IpcError> {
        let node = ipc::create_node::<Ipc>("supervisor", instance, SignalHandlingMode::Disabled)?;
        let hb = ipc::open_publish_subscribe::<Ipc, Heartbeat>(&node, instance)?;
        let heartbeats = ipc::subscriber(&hb)?;
        let bs = ipc::open_publish_subscribe::<Ipc, BusStats>(&node, instance)?;
        let bus_stats = ipc::subscriber(&bs)?;
        let teleop = Topic::open(&node, instance, "teleop_command", ProcessKind::Teleop)?;
        let feet = Topic::open(&node, instance, "foot_targets", ProcessKind::Gait)?;
        let joints = Topic::open(&node, instance, "joint_targets", ProcessKind::Ik)?;
        let feedback = Topic::open(&node, instance, "servo_feedback", ProcessKind::Bus)?;
        Ok(Self {
            node,
            heartbeats,
            bus_stats,
            bus_rate: SeqRate::default(),
            teleop,
            feet,
            joints,
            feedback,
            pids: HashMap::new(),
            last_bus: None,
            last_bus_at: None,
            latency_us: VecDeque::new(),
            last_feet: None,
            last_feedback: None,
            tracking: Tracking::default(),
            joint_config: None,
            last_feet_at: None,
            receive_errors: 0,
            unknown_states: 0,
        })
    }

    /// Receive errors so far (broken connections), and heartbeats with an unknown state code.
    pub fn error_counts(&self) -> (u64, u64) {
        (self.receive_errors, self.unknown_states)
    }

    /// The iceoryx2 node of the supervisor.
    pub fn node(&self) -> &Node<Ipc> {
        &self.node
    }
}

impl Telemetry for IceoryxTelemetry {
    fn poll(&mut self, now: Instant, beats: &mut dyn FnMut(u32, Beat)) {
        // Heartbeats: every one counts (readiness, liveness), so drain the whole queue.
        for _ in 0..1024 {
            match self.heartbeats.receive() {
                Ok(Some(sample)) => {
                    let hb = *sample.payload();
                    drop(sample);
                    let info = self.pids.entry(hb.pid).or_insert(PidInfo {
                        kind: None,
                        errors: 0,
                        last_seen: now,
                    });
                    info.kind = hb.kind().ok();
                    info.errors = hb.errors;
                    info.last_seen = now;
                    match beat_of(&hb) {
                        Some(beat) => beats(hb.pid, beat),
                        None => self.unknown_states += 1,
                    }
                }
                Ok(None) => break,
                Err(_) => {
                    self.receive_errors += 1;
                    break;
                }
            }
        }
        // Bus statistics: every input's latency goes into the percentile window.
        for _ in 0..1024 {
            match self.bus_stats.receive() {
                Ok(Some(sample)) => {
                    let s = *sample.payload();
                    drop(sample);
                    self.bus_rate.record(s.stamp.publish_time_ns, s.stamp.seq);
                    for (_, us) in s.inputs_on_wire() {
                        self.latency_us.push_back((now, us));
                    }
                    self.last_bus = Some(s);
                    self.last_bus_at = Some(now);
                }
                Ok(None) => break,
                Err(_) => {
                    self.receive_errors += 1;
                    break;
                }
            }
        }
        while self
            .latency_us
            .front()
            .is_some_and(|&(t, _)| now.saturating_duration_since(t) > WINDOW)
        {
            self.latency_us.pop_front();
        }
        self.teleop.poll();
        if let Some(f) = self.feet.poll() {
            self.last_feet = Some(f);
            self.last_feet_at = Some(now);
        }
        self.joints.poll();
        if let Some(f) = self.feedback.poll() {
            let running = self
                .last_bus
                .is_some_and(|s| s.state() == Ok(shm_types::BusState::Running));
            let cycle_us = self.last_bus.map_or(0, |s| s.cycle_time_last_us);
            self.tracking.record(now, &f, running, cycle_us);
            self.last_feedback = Some(f);
        }
        // Forget processes not heard of for a long time (their PIDs may be reused).
        self.pids
            .retain(|_, p| now.saturating_duration_since(p.last_seen) < Duration::from_secs(60));
    }

    fn cleanup_dead_nodes(&mut self) {
        match ipc::cleanup_dead_nodes::<Ipc>() {
            Ok(nodes) => {
                for n in nodes {
                    match n.result {
                        Ok(()) => {
                            tracing::info!(node = %n.name, pid = ?n.pid, "removed dead iceoryx2 node")
                        }
                        Err(e) => {
                            tracing::warn!(node = %n.name, pid = ?n.pid, error = ?e, "cannot remove dead iceoryx2 node")
                        }
                    }
                }
            }
            Err(e) => tracing::warn!(error = ?e, "cannot list iceoryx2 nodes"),
        }
    }

    fn rates(&self, pid: u32) -> BTreeMap<String, f64> {
        let mut out = BTreeMap::new();
        let Some(kind) = self.pids.get(&pid).and_then(|p| p.kind) else {
            return out;
        };
        let now_ns = ipc::monotonic_ns();
        let mut add = |name: &str, producer: ProcessKind, rate: &SeqRate| {
            if producer == kind {
                let hz = if rate.stale(now_ns, Duration::from_secs(1)) {
                    0.0
                } else {
                    rate.hz().unwrap_or(0.0)
                };
                out.insert(name.to_owned(), hz);
            }
        };
        add(self.teleop.name, self.teleop.producer, &self.teleop.rate);
        add(self.feet.name, self.feet.producer, &self.feet.rate);
        add(self.joints.name, self.joints.producer, &self.joints.rate);
        add(
            self.feedback.name,
            self.feedback.producer,
            &self.feedback.rate,
        );
        add("bus_stats", ProcessKind::Bus, &self.bus_rate);
        out
    }

    fn errors(&self, pid: u32) -> Option<u64> {
        self.pids.get(&pid).map(|p| p.errors)
    }

    fn bus(&self) -> Option<BusReport> {
        let s = self.last_bus?;
        let bus_age_ms = self
            .last_bus_at
            .map(|t| Instant::now().saturating_duration_since(t).as_secs_f64() * 1e3);
        let mut lat: Vec<u32> = self.latency_us.iter().map(|&(_, v)| v).collect();
        let p50 = percentile(&mut lat, 0.50).map(|us| f64::from(us) * 1e-3);
        let p99 = percentile(&mut lat, 0.99).map(|us| f64::from(us) * 1e-3);
        let mut faults = BTreeMap::new();
        for (k, v) in [
            ("crc_errors", s.crc_errors),
            ("timeouts", s.timeouts),
            ("retries", s.retries),
            ("clamps", s.clamps),
            ("rule_violations", s.rule_violations),
            ("collisions", s.collisions),
            ("missed_cycles", s.missed_cycles),
        ] {
            faults.insert(k.to_owned(), v);
        }
        let ids_of = |mask: u32| -> Vec<u8> {
            (0..32)
                .filter(|i| mask & (1 << i) != 0)
                .map(|i: usize| {
                    self.joint_config
                        .as_ref()
                        .and_then(|c| c.get(i / JOINTS_PER_LEG)?.get(i % JOINTS_PER_LEG))
                        .map_or(i as u8 + 1, |j| j.servo_id)
                })
                .collect()
        };
        Some(BusReport {
            servos_offline: ids_of(s.offline_mask),
            servos_tripped: ids_of(self.last_feedback.map_or(0, |f| f.protection_tripped())),
            state: s
                .state()
                .map_or_else(|e| e.to_string(), |st| st.name().to_owned()),
            cycles: s.cycles,
            cycle_ms: f64::from(s.cycle_time_last_us) * 1e-3,
            cycle_mean_ms: f64::from(s.cycle_time_mean_us) * 1e-3,
            cycle_hz: self.bus_rate.hz(),
            latency_p50_ms: p50,
            latency_p99_ms: p99,
            faults,
            age_ms: bus_age_ms,
            stale: crate::control::is_stale(bus_age_ms),
        })
    }

    fn joints(&self) -> Option<JointsReport> {
        let f = self.last_feedback?;
        let cfg = self.joint_config.as_ref()?;
        let mut read = 0;
        let mut oldest_us = 0u32;
        let angles_deg = (0..LEGS)
            .map(|leg| {
                (0..JOINTS_PER_LEG)
                    .map(|j| {
                        let i = leg * JOINTS_PER_LEG + j;
                        let age = f.position_age_us[i];
                        (age != NOT_AVAILABLE_US).then(|| {
                            read += 1;
                            oldest_us = oldest_us.max(age);
                            cfg[leg][j].counts_to_theta(f.position[i]).to_degrees()
                        })
                    })
                    .collect()
            })
            .collect();
        Some(JointsReport {
            angles_deg,
            read,
            oldest_ms: (read > 0).then(|| f64::from(oldest_us) * 1e-3),
            tracking: self.tracking.report(),
        })
    }

    fn motion(&self) -> Option<MotionReport> {
        let f = self.last_feet?;
        Some(MotionReport {
            gait: f
                .gait()
                .map_or_else(|e| e.to_string(), |g| g.name().to_owned()),
            vx_mps: f.velocity.vx,
            vy_mps: f.velocity.vy,
            yaw_rate_radps: f.velocity.yaw_rate,
            x_m: f.odometry.x,
            y_m: f.odometry.y,
            yaw_rad: f.odometry.yaw,
            age_ms: self
                .last_feet_at
                .map(|t| Instant::now().saturating_duration_since(t).as_secs_f64() * 1e3),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn tracking_counts_each_fresh_reading_once_against_its_target() {
        let mut t = Tracking::default();
        let now = Instant::now();
        let mut f = ServoFeedback::default();
        f.stamp.seq = 1;
        // Servo 0 read 1 ms ago, 100 counts off; servo 7 read 2 ms ago, 1000 off; servo 3
        // read long ago (an older target's reading); the others never read.
        for (i, age, pos) in [(0, 1_000, 20_100), (7, 2_000, 21_000), (3, 50_000, 30_000)] {
            f.position[i] = pos;
            f.position_age_us[i] = age;
            f.target[i] = 20_000;
        }
        t.record(now, &f, true, 6_000);
        t.record(now, &f, true, 6_000); // the same sample again
        let r = t.report().expect("two readings");
        assert_eq!(r.readings, 2);
        assert!((r.max_deg - 1000.0 * DEG_PER_COUNT).abs() < 1e-9);
        assert!((r.p50_deg - 100.0 * DEG_PER_COUNT).abs() < 1e-9);
        assert_eq!(r.worst, (2, 3), "servo 7 is leg 2 joint 3");
        // Not while the bus is not running.
        f.stamp.seq = 2;
        t.record(now, &f, false, 6_000);
        assert_eq!(t.report().unwrap().readings, 2);
        // Readings leave the window.
        f.stamp.seq = 3;
        t.record(now + WINDOW * 2, &f, false, 6_000);
        assert_eq!(t.report(), None);
    }

    #[test]
    fn seq_rate_is_exact_despite_gaps() {
        let mut r = SeqRate::default();
        assert_eq!(r.hz(), None);
        // 100 Hz publisher, read only every 7th sample.
        for k in (1..=200u64).step_by(7) {
            r.record(k * 10_000_000, k);
        }
        let hz = r.hz().unwrap();
        assert!((hz - 100.0).abs() < 1e-6, "{hz}");
    }

    #[test]
    fn seq_rate_restarts_when_the_publisher_does() {
        let mut r = SeqRate::default();
        for k in 1..=50u64 {
            r.record(k * 10_000_000, k);
        }
        // Restarted publisher: seq back to 1, at 20 Hz.
        for k in 1..=10u64 {
            r.record(1_000_000_000 + k * 50_000_000, k);
        }
        let hz = r.hz().unwrap();
        assert!((hz - 20.0).abs() < 1e-6, "{hz}");
    }

    #[test]
    fn seq_rate_window_slides() {
        let mut r = SeqRate::default();
        // 10 Hz for 10 s, then 100 Hz for 3 s: the window sees only the recent rate.
        let mut seq = 0;
        let mut t = 0u64;
        for _ in 0..100 {
            seq += 1;
            t += 100_000_000;
            r.record(t, seq);
        }
        for _ in 0..300 {
            seq += 1;
            t += 10_000_000;
            r.record(t, seq);
        }
        let hz = r.hz().unwrap();
        assert!((hz - 100.0).abs() < 1.0, "{hz}");
        assert!(!r.stale(t, Duration::from_secs(1)));
        assert!(r.stale(t + 2_000_000_000, Duration::from_secs(1)));
    }

    #[test]
    fn percentiles_by_nearest_rank() {
        let mut v: Vec<u32> = (1..=100).rev().collect();
        assert_eq!(percentile(&mut v, 0.5), Some(50));
        assert_eq!(percentile(&mut v, 0.99), Some(99));
        assert_eq!(percentile(&mut v, 1.0), Some(100));
        assert_eq!(percentile(&mut v, 0.0), Some(1));
        assert_eq!(percentile(&mut [], 0.5), None);
        assert_eq!(percentile(&mut [7], f64::NAN), Some(7));
    }

    #[test]
    fn heartbeat_states_map_to_beats() {
        let hb = Heartbeat::new(ProcessKind::Gait, 7, shm_types::ProcessState::Degraded);
        assert_eq!(
            beat_of(&hb),
            Some(Beat {
                state: BeatState::Degraded,
                seq: 0
            })
        );
        let mut bad = hb;
        bad.state = 200;
        assert_eq!(beat_of(&bad), None);
    }
}

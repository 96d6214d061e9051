//! `hexapod sim walk --out FILE`: the MCAP of a virtual-time run, with the channels of a live
//! recording made by the same code ([`Observer`], [`Telemetry`], [`crate::record`]), and the
//! simulated time as the clock.
//!
//! The caller hands over, after every bus cycle, what the processes would have published by
//! then ([`Cycle`]): the newest teleop command, foot targets and joint targets (already stamped
//! by the pipeline; each is logged once, when its sequence number is new), and the bus's
//! feedback and statistics, the truth and the IMU readings (stamped here, as the bus and
//! servo-sim processes stamp theirs when they publish). Log times are ns of simulated time
//! (since power-up), so Foxglove shows the run from 1970-01-01 00:00:00; the truth is logged
//! every [`TRUTH_PERIOD_NS`], the rate servo-sim publishes it at. What a virtual-time run does
//! not have: `/log` (no process logs) and every sample a cycle superseded (an observer of the
//! live set may miss samples too).

use std::path::{Path, PathBuf};

use shm_types::{
    BusStats, FootTargets, Imu, JointTargets, Sequencer, ServoFeedback, SimTruth, TeleopCommand,
};

use crate::observe::Observer;
use crate::record::{self, RecordError, Recording};
use crate::telemetry::Telemetry;
use crate::view::View;

/// Period of `/sim/truth` (and the truth on `/tf`), ns of simulated time: servo-sim's 100 Hz.
pub const TRUTH_PERIOD_NS: u64 = 10_000_000;

/// What the processes published by the end of one bus cycle.
#[derive(Debug, Clone, Copy)]
pub struct Cycle<'a> {
    /// Virtual time, ns since power-up.
    pub now_ns: u64,
    /// The newest teleop command (stamped).
    pub command: Option<&'a TeleopCommand>,
    /// The newest foot targets (stamped).
    pub feet: Option<&'a FootTargets>,
    /// The newest joint targets (stamped).
    pub joints: Option<&'a JointTargets>,
    /// The bus's servo feedback after the cycle (unstamped).
    pub feedback: &'a ServoFeedback,
    /// The bus's statistics after the cycle (unstamped).
    pub bus: &'a BusStats,
    /// `input_time_ns` of the joint targets the bus used.
    pub bus_input_time_ns: u64,
    /// The ground truth after the cycle (unstamped).
    pub truth: Option<&'a SimTruth>,
    /// The IMU readings since the last cycle, oldest first (unstamped).
    pub imu: &'a [Imu],
}

/// Why the offline recording failed.
#[derive(Debug)]
#[non_exhaustive]
pub enum OfflineError {
    /// The configured robot is unusable.
    Geometry(hexapod_ik::BodyError),
    /// The channels could not be created.
    Channels(crate::telemetry::TelemetryError),
    /// The file could not be created or closed.
    Record(RecordError),
}

impl core::fmt::Display for OfflineError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            OfflineError::Geometry(e) => write!(f, "geometry: {e}"),
            OfflineError::Channels(e) => write!(f, "channels: {e}"),
            OfflineError::Record(e) => write!(f, "recording: {e}"),
        }
    }
}

impl std::error::Error for OfflineError {}

#[derive(Debug, Default)]
struct Stamps {
    command: u64,
    feet: u64,
    joints: u64,
    feedback: Sequencer,
    bus: Sequencer,
    truth: Sequencer,
    imu: Sequencer,
    truth_due_ns: u64,
}

/// An MCAP recording of a virtual-time run.
pub struct OfflineRecording {
    obs: Observer,
    mcap: Recording,
    file: PathBuf,
    last: Stamps,
}

impl core::fmt::Debug for OfflineRecording {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.debug_struct("OfflineRecording")
            .field("file", &self.file)
            .finish_non_exhaustive()
    }
}

impl OfflineRecording {
    /// Starts recording the robot of `cfg` into `path` (replaced if it exists), with the URDF
    /// and the configuration as in a live recording, and `/robot_description` at t = 0.
    ///
    /// # Errors
    /// [`OfflineError`] when the geometry, a channel or the file fails.
    pub fn create(cfg: &rt_config::Config, path: &Path) -> Result<Self, OfflineError> {
        let view = View::new(cfg, 0).map_err(OfflineError::Geometry)?;
        let ctx = foxglove::Context::new();
        // Clock mapping 0 ↔ 0: log times are the stamps, ns of simulated time.
        let mut telemetry =
            Telemetry::new(&ctx, cfg, view.body(), 0, 0).map_err(OfflineError::Channels)?;
        let mcap = record::start_replacing(&ctx, path, telemetry.urdf(), &cfg.to_toml_string(), 0)
            .map_err(OfflineError::Record)?;
        telemetry.log_robot_description(0);
        Ok(Self {
            obs: Observer::new(view, telemetry),
            mcap,
            file: path.to_owned(),
            last: Stamps::default(),
        })
    }

    /// Logs what is new after one bus cycle.
    pub fn on_cycle(&mut self, c: &Cycle<'_>) {
        let last = &mut self.last;
        if let Some(cmd) = c.command.filter(|m| m.stamp.seq != last.command) {
            last.command = cmd.stamp.seq;
            self.obs.on_command(cmd);
        }
        if let Some(f) = c.feet.filter(|m| m.stamp.seq != last.feet) {
            last.feet = f.stamp.seq;
            self.obs.on_feet(f);
        }
        if let Some(j) = c.joints.filter(|m| m.stamp.seq != last.joints) {
            last.joints = j.stamp.seq;
            self.obs.on_joints(j);
        }
        let mut fb = *c.feedback;
        fb.stamp = last.feedback.next(c.bus_input_time_ns, c.now_ns);
        self.obs.on_feedback(&fb);
        let mut bus = *c.bus;
        bus.stamp = last.bus.next(c.bus_input_time_ns, c.now_ns);
        self.obs.on_bus(&bus);
        for i in c.imu {
            let mut i = *i;
            i.stamp = last.imu.next(0, i.sample_time_ns);
            self.obs.on_imu(&i);
        }
        if let Some(t) = c.truth.filter(|t| t.sim_time_ns >= last.truth_due_ns) {
            // On a 10 ms grid (a bus cycle is not a divisor of it); after a gap, from here.
            last.truth_due_ns += TRUTH_PERIOD_NS;
            if last.truth_due_ns <= t.sim_time_ns {
                last.truth_due_ns = t.sim_time_ns + TRUTH_PERIOD_NS;
            }
            let mut t = *t;
            t.stamp = last.truth.next(0, t.sim_time_ns);
            self.obs.on_truth(&t);
        }
    }

    /// The observer (its view: the paths so far).
    pub fn observer(&self) -> &Observer {
        &self.obs
    }

    /// Finishes the file; returns its path.
    ///
    /// # Errors
    /// [`OfflineError::Record`] when the file cannot be written out.
    pub fn finish(self) -> Result<PathBuf, OfflineError> {
        self.mcap
            .close()
            .map_err(|e| OfflineError::Record(RecordError::Mcap(self.file.clone(), e)))?;
        Ok(self.file)
    }
}

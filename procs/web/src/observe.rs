//! One sample in, the page's [`View`] and the Foxglove [`Telemetry`] updated: what the web
//! process does with every sample it takes from shared memory, and what `hexapod sim walk
//! --out` does with every sample of a virtual-time run ([`crate::offline`]), so that a live
//! recording and an offline one are made by the same code. Sans-IO: samples in; the times are
//! the samples' stamps.

use foxglove::messages::log::Level;
use shm_types::{BusStats, FootTargets, Imu, JointTargets, ServoFeedback, SimTruth, TeleopCommand};

use crate::telemetry::Telemetry;
use crate::view::View;

/// The view and the channels, fed sample by sample.
#[derive(Debug)]
pub struct Observer {
    view: View,
    telemetry: Telemetry,
    bad_samples: u64,
    last_faults: u64,
    last_input_ns: u64,
}

impl Observer {
    /// An observer of a fresh view and its channels.
    pub fn new(view: View, telemetry: Telemetry) -> Self {
        Self {
            view,
            telemetry,
            bad_samples: 0,
            last_faults: 0,
            last_input_ns: 0,
        }
    }

    /// The page's view.
    pub fn view(&self) -> &View {
        &self.view
    }

    /// The page's view, mutable (to take a frame).
    pub fn view_mut(&mut self) -> &mut View {
        &mut self.view
    }

    /// The channels.
    pub fn telemetry(&self) -> &Telemetry {
        &self.telemetry
    }

    /// The channels, mutable (to log a line).
    pub fn telemetry_mut(&mut self) -> &mut Telemetry {
        &mut self.telemetry
    }

    /// Samples dropped because a number in them is not finite.
    pub fn bad_samples(&self) -> u64 {
        self.bad_samples
    }

    /// `input_time_ns` of the newest teleop command.
    pub fn last_input_ns(&self) -> u64 {
        self.last_input_ns
    }

    /// A teleop command.
    pub fn on_command(&mut self, c: &TeleopCommand) {
        if c.is_finite() {
            self.view.on_command(c);
            self.telemetry.on_command(c);
            self.last_input_ns = c.stamp.input_time_ns;
        } else {
            self.bad_samples += 1;
        }
    }

    /// Foot targets (and with them the support polygon and the odometry's path).
    pub fn on_feet(&mut self, f: &FootTargets) {
        if f.is_finite() {
            self.view.on_feet(f);
            let support = crate::scene::support_polygon(f, &self.view.pose());
            self.telemetry.on_feet(f, &support, self.view.path());
        } else {
            self.bad_samples += 1;
        }
    }

    /// Joint targets.
    pub fn on_joints(&mut self, j: &JointTargets) {
        if j.is_finite() {
            self.view.on_joints(j);
            self.telemetry.on_joints(j, &self.view.pose());
        } else {
            self.bad_samples += 1;
        }
    }

    /// Servo feedback.
    pub fn on_feedback(&mut self, f: &ServoFeedback) {
        self.view.on_feedback(f);
        self.telemetry.on_feedback(f, &self.view.measured());
    }

    /// Bus statistics; new bus faults are logged on `/log`.
    pub fn on_bus(&mut self, b: &BusStats) {
        self.view.on_bus(b);
        self.telemetry.on_bus(b);
        let faults = b.crc_errors + b.timeouts + b.rule_violations + b.collisions;
        if faults > self.last_faults {
            self.telemetry.log(
                b.stamp.publish_time_ns,
                Level::Warning,
                "bus",
                format!(
                    "bus faults: {} CRC errors, {} timeouts, {} rule violations, {} collisions",
                    b.crc_errors, b.timeouts, b.rule_violations, b.collisions
                ),
            );
        }
        self.last_faults = faults;
    }

    /// The simulator's ground truth.
    pub fn on_truth(&mut self, t: &SimTruth) {
        if crate::truth::truth_is_finite(t) {
            self.view.on_truth(t);
            let measured = self.view.measured();
            self.telemetry
                .on_truth(t, &measured, self.view.truth_path());
        } else {
            self.bad_samples += 1;
        }
    }

    /// An IMU reading.
    pub fn on_imu(&mut self, i: &Imu) {
        if crate::truth::imu_is_finite(i) {
            self.telemetry.on_imu(i);
        } else {
            self.bad_samples += 1;
        }
    }
}

//! The page's state, assembled from the samples of the process graph (sans-IO: samples and
//! times in, JSON-ready frames out).
//!
//! The page gets one [`Hello`] when it connects (the robot's limits, the path walked so far)
//! and then a [`StateFrame`] at `web.state_rate_hz`: the legs (commanded and measured) as
//! world points, the foot targets, the support polygon, the body, the motion, and the plot
//! samples that arrived since the previous frame (bus cycle times and input-to-wire latencies
//! of every bus cycle, servo currents once per frame). A page that falls behind misses
//! frames, and with them their plot samples; the 3D view is always the latest.
//!
//! With a simulator (servo-sim publishes `SimTruth`), the robot is drawn at its true pose in
//! the world while the truth is fresh (at most [`TRUTH_STALE_NS`] old), with the contact
//! forces and the true path beside the odometry's; without one (the real robot) it is drawn at
//! the odometry's pose, as before.

use nalgebra::{Isometry3, Point3, Translation3, Vector3};
use serde::Serialize;
use shm_types::{
    BusStats, FootTargets, JointTargets, ServoFeedback, SimTruth, TeleopCommand, JOINTS_PER_LEG,
    LEGS, NOT_AVAILABLE_US, SERVOS,
};

use hexapod_ik::Body;

use crate::scene::{self, BodyPose, POINTS_PER_LEG};

/// Distance between two points of the walked path, m.
pub const PATH_STEP_M: f64 = 0.01;
/// Points of the walked path kept (the oldest are dropped), 200 m at [`PATH_STEP_M`].
pub const PATH_MAX_POINTS: usize = 20_000;
/// Plot samples kept between two frames (more are dropped, oldest first).
pub const MAX_SAMPLES_PER_FRAME: usize = 512;
/// A truth sample older than this is not drawn (the simulator stopped), ns.
pub const TRUTH_STALE_NS: u64 = 1_000_000_000;

/// Rounds to 0.1 mm (or 1e-4 of any unit): the page draws in pixels, not in nanometres.
fn r4(x: f64) -> f64 {
    (x * 1e4).round() / 1e4
}

fn p3(v: &Vector3<f64>) -> [f64; 3] {
    [r4(v.x), r4(v.y), r4(v.z)]
}

/// What does not change while the page is open (sent once, on connect).
#[derive(Debug, Clone, Serialize)]
pub struct Hello {
    /// Always `"hello"`.
    #[serde(rename = "type")]
    pub kind: &'static str,
    /// The iceoryx2 instance.
    pub instance: String,
    /// Limits of the pose sliders and the joystick (the teleop protocol's ranges).
    pub limits: Limits,
    /// Gait names, in code order.
    pub gaits: Vec<&'static str>,
    /// The configured default gait.
    pub default_gait: String,
    /// Body outline (length along x, width along y), m.
    pub body_size_m: [f64; 2],
    /// The path walked so far, world (x, y), m.
    pub path: Vec<[f64; 2]>,
    /// The true path so far (simulator only; empty on the robot), world (x, y), m.
    pub truth_path: Vec<[f64; 2]>,
    /// The Foxglove WebSocket URL's port, when it is served.
    pub foxglove_port: Option<u16>,
    /// The MCAP file being written, when recording.
    pub recording: Option<String>,
}

/// Ranges of the page's controls.
#[derive(Debug, Clone, Copy, Serialize)]
pub struct Limits {
    /// Largest |vx|, |vy|, m/s.
    pub max_speed: f64,
    /// Largest |yaw rate|, rad/s.
    pub max_yaw_rate: f64,
    /// Lowest body height, m.
    pub min_height: f64,
    /// Highest body height, m.
    pub max_height: f64,
    /// Standing height, m.
    pub standing_height: f64,
    /// Largest |body yaw|, rad.
    pub max_yaw: f64,
    /// Largest |body pitch|, rad.
    pub max_pitch: f64,
    /// Largest |body roll|, rad.
    pub max_roll: f64,
}

impl Limits {
    /// The ranges of a configuration.
    pub fn from_config(cfg: &rt_config::Config) -> Self {
        let g = &cfg.gait;
        Self {
            max_speed: g.max_speed_mps,
            max_yaw_rate: g.max_yaw_rate_radps,
            min_height: g.min_height_m,
            max_height: g.max_height_m,
            standing_height: cfg.robot.standing_height_m,
            max_yaw: g.max_yaw_rad(),
            max_pitch: g.max_pitch_rad(),
            max_roll: g.max_roll_rad(),
        }
    }
}

/// One state update of the page.
#[derive(Debug, Clone, Serialize)]
pub struct StateFrame {
    /// Always `"state"`.
    #[serde(rename = "type")]
    pub kind: &'static str,
    /// Time of the frame, s since the web process started.
    pub t: f64,
    /// The body in the world (odometry and commanded pose).
    pub pose: BodyPose,
    /// The simulator's ground truth, when a fresh sample is there; the body, legs, targets
    /// and support polygon below are then drawn at the true pose.
    pub truth: Option<TruthFrame>,
    /// Body corners (front-left, rear-left, rear-right, front-right) in the world, m.
    pub body: [[f64; 3]; 4],
    /// Commanded legs: `[leg][mount, joint 2..5, foot]`, world, m.
    pub cmd: [[[f64; 3]; POINTS_PER_LEG]; LEGS],
    /// Measured legs (servo position readings), same layout.
    pub meas: [[[f64; 3]; POINTS_PER_LEG]; LEGS],
    /// Servos whose position was never read (their measured joint shows the command), count.
    pub unread: usize,
    /// Foot targets, world, m.
    pub targets: [[f64; 3]; LEGS],
    /// Bit `leg` set when the leg is in stance.
    pub stance: u8,
    /// Support polygon, world (x, y), m, counter-clockwise.
    pub support: Vec<[f64; 2]>,
    /// Path points added since the previous frame, world (x, y), m.
    pub path_add: Vec<[f64; 2]>,
    /// True-path points added since the previous frame, world (x, y), m.
    pub truth_path_add: Vec<[f64; 2]>,
    /// Gait in use.
    pub gait: String,
    /// Applied velocity: vx, vy (m/s), yaw rate (rad/s).
    pub velocity: [f64; 3],
    /// Bus state name.
    pub bus_state: String,
    /// Bus cycle times since the previous frame: (t s, ms).
    pub cycle_ms: Vec<[f64; 2]>,
    /// Input-to-wire latencies since the previous frame: (t s, ms).
    pub latency_ms: Vec<[f64; 2]>,
    /// Servo currents, A, servo index `leg * 5 + joint`.
    pub current_a: Vec<f64>,
    /// Bus fault counters (CRC errors, timeouts, retries, clamps, rule violations,
    /// collisions, missed cycles).
    pub faults: [u64; 7],
    /// Bus cycles so far.
    pub cycles: u64,
    /// Sequence numbers of the latest joint targets, feedback and foot targets.
    pub seq: [u64; 3],
}

/// The ground truth of a frame.
#[derive(Debug, Clone, Serialize)]
pub struct TruthFrame {
    /// Simulated time, s.
    pub sim_time: f64,
    /// The body frame S0 in the world, m.
    pub position: [f64; 3],
    /// Roll, pitch, yaw of the body, rad.
    pub rpy: [f64; 3],
    /// Bit `leg`: that foot touches the ground.
    pub contact: u8,
    /// The body itself touches the ground.
    pub body_contact: bool,
    /// Contact-force arrows (tail, head), world, m; 1 cm per N
    /// ([`crate::truth::FORCE_SCALE_M_PER_N`]).
    pub forces: Vec<[[f64; 3]; 2]>,
    /// Vertical force of the ground on each foot (the weight each leg carries), N.
    pub load_n: [f64; LEGS],
    /// The divergence, if the simulation stopped.
    pub divergence: Option<&'static str>,
}

/// A walked path: world (x, y) points at least [`PATH_STEP_M`] apart, the newest
/// [`PATH_MAX_POINTS`] kept, and the points not yet handed to the page.
#[derive(Debug, Clone, Default)]
pub struct Trail {
    points: Vec<[f64; 2]>,
    sent: usize,
    dropped: usize,
}

impl Trail {
    /// A trail starting at `start` (already "sent": a page gets it in the hello).
    pub fn starting_at(start: [f64; 2]) -> Self {
        Self {
            points: vec![start],
            sent: 1,
            dropped: 0,
        }
    }

    /// Adds `p` if it is [`PATH_STEP_M`] from the last point (or the trail is empty).
    pub fn push(&mut self, p: [f64; 2]) {
        let p = [r4(p[0]), r4(p[1])];
        let far = self
            .points
            .last()
            .is_none_or(|l| (p[0] - l[0]).hypot(p[1] - l[1]) >= PATH_STEP_M);
        if far {
            if self.points.len() == PATH_MAX_POINTS {
                self.points.remove(0);
                self.dropped += 1;
            }
            self.points.push(p);
        }
    }

    /// Every point kept.
    pub fn points(&self) -> &[[f64; 2]] {
        &self.points
    }

    /// The points added since the last call.
    pub fn take_new(&mut self) -> Vec<[f64; 2]> {
        let start = self
            .sent
            .saturating_sub(self.dropped)
            .min(self.points.len());
        let out = self.points[start..].to_vec();
        self.sent = self.points.len() + self.dropped;
        out
    }
}

/// Assembles [`StateFrame`]s from the latest samples.
#[derive(Debug, Clone)]
pub struct View {
    body: Body,
    joints: [[rt_config::JointConfig; JOINTS_PER_LEG]; LEGS],
    standing_height: f64,
    body_size: [f64; 2],
    t0_ns: u64,
    feet: FootTargets,
    targets: Option<JointTargets>,
    feedback: ServoFeedback,
    command: Option<TeleopCommand>,
    bus: BusStats,
    path: Trail,
    truth: Option<SimTruth>,
    truth_path: Trail,
    cycle: Vec<[f64; 2]>,
    latency: Vec<[f64; 2]>,
    hold: [[f64; JOINTS_PER_LEG]; LEGS],
}

impl View {
    /// A view of the robot of `cfg`, with times counted from `t0_ns` (CLOCK_MONOTONIC).
    ///
    /// # Errors
    /// The geometry error when the configured robot is unusable.
    pub fn new(cfg: &rt_config::Config, t0_ns: u64) -> Result<Self, hexapod_ik::BodyError> {
        let body = Body::from_config(&cfg.robot)?;
        let hold = hexapod_ik::node::standing_hold(&body, &cfg.robot).map(|q| q.0);
        let mut feet = FootTargets::default();
        for (leg, p) in hexapod_ik::default_foot_points(&cfg.robot)
            .iter()
            .enumerate()
        {
            feet.feet[leg] = [p.x, p.y, p.z];
        }
        feet.stance_mask = (1 << LEGS) - 1;
        Ok(Self {
            body,
            joints: cfg.robot.legs.each_ref().map(|l| l.joints),
            standing_height: cfg.robot.standing_height_m,
            body_size: [cfg.robot.body_length_m, cfg.robot.body_width_m],
            t0_ns,
            feet,
            targets: None,
            feedback: ServoFeedback::default(),
            command: None,
            bus: BusStats::default(),
            path: Trail::starting_at([0.0, 0.0]),
            truth: None,
            truth_path: Trail::default(),
            cycle: Vec::new(),
            latency: Vec::new(),
            hold,
        })
    }

    fn seconds(&self, ns: u64) -> f64 {
        r4((ns.saturating_sub(self.t0_ns)) as f64 * 1e-9)
    }

    /// The walked path so far, world (x, y), m.
    pub fn path(&self) -> &[[f64; 2]] {
        self.path.points()
    }

    /// The true path so far (empty without a simulator), world (x, y), m.
    pub fn truth_path(&self) -> &[[f64; 2]] {
        self.truth_path.points()
    }

    /// New foot targets (non-finite samples are ignored by the caller's check).
    pub fn on_feet(&mut self, feet: &FootTargets) {
        self.feet = *feet;
        self.path.push([feet.odometry.x, feet.odometry.y]);
    }

    /// A new ground-truth sample (finite, checked by the caller).
    pub fn on_truth(&mut self, truth: &SimTruth) {
        self.truth = Some(*truth);
        self.truth_path.push([truth.position[0], truth.position[1]]);
    }

    /// The latest truth sample if it is fresh at `now_ns`.
    fn fresh_truth(&self, now_ns: u64) -> Option<&SimTruth> {
        self.truth
            .as_ref()
            .filter(|t| now_ns.saturating_sub(t.stamp.publish_time_ns) <= TRUTH_STALE_NS)
    }

    /// New joint targets.
    pub fn on_joints(&mut self, targets: &JointTargets) {
        self.targets = Some(*targets);
    }

    /// New servo feedback.
    pub fn on_feedback(&mut self, feedback: &ServoFeedback) {
        self.feedback = *feedback;
    }

    /// A new teleop command (the commanded body pose).
    pub fn on_command(&mut self, command: &TeleopCommand) {
        self.command = Some(*command);
    }

    /// New bus statistics: one cycle time, perhaps one latency.
    pub fn on_bus(&mut self, stats: &BusStats) {
        let t = self.seconds(stats.stamp.publish_time_ns);
        push_bounded(
            &mut self.cycle,
            [t, r4(f64::from(stats.cycle_time_last_us) * 1e-3)],
        );
        for (_, us) in stats.inputs_on_wire() {
            push_bounded(&mut self.latency, [t, r4(f64::from(us) * 1e-3)]);
        }
        self.bus = *stats;
    }

    /// The commanded joint angles (the standing pose before the first sample).
    pub fn commanded(&self) -> [[f64; JOINTS_PER_LEG]; LEGS] {
        self.targets
            .map_or(self.hold, |t| scene::commanded_angles(&t))
    }

    /// The measured joint angles (commanded where a servo was never read).
    pub fn measured(&self) -> [[f64; JOINTS_PER_LEG]; LEGS] {
        scene::measured_angles(&self.feedback, &self.joints, &self.commanded())
    }

    /// The body pose in the world.
    pub fn pose(&self) -> BodyPose {
        BodyPose::new(&self.feet, self.command.as_ref(), self.standing_height)
    }

    /// The latest foot targets.
    pub fn feet(&self) -> &FootTargets {
        &self.feet
    }

    /// The robot's body (legs, DH tables).
    pub fn body(&self) -> &Body {
        &self.body
    }

    /// The frame at `now_ns`; takes the plot samples and path points gathered since the last.
    pub fn frame(&mut self, now_ns: u64) -> StateFrame {
        let pose = self.pose();
        let truth = self.fresh_truth(now_ns).copied();
        // Where S0 is drawn: at the true pose when there is one, else the odometry's.
        let place = truth.as_ref().map_or_else(
            || pose.isometry(),
            |t| {
                Isometry3::from_parts(
                    Translation3::from(Vector3::from(t.position)),
                    crate::truth::orientation(t),
                )
            },
        );
        let world = |p: Vector3<f64>| p3(&(place * Point3::from(p)).coords);
        let cmd = scene::leg_points_at(&self.body, &place, &self.commanded());
        let meas = scene::leg_points_at(&self.body, &place, &self.measured());
        let [l, w] = self.body_size;
        let corners = [[0.5, 0.5], [-0.5, 0.5], [-0.5, -0.5], [0.5, -0.5]]
            .map(|[a, b]| world(Vector3::new(a * l, b * w, 0.0)));
        let targets = self.feet.feet.map(|f| world(Vector3::from(f)));
        let support = scene::support_polygon_at(&self.feet, &place)
            .into_iter()
            .map(|[x, y]| [r4(x), r4(y)])
            .collect();
        let path_add = self.path.take_new();
        let truth_path_add = self.truth_path.take_new();
        let truth = truth.map(|t| truth_frame(&t));
        let b = &self.bus;
        let fb = &self.feedback;
        StateFrame {
            kind: "state",
            t: self.seconds(now_ns),
            pose,
            truth,
            body: corners,
            cmd: cmd.map(|leg| leg.map(|p| p3(&p))),
            meas: meas.map(|leg| leg.map(|p| p3(&p))),
            unread: fb
                .position_age_us
                .iter()
                .filter(|&&a| a == NOT_AVAILABLE_US)
                .count(),
            targets,
            stance: self.feet.stance_mask,
            support,
            path_add,
            truth_path_add,
            gait: self
                .feet
                .gait()
                .map_or_else(|e| e.to_string(), |g| g.name().to_owned()),
            velocity: [
                r4(self.feet.velocity.vx),
                r4(self.feet.velocity.vy),
                r4(self.feet.velocity.yaw_rate),
            ],
            bus_state: b
                .state()
                .map_or_else(|e| e.to_string(), |s| s.name().to_owned()),
            cycle_ms: std::mem::take(&mut self.cycle),
            latency_ms: std::mem::take(&mut self.latency),
            current_a: (0..SERVOS)
                .map(|i| (f64::from(fb.current[i]) * 1e3).round() / 1e3)
                .collect(),
            faults: [
                b.crc_errors,
                b.timeouts,
                b.retries,
                b.clamps,
                b.rule_violations,
                b.collisions,
                b.missed_cycles,
            ],
            cycles: b.cycles,
            seq: [
                self.targets.map_or(0, |t| t.stamp.seq),
                fb.stamp.seq,
                self.feet.stamp.seq,
            ],
        }
    }
}

fn truth_frame(t: &SimTruth) -> TruthFrame {
    let (roll, pitch, yaw) = crate::truth::orientation(t).euler_angles();
    TruthFrame {
        sim_time: r4(t.sim_time_ns as f64 * 1e-9),
        position: p3(&Vector3::from(t.position)),
        rpy: [r4(roll), r4(pitch), r4(yaw)],
        contact: t.foot_contact,
        body_contact: t.body_contact != 0,
        forces: crate::truth::force_arrows(t)
            .into_iter()
            .map(|(_, tail, head)| [tail, head].map(|p| p3(&Vector3::from(p))))
            .collect(),
        load_n: core::array::from_fn(|leg| (t.foot_force[leg][2] * 100.0).round() / 100.0),
        divergence: crate::truth::divergence_name(t.divergence),
    }
}

fn push_bounded(v: &mut Vec<[f64; 2]>, sample: [f64; 2]) {
    if v.len() >= MAX_SAMPLES_PER_FRAME {
        v.remove(0);
    }
    v.push(sample);
}

#[cfg(test)]
mod tests {
    use super::*;
    use rt_config::Config;
    use shm_types::Pose2;

    #[test]
    fn frames_carry_new_samples_once_and_the_path_grows_by_steps() {
        let cfg = Config::default();
        let mut view = View::new(&cfg, 1_000).unwrap();
        let mut bus = BusStats::default();
        for i in 0..3u64 {
            bus.stamp.publish_time_ns = 1_000 + i * 10_000_000;
            bus.cycle_time_last_us = 10_000 + i as u32;
            bus.input_to_wire_us[0] = if i == 1 { 12_500 } else { NOT_AVAILABLE_US };
            view.on_bus(&bus);
        }
        let mut feet = FootTargets::default();
        for i in 0..=10 {
            feet.odometry = Pose2 {
                x: 0.006 * f64::from(i),
                y: 0.0,
                yaw: 0.0,
            };
            view.on_feet(&feet);
        }
        let f = view.frame(2_000_000_000);
        assert_eq!(f.cycle_ms.len(), 3);
        assert_eq!(f.cycle_ms[2], [0.02, 10.002]);
        assert_eq!(f.latency_ms, vec![[0.01, 12.5]]);
        assert_eq!(f.path_add.len(), 5, "{:?}", f.path_add);
        assert!((f.t - 2.0).abs() < 1e-6);
        let json = serde_json::to_value(&f).unwrap();
        assert_eq!(json["type"], "state");
        assert_eq!(json["cmd"].as_array().unwrap().len(), 6);
        assert_eq!(json["cmd"][0].as_array().unwrap().len(), POINTS_PER_LEG);

        let again = view.frame(2_100_000_000);
        assert!(again.cycle_ms.is_empty() && again.latency_ms.is_empty());
        assert!(again.path_add.is_empty());
        assert_eq!(view.path().len(), 6);
    }

    #[test]
    fn a_fresh_truth_places_the_robot_at_its_true_pose_and_a_stale_one_does_not() {
        let cfg = Config::default();
        let mut view = View::new(&cfg, 0).unwrap();
        let odometry = view.frame(0);
        assert!(odometry.truth.is_none() && odometry.truth_path_add.is_empty());
        // The true body 0.3 m ahead, 2 cm higher, turned a quarter: every drawn point moves
        // with it (the legs keep their shape about the body).
        let q = nalgebra::UnitQuaternion::from_axis_angle(
            &Vector3::z_axis(),
            core::f64::consts::FRAC_PI_2,
        );
        let mut truth = SimTruth {
            position: [0.3, 0.0, cfg.robot.standing_height_m + 0.02],
            orientation: [q.w, q.i, q.j, q.k],
            foot_contact: 0b11_1111,
            ..SimTruth::default()
        };
        truth.stamp.publish_time_ns = 1_000_000_000;
        for leg in 0..LEGS {
            truth.foot_force[leg] = [0.0, 0.0, 4.6];
        }
        view.on_truth(&truth);
        let f = view.frame(1_500_000_000);
        let t = f.truth.as_ref().expect("fresh truth");
        assert_eq!(t.forces.len(), 6);
        assert!((t.load_n.iter().sum::<f64>() - 27.6).abs() < 1e-9);
        assert_eq!(f.truth_path_add, vec![[0.3, 0.0]]);
        for (a, b) in odometry.cmd.iter().flatten().zip(f.cmd.iter().flatten()) {
            // Odometry pose: S0 at (0, 0, h); truth: (0.3, 0, h + 0.02), turned by 90°.
            let expect = [0.3 - a[1], a[0], a[2] + 0.02];
            for k in 0..3 {
                assert!((b[k] - expect[k]).abs() < 2e-4, "{a:?} -> {b:?}");
            }
        }
        // Two seconds later without a new sample: drawn at the odometry's pose again.
        let stale = view.frame(2_500_000_000);
        assert!(stale.truth.is_none());
        assert_eq!(stale.cmd, odometry.cmd);
        assert_eq!(view.truth_path(), &[[0.3, 0.0]]);
    }

    #[test]
    fn before_any_sample_the_robot_stands_on_the_ground() {
        let cfg = Config::default();
        let mut view = View::new(&cfg, 0).unwrap();
        let f = view.frame(0);
        assert_eq!(f.unread, SERVOS);
        for leg in f.cmd {
            assert!(leg[POINTS_PER_LEG - 1][2].abs() < 1e-4);
        }
        assert_eq!(f.support.len(), 6);
        assert_eq!(f.cmd, f.meas);
    }
}

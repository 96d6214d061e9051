//! Foxglove channels: the samples of the process graph as Foxglove messages, logged to one
//! `foxglove::Context` whose sinks are the Foxglove WebSocket server (live) and, with
//! `--record FILE`, the MCAP writer, so the live channels and the recording are the same by
//! construction.
//!
//! | topic | schema | rate |
//! |---|---|---|
//! | `/tf` | `foxglove.FrameTransforms`: `odom → base_link` (odometry, commanded body pose) and every link of the URDF at the commanded joint angles; in simulation also `world → odom`, `world → truth/base_link` and the links at the measured angles (`truth/` prefix) | every `JointTargets`; every `SimTruth` |
//! | `/tf_measured` | `foxglove.FrameTransforms`: `base_link → measured/base_link` and the links at the measured angles (`measured/` prefix) | ≤ [`MEASURED_TF_HZ`] |
//! | `/scene` | `foxglove.SceneUpdate`: foot targets (stance/swing), support polygon, walked path; in simulation the contact forces (arrows) and the true path | ≤ [`SCENE_HZ`] each |
//! | `/joint_targets` | JSON `hexapod.JointTargets` | every sample |
//! | `/servo_feedback` | JSON `hexapod.ServoFeedback` (positions as joint angles and counts, currents, link, error) | every sample |
//! | `/foot_targets` | JSON `hexapod.FootTargets` | every sample |
//! | `/bus_stats` | JSON `hexapod.BusStats` | every sample |
//! | `/teleop_command` | JSON `hexapod.TeleopCommand` | every sample |
//! | `/log` | `foxglove.Log`: every process's log lines at `info` and above (from `hexapod/<instance>/log`; `name` the process, `file` the module, the message starts with the PID) and what the web process observes (process states, teleop errors, bus faults) | on events |
//! | `/robot_description` | JSON `std_msgs/String` with the URDF | once, and to every WebSocket client that subscribes |
//! | `/sim/truth` | JSON `hexapod.SimTruth`: simulated time, true body pose and velocity, `body_contact`, `feet` (legs 1..6: `contact`, `force_n`, position, slip), joint torques (simulator only) | every sample (servo-sim: up to 100 Hz of simulated time) |
//! | `/imu` | JSON `hexapod.Imu`: accelerometer and gyroscope in the body frame | every sample |
//!
//! With a simulator (servo-sim publishes `SimTruth`), `/tf` also carries `world → odom`
//! (identity) and `world → truth/base_link` (the true body pose) with every truth sample, with
//! the links under it at the measured joint angles (a URDF layer with the frame prefix
//! `truth/` draws the robot where it really is), and `/scene` the contact forces as arrows
//! (1 cm per N) and the true path, in `world` ([`crate::truth`]). Foxglove has no IMU schema of its own, so `/imu` is JSON like the other
//! `hexapod.*` channels (fields named after their units).
//!
//! Log times are the samples' publish stamps (CLOCK_MONOTONIC) mapped to the wall clock once
//! at start, kept strictly increasing per channel (offline, [`crate::offline`]: the stamps
//! are simulated time and map to themselves).
//!
//! With the URDF (`/robot_description`, or the MCAP attachment `robot.urdf`) in a 3D panel's
//! URDF layer, Foxglove draws the robot at the frames of `/tf`; a second URDF layer with the
//! frame prefix `measured/` draws the measured robot.

use std::collections::BTreeMap;
use std::sync::Arc;

use foxglove::messages::{
    log::Level, Color, FrameTransform, FrameTransforms, LinePrimitive, Log, Point3, Pose,
    Quaternion, SceneEntity, SceneUpdate, SpherePrimitive, Timestamp, Vector3 as FgVector3,
};
use foxglove::{Channel, Context, PartialMetadata, RawChannel, Schema};
use nalgebra::{Matrix3, Rotation3, UnitQuaternion, Vector3};
use serde_json::json;
use shm_types::{
    BusStats, FootTargets, Imu, JointTargets, LogLine, ServoFeedback, SimTruth, TeleopCommand,
    JOINTS_PER_LEG, LEGS, NOT_AVAILABLE_US,
};

use hexapod_ik::urdf::{self, Origin};
use hexapod_ik::Body;

use crate::scene::BodyPose;

/// Highest rate of `/tf_measured`, Hz (a servo's position is read a few times a second).
pub const MEASURED_TF_HZ: u64 = 20;
/// Highest rate of `/scene`, Hz.
pub const SCENE_HZ: u64 = 20;
/// The frame of the world (gait's odometry).
pub const ODOM_FRAME: &str = "odom";
/// Prefix of the measured robot's frames.
pub const MEASURED_PREFIX: &str = "measured/";

/// Every topic this module logs, with its schema name.
pub const TOPICS: [(&str, &str); 12] = [
    ("/tf", "foxglove.FrameTransforms"),
    ("/tf_measured", "foxglove.FrameTransforms"),
    ("/scene", "foxglove.SceneUpdate"),
    ("/joint_targets", "hexapod.JointTargets"),
    ("/servo_feedback", "hexapod.ServoFeedback"),
    ("/foot_targets", "hexapod.FootTargets"),
    ("/bus_stats", "hexapod.BusStats"),
    ("/teleop_command", "hexapod.TeleopCommand"),
    ("/log", "foxglove.Log"),
    ("/robot_description", "std_msgs/String"),
    ("/sim/truth", "hexapod.SimTruth"),
    ("/imu", "hexapod.Imu"),
];

/// A Foxglove timestamp from ns since the Unix epoch.
pub fn timestamp(unix_ns: u64) -> Timestamp {
    let sec = u32::try_from(unix_ns / 1_000_000_000).unwrap_or(u32::MAX);
    Timestamp::new(sec, (unix_ns % 1_000_000_000) as u32)
}

fn quaternion(r: &Matrix3<f64>) -> Quaternion {
    let q = UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(*r));
    Quaternion {
        x: q.i,
        y: q.j,
        z: q.k,
        w: q.w,
    }
}

fn transform(
    stamp: Timestamp,
    parent: String,
    child: String,
    t: Vector3<f64>,
    r: &Matrix3<f64>,
) -> FrameTransform {
    FrameTransform {
        timestamp: Some(stamp),
        parent_frame_id: parent,
        child_frame_id: child,
        translation: Some(FgVector3 {
            x: t.x,
            y: t.y,
            z: t.z,
        }),
        rotation: Some(quaternion(r)),
    }
}

fn origin_rotation(o: &Origin) -> Matrix3<f64> {
    let [r, p, y] = o.rpy;
    *Rotation3::from_euler_angles(r, p, y).matrix()
}

/// The transforms of every link of the URDF at joint angles `angles`, with `prefix` before
/// every frame name (`""` for the commanded robot, [`MEASURED_PREFIX`] for the measured).
/// The URDF's joint origins (`hexapod_ik::urdf::leg_origins`) are used as they are, so the
/// frames match the URDF exactly.
pub fn link_transforms(
    origins: &[[Origin; JOINTS_PER_LEG + 1]; LEGS],
    angles: &[[f64; JOINTS_PER_LEG]; LEGS],
    prefix: &str,
    stamp: Timestamp,
) -> Vec<FrameTransform> {
    let mut out = Vec::with_capacity(LEGS * (JOINTS_PER_LEG + 1));
    for leg in 0..LEGS {
        let n = leg + 1;
        for j in 0..=JOINTS_PER_LEG {
            let o = &origins[leg][j];
            let mut r = origin_rotation(o);
            let (parent, child) = if j == JOINTS_PER_LEG {
                (urdf::link_name(n, j), urdf::foot_name(n))
            } else {
                r *= Rotation3::from_axis_angle(&Vector3::z_axis(), angles[leg][j]).matrix();
                let parent = if j == 0 {
                    urdf::BASE_LINK.to_owned()
                } else {
                    urdf::link_name(n, j)
                };
                (parent, urdf::link_name(n, j + 1))
            };
            out.push(transform(
                stamp,
                format!("{prefix}{parent}"),
                format!("{prefix}{child}"),
                Vector3::from(o.xyz),
                &r,
            ));
        }
    }
    out
}

/// `odom → base_link`: the body pose in the world.
pub fn body_transform(pose: &BodyPose, stamp: Timestamp) -> FrameTransform {
    transform(
        stamp,
        ODOM_FRAME.to_owned(),
        urdf::BASE_LINK.to_owned(),
        pose.translation(),
        &pose.rotation(),
    )
}

/// The JSON of a `JointTargets` sample.
pub fn joint_targets_json(t: &JointTargets) -> serde_json::Value {
    json!({
        "seq": t.stamp.seq,
        "input_time_ns": t.stamp.input_time_ns,
        "publish_time_ns": t.stamp.publish_time_ns,
        "angles_rad": t.angles,
        "ik_status": t.ik_status,
        "clamp_flags": t.clamp_flags,
    })
}

/// The JSON of a `ServoFeedback` sample, with the positions also as joint angles.
pub fn servo_feedback_json(
    f: &ServoFeedback,
    joints: &[[rt_config::JointConfig; JOINTS_PER_LEG]; LEGS],
) -> serde_json::Value {
    let angles: Vec<Vec<Option<f64>>> = (0..LEGS)
        .map(|leg| {
            (0..JOINTS_PER_LEG)
                .map(|j| {
                    let i = leg * JOINTS_PER_LEG + j;
                    (f.position_age_us[i] != NOT_AVAILABLE_US)
                        .then(|| joints[leg][j].counts_to_theta(f.position[i]))
                })
                .collect()
        })
        .collect();
    json!({
        "seq": f.stamp.seq,
        "publish_time_ns": f.stamp.publish_time_ns,
        "angles_rad": angles,
        "position_counts": f.position.to_vec(),
        "position_age_us": f.position_age_us.to_vec(),
        "current_a": f.current.to_vec(),
        "current_age_us": f.current_age_us.to_vec(),
        "error": f.error.to_vec(),
        "link": f.link.to_vec(),
    })
}

/// The JSON of a `FootTargets` sample.
pub fn foot_targets_json(f: &FootTargets) -> serde_json::Value {
    json!({
        "seq": f.stamp.seq,
        "input_time_ns": f.stamp.input_time_ns,
        "publish_time_ns": f.stamp.publish_time_ns,
        "feet_m": f.feet,
        "directions": f.directions,
        "stance_mask": f.stance_mask,
        "gait": f.gait().map_or_else(|e| e.to_string(), |g| g.name().to_owned()),
        "velocity": { "vx": f.velocity.vx, "vy": f.velocity.vy, "yaw_rate": f.velocity.yaw_rate },
        "odometry": { "x": f.odometry.x, "y": f.odometry.y, "yaw": f.odometry.yaw },
    })
}

/// The JSON of a `BusStats` sample (`null` for values not measured yet).
pub fn bus_stats_json(b: &BusStats) -> serde_json::Value {
    let opt = |v: u32| (v != NOT_AVAILABLE_US).then_some(v);
    json!({
        "seq": b.stamp.seq,
        "publish_time_ns": b.stamp.publish_time_ns,
        "state": b.state().map_or_else(|e| e.to_string(), |s| s.name().to_owned()),
        "cycles": b.cycles,
        "frames_tx": b.frames_tx,
        "frames_rx": b.frames_rx,
        "crc_errors": b.crc_errors,
        "timeouts": b.timeouts,
        "retries": b.retries,
        "clamps": b.clamps,
        "rule_violations": b.rule_violations,
        "collisions": b.collisions,
        "missed_cycles": b.missed_cycles,
        "targets_seq": b.targets_seq,
        "cycle_time_us": b.cycle_time_last_us,
        "cycle_time_min_us": opt(b.cycle_time_min_us),
        "cycle_time_max_us": b.cycle_time_max_us,
        "cycle_time_mean_us": b.cycle_time_mean_us,
        "inputs_superseded": b.inputs_superseded,
        "offline_mask": b.offline_mask,
        "servos_offline": b.servos_offline,
        "inputs": b
            .inputs_on_wire()
            .map(|(t, us)| json!({ "input_time_ns": t, "input_to_wire_us": us }))
            .collect::<Vec<_>>(),
    })
}

/// The JSON of a `TeleopCommand` sample.
pub fn teleop_command_json(c: &TeleopCommand) -> serde_json::Value {
    json!({
        "seq": c.stamp.seq,
        "input_time_ns": c.stamp.input_time_ns,
        "client_seq": c.client_seq,
        "vx": c.motion.vx,
        "vy": c.motion.vy,
        "yaw_rate": c.motion.yaw_rate,
        "height": c.motion.height,
        "yaw": c.motion.yaw,
        "pitch": c.motion.pitch,
        "roll": c.motion.roll,
        "gait": c.gait().map_or_else(|e| e.to_string(), |g| g.name().to_owned()),
    })
}

fn color(r: f64, g: f64, b: f64, a: f64) -> Option<Color> {
    Some(Color { r, g, b, a })
}

fn point(p: [f64; 3]) -> Point3 {
    Point3 {
        x: p[0],
        y: p[1],
        z: p[2],
    }
}

fn identity_pose() -> Option<Pose> {
    Some(Pose {
        position: Some(FgVector3 {
            x: 0.0,
            y: 0.0,
            z: 0.0,
        }),
        orientation: Some(Quaternion {
            x: 0.0,
            y: 0.0,
            z: 0.0,
            w: 1.0,
        }),
    })
}

/// `/scene`: the foot targets (green in stance, orange in swing) in `base_link`, the support
/// polygon and the walked path in `odom`.
pub fn scene_update(
    feet: &FootTargets,
    support: &[[f64; 2]],
    path: &[[f64; 2]],
    stamp: Timestamp,
) -> SceneUpdate {
    let spheres = (0..LEGS)
        .map(|leg| {
            let [x, y, z] = feet.feet[leg];
            SpherePrimitive {
                pose: Some(Pose {
                    position: Some(FgVector3 { x, y, z }),
                    ..identity_pose().unwrap_or_default()
                }),
                size: Some(FgVector3 {
                    x: 0.012,
                    y: 0.012,
                    z: 0.012,
                }),
                color: if feet.in_stance(leg) {
                    color(0.2, 0.8, 0.3, 0.9)
                } else {
                    color(1.0, 0.6, 0.1, 0.9)
                },
            }
        })
        .collect();
    let line = |points: Vec<Point3>, kind: i32, c: Option<Color>| LinePrimitive {
        r#type: kind,
        pose: identity_pose(),
        thickness: 0.004,
        scale_invariant: false,
        points,
        color: c,
        colors: Vec::new(),
        indices: Vec::new(),
    };
    use foxglove::messages::line_primitive::Type;
    let entity = |frame: &str, id: &str| SceneEntity {
        timestamp: Some(stamp),
        frame_id: frame.to_owned(),
        id: id.to_owned(),
        frame_locked: true,
        ..SceneEntity::default()
    };
    let mut targets = entity(urdf::BASE_LINK, "foot_targets");
    targets.spheres = spheres;
    let mut polygon = entity(ODOM_FRAME, "support_polygon");
    if support.len() >= 2 {
        polygon.lines.push(line(
            support.iter().map(|&[x, y]| point([x, y, 0.001])).collect(),
            Type::LineLoop as i32,
            color(0.2, 0.6, 1.0, 1.0),
        ));
    }
    let mut walked = entity(ODOM_FRAME, "path");
    if path.len() >= 2 {
        walked.lines.push(line(
            path.iter().map(|&[x, y]| point([x, y, 0.0])).collect(),
            Type::LineStrip as i32,
            color(0.6, 0.6, 0.6, 1.0),
        ));
    }
    // Entities replace their predecessors of the same id; no deletion, so that the truth's
    // entities (logged on their own) stay.
    SceneUpdate {
        deletions: Vec::new(),
        entities: vec![targets, polygon, walked],
    }
}

/// A JSON schema for an object with the given properties (`name`, JSON-schema type).
fn object_schema(title: &str, fields: &[(&str, serde_json::Value)]) -> Vec<u8> {
    let properties: serde_json::Map<String, serde_json::Value> = fields
        .iter()
        .map(|(k, v)| ((*k).to_owned(), v.clone()))
        .collect();
    json!({ "title": title, "type": "object", "properties": properties })
        .to_string()
        .into_bytes()
}

fn schemas() -> BTreeMap<&'static str, Vec<u8>> {
    let int = || json!({ "type": "integer" });
    let num = || json!({ "type": "number" });
    let nums = || json!({ "type": "array", "items": { "type": "number" } });
    let ints = || json!({ "type": "array", "items": { "type": "integer" } });
    let grid = || json!({ "type": "array", "items": { "type": "array", "items": { "type": ["number", "null"] } } });
    let string = || json!({ "type": "string" });
    let mut m = BTreeMap::new();
    m.insert(
        "hexapod.JointTargets",
        object_schema(
            "hexapod.JointTargets",
            &[
                ("seq", int()),
                ("input_time_ns", int()),
                ("publish_time_ns", int()),
                ("angles_rad", grid()),
                ("ik_status", ints()),
                ("clamp_flags", ints()),
            ],
        ),
    );
    m.insert(
        "hexapod.ServoFeedback",
        object_schema(
            "hexapod.ServoFeedback",
            &[
                ("seq", int()),
                ("publish_time_ns", int()),
                ("angles_rad", grid()),
                ("position_counts", ints()),
                ("position_age_us", ints()),
                ("current_a", nums()),
                ("current_age_us", ints()),
                ("error", ints()),
                ("link", ints()),
            ],
        ),
    );
    m.insert(
        "hexapod.FootTargets",
        object_schema(
            "hexapod.FootTargets",
            &[
                ("seq", int()),
                ("input_time_ns", int()),
                ("publish_time_ns", int()),
                ("feet_m", grid()),
                ("directions", grid()),
                ("stance_mask", int()),
                ("gait", string()),
                ("velocity", json!({ "type": "object" })),
                ("odometry", json!({ "type": "object" })),
            ],
        ),
    );
    let mut bus: Vec<(&str, serde_json::Value)> = vec![("state", string())];
    for k in [
        "seq",
        "publish_time_ns",
        "cycles",
        "frames_tx",
        "frames_rx",
        "crc_errors",
        "timeouts",
        "retries",
        "clamps",
        "rule_violations",
        "collisions",
        "missed_cycles",
        "targets_seq",
        "cycle_time_us",
        "cycle_time_max_us",
        "inputs_superseded",
        "offline_mask",
        "servos_offline",
    ] {
        bus.push((k, int()));
    }
    bus.push(("cycle_time_min_us", json!({ "type": ["integer", "null"] })));
    bus.push((
        "inputs",
        json!({ "type": "array", "items": { "type": "object", "properties": {
            "input_time_ns": { "type": "integer" }, "input_to_wire_us": { "type": "integer" } } } }),
    ));
    bus.push(("cycle_time_mean_us", num()));
    m.insert("hexapod.BusStats", object_schema("hexapod.BusStats", &bus));
    let mut cmd: Vec<(&str, serde_json::Value)> = vec![
        ("seq", int()),
        ("input_time_ns", int()),
        ("client_seq", int()),
        ("gait", string()),
    ];
    for k in ["vx", "vy", "yaw_rate", "height", "yaw", "pitch", "roll"] {
        cmd.push((k, num()));
    }
    m.insert(
        "hexapod.TeleopCommand",
        object_schema("hexapod.TeleopCommand", &cmd),
    );
    m.insert(
        "std_msgs/String",
        object_schema("std_msgs/String", &[("data", string())]),
    );
    let vec3 =
        || json!({ "type": "array", "items": { "type": "number" }, "minItems": 3, "maxItems": 3 });
    let foot = json!({ "type": "object", "properties": {
        "leg": { "type": "integer" },
        "contact": { "type": "boolean" },
        "force_n": vec3(),
        "position_m": vec3(),
        "slip_mps": num(),
    } });
    m.insert(
        "hexapod.SimTruth",
        object_schema(
            "hexapod.SimTruth",
            &[
                ("seq", int()),
                ("publish_time_ns", int()),
                ("sim_time_ns", int()),
                ("position_m", vec3()),
                (
                    "orientation",
                    json!({ "type": "object", "properties": {
                        "w": num(), "x": num(), "y": num(), "z": num() } }),
                ),
                ("rpy_rad", vec3()),
                ("linear_velocity_mps", vec3()),
                ("angular_velocity_radps", vec3()),
                ("body_contact", json!({ "type": "boolean" })),
                ("feet", json!({ "type": "array", "items": foot })),
                ("weight_n", num()),
                ("joint_torque_nm", grid()),
                ("divergence", json!({ "type": ["string", "null"] })),
            ],
        ),
    );
    m.insert(
        "hexapod.Imu",
        object_schema(
            "hexapod.Imu",
            &[
                ("seq", int()),
                ("publish_time_ns", int()),
                ("sample_time_ns", int()),
                ("frame_id", string()),
                ("accel_mps2", vec3()),
                ("gyro_radps", vec3()),
                ("source", string()),
            ],
        ),
    );
    m
}

/// Keeps one channel's log times strictly increasing.
#[derive(Debug, Default, Clone, Copy)]
struct Monotonic(u64);

impl Monotonic {
    fn next(&mut self, t: u64) -> u64 {
        self.0 = t.max(self.0 + 1);
        self.0
    }
}

/// A JSON channel and its clock.
struct JsonChannel {
    channel: Arc<RawChannel>,
    last: Monotonic,
}

impl JsonChannel {
    fn log(&mut self, value: &serde_json::Value, unix_ns: u64) {
        let bytes = value.to_string();
        let t = self.last.next(unix_ns);
        self.channel
            .log_with_meta(bytes.as_bytes(), PartialMetadata::with_log_time(t));
    }
}

/// Failure to create the channels.
pub type TelemetryError = foxglove::FoxgloveError;

/// The channels of this module on one context, with the clock mapping and rate limits.
pub struct Telemetry {
    ctx: Arc<Context>,
    origins: [[Origin; JOINTS_PER_LEG + 1]; LEGS],
    joints: [[rt_config::JointConfig; JOINTS_PER_LEG]; LEGS],
    wall0_ns: u64,
    mono0_ns: u64,
    tf: Channel<FrameTransforms>,
    tf_last: Monotonic,
    tf_measured: Channel<FrameTransforms>,
    tf_measured_last: Monotonic,
    scene: Channel<SceneUpdate>,
    scene_last: Monotonic,
    feet_scene_due: u64,
    truth_scene_due: u64,
    log: Channel<Log>,
    log_last: Monotonic,
    joint_targets: JsonChannel,
    servo_feedback: JsonChannel,
    foot_targets: JsonChannel,
    bus_stats: JsonChannel,
    teleop_command: JsonChannel,
    robot_description: JsonChannel,
    sim_truth: JsonChannel,
    imu: JsonChannel,
    urdf: String,
}

impl core::fmt::Debug for Telemetry {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.debug_struct("Telemetry").finish_non_exhaustive()
    }
}

impl Telemetry {
    /// Creates the channels on `ctx` for the robot `body` of `cfg`; `wall0_ns` (ns since the
    /// Unix epoch) and `mono0_ns` (CLOCK_MONOTONIC) are one instant on both clocks.
    ///
    /// # Errors
    /// A [`TelemetryError`] when a channel cannot be created.
    pub fn new(
        ctx: &Arc<Context>,
        cfg: &rt_config::Config,
        body: &Body,
        wall0_ns: u64,
        mono0_ns: u64,
    ) -> Result<Self, TelemetryError> {
        let schemas = schemas();
        let json_channel = |topic: &str, schema: &str| -> Result<JsonChannel, TelemetryError> {
            let data = schemas.get(schema).cloned().unwrap_or_default();
            let channel = ctx
                .channel_builder(topic)
                .message_encoding("json")
                .schema(Schema::new(schema, "jsonschema", data))
                .build_raw()?;
            Ok(JsonChannel {
                channel,
                last: Monotonic::default(),
            })
        };
        let urdf = urdf::urdf(&cfg.robot).unwrap_or_default();
        Ok(Self {
            ctx: ctx.clone(),
            origins: core::array::from_fn(|leg| urdf::leg_origins(body, leg)),
            joints: cfg.robot.legs.each_ref().map(|l| l.joints),
            wall0_ns,
            mono0_ns,
            tf: ctx.channel_builder("/tf").build(),
            tf_last: Monotonic::default(),
            tf_measured: ctx.channel_builder("/tf_measured").build(),
            tf_measured_last: Monotonic::default(),
            scene: ctx.channel_builder("/scene").build(),
            scene_last: Monotonic::default(),
            feet_scene_due: 0,
            truth_scene_due: 0,
            log: ctx.channel_builder("/log").build(),
            log_last: Monotonic::default(),
            joint_targets: json_channel("/joint_targets", "hexapod.JointTargets")?,
            servo_feedback: json_channel("/servo_feedback", "hexapod.ServoFeedback")?,
            foot_targets: json_channel("/foot_targets", "hexapod.FootTargets")?,
            bus_stats: json_channel("/bus_stats", "hexapod.BusStats")?,
            teleop_command: json_channel("/teleop_command", "hexapod.TeleopCommand")?,
            robot_description: json_channel("/robot_description", "std_msgs/String")?,
            sim_truth: json_channel("/sim/truth", "hexapod.SimTruth")?,
            imu: json_channel("/imu", "hexapod.Imu")?,
            urdf,
        })
    }

    /// The context the channels live on.
    pub fn context(&self) -> &Arc<Context> {
        &self.ctx
    }

    /// The URDF logged on `/robot_description`.
    pub fn urdf(&self) -> &str {
        &self.urdf
    }

    /// The `/robot_description` channel (to send the URDF to a client that subscribes).
    pub fn robot_description_channel(&self) -> Arc<RawChannel> {
        self.robot_description.channel.clone()
    }

    /// The `/robot_description` message.
    pub fn robot_description_json(urdf: &str) -> Vec<u8> {
        json!({ "data": urdf }).to_string().into_bytes()
    }

    /// CLOCK_MONOTONIC ns as ns since the Unix epoch.
    pub fn unix_ns(&self, mono_ns: u64) -> u64 {
        self.wall0_ns
            .saturating_add(mono_ns.saturating_sub(self.mono0_ns))
            .saturating_sub(self.mono0_ns.saturating_sub(mono_ns))
    }

    /// Logs the URDF on `/robot_description` (to every sink).
    pub fn log_robot_description(&mut self, mono_ns: u64) {
        let t = self.unix_ns(mono_ns);
        let value = json!({ "data": self.urdf });
        self.robot_description.log(&value, t);
    }

    /// A new `JointTargets` sample: `/joint_targets` and `/tf` (with the body at `pose`).
    pub fn on_joints(&mut self, targets: &JointTargets, pose: &BodyPose) {
        let t = self.unix_ns(targets.stamp.publish_time_ns);
        self.joint_targets.log(&joint_targets_json(targets), t);
        let t = self.tf_last.next(t);
        let stamp = timestamp(t);
        let mut transforms = vec![body_transform(pose, stamp)];
        transforms.extend(link_transforms(&self.origins, &targets.angles, "", stamp));
        self.tf.log_with_meta(
            &FrameTransforms { transforms },
            PartialMetadata::with_log_time(t),
        );
    }

    /// A new `ServoFeedback` sample: `/servo_feedback`, and `/tf_measured` at most
    /// [`MEASURED_TF_HZ`] times a second with `measured` (the measured joint angles).
    pub fn on_feedback(
        &mut self,
        feedback: &ServoFeedback,
        measured: &[[f64; JOINTS_PER_LEG]; LEGS],
    ) {
        let t = self.unix_ns(feedback.stamp.publish_time_ns);
        self.servo_feedback
            .log(&servo_feedback_json(feedback, &self.joints), t);
        if t >= self.tf_measured_last.0 + 1_000_000_000 / MEASURED_TF_HZ {
            let t = self.tf_measured_last.next(t);
            let stamp = timestamp(t);
            let mut transforms = vec![transform(
                stamp,
                urdf::BASE_LINK.to_owned(),
                format!("{MEASURED_PREFIX}{}", urdf::BASE_LINK),
                Vector3::zeros(),
                &Matrix3::identity(),
            )];
            transforms.extend(link_transforms(
                &self.origins,
                measured,
                MEASURED_PREFIX,
                stamp,
            ));
            self.tf_measured.log_with_meta(
                &FrameTransforms { transforms },
                PartialMetadata::with_log_time(t),
            );
        }
    }

    /// A new `FootTargets` sample: `/foot_targets`, and `/scene` at most [`SCENE_HZ`] times a
    /// second (support polygon and path in the world).
    pub fn on_feet(&mut self, feet: &FootTargets, support: &[[f64; 2]], path: &[[f64; 2]]) {
        let t = self.unix_ns(feet.stamp.publish_time_ns);
        self.foot_targets.log(&foot_targets_json(feet), t);
        if t >= self.feet_scene_due {
            self.feet_scene_due = t + 1_000_000_000 / SCENE_HZ;
            let t = self.scene_last.next(t);
            let update = scene_update(feet, support, path, timestamp(t));
            self.scene
                .log_with_meta(&update, PartialMetadata::with_log_time(t));
        }
    }

    /// A new `SimTruth` sample (finite, checked by the caller): `/sim/truth`, the true body on
    /// `/tf` with its links at `measured` (the measured joint angles, `truth/` prefix), and at
    /// most [`SCENE_HZ`] times a second the contact forces and `path` (the true path, world
    /// (x, y)) on `/scene`.
    pub fn on_truth(
        &mut self,
        truth: &SimTruth,
        measured: &[[f64; JOINTS_PER_LEG]; LEGS],
        path: &[[f64; 2]],
    ) {
        let t = self.unix_ns(truth.stamp.publish_time_ns);
        self.sim_truth.log(&crate::truth::sim_truth_json(truth), t);
        let tf_t = self.tf_last.next(t);
        let stamp = timestamp(tf_t);
        let mut transforms = crate::truth::truth_transforms(truth, stamp);
        transforms.extend(link_transforms(
            &self.origins,
            measured,
            crate::truth::TRUTH_PREFIX,
            stamp,
        ));
        self.tf.log_with_meta(
            &FrameTransforms { transforms },
            PartialMetadata::with_log_time(tf_t),
        );
        if t >= self.truth_scene_due {
            self.truth_scene_due = t + 1_000_000_000 / SCENE_HZ;
            let t = self.scene_last.next(t);
            let update = SceneUpdate {
                deletions: Vec::new(),
                entities: crate::truth::truth_entities(truth, path, timestamp(t)),
            };
            self.scene
                .log_with_meta(&update, PartialMetadata::with_log_time(t));
        }
    }

    /// A new `Imu` sample: `/imu`.
    pub fn on_imu(&mut self, imu: &Imu) {
        let t = self.unix_ns(imu.stamp.publish_time_ns);
        self.imu.log(&crate::truth::imu_json(imu), t);
    }

    /// A new `BusStats` sample.
    pub fn on_bus(&mut self, stats: &BusStats) {
        let t = self.unix_ns(stats.stamp.publish_time_ns);
        self.bus_stats.log(&bus_stats_json(stats), t);
    }

    /// A new `TeleopCommand` sample.
    pub fn on_command(&mut self, command: &TeleopCommand) {
        let t = self.unix_ns(command.stamp.publish_time_ns);
        self.teleop_command.log(&teleop_command_json(command), t);
    }

    /// One `/log` line at `mono_ns`, observed by this process.
    pub fn log(&mut self, mono_ns: u64, level: Level, name: &str, message: String) {
        self.log_entry(mono_ns, level, name, message, String::new());
    }

    /// One `/log` line of a process of the set (a shared-memory [`LogLine`]): its process
    /// name as `name`, its `tracing` target as `file`.
    pub fn log_line(&mut self, mono_ns: u64, level: Level, name: &str, line: &LogLine) {
        let message = format!("[{}] {}", line.pid, line.text());
        self.log_entry(mono_ns, level, name, message, line.target().to_owned());
    }

    fn log_entry(&mut self, mono_ns: u64, level: Level, name: &str, message: String, file: String) {
        let t = self.log_last.next(self.unix_ns(mono_ns));
        let line = Log {
            timestamp: Some(timestamp(t)),
            level: level as i32,
            message,
            name: name.to_owned(),
            file,
            line: 0,
        };
        self.log
            .log_with_meta(&line, PartialMetadata::with_log_time(t));
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rt_config::Config;

    #[test]
    fn link_transforms_follow_the_urdf_to_the_foot_of_kin_fk() {
        let cfg = Config::default();
        let body = Body::from_config(&cfg.robot).unwrap();
        let origins = core::array::from_fn(|leg| urdf::leg_origins(&body, leg));
        let q = [[0.3, -0.2, 0.5, -1.2, 0.4]; LEGS];
        let tfs = link_transforms(&origins, &q, "", timestamp(0));
        assert_eq!(tfs.len(), 36);
        for leg in 0..LEGS {
            // Compose base_link -> foot from the six transforms of the leg.
            let mut t = nalgebra::Isometry3::identity();
            for tf in &tfs[leg * 6..leg * 6 + 6] {
                let v = tf.translation.unwrap();
                let r = tf.rotation.unwrap();
                let rot =
                    UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(r.w, r.x, r.y, r.z));
                t *= nalgebra::Isometry3::from_parts(
                    nalgebra::Translation3::new(v.x, v.y, v.z),
                    rot,
                );
            }
            let fk = body.legs()[leg].forward_body(&hexapod_ik::JointAngles(q[leg]));
            assert!((t.translation.vector - fk.point).norm() < 1e-9);
            assert_eq!(tfs[leg * 6].parent_frame_id, "base_link");
            assert_eq!(
                tfs[leg * 6 + 5].child_frame_id,
                format!("leg{}_foot", leg + 1)
            );
        }
        let m = link_transforms(&origins, &q, MEASURED_PREFIX, timestamp(0));
        assert_eq!(m[0].parent_frame_id, "measured/base_link");
    }

    #[test]
    fn json_messages_carry_the_fields_of_their_schema() {
        let all = schemas();
        let check = |schema: &str, value: serde_json::Value| {
            let s: serde_json::Value = serde_json::from_slice(&all[schema]).unwrap();
            let props = s["properties"].as_object().unwrap();
            let obj = value.as_object().unwrap();
            for k in obj.keys() {
                assert!(props.contains_key(k), "{schema}: {k} not in the schema");
            }
            assert_eq!(props.len(), obj.len(), "{schema}");
        };
        let cfg = Config::default();
        let joints = cfg.robot.legs.each_ref().map(|l| l.joints);
        check(
            "hexapod.JointTargets",
            joint_targets_json(&JointTargets::default()),
        );
        check(
            "hexapod.ServoFeedback",
            servo_feedback_json(&ServoFeedback::default(), &joints),
        );
        check(
            "hexapod.FootTargets",
            foot_targets_json(&FootTargets::default()),
        );
        check("hexapod.BusStats", bus_stats_json(&BusStats::default()));
        check(
            "hexapod.SimTruth",
            crate::truth::sim_truth_json(&SimTruth::default()),
        );
        check("hexapod.Imu", crate::truth::imu_json(&Imu::default()));
        check(
            "hexapod.TeleopCommand",
            teleop_command_json(&TeleopCommand::default()),
        );
        let mut stats = BusStats::default();
        stats.input_time_ns[1] = 7;
        stats.input_to_wire_us[1] = 900;
        let bus = bus_stats_json(&stats);
        assert_eq!(
            bus["inputs"],
            json!([{ "input_time_ns": 7, "input_to_wire_us": 900 }])
        );
    }

    #[test]
    fn log_times_are_mapped_and_strictly_increasing() {
        let mut m = Monotonic::default();
        assert_eq!(m.next(10), 10);
        assert_eq!(m.next(10), 11);
        assert_eq!(m.next(5), 12);
        assert_eq!(m.next(100), 100);
        let ts = timestamp(1_700_000_000_123_456_789);
        assert_eq!(ts.total_nanos(), 1_700_000_000_123_456_789);
    }
}

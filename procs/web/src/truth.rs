//! The simulated robot's ground truth (`SimTruth`, `Imu` of servo-sim) as Foxglove messages:
//! the true body frame, the contact forces as arrows, the true path, and the JSON of
//! `/sim/truth` and `/imu`. Sans-IO: samples in, messages out. On the real robot nothing
//! publishes these topics, and nothing here is logged.
//!
//! # Frames
//!
//! ```text
//!  world (the simulator's: z up, origin under the body's start)
//!    ├─ odom             identity: gait's odometry starts where the body started
//!    │    └─ base_link   the odometry's (commanded) body pose, as without a simulator
//!    └─ truth/base_link  the true pose of the body frame S0
//!         └─ truth/leg{i}_link{j} ... the links at the measured joint angles (telemetry)
//! ```
//!
//! A contact force is an arrow from the foot's contact point along the force of the ground on
//! the foot, [`FORCE_SCALE_M_PER_N`] long per newton (so the robot's 27.7 N weight, carried by
//! three feet of a tripod, makes arrows of about 9 cm).

use foxglove::messages::{
    line_primitive, ArrowPrimitive, Color, FrameTransform, LinePrimitive, Point3, Pose, Quaternion,
    SceneEntity, Timestamp, Vector3 as FgVector3,
};
use nalgebra::{UnitQuaternion, Vector3};
use serde_json::json;
use shm_types::{Imu, SimTruth, LEGS};

/// The simulator's world frame.
pub const WORLD_FRAME: &str = "world";
/// Prefix of the true robot's frames.
pub const TRUTH_PREFIX: &str = "truth/";
/// The true body frame.
pub const TRUTH_BASE_LINK: &str = "truth/base_link";
/// Length of a contact-force arrow per newton, m/N (1 cm per N).
pub const FORCE_SCALE_M_PER_N: f64 = 0.01;
/// Forces below this are not drawn, N.
pub const FORCE_MIN_N: f64 = 0.05;

/// Every number of a truth sample is finite (a sample that is not is dropped and counted).
pub fn truth_is_finite(t: &SimTruth) -> bool {
    let all = |v: &[f64]| v.iter().all(|x| x.is_finite());
    all(&t.position)
        && all(&t.orientation)
        && all(&t.linear_velocity)
        && all(&t.angular_velocity)
        && t.foot_force.iter().all(|f| all(f))
        && t.foot_position.iter().all(|f| all(f))
        && all(&t.foot_slip)
        && t.joint_torque.iter().flatten().all(|x| x.is_finite())
}

/// Every number of an IMU sample is finite.
pub fn imu_is_finite(i: &Imu) -> bool {
    i.accel.iter().chain(&i.gyro).all(|x| x.is_finite())
}

/// The orientation of a truth sample as a unit quaternion (normalised; identity if it is
/// zero).
pub fn orientation(t: &SimTruth) -> UnitQuaternion<f64> {
    let [w, x, y, z] = t.orientation;
    let q = nalgebra::Quaternion::new(w, x, y, z);
    if q.norm() > 1e-9 {
        UnitQuaternion::from_quaternion(q)
    } else {
        UnitQuaternion::identity()
    }
}

/// Foot `leg` (0-based) touches the ground.
pub fn in_contact(t: &SimTruth, leg: usize) -> bool {
    leg < LEGS && t.foot_contact & (1 << leg) != 0
}

/// The name of a divergence code (`null` in the JSON while the simulation is sound).
pub fn divergence_name(code: u8) -> Option<&'static str> {
    match code {
        0 => None,
        1 => Some("non-finite"),
        2 => Some("speed"),
        3 => Some("joint-limit"),
        _ => Some("unknown"),
    }
}

/// The JSON of `/sim/truth` (`hexapod.SimTruth`).
pub fn sim_truth_json(t: &SimTruth) -> serde_json::Value {
    let feet: Vec<serde_json::Value> = (0..LEGS)
        .map(|leg| {
            json!({
                "leg": leg + 1,
                "contact": in_contact(t, leg),
                "force_n": t.foot_force[leg],
                "position_m": t.foot_position[leg],
                "slip_mps": t.foot_slip[leg],
            })
        })
        .collect();
    let [w, x, y, z] = t.orientation;
    let (roll, pitch, yaw) = orientation(t).euler_angles();
    json!({
        "seq": t.stamp.seq,
        "publish_time_ns": t.stamp.publish_time_ns,
        "sim_time_ns": t.sim_time_ns,
        "position_m": t.position,
        "orientation": { "w": w, "x": x, "y": y, "z": z },
        "rpy_rad": [roll, pitch, yaw],
        "linear_velocity_mps": t.linear_velocity,
        "angular_velocity_radps": t.angular_velocity,
        "body_contact": t.body_contact != 0,
        "feet": feet,
        "weight_n": t.foot_force.iter().map(|f| f[2]).sum::<f64>(),
        "joint_torque_nm": t.joint_torque,
        "divergence": divergence_name(t.divergence),
    })
}

/// The JSON of `/imu` (`hexapod.Imu`, body frame S0).
pub fn imu_json(i: &Imu) -> serde_json::Value {
    json!({
        "seq": i.stamp.seq,
        "publish_time_ns": i.stamp.publish_time_ns,
        "sample_time_ns": i.sample_time_ns,
        // The body frame S0, as a real IMU driver's samples would say.
        "frame_id": hexapod_ik::urdf::BASE_LINK,
        "accel_mps2": i.accel,
        "gyro_radps": i.gyro,
        "source": match i.source {
            shm_types::imu_source::SIMULATED => "simulated",
            shm_types::imu_source::MPU6050 => "mpu6050",
            _ => "unknown",
        },
    })
}

fn fg_vec(v: [f64; 3]) -> FgVector3 {
    FgVector3 {
        x: v[0],
        y: v[1],
        z: v[2],
    }
}

fn fg_quat(q: &UnitQuaternion<f64>) -> Quaternion {
    Quaternion {
        x: q.i,
        y: q.j,
        z: q.k,
        w: q.w,
    }
}

/// `world → odom` (identity) and `world → truth/base_link` (the true body pose).
pub fn truth_transforms(t: &SimTruth, stamp: Timestamp) -> Vec<FrameTransform> {
    vec![
        FrameTransform {
            timestamp: Some(stamp),
            parent_frame_id: WORLD_FRAME.to_owned(),
            child_frame_id: crate::telemetry::ODOM_FRAME.to_owned(),
            translation: Some(fg_vec([0.0; 3])),
            rotation: Some(fg_quat(&UnitQuaternion::identity())),
        },
        FrameTransform {
            timestamp: Some(stamp),
            parent_frame_id: WORLD_FRAME.to_owned(),
            child_frame_id: TRUTH_BASE_LINK.to_owned(),
            translation: Some(fg_vec(t.position)),
            rotation: Some(fg_quat(&orientation(t))),
        },
    ]
}

/// The contact-force arrow of each foot that touches: tail at the contact point, along the
/// force, [`FORCE_SCALE_M_PER_N`] per newton; `(tail, head)` in the world, m.
pub fn force_arrows(t: &SimTruth) -> Vec<(usize, [f64; 3], [f64; 3])> {
    (0..LEGS)
        .filter_map(|leg| {
            let f = Vector3::from(t.foot_force[leg]);
            let n = f.norm();
            // A non-finite force (of a sample nobody checked) is not drawn either.
            if !in_contact(t, leg) || !n.is_finite() || n < FORCE_MIN_N {
                return None;
            }
            let tail = Vector3::from(t.foot_position[leg]);
            let head = tail + f * FORCE_SCALE_M_PER_N;
            Some((leg, tail.into(), head.into()))
        })
        .collect()
}

/// The `/scene` entities of the truth, in `world`: the contact forces (arrows, orange; red
/// while the body itself touches the ground) and the true path (green line).
pub fn truth_entities(t: &SimTruth, path: &[[f64; 2]], stamp: Timestamp) -> Vec<SceneEntity> {
    let colour = if t.body_contact != 0 {
        Color {
            r: 1.0,
            g: 0.2,
            b: 0.2,
            a: 1.0,
        }
    } else {
        Color {
            r: 1.0,
            g: 0.55,
            b: 0.1,
            a: 1.0,
        }
    };
    let arrows = force_arrows(t)
        .into_iter()
        .map(|(_, tail, head)| {
            let d = Vector3::from(head) - Vector3::from(tail);
            let len = d.norm();
            // The arrow points along +x of its pose.
            let rot = UnitQuaternion::rotation_between(&Vector3::x(), &d).unwrap_or_else(|| {
                // Antiparallel to x: half a turn about z.
                UnitQuaternion::from_axis_angle(&Vector3::z_axis(), core::f64::consts::PI)
            });
            let head_len = (0.25 * len).min(0.02);
            ArrowPrimitive {
                pose: Some(Pose {
                    position: Some(fg_vec(tail)),
                    orientation: Some(fg_quat(&rot)),
                }),
                shaft_length: len - head_len,
                shaft_diameter: 0.004,
                head_length: head_len,
                head_diameter: 0.012,
                color: Some(colour),
            }
        })
        .collect();
    let entity = |id: &str| SceneEntity {
        timestamp: Some(stamp),
        frame_id: WORLD_FRAME.to_owned(),
        id: id.to_owned(),
        frame_locked: true,
        ..SceneEntity::default()
    };
    let mut forces = entity("contact_forces");
    forces.arrows = arrows;
    let mut walked = entity("true_path");
    if path.len() >= 2 {
        walked.lines.push(LinePrimitive {
            r#type: line_primitive::Type::LineStrip as i32,
            pose: Some(Pose {
                position: Some(fg_vec([0.0; 3])),
                orientation: Some(fg_quat(&UnitQuaternion::identity())),
            }),
            thickness: 0.004,
            scale_invariant: false,
            points: path
                .iter()
                .map(|&[x, y]| Point3 { x, y, z: 0.0005 })
                .collect(),
            color: Some(Color {
                r: 0.3,
                g: 0.85,
                b: 0.45,
                a: 1.0,
            }),
            colors: Vec::new(),
            indices: Vec::new(),
        });
    }
    vec![forces, walked]
}

#[cfg(test)]
mod tests {
    use super::*;

    fn standing() -> SimTruth {
        let mut t = SimTruth {
            position: [0.1, 0.2, 0.07],
            foot_contact: 0b10_1101,
            ..SimTruth::default()
        };
        for leg in 0..LEGS {
            t.foot_position[leg] = [leg as f64 * 0.1, 0.0, 0.0];
            t.foot_force[leg] = [0.0, 0.5, 6.0];
        }
        t
    }

    #[test]
    fn an_arrow_per_foot_in_contact_one_centimetre_per_newton() {
        let t = standing();
        let a = force_arrows(&t);
        assert_eq!(a.iter().map(|x| x.0).collect::<Vec<_>>(), vec![0, 2, 3, 5]);
        let (_, tail, head) = a[1];
        assert_eq!(tail, [0.2, 0.0, 0.0]);
        assert!((head[2] - 0.06).abs() < 1e-12 && (head[1] - 0.005).abs() < 1e-12);
        let e = truth_entities(&t, &[[0.0, 0.0], [0.01, 0.0]], Timestamp::new(1, 0));
        assert_eq!(e[0].arrows.len(), 4);
        let arrow = &e[0].arrows[0];
        let total = arrow.shaft_length + arrow.head_length;
        assert!((total - 0.01 * (36.25f64).sqrt()).abs() < 1e-12);
        assert_eq!(e[1].lines[0].points.len(), 2);
        assert_eq!(e[0].frame_id, "world");
    }

    #[test]
    fn truth_json_has_six_feet_in_leg_order() {
        let mut t = standing();
        t.sim_time_ns = 1_500_000_000;
        t.body_contact = 1;
        let v = sim_truth_json(&t);
        assert_eq!(v["sim_time_ns"], 1_500_000_000u64);
        assert_eq!(v["body_contact"], true);
        let feet = v["feet"].as_array().unwrap();
        assert_eq!(feet.len(), 6);
        assert_eq!(feet[0]["leg"], 1);
        assert_eq!(feet[0]["contact"], true);
        assert_eq!(feet[1]["contact"], false);
        assert_eq!(feet[2]["force_n"], json!([0.0, 0.5, 6.0]));
        assert!((v["weight_n"].as_f64().unwrap() - 36.0).abs() < 1e-12);
        assert_eq!(v["divergence"], serde_json::Value::Null);
        let tf = truth_transforms(&t, Timestamp::new(0, 0));
        assert_eq!(tf[1].child_frame_id, "truth/base_link");
        assert_eq!(tf[1].translation.as_ref().unwrap().z, 0.07);
    }

    #[test]
    fn bad_samples_are_recognised() {
        let mut t = standing();
        assert!(truth_is_finite(&t));
        t.joint_torque[3][2] = f32::NAN;
        assert!(!truth_is_finite(&t));
        let mut i = Imu::default();
        assert!(imu_is_finite(&i));
        i.gyro[1] = f64::INFINITY;
        assert!(!imu_is_finite(&i));
        // A zero quaternion is read as the identity, not as NaN.
        let z = SimTruth {
            orientation: [0.0; 4],
            ..SimTruth::default()
        };
        assert_eq!(orientation(&z), UnitQuaternion::identity());
    }
}

//! The robot in the world, from forward kinematics: where every joint, foot target and the
//! body are, in the odometry frame, for the page and for Foxglove. Sans-IO: samples in,
//! coordinates out.
//!
//! # Frames
//!
//! ```text
//!  world (odometry frame "odom"): the ground is z = 0, x/y/yaw from gait's odometry
//!    └─ body frame S0 ("base_link"): at height h above the ground, turned by the body pose
//!         p_world = Trans(x, y, 0) · Rz(yaw_odo) · (Tᵀ · p_S0 + h·z)
//! ```
//!
//! gait places a foot at ground point g as `p_S0 = T · (g − h·z)` (thesis eq. 6.19 with
//! `T = Y(Ψ)·P(Θ)·R(Φ)`), so the inverse above puts stance feet back on the ground. The body
//! pose (h, Ψ, Θ, Φ) is the *commanded* one of the last teleop command: gait tracks it within
//! its rate limits and does not publish the tracked value.

use nalgebra::{Isometry3, Matrix3, Rotation3, Translation3, UnitQuaternion, Vector3};
use serde::Serialize;
use shm_types::{FootTargets, JointTargets, ServoFeedback, TeleopCommand, LEGS, NOT_AVAILABLE_US};

use hexapod_ik::{Body, JointAngles};
use shm_types::JOINTS_PER_LEG;

/// Points drawn per leg: the mount (servo 1), joints 2..5 and the foot tip.
pub const POINTS_PER_LEG: usize = JOINTS_PER_LEG + 1;

/// The pose of the body in the world.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize)]
pub struct BodyPose {
    /// Odometry position, m.
    pub x: f64,
    /// Odometry position, m.
    pub y: f64,
    /// Odometry heading, rad.
    pub heading: f64,
    /// Commanded height of S0 above the ground, m.
    pub height: f64,
    /// Commanded body yaw Ψ, rad.
    pub yaw: f64,
    /// Commanded body pitch Θ, rad.
    pub pitch: f64,
    /// Commanded body roll Φ, rad.
    pub roll: f64,
}

impl BodyPose {
    /// The pose of the last foot targets (odometry) and the last teleop command (body pose).
    pub fn new(feet: &FootTargets, command: Option<&TeleopCommand>, standing_height: f64) -> Self {
        let mut pose = BodyPose {
            x: feet.odometry.x,
            y: feet.odometry.y,
            heading: feet.odometry.yaw,
            height: standing_height,
            ..BodyPose::default()
        };
        if let Some(c) = command.filter(|c| c.is_finite()) {
            let m = &c.motion;
            (pose.height, pose.yaw, pose.pitch, pose.roll) = (m.height, m.yaw, m.pitch, m.roll);
        }
        pose
    }

    /// gait's `T = Y(Ψ)·P(Θ)·R(Φ)` (hexapod-gait's `BodyPose::rotation`, eq. 6.16–6.18).
    pub fn gait_rotation(&self) -> Matrix3<f64> {
        // Y, P and R of eq. 6.16–6.18 are the transposed elementary rotations.
        let y = Rotation3::from_axis_angle(&Vector3::z_axis(), -self.yaw);
        let p = Rotation3::from_axis_angle(&Vector3::y_axis(), -self.pitch);
        let r = Rotation3::from_axis_angle(&Vector3::x_axis(), -self.roll);
        *(y * p * r).matrix()
    }

    /// Rotation of S0 in the world.
    pub fn rotation(&self) -> Matrix3<f64> {
        let heading = Rotation3::from_axis_angle(&Vector3::z_axis(), self.heading);
        heading.matrix() * self.gait_rotation().transpose()
    }

    /// Origin of S0 in the world, m.
    pub fn translation(&self) -> Vector3<f64> {
        Vector3::new(self.x, self.y, 0.0)
            + Rotation3::from_axis_angle(&Vector3::z_axis(), self.heading)
                * Vector3::new(0.0, 0.0, self.height)
    }

    /// A point of S0 in the world.
    pub fn to_world(&self, p: &Vector3<f64>) -> Vector3<f64> {
        self.rotation() * p + self.translation()
    }

    /// S0 in the world as an isometry (what [`leg_points_at`] takes).
    pub fn isometry(&self) -> Isometry3<f64> {
        let r = Rotation3::from_matrix_unchecked(self.rotation());
        Isometry3::from_parts(
            Translation3::from(self.translation()),
            UnitQuaternion::from_rotation_matrix(&r),
        )
    }
}

/// Joint angles measured by the servos: each servo's last position reading converted to its
/// joint angle, or `fallback` (the commanded angle) for servos never read.
pub fn measured_angles(
    feedback: &ServoFeedback,
    joints: &[[rt_config::JointConfig; JOINTS_PER_LEG]; LEGS],
    fallback: &[[f64; JOINTS_PER_LEG]; LEGS],
) -> [[f64; JOINTS_PER_LEG]; LEGS] {
    core::array::from_fn(|leg| {
        core::array::from_fn(|j| {
            let i = leg * JOINTS_PER_LEG + j;
            if feedback.position_age_us[i] == NOT_AVAILABLE_US {
                fallback[leg][j]
            } else {
                joints[leg][j].counts_to_theta(feedback.position[i])
            }
        })
    })
}

/// The points of every leg in the world: `[leg][mount, joint 2..5, foot]`.
pub fn leg_points(
    body: &Body,
    pose: &BodyPose,
    angles: &[[f64; JOINTS_PER_LEG]; LEGS],
) -> [[Vector3<f64>; POINTS_PER_LEG]; LEGS] {
    leg_points_at(body, &pose.isometry(), angles)
}

/// The points of every leg with S0 at `place` in the world (the odometry's pose, or the true
/// pose of a simulated body): `[leg][mount, joint 2..5, foot]`.
pub fn leg_points_at(
    body: &Body,
    place: &Isometry3<f64>,
    angles: &[[f64; JOINTS_PER_LEG]; LEGS],
) -> [[Vector3<f64>; POINTS_PER_LEG]; LEGS] {
    core::array::from_fn(|leg| {
        let l = &body.legs()[leg];
        let q = JointAngles(angles[leg]);
        let joints = l.joint_points_body(&q);
        let m = l.mount();
        let mut out = [Vector3::zeros(); POINTS_PER_LEG];
        out[0] = (place * nalgebra::Point3::new(m.x, m.y, 0.0)).coords;
        for (slot, p) in out[1..].iter_mut().zip(joints.iter()) {
            *slot = (place * nalgebra::Point3::from(*p)).coords;
        }
        out
    })
}

/// The support polygon: the convex hull (counter-clockwise) of the stance feet's ground
/// points, (x, y) in the world. Fewer than three stance feet give what there is.
pub fn support_polygon(feet: &FootTargets, pose: &BodyPose) -> Vec<[f64; 2]> {
    support_polygon_at(feet, &pose.isometry())
}

/// [`support_polygon`] with S0 at `place` in the world.
pub fn support_polygon_at(feet: &FootTargets, place: &Isometry3<f64>) -> Vec<[f64; 2]> {
    let mut pts: Vec<[f64; 2]> = (0..LEGS)
        .filter(|&leg| feet.in_stance(leg))
        .map(|leg| {
            let w = place * nalgebra::Point3::from(feet.feet[leg]);
            [w.x, w.y]
        })
        .collect();
    convex_hull(&mut pts)
}

/// Andrew's monotone chain: the convex hull of `pts`, counter-clockwise, without repeating the
/// first point; collinear points are dropped.
pub fn convex_hull(pts: &mut [[f64; 2]]) -> Vec<[f64; 2]> {
    pts.sort_by(|a, b| a[0].total_cmp(&b[0]).then(a[1].total_cmp(&b[1])));
    if pts.len() < 3 {
        return pts.to_vec();
    }
    let cross = |o: [f64; 2], a: [f64; 2], b: [f64; 2]| {
        (a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0])
    };
    let mut hull: Vec<[f64; 2]> = Vec::with_capacity(2 * pts.len());
    for pass in 0..2 {
        let start = hull.len();
        let iter: Box<dyn Iterator<Item = &[f64; 2]>> = if pass == 0 {
            Box::new(pts.iter())
        } else {
            Box::new(pts.iter().rev())
        };
        for &p in iter {
            while hull.len() >= start + 2
                && cross(hull[hull.len() - 2], hull[hull.len() - 1], p) <= 0.0
            {
                hull.pop();
            }
            hull.push(p);
        }
        hull.pop();
    }
    hull
}

/// The commanded joint angles of a `JointTargets` sample.
pub fn commanded_angles(targets: &JointTargets) -> [[f64; JOINTS_PER_LEG]; LEGS] {
    targets.angles
}

#[cfg(test)]
mod tests {
    use super::*;
    use rt_config::Config;

    fn standing() -> (Body, FootTargets, [[f64; 5]; 6]) {
        let cfg = Config::default();
        let body = Body::from_config(&cfg.robot).unwrap();
        let hold = hexapod_ik::node::standing_hold(&body, &cfg.robot);
        let mut feet = FootTargets {
            stance_mask: 0b11_1111,
            ..FootTargets::default()
        };
        for (leg, p) in hexapod_ik::default_foot_points(&cfg.robot)
            .iter()
            .enumerate()
        {
            feet.feet[leg] = [p.x, p.y, p.z];
        }
        (body, feet, hold.map(|q| q.0))
    }

    #[test]
    fn a_standing_robot_has_its_feet_on_the_ground_wherever_it_walked() {
        let (body, mut feet, q) = standing();
        feet.odometry = shm_types::Pose2 {
            x: 1.5,
            y: -0.25,
            yaw: 2.0,
        };
        let pose = BodyPose::new(&feet, None, 0.07);
        for leg in leg_points(&body, &pose, &q) {
            assert!(leg[POINTS_PER_LEG - 1].z.abs() < 1e-12, "{leg:?}");
            assert!((leg[0].z - 0.07).abs() < 1e-12, "mount at standing height");
        }
        let hull = support_polygon(&feet, &pose);
        assert_eq!(hull.len(), 6);
        let (cx, cy) = hull
            .iter()
            .fold((0.0, 0.0), |(x, y), p| (x + p[0] / 6.0, y + p[1] / 6.0));
        assert!((cx - 1.5).abs() < 1e-9 && (cy + 0.25).abs() < 1e-9);
    }

    #[test]
    fn a_tilted_body_keeps_the_stance_feet_on_the_ground() {
        // gait's rule p_S0 = T (g - h z): build the feet of a pitched, rolled body.
        let (body, mut feet, _) = standing();
        let cmd = TeleopCommand {
            motion: shm_types::Motion {
                height: 0.08,
                yaw: 0.1,
                pitch: 0.12,
                roll: -0.08,
                ..Default::default()
            },
            ..TeleopCommand::default()
        };
        let pose = BodyPose::new(&feet, Some(&cmd), 0.07);
        let t = pose.gait_rotation();
        let cfg = Config::default();
        let ground = hexapod_ik::default_foot_points(&cfg.robot);
        for (leg, g) in ground.iter().enumerate() {
            let p = t * Vector3::new(g.x, g.y, -0.08);
            feet.feet[leg] = [p.x, p.y, p.z];
        }
        let dirs = [-Vector3::z(); 6];
        let points: [Vector3<f64>; 6] = feet.feet.map(Vector3::from);
        let q: [[f64; 5]; 6] =
            core::array::from_fn(|leg| body.solve_body(&points, &dirs)[leg].angles().unwrap().0);
        for leg in leg_points(&body, &pose, &q) {
            assert!(leg[POINTS_PER_LEG - 1].z.abs() < 1e-9, "{leg:?}");
        }
        // The front of a body pitched nose-down (Θ > 0 tips the front down) is lower.
        let front = pose.to_world(&Vector3::new(0.1, 0.0, 0.0));
        let back = pose.to_world(&Vector3::new(-0.1, 0.0, 0.0));
        assert!((front.z - back.z).abs() > 0.01);
    }

    #[test]
    fn measured_angles_fall_back_to_the_command_for_servos_never_read() {
        let cfg = Config::default();
        let joints = cfg.robot.legs.each_ref().map(|l| l.joints);
        let mut fb = ServoFeedback::default();
        let commanded = [[0.3; 5]; 6];
        // Servo of leg 2, joint 3 read at its centre (Θ = 0).
        fb.position_age_us[7] = 1000;
        fb.position[7] = 24248;
        let m = measured_angles(&fb, &joints, &commanded);
        assert_eq!(m[0][0], 0.3);
        assert!(m[1][2].abs() < 1e-12);
    }

    #[test]
    fn hull_drops_interior_and_collinear_points() {
        let mut pts = vec![
            [0.0, 0.0],
            [1.0, 0.0],
            [1.0, 1.0],
            [0.0, 1.0],
            [0.5, 0.5],
            [0.5, 0.0],
        ];
        let h = convex_hull(&mut pts);
        assert_eq!(h, vec![[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0]]);
        let mut two = vec![[1.0, 0.0], [0.0, 0.0]];
        assert_eq!(convex_hull(&mut two).len(), 2);
    }
}

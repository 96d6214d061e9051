//! The robot's rigid-body model from the configuration: frames, masses, inertias, contact
//! shapes and joint limits. Plain numbers, no rapier types: [`crate::Robot`] turns a
//! [`Model`] into a rapier world.

use hexapod_ik::urdf::{leg_origins, Origin};
use hexapod_ik::Body;
use nalgebra::{Isometry3, Matrix3, Rotation3, Translation3, UnitQuaternion, Vector3};
use rt_config::{RobotConfig, SimWorld};

use crate::{JOINTS_PER_LEG, LEGS};

/// Why a model cannot be built.
#[derive(Debug, Clone, PartialEq)]
#[non_exhaustive]
pub enum BuildError {
    /// The robot geometry is not a valid body (the IK's own check).
    Geometry(String),
    /// A `[sim]` value is unusable.
    Invalid {
        /// The key, e.g. `sim.body.mass_kg`.
        key: &'static str,
        /// Why.
        reason: String,
    },
}

impl core::fmt::Display for BuildError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            Self::Geometry(e) => write!(f, "robot geometry: {e}"),
            Self::Invalid { key, reason } => write!(f, "invalid `{key}`: {reason}"),
        }
    }
}

impl std::error::Error for BuildError {}

/// Mass, centre of mass and inertia about the centre of mass of one rigid part, in its frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MassProps {
    /// Mass, kg.
    pub mass_kg: f64,
    /// Centre of mass, m.
    pub com: Vector3<f64>,
    /// Inertia tensor about the centre of mass, kg·m².
    pub inertia: Matrix3<f64>,
}

impl MassProps {
    const ZERO: MassProps = MassProps {
        mass_kg: 0.0,
        com: Vector3::new(0.0, 0.0, 0.0),
        inertia: Matrix3::new(0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0),
    };

    /// A solid box of `size` (x, y, z), centred at `at`, axes along the frame's.
    fn cuboid(mass_kg: f64, size: [f64; 3], at: Vector3<f64>) -> Self {
        let [x, y, z] = size.map(|s| s * s);
        Self {
            mass_kg,
            com: at,
            inertia: Matrix3::from_diagonal(&Vector3::new(y + z, x + z, x + y)) * (mass_kg / 12.0),
        }
    }

    /// A thin rod from `a` to `b` (a bracket), with a small cross-section.
    fn rod(mass_kg: f64, a: Vector3<f64>, b: Vector3<f64>) -> Self {
        let d = b - a;
        let len = d.norm();
        let c = 0.5 * (a + b);
        // Inertia of a slender rod about its centre: m L²/12 perpendicular to it, plus a 1 cm
        // cross-section (m r²/2 along it, r = 5 mm).
        let r2 = 0.005f64 * 0.005;
        let perp = mass_kg * (len * len / 12.0 + r2 / 4.0);
        let along = mass_kg * r2 / 2.0;
        let u = if len > 1e-12 { d / len } else { Vector3::x() };
        let inertia = Matrix3::identity() * perp + (u * u.transpose()) * (along - perp);
        Self {
            mass_kg,
            com: c,
            inertia,
        }
    }

    /// The sum of two parts (parallel-axis theorem).
    fn add(self, other: MassProps) -> Self {
        let m = self.mass_kg + other.mass_kg;
        if m <= 0.0 {
            return MassProps::ZERO;
        }
        let com = (self.com * self.mass_kg + other.com * other.mass_kg) / m;
        let shift = |p: &MassProps| {
            let d = p.com - com;
            p.inertia + (Matrix3::identity() * d.dot(&d) - d * d.transpose()) * p.mass_kg
        };
        Self {
            mass_kg: m,
            com,
            inertia: shift(&self) + shift(&other),
        }
    }
}

/// A contact shape of a part, in its frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Shape {
    /// A box centred at the frame's origin, half extents (x, y, z), m.
    Cuboid([f64; 3]),
    /// A sphere of `radius` at `centre`.
    Ball {
        /// Centre, m.
        centre: Vector3<f64>,
        /// Radius, m.
        radius: f64,
    },
    /// A capsule from `a` to `b` of `radius`.
    Capsule {
        /// One end, m.
        a: Vector3<f64>,
        /// The other end, m.
        b: Vector3<f64>,
        /// Radius, m.
        radius: f64,
    },
}

/// One link of a leg: its joint, its mass and its contact shape.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LinkModel {
    /// The joint's frame in the parent's frame (the joint turns about its z axis); the
    /// link's frame is this frame turned by the joint angle Θ (the URDF's convention).
    pub joint_origin: Isometry3<f64>,
    /// Joint-angle limits, rad (the servo's mechanical end stops).
    pub limits: (f64, f64),
    /// Mass properties in the link's frame.
    pub mass: MassProps,
    /// Contact shape, if the link has one.
    pub shape: Option<Shape>,
}

/// The whole robot: body, six legs of five links, the ground and the contact parameters.
#[derive(Debug, Clone, PartialEq)]
pub struct Model {
    /// Body mass properties in S0 (the body and its load, without the servos).
    pub body_mass: MassProps,
    /// Each leg's hip: the joint-1 servo's case, fixed to the body; its frame is joint 1's
    /// frame at Θ1 = 0, in S0.
    pub hips: [(Isometry3<f64>, MassProps); LEGS],
    /// Half extents of the body's collision box, m.
    pub body_half_extents: [f64; 3],
    /// The legs' links, `[leg][joint]`.
    pub links: [[LinkModel; JOINTS_PER_LEG]; LEGS],
    /// The foot tip in the frame of link 5, m (the bottom of the foot sphere when the foot
    /// link points straight down).
    pub foot_tip: Vector3<f64>,
    /// Radius of the foot sphere, m.
    pub foot_radius_m: f64,
    /// Reflected rotor inertia of a servo at its output, kg·m² (the joints' armature).
    pub armature_kg_m2: f64,
    /// Ground friction coefficient.
    pub friction: f64,
    /// Restitution of contacts.
    pub restitution: f64,
    /// Physics step, s.
    pub step_s: f64,
}

/// The servo-side figures the model needs: the rotor's inertia and the mechanical end stops
/// (servo angles, degrees). The gear train's friction is the servo model's, in its drive.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ServoMechanics {
    /// Inertia at the output shaft, kg·m².
    pub inertia_kg_m2: f64,
    /// Lowest servo angle the case allows, degrees.
    pub stop_min_deg: f64,
    /// Highest servo angle the case allows, degrees.
    pub stop_max_deg: f64,
}

fn iso(o: &Origin) -> Isometry3<f64> {
    let [r, p, y] = o.rpy;
    let rot = Rotation3::from_euler_angles(r, p, y);
    Isometry3::from_parts(
        Translation3::new(o.xyz[0], o.xyz[1], o.xyz[2]),
        UnitQuaternion::from_rotation_matrix(&rot),
    )
}

impl Model {
    /// The model of `robot` with the masses and ground of `sim` and the servos' `servo`
    /// mechanics.
    ///
    /// # Errors
    /// [`BuildError`] for a geometry the IK refuses or a non-physical value.
    pub fn new(
        robot: &RobotConfig,
        sim: &SimWorld,
        servo: &ServoMechanics,
    ) -> Result<Self, BuildError> {
        let body = Body::from_config(robot).map_err(|e| BuildError::Geometry(e.to_string()))?;
        let legs_cfg = &sim.legs;
        let positive = |key: &'static str, v: f64| {
            if v.is_finite() && v > 0.0 {
                Ok(v)
            } else {
                Err(BuildError::Invalid {
                    key,
                    reason: format!("{v} must be a finite number > 0"),
                })
            }
        };
        positive("sim.body.mass_kg", sim.body.mass_kg)?;
        positive("sim.legs.servo_mass_kg", legs_cfg.servo_mass_kg)?;
        positive("sim.legs.bracket_mass_kg", legs_cfg.bracket_mass_kg)?;
        positive("sim.legs.foot_mass_kg", legs_cfg.foot_mass_kg)?;
        positive("sim.legs.foot_radius_m", legs_cfg.foot_radius_m)?;
        positive("servo inertia", servo.inertia_kg_m2)?;
        if !(sim.step_us >= 100 && sim.step_us <= 1000) {
            return Err(BuildError::Invalid {
                key: "sim.step_us",
                reason: format!("{} is outside 100..=1000", sim.step_us),
            });
        }

        let servo_case =
            |at: Vector3<f64>| MassProps::cuboid(legs_cfg.servo_mass_kg, legs_cfg.servo_size_m, at);
        let half = [
            robot.body_length_m / 2.0,
            robot.body_width_m / 2.0,
            sim.body.thickness_m / 2.0,
        ];
        let body_mass = MassProps::cuboid(
            sim.body.mass_kg,
            half.map(|h| 2.0 * h),
            Vector3::new(0.0, 0.0, sim.body.com_height_m),
        );

        let hips = core::array::from_fn(|leg| {
            let origins = leg_origins(&body, leg);
            (iso(&origins[0]), servo_case(Vector3::zeros()))
        });
        let links = core::array::from_fn(|leg| {
            let origins = leg_origins(&body, leg);
            let dh = body.legs()[leg].dh_table();
            let joints = &robot.legs[leg].joints;
            core::array::from_fn(|j| {
                // The link's frame: the bracket runs up its z axis by d, then out along x by a,
                // to the next joint (or the foot).
                let row = dh[j];
                let knee = Vector3::new(0.0, 0.0, row.d);
                let end = Vector3::new(row.a, 0.0, row.d);
                let (la, lb) = (row.d.abs(), row.a.abs());
                let total = (la + lb).max(1e-9);
                let mb = legs_cfg.bracket_mass_kg;
                let mut mass = MassProps::ZERO;
                if la > 1e-9 {
                    mass = mass.add(MassProps::rod(mb * la / total, Vector3::zeros(), knee));
                }
                if lb > 1e-9 {
                    mass = mass.add(MassProps::rod(mb * lb / total, knee, end));
                }
                let next = iso(&origins[j + 1]).translation.vector;
                mass = if j + 1 < JOINTS_PER_LEG {
                    // The next joint's servo case is carried by this link.
                    mass.add(servo_case(next))
                } else {
                    mass.add(MassProps::cuboid(legs_cfg.foot_mass_kg, [0.01; 3], next))
                };
                let shape = match j {
                    // Femur and tibia: capsules, so a leg lying on the ground rests on them.
                    2 | 3 => Some(Shape::Capsule {
                        a: knee,
                        b: end,
                        radius: legs_cfg.link_radius_m,
                    }),
                    4 => Some(Shape::Ball {
                        centre: end - Vector3::new(legs_cfg.foot_radius_m, 0.0, 0.0),
                        radius: legs_cfg.foot_radius_m,
                    }),
                    _ => None,
                };
                let jc = &joints[j];
                let dir = if jc.direction < 0 { -1.0 } else { 1.0 };
                let theta =
                    |servo_deg: f64| (dir * (servo_deg - 180.0 - jc.offset_deg)).to_radians();
                let (a, b) = (theta(servo.stop_min_deg), theta(servo.stop_max_deg));
                LinkModel {
                    // Joint 1's frame is the hip's own (the hip sits at joint 1's origin).
                    joint_origin: if j == 0 {
                        Isometry3::identity()
                    } else {
                        iso(&origins[j])
                    },
                    limits: (a.min(b), a.max(b)),
                    mass,
                    shape,
                }
            })
        });
        let foot_tip = {
            let row = body.legs()[0].dh_table()[JOINTS_PER_LEG - 1];
            Vector3::new(row.a, 0.0, row.d)
        };
        Ok(Self {
            body_mass,
            hips,
            body_half_extents: half,
            links,
            foot_tip,
            foot_radius_m: legs_cfg.foot_radius_m,
            armature_kg_m2: servo.inertia_kg_m2,
            friction: sim.ground.friction,
            restitution: sim.ground.restitution,
            step_s: f64::from(sim.step_us) * 1e-6,
        })
    }

    /// Total mass of the robot, kg.
    pub fn total_mass_kg(&self) -> f64 {
        self.body_mass.mass_kg
            + self.hips.iter().map(|h| h.1.mass_kg).sum::<f64>()
            + self
                .links
                .iter()
                .flatten()
                .map(|l| l.mass.mass_kg)
                .sum::<f64>()
    }

    /// The frames of every link of leg `leg` for joint angles `angles`, in S0.
    pub fn link_frames(&self, leg: usize, angles: &[f64; JOINTS_PER_LEG]) -> [Isometry3<f64>; 5] {
        let mut t = self.hips[leg].0;
        core::array::from_fn(|j| {
            t *= self.links[leg][j].joint_origin
                * UnitQuaternion::from_axis_angle(&Vector3::z_axis(), angles[j]);
            t
        })
    }
}

/// The joint angles of the configured standing pose: every foot at its default point
/// (`robot.stance_radius_m` out, `robot.standing_height_m` below S0), the foot link straight
/// down, as the gait's first targets put them (`[leg][joint]`, rad).
///
/// # Errors
/// [`BuildError::Geometry`] if the geometry is invalid or a default foot is out of reach.
pub fn standing_angles(robot: &RobotConfig) -> Result<[[f64; JOINTS_PER_LEG]; LEGS], BuildError> {
    angles_at_height(robot, robot.standing_height_m)
}

/// The joint angles with every foot at its default point `height_m` below S0, the foot link
/// straight down (`[leg][joint]`, rad): [`standing_angles`] at another height. At the body's
/// half thickness it is the robot sitting on its belly with its feet on the ground.
///
/// # Errors
/// [`BuildError::Geometry`] if the geometry is invalid or a foot is out of reach.
pub fn angles_at_height(
    robot: &RobotConfig,
    height_m: f64,
) -> Result<[[f64; JOINTS_PER_LEG]; LEGS], BuildError> {
    let body = Body::from_config(robot).map_err(|e| BuildError::Geometry(e.to_string()))?;
    let mut feet = hexapod_ik::default_foot_points(robot);
    for f in &mut feet {
        f.z = -height_m;
    }
    let down = Vector3::new(0.0, 0.0, -1.0);
    let mut out = [[0.0; JOINTS_PER_LEG]; LEGS];
    for (leg, angles) in out.iter_mut().enumerate() {
        let outcome = body.legs()[leg].solve_body(&feet[leg], &down);
        let a = outcome.angles().ok_or_else(|| {
            BuildError::Geometry(format!(
                "leg {}: the default foot point is out of reach",
                leg + 1
            ))
        })?;
        *angles = a.0;
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;
    use approx::assert_relative_eq;

    fn mechanics() -> ServoMechanics {
        ServoMechanics {
            inertia_kg_m2: 5.7e-3,
            stop_min_deg: 10.0,
            stop_max_deg: 350.0,
        }
    }

    #[test]
    fn the_default_robot_weighs_what_the_defaults_file_says() {
        let c = rt_config::Config::default();
        let m = Model::new(&c.robot, &c.sim, &mechanics()).unwrap();
        // 0.6 + 30 × 0.060 + 30 × 0.012 + 6 × 0.010 = 2.82 kg.
        assert_relative_eq!(m.total_mass_kg(), 2.82, epsilon = 1e-9);
        // Symmetric robot: the centre of mass of the body and hips is on the z axis.
        let c = m
            .hips
            .iter()
            .fold(m.body_mass.com * m.body_mass.mass_kg, |acc, (f, h)| {
                acc + (f * nalgebra::Point3::from(h.com)).coords * h.mass_kg
            });
        assert!(c.xy().norm() < 1e-9);
        // Inertias are positive definite.
        for l in m.links.iter().flatten() {
            assert!(l.mass.inertia.symmetric_eigenvalues().min() > 0.0);
        }
        // End stops 10..350° are ±170° of joint angle.
        assert_relative_eq!(m.links[0][0].limits.1, 170f64.to_radians(), epsilon = 1e-12);
    }

    #[test]
    fn link_frames_put_the_foot_where_the_ik_does() {
        let c = rt_config::Config::default();
        let m = Model::new(&c.robot, &c.sim, &mechanics()).unwrap();
        let body = Body::from_config(&c.robot).unwrap();
        let angles = [0.2, -0.1, 0.6, -1.7, -0.4];
        for leg in 0..LEGS {
            let frames = m.link_frames(leg, &angles);
            let tip = frames[4] * nalgebra::Point3::from(m.foot_tip);
            let fk = body.legs()[leg].forward_body(&hexapod_ik::JointAngles(angles));
            assert_relative_eq!(tip.coords, fk.point, epsilon = 1e-12);
        }
    }
}

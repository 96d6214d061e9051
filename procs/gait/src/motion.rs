//! Planar rigid-body motion: body twists, poses in the plane and the SE(2) exponential.
//!
//! The gait works in the ground-aligned body frame N (S0 before the body pose of thesis 6.2 is
//! applied): x forward, y left, z up, origin above the body centre. The body moves in the
//! plane of the ground; its velocity is a twist (forward, left, yaw rate) in N.

/// Velocity of the body in its own ground-aligned frame.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct BodyTwist {
    /// Forward speed, m/s.
    pub vx: f64,
    /// Leftward speed, m/s.
    pub vy: f64,
    /// Yaw rate (counter-clockwise seen from above), rad/s.
    pub yaw_rate: f64,
}

impl BodyTwist {
    /// The twist at rest.
    pub const ZERO: BodyTwist = BodyTwist {
        vx: 0.0,
        vy: 0.0,
        yaw_rate: 0.0,
    };

    /// A twist from its three components (m/s, m/s, rad/s).
    pub const fn new(vx: f64, vy: f64, yaw_rate: f64) -> Self {
        BodyTwist { vx, vy, yaw_rate }
    }

    /// Whether all three components are exactly zero.
    pub fn is_zero(&self) -> bool {
        self.vx == 0.0 && self.vy == 0.0 && self.yaw_rate == 0.0
    }

    /// Speed of the body centre, m/s.
    pub fn speed(&self) -> f64 {
        self.vx.hypot(self.vy)
    }

    /// Velocity (m/s), in the body frame, of a point `p` fixed on the ground seen from the
    /// body: `-(v + ω × p)`. This is the velocity of a stance foot at `p`.
    pub fn ground_point_velocity(&self, p: [f64; 2]) -> [f64; 2] {
        [
            -self.vx + self.yaw_rate * p[1],
            -self.vy - self.yaw_rate * p[0],
        ]
    }

    /// Component-wise `self + k·(other − self)`.
    pub(crate) fn lerp(&self, other: &BodyTwist, k: f64) -> BodyTwist {
        BodyTwist {
            vx: self.vx + k * (other.vx - self.vx),
            vy: self.vy + k * (other.vy - self.vy),
            yaw_rate: self.yaw_rate + k * (other.yaw_rate - self.yaw_rate),
        }
    }

    /// Component-wise scaling.
    pub(crate) fn scaled(&self, k: f64) -> BodyTwist {
        BodyTwist {
            vx: self.vx * k,
            vy: self.vy * k,
            yaw_rate: self.yaw_rate * k,
        }
    }

    /// Body displacement after moving with this twist, held constant, for `t` seconds: the
    /// SE(2) exponential of `twist · t`, expressed in the body frame at the start.
    pub fn displacement(&self, t: f64) -> Displacement {
        let th = self.yaw_rate * t;
        let (vx, vy) = (self.vx * t, self.vy * t);
        // V(θ) = [[sinθ/θ, −(1−cosθ)/θ], [(1−cosθ)/θ, sinθ/θ]]; Taylor series near θ = 0.
        let (s, c) = th.sin_cos();
        let (a, b) = if th.abs() < 1e-6 {
            (1.0 - th * th / 6.0, th / 2.0 - th * th * th / 24.0)
        } else {
            (s / th, (1.0 - c) / th)
        };
        Displacement {
            dx: a * vx - b * vy,
            dy: b * vx + a * vy,
            dyaw: th,
            sin: s,
            cos: c,
        }
    }
}

/// A rigid planar motion of the body, in the body frame at its start.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Displacement {
    /// Translation forward, m.
    pub dx: f64,
    /// Translation left, m.
    pub dy: f64,
    /// Rotation, rad.
    pub dyaw: f64,
    sin: f64,
    cos: f64,
}

impl Displacement {
    /// Where a ground-fixed point at `p` (body frame before the motion) appears in the body
    /// frame after the motion: `R(−θ)(p − d)`.
    pub fn ground_point_after(&self, p: [f64; 2]) -> [f64; 2] {
        let (x, y) = (p[0] - self.dx, p[1] - self.dy);
        [self.cos * x + self.sin * y, -self.sin * x + self.cos * y]
    }

    /// The ground-fixed point (body frame before the motion) that appears at `p` after the
    /// motion: `R(θ)p + d`, the inverse of [`Displacement::ground_point_after`].
    pub fn ground_point_before(&self, p: [f64; 2]) -> [f64; 2] {
        [
            self.cos * p[0] - self.sin * p[1] + self.dx,
            self.sin * p[0] + self.cos * p[1] + self.dy,
        ]
    }
}

/// Pose of the ground-aligned body frame in the world (odometry), planar.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Pose2 {
    /// World x, m.
    pub x: f64,
    /// World y, m.
    pub y: f64,
    /// Heading, rad, wrapped to (−π, π].
    pub yaw: f64,
}

impl Pose2 {
    /// This pose followed by `d` (a displacement in this pose's frame).
    pub fn compose(&self, d: &Displacement) -> Pose2 {
        let (s, c) = self.yaw.sin_cos();
        Pose2 {
            x: self.x + c * d.dx - s * d.dy,
            y: self.y + s * d.dx + c * d.dy,
            yaw: wrap_angle(self.yaw + d.dyaw),
        }
    }
}

/// Wraps an angle to (−π, π].
pub fn wrap_angle(a: f64) -> f64 {
    use core::f64::consts::{PI, TAU};
    let w = a - TAU * ((a + PI) / TAU).floor();
    if w <= -PI {
        w + TAU
    } else {
        w
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use approx::assert_relative_eq;

    #[test]
    fn displacement_of_pure_translation() {
        let d = BodyTwist::new(0.1, -0.05, 0.0).displacement(2.0);
        assert_relative_eq!(d.dx, 0.2, epsilon = 1e-15);
        assert_relative_eq!(d.dy, -0.1, epsilon = 1e-15);
        assert_eq!(d.dyaw, 0.0);
    }

    #[test]
    fn displacement_of_turn_is_an_arc() {
        // Forward at 0.1 m/s turning at 0.5 rad/s: a circle of radius 0.2 m about (0, 0.2).
        let tw = BodyTwist::new(0.1, 0.0, 0.5);
        let t = core::f64::consts::PI; // half a circle: θ = π/2
        let d = tw.displacement(t);
        assert_relative_eq!(d.dx, 0.2, epsilon = 1e-12);
        assert_relative_eq!(d.dy, 0.2, epsilon = 1e-12);
        // The turning centre is ground-fixed and stays at distance 0.2 m from the body.
        let c = d.ground_point_after([0.0, 0.2]);
        assert_relative_eq!(c[0].hypot(c[1]), 0.2, epsilon = 1e-12);
    }

    #[test]
    fn small_angle_series_matches_closed_form() {
        let tw = BodyTwist::new(0.07, 0.03, 1e-7);
        let d = tw.displacement(1.0);
        let tw2 = BodyTwist::new(0.07, 0.03, 2e-6);
        let d2 = tw2.displacement(1.0);
        assert_relative_eq!(d.dx, d2.dx, epsilon = 1e-7);
        assert_relative_eq!(d.dy, d2.dy, epsilon = 1e-7);
    }

    #[test]
    fn before_inverts_after() {
        let d = BodyTwist::new(0.05, 0.02, 0.4).displacement(0.7);
        let p = [0.17, -0.12];
        let q = d.ground_point_before(d.ground_point_after(p));
        assert_relative_eq!(q[0], p[0], epsilon = 1e-15);
        assert_relative_eq!(q[1], p[1], epsilon = 1e-15);
    }

    #[test]
    fn wrap() {
        use core::f64::consts::PI;
        assert_relative_eq!(wrap_angle(3.0 * PI), PI, epsilon = 1e-12);
        assert_relative_eq!(wrap_angle(-PI), PI, epsilon = 1e-12);
        assert_relative_eq!(wrap_angle(0.5), 0.5);
        assert_relative_eq!(wrap_angle(-7.0), -7.0 + 2.0 * PI, epsilon = 1e-12);
    }
}

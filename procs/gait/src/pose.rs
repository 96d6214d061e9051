//! Body pose (thesis 6.2): height and the Euler angles yaw Ψ, pitch Θ, roll Φ, and the
//! smooth tracking of a commanded pose.

use nalgebra::{Matrix3, Vector3};

/// Body height and orientation relative to the ground-aligned frame of the feet.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct BodyPose {
    /// S0 above the ground, m.
    pub height: f64,
    /// Yaw Ψ, rad.
    pub yaw: f64,
    /// Pitch Θ, rad.
    pub pitch: f64,
    /// Roll Φ, rad.
    pub roll: f64,
}

impl BodyPose {
    /// `T = Y(Ψ)·P(Θ)·R(Φ)` of eq. 6.16–6.18, the rotation applied to the foot points
    /// (eq. 6.19 `L_n = T·L`).
    pub fn rotation(&self) -> Matrix3<f64> {
        let (sy, cy) = self.yaw.sin_cos();
        let (sp, cp) = self.pitch.sin_cos();
        let (sr, cr) = self.roll.sin_cos();
        #[rustfmt::skip]
        let y = Matrix3::new(
            cy, sy, 0.0,
            -sy, cy, 0.0,
            0.0, 0.0, 1.0,
        );
        #[rustfmt::skip]
        let p = Matrix3::new(
            cp, 0.0, -sp,
            0.0, 1.0, 0.0,
            sp, 0.0, cp,
        );
        #[rustfmt::skip]
        let r = Matrix3::new(
            1.0, 0.0, 0.0,
            0.0, cr, sr,
            0.0, -sr, cr,
        );
        y * p * r
    }

    /// A foot at ground-frame point (x, y) lifted `z` above the ground, in S0:
    /// `T · [x, y, z − height]ᵀ` (the body centre at `height` above the ground, rotated by T).
    pub(crate) fn to_body(t: &Matrix3<f64>, height: f64, x: f64, y: f64, z: f64) -> Vector3<f64> {
        t * Vector3::new(x, y, z - height)
    }
}

/// One pose coordinate moving toward its target with a speed and an acceleration limit,
/// braking in time so that it stops on the target.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub(crate) struct Tracker {
    pub(crate) value: f64,
    pub(crate) rate: f64,
}

impl Tracker {
    pub(crate) fn at(value: f64) -> Self {
        Tracker { value, rate: 0.0 }
    }

    pub(crate) fn update(&mut self, target: f64, max_rate: f64, max_accel: f64, dt: f64) {
        let e = target - self.value;
        if e.abs() < 1e-12 && self.rate.abs() < max_accel * dt {
            self.value = target;
            self.rate = 0.0;
            return;
        }
        // The fastest speed from which the target can still be reached braking at max_accel,
        // and no faster than reaching it within this step.
        let v_des = e.signum()
            * max_rate
                .min((2.0 * max_accel * e.abs()).sqrt())
                .min(e.abs() / dt);
        let dv = (v_des - self.rate).clamp(-max_accel * dt, max_accel * dt);
        self.rate += dv;
        let next = self.value + self.rate * dt;
        if (target - next) * e <= 0.0 {
            // Reached (or would pass) the target this step.
            self.value = target;
            self.rate = 0.0;
        } else {
            self.value = next;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use approx::assert_relative_eq;

    #[test]
    fn rotation_is_thesis_product() {
        let pose = BodyPose {
            height: 0.07,
            yaw: 0.0,
            pitch: 0.0,
            roll: 0.0,
        };
        assert_relative_eq!(pose.rotation(), Matrix3::identity());
        // Y alone: eq. 6.16 rotates points by −Ψ about z.
        let pose = BodyPose { yaw: 0.3, ..pose };
        let v = pose.rotation() * Vector3::new(1.0, 0.0, 0.0);
        assert_relative_eq!(
            v,
            Vector3::new(0.3f64.cos(), -(0.3f64.sin()), 0.0),
            epsilon = 1e-15
        );
        let pose = BodyPose {
            yaw: 0.2,
            pitch: -0.1,
            roll: 0.15,
            height: 0.07,
        };
        let t = pose.rotation();
        assert_relative_eq!(t * t.transpose(), Matrix3::identity(), epsilon = 1e-14);
        assert_relative_eq!(t.determinant(), 1.0, epsilon = 1e-14);
    }

    #[test]
    fn tracker_reaches_target_within_limits() {
        let mut tr = Tracker::at(0.0);
        let (vmax, amax, dt) = (0.5, 5.0, 0.01);
        let mut prev_rate = 0.0;
        let mut steps = 0;
        while tr.value != 0.2 {
            let before = tr.value;
            tr.update(0.2, vmax, amax, dt);
            assert!(tr.value <= 0.2 && tr.value >= before);
            assert!(tr.rate <= vmax + 1e-12);
            assert!((tr.rate - prev_rate).abs() <= amax * dt + 1e-9 || tr.rate == 0.0);
            prev_rate = tr.rate;
            steps += 1;
            assert!(steps < 200, "did not settle");
        }
        assert_eq!(tr.rate, 0.0);
        // Reverse.
        for _ in 0..200 {
            tr.update(-0.1, vmax, amax, dt);
        }
        assert_eq!(tr.value, -0.1);
    }
}

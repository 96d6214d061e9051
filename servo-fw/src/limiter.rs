//! Set-point limiter and acceleration feed-forward (beyond the thesis; registers 26–28).
//!
//! The thesis's set point is the motion profile itself ([`crate::profile`]): a move from the
//! set point to the new target over the interval between two target writes. Nothing bounds
//! its speed or acceleration, so a 90° target streamed every 10 ms asks 157 rad/s of a motor
//! that turns about 8 rad/s, and a linear profile's speed jumps at every write (its
//! acceleration is a train of Dirac impulses, thesis fig. 2.6). With velocity feed-forward
//! (register 24) such a set point asks the full supply at once and the current trips the
//! 2.5 A protection.
//!
//! The limiter is a second-order filter between the profile and the PID: its reference `r`
//! follows the profile's path `p(t)` as closely as a speed limit `v_max` (register 27) and an
//! acceleration limit `a_max` (register 28) allow, and gives the PID's feed-forward a speed
//! `ṙ` and an acceleration `r̈` the motor can actually produce:
//!
//! ```text
//!  profile p, ṗ ──► limiter (|ṙ| ≤ v_max, |r̈| ≤ a_max, drive voltage ≤ 85 % supply) ──► r, ṙ, r̈
//!                                                                          │
//!      u = PID(calibrated(r) − adc) + K_V ṙ + K_A r̈ + K_F·fade(ṙ)   ◄──────┘
//! ```
//!
//! Each control step the wanted speed is the profile's speed (low-pass filtered,
//! [`SPEED_TAU_S`]) plus the speed that closes the gap `e = p − r` and can still brake to it at
//! `a_max`, `sign(e)·min(√(2 a_max |e|), |e|/max(dt, CLOSE_TAU_S))` ([`CLOSE_TAU_S`]: linear
//! near the path, so small gaps do not make the reference chatter at ±`a_max`), clamped to
//! ±`v_max`; the speed then moves toward it by at most `a_max·dt`. When the
//! speed grows, the acceleration is also bounded by the drive voltage: with the acceleration
//! feed-forward K_A set (register 26), `K_V |ṙ| + K_A r̈ + K_F` must stay within
//! [`DRIVE_BUDGET`] of the supply, so the set point never asks for more speed or torque than
//! the motor can give with a margin left for the PID. The acceleration limit bounds the
//! current during a move: on the simulated RDS3225 (`servo-sim`'s `MotorParams::rds3225`),
//! `i ≈ (J a + τ_c + b ω)/(η K_e)`, so 180 rad/s² is about 1.8 A.
//!
//! Both limits are 0 at power-up, meaning "none": the reference is then the profile
//! itself, `r̈` its own acceleration (0 within a linear segment), and the servo behaves as the
//! thesis's. K_A is in V·s²/rad: `J·R/(η·K_e)` for the motor, about 0.018 on the simulated
//! RDS3225.

use libm::sqrtf;

/// Share of the supply the feed-forward may ask while the limiter speeds the set point up
/// (the rest is left for the PID's corrections).
pub const DRIVE_BUDGET: f32 = 0.85;

/// Time constant of the closing speed near the path, s: within a few degrees of the profile
/// the reference closes the gap `e` at `e / CLOSE_TAU_S` instead of in one control step, so
/// a small gap (a new target write, quantisation) does not make the reference chatter at
/// ±`a_max` (each such pulse is `K_A·a_max` volts of feed-forward, about 4 V with the tuned
/// gains, and a current pulse near the protection's limit).
pub const CLOSE_TAU_S: f32 = 0.010;

/// Time constant of the low-pass filter on the profile's speed, s. The linear profile's
/// speed steps at every target write, by more the more irregular the writes are (a loaded
/// host writes every 6–11 ms, late, bunched or repeated); unfiltered, each step is an
/// acceleration pulse of the reference and of its feed-forward.
pub const SPEED_TAU_S: f32 = 0.010;

/// The limiter's settings (registers 26–28).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Limits {
    /// Set-point speed limit, rad/s; 0 = none.
    pub speed_rad_s: f32,
    /// Set-point acceleration limit, rad/s²; 0 = none.
    pub accel_rad_s2: f32,
}

impl Limits {
    /// No limits (power-up): the reference is the profile.
    pub const NONE: Self = Self {
        speed_rad_s: 0.0,
        accel_rad_s2: 0.0,
    };

    /// Whether either limit is set.
    pub fn is_active(&self) -> bool {
        self.speed_rad_s > 0.0 || self.accel_rad_s2 > 0.0
    }
}

/// The drive voltage the feed-forward may use while speeding up: `K_V`, `K_F` and `K_A` as
/// set in registers 24–26 and the voltage available, V (see [`DRIVE_BUDGET`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DriveBudget {
    /// Velocity feed-forward, V·s/rad.
    pub kv: f32,
    /// Friction feed-forward, V.
    pub kf: f32,
    /// Acceleration feed-forward, V·s²/rad; 0 = no voltage bound on the acceleration.
    pub ka: f32,
    /// Voltage the feed-forward may ask, V.
    pub volts: f32,
}

impl DriveBudget {
    /// The largest acceleration `a` the budget leaves for one step of `dt_s` from speed
    /// `speed` (rad/s): `K_V (|speed| + a dt) + K_A a + K_F ≤ volts`, rad/s²; infinite when
    /// K_A is 0.
    fn accel_at(&self, speed: f32, dt_s: f32) -> f32 {
        if self.ka > 0.0 {
            ((self.volts - self.kv * libm::fabsf(speed) - self.kf) / (self.ka + self.kv * dt_s))
                .max(0.0)
        } else {
            f32::INFINITY
        }
    }
}

/// The reference the PID steers to: position, speed and acceleration.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Reference {
    /// Position, rad.
    pub position_rad: f32,
    /// Speed, rad/s.
    pub speed_rad_s: f32,
    /// Acceleration, rad/s².
    pub accel_rad_s2: f32,
}

/// The limiter's state (see the module docs).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Limiter {
    r: Reference,
    /// The profile's speed, low-pass filtered ([`SPEED_TAU_S`]), rad/s.
    p_speed: f32,
}

impl Limiter {
    /// A reference at rest at `position_rad` (0 if it is not finite).
    pub fn at_rest(position_rad: f32) -> Self {
        let position_rad = if position_rad.is_finite() {
            position_rad
        } else {
            0.0
        };
        Self {
            r: Reference {
                position_rad,
                ..Reference::default()
            },
            p_speed: 0.0,
        }
    }

    /// The reference of the last step.
    pub const fn reference(&self) -> Reference {
        self.r
    }

    /// One control step of `dt_s` seconds toward the profile's position `p_rad`, speed
    /// `p_speed` and acceleration `p_accel`. Without limits the reference is the profile.
    /// Non-finite inputs leave the reference where it is, at rest.
    pub fn step(
        &mut self,
        p_rad: f32,
        p_speed: f32,
        p_accel: f32,
        limits: Limits,
        budget: DriveBudget,
        dt_s: f32,
    ) -> Reference {
        if !(p_rad.is_finite() && p_speed.is_finite() && dt_s.is_finite() && dt_s > 0.0) {
            self.r.speed_rad_s = 0.0;
            self.r.accel_rad_s2 = 0.0;
            self.p_speed = 0.0;
            return self.r;
        }
        if !limits.is_active() {
            self.r = Reference {
                position_rad: p_rad,
                speed_rad_s: p_speed,
                accel_rad_s2: if p_accel.is_finite() { p_accel } else { 0.0 },
            };
            self.p_speed = p_speed;
            return self.r;
        }
        let v_max = if limits.speed_rad_s > 0.0 {
            limits.speed_rad_s
        } else {
            f32::INFINITY
        };
        let a_max = if limits.accel_rad_s2 > 0.0 {
            limits.accel_rad_s2
        } else {
            f32::INFINITY
        };
        let e = p_rad - self.r.position_rad;
        let d = libm::fabsf(e);
        self.p_speed +=
            (p_speed.clamp(-v_max, v_max) - self.p_speed) * (dt_s / SPEED_TAU_S).min(1.0);
        let p_speed = self.p_speed;
        // The discrete braking curve: from v, braking by a·dt a step covers v²/(2a) − v·dt/2
        // (Euler steps), so the speed that still stops at the profile is the root of
        // v²/(2a) + v·dt/2 = d; and never more than reaches it in this step.
        let close = if a_max.is_finite() {
            let h = 0.5 * a_max * dt_s;
            (sqrtf(h * h + 2.0 * a_max * d) - h).min(d / dt_s.max(CLOSE_TAU_S))
        } else {
            d / dt_s.max(CLOSE_TAU_S)
        };
        let wanted = (p_speed + close.copysign(e)).clamp(-v_max, v_max);
        let v0 = self.r.speed_rad_s;
        let dv = wanted - v0;
        // Speeding up (|v| grows) is bounded by the drive voltage too; braking is not.
        let speeding_up = dv * v0 > 0.0 || v0 == 0.0;
        let a = if speeding_up {
            a_max.min(budget.accel_at(v0, dt_s))
        } else {
            a_max
        };
        let dv = if a.is_finite() {
            dv.clamp(-a * dt_s, a * dt_s)
        } else {
            dv
        };
        let v1 = v0 + dv;
        let accel = if a_max.is_finite() { dv / dt_s } else { 0.0 };
        let position = self.r.position_rad + v1 * dt_s;
        if position.is_finite() && v1.is_finite() && accel.is_finite() {
            self.r = Reference {
                position_rad: position,
                speed_rad_s: v1,
                accel_rad_s2: accel,
            };
        }
        self.r
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const DT: f32 = 0.00214;
    const NO_BUDGET: DriveBudget = DriveBudget {
        kv: 0.0,
        kf: 0.0,
        ka: 0.0,
        volts: 6.0,
    };

    #[test]
    fn without_limits_the_reference_is_the_profile() {
        let mut l = Limiter::at_rest(1.0);
        let r = l.step(1.5, 2.0, 3.0, Limits::NONE, NO_BUDGET, DT);
        assert_eq!(
            r,
            Reference {
                position_rad: 1.5,
                speed_rad_s: 2.0,
                accel_rad_s2: 3.0
            }
        );
    }

    #[test]
    fn a_step_becomes_a_trapezoid_within_the_limits() {
        let limits = Limits {
            speed_rad_s: 6.0,
            accel_rad_s2: 150.0,
        };
        let mut l = Limiter::at_rest(0.0);
        let target = core::f32::consts::FRAC_PI_2;
        let (mut peak_v, mut peak_a, mut over) = (0.0f32, 0.0f32, 0.0f32);
        let mut settled_at = None;
        for k in 0..400 {
            let r = l.step(target, 0.0, 0.0, limits, NO_BUDGET, DT);
            peak_v = peak_v.max(r.speed_rad_s.abs());
            peak_a = peak_a.max(r.accel_rad_s2.abs());
            over = over.max(r.position_rad - target);
            if settled_at.is_none() && (r.position_rad - target).abs() < 1e-3 {
                settled_at = Some(k);
            }
        }
        assert!(peak_v <= 6.0 + 1e-4 && peak_v > 5.9, "{peak_v}");
        assert!(peak_a <= 150.0 + 1e-2, "{peak_a}");
        assert!(over < 2e-3, "overshoot {over}");
        // Time-optimal: T = d/v + v/a = 0.262 + 0.040 s.
        let t = settled_at.unwrap() as f32 * DT;
        assert!((0.29..0.32).contains(&t), "{t}");
        let r = l.reference();
        assert!((r.position_rad - target).abs() < 1e-3 && r.speed_rad_s.abs() < 0.5);
    }

    #[test]
    fn the_drive_budget_bounds_speeding_up() {
        let limits = Limits {
            speed_rad_s: 0.0,
            accel_rad_s2: 1000.0,
        };
        let budget = DriveBudget {
            kv: 0.73,
            kf: 0.09,
            ka: 0.018,
            volts: 5.1,
        };
        let mut l = Limiter::at_rest(0.0);
        for _ in 0..2000 {
            let r = l.step(100.0, 0.0, 0.0, limits, budget, DT);
            let ff = budget.kv * r.speed_rad_s + budget.ka * r.accel_rad_s2 + budget.kf;
            assert!(ff <= 5.1 + 1e-3, "{ff}");
        }
        // The speed approaches (5.1 - 0.09) / 0.73 = 6.86 rad/s.
        assert!((l.reference().speed_rad_s - 6.86).abs() < 0.05);
    }

    #[test]
    fn follows_a_slow_profile_exactly_and_survives_bad_input() {
        let limits = Limits {
            speed_rad_s: 6.0,
            accel_rad_s2: 150.0,
        };
        let mut l = Limiter::at_rest(0.0);
        let mut worst = 0.0f32;
        for k in 1..500 {
            let t = k as f32 * DT;
            let p = 0.5 * libm::sinf(3.0 * t); // 1.5 rad/s, 4.5 rad/s² peaks
            let r = l.step(p, 1.5 * libm::cosf(3.0 * t), 0.0, limits, NO_BUDGET, DT);
            if k > 50 {
                worst = worst.max((r.position_rad - p).abs());
            }
        }
        assert!(worst < 0.01, "{worst}");
        let before = l.reference().position_rad;
        let r = l.step(f32::NAN, 0.0, 0.0, limits, NO_BUDGET, DT);
        assert_eq!(r.position_rad, before);
        assert_eq!(
            Limiter::at_rest(f32::INFINITY).reference().position_rad,
            0.0
        );
    }
}

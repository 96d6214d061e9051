//! Built-in demo paths: motion commands as a pure function of time, so `hexapod run --demo
//! square` walks the robot without a remote.
//!
//! The square: stand for 1 s, then four times "walk straight for 4 s, turn 90° in place".
//! The time argument is taken modulo the path's period, and the teleop process passes
//! CLOCK_MONOTONIC itself, so two teleop instances overlapping during a hot swap command the
//! same thing at the same instant.

use core::f64::consts::FRAC_PI_2;
use core::str::FromStr;

/// A demo path.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum DemoPath {
    /// Four straight sides joined by 90° turns in place.
    Square,
}

impl FromStr for DemoPath {
    type Err = String;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s {
            "square" => Ok(DemoPath::Square),
            other => Err(format!("unknown demo path `{other}` (known: square)")),
        }
    }
}

/// The planar motion a demo path commands at one instant.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct DemoMotion {
    /// Forward speed. [m/s]
    pub vx: f64,
    /// Sideways speed. [m/s]
    pub vy: f64,
    /// Turn rate. [rad/s]
    pub yaw_rate: f64,
}

/// Walking speed of the demo as a fraction of the configured limit.
const SPEED_FRACTION: f64 = 0.6;
/// Turn rate of the demo as a fraction of the configured limit.
const TURN_FRACTION: f64 = 0.8;
/// Length of one straight side. [s]
const SIDE_S: f64 = 4.0;
/// Pause before the first side. [s]
const STAND_S: f64 = 1.0;

impl DemoPath {
    /// Duration of one lap at a turn rate of `turn_rate` rad/s. [s]
    pub fn period(self, turn_rate: f64) -> f64 {
        match self {
            DemoPath::Square => STAND_S + 4.0 * (SIDE_S + FRAC_PI_2 / turn_rate),
        }
    }

    /// The motion at time `t` seconds, for a robot limited to `max_speed` m/s and
    /// `max_yaw_rate` rad/s (both positive).
    pub fn motion(self, t: f64, max_speed: f64, max_yaw_rate: f64) -> DemoMotion {
        match self {
            DemoPath::Square => {
                let speed = SPEED_FRACTION * max_speed;
                let turn = TURN_FRACTION * max_yaw_rate;
                if !(t.is_finite() && speed > 0.0 && turn > 0.0) {
                    return DemoMotion::default();
                }
                let turn_s = FRAC_PI_2 / turn;
                let mut u = t.rem_euclid(self.period(turn));
                if u < STAND_S {
                    return DemoMotion::default();
                }
                u = (u - STAND_S) % (SIDE_S + turn_s);
                if u < SIDE_S {
                    DemoMotion {
                        vx: speed,
                        ..DemoMotion::default()
                    }
                } else {
                    DemoMotion {
                        yaw_rate: turn,
                        ..DemoMotion::default()
                    }
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_square_walks_four_sides_and_turns_a_full_circle() {
        let path = DemoPath::Square;
        let (vmax, wmax) = (0.1, 0.5);
        let period = path.period(TURN_FRACTION * wmax);
        let dt = 1e-3;
        let (mut x, mut y, mut yaw) = (0.0f64, 0.0f64, 0.0f64);
        let mut t = 0.0;
        while t < period {
            let m = path.motion(t, vmax, wmax);
            assert!(m.vx.abs() <= vmax && m.yaw_rate.abs() <= wmax);
            x += (m.vx * yaw.cos() - m.vy * yaw.sin()) * dt;
            y += (m.vx * yaw.sin() + m.vy * yaw.cos()) * dt;
            yaw += m.yaw_rate * dt;
            t += dt;
        }
        assert!((yaw - 2.0 * core::f64::consts::PI).abs() < 0.01, "{yaw}");
        assert!(x.hypot(y) < 0.01, "back near the start: ({x}, {y})");
        // It does walk: the first side is straight ahead.
        assert!(path.motion(STAND_S + 1.0, vmax, wmax).vx > 0.0);
        assert_eq!(path.motion(0.5, vmax, wmax), DemoMotion::default());
    }

    #[test]
    fn non_finite_time_or_limits_stand_still() {
        let p = DemoPath::Square;
        assert_eq!(p.motion(f64::NAN, 0.1, 0.5), DemoMotion::default());
        assert_eq!(p.motion(3.0, 0.0, 0.5), DemoMotion::default());
        assert_eq!("square".parse(), Ok(DemoPath::Square));
        assert!("circle".parse::<DemoPath>().is_err());
    }
}

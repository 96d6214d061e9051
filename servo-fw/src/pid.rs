//! The position controller: PID of thesis eq. 2.2, `C(s) = (k_D s² + k_P s + k_I) / s`,
//! i.e. `u = k_P e + k_I ∫e dt + k_D de/dt`, run every T_cycle = 2.14 ms.
//!
//! # Units
//!
//! The thesis's calibration spline maps the wanted angle to "the value that must be on the
//! potentiometer (from the ADC)" (2.4.4), so the controller compares potentiometer readings,
//! and "the result of the PID controller is a voltage" (2.4.3). This crate therefore measures
//! the error as the **potentiometer voltage at the ADC input, in volts**:
//!
//! ```text
//! e [V] = (s(p_ref) - adc) [counts] * adc_volts_per_count      (3.3 V / 4095 for the 12-bit ADC)
//! u [V] = motor voltage, saturated to ±supply (6 V), sent as PWM duty u / supply
//! ```
//!
//! so the gains are K_P in V/V, K_I in V/(V·s) = 1/s and K_D in V·s/V = s. With the
//! thesis's K_P = 4 the numbers fit its observations: the RDS3225 potentiometer spans about
//! 3.3 V over roughly 270–300°, so a 90° step is an error of about 1.0–1.1 V and asks for
//! about 4–4.4 V, under the 6 V supply; the proportional band reaches the supply only at about
//! ±1.5 V (≈ 120°). Raising K_P raises the voltage of the first instants of a step and with it
//! the peak current, which is the limit the thesis hit at K_P ≈ 5.1 (2.5 A). The thesis's
//! K_I = 0.0001 /s is effectively off (an error of 0.1 V integrates to 10 µV in a second),
//! and K_D = 0.01 s puts the derivative zero at 400 rad/s. Had the error been in radians,
//! K_P = 4 V/rad would saturate at the first instants of every 90° step whatever K_P is,
//! and in ADC counts or degrees the loop would be bang-bang; neither matches fig. 2.7.
//!
//! # Feed-forward (beyond the thesis)
//!
//! The thesis's loop is PID only. With the error in volts, the P loop alone follows a moving
//! set point with a lag of `K_e / (K_P · 0.63 V/rad)`, about 0.29 s at K_P = 4 (the motor's
//! back EMF, `K_e` ≈ 0.72 V·s/rad at the output, has to be bought with error), and it stops
//! short of a target by the error that overcomes the gearbox's friction. This project adds two
//! feed-forward terms from the motion profile ([`crate::profile`]), registers 24 and 25:
//!
//! ```text
//! u = K_P e + K_I ∫e dt + K_D de/dt + K_V ω_ref + K_F · clamp(ω_ref / ω_F, -1, 1)
//! ```
//!
//! `ω_ref` is the set point's speed (rad/s at the output, the profile's derivative), `K_V` in
//! V·s/rad supplies the back EMF (≈ `K_e` plus the viscous friction's share `b·R/K_t`), and
//! `K_F` in V the Coulomb friction (`τ_c·R/K_t`), faded in over `|ω_ref| < ω_F` =
//! [`FRICTION_SPEED_RAD_S`] so it does not chatter at rest. Both are 0 at power-up, so a
//! servo behaves as the thesis's until the host writes them.
//!
//! # Discretisation and anti-windup
//!
//! Fixed step `dt` (the ADC-paced T_cycle; the loop does not measure time). P on the error,
//! I by forward Euler, D as the backward difference of the error (no filter: with K_D = 0.01 s
//! one ADC count of noise moves the output by 4 mV; the first step after a reset has D = 0).
//! Anti-windup by conditional integration: the integral is not advanced while the output is
//! saturated and the error pushes further into saturation, nor while the error is larger
//! than [`INTEGRAL_BAND_V`] (about 9°: during a large step the P term and the feed-forward do
//! the work, and an integral wound up on the way would overshoot), and the integral term
//! itself is clamped to ±supply. So a K_I large enough to remove the friction's steady error
//! in a fraction of a second (tens of 1/s) acts near the set point only. Integral state is kept in volts, so changing K_I does not bump the
//! output. Each term is bounded to ±10⁶ V before the sum, so huge (but finite) gains saturate
//! instead of producing `inf - inf = NaN`; the output is never NaN.

/// Control period of the thesis, T_cycle = 2.14 ms, in seconds.
pub const T_CYCLE_S: f32 = 0.00214;

const TERM_LIMIT_V: f32 = 1.0e6;

/// The integral only integrates errors up to this magnitude, V at the ADC input (0.1 V is
/// about 9° of a 300° potentiometer track).
pub const INTEGRAL_BAND_V: f32 = 0.1;

/// Set-point speed over which the friction feed-forward fades in, rad/s (about 6°/s).
pub const FRICTION_SPEED_RAD_S: f32 = 0.1;

/// Feed-forward gains (registers 24, 25 and 26, this project's extension; see the module
/// docs and [`crate::limiter`]).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct FeedForward {
    /// Velocity feed-forward K_V, V·s/rad (at the output shaft).
    pub kv: f32,
    /// Friction feed-forward K_F, V.
    pub kf: f32,
    /// Acceleration feed-forward K_A, V·s²/rad (at the output shaft).
    pub ka: f32,
}

impl FeedForward {
    /// Off (power-up): the thesis's loop.
    pub const OFF: Self = Self {
        kv: 0.0,
        kf: 0.0,
        ka: 0.0,
    };

    /// Whether every gain is finite and non-negative (the register rule).
    pub fn is_valid(&self) -> bool {
        [self.kv, self.kf, self.ka]
            .iter()
            .all(|g| g.is_finite() && *g >= 0.0)
    }

    /// The feed-forward voltage for a set point moving at `speed_rad_s` with acceleration
    /// `accel_rad_s2`, V: [`FeedForward::voltage`] plus `K_A · accel` (a non-finite
    /// acceleration counts as 0; bounded to ±10⁶ V).
    pub fn voltage_with_accel(&self, speed_rad_s: f32, accel_rad_s2: f32) -> f32 {
        let a = if accel_rad_s2.is_finite() {
            accel_rad_s2
        } else {
            0.0
        };
        (self.voltage(speed_rad_s) + self.ka * a).clamp(-TERM_LIMIT_V, TERM_LIMIT_V)
    }

    /// The feed-forward voltage for a set-point speed `speed_rad_s`, V (0 for a non-finite
    /// speed; bounded to ±10⁶ V, the caller saturates the sum).
    pub fn voltage(&self, speed_rad_s: f32) -> f32 {
        if !speed_rad_s.is_finite() {
            return 0.0;
        }
        let fade = (speed_rad_s / FRICTION_SPEED_RAD_S).clamp(-1.0, 1.0);
        (self.kv * speed_rad_s + self.kf * fade).clamp(-TERM_LIMIT_V, TERM_LIMIT_V)
    }
}

/// PID gains. Units in the module docs: K_P V/V, K_I 1/s, K_D s.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PidGains {
    /// Proportional gain, V/V.
    pub kp: f32,
    /// Integral gain, 1/s.
    pub ki: f32,
    /// Derivative gain, s.
    pub kd: f32,
}

impl PidGains {
    /// The thesis's gains (2.4.3): K_P = 4, K_I = 0.0001, K_D = 0.01.
    pub const THESIS: Self = Self {
        kp: 4.0,
        ki: 0.0001,
        kd: 0.01,
    };

    /// Whether every gain is finite and non-negative (the register rule).
    pub fn is_valid(&self) -> bool {
        [self.kp, self.ki, self.kd]
            .iter()
            .all(|g| g.is_finite() && *g >= 0.0)
    }
}

impl Default for PidGains {
    fn default() -> Self {
        Self::THESIS
    }
}

/// Discrete PID controller with output saturation and anti-windup.
#[derive(Debug, Clone, PartialEq)]
pub struct Pid {
    gains: PidGains,
    dt_s: f32,
    limit_v: f32,
    integral_v: f32,
    prev_error: Option<f32>,
}

impl Pid {
    /// A controller with `gains`, step `dt_s` (s) and output limit `limit_v` (V, the supply).
    ///
    /// Invalid arguments are replaced, never trusted: gains that are not finite and
    /// non-negative by [`PidGains::THESIS`], a step that is not finite and positive by
    /// [`T_CYCLE_S`], and a limit that is not finite and positive by 0 (output always 0).
    pub fn new(gains: PidGains, dt_s: f32, limit_v: f32) -> Self {
        let gains = if gains.is_valid() {
            gains
        } else {
            PidGains::THESIS
        };
        let dt_s = if dt_s.is_finite() && dt_s > 0.0 {
            dt_s
        } else {
            T_CYCLE_S
        };
        let limit_v = if limit_v.is_finite() && limit_v > 0.0 {
            limit_v
        } else {
            0.0
        };
        Self {
            gains,
            dt_s,
            limit_v,
            integral_v: 0.0,
            prev_error: None,
        }
    }

    /// The gains.
    pub const fn gains(&self) -> PidGains {
        self.gains
    }

    /// Replaces the gains if they are valid (finite, non-negative); returns whether it did.
    /// The integral state (in volts) is kept.
    pub fn set_gains(&mut self, gains: PidGains) -> bool {
        if gains.is_valid() {
            self.gains = gains;
            true
        } else {
            false
        }
    }

    /// Output limit, V.
    pub const fn limit_v(&self) -> f32 {
        self.limit_v
    }

    /// Step, s.
    pub const fn dt_s(&self) -> f32 {
        self.dt_s
    }

    /// Integral term, V.
    pub const fn integral_v(&self) -> f32 {
        self.integral_v
    }

    /// Clears the integral and the derivative memory (after the motor was off).
    pub fn reset(&mut self) {
        self.integral_v = 0.0;
        self.prev_error = None;
    }

    /// One control step with error `error_v` (V at the ADC input, set point minus
    /// measurement); returns the motor voltage in V, within ±limit. A non-finite error is
    /// treated as 0.
    pub fn step(&mut self, error_v: f32) -> f32 {
        self.step_with_feedforward(error_v, 0.0)
    }

    /// [`Pid::step`] with a feed-forward voltage `ff_v` added before the saturation (and seen
    /// by the anti-windup); a non-finite `ff_v` counts as 0.
    pub fn step_with_feedforward(&mut self, error_v: f32, ff_v: f32) -> f32 {
        let e = if error_v.is_finite() { error_v } else { 0.0 };
        let ff = if ff_v.is_finite() {
            ff_v.clamp(-TERM_LIMIT_V, TERM_LIMIT_V)
        } else {
            0.0
        };
        let lim = self.limit_v;
        let bound = |v: f32| v.clamp(-TERM_LIMIT_V, TERM_LIMIT_V);
        let p = bound(self.gains.kp * e);
        let d = match self.prev_error {
            Some(prev) => bound(self.gains.kd * (e - prev) / self.dt_s),
            None => 0.0,
        };
        let i_next = (self.integral_v + bound(self.gains.ki * e * self.dt_s)).clamp(-lim, lim);
        let unsat = p + i_next + d + ff;
        let winding = (unsat > lim && e > 0.0) || (unsat < -lim && e < 0.0);
        if !winding && e.abs() <= INTEGRAL_BAND_V {
            self.integral_v = i_next;
        }
        self.prev_error = Some(e);
        (p + self.integral_v + d + ff).clamp(-lim, lim)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn proportional_response_matches_thesis_scale() {
        let mut pid = Pid::new(PidGains::THESIS, T_CYCLE_S, 6.0);
        // 1.0 V of potentiometer error (about 90°) asks 4 V plus a negligible I term.
        let u = pid.step(1.0);
        assert!((u - 4.0).abs() < 1e-3, "{u}");
        // Large errors saturate at the supply.
        assert_eq!(pid.step(3.0), 6.0);
        assert_eq!(pid.step(-3.0), -6.0);
    }

    #[test]
    fn derivative_and_integral_terms() {
        let g = PidGains {
            kp: 0.0,
            ki: 2.0,
            kd: 0.01,
        };
        let mut pid = Pid::new(g, 0.002, 6.0);
        assert_eq!(pid.step(0.0), 0.0); // first step: no derivative
        let u = pid.step(0.1); // D = 0.01 * 0.1 / 0.002 = 0.5, I = 2 * 0.1 * 0.002
        assert!((u - (0.5 + 0.0004)).abs() < 1e-6, "{u}");
        let u = pid.step(0.1); // D = 0, I accumulates
        assert!((u - 0.0008).abs() < 1e-6, "{u}");
    }

    #[test]
    fn anti_windup() {
        let g = PidGains {
            kp: 4.0,
            ki: 50.0,
            kd: 0.0,
        };
        let mut pid = Pid::new(g, T_CYCLE_S, 6.0);
        for _ in 0..10_000 {
            assert_eq!(pid.step(2.0), 6.0);
        }
        // Saturated all along with a same-sign error: the integral did not wind up ...
        assert!(pid.integral_v() < 0.25, "{}", pid.integral_v());
        // ... so the output leaves saturation as soon as the error reverses.
        assert!(pid.step(-0.1) < 0.0);
        // And it is bounded by the supply even when it can grow.
        let mut pid = Pid::new(
            PidGains {
                kp: 0.0,
                ki: 1e6,
                kd: 0.0,
            },
            T_CYCLE_S,
            6.0,
        );
        for _ in 0..100 {
            pid.step(1.0);
        }
        assert!(pid.integral_v() <= 6.0);
    }

    #[test]
    fn integral_acts_only_near_the_set_point() {
        let g = PidGains {
            kp: 4.0,
            ki: 20.0,
            kd: 0.0,
        };
        let mut pid = Pid::new(g, T_CYCLE_S, 6.0);
        for _ in 0..100 {
            pid.step(0.5); // a large step: P works, the integral waits
        }
        assert_eq!(pid.integral_v(), 0.0);
        for _ in 0..100 {
            pid.step(0.03); // friction's steady error: integrated
        }
        assert!((pid.integral_v() - 100.0 * 20.0 * 0.03 * T_CYCLE_S).abs() < 1e-4);
    }

    #[test]
    fn feedforward_adds_before_saturation() {
        let ff = FeedForward {
            kv: 0.72,
            kf: 0.1,
            ka: 0.02,
        };
        assert!((ff.voltage_with_accel(2.0, 10.0) - (1.44 + 0.1 + 0.2)).abs() < 1e-5);
        assert_eq!(ff.voltage_with_accel(0.0, f32::NAN), 0.0);
        assert!((ff.voltage(2.0) - (1.44 + 0.1)).abs() < 1e-6);
        assert!((ff.voltage(-0.05) - (-0.036 - 0.05)).abs() < 1e-6);
        assert_eq!(ff.voltage(0.0), 0.0);
        assert_eq!(ff.voltage(f32::NAN), 0.0);
        assert!(
            FeedForward::OFF.is_valid()
                && !FeedForward {
                    kv: -1.0,
                    ..FeedForward::OFF
                }
                .is_valid()
        );
        let mut pid = Pid::new(PidGains::THESIS, T_CYCLE_S, 6.0);
        assert!((pid.step_with_feedforward(0.0, 1.5) - 1.5).abs() < 1e-6);
        assert_eq!(pid.step_with_feedforward(1.0, 5.0), 6.0);
        pid.reset();
        assert_eq!(pid.step_with_feedforward(0.0, f32::INFINITY), 0.0);
    }

    #[test]
    fn never_nan() {
        let huge = PidGains {
            kp: f32::MAX,
            ki: f32::MAX,
            kd: f32::MAX,
        };
        let mut pid = Pid::new(huge, T_CYCLE_S, 6.0);
        for e in [1.0, -1.0, f32::NAN, f32::INFINITY, 0.0, 1e30, -1e30] {
            let u = pid.step(e);
            assert!(u.is_finite() && u.abs() <= 6.0, "{e} -> {u}");
        }
        let mut bad = Pid::new(
            PidGains {
                kp: f32::NAN,
                ki: -1.0,
                kd: 0.0,
            },
            f32::NAN,
            -6.0,
        );
        assert_eq!(bad.gains(), PidGains::THESIS);
        assert_eq!(bad.dt_s(), T_CYCLE_S);
        assert_eq!(bad.step(1.0), 0.0);
        assert!(!bad.set_gains(PidGains {
            kp: -1.0,
            ki: 0.0,
            kd: 0.0
        }));
    }

    #[test]
    fn reset_clears_memory() {
        let mut pid = Pid::new(
            PidGains {
                kp: 1.0,
                ki: 10.0,
                kd: 1.0,
            },
            0.01,
            6.0,
        );
        pid.step(0.05);
        pid.step(0.05);
        assert!(pid.integral_v() > 0.0);
        pid.reset();
        assert_eq!(pid.integral_v(), 0.0);
        assert!((pid.step(0.05) - (0.05 + 0.005)).abs() < 1e-6);
    }
}

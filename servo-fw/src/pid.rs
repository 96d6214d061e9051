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
//! # Discretisation and anti-windup
//!
//! Fixed step `dt` (the ADC-paced T_cycle; the loop does not measure time). P on the error,
//! I by forward Euler, D as the backward difference of the error (no filter: with K_D = 0.01 s
//! one ADC count of noise moves the output by 4 mV; the first step after a reset has D = 0).
//! Anti-windup by conditional integration: the integral is not advanced while the output is
//! saturated and the error pushes further into saturation, and the integral term itself is
//! clamped to ±supply. Integral state is kept in volts, so changing K_I does not bump the
//! output. Each term is bounded to ±10⁶ V before the sum, so huge (but finite) gains saturate
//! instead of producing `inf - inf = NaN`; the output is never NaN.

/// Control period of the thesis, T_cycle = 2.14 ms, in seconds.
pub const T_CYCLE_S: f32 = 0.00214;

const TERM_LIMIT_V: f32 = 1.0e6;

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
        let e = if error_v.is_finite() { error_v } else { 0.0 };
        let lim = self.limit_v;
        let bound = |v: f32| v.clamp(-TERM_LIMIT_V, TERM_LIMIT_V);
        let p = bound(self.gains.kp * e);
        let d = match self.prev_error {
            Some(prev) => bound(self.gains.kd * (e - prev) / self.dt_s),
            None => 0.0,
        };
        let i_next = (self.integral_v + bound(self.gains.ki * e * self.dt_s)).clamp(-lim, lim);
        let unsat = p + i_next + d;
        let winding = (unsat > lim && e > 0.0) || (unsat < -lim && e < 0.0);
        if !winding {
            self.integral_v = i_next;
        }
        self.prev_error = Some(e);
        (p + self.integral_v + d).clamp(-lim, lim)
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
        pid.step(0.5);
        pid.step(0.5);
        pid.reset();
        assert_eq!(pid.integral_v(), 0.0);
        assert!((pid.step(0.5) - (0.5 + 0.05)).abs() < 1e-6);
    }
}

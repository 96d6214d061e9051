//! Step response of one simulated servo, as in thesis fig. 2.7: the firmware's PID, profile
//! and protection against the plant, commanded through real request frames.
//!
//! The experiment, in virtual time (the servo's EEPROM holds 1 Mbaud; frames are fed byte by
//! byte at 10 µs a byte, spaced beyond the firmware's busy time):
//!
//! ```text
//!  t = -95 ms … -46 ms   write K_P, K_I, K_D, K_V, K_F, profile, measurement ratio, current limit
//!  t = -39 ms            motor on: the set point starts where the servo stands (from_deg)
//!  t = 0                 target write to_deg: the firmware moves the set point along the
//!                        profile in its move_time_max (200 ms; an isolated write)
//!  t = 0 … seconds       one sample per 2.14 ms control cycle
//! ```
//!
//! The current in the samples is what the firmware's current ADC reads when it samples every
//! cycle (the magnitude just after the previous PWM update); [`StepResponse::peak_current_a`]
//! is the largest magnitude at any plant sub-step. By default the firmware samples the current
//! every cycle (measurement ratio 1) with its 2.5 A limit, so a gain that draws more than that
//! trips the protection as the thesis observed above K_P = 5.1.

use servo_fw::protocol::{Payload, Request};
use servo_fw::{Baud, FirmwareConfig, PidGains, ProfileKind, Register};

use crate::plant::{LoadTorque, MotorParams, Potentiometer};
use crate::unit::{SimServo, UnitError, UnitSpec};

/// Control period, µs.
pub const T_CYCLE_US: u64 = 2_140;

/// Default target streaming period, µs: the bus scheduler's 10 ms update (ARCHITECTURE.md 3, 7).
pub const DEFAULT_TARGET_PERIOD_US: u64 = 10_000;

/// What to simulate.
#[derive(Debug, Clone, Copy)]
pub struct StepSpec {
    /// PID gains written to registers 7–9.
    pub gains: PidGains,
    /// Velocity feed-forward K_V written to register 24, V·s/rad (0: off, the thesis's loop).
    pub kv: f32,
    /// Friction feed-forward K_F written to register 25, V (0: off).
    pub kf: f32,
    /// Acceleration feed-forward K_A written to register 26, V·s²/rad (0: off).
    pub ka: f32,
    /// Set-point speed limit written to register 27, rad/s (0: none, the thesis's set point).
    pub speed_limit_rad_s: f32,
    /// Set-point acceleration limit written to register 28, rad/s² (0: none).
    pub accel_limit_rad_s2: f32,
    /// Start angle, degrees.
    pub from_deg: f64,
    /// Target angle, degrees (45…315).
    pub to_deg: f64,
    /// Length of the record after the target write, s.
    pub seconds: f64,
    /// Motion profile (register 6).
    pub profile: ProfileKind,
    /// Measurement ratio (register 12): control steps per current sample.
    pub measurement_ratio: u8,
    /// Current limit (register 10), A.
    pub current_limit_a: f32,
    /// Plant parameters.
    pub motor: MotorParams,
    /// Load torque.
    pub load: LoadTorque,
    /// Potentiometer (the calibration is measured from it).
    pub pot: Potentiometer,
    /// How the host commands the target: `Some(period)` rewrites it every `period` µs, as the
    /// bus scheduler streams targets (the firmware then moves in `period`, so the step reaches
    /// the PID within one period); `None` writes it once, and the firmware moves in its
    /// `move_time_max` (200 ms).
    pub target_period_us: Option<u64>,
}

impl Default for StepSpec {
    fn default() -> Self {
        Self {
            gains: PidGains::THESIS,
            kv: 0.0,
            kf: 0.0,
            ka: 0.0,
            speed_limit_rad_s: 0.0,
            accel_limit_rad_s2: 0.0,
            from_deg: 135.0,
            to_deg: 225.0,
            seconds: 1.0,
            profile: ProfileKind::Linear,
            measurement_ratio: 1,
            current_limit_a: 2.5,
            motor: MotorParams::rds3225(),
            load: LoadTorque::default(),
            pot: Potentiometer::default(),
            target_period_us: Some(DEFAULT_TARGET_PERIOD_US),
        }
    }
}

/// One control cycle of the record.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StepSample {
    /// Time since the target write, s.
    pub t_s: f64,
    /// Commanded target, degrees (from_deg before the write, to_deg after).
    pub target_deg: f64,
    /// The firmware's profile set point, degrees.
    pub set_point_deg: f64,
    /// True output angle of the plant, degrees.
    pub position_deg: f64,
    /// Motor current magnitude as the current ADC reads it (107 µs after the PWM update of
    /// the previous cycle, see [`crate::unit`]), A.
    pub current_a: f64,
    /// Motor voltage the firmware commanded, V.
    pub voltage_v: f64,
}

/// The result of a step simulation.
#[derive(Debug, Clone, PartialEq)]
pub struct StepResponse {
    /// The gains used.
    pub gains: PidGains,
    /// One sample per control cycle from the target write on.
    pub samples: Vec<StepSample>,
    /// Largest current magnitude at any plant sub-step after the target write, A.
    pub peak_current_a: f64,
    /// Whether the firmware's protection tripped (motor off, error 2 latched).
    pub tripped: bool,
    /// Largest excursion beyond the target in the step direction, degrees (≥ 0).
    pub overshoot_deg: f64,
    /// Time after which the position stays within ±2 % of the step of the target, s
    /// (`None` if it never settles within the record).
    pub settling_time_s: Option<f64>,
}

/// Errors of a step simulation.
#[derive(Debug, Clone, Copy, PartialEq)]
#[non_exhaustive]
pub enum StepError {
    /// The servo could not be built.
    Unit(UnitError),
    /// An angle is outside the target range 45…315° or not finite.
    Angle(f64),
    /// The record length is not finite or not in (0, 60] s.
    Seconds(f64),
    /// The firmware rejected or lost a set-up frame (register number).
    Setup(u8),
}

impl core::fmt::Display for StepError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            Self::Unit(e) => write!(f, "{e}"),
            Self::Angle(a) => write!(f, "angle {a}° is outside the target range 45…315°"),
            Self::Seconds(s) => write!(f, "record length {s} s is not in (0, 60]"),
            Self::Setup(r) => write!(f, "the firmware did not accept the write to register {r}"),
        }
    }
}

impl std::error::Error for StepError {}

const ID: u8 = 1;
const BYTE_US: u64 = 10; // 1 Mbaud

fn counts(deg: f64) -> u16 {
    servo_fw::registers::rad_to_counts(deg.to_radians())
}

/// Feeds one request frame to the firmware, one byte per 10 µs ending at `t_us`.
fn send(servo: &mut SimServo, request: &Request, t_us: u64) {
    let mut buf = [0u8; servo_fw::protocol::MAX_FRAME_LEN];
    let Ok(n) = request.emit(&mut buf) else {
        return;
    };
    let start = t_us.saturating_sub(n as u64 * BYTE_US);
    for (k, &b) in buf[..n].iter().enumerate() {
        servo
            .firmware_mut()
            .on_rx_byte(b, start + (k as u64 + 1) * BYTE_US);
    }
}

/// Simulates one step response.
///
/// # Errors
/// [`StepError`].
pub fn simulate_step(spec: &StepSpec) -> Result<StepResponse, StepError> {
    for a in [spec.from_deg, spec.to_deg] {
        if !(a.is_finite() && (45.0..=315.0).contains(&a)) {
            return Err(StepError::Angle(a));
        }
    }
    if !(spec.seconds.is_finite() && spec.seconds > 0.0 && spec.seconds <= 60.0) {
        return Err(StepError::Seconds(spec.seconds));
    }
    let unit = UnitSpec {
        id: ID,
        baud: Baud::B1M,
        motor: spec.motor,
        load: spec.load,
        pot: spec.pot,
        calibration_error_deg: [0.0; 7],
        start_angle_deg: spec.from_deg,
        firmware: FirmwareConfig::default(),
        eeprom_file: None,
    };
    let mut servo = SimServo::new(&unit).map_err(StepError::Unit)?;

    // Set-up frames, 7 ms apart (beyond the 2 ms / 5 ms busy times), then motor on.
    let t0: u64 = 100_000;
    let setup = [
        Request::write(ID, Register::Kp as u8, Payload::from_f32(spec.gains.kp)),
        Request::write(ID, Register::Ki as u8, Payload::from_f32(spec.gains.ki)),
        Request::write(ID, Register::Kd as u8, Payload::from_f32(spec.gains.kd)),
        Request::write(ID, Register::Kv as u8, Payload::from_f32(spec.kv)),
        Request::write(ID, Register::Kf as u8, Payload::from_f32(spec.kf)),
        Request::write(ID, Register::Ka as u8, Payload::from_f32(spec.ka)),
        Request::write(
            ID,
            Register::SpeedLimit as u8,
            Payload::from_f32(spec.speed_limit_rad_s),
        ),
        Request::write(
            ID,
            Register::AccelLimit as u8,
            Payload::from_f32(spec.accel_limit_rad_s2),
        ),
        Request::write(
            ID,
            Register::Profile as u8,
            Payload::from_u8(spec.profile as u8),
        ),
        Request::write(
            ID,
            Register::MeasurementRatio as u8,
            Payload::from_u8(spec.measurement_ratio),
        ),
        Request::write(
            ID,
            Register::Current as u8,
            Payload::from_f32(spec.current_limit_a),
        ),
        Request::write(ID, Register::MotorEnable as u8, Payload::from_u8(1)),
    ];
    let mut frames: Vec<(u64, Request)> = setup
        .iter()
        .enumerate()
        .map(|(k, r)| (5_000 + 7_000 * k as u64, *r))
        .collect();
    let end = t0 + (spec.seconds * 1e6).round() as u64;
    let target = |deg: f64| {
        Request::write(
            ID,
            Register::TargetPosition as u8,
            Payload::from_u16(counts(deg)),
        )
    };
    match spec.target_period_us {
        Some(p) => {
            // From 5 ms after motor-on, on a grid through t0, to the end of the record. The
            // firmware's busy time after a target write is 5 ms: shorter periods lose frames.
            let p = p.max(u64::from(FirmwareConfig::default().busy_target_us) + 1);
            let first = frames.last().map_or(0, |f| f.0) + 5_000;
            let mut t = t0 - (t0 - first) / p * p;
            while t <= end {
                frames.push((t, target(if t < t0 { spec.from_deg } else { spec.to_deg })));
                t += p;
            }
        }
        None => frames.push((t0, target(spec.to_deg))),
    }
    let mut next_frame = 0;

    let mut samples = Vec::with_capacity(((end - t0) / T_CYCLE_US + 1) as usize);
    let mut t = 0u64;
    while t <= end {
        // Frames due before this control step.
        while let Some(&(tf, ref req)) = frames.get(next_frame) {
            if tf > t {
                break;
            }
            servo.integrate_to(tf);
            let before = servo.firmware().counters().frames_for_me;
            send(&mut servo, req, tf);
            if servo.firmware().counters().frames_for_me != before + 1
                || servo.firmware().counters().rejected != 0
            {
                return Err(StepError::Setup(req.register));
            }
            if tf == t0 {
                servo.reset_peak_current();
            }
            next_frame += 1;
        }
        let volts = servo.control_step(t);
        if t >= t0 {
            let plant = servo.plant();
            samples.push(StepSample {
                t_s: (t - t0) as f64 * 1e-6,
                target_deg: spec.to_deg,
                set_point_deg: f64::from(servo.firmware().reference().position_rad).to_degrees(),
                position_deg: plant.angle_deg(),
                current_a: servo.current_sample_a(),
                voltage_v: f64::from(volts),
            });
        }
        t += T_CYCLE_US;
    }

    let dir = (spec.to_deg - spec.from_deg).signum();
    let overshoot_deg = samples
        .iter()
        .map(|s| dir * (s.position_deg - spec.to_deg))
        .fold(0.0, f64::max);
    let band = 0.02 * (spec.to_deg - spec.from_deg).abs();
    let settling_time_s = match samples
        .iter()
        .rposition(|s| (s.position_deg - spec.to_deg).abs() > band)
    {
        None => samples.first().map(|s| s.t_s),
        Some(k) if k + 1 < samples.len() => Some(samples[k + 1].t_s),
        Some(_) => None,
    };
    Ok(StepResponse {
        gains: spec.gains,
        samples,
        peak_current_a: servo.peak_current_a(),
        tripped: servo.firmware().trip().is_some(),
        overshoot_deg,
        settling_time_s,
    })
}

#[cfg(test)]
mod tests {
    //! The thesis's observations of fig. 2.7 (2.4.3), with the firmware's own PID.
    use super::*;

    fn step(kp: f32, limit: f32) -> StepResponse {
        let spec = StepSpec {
            gains: PidGains {
                kp,
                ..PidGains::THESIS
            },
            current_limit_a: limit,
            ..StepSpec::default()
        };
        simulate_step(&spec).unwrap()
    }

    #[test]
    fn thesis_fig_2_7_kp_4_moves_90_degrees_without_reaching_2_5_a() {
        let r = step(4.0, 2.5);
        assert!(!r.tripped);
        assert!(r.peak_current_a < 2.2, "peak {}", r.peak_current_a);
        assert!(r.overshoot_deg < 0.5, "overshoot {}", r.overshoot_deg);
        // 90 % of the step in about 0.7 s (the loop is soft: 2.5 V/rad at K_P = 4 with the
        // error in volts at the ADC), within 5° of the target by the end of the second.
        let t90 = r
            .samples
            .iter()
            .find(|s| s.position_deg >= 135.0 + 0.9 * 90.0)
            .unwrap()
            .t_s;
        assert!(t90 < 0.8, "t90 {t90}");
        let last = r.samples.last().unwrap();
        assert!(
            (last.position_deg - 225.0).abs() < 5.0,
            "end {}",
            last.position_deg
        );
        assert_eq!(r.samples.len(), 468); // 1 s of 2.14 ms cycles
    }

    #[test]
    fn the_p_loop_comes_to_rest_inside_the_friction_dead_band() {
        // Coulomb friction (0.03 N·m) needs 0.05 A, i.e. about 0.1 V: at 2.5 V/rad that is an
        // error of about 2°, which K_I = 0.0001 /s does not integrate away.
        let spec = StepSpec {
            seconds: 4.0,
            ..StepSpec::default()
        };
        let r = simulate_step(&spec).unwrap();
        let last = r.samples.last().unwrap();
        let err = 225.0 - last.position_deg;
        assert!(err > 0.5 && err < 3.0, "error {err}");
        let before = &r.samples[r.samples.len() - 50];
        assert!(
            (last.position_deg - before.position_deg).abs() < 0.05,
            "at rest"
        );
    }

    #[test]
    fn thesis_fig_2_7_the_peak_current_reaches_2_5_a_at_kp_5_1() {
        // Protection out of the way to see the current the gain asks for.
        let peaks: Vec<f64> = [2.5, 4.0, 4.6, 5.1, 6.0]
            .iter()
            .map(|&kp| step(kp, 100.0).peak_current_a)
            .collect();
        assert!(peaks.windows(2).all(|w| w[1] > w[0]), "{peaks:?}");
        assert!((peaks[3] - 2.5).abs() < 0.06, "K_P = 5.1: {}", peaks[3]);
        assert!(peaks[2] < 2.45, "K_P = 4.6: {}", peaks[2]);
        assert!(peaks[4] > 2.5, "K_P = 6: {}", peaks[4]);
    }

    #[test]
    fn above_kp_5_1_the_firmware_protection_trips() {
        assert!(!step(5.1, 2.5).tripped);
        let r = step(6.0, 2.5);
        assert!(r.tripped);
        // Motor off: the firmware commands 0 V from the trip on.
        assert_eq!(r.samples.last().unwrap().voltage_v, 0.0);
    }

    #[test]
    fn an_isolated_write_moves_along_the_200_ms_profile() {
        let spec = StepSpec {
            target_period_us: None,
            ..StepSpec::default()
        };
        let r = simulate_step(&spec).unwrap();
        // The set point reaches the target at T = 200 ms (within a control cycle).
        let at = r
            .samples
            .iter()
            .find(|s| (s.set_point_deg - 225.0).abs() < 1e-3)
            .unwrap()
            .t_s;
        assert!((at - 0.2).abs() < 0.003, "{at}");
        assert!(r.peak_current_a < step(4.0, 2.5).peak_current_a);
    }

    #[test]
    fn bad_specs_are_rejected() {
        let bad = StepSpec {
            to_deg: 10.0,
            ..StepSpec::default()
        };
        assert_eq!(simulate_step(&bad), Err(StepError::Angle(10.0)));
        let bad = StepSpec {
            from_deg: f64::NAN,
            ..StepSpec::default()
        };
        assert!(matches!(simulate_step(&bad), Err(StepError::Angle(_))));
        let bad = StepSpec {
            seconds: 0.0,
            ..StepSpec::default()
        };
        assert_eq!(simulate_step(&bad), Err(StepError::Seconds(0.0)));
        // A gain the register file rejects (negative) is reported, not simulated.
        let bad = StepSpec {
            gains: PidGains {
                kp: -1.0,
                ..PidGains::THESIS
            },
            ..StepSpec::default()
        };
        assert_eq!(
            simulate_step(&bad),
            Err(StepError::Setup(Register::Kp as u8))
        );
    }
}

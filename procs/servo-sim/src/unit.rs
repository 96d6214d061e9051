//! One simulated servo: the unchanged firmware ([`servo_fw::Servo`]) wired to its plant.
//!
//! ```text
//!            on_rx_byte / poll_tx (bus, see bus.rs)
//!                      │
//!   ┌──────────────────┴───────────────────┐
//!   │ servo_fw::Servo<SimStorage>          │ control_step(t, adc, current?, temperature?)
//!   └──────────────────┬───────────────────┘            ▲            │ motor V
//!                      │                                 │            ▼
//!                      │          Potentiometer::adc ◄── Plant ◄── H-bridge (held between steps)
//! ```
//!
//! [`SimServo::control_step`] integrates the plant from the previous control instant to `now`
//! with the bridge voltage the firmware chose at the previous step (zero-order hold, as the
//! PWM duty is held for one ADC period), then samples the potentiometer through the ADC, the
//! current (only when the firmware asks for a sample: the chip converts the current channel
//! once per `measurement ratio` cycles) and the temperature, and runs one firmware control
//! step. The current conversion is modelled as started right after the PWM update, so the
//! sample handed to a control step is the current one sub-step (107 µs) after the previous
//! update: where a voltage step's current peaks, before the back EMF builds up. (Sampling at
//! the end of the period would read about 8 % less in a step response.) The temperature stands for the driver's thermal-shutdown sensing (the board has no
//! other temperature sensor); the plant's winding temperature is used.

use std::path::PathBuf;

use servo_fw::{Calibration, CalibrationPoint, FirmwareConfig, MemStorage, Persistent, Servo};

use crate::eeprom::SimStorage;

use crate::plant::{
    sensed_current_a, Bridge, LoadTorque, MotorParams, ParamError, Plant, Potentiometer,
};

/// Plant integration sub-step, µs: 20 sub-steps per 2.14 ms control period.
pub const SUBSTEP_US: u64 = 107;

/// Errors of building a simulated servo.
#[derive(Debug, Clone, Copy, PartialEq)]
#[non_exhaustive]
pub enum UnitError {
    /// A plant parameter is invalid.
    Param(ParamError),
    /// The calibration measured from the potentiometer is unusable.
    Calibration(servo_fw::CalibrationError),
    /// The firmware configuration is invalid.
    Firmware(servo_fw::ConfigError),
    /// The EEPROM file could not be created.
    Eeprom(std::io::ErrorKind),
}

impl core::fmt::Display for UnitError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            Self::Param(e) => write!(f, "{e}"),
            Self::Calibration(e) => write!(f, "{e}"),
            Self::Firmware(e) => write!(f, "{e}"),
            Self::Eeprom(e) => write!(f, "cannot create the EEPROM file: {e}"),
        }
    }
}

impl std::error::Error for UnitError {}

impl From<ParamError> for UnitError {
    fn from(e: ParamError) -> Self {
        Self::Param(e)
    }
}

/// The calibration the thesis's procedure would store for potentiometer `pot`
/// ([`Potentiometer::calibration_points`] through [`servo_fw::Calibration::new`]).
///
/// # Errors
/// The firmware's calibration error (a characteristic too bent to be monotonic).
pub fn measured_calibration(
    pot: &Potentiometer,
) -> Result<Calibration, servo_fw::CalibrationError> {
    let pts = pot
        .calibration_points()
        .map(|(angle_rad, adc)| CalibrationPoint { angle_rad, adc });
    Calibration::new(pts)
}

/// What a simulated servo is built from.
#[derive(Debug, Clone)]
pub struct UnitSpec {
    /// ID stored in the EEPROM.
    pub id: u8,
    /// Baud rate stored in the EEPROM.
    pub baud: servo_fw::Baud,
    /// Motor parameters.
    pub motor: MotorParams,
    /// Load torque.
    pub load: LoadTorque,
    /// Potentiometer characteristic (the calibration is measured from it).
    pub pot: Potentiometer,
    /// Error of the angle each of the seven factory calibration points was measured at,
    /// degrees (0: exact).
    pub calibration_error_deg: [f64; 7],
    /// Start angle, degrees.
    pub start_angle_deg: f64,
    /// Firmware configuration (the supply voltage is taken from `motor`).
    pub firmware: FirmwareConfig,
    /// File holding the EEPROM; `None` keeps it in memory. An existing file's ID and baud
    /// win over `id` and `baud`.
    pub eeprom_file: Option<PathBuf>,
}

/// The firmware and the plant of one servo.
#[derive(Debug, Clone)]
pub struct SimServo {
    fw: Servo<SimStorage>,
    plant: Plant,
    pot: Potentiometer,
    bridge: Bridge,
    last_step_us: Option<u64>,
    peak_current_a: f64,
    /// The current-channel conversion: taken just after the PWM update, A (magnitude).
    current_sample_a: f64,
    sample_armed: bool,
    /// What the firmware powers up with (its EEPROM is kept across power cycles).
    boot_calibration: Calibration,
    boot_config: FirmwareConfig,
    /// The servo has power (see [`SimServo::power_off`]).
    powered: bool,
    /// The output's mechanics come from outside (the robot's body): the time of the last
    /// [`SimServo::follow`], µs; `None` when the plant integrates its own shaft.
    external_since_us: Option<u64>,
}

impl SimServo {
    /// Powers a servo up.
    ///
    /// # Errors
    /// [`UnitError`].
    pub fn new(spec: &UnitSpec) -> Result<Self, UnitError> {
        spec.pot.validate()?;
        let plant = Plant::new(spec.motor, spec.load, spec.start_angle_deg)?;
        let calibration = if spec.calibration_error_deg.iter().all(|e| *e == 0.0) {
            measured_calibration(&spec.pot)
        } else {
            let pts = spec.pot.calibration_points();
            Calibration::new(core::array::from_fn(|j| CalibrationPoint {
                angle_rad: pts[j].0 + spec.calibration_error_deg[j].to_radians(),
                adc: pts[j].1,
            }))
        }
        .map_err(UnitError::Calibration)?;
        let initial = Persistent {
            id: spec.id,
            baud: spec.baud,
        };
        let storage = match &spec.eeprom_file {
            None => SimStorage::Mem(MemStorage::with(initial)),
            Some(path) => {
                SimStorage::file(path, initial).map_err(|e| UnitError::Eeprom(e.kind()))?
            }
        };
        let firmware = FirmwareConfig {
            supply_v: spec.motor.supply_v as f32,
            ..spec.firmware
        };
        let fw = Servo::new(storage, calibration, firmware).map_err(UnitError::Firmware)?;
        Ok(Self {
            boot_calibration: calibration,
            boot_config: firmware,
            powered: true,
            fw,
            plant,
            pot: spec.pot,
            bridge: Bridge::Coast,
            last_step_us: None,
            peak_current_a: 0.0,
            current_sample_a: 0.0,
            sample_armed: false,
            external_since_us: None,
        })
    }

    /// Hands the output's mechanics to the robot's body (`true`): from now on the plant only
    /// computes the motor's drive ([`SimServo::drive`]) and takes the angle and speed the body
    /// gives ([`SimServo::follow`]).
    pub fn set_external_mechanics(&mut self, external: bool, now_us: u64) {
        self.external_since_us = external.then_some(now_us);
    }

    /// Whether the body computes this servo's mechanics.
    pub fn has_external_mechanics(&self) -> bool {
        self.external_since_us.is_some()
    }

    /// What the servo does to its output over the next physics step: `(τ0, c)`, output torque
    /// `τ0 − c·ω` in the servo's own sense (see [`Plant::drive`]).
    pub fn drive(&self) -> (f64, f64) {
        self.plant.drive(self.bridge)
    }

    /// The body's step ending at `now_us` (of `h_s` seconds) left the output at `theta_rad`
    /// turning at `omega_rad_s` (servo angle, radians).
    pub fn follow(&mut self, now_us: u64, theta_rad: f64, omega_rad_s: f64, h_s: f64) {
        self.plant.follow(self.bridge, theta_rad, omega_rad_s, h_s);
        let i = self.plant.current_a().abs();
        self.peak_current_a = self.peak_current_a.max(i);
        if self.sample_armed {
            self.current_sample_a = i;
            self.sample_armed = false;
        }
        self.external_since_us = Some(now_us);
        self.last_step_us = Some(now_us);
    }

    /// The output angle at `now_us`, degrees: the plant's, or with the body's mechanics the
    /// last step's angle carried on at its speed (a step is up to 1 ms old).
    fn angle_deg_at(&self, now_us: u64) -> f64 {
        match self.external_since_us {
            Some(t) => {
                let dt = now_us.saturating_sub(t) as f64 * 1e-6;
                (self.plant.angle_rad() + self.plant.speed_rad_s() * dt).to_degrees()
            }
            None => self.plant.angle_deg(),
        }
    }

    /// The firmware.
    pub fn firmware(&self) -> &Servo<SimStorage> {
        &self.fw
    }

    /// The firmware, mutable (the bus feeds it bytes).
    pub fn firmware_mut(&mut self) -> &mut Servo<SimStorage> {
        &mut self.fw
    }

    /// The plant.
    pub fn plant(&self) -> &Plant {
        &self.plant
    }

    /// The plant, mutable (e.g. to change the load).
    pub fn plant_mut(&mut self) -> &mut Plant {
        &mut self.plant
    }

    /// The potentiometer characteristic.
    pub fn potentiometer(&self) -> &Potentiometer {
        &self.pot
    }

    /// The bridge state held until the next control step.
    pub fn bridge(&self) -> Bridge {
        self.bridge
    }

    /// Largest motor current magnitude seen at any plant sub-step so far, A.
    pub fn peak_current_a(&self) -> f64 {
        self.peak_current_a
    }

    /// The current the firmware's current ADC reads, A: the magnitude one sub-step after the
    /// last PWM update (see the module docs), before quantisation.
    pub fn current_sample_a(&self) -> f64 {
        self.current_sample_a
    }

    /// Clears [`SimServo::peak_current_a`].
    pub fn reset_peak_current(&mut self) {
        self.peak_current_a = 0.0;
    }

    /// Cuts the servo's power (fault injection): the motor coasts, the firmware stops (it
    /// hears and sends nothing, see [`crate::bus::BusSim`]), the plant runs on.
    pub fn power_off(&mut self, now_us: u64) {
        self.integrate_to(now_us);
        self.bridge = Bridge::Coast;
        self.powered = false;
    }

    /// Powers the servo up again: a new firmware from its EEPROM (ID, baud, a committed
    /// calibration), every RAM register at its power-up default, motor off, no ADC sample
    /// yet; the plant keeps its state. Also the reset of a brown-out (called while powered).
    pub fn power_on(&mut self, now_us: u64) {
        self.integrate_to(now_us);
        let storage = self.fw.storage().clone();
        // The configuration was validated when the servo was first built.
        if let Ok(fw) = Servo::new(storage, self.boot_calibration, self.boot_config) {
            self.fw = fw;
        }
        self.bridge = Bridge::Coast;
        self.sample_armed = false;
        self.powered = true;
    }

    /// Whether the servo has power.
    pub fn is_powered(&self) -> bool {
        self.powered
    }

    /// Integrates the plant up to `now_us` with the held bridge state, without a control step.
    pub fn integrate_to(&mut self, now_us: u64) {
        let Some(last) = self.last_step_us else {
            self.last_step_us = Some(now_us);
            return;
        };
        if self.external_since_us.is_some() {
            // The body steps the mechanics (and calls `follow`).
            return;
        }
        let mut t = last;
        while t < now_us {
            let h = (now_us - t).min(SUBSTEP_US);
            self.plant.step(self.bridge, h as f64 * 1e-6);
            let i = self.plant.current_a().abs();
            self.peak_current_a = self.peak_current_a.max(i);
            if self.sample_armed {
                self.current_sample_a = i;
                self.sample_armed = false;
            }
            t += h;
        }
        self.last_step_us = Some(now_us.max(last));
    }

    /// One control cycle at `now_us`: integrate the plant to now, sample, run the firmware,
    /// hold its output. Returns the firmware's motor voltage, V.
    pub fn control_step(&mut self, now_us: u64) -> f32 {
        self.integrate_to(now_us);
        if !self.powered {
            return 0.0;
        }
        let adc = self.pot.adc(self.angle_deg_at(now_us));
        let current = self
            .fw
            .current_sample_due()
            .then(|| sensed_current_a(self.current_sample_a) as f32);
        let temperature = Some(self.plant.temperature_c() as f32);
        let volts = self.fw.control_step(now_us, adc, current, temperature);
        self.bridge = if self.fw.motor_enabled() {
            Bridge::Drive(f64::from(volts))
        } else {
            Bridge::Coast
        };
        self.sample_armed = true;
        volts
    }
}

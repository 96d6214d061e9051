//! The physical model of one RDS3225 servo with the thesis's replacement electronics.
//!
//! ```text
//!            duty/voltage        i                τ_m = η·K_e·i
//!  firmware ─────────────> H-bridge ──> DC motor ──────────────> gearbox ──> output shaft θ, ω
//!                          (6 V, current      (R, K_e; L neglected)      (J, b, τ_c, stops)
//!                           limit chopper)                                   │
//!  ADC code <── 12-bit ADC <── potentiometer (non-linear) <──────────────────┘
//!  current  <── |i| (10 mΩ shunt + INA181 ×20 + 12-bit ADC)
//! ```
//!
//! Everything is referred to the output shaft: `K_e` is the motor's back-EMF constant times the
//! gear ratio (V·s/rad at the output), `J` the rotor inertia times the ratio squared plus the
//! gearbox and horn, `η` the gearbox efficiency applied to the motor torque (`K_t = K_e` in SI
//! units at the motor). The winding inductance is neglected: with `L/R` of a few tens of µs for
//! a motor of this size against a 2.14 ms control period and a ≥ 20 kHz PWM, the current follows
//! the averaged bridge voltage algebraically, `i = (V − K_e·ω)/R`.
//!
//! # Integration
//!
//! [`Plant::step`] advances one sub-step `h` with semi-implicit Euler: the linear damping (back
//! EMF through `R`, viscous friction) is taken implicitly, so the step is unconditionally stable
//! in it; the speed is updated first and the angle from the new speed. Coulomb friction is
//! handled with a stick-slip (Karnopp) rule: a shaft at rest stays at rest while the applied
//! torque is below the break-away torque, and a speed that would change sign within one
//! sub-step because of friction is set to zero. The driver's current limit is a chopper: when
//! `|i|` would exceed it, the current is held at the limit. The mechanical end stops clamp the
//! angle and zero the speed into the stop. The simulator uses 20 sub-steps of 107 µs per
//! 2.14 ms control period (`T_m = J·R/(η·K_e²)` ≈ 20 ms, so `h/T_m` ≈ 0.005).
//!
//! # Parameters
//!
//! See [`MotorParams::rds3225`] for the default values and how they were derived.

use core::f64::consts::PI;

/// Errors of a parameter set: the name of the offending field and why.
#[derive(Debug, Clone, Copy, PartialEq)]
#[non_exhaustive]
pub enum ParamError {
    /// The field must be a finite number.
    NotFinite(&'static str),
    /// The field must be strictly positive.
    NotPositive(&'static str),
    /// The field is outside its allowed range.
    OutOfRange(&'static str),
}

impl core::fmt::Display for ParamError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            Self::NotFinite(n) => write!(f, "parameter `{n}` must be a finite number"),
            Self::NotPositive(n) => write!(f, "parameter `{n}` must be > 0"),
            Self::OutOfRange(n) => write!(f, "parameter `{n}` is out of its allowed range"),
        }
    }
}

impl std::error::Error for ParamError {}

fn finite(name: &'static str, v: f64) -> Result<(), ParamError> {
    if v.is_finite() {
        Ok(())
    } else {
        Err(ParamError::NotFinite(name))
    }
}

fn positive(name: &'static str, v: f64) -> Result<(), ParamError> {
    finite(name, v)?;
    if v > 0.0 {
        Ok(())
    } else {
        Err(ParamError::NotPositive(name))
    }
}

fn non_negative(name: &'static str, v: f64) -> Result<(), ParamError> {
    finite(name, v)?;
    if v >= 0.0 {
        Ok(())
    } else {
        Err(ParamError::OutOfRange(name))
    }
}

/// Motor, driver, gearbox and thermal parameters, all referred to the output shaft.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct MotorParams {
    /// Supply voltage of the H-bridge, V.
    pub supply_v: f64,
    /// Total resistance of the current path (winding, brushes, bridge MOSFETs, shunt), Ω.
    pub resistance_ohm: f64,
    /// Back-EMF constant at the output shaft (motor constant × gear ratio), V·s/rad.
    /// The torque constant in SI units is the same number, N·m/A.
    pub ke_v_s_per_rad: f64,
    /// Gearbox efficiency applied to the motor torque, 0..1.
    pub gear_efficiency: f64,
    /// Inertia at the output shaft (rotor × ratio² + gears + horn), kg·m².
    pub inertia_kg_m2: f64,
    /// Viscous friction at the output, N·m·s/rad.
    pub viscous_nm_s_per_rad: f64,
    /// Coulomb (sliding) friction at the output, N·m.
    pub coulomb_nm: f64,
    /// Break-away (static) friction at the output, N·m; at least `coulomb_nm`.
    pub static_nm: f64,
    /// The motor driver's current limit (chopper), A.
    pub driver_current_limit_a: f64,
    /// Lower mechanical end stop, degrees of output angle.
    pub stop_min_deg: f64,
    /// Upper mechanical end stop, degrees of output angle.
    pub stop_max_deg: f64,
    /// Winding-to-ambient thermal resistance, K/W.
    pub thermal_resistance_k_per_w: f64,
    /// Thermal capacitance of the motor, J/K.
    pub thermal_capacitance_j_per_k: f64,
    /// Ambient temperature, °C.
    pub ambient_c: f64,
}

impl Default for MotorParams {
    fn default() -> Self {
        Self::rds3225()
    }
}

impl MotorParams {
    /// The RDS3225 (25 kg·cm class) with the thesis's electronics at 6 V.
    ///
    /// Sources and reasoning (SI units at the output shaft):
    ///
    /// | parameter | value | where it comes from |
    /// |---|---|---|
    /// | `supply_v` | 6.0 V | the robot's servo supply (thesis 2.3: 5–8 V) |
    /// | `ke_v_s_per_rad` | 0.72 | data sheet 0.13 s/60° at 6 V = 8.06 rad/s no-load: `K_e ≈ (6 V − R·I_0)/ω_0` with a no-load current `I_0` ≈ 0.1 A |
    /// | `gear_efficiency` | 0.85 | a four-stage metal spur gearbox (≈ 0.96 per stage) |
    /// | `resistance_ohm` | 1.92 Ω | fitted (below); plausible for a 130-size motor with the STSPIN250's 2 × 0.2 Ω R_DS(on) and the 10 mΩ shunt. Stall at 6.8 V without a current limit: 3.5 A, 2.1 N·m = 22 kg·cm, near the data sheet's 25 kg·cm |
    /// | `inertia_kg_m2` | 5.7·10⁻³ | rotor ≈ 1.5·10⁻⁷ kg·m² × ratio² (ratio ≈ 195: ≈ 15 000 rpm motor to 8 rad/s); mechanical time constant 25 ms |
    /// | `viscous_nm_s_per_rad` | 0.004 | with Coulomb friction: no-load current ≈ 0.1 A at full speed |
    /// | `coulomb_nm` / `static_nm` | 0.03 / 0.045 N·m | ≈ 1.5–2 % of the stall torque, typical of a spur gear train |
    /// | `driver_current_limit_a` | 3.0 A | the bridge's own current limit, above the firmware's 2.5 A protection, so the firmware sees over-current first |
    /// | end stops | 10°…350° | the RDS3225 turns 270° (45°…315° usable, table 2.5) with margin to the stops |
    /// | thermal | 25 K/W, 12 J/K | a small can motor: τ = 5 min, ≈ 100 K rise at 4 W continuous |
    ///
    /// The resistance is the one value fitted to the thesis: with the firmware's PID (error in
    /// volts at the ADC input, `servo_fw::pid`) and a 90° step streamed every 10 ms, the peak
    /// current is 2.03 A at K_P = 4 and 2.48 A at K_P = 5.1, and crosses 2.5 A at K_P ≈ 5.3,
    /// as thesis 2.4.3 / fig. 2.7 reports (tests in [`crate::step`]). The peak scales about
    /// as `1/R`; the inertia changes it by a few per cent.
    pub fn rds3225() -> Self {
        Self {
            supply_v: 6.0,
            resistance_ohm: 1.92,
            ke_v_s_per_rad: 0.72,
            gear_efficiency: 0.85,
            inertia_kg_m2: 5.7e-3,
            viscous_nm_s_per_rad: 0.004,
            coulomb_nm: 0.03,
            static_nm: 0.045,
            driver_current_limit_a: 3.0,
            stop_min_deg: 10.0,
            stop_max_deg: 350.0,
            thermal_resistance_k_per_w: 25.0,
            thermal_capacitance_j_per_k: 12.0,
            ambient_c: 25.0,
        }
    }

    /// Checks every field.
    ///
    /// # Errors
    /// The first offending field.
    pub fn validate(&self) -> Result<(), ParamError> {
        positive("supply_v", self.supply_v)?;
        positive("resistance_ohm", self.resistance_ohm)?;
        positive("ke_v_s_per_rad", self.ke_v_s_per_rad)?;
        positive("gear_efficiency", self.gear_efficiency)?;
        if self.gear_efficiency > 1.0 {
            return Err(ParamError::OutOfRange("gear_efficiency"));
        }
        positive("inertia_kg_m2", self.inertia_kg_m2)?;
        non_negative("viscous_nm_s_per_rad", self.viscous_nm_s_per_rad)?;
        non_negative("coulomb_nm", self.coulomb_nm)?;
        non_negative("static_nm", self.static_nm)?;
        if self.static_nm < self.coulomb_nm {
            return Err(ParamError::OutOfRange("static_nm"));
        }
        positive("driver_current_limit_a", self.driver_current_limit_a)?;
        finite("stop_min_deg", self.stop_min_deg)?;
        finite("stop_max_deg", self.stop_max_deg)?;
        let stops_ok = (0.0..360.0).contains(&self.stop_min_deg)
            && self.stop_min_deg < self.stop_max_deg
            && self.stop_max_deg <= 360.0;
        if !stops_ok {
            return Err(ParamError::OutOfRange("stop_max_deg"));
        }
        positive(
            "thermal_resistance_k_per_w",
            self.thermal_resistance_k_per_w,
        )?;
        positive(
            "thermal_capacitance_j_per_k",
            self.thermal_capacitance_j_per_k,
        )?;
        finite("ambient_c", self.ambient_c)?;
        Ok(())
    }

    /// Stall current at full supply voltage without the driver limit, A.
    pub fn stall_current_a(&self) -> f64 {
        self.supply_v / self.resistance_ohm
    }

    /// Output torque at stall and full voltage (driver limit applied), N·m.
    pub fn stall_torque_nm(&self) -> f64 {
        self.gear_efficiency
            * self.ke_v_s_per_rad
            * self.stall_current_a().min(self.driver_current_limit_a)
    }

    /// No-load output speed at full voltage, rad/s (friction included).
    pub fn no_load_speed_rad_s(&self) -> f64 {
        // η·K_e·(V − K_e ω)/R = τ_c + b ω  =>  ω = (η K_e V / R − τ_c) / (η K_e² / R + b)
        let k = self.gear_efficiency * self.ke_v_s_per_rad / self.resistance_ohm;
        ((k * self.supply_v - self.coulomb_nm)
            / (k * self.ke_v_s_per_rad + self.viscous_nm_s_per_rad))
            .max(0.0)
    }

    /// Mechanical time constant `J·R/(η·K_e²)`, s.
    pub fn mechanical_time_constant_s(&self) -> f64 {
        self.inertia_kg_m2 * self.resistance_ohm
            / (self.gear_efficiency * self.ke_v_s_per_rad * self.ke_v_s_per_rad)
    }
}

/// External torque on the output shaft, e.g. the weight of the leg it carries.
///
/// `τ_load(θ) = constant_nm + gravity_nm · cos(θ − gravity_zero_deg)`, positive opposing an
/// increasing angle. The default is no load: the thesis tuned the PID on a servo without load
/// (2.4.3).
#[derive(Debug, Clone, Copy, PartialEq, Default, serde::Serialize, serde::Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct LoadTorque {
    /// Constant torque, N·m.
    pub constant_nm: f64,
    /// Amplitude of the gravity torque (weight × lever arm at horizontal), N·m.
    pub gravity_nm: f64,
    /// Output angle at which the gravity torque is largest (lever horizontal), degrees.
    pub gravity_zero_deg: f64,
}

impl LoadTorque {
    /// Checks every field.
    ///
    /// # Errors
    /// The first non-finite field.
    pub fn validate(&self) -> Result<(), ParamError> {
        finite("constant_nm", self.constant_nm)?;
        finite("gravity_nm", self.gravity_nm)?;
        finite("gravity_zero_deg", self.gravity_zero_deg)
    }

    /// The load torque at output angle `theta_rad`, N·m.
    pub fn at(&self, theta_rad: f64) -> f64 {
        self.constant_nm + self.gravity_nm * (theta_rad - self.gravity_zero_deg.to_radians()).cos()
    }
}

/// What the H-bridge does in one sub-step.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Bridge {
    /// Motor disabled: all MOSFETs off, the motor coasts (no current).
    Coast,
    /// The averaged bridge voltage, V; clamped to ±supply.
    Drive(f64),
}

/// The state of one servo's motor and gear train.
#[derive(Debug, Clone)]
pub struct Plant {
    p: MotorParams,
    load: LoadTorque,
    theta: f64,
    omega: f64,
    current: f64,
    temperature: f64,
}

impl Plant {
    /// A servo at rest at `angle_deg` (clamped into the end stops), at ambient temperature.
    ///
    /// # Errors
    /// The first invalid parameter.
    pub fn new(p: MotorParams, load: LoadTorque, angle_deg: f64) -> Result<Self, ParamError> {
        p.validate()?;
        load.validate()?;
        finite("angle_deg", angle_deg)?;
        let theta = angle_deg.clamp(p.stop_min_deg, p.stop_max_deg).to_radians();
        Ok(Self {
            p,
            load,
            theta,
            omega: 0.0,
            current: 0.0,
            temperature: p.ambient_c,
        })
    }

    /// The parameters.
    pub fn params(&self) -> &MotorParams {
        &self.p
    }

    /// Replaces the load torque (e.g. the leg touched the ground).
    ///
    /// # Errors
    /// A non-finite field; the old load stays.
    pub fn set_load(&mut self, load: LoadTorque) -> Result<(), ParamError> {
        load.validate()?;
        self.load = load;
        Ok(())
    }

    /// Output angle, rad (0 = the servo's 0°, 2π = 360°).
    pub fn angle_rad(&self) -> f64 {
        self.theta
    }

    /// Output angle, degrees.
    pub fn angle_deg(&self) -> f64 {
        self.theta.to_degrees()
    }

    /// Output speed, rad/s.
    pub fn speed_rad_s(&self) -> f64 {
        self.omega
    }

    /// Motor current after the last sub-step, A (signed: positive drives the angle up).
    pub fn current_a(&self) -> f64 {
        self.current
    }

    /// Motor temperature, °C.
    pub fn temperature_c(&self) -> f64 {
        self.temperature
    }

    /// Advances one sub-step of `h_s` seconds with the bridge in state `bridge`.
    ///
    /// A non-finite drive voltage is treated as [`Bridge::Coast`] (the simulated driver never
    /// sees NaN; the state stays finite); a non-positive or non-finite `h_s` does nothing.
    pub fn step(&mut self, bridge: Bridge, h_s: f64) {
        if !(h_s.is_finite() && h_s > 0.0) {
            return;
        }
        let p = &self.p;
        let k_t = p.gear_efficiency * p.ke_v_s_per_rad;
        let tau_load = self.load.at(self.theta);

        // Motor torque and its linear dependence on ω for this sub-step:
        // τ_m(ω) = a − c·ω (c > 0 is the electrical damping; c = 0 when the current is fixed).
        let (a, c, current_of) = match bridge {
            Bridge::Drive(v) if v.is_finite() => {
                let v = v.clamp(-p.supply_v, p.supply_v);
                let i_now = (v - p.ke_v_s_per_rad * self.omega) / p.resistance_ohm;
                if i_now.abs() > p.driver_current_limit_a {
                    let i = p.driver_current_limit_a.copysign(i_now);
                    (k_t * i, 0.0, CurrentOf::Fixed(i))
                } else {
                    (
                        k_t * v / p.resistance_ohm,
                        k_t * p.ke_v_s_per_rad / p.resistance_ohm,
                        CurrentOf::Voltage(v),
                    )
                }
            }
            _ => (0.0, 0.0, CurrentOf::Fixed(0.0)),
        };

        let damping = c + p.viscous_nm_s_per_rad;
        let omega0 = self.omega;
        let omega1 = if omega0 == 0.0 {
            let applied = a - tau_load;
            if applied.abs() <= p.static_nm {
                0.0
            } else {
                let drive = applied - p.coulomb_nm.copysign(applied);
                let w = (h_s * drive / p.inertia_kg_m2) / (1.0 + h_s * damping / p.inertia_kg_m2);
                // Friction cannot reverse the motion it opposes.
                if w.signum() == applied.signum() {
                    w
                } else {
                    0.0
                }
            }
        } else {
            let drive = a - tau_load - p.coulomb_nm.copysign(omega0);
            let w =
                (omega0 + h_s * drive / p.inertia_kg_m2) / (1.0 + h_s * damping / p.inertia_kg_m2);
            if w.signum() != omega0.signum() && (a - tau_load).abs() <= p.static_nm {
                0.0 // friction brought it to rest within the sub-step: stick
            } else {
                w
            }
        };

        let mut theta = self.theta + h_s * omega1;
        let mut omega = omega1;
        let (lo, hi) = (p.stop_min_deg.to_radians(), p.stop_max_deg.to_radians());
        if theta <= lo {
            theta = lo;
            omega = omega.max(0.0);
        } else if theta >= hi {
            theta = hi;
            omega = omega.min(0.0);
        }

        let current = match current_of {
            CurrentOf::Fixed(i) => i,
            CurrentOf::Voltage(v) => {
                let i = (v - p.ke_v_s_per_rad * omega) / p.resistance_ohm;
                i.clamp(-p.driver_current_limit_a, p.driver_current_limit_a)
            }
        };

        // First-order thermal model of the winding.
        let power = current * current * p.resistance_ohm;
        let dt = (power - (self.temperature - p.ambient_c) / p.thermal_resistance_k_per_w)
            / p.thermal_capacitance_j_per_k;
        self.temperature += h_s * dt;

        self.theta = theta;
        self.omega = omega;
        self.current = current;
    }
}

/// Speed below which the gear train's friction is modelled as a steep viscous band, rad/s
/// (a regularised stick: under the break-away torque a joint creeps at most this fast).
pub const STICK_BAND_RAD_S: f64 = 0.02;

impl Plant {
    /// What the servo does to its output over the next physics step when the mechanics are
    /// computed outside (the robot's rigid body, `hexapod-physics`): `(τ0, c)` such that the
    /// output torque is `τ = τ0 − c·ω`, with ω the speed at the end of the step (implicit).
    ///
    /// The motor is `η·K_e·(V − K_e·ω)/R` (the driver's current limit, when the present speed
    /// would exceed it, holds the torque at the limit); the gear train adds viscous friction
    /// and Coulomb friction, which within [`STICK_BAND_RAD_S`] of rest is a damping that
    /// reaches the break-away torque at the band's edge. The load is whatever the body does.
    pub fn drive(&self, bridge: Bridge) -> (f64, f64) {
        let p = &self.p;
        let k_t = p.gear_efficiency * p.ke_v_s_per_rad;
        let (mut a, mut c) = match bridge {
            Bridge::Drive(v) if v.is_finite() => {
                let v = v.clamp(-p.supply_v, p.supply_v);
                let i_now = (v - p.ke_v_s_per_rad * self.omega) / p.resistance_ohm;
                if i_now.abs() > p.driver_current_limit_a {
                    (k_t * p.driver_current_limit_a.copysign(i_now), 0.0)
                } else {
                    (
                        k_t * v / p.resistance_ohm,
                        k_t * p.ke_v_s_per_rad / p.resistance_ohm,
                    )
                }
            }
            _ => (0.0, 0.0),
        };
        c += p.viscous_nm_s_per_rad;
        if self.omega.abs() < STICK_BAND_RAD_S {
            c += p.static_nm / STICK_BAND_RAD_S;
        } else {
            a -= p.coulomb_nm.copysign(self.omega);
        }
        (a, c)
    }

    /// Takes the output's angle and speed from outside (after a physics step of `h_s`
    /// seconds driven by [`Plant::drive`]): the current that flowed, the winding's heating.
    /// Non-finite inputs are ignored (the state stays as it was).
    pub fn follow(&mut self, bridge: Bridge, theta_rad: f64, omega_rad_s: f64, h_s: f64) {
        if !(theta_rad.is_finite() && omega_rad_s.is_finite() && h_s.is_finite() && h_s > 0.0) {
            return;
        }
        let p = &self.p;
        let current = match bridge {
            Bridge::Drive(v) if v.is_finite() => {
                let v = v.clamp(-p.supply_v, p.supply_v);
                let i = (v - p.ke_v_s_per_rad * omega_rad_s) / p.resistance_ohm;
                i.clamp(-p.driver_current_limit_a, p.driver_current_limit_a)
            }
            _ => 0.0,
        };
        let power = current * current * p.resistance_ohm;
        let dt = (power - (self.temperature - p.ambient_c) / p.thermal_resistance_k_per_w)
            / p.thermal_capacitance_j_per_k;
        self.temperature += h_s * dt;
        self.theta = theta_rad;
        self.omega = omega_rad_s;
        self.current = current;
    }
}

#[derive(Debug, Clone, Copy)]
enum CurrentOf {
    Fixed(f64),
    Voltage(f64),
}

/// Full scale of the 12-bit ADC.
pub const ADC_MAX: u16 = 4095;

/// The potentiometer and its 12-bit ADC reading: a non-linear characteristic that the
/// firmware's calibration spline corrects.
///
/// The electrical angle seen by the wiper is
/// `e(θ) = 180° + offset + gain·(θ − 180°) + s1·sin(π·u) + s2·sin(2π·u)`,
/// `u = (θ − zero)/span` (the position along the track, 0..1), and the ADC code is
/// `round(4095·(e − zero)/span)` clamped to 0..4095. The sine terms bend the characteristic
/// into a smooth bow (`s1`) and S-curve (`s2`) of a few degrees, zero at the track's ends, as a
/// carbon track's resistance varies along it; offset and gain model the mounting and the
/// track's tolerance. With `|s1|, |s2|` of a few degrees over a 300° track the characteristic
/// stays strictly monotonic.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Potentiometer {
    /// Output angle where the track begins (ADC 0 for an ideal pot), degrees.
    pub zero_deg: f64,
    /// Electrical travel of the track, degrees.
    pub span_deg: f64,
    /// Mounting offset, degrees.
    pub offset_deg: f64,
    /// Gain about 180° (1 = ideal).
    pub gain: f64,
    /// Bow amplitude, degrees.
    pub s1_deg: f64,
    /// S-curve amplitude, degrees.
    pub s2_deg: f64,
}

impl Default for Potentiometer {
    fn default() -> Self {
        Self {
            zero_deg: 30.0,
            span_deg: 300.0,
            offset_deg: 0.0,
            gain: 1.0,
            s1_deg: 0.0,
            s2_deg: 0.0,
        }
    }
}

impl Potentiometer {
    /// A servo-specific characteristic drawn from `rng`: offset ±3°, gain ±2 %, bow ±3°,
    /// S-curve ±2° around the ideal 30°…330° track (the same track as
    /// `servo_fw::Calibration::nominal`).
    pub fn drawn(rng: &mut crate::rng::SplitMix64) -> Self {
        Self {
            offset_deg: 3.0 * rng.symmetric(),
            gain: 1.0 + 0.02 * rng.symmetric(),
            s1_deg: 3.0 * rng.symmetric(),
            s2_deg: 2.0 * rng.symmetric(),
            ..Self::default()
        }
    }

    /// Checks the fields: finite, positive span and gain, strictly monotonic characteristic.
    ///
    /// # Errors
    /// The first offending field.
    pub fn validate(&self) -> Result<(), ParamError> {
        finite("zero_deg", self.zero_deg)?;
        positive("span_deg", self.span_deg)?;
        finite("offset_deg", self.offset_deg)?;
        positive("gain", self.gain)?;
        finite("s1_deg", self.s1_deg)?;
        finite("s2_deg", self.s2_deg)?;
        // de/dθ ≥ gain − π·|s1|/span − 2π·|s2|/span must stay > 0.
        let min_slope = self.gain
            - PI * self.s1_deg.abs() / self.span_deg
            - 2.0 * PI * self.s2_deg.abs() / self.span_deg;
        if min_slope <= 0.0 {
            return Err(ParamError::OutOfRange("s1_deg"));
        }
        Ok(())
    }

    /// The wiper's electrical angle at output angle `theta_deg`, degrees.
    pub fn electrical_deg(&self, theta_deg: f64) -> f64 {
        let u = (theta_deg - self.zero_deg) / self.span_deg;
        180.0
            + self.offset_deg
            + self.gain * (theta_deg - 180.0)
            + self.s1_deg * (PI * u).sin()
            + self.s2_deg * (2.0 * PI * u).sin()
    }

    /// The analogue reading in ADC units before quantisation (may leave 0..4095).
    pub fn analog(&self, theta_deg: f64) -> f64 {
        f64::from(ADC_MAX) * (self.electrical_deg(theta_deg) - self.zero_deg) / self.span_deg
    }

    /// The 12-bit ADC code at output angle `theta_deg`.
    pub fn adc(&self, theta_deg: f64) -> u16 {
        let a = self.analog(theta_deg);
        if a.is_nan() {
            return 0;
        }
        a.round().clamp(0.0, f64::from(ADC_MAX)) as u16
    }

    /// The true output angle, degrees, at which the track gives the (fractional) ADC value
    /// `adc`: the inverse of [`Potentiometer::analog`] by bisection over 0..360°.
    pub fn angle_of_adc(&self, adc: f64) -> f64 {
        let (mut lo, mut hi) = (0.0f64, 360.0f64);
        let rising = self.analog(hi) > self.analog(lo);
        for _ in 0..60 {
            let mid = 0.5 * (lo + hi);
            if (self.analog(mid) < adc) == rising {
                lo = mid;
            } else {
                hi = mid;
            }
        }
        0.5 * (lo + hi)
    }

    /// The seven calibration points the thesis's procedure (2.4.4) would measure: the servo is
    /// moved to seven true angles, 45°, 90°, …, 315° (the usable range in equal steps), measured
    /// with an external protractor, and the ADC code read at each. Returns `(x_j in rad, c_j)`.
    pub fn calibration_points(&self) -> [(f64, f64); 7] {
        core::array::from_fn(|j| {
            let deg = 45.0 + 45.0 * j as f64;
            (deg.to_radians(), f64::from(self.adc(deg)))
        })
    }
}

/// The current-sense chain: 10 mΩ shunt, INA181A1 (gain 20), 12-bit ADC at 3.3 V.
/// The shunt is in the bridge's ground return, so it measures the magnitude of the current.
pub const CURRENT_LSB_A: f64 = 3.3 / 4096.0 / (20.0 * 0.010);

/// The current the firmware's ADC reads for a motor current `i_a`, A (quantised magnitude).
pub fn sensed_current_a(i_a: f64) -> f64 {
    if !i_a.is_finite() {
        return 0.0;
    }
    let code = (i_a.abs() / CURRENT_LSB_A).round().min(4095.0);
    code * CURRENT_LSB_A
}

#[cfg(test)]
mod tests {
    use super::*;
    use approx::assert_relative_eq;

    const H: f64 = 107e-6;

    fn run(plant: &mut Plant, bridge: Bridge, seconds: f64) {
        let n = (seconds / H).round() as usize;
        for _ in 0..n {
            plant.step(bridge, H);
        }
    }

    #[test]
    fn default_parameters_match_the_data_sheet() {
        let p = MotorParams::rds3225();
        p.validate().unwrap();
        // 0.13 s/60° at 6 V, within 10 %.
        let w = p.no_load_speed_rad_s();
        assert!((w - 8.06).abs() < 0.8, "no-load speed {w}");
        // The data sheet's 25 kg·cm (2.45 N·m) is at 6.8 V with the original electronics
        // (no 3 A limit): within 15 %.
        let original = MotorParams {
            supply_v: 6.8,
            driver_current_limit_a: 10.0,
            ..p
        };
        let t = original.stall_torque_nm();
        assert!((t - 2.45).abs() < 0.37, "stall torque {t}");
        // At 6 V the bridge's 3 A limit caps it.
        assert!(p.stall_torque_nm() < t);
    }

    #[test]
    fn no_load_speed_is_reached_and_matches_the_formula() {
        let p = MotorParams::rds3225();
        let mut plant = Plant::new(p, LoadTorque::default(), 30.0).unwrap();
        run(&mut plant, Bridge::Drive(6.0), 0.5);
        assert_relative_eq!(
            plant.speed_rad_s(),
            p.no_load_speed_rad_s(),
            max_relative = 1e-3
        );
        // Time for 60° from rest at full voltage: the data sheet's 0.13 s is the no-load speed;
        // from rest the acceleration (T_m ≈ 40 ms) adds about a mechanical time constant.
        let mut plant = Plant::new(p, LoadTorque::default(), 30.0).unwrap();
        let mut t = 0.0;
        while plant.angle_deg() < 90.0 {
            plant.step(Bridge::Drive(6.0), H);
            t += H;
        }
        assert!(t > 0.13 && t < 0.19, "60° took {t} s");
    }

    #[test]
    fn stall_against_a_stop_draws_the_limited_current_and_holds() {
        let p = MotorParams::rds3225();
        let mut plant = Plant::new(p, LoadTorque::default(), 345.0).unwrap();
        run(&mut plant, Bridge::Drive(6.0), 0.2);
        assert_relative_eq!(plant.angle_deg(), p.stop_max_deg, epsilon = 1e-9);
        assert_eq!(plant.speed_rad_s(), 0.0);
        let expected = p.stall_current_a().min(p.driver_current_limit_a);
        assert_relative_eq!(plant.current_a(), expected, epsilon = 1e-9);
    }

    #[test]
    fn static_friction_holds_against_small_torque_and_load_back_drives() {
        let p = MotorParams::rds3225();
        let small = p.static_nm * 0.8;
        let mut plant = Plant::new(
            p,
            LoadTorque {
                constant_nm: small,
                ..Default::default()
            },
            180.0,
        )
        .unwrap();
        run(&mut plant, Bridge::Coast, 0.5);
        assert_eq!(plant.angle_deg(), 180.0);
        // A load above break-away back-drives a coasting servo toward lower angles.
        plant
            .set_load(LoadTorque {
                constant_nm: 0.5,
                ..Default::default()
            })
            .unwrap();
        run(&mut plant, Bridge::Coast, 0.1);
        assert!(plant.angle_deg() < 179.0);
        assert!(plant.speed_rad_s() < 0.0);
        assert_eq!(plant.current_a(), 0.0);
    }

    #[test]
    fn coasting_comes_to_rest_without_reversing() {
        let p = MotorParams::rds3225();
        let mut plant = Plant::new(p, LoadTorque::default(), 40.0).unwrap();
        run(&mut plant, Bridge::Drive(6.0), 0.1);
        let mut min_speed = f64::INFINITY;
        for _ in 0..20_000 {
            plant.step(Bridge::Coast, H);
            min_speed = min_speed.min(plant.speed_rad_s());
        }
        assert_eq!(plant.speed_rad_s(), 0.0);
        assert!(min_speed >= 0.0);
    }

    #[test]
    fn bad_inputs_keep_the_state_finite() {
        let p = MotorParams::rds3225();
        let mut plant = Plant::new(p, LoadTorque::default(), 100.0).unwrap();
        plant.step(Bridge::Drive(f64::NAN), H);
        plant.step(Bridge::Drive(f64::INFINITY), H);
        plant.step(Bridge::Drive(1e9), f64::NAN);
        plant.step(Bridge::Drive(1e9), -1.0);
        plant.step(Bridge::Drive(1e9), H);
        assert!(plant.angle_rad().is_finite() && plant.speed_rad_s().is_finite());
        assert!(plant.current_a().abs() <= p.driver_current_limit_a);
        assert!(Plant::new(p, LoadTorque::default(), f64::NAN).is_err());
        let bad = MotorParams {
            resistance_ohm: 0.0,
            ..p
        };
        assert_eq!(
            bad.validate(),
            Err(ParamError::NotPositive("resistance_ohm"))
        );
        let bad = MotorParams {
            static_nm: 0.01,
            ..p
        };
        assert_eq!(bad.validate(), Err(ParamError::OutOfRange("static_nm")));
        assert_eq!(sensed_current_a(f64::NAN), 0.0);
    }

    #[test]
    fn heating_follows_the_first_order_model() {
        let p = MotorParams::rds3225();
        let mut plant = Plant::new(p, LoadTorque::default(), 345.0).unwrap();
        // Stalled at the stop: constant current, P = I²R.
        run(&mut plant, Bridge::Drive(6.0), 10.0);
        let i = plant.current_a();
        let power = i * i * p.resistance_ohm;
        let tau = p.thermal_resistance_k_per_w * p.thermal_capacitance_j_per_k;
        let expected =
            p.ambient_c + power * p.thermal_resistance_k_per_w * (1.0 - (-10.0 / tau).exp());
        assert_relative_eq!(plant.temperature_c(), expected, max_relative = 1e-3);
    }

    #[test]
    fn potentiometer_is_monotonic_and_differs_per_servo() {
        let mut rng0 = crate::rng::SplitMix64::for_servo(1, 0);
        let mut rng1 = crate::rng::SplitMix64::for_servo(1, 1);
        let a = Potentiometer::drawn(&mut rng0);
        let b = Potentiometer::drawn(&mut rng1);
        a.validate().unwrap();
        b.validate().unwrap();
        assert_ne!(a, b);
        let mut last = f64::NEG_INFINITY;
        for k in 0..=2700 {
            let deg = 45.0 + 0.1 * f64::from(k);
            let v = a.analog(deg);
            assert!(v > last);
            last = v;
        }
        // The deviation from the ideal linear track is a few degrees at most.
        let ideal = Potentiometer::default();
        let worst = (0..=270)
            .map(|k| {
                let deg = 45.0 + f64::from(k);
                (a.analog(deg) - ideal.analog(deg)).abs() * ideal.span_deg / f64::from(ADC_MAX)
            })
            .fold(0.0, f64::max);
        assert!(worst < 9.0, "{worst}");
        let pts = a.calibration_points();
        assert_relative_eq!(pts[0].0, 45f64.to_radians());
        assert_relative_eq!(pts[6].0, 315f64.to_radians());
        assert!(pts.windows(2).all(|w| w[1].1 > w[0].1));
    }

    #[test]
    fn current_sense_quantisation() {
        assert_relative_eq!(CURRENT_LSB_A, 0.004_028_32, epsilon = 1e-7);
        let s = sensed_current_a(-1.0);
        assert!((s - 1.0).abs() <= CURRENT_LSB_A / 2.0);
    }
}

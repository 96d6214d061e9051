//! Configuration of the simulated bus: how many servos, their IDs and stored baud rate, the
//! plant parameters, loads, and the seed of the servo-to-servo variation.
//!
//! Raw, then validated: [`SimConfig`] is the serde form (every key optional, unknown keys
//! rejected), [`SimConfig::validate`] checks it and names the key at fault. Example file:
//!
//! ```toml
//! servos = 30            # 1..=253
//! first_id = 1           # servo i answers to ID first_id + i
//! baud = 1000000         # the baud rate stored in each servo's EEPROM at start
//! seed = 1               # seed of the per-servo potentiometer and loop phase variation
//! start_angle_deg = 180.0
//! protocol = 2           # servo protocol version: 2 with sync write/read, 1 an old servo
//! calibration_error_deg = 0.0  # error of each servo's factory calibration points (seeded)
//!
//! [motor]                # overrides of MotorParams::rds3225(), see plant.rs
//! supply_v = 6.0
//!
//! [load]                 # the same load on every servo
//! gravity_nm = 0.3
//!
//! [[servo]]              # per-servo overrides (index 0-based)
//! index = 3
//! start_angle_deg = 90.0
//! load = { constant_nm = 0.2 }
//! protocol = 1           # this one is an old servo (no sync frames, no register 13)
//! ```

use std::path::{Path, PathBuf};

use servo_fw::protocol::ProtocolVersion;
use servo_fw::registers::ID_MAX;

use crate::plant::{LoadTorque, MotorParams, ParamError, Potentiometer};

/// The largest number of servos on one bus (IDs 0..=253 are addressable).
pub const MAX_SERVOS: usize = 254;

/// The baud rates a servo can store (register 1 of servo-fw).
pub const BAUDS: [u32; 5] = [9_600, 57_600, 115_200, 1_000_000, 2_000_000];

/// Per-servo overrides.
#[derive(Debug, Clone, PartialEq, Default, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ServoOverride {
    /// Which servo (0-based index on the bus).
    pub index: usize,
    /// Start angle, degrees.
    pub start_angle_deg: Option<f64>,
    /// Load torque of this servo.
    pub load: Option<LoadTorque>,
    /// Potentiometer characteristic of this servo (else drawn from the seed).
    pub potentiometer: Option<Potentiometer>,
    /// Protocol version of this servo's firmware, 1 or 2 (else [`SimConfig::protocol`]).
    pub protocol: Option<u8>,
}

/// The simulator's configuration (serde form).
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SimConfig {
    /// Number of servos on the bus.
    pub servos: usize,
    /// ID of servo 0; servo `i` gets `first_id + i`.
    pub first_id: u8,
    /// Baud rate stored in every servo's EEPROM at start, bit/s.
    pub baud: u32,
    /// Seed of the per-servo variation.
    pub seed: u64,
    /// Start angle of every servo, degrees.
    pub start_angle_deg: f64,
    /// Motor, driver and gearbox parameters of every servo.
    pub motor: MotorParams,
    /// Load torque of every servo.
    pub load: LoadTorque,
    /// Protocol version of every servo's firmware (register 13): 2, the thesis protocol
    /// with sync write and sync read; 1, an old servo that has neither (it drops sync
    /// frames as invalid and answers a read of register 13 with error 3).
    pub protocol: u8,
    /// Largest error of the angles each servo's factory calibration was measured at,
    /// degrees (0: calibrated exactly). Each of the seven points of each servo gets its own
    /// error, uniform in ±this, drawn from the seed: what `hexapod servo calibrate` corrects.
    pub calibration_error_deg: f64,
    /// Per-servo overrides.
    #[serde(rename = "servo")]
    pub overrides: Vec<ServoOverride>,
    /// Directory of the servos' EEPROM files (`servo-<index>.eeprom`); `None` keeps them in
    /// memory, which replays need.
    pub storage_dir: Option<PathBuf>,
    /// Faults to inject ([`crate::faults`]); none by default.
    pub faults: rt_config::SimFaults,
    /// The robot's body the servos drive ([`crate::body`]); `None`: the servos turn unloaded
    /// (each with its `load`). Built from the project configuration (`[sim] physics`), not
    /// from a plant file.
    #[serde(skip)]
    pub body: Option<crate::body::BodySpec>,
}

impl Default for SimConfig {
    fn default() -> Self {
        Self {
            servos: 30,
            first_id: 1,
            baud: 1_000_000,
            seed: 1,
            start_angle_deg: 180.0,
            motor: MotorParams::rds3225(),
            load: LoadTorque::default(),
            protocol: ProtocolVersion::Sync as u8,
            calibration_error_deg: 0.0,
            overrides: Vec::new(),
            storage_dir: None,
            faults: rt_config::SimFaults::default(),
            body: None,
        }
    }
}

/// A configuration error: the key and the reason.
#[derive(Debug, Clone, PartialEq)]
#[non_exhaustive]
pub enum ConfigError {
    /// The file could not be read.
    Read {
        /// The file.
        file: String,
        /// The OS error, as text.
        reason: String,
    },
    /// The TOML did not parse or had unknown keys or wrong types.
    Parse {
        /// The file (or `<string>`).
        file: String,
        /// The parser's message, which names the key and line.
        reason: String,
    },
    /// A value is invalid.
    Invalid {
        /// The key, e.g. `motor.resistance_ohm` or `servo[2].load.gravity_nm`.
        key: String,
        /// Why.
        reason: String,
    },
}

impl core::fmt::Display for ConfigError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            Self::Read { file, reason } => write!(f, "cannot read {file}: {reason}"),
            Self::Parse { file, reason } => write!(f, "{file}: {reason}"),
            Self::Invalid { key, reason } => write!(f, "invalid `{key}`: {reason}"),
        }
    }
}

impl std::error::Error for ConfigError {}

fn invalid(prefix: &str, e: ParamError) -> ConfigError {
    let (name, reason) = match e {
        ParamError::NotFinite(n) => (n, "must be a finite number"),
        ParamError::NotPositive(n) => (n, "must be > 0"),
        ParamError::OutOfRange(n) => (n, "out of range"),
    };
    ConfigError::Invalid {
        key: format!("{prefix}{name}"),
        reason: reason.into(),
    }
}

impl SimConfig {
    /// The simulated bus the project configuration describes (`[servo_sim]`, and the baud
    /// rate of `[bus]`); everything else keeps its default. `hexapod proc servo-sim` starts
    /// from this, and so do the virtual-time replays.
    pub fn from_project(project: &rt_config::Config) -> Self {
        let ss = &project.servo_sim;
        SimConfig {
            servos: usize::from(ss.servo_count),
            first_id: ss.first_id,
            baud: project.bus.baud,
            seed: ss.seed,
            load: LoadTorque {
                constant_nm: ss.load_torque_nm,
                ..LoadTorque::default()
            },
            storage_dir: ss.storage_dir.clone(),
            faults: ss.faults.clone(),
            body: project.sim.physics.then(|| crate::body::BodySpec {
                robot: project.robot.clone(),
                world: project.sim.clone(),
                start: crate::body::BodyStart::Lying,
            }),
            ..SimConfig::default()
        }
    }

    /// Parses a TOML document; `file` names it in errors.
    ///
    /// # Errors
    /// [`ConfigError::Parse`] or [`ConfigError::Invalid`].
    pub fn from_toml_str(text: &str, file: &str) -> Result<Self, ConfigError> {
        let cfg: Self = toml::from_str(text).map_err(|e| ConfigError::Parse {
            file: file.into(),
            reason: e.to_string(),
        })?;
        cfg.validate()?;
        Ok(cfg)
    }

    /// Reads and parses a TOML file.
    ///
    /// # Errors
    /// [`ConfigError`] naming the file or key.
    pub fn from_file(path: &Path) -> Result<Self, ConfigError> {
        let file = path.display().to_string();
        let text = std::fs::read_to_string(path).map_err(|e| ConfigError::Read {
            file: file.clone(),
            reason: e.to_string(),
        })?;
        Self::from_toml_str(&text, &file)
    }

    /// Checks every value.
    ///
    /// # Errors
    /// The first invalid key.
    pub fn validate(&self) -> Result<(), ConfigError> {
        if self.servos == 0 || self.servos > MAX_SERVOS {
            return Err(ConfigError::Invalid {
                key: "servos".into(),
                reason: format!("must be 1..={MAX_SERVOS}"),
            });
        }
        let last = usize::from(self.first_id) + self.servos - 1;
        if last > usize::from(ID_MAX) {
            return Err(ConfigError::Invalid {
                key: "first_id".into(),
                reason: format!(
                    "IDs {}..={last} pass the largest ID {}",
                    self.first_id, ID_MAX
                ),
            });
        }
        if !BAUDS.contains(&self.baud) {
            return Err(ConfigError::Invalid {
                key: "baud".into(),
                reason: format!("must be one of {BAUDS:?}"),
            });
        }
        if !self.start_angle_deg.is_finite() {
            return Err(ConfigError::Invalid {
                key: "start_angle_deg".into(),
                reason: "must be a finite number".into(),
            });
        }
        if ProtocolVersion::from_u8(self.protocol).is_none() {
            return Err(ConfigError::Invalid {
                key: "protocol".into(),
                reason: "must be 1 (thesis) or 2 (sync)".into(),
            });
        }
        if !(self.calibration_error_deg.is_finite()
            && (0.0..=10.0).contains(&self.calibration_error_deg))
        {
            return Err(ConfigError::Invalid {
                key: "calibration_error_deg".into(),
                reason: "must be 0..=10 degrees".into(),
            });
        }
        let last_id = self
            .first_id
            .saturating_add((self.servos - 1).min(255) as u8);
        if let Some((key, reason)) = self
            .faults
            .problems(self.first_id..=last_id)
            .into_iter()
            .next()
        {
            return Err(ConfigError::Invalid {
                key: format!("faults.{key}"),
                reason,
            });
        }
        self.motor.validate().map_err(|e| invalid("motor.", e))?;
        self.load.validate().map_err(|e| invalid("load.", e))?;
        for (k, o) in self.overrides.iter().enumerate() {
            let prefix = format!("servo[{k}].");
            if o.index >= self.servos {
                return Err(ConfigError::Invalid {
                    key: format!("{prefix}index"),
                    reason: format!("{} is not below servos = {}", o.index, self.servos),
                });
            }
            if self.overrides[..k].iter().any(|p| p.index == o.index) {
                return Err(ConfigError::Invalid {
                    key: format!("{prefix}index"),
                    reason: format!("servo {} is overridden twice", o.index),
                });
            }
            if o.start_angle_deg.is_some_and(|a| !a.is_finite()) {
                return Err(ConfigError::Invalid {
                    key: format!("{prefix}start_angle_deg"),
                    reason: "must be a finite number".into(),
                });
            }
            if let Some(load) = &o.load {
                load.validate()
                    .map_err(|e| invalid(&format!("{prefix}load."), e))?;
            }
            if let Some(pot) = &o.potentiometer {
                pot.validate()
                    .map_err(|e| invalid(&format!("{prefix}potentiometer."), e))?;
            }
            if o.protocol
                .is_some_and(|v| ProtocolVersion::from_u8(v).is_none())
            {
                return Err(ConfigError::Invalid {
                    key: format!("{prefix}protocol"),
                    reason: "must be 1 (thesis) or 2 (sync)".into(),
                });
            }
        }
        Ok(())
    }

    /// The override entry of servo `index`, if any.
    pub fn override_of(&self, index: usize) -> Option<&ServoOverride> {
        self.overrides.iter().find(|o| o.index == index)
    }

    /// The protocol version of servo `index`'s firmware (its override, else
    /// [`SimConfig::protocol`]; a validated configuration holds only 1 or 2).
    pub fn protocol_of(&self, index: usize) -> ProtocolVersion {
        let version = self
            .override_of(index)
            .and_then(|o| o.protocol)
            .unwrap_or(self.protocol);
        ProtocolVersion::from_u8(version).unwrap_or_default()
    }
}

/// The plant file of `hexapod proc servo-sim --plant FILE`: the physical model only (the
/// bus-level settings come from the project configuration). Every key optional:
///
/// ```toml
/// start_angle_deg = 180.0
/// protocol = 2       # firmware protocol version of every servo (1: old servos)
/// calibration_error_deg = 3.0  # seeded errors of the factory calibrations (± degrees)
/// [motor]            # MotorParams fields
/// resistance_ohm = 2.0
/// [load]             # LoadTorque fields, every servo
/// gravity_nm = 0.3
/// [[servo]]          # ServoOverride, by bus index
/// index = 0
/// potentiometer = { s1_deg = 4.0 }
/// protocol = 1       # this one an old servo
/// ```
#[derive(Debug, Clone, PartialEq, Default, serde::Serialize, serde::Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct PlantFile {
    /// Start angle of every servo, degrees.
    pub start_angle_deg: Option<f64>,
    /// Motor parameters (fields not given keep the RDS3225 defaults).
    pub motor: Option<MotorParams>,
    /// Load torque of every servo.
    pub load: Option<LoadTorque>,
    /// Firmware protocol version of every servo ([`SimConfig::protocol`]).
    pub protocol: Option<u8>,
    /// Calibration error of every servo ([`SimConfig::calibration_error_deg`]).
    pub calibration_error_deg: Option<f64>,
    /// Per-servo overrides.
    #[serde(rename = "servo")]
    pub overrides: Vec<ServoOverride>,
}

impl PlantFile {
    /// Parses a TOML document; `file` names it in errors.
    ///
    /// # Errors
    /// [`ConfigError::Parse`].
    pub fn from_toml_str(text: &str, file: &str) -> Result<Self, ConfigError> {
        toml::from_str(text).map_err(|e| ConfigError::Parse {
            file: file.into(),
            reason: e.to_string(),
        })
    }

    /// Reads and parses a TOML file.
    ///
    /// # Errors
    /// [`ConfigError`] naming the file.
    pub fn from_file(path: &Path) -> Result<Self, ConfigError> {
        let file = path.display().to_string();
        let text = std::fs::read_to_string(path).map_err(|e| ConfigError::Read {
            file: file.clone(),
            reason: e.to_string(),
        })?;
        Self::from_toml_str(&text, &file)
    }

    /// Applies what the file states to `cfg` (validate `cfg` afterwards).
    pub fn apply_to(&self, cfg: &mut SimConfig) {
        if let Some(a) = self.start_angle_deg {
            cfg.start_angle_deg = a;
        }
        if let Some(m) = self.motor {
            cfg.motor = m;
        }
        if let Some(l) = self.load {
            cfg.load = l;
        }
        if let Some(v) = self.protocol {
            cfg.protocol = v;
        }
        if let Some(e) = self.calibration_error_deg {
            cfg.calibration_error_deg = e;
        }
        if !self.overrides.is_empty() {
            cfg.overrides = self.overrides.clone();
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn defaults_are_valid_and_an_empty_file_gives_them() {
        SimConfig::default().validate().unwrap();
        assert_eq!(
            SimConfig::from_toml_str("", "x.toml").unwrap(),
            SimConfig::default()
        );
    }

    #[test]
    fn a_full_file_parses() {
        let cfg = SimConfig::from_toml_str(
            r#"
servos = 6
first_id = 10
baud = 115200
seed = 99
[motor]
supply_v = 7.4
[load]
gravity_nm = 0.3
gravity_zero_deg = 90.0
[[servo]]
index = 3
start_angle_deg = 90.0
load = { constant_nm = 0.2 }
"#,
            "sim.toml",
        )
        .unwrap();
        assert_eq!(cfg.servos, 6);
        assert_eq!(cfg.motor.supply_v, 7.4);
        assert_eq!(
            cfg.motor.resistance_ohm,
            MotorParams::rds3225().resistance_ohm
        );
        assert_eq!(cfg.override_of(3).unwrap().start_angle_deg, Some(90.0));
        assert!(cfg.override_of(2).is_none());
    }

    #[test]
    fn a_plant_file_changes_only_what_it_states() {
        let pf = PlantFile::from_toml_str(
            "[motor]\nresistance_ohm = 2.5\n[[servo]]\nindex = 1\nstart_angle_deg = 90.0",
            "plant.toml",
        )
        .unwrap();
        let mut cfg = SimConfig {
            servos: 4,
            seed: 7,
            ..SimConfig::default()
        };
        pf.apply_to(&mut cfg);
        assert_eq!(cfg.motor.resistance_ohm, 2.5);
        assert_eq!(cfg.motor.supply_v, 6.0);
        assert_eq!((cfg.servos, cfg.seed), (4, 7));
        assert_eq!(cfg.override_of(1).unwrap().start_angle_deg, Some(90.0));
        cfg.validate().unwrap();
        assert!(PlantFile::from_toml_str("servos = 3", "p").is_err());
    }

    #[test]
    fn errors_name_the_key() {
        let e = SimConfig::from_toml_str("servos = 0", "f").unwrap_err();
        assert!(matches!(e, ConfigError::Invalid { ref key, .. } if key == "servos"));
        let e = SimConfig::from_toml_str("baud = 12345", "f").unwrap_err();
        assert!(matches!(e, ConfigError::Invalid { ref key, .. } if key == "baud"));
        let e = SimConfig::from_toml_str("first_id = 250", "f").unwrap_err();
        assert!(matches!(e, ConfigError::Invalid { ref key, .. } if key == "first_id"));
        let e = SimConfig::from_toml_str("[motor]\nresistance_ohm = -1.0", "f").unwrap_err();
        assert!(matches!(e, ConfigError::Invalid { ref key, .. } if key == "motor.resistance_ohm"));
        let e = SimConfig::from_toml_str("[[servo]]\nindex = 40", "f").unwrap_err();
        assert!(matches!(e, ConfigError::Invalid { ref key, .. } if key == "servo[0].index"));
        let e = SimConfig::from_toml_str("[[servo]]\nindex = 1\nload = { gravity_nm = nan }", "f")
            .unwrap_err();
        assert!(
            matches!(e, ConfigError::Invalid { ref key, .. } if key == "servo[0].load.gravity_nm")
        );
        let e = SimConfig::from_toml_str("bogus = 1", "sim.toml").unwrap_err();
        assert!(matches!(e, ConfigError::Parse { ref file, .. } if file == "sim.toml"));
        assert!(e.to_string().contains("bogus"));
    }
}

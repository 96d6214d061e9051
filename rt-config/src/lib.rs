//! Typed configuration of the hexapod controller, and the real-time set-up of a process.
//!
//! Every process of the controller reads one [`Config`]: robot geometry and the joint-to-servo
//! mapping ([`RobotConfig`]), gait parameters ([`GaitConfig`]), the UART bus ([`BusConfig`]),
//! the servo simulator ([`ServoSimConfig`]), teleoperation ([`TeleopConfig`]), safety limits
//! ([`SafetyConfig`]), the browser view ([`WebConfig`]) and Foxglove telemetry
//! ([`FoxgloveConfig`]), real-time settings per process ([`RtConfig`]) and the supervisor's launch
//! manifest ([`LaunchManifest`]).
//!
//! # Defaults, files and the search order
//!
//! The defaults are a commented TOML file shipped inside this crate (`src/defaults.toml`,
//! `include_str!`), the one place where default values live: [`Config::default`] parses it,
//! and `hexapod config show` prints the effective result. A user file states only what it
//! changes: it is merged over the defaults (tables key by key, arrays replaced whole), so
//! `[teleop]\nport = 9000` is a complete configuration file.
//!
//! [`Config::resolve`] picks the file, first match wins:
//!
//! 1. an explicit path (`--config FILE`);
//! 2. the file named by the environment variable `HEXAPOD_CONFIG` (an error if it is missing);
//! 3. `./hexapod.toml` in the working directory, if it exists;
//! 4. the built-in defaults.
//!
//! # Raw, then validated
//!
//! Loading is two stages (ripgrep's and iceoryx2's way): serde deserialization with
//! `deny_unknown_fields` (a typo is an error, never silently ignored), then
//! [`Config::validate`], which checks ranges and relations (link lengths positive, servo IDs
//! unique and in 0..=253, servo limits within 45°..315°, `2 T_e ≤ T/2`, a token on non-loopback
//! teleop, ...). Every error names the file, the key path (`robot.legs[2].joints[4].min_deg`),
//! the line and column where the file states that key, and the reason; all problems of a
//! file are reported at once ([`ConfigError`]).
//!
//! # Joint angles and servo counts
//!
//! [`JointConfig::theta_to_counts`] is the one conversion from a joint angle to what goes on the
//! wire: `servo angle = 180° + direction·Θ + offset`, `counts = angle · 48496 / 360°`, clamped
//! to the joint's limits; NaN gives the centre of the limits and is flagged, so no NaN and no
//! out-of-limit position can reach a servo.
//!
//! # Real time
//!
//! [`rt::apply`] sets SCHED_FIFO priority, CPU affinity and `mlockall` for a process, and where
//! the OS refuses it warns and carries on with normal scheduling ([`rt::RtReport`]).
//!
//! The [`cli`] module holds the `hexapod config show|check` subcommands.
//!
//! # Is this machine fit for the robot?
//!
//! [`doctor`] (`hexapod doctor`) checks what the real-time set-up and the bus depend on:
//! SCHED_FIFO permission, `RLIMIT_MEMLOCK`, a PREEMPT_RT kernel, isolated CPUs, the UART of
//! `[bus] port` and its RS485 support, and the timer latency at the bus's priority.

mod bus;
pub mod cli;
pub mod doctor;
mod error;
pub mod faults;
mod gait;
mod launch;
mod load;
mod robot;
pub mod rt;
mod safety;
mod sim;
mod teleop;
mod validate;
mod web;

use std::ffi::OsString;
use std::fmt;
use std::path::{Path, PathBuf};
use std::sync::OnceLock;

use serde::{Deserialize, Serialize};

pub use bus::{BusConfig, BusProtocol, EchoMode, ServoGains, ServoSimConfig, SUPPORTED_BAUDS};
pub use error::{ConfigError, Issue, Location};
pub use faults::SimFaults;
pub use gait::GaitConfig;
pub use launch::{LaunchManifest, ProcessEntry, RestartKind, RestartPolicy};
pub use robot::{
    JointConfig, JointCounts, LegConfig, LegDims, RobotConfig, COUNTS_PER_REV, MAX_SERVO_ID,
    SERVO_CENTRE_DEG, SERVO_MAX_DEG, SERVO_MIN_DEG,
};
pub use rt::{RtConfig, RtSettings};
pub use safety::SafetyConfig;
pub use sim::{GroundKind, SimBody, SimGround, SimImu, SimLegs, SimWorld};
pub use teleop::TeleopConfig;
pub use validate::bounds;
pub use web::{FoxgloveConfig, WebConfig};

/// A check that a process of the set makes of the configuration when it starts, beyond
/// [`Config::validate`]: it builds what the process builds (the gait planner, the IK body,
/// the bus's servo table) and returns an [`Issue`] for each refusal, naming the key.
///
/// rt-config cannot build those itself (the process crates depend on it, not the other way
/// round), so the `hexapod` binary, which knows every process, passes their checks to
/// [`Config::load_checked`] and [`Config::resolve_checked`]: `hexapod config check` and
/// `hexapod run` then refuse what a process would refuse after the launch, with the same
/// code the process runs at its start (one source of truth).
pub type ProcessCheck = fn(&Config) -> Vec<Issue>;

/// Environment variable naming the configuration file.
pub const ENV_VAR: &str = "HEXAPOD_CONFIG";
/// Configuration file looked for in the working directory.
pub const LOCAL_FILE: &str = "hexapod.toml";

/// The built-in defaults as shipped (commented TOML).
pub fn defaults_toml() -> &'static str {
    load::DEFAULTS_TOML
}

/// The whole configuration of the controller.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Config {
    /// Robot geometry and joint-to-servo mapping.
    pub robot: RobotConfig,
    /// Gait planner.
    pub gait: GaitConfig,
    /// UART bus scheduler.
    pub bus: BusConfig,
    /// Simulated servos.
    pub servo_sim: ServoSimConfig,
    /// The simulated robot's body and ground (servo simulator and virtual-time runs only).
    pub sim: SimWorld,
    /// Network input.
    pub teleop: TeleopConfig,
    /// Watchdogs.
    pub safety: SafetyConfig,
    /// Browser view and joystick.
    pub web: WebConfig,
    /// Live telemetry for Foxglove.
    pub foxglove: FoxgloveConfig,
    /// Real-time settings per process.
    pub rt: RtConfig,
    /// Supervisor's launch manifest.
    pub launch: LaunchManifest,
}

/// Where the effective configuration came from.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Source {
    /// A path given explicitly (`--config FILE`).
    Explicit(PathBuf),
    /// The path in `$HEXAPOD_CONFIG`.
    Env(PathBuf),
    /// `./hexapod.toml`.
    WorkingDir(PathBuf),
    /// No file: the built-in defaults.
    BuiltIn,
}

impl fmt::Display for Source {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Source::Explicit(p) => write!(f, "{} (--config)", p.display()),
            Source::Env(p) => write!(f, "{} (${ENV_VAR})", p.display()),
            Source::WorkingDir(p) => write!(f, "{} (working directory)", p.display()),
            Source::BuiltIn => f.write_str("built-in defaults"),
        }
    }
}

impl Default for Config {
    /// The built-in defaults (parsed once from the shipped TOML, then cloned).
    ///
    /// # Panics
    /// Only if the shipped defaults file is invalid, which a unit test rules out.
    fn default() -> Self {
        static DEFAULT: OnceLock<Config> = OnceLock::new();
        DEFAULT
            .get_or_init(|| match load::from_text("", load::DEFAULTS_ORIGIN) {
                Ok(c) => c,
                Err(e) => panic!("the built-in defaults are invalid: {e}"),
            })
            .clone()
    }
}

impl Config {
    /// Parses `text` (merged over the defaults) and validates it. `origin` names the text in
    /// error messages (usually the file name).
    ///
    /// # Errors
    /// [`ConfigError::Parse`] for TOML syntax, unknown keys, wrong types or array lengths;
    /// [`ConfigError::Invalid`] for values out of range or inconsistent.
    pub fn from_toml_str(text: &str, origin: &str) -> Result<Config, ConfigError> {
        load::from_text(text, origin)
    }

    /// Reads and parses the file at `path`.
    ///
    /// # Errors
    /// [`ConfigError::Io`] when it cannot be read, else as [`Config::from_toml_str`].
    pub fn load(path: &Path) -> Result<Config, ConfigError> {
        Self::load_checked(path, &[])
    }

    /// [`Config::load`], then the processes' own start-time `checks` ([`ProcessCheck`]).
    ///
    /// # Errors
    /// As [`Config::load`]; [`ConfigError::Invalid`] also for what a check refuses.
    pub fn load_checked(path: &Path, checks: &[ProcessCheck]) -> Result<Config, ConfigError> {
        Self::load_with_context(path, "config file", checks)
    }

    fn load_with_context(
        path: &Path,
        context: &'static str,
        checks: &[ProcessCheck],
    ) -> Result<Config, ConfigError> {
        let text = std::fs::read_to_string(path).map_err(|source| ConfigError::Io {
            path: path.to_owned(),
            context,
            source,
        })?;
        load::from_text_checked(&text, &path.display().to_string(), checks)
    }

    /// Finds and loads the configuration in the documented search order: `explicit`
    /// (`--config FILE`), `$HEXAPOD_CONFIG`, `./hexapod.toml`, the built-in defaults.
    ///
    /// # Errors
    /// When the chosen file cannot be read or is invalid. A set `$HEXAPOD_CONFIG` naming a
    /// missing file is an error, not a fall-through.
    pub fn resolve(explicit: Option<&Path>) -> Result<(Config, Source), ConfigError> {
        Self::resolve_checked(explicit, &[])
    }

    /// [`Config::resolve`], then the processes' own start-time `checks` ([`ProcessCheck`]).
    ///
    /// # Errors
    /// As [`Config::resolve`]; [`ConfigError::Invalid`] also for what a check refuses.
    pub fn resolve_checked(
        explicit: Option<&Path>,
        checks: &[ProcessCheck],
    ) -> Result<(Config, Source), ConfigError> {
        let cwd = std::env::current_dir().unwrap_or_else(|_| PathBuf::from("."));
        Self::resolve_in(explicit, std::env::var_os(ENV_VAR), &cwd, checks)
    }

    /// [`Config::resolve`] with the environment value and working directory given (for tests
    /// and for callers that already read them).
    ///
    /// # Errors
    /// As [`Config::resolve`].
    pub fn resolve_with(
        explicit: Option<&Path>,
        env: Option<OsString>,
        cwd: &Path,
    ) -> Result<(Config, Source), ConfigError> {
        Self::resolve_in(explicit, env, cwd, &[])
    }

    fn resolve_in(
        explicit: Option<&Path>,
        env: Option<OsString>,
        cwd: &Path,
        checks: &[ProcessCheck],
    ) -> Result<(Config, Source), ConfigError> {
        if let Some(p) = explicit {
            return Ok((
                Self::load_with_context(p, "--config", checks)?,
                Source::Explicit(p.to_owned()),
            ));
        }
        if let Some(p) = env.filter(|v| !v.is_empty()) {
            let p = PathBuf::from(p);
            return Ok((
                Self::load_with_context(&p, "$HEXAPOD_CONFIG", checks)?,
                Source::Env(p),
            ));
        }
        let local = cwd.join(LOCAL_FILE);
        if local.is_file() {
            return Ok((
                Self::load_with_context(&local, "working directory", checks)?,
                Source::WorkingDir(local),
            ));
        }
        let cfg = Config::default();
        let issues: Vec<Issue> = checks.iter().flat_map(|c| c(&cfg)).collect();
        load::invalid(load::DEFAULTS_ORIGIN, issues)?;
        Ok((cfg, Source::BuiltIn))
    }

    /// The configuration as a complete TOML document (parses back to an equal `Config`).
    ///
    /// Launch entries whose real-time settings equal their `[rt.process.<name>]` omit their
    /// `rt` table, so editing `[rt.process.<name>]` in a saved file keeps taking effect.
    pub fn to_toml_string(&self) -> String {
        let out = ser::ConfigOut::new(self);
        match toml::to_string_pretty(&out) {
            Ok(s) => s,
            // Every field is a plain number, string, bool, array or table: serializing cannot
            // fail; keep a readable message rather than a panic should that ever change.
            Err(e) => format!("# could not serialize the configuration: {e}\n"),
        }
    }

    /// Checks ranges and relations of every value.
    ///
    /// # Errors
    /// [`ConfigError::Invalid`] listing every problem (origin `configuration`; the loaders
    /// report the file name and line instead).
    pub fn validate(&self) -> Result<(), ConfigError> {
        load::invalid("configuration", self.issues())
    }

    /// Real-time settings of the process `name`: its launch entry's, else
    /// `[rt.process.<name>]`, else none; none at all when `rt.enabled` is false.
    pub fn rt_for(&self, name: &str) -> RtSettings {
        if !self.rt.enabled {
            return RtSettings::default();
        }
        self.launch
            .process(name)
            .map(|p| p.rt.clone())
            .or_else(|| self.rt.process.get(name).cloned())
            .unwrap_or_default()
    }
}

/// Serialize-only views (launch entries omit `rt` equal to `[rt.process.<name>]`).
mod ser {
    use std::path::PathBuf;

    use serde::Serialize;

    use crate::{
        BusConfig, Config, FoxgloveConfig, GaitConfig, RestartPolicy, RobotConfig, RtConfig,
        RtSettings, SafetyConfig, ServoSimConfig, SimWorld, TeleopConfig, WebConfig,
    };

    #[derive(Serialize)]
    pub(crate) struct ConfigOut<'a> {
        robot: &'a RobotConfig,
        gait: &'a GaitConfig,
        bus: &'a BusConfig,
        servo_sim: &'a ServoSimConfig,
        sim: &'a SimWorld,
        teleop: &'a TeleopConfig,
        safety: &'a SafetyConfig,
        web: &'a WebConfig,
        foxglove: &'a FoxgloveConfig,
        rt: &'a RtConfig,
        launch: LaunchOut<'a>,
    }

    #[derive(Serialize)]
    struct LaunchOut<'a> {
        stop_timeout_ms: u32,
        heartbeat_timeout_ms: u32,
        processes: Vec<EntryOut<'a>>,
    }

    #[derive(Serialize)]
    struct EntryOut<'a> {
        name: &'a str,
        #[serde(skip_serializing_if = "Option::is_none")]
        command: Option<&'a PathBuf>,
        args: &'a [String],
        #[serde(skip_serializing_if = "Option::is_none")]
        rt: Option<&'a RtSettings>,
        restart: &'a RestartPolicy,
        ready_timeout_ms: u32,
        order: u32,
    }

    impl<'a> ConfigOut<'a> {
        pub(crate) fn new(c: &'a Config) -> Self {
            let processes = c
                .launch
                .processes
                .iter()
                .map(|p| {
                    let inherited = c.rt.process.get(&p.name).cloned().unwrap_or_default();
                    EntryOut {
                        name: &p.name,
                        command: p.command.as_ref(),
                        args: &p.args,
                        rt: (p.rt != inherited).then_some(&p.rt),
                        restart: &p.restart,
                        ready_timeout_ms: p.ready_timeout_ms,
                        order: p.order,
                    }
                })
                .collect();
            ConfigOut {
                robot: &c.robot,
                gait: &c.gait,
                bus: &c.bus,
                servo_sim: &c.servo_sim,
                sim: &c.sim,
                teleop: &c.teleop,
                safety: &c.safety,
                web: &c.web,
                foxglove: &c.foxglove,
                rt: &c.rt,
                launch: LaunchOut {
                    stop_timeout_ms: c.launch.stop_timeout_ms,
                    heartbeat_timeout_ms: c.launch.heartbeat_timeout_ms,
                    processes,
                },
            }
        }
    }
}

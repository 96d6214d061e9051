//! Bus scheduler settings (ARCHITECTURE.md section 7) and the servo simulator.

use std::path::PathBuf;

use serde::{Deserialize, Serialize};

/// Baud rates the servo firmware supports (register 1, table 2.5).
pub const SUPPORTED_BAUDS: [u32; 5] = [9600, 57_600, 115_200, 1_000_000, 2_000_000];

/// Handling of the 1-wire half-duplex line.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum EchoMode {
    /// Every byte sent comes back on the receive line; read it back and compare (a mismatch
    /// is a collision).
    Echo,
    /// The kernel's RS485 mode switches the direction; nothing is echoed.
    Rs485,
    /// No echo (a two-wire adapter).
    None,
}

/// Which servo protocol the bus speaks (`[bus] protocol`, docs/PROTOCOL.md).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum BusProtocol {
    /// Read register 13 (protocol version) of every servo at start; use sync write and sync
    /// read when every servo answers 2, else the thesis protocol.
    #[default]
    Auto,
    /// The thesis protocol (version 1) only: one frame per servo, never a sync frame.
    Thesis,
    /// Sync write and sync read (version 2); the bus refuses to run when a servo does not
    /// answer 2 at start.
    Sync,
}

impl BusProtocol {
    /// The name used in configuration files.
    pub fn as_str(self) -> &'static str {
        match self {
            BusProtocol::Auto => "auto",
            BusProtocol::Thesis => "thesis",
            BusProtocol::Sync => "sync",
        }
    }
}

/// UART bus scheduler settings.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct BusConfig {
    /// Serial device; `None` drives the simulated servos of [`ServoSimConfig`].
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub port: Option<PathBuf>,
    /// Line speed, baud (one of [`SUPPORTED_BAUDS`]).
    pub baud: u32,
    /// Echo handling of the 1-wire line.
    pub echo: EchoMode,
    /// Minimum idle line between two frames, µs (servo minimum 180).
    pub inter_frame_gap_us: u32,
    /// Time a servo is busy after a target-position write, µs.
    pub write_busy_us: u32,
    /// Time a servo is busy after any other frame, µs.
    pub other_busy_us: u32,
    /// A read holds the line until its response ends or this long after the request, µs.
    pub response_timeout_us: u32,
    /// Reads added to each cycle, rotating over the servos.
    pub reads_per_cycle: u8,
    /// Include current reads in the rotation (else present position only). Thesis protocol
    /// only: a sync cycle reads positions.
    pub read_current: bool,
    /// Servo protocol: `auto` (sync when every servo has it), `thesis` or `sync`.
    pub protocol: BusProtocol,
    /// With the sync protocol: a sync read of all positions every this many cycles (1: every
    /// cycle; 0: never, a cycle is then one sync write of all targets every 2.2 ms).
    pub sync_read_every: u8,
    /// Failed reads in a row (timeouts, missing sync-read responses) after which a servo is
    /// offline: left out of the reads, probed, re-initialised when it answers (at least 1).
    pub offline_after: u8,
    /// An offline servo is probed (one position read) every this many cycles (at least 1).
    pub probe_every: u16,
    /// While the motors run, one servo's motor enable is read every this many cycles, in
    /// turn (0: never); a 0 read back is a reset (brown-out): every servo is re-initialised.
    pub enable_check_every: u16,
    /// Record every frame to this file (ARCHITECTURE.md section 8).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub trace: Option<PathBuf>,
    /// Controller settings written to every servo when the bus enables the motors
    /// (`[bus.gains]`).
    #[serde(default)]
    pub gains: ServoGains,
}

/// Position-controller settings the bus writes to every servo, by broadcast, each time it
/// enables the motors (at start, after motors-off and after a re-initialisation), before
/// the motor-enable writes (`[bus.gains]`). A setting that is `None` is not written: the servo
/// keeps its power-up value (the thesis's gains K_P 4, K_I 0.0001, K_D 0.01, and 0 for the
/// extensions K_V, K_F, K_A and the limits). The built-in configuration sets all eight to the
/// values tuned on the simulated RDS3225 (K_P 16, K_I 20, K_D 0.02, K_V 0.73, K_F 0.09,
/// K_A 0.018, 7 rad/s, 150 rad/s²; `defaults.toml` says why), so a file's `[bus.gains]`
/// changes only the keys it names; the thesis's behaviour needs all eight set to the power-up
/// values. Every value must be finite and >= 0. Registers 24–28 are
/// extensions (docs/PROTOCOL.md): a servo with the thesis firmware refuses them, which the
/// bus reports as a warning. Units: K_P V/V, K_I 1/s, K_D s, K_V V·s/rad, K_F V,
/// K_A V·s²/rad (servo_fw::pid, servo_fw::limiter).
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ServoGains {
    /// Proportional gain K_P, V/V (register 7).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub kp: Option<f32>,
    /// Integral gain K_I, 1/s (register 8).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub ki: Option<f32>,
    /// Derivative gain K_D, s (register 9).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub kd: Option<f32>,
    /// Velocity feed-forward K_V, V·s/rad (register 24, extension).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub kv: Option<f32>,
    /// Friction feed-forward K_F, V (register 25, extension).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub kf: Option<f32>,
    /// Acceleration feed-forward K_A, V·s²/rad (register 26, extension).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub ka: Option<f32>,
    /// Set-point speed limit, rad/s, 0 = none (register 27, extension).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub speed_limit_radps: Option<f32>,
    /// Set-point acceleration limit, rad/s², 0 = none (register 28, extension).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub accel_limit_radps2: Option<f32>,
}

impl ServoGains {
    /// Every setting with its key and servo register number, in register order.
    pub fn entries(&self) -> [(&'static str, u8, Option<f32>); 8] {
        [
            ("kp", 7, self.kp),
            ("ki", 8, self.ki),
            ("kd", 9, self.kd),
            ("kv", 24, self.kv),
            ("kf", 25, self.kf),
            ("ka", 26, self.ka),
            ("speed_limit_radps", 27, self.speed_limit_radps),
            ("accel_limit_radps2", 28, self.accel_limit_radps2),
        ]
    }
}

impl BusConfig {
    /// Time on the wire of one byte at the configured baud (10 bits), nanoseconds.
    pub fn byte_time_ns(&self) -> u64 {
        10_000_000_000 / u64::from(self.baud.max(1))
    }
}

/// Simulated servos behind a pseudo-terminal.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ServoSimConfig {
    /// Path of the symlink to the pty's slave side.
    pub link_path: PathBuf,
    /// Number of simulated servos.
    pub servo_count: u8,
    /// ID of the first simulated servo; the others follow consecutively.
    pub first_id: u8,
    /// Pace bytes at the bus baud (10 bits a byte) as the real line does.
    pub pace_bytes: bool,
    /// Constant load torque on every output shaft, N·m.
    pub load_torque_nm: f64,
    /// Seed of the simulated sensor noise.
    pub seed: u64,
    /// Response timeout the bus uses when it drives the simulator, µs (instead of
    /// [`BusConfig::response_timeout_us`]): every round trip through the pseudo-terminal adds
    /// the operating system's wake-ups of the simulator and of the pty's flush work, which a
    /// real UART does not have.
    pub host_response_timeout_us: u32,
    /// Time the bus waits for the echo of a frame when it drives the simulator, µs.
    pub host_echo_timeout_us: u32,
    /// Directory where each servo's persistent registers (ID, baud) are stored; `None` keeps
    /// them in memory.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub storage_dir: Option<PathBuf>,
    /// Faults the simulator injects (`[servo_sim.faults]`, none by default); see
    /// [`crate::faults`].
    #[serde(default)]
    pub faults: crate::SimFaults,
}

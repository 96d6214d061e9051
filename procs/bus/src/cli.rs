//! Command-line front ends: `hexapod trace check FILE` and `hexapod proc bus`.

use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Duration;

use clap::{Args, Subcommand};
use shm_types::Instance;

use crate::rules::Rules;
use crate::schedule::ScheduleConfig;
use crate::shell::{BusError, BusOptions};
use crate::trace;

/// `hexapod trace ...`: bus trace tools.
#[derive(Debug, Clone, Subcommand)]
pub enum TraceCommand {
    /// Verify the CRCs and timing rules of a bus trace and print a summary; the exit status
    /// is non-zero on any violation.
    Check(CheckArgs),
}

/// Arguments of `hexapod trace check`.
#[derive(Debug, Clone, Args)]
pub struct CheckArgs {
    /// The trace file (`# hexapod-bus-trace v1 baud=...`).
    pub file: PathBuf,
    /// Also fail on line faults (damaged frames from the servos' side), not only on the
    /// host's rule violations.
    #[arg(long)]
    pub strict: bool,
    /// Minimum idle line between frames, µs.
    #[arg(long, default_value_t = Rules::THESIS.inter_frame_gap_us)]
    pub gap_us: u32,
    /// Minimum time after a target write before the next frame to the same servo, µs.
    #[arg(long, default_value_t = Rules::THESIS.write_busy_us)]
    pub write_busy_us: u32,
    /// Minimum time after any other frame before the next frame to the same servo, µs.
    #[arg(long, default_value_t = Rules::THESIS.other_busy_us)]
    pub other_busy_us: u32,
}

impl TraceCommand {
    /// Runs the command: the summary goes to stdout, errors to stderr. Exit status 0 when
    /// the trace passes, 1 when it breaks a rule, 2 when it cannot be read or parsed.
    pub fn run(self) -> ExitCode {
        match self {
            TraceCommand::Check(a) => check_file(&a),
        }
    }
}

fn check_file(a: &CheckArgs) -> ExitCode {
    let text = match std::fs::read_to_string(&a.file) {
        Ok(t) => t,
        Err(e) => {
            eprintln!("error: cannot read {}: {e}", a.file.display());
            return ExitCode::from(2);
        }
    };
    let parsed = match trace::parse(&text) {
        Ok(t) => t,
        Err(e) => {
            eprintln!("error: {}: {e}", a.file.display());
            return ExitCode::from(2);
        }
    };
    let rules = Rules {
        inter_frame_gap_us: a.gap_us,
        write_busy_us: a.write_busy_us,
        other_busy_us: a.other_busy_us,
    };
    let summary = trace::check(&parsed, rules);
    println!("{}: {summary}", a.file.display());
    let line_ok = !a.strict || summary.line_faults.is_empty();
    if summary.passed() && line_ok {
        ExitCode::SUCCESS
    } else {
        ExitCode::from(1)
    }
}

/// `hexapod proc bus`: the bus process.
#[derive(Debug, Clone, Args)]
pub struct BusArgs {
    /// Serial device; default: `bus.port` of the configuration, else the simulator's pty link
    /// (`servo_sim.link_path`), driven with the simulator's timeouts
    /// (`servo_sim.host_response_timeout_us`, `servo_sim.host_echo_timeout_us`).
    #[arg(long)]
    pub port: Option<PathBuf>,
    /// Configuration file (default search: $HEXAPOD_CONFIG, ./hexapod.toml, built-ins).
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// iceoryx2 instance, the service prefix `hexapod/<instance>/` (default: $HEXAPOD_INSTANCE
    /// or `main`).
    #[arg(long)]
    pub instance: Option<String>,
    /// Record every frame to this trace file (default: `bus.trace` of the configuration).
    #[arg(long)]
    pub trace: Option<PathBuf>,
    /// Stop after this many seconds (default: run until SIGINT/SIGTERM).
    #[arg(long)]
    pub duration: Option<f64>,
    /// Spin this long before each frame deadline after the absolute sleep, µs.
    #[arg(long, default_value_t = crate::shell::DEFAULT_SPIN_US)]
    pub spin_us: u64,
}

impl BusArgs {
    /// Resolves the arguments and the configuration into what the bus runs with.
    ///
    /// # Errors
    /// [`BusError`] for a configuration that does not load, a bad instance name or a bad
    /// duration.
    pub fn options(&self) -> Result<BusOptions, BusError> {
        let (cfg, _source) =
            rt_config::Config::resolve(self.config.as_deref()).map_err(BusError::Config)?;
        let instance = match &self.instance {
            Some(name) => Instance::new(name).map_err(BusError::Instance)?,
            None => shm_types::ipc::instance_from_env().map_err(BusError::Instance)?,
        };
        // No port anywhere: the bus drives the simulator behind its pty link, with the
        // simulator's round-trip timeouts (see `servo_sim.host_response_timeout_us`).
        let simulated = self.port.is_none() && cfg.bus.port.is_none();
        let port = self
            .port
            .clone()
            .or_else(|| cfg.bus.port.clone())
            .unwrap_or_else(|| cfg.servo_sim.link_path.clone());
        let mut schedule = ScheduleConfig::from_config(&cfg.bus, &cfg.safety);
        if simulated {
            schedule.response_timeout_us = cfg.servo_sim.host_response_timeout_us;
            schedule.echo_timeout_us = cfg.servo_sim.host_echo_timeout_us;
        }
        let duration = match self.duration {
            None => None,
            Some(s) if s.is_finite() && s >= 0.0 => Some(Duration::from_secs_f64(s)),
            Some(s) => {
                return Err(BusError::Thread(format!(
                    "--duration {s}: expected a non-negative number of seconds"
                )))
            }
        };
        Ok(BusOptions {
            port,
            schedule,
            joints: cfg
                .robot
                .legs
                .iter()
                .flat_map(|l| l.joints.iter().copied())
                .collect(),
            rt: cfg.rt_for("bus"),
            instance,
            trace: self.trace.clone().or_else(|| cfg.bus.trace.clone()),
            duration,
            spin_us: self.spin_us,
        })
    }

    /// Runs the bus process; exit status 0 after a clean stop, 1 on failure (logged).
    pub fn run(self) -> ExitCode {
        let result = self.options().and_then(crate::shell::run);
        match result {
            Ok(_) => ExitCode::SUCCESS,
            Err(e) => {
                tracing::error!(error = %e, "bus failed");
                ExitCode::from(1)
            }
        }
    }
}

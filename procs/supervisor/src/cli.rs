//! The user-facing commands: `hexapod run` (the main job), `hexapod status`,
//! `hexapod swap NAME`, `hexapod stop`.
//!
//! `hexapod run` in detail:
//!
//! 1. Loads the configuration (`--config FILE`, `$HEXAPOD_CONFIG`, `./hexapod.toml`, built-in
//!    defaults) and applies the command line: `--port DEVICE` sets `bus.port` (real hardware),
//!    `--trace FILE` sets `bus.trace`. Without a port the servo simulator's default link path
//!    is made per instance (`<runtime dir>/<instance>.servo-link`) so that instances do not
//!    collide.
//! 2. Builds the process list from the launch manifest; with a serial port (from `--port` or
//!    the file) the `servo-sim` entry is left out. `--demo square` appends `--demo square` to
//!    the `teleop` entry's arguments: teleop commands the built-in square path whenever no
//!    remote client drives.
//! 3. Writes the effective configuration to `<runtime dir>/<instance>.toml` (mode 0600) and
//!    hands it to every process as `--config FILE`, so all of them run with exactly the same
//!    settings; the file is removed at exit.
//! 4. Supervises the set (see the crate documentation) and prints a status line about once a
//!    second to standard error, until SIGINT/SIGTERM, `hexapod stop`, or `--duration`.

use std::fmt::Write as _;
use std::io;
use std::os::unix::fs::OpenOptionsExt;
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::time::Duration;

use crate::control::{Client, ClientError, ProcessReport, StatusReport};
use crate::engine::Outcome;
use crate::paths;
use crate::shell::{Observer, Supervisor, SupervisorOptions};
use crate::spec;
use crate::telemetry::{IceoryxTelemetry, Telemetry};

/// Name of the launch entry of the servo simulator (left out when a serial port is used).
pub const SERVO_SIM_ENTRY: &str = "servo-sim";
/// Name of the launch entry that runs the demo path.
pub const DEMO_ENTRY: &str = "teleop";
/// Name of the launch entry that records `--record FILE`.
pub const RECORD_ENTRY: &str = "web";
/// How long a control client waits for an answer (a swap takes the new instance's ready
/// timeout plus the old one's stop timeout).
pub const CLIENT_TIMEOUT: Duration = Duration::from_secs(120);

/// `hexapod run`: the whole process set, supervised.
#[derive(Debug, Clone, PartialEq, clap::Args)]
pub struct RunArgs {
    /// Configuration file (default: $HEXAPOD_CONFIG, ./hexapod.toml, built-in defaults).
    #[arg(long, value_name = "FILE")]
    pub config: Option<PathBuf>,
    /// Instance name: separates the control socket and the shared-memory services of
    /// process sets running side by side.
    #[arg(long, value_name = "NAME", default_value = shm_types::DEFAULT_INSTANCE)]
    pub instance: String,
    /// Serial device of real servos; no simulator is started.
    #[arg(long, value_name = "DEVICE")]
    pub port: Option<PathBuf>,
    /// Walk a built-in path while no remote drives.
    #[arg(long, value_name = "PATH", value_parser = ["square"])]
    pub demo: Option<String>,
    /// Stop after this many seconds.
    #[arg(long, value_name = "SECONDS")]
    pub duration: Option<f64>,
    /// Record every bus frame to this trace file.
    #[arg(long, value_name = "FILE")]
    pub trace: Option<PathBuf>,
    /// Record the Foxglove channels (transforms of every link, joint targets, feedback, foot
    /// targets, bus statistics, teleop commands, log lines, the URDF; with simulated servos
    /// also the simulator's truth and IMU) to this MCAP file; an existing file is replaced.
    #[arg(long, value_name = "FILE")]
    pub record: Option<PathBuf>,
    /// Walk the demo square when the servos are simulated and `--demo` is not given: what
    /// `hexapod` without a subcommand (`cargo run --release`) does, so a first run shows the
    /// robot walking. Never with real servos.
    #[arg(skip)]
    pub demo_when_simulated: bool,
}

impl RunArgs {
    /// What `hexapod` without a subcommand runs: the whole set, walking the demo square
    /// against simulated servos (standing still with real ones).
    pub fn main_job() -> Self {
        Self {
            demo_when_simulated: true,
            ..Self::default()
        }
    }
}

impl Default for RunArgs {
    /// The defaults of `hexapod run` (what `hexapod` without a subcommand runs).
    fn default() -> Self {
        Self {
            config: None,
            instance: shm_types::DEFAULT_INSTANCE.to_owned(),
            port: None,
            demo: None,
            duration: None,
            trace: None,
            record: None,
            demo_when_simulated: false,
        }
    }
}

/// `hexapod status`: the process table of a running supervisor.
#[derive(Debug, Clone, PartialEq, clap::Args)]
pub struct StatusArgs {
    /// Instance of the supervisor to ask.
    #[arg(long, value_name = "NAME", default_value = shm_types::DEFAULT_INSTANCE)]
    pub instance: String,
    /// Print the status as JSON.
    #[arg(long)]
    pub json: bool,
}

/// `hexapod swap NAME`: make-before-break replacement of one process.
#[derive(Debug, Clone, PartialEq, clap::Args)]
pub struct SwapArgs {
    /// The launch entry to replace, e.g. `teleop` or `bus` (the new bus takes the open serial
    /// port and the scheduler's state over from the old one; the new process learns the old
    /// one's PID in `HEXAPOD_SWAP_FROM`).
    pub name: String,
    /// Executable of the new instance (default: the entry's current one, as found on disk
    /// now, so a rebuilt binary is picked up).
    #[arg(long, value_name = "PATH")]
    pub exec: Option<PathBuf>,
    /// Instance of the supervisor.
    #[arg(long, value_name = "NAME", default_value = shm_types::DEFAULT_INSTANCE)]
    pub instance: String,
    /// Arguments of the new instance, replacing the entry's (e.g. `-- proc teleop`).
    #[arg(last = true, value_name = "ARGS")]
    pub args: Vec<String>,
}

/// `hexapod stop`: ordered shutdown of a running supervisor.
#[derive(Debug, Clone, PartialEq, clap::Args)]
pub struct StopArgs {
    /// Instance of the supervisor.
    #[arg(long, value_name = "NAME", default_value = shm_types::DEFAULT_INSTANCE)]
    pub instance: String,
}

/// Why `hexapod run` could not run the set.
#[derive(Debug)]
#[non_exhaustive]
pub enum RunError {
    /// Bad command-line value.
    Usage(String),
    /// The configuration did not load.
    Config(rt_config::ConfigError),
    /// The manifest cannot be supervised.
    Spec(spec::SpecError),
    /// The runtime directory is unusable.
    Path(paths::PathError),
    /// The effective configuration could not be written.
    Write {
        /// Its path.
        path: PathBuf,
        /// The OS error.
        source: io::Error,
    },
    /// The supervisor could not start.
    Supervisor(crate::shell::SupervisorError),
    /// The shared-memory services could not be opened.
    Ipc(shm_types::ipc::IpcError),
}

impl std::fmt::Display for RunError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            RunError::Usage(m) => f.write_str(m),
            RunError::Config(e) => write!(f, "{e}"),
            RunError::Spec(e) => write!(f, "{e}"),
            RunError::Path(e) => write!(f, "{e}"),
            RunError::Write { path, source } => {
                write!(f, "cannot write {}: {source}", path.display())
            }
            RunError::Supervisor(e) => write!(f, "{e}"),
            RunError::Ipc(e) => write!(f, "shared memory: {e}"),
        }
    }
}

impl std::error::Error for RunError {}

/// What `hexapod run` will start, worked out from the arguments and the configuration.
#[derive(Debug, Clone)]
pub struct RunPlan {
    /// The instance.
    pub instance: shm_types::Instance,
    /// The effective configuration.
    pub config: rt_config::Config,
    /// Where it came from.
    pub source: rt_config::Source,
    /// The processes, in start order.
    pub specs: Vec<spec::ProcessSpec>,
    /// Where the effective configuration is written.
    pub config_path: PathBuf,
    /// Stop after this long.
    pub duration: Option<Duration>,
}

/// Works out the plan of `hexapod run` (no side effects besides reading the configuration).
///
/// # Errors
/// [`RunError`] for a bad instance, duration or demo entry, or a configuration that does
/// not load.
pub fn plan(args: &RunArgs) -> Result<RunPlan, RunError> {
    plan_checked(args, &[])
}

/// [`plan`], refusing also what a process's own start-time check refuses
/// ([`rt_config::ProcessCheck`]): such a configuration fails before anything is launched,
/// with the key and the reason, instead of as a launch failure.
///
/// # Errors
/// As [`plan`].
pub fn plan_checked(
    args: &RunArgs,
    checks: &[rt_config::ProcessCheck],
) -> Result<RunPlan, RunError> {
    let instance = shm_types::Instance::new(&args.instance)
        .map_err(|e| RunError::Usage(format!("--instance {}: {e}", args.instance)))?;
    let duration = match args.duration {
        None => None,
        Some(s) if s.is_finite() && s > 0.0 && s < 1e9 => Some(Duration::from_secs_f64(s)),
        Some(s) => {
            return Err(RunError::Usage(format!(
                "--duration {s}: must be a positive number of seconds"
            )))
        }
    };
    let (mut config, source) = rt_config::Config::resolve_checked(args.config.as_deref(), checks)
        .map_err(RunError::Config)?;
    if let Some(port) = &args.port {
        config.bus.port = Some(port.clone());
    }
    if let Some(trace) = &args.trace {
        config.bus.trace = Some(absolute(trace));
    }
    let dir = paths::runtime_dir();
    if config.bus.port.is_none()
        && config.servo_sim.link_path == rt_config::Config::default().servo_sim.link_path
    {
        config.servo_sim.link_path = dir.join(format!("{instance}.servo-link"));
    }
    let mut specs = spec::specs_from_manifest(&config.launch).map_err(RunError::Spec)?;
    if config.bus.port.is_some() {
        specs.retain(|s| s.name != SERVO_SIM_ENTRY);
    }
    let simulated = config.bus.port.is_none();
    let demo = args
        .demo
        .clone()
        .or_else(|| (args.demo_when_simulated && simulated).then(|| "square".to_owned()));
    if let Some(path) = &demo {
        let teleop = specs
            .iter_mut()
            .find(|s| s.name == DEMO_ENTRY)
            .ok_or_else(|| {
                RunError::Usage(format!(
                    "--demo needs a `{DEMO_ENTRY}` process in the launch manifest"
                ))
            })?;
        teleop.args.extend(["--demo".to_owned(), path.clone()]);
    }
    if let Some(file) = &args.record {
        let web = specs
            .iter_mut()
            .find(|s| s.name == RECORD_ENTRY)
            .ok_or_else(|| {
                RunError::Usage(format!(
                    "--record needs a `{RECORD_ENTRY}` process in the launch manifest"
                ))
            })?;
        web.args
            .extend(["--record".to_owned(), absolute(file).display().to_string()]);
    }
    Ok(RunPlan {
        config_path: dir.join(format!("{instance}.toml")),
        instance,
        config,
        source,
        specs,
        duration,
    })
}

fn absolute(p: &Path) -> PathBuf {
    std::path::absolute(p).unwrap_or_else(|_| p.to_owned())
}

/// Writes `text` to `path` with mode 0600, replacing what was there.
fn write_private(path: &Path, text: &str) -> io::Result<()> {
    use std::io::Write;
    let _ = std::fs::remove_file(path);
    let mut f = std::fs::OpenOptions::new()
        .write(true)
        .create_new(true)
        .mode(0o600)
        .open(path)?;
    f.write_all(text.as_bytes())?;
    f.sync_all()
}

/// Runs the main job with `args`; blocks until the set has stopped.
///
/// # Errors
/// [`RunError`] when the set could not be started at all. A launch that starts but fails
/// (a process not ready in time) is an `Ok(Outcome::LaunchFailed)`.
pub fn run_main(args: &RunArgs) -> Result<Outcome, RunError> {
    run_main_checked(args, &[])
}

/// [`run_main`] with the processes' start-time checks ([`plan_checked`]).
///
/// # Errors
/// As [`run_main`].
pub fn run_main_checked(
    args: &RunArgs,
    checks: &[rt_config::ProcessCheck],
) -> Result<Outcome, RunError> {
    let plan = plan_checked(args, checks)?;
    tracing::info!(
        config = %plan.source,
        instance = %plan.instance,
        processes = ?plan.specs.iter().map(|s| s.name.as_str()).collect::<Vec<_>>(),
        port = ?plan.config.bus.port,
        trace = ?plan.config.bus.trace,
        "hexapod run"
    );
    let report = rt_config::rt::apply(&plan.config.rt_for("supervisor"));
    for w in report.warnings() {
        tracing::warn!(warning = %w, "real-time set-up of the supervisor");
    }
    if let Some(dir) = plan.config_path.parent() {
        paths::ensure_private_dir(dir).map_err(RunError::Path)?;
    }
    let mut opts = SupervisorOptions::new(plan.instance.as_str(), plan.specs.clone());
    opts.config_file = Some(plan.config_path.clone());
    opts.duration = plan.duration;
    // Bind the socket first: a second `hexapod run` of the same instance stops here, before
    // it touches the running instance's configuration file.
    let sup = Supervisor::start(opts).map_err(RunError::Supervisor)?;
    if let Some(file) = &args.record {
        // A new run replaces the old recording; a web process restarted during this run
        // writes to a numbered sibling instead (hexapod-web's `record::free_path`).
        let _ = std::fs::remove_file(absolute(file));
    }
    if let Some(trace) = &plan.config.bus.trace {
        // A new run starts a new bus trace; a bus restarted during this run appends to it
        // after a `# restart` line (hexapod-bus's shell).
        let _ = std::fs::remove_file(trace);
    }
    write_private(&plan.config_path, &plan.config.to_toml_string()).map_err(|source| {
        RunError::Write {
            path: plan.config_path.clone(),
            source,
        }
    })?;
    let result = (|| {
        let mut telemetry = IceoryxTelemetry::open(&plan.instance)
            .map_err(RunError::Ipc)?
            .with_joints(&plan.config.robot);
        // What a killed predecessor may have left in shared memory.
        telemetry.cleanup_dead_nodes();
        let mut line = StatusLine;
        Ok(sup.run(&mut telemetry, &mut line))
    })();
    let _ = std::fs::remove_file(&plan.config_path);
    result
}

/// `hexapod run`: the exit code of the main job (0 after a requested stop, 1 when it could
/// not start or the launch failed).
pub fn run(args: RunArgs) -> ExitCode {
    run_checked(args, &[])
}

/// [`run`] with the processes' start-time checks ([`plan_checked`]); what the `hexapod`
/// binary runs.
pub fn run_checked(args: RunArgs, checks: &[rt_config::ProcessCheck]) -> ExitCode {
    match run_main_checked(&args, checks) {
        Ok(Outcome::Stopped) => ExitCode::SUCCESS,
        Ok(Outcome::LaunchFailed { name, reason }) => {
            eprintln!("hexapod run: launch failed: {name}: {reason}");
            ExitCode::FAILURE
        }
        Err(e) => {
            eprintln!("hexapod run: {e}");
            ExitCode::FAILURE
        }
    }
}

fn connect(instance: &str) -> Result<Client, ClientError> {
    let path =
        paths::control_socket_path(instance).map_err(|e| ClientError::Refused(e.to_string()))?;
    Client::connect(&path, CLIENT_TIMEOUT)
}

fn client_failure(cmd: &str, instance: &str, e: &ClientError) -> ExitCode {
    match e {
        ClientError::NotRunning(p) => eprintln!(
            "hexapod {cmd}: no supervisor of instance `{instance}` is running (no answer at {})",
            p.display()
        ),
        e => eprintln!("hexapod {cmd}: {e}"),
    }
    ExitCode::FAILURE
}

/// `hexapod status`.
pub fn status(args: StatusArgs) -> ExitCode {
    match connect(&args.instance).and_then(|mut c| c.status()) {
        Ok(s) => {
            if args.json {
                match serde_json::to_string_pretty(&s) {
                    Ok(j) => println!("{j}"),
                    Err(e) => {
                        eprintln!("hexapod status: {e}");
                        return ExitCode::FAILURE;
                    }
                }
            } else {
                print!("{}", status_table(&s));
            }
            ExitCode::SUCCESS
        }
        Err(e) => client_failure("status", &args.instance, &e),
    }
}

/// `hexapod swap NAME`.
pub fn swap(args: SwapArgs) -> ExitCode {
    let exec = match &args.exec {
        None => None,
        Some(p) => match std::fs::canonicalize(p) {
            Ok(abs) => Some(abs),
            Err(e) => {
                eprintln!("hexapod swap: --exec {}: {e}", p.display());
                return ExitCode::FAILURE;
            }
        },
    };
    let new_args = (!args.args.is_empty()).then(|| args.args.clone());
    match connect(&args.instance).and_then(|mut c| c.swap(&args.name, exec, new_args)) {
        Ok(r) => {
            match r.old_pid {
                Some(old) => println!("swapped {}: pid {old} -> {}", r.name, r.new_pid),
                None => println!("started {}: pid {}", r.name, r.new_pid),
            }
            ExitCode::SUCCESS
        }
        Err(e) => client_failure("swap", &args.instance, &e),
    }
}

/// `hexapod stop`.
pub fn stop(args: StopArgs) -> ExitCode {
    match connect(&args.instance).and_then(|mut c| c.stop()) {
        Ok(r) => {
            println!("{}", r.outcome);
            ExitCode::SUCCESS
        }
        Err(e) => client_failure("stop", &args.instance, &e),
    }
}

/// The STATE column: the supervisor's state, but `degraded` for a running process whose
/// heartbeat says degraded (e.g. the bus while a servo reports a protection trip).
/// A process that missed three heartbeats is `stale`, whatever it said last.
fn shown_state(p: &ProcessReport) -> &str {
    if p.stale {
        "stale"
    } else if p.state == "running" && p.reported.as_deref() == Some("degraded") {
        "degraded"
    } else {
        &p.state
    }
}

fn fmt_opt(v: Option<f64>, digits: usize, unit: &str) -> String {
    v.map_or_else(|| "-".to_owned(), |x| format!("{x:.digits$}{unit}"))
}

/// The process table of `hexapod status`.
pub fn status_table(s: &StatusReport) -> String {
    let mut out = String::new();
    let _ = writeln!(
        out,
        "instance {} · supervisor pid {} · {} · up {:.1} s",
        s.instance, s.supervisor_pid, s.phase, s.uptime_s
    );
    let _ = writeln!(
        out,
        "{:<10} {:>8} {:<9} {:>8} {:>9} {:>9} {:>6}  RATES / MESSAGE",
        "NAME", "PID", "STATE", "RESTARTS", "UPTIME", "HEARTBEAT", "ERRORS"
    );
    for p in &s.processes {
        let rates = p
            .rates
            .iter()
            .map(|(k, v)| format!("{k} {v:.0} Hz"))
            .collect::<Vec<_>>()
            .join(", ");
        let mut tail = rates;
        if p.stale {
            let silent = format!(
                "stale: no heartbeat for {} (figures are old)",
                fmt_opt(p.heartbeat_age_ms, 0, " ms")
            );
            tail = if tail.is_empty() {
                silent
            } else {
                format!("{silent} · {tail}")
            };
        }
        if let Some(m) = &p.message {
            if !tail.is_empty() {
                tail.push_str(" · ");
            }
            tail.push_str(m);
        }
        if let Some(pid) = p.swap_pid {
            let _ = write!(tail, " · swapping in pid {pid}");
        }
        let _ = writeln!(
            out,
            "{:<10} {:>8} {:<9} {:>8} {:>9} {:>9} {:>6}  {}",
            p.name,
            p.pid.map_or_else(|| "-".to_owned(), |v| v.to_string()),
            shown_state(p),
            p.restarts,
            fmt_opt(p.uptime_s, 1, " s"),
            fmt_opt(p.heartbeat_hz, 1, " Hz"),
            p.errors.map_or_else(|| "-".to_owned(), |v| v.to_string()),
            tail
        );
    }
    if let Some(b) = &s.bus {
        let faults: u64 = b.faults.values().sum();
        let state = if b.stale {
            format!(
                "{} (stale: no statistics for {})",
                b.state,
                fmt_opt(b.age_ms, 0, " ms")
            )
        } else {
            b.state.clone()
        };
        let _ = writeln!(
            out,
            "bus: {} · {} cycles · cycle {:.2} ms (mean {:.2} ms, {}) · input-to-wire p50 {} p99 {} · faults {}",
            state,
            b.cycles,
            b.cycle_ms,
            b.cycle_mean_ms,
            fmt_opt(b.cycle_hz, 0, " Hz"),
            fmt_opt(b.latency_p50_ms, 1, " ms"),
            fmt_opt(b.latency_p99_ms, 1, " ms"),
            fault_text(faults, &b.faults)
        );
        if !b.servos_offline.is_empty() {
            let _ = writeln!(
                out,
                "bus: servos offline (probed, re-initialised when they answer): {:?}; teleop stops walking until they are back (docs/RELIABILITY.md)",
                b.servos_offline
            );
        }
        if !b.servos_tripped.is_empty() {
            let _ = writeln!(
                out,
                "bus: servos whose protection tripped (error 2, motor off until re-enabled): {:?}",
                b.servos_tripped
            );
        }
    }
    if let Some(m) = &s.motion {
        let _ = writeln!(
            out,
            "motion: {} · vx {:+.3} vy {:+.3} m/s · yaw rate {:+.2} rad/s · odometry x {:+.2} y {:+.2} m yaw {:+.0}°",
            m.gait,
            m.vx_mps,
            m.vy_mps,
            m.yaw_rate_radps,
            m.x_m,
            m.y_m,
            m.yaw_rad.to_degrees()
        );
    }
    if let Some(j) = &s.joints {
        let _ = writeln!(
            out,
            "joints (measured, °; {} of {} read, oldest {}):",
            j.read,
            j.angles_deg.iter().map(Vec::len).sum::<usize>(),
            fmt_opt(j.oldest_ms, 0, " ms")
        );
        for (leg, angles) in j.angles_deg.iter().enumerate() {
            let cells: Vec<String> = angles
                .iter()
                .map(|a| a.map_or_else(|| "     -".to_owned(), |d| format!("{d:+6.1}")))
                .collect();
            let _ = writeln!(out, "  leg {}: {}", leg + 1, cells.join(" "));
        }
        if let Some(t) = &j.tracking {
            let _ = writeln!(
                out,
                "tracking (position read against the target written, last {:.0} s, {} readings): \
                 p50 {:.2}° p90 {:.2}° max {:.2}° (leg {} joint {})",
                t.window_s, t.readings, t.p50_deg, t.p90_deg, t.max_deg, t.worst.0, t.worst.1
            );
        }
    }
    out
}

fn fault_text(total: u64, faults: &std::collections::BTreeMap<String, u64>) -> String {
    if total == 0 {
        return "0".to_owned();
    }
    let named = faults
        .iter()
        .filter(|(_, v)| **v > 0)
        .map(|(k, v)| format!("{k} {v}"))
        .collect::<Vec<_>>()
        .join(", ");
    format!("{total} ({named})")
}

/// One line of `hexapod run`'s periodic status: processes up, gait and speed, bus cycle time,
/// input-to-wire latency p50/p99, faults, restarts.
pub fn status_line(s: &StatusReport) -> String {
    let up = s
        .processes
        .iter()
        .filter(|p| p.state == "ready" || p.state == "running")
        .count();
    let restarts: u32 = s.processes.iter().map(|p| p.restarts).sum();
    let down: Vec<&str> = s
        .processes
        .iter()
        .filter(|p| !(p.state == "ready" || p.state == "running"))
        .map(|p| p.name.as_str())
        .collect();
    let mut line = format!("[{:7.1} s] up {up}/{}", s.uptime_s, s.processes.len());
    if !down.is_empty() {
        let _ = write!(line, " (down: {})", down.join(", "));
    }
    let stale: Vec<&str> = s
        .processes
        .iter()
        .filter(|p| p.stale)
        .map(|p| p.name.as_str())
        .collect();
    if !stale.is_empty() {
        let _ = write!(line, " (stale: {})", stale.join(", "));
    }
    match &s.motion {
        Some(m) => {
            let speed = m.vx_mps.hypot(m.vy_mps);
            let _ = write!(
                line,
                " | {} {:.3} m/s (vx {:+.3} vy {:+.3}) yaw {:+.2} rad/s",
                m.gait, speed, m.vx_mps, m.vy_mps, m.yaw_rate_radps
            );
        }
        None => line.push_str(" | gait -"),
    }
    match &s.bus {
        Some(b) => {
            let faults: u64 = b.faults.values().sum();
            let _ = write!(
                line,
                " | bus {} {:.2} ms | latency p50 {} p99 {} | faults {}",
                b.state,
                b.cycle_ms,
                fmt_opt(b.latency_p50_ms, 1, " ms"),
                fmt_opt(b.latency_p99_ms, 1, " ms"),
                fault_text(faults, &b.faults)
            );
        }
        None => line.push_str(" | bus -"),
    }
    let _ = write!(line, " | restarts {restarts}");
    line
}

/// The observer of `hexapod run`: prints [`status_line`] to standard error once a second.
#[derive(Debug, Default)]
pub struct StatusLine;

impl Observer for StatusLine {
    fn observe(&mut self, status: &StatusReport) {
        eprintln!("{}", status_line(status));
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::control::{BusReport, MotionReport, ProcessReport};
    use clap::Parser;

    #[derive(Debug, Parser)]
    struct Cli {
        #[command(subcommand)]
        cmd: Cmd,
    }

    #[derive(Debug, clap::Subcommand)]
    enum Cmd {
        Run(RunArgs),
        Status(StatusArgs),
        Swap(SwapArgs),
        Stop(StopArgs),
    }

    #[test]
    fn arguments_parse() {
        let Cmd::Run(r) = Cli::parse_from([
            "hexapod",
            "run",
            "--demo",
            "square",
            "--duration",
            "5",
            "--trace",
            "t.trace",
            "--instance",
            "x1",
        ])
        .cmd
        else {
            panic!()
        };
        assert_eq!(r.demo.as_deref(), Some("square"));
        assert_eq!(r.duration, Some(5.0));
        assert_eq!(r.instance, "x1");
        assert!(Cli::try_parse_from(["hexapod", "run", "--demo", "circle"]).is_err());
        let Cmd::Run(r) = Cli::parse_from(["hexapod", "run"]).cmd else {
            panic!()
        };
        assert_eq!(r, RunArgs::default());

        let Cmd::Swap(s) = Cli::parse_from([
            "hexapod", "swap", "teleop", "--exec", "/opt/h", "--", "proc", "teleop", "--x",
        ])
        .cmd
        else {
            panic!()
        };
        assert_eq!(s.name, "teleop");
        assert_eq!(s.exec, Some(PathBuf::from("/opt/h")));
        assert_eq!(s.args, ["proc", "teleop", "--x"]);
        assert_eq!(s.instance, "main");
        let Cmd::Status(s) = Cli::parse_from(["hexapod", "status", "--json"]).cmd else {
            panic!()
        };
        assert!(s.json);
        assert!(matches!(
            Cli::parse_from(["hexapod", "stop", "--instance", "a"]).cmd,
            Cmd::Stop(StopArgs { instance }) if instance == "a"
        ));
    }

    #[test]
    fn plan_for_simulation_with_demo_and_trace() {
        let args = RunArgs {
            demo: Some("square".into()),
            trace: Some("run.trace".into()),
            duration: Some(2.5),
            instance: "plan-test".into(),
            config: None,
            port: None,
            record: Some("run.mcap".into()),
            demo_when_simulated: false,
        };
        // Only the built-in defaults: no $HEXAPOD_CONFIG or ./hexapod.toml in the test cwd.
        if std::env::var_os(rt_config::ENV_VAR).is_some() || Path::new("hexapod.toml").exists() {
            return;
        }
        let p = plan(&args).unwrap();
        let names: Vec<_> = p.specs.iter().map(|s| s.name.as_str()).collect();
        assert_eq!(names, ["servo-sim", "bus", "ik", "gait", "teleop", "web"]);
        assert_eq!(p.specs[4].args, ["proc", "teleop", "--demo", "square"]);
        assert_eq!(p.specs[5].args[..3], ["proc", "web", "--record"]);
        assert!(p.specs[5].args[3].ends_with("run.mcap"));
        assert_eq!(p.duration, Some(Duration::from_millis(2500)));
        let trace = p.config.bus.trace.clone().unwrap();
        assert!(trace.is_absolute() && trace.ends_with("run.trace"));
        assert_eq!(
            p.config.servo_sim.link_path,
            paths::runtime_dir().join("plan-test.servo-link")
        );
        assert_eq!(p.config_path, paths::runtime_dir().join("plan-test.toml"));
        // The effective configuration round-trips through its file form.
        let back =
            rt_config::Config::from_toml_str(&p.config.to_toml_string(), "effective").unwrap();
        assert_eq!(back, p.config);
    }

    #[test]
    fn plan_for_hardware_has_no_simulator() {
        if std::env::var_os(rt_config::ENV_VAR).is_some() || Path::new("hexapod.toml").exists() {
            return;
        }
        let args = RunArgs {
            port: Some("/dev/ttyAMA0".into()),
            ..RunArgs::default()
        };
        let p = plan(&args).unwrap();
        assert!(p.specs.iter().all(|s| s.name != SERVO_SIM_ENTRY));
        // The main job walks the demo only against simulated servos.
        let main = |port: Option<&str>| RunArgs {
            port: port.map(PathBuf::from),
            ..RunArgs::main_job()
        };
        let walks = |p: &RunPlan| p.specs.iter().any(|s| s.args.iter().any(|a| a == "--demo"));
        assert!(!walks(&plan(&main(Some("/dev/ttyAMA0"))).unwrap()));
        assert!(walks(&plan(&main(None)).unwrap()));
        assert_eq!(p.config.bus.port, Some(PathBuf::from("/dev/ttyAMA0")));
        assert_eq!(
            p.config.servo_sim.link_path,
            rt_config::Config::default().servo_sim.link_path
        );
    }

    #[test]
    fn plan_rejects_bad_values() {
        for d in [0.0, -1.0, f64::NAN, f64::INFINITY] {
            let args = RunArgs {
                duration: Some(d),
                ..RunArgs::default()
            };
            assert!(matches!(plan(&args), Err(RunError::Usage(_))), "{d}");
        }
        let args = RunArgs {
            instance: "no/slash".into(),
            ..RunArgs::default()
        };
        assert!(matches!(plan(&args), Err(RunError::Usage(_))));
        let args = RunArgs {
            config: Some("/nonexistent/hexapod.toml".into()),
            ..RunArgs::default()
        };
        assert!(matches!(plan(&args), Err(RunError::Config(_))));
    }

    #[test]
    fn a_running_process_that_reports_degraded_shows_degraded() {
        let mut r = report();
        let bus = &mut r.processes[0];
        assert_eq!(shown_state(bus), "running");
        bus.reported = Some("degraded".into());
        assert_eq!(shown_state(bus), "degraded");
        bus.state = "stopping".into();
        assert_eq!(shown_state(bus), "stopping");
    }

    #[test]
    fn a_process_three_beats_late_and_old_bus_figures_are_shown_stale() {
        assert!(!crate::control::is_stale(Some(250.0)));
        assert!(crate::control::is_stale(Some(301.0)));
        assert!(!crate::control::is_stale(None));
        let mut r = report();
        r.processes[0].stale = true;
        r.processes[0].heartbeat_age_ms = Some(450.0);
        let b = r.bus.as_mut().unwrap();
        b.stale = true;
        b.age_ms = Some(460.0);
        let t = status_table(&r);
        let bus_row = t.lines().nth(2).unwrap();
        assert!(
            bus_row.contains("stale") && !bus_row.contains("running"),
            "{bus_row}"
        );
        assert!(bus_row.contains("no heartbeat for 450 ms"), "{bus_row}");
        assert!(
            t.contains("bus: running (stale: no statistics for 460 ms)"),
            "{t}"
        );
        let json = serde_json::to_string(&r).unwrap();
        assert!(json.contains("\"stale\":true"), "{json}");
    }

    fn report() -> StatusReport {
        let row = |name: &str, state: &str, restarts| ProcessReport {
            name: name.into(),
            pid: Some(100),
            state: state.into(),
            restarts,
            uptime_s: Some(3.0),
            heartbeat_age_ms: Some(20.0),
            stale: false,
            heartbeat_hz: Some(10.0),
            reported: Some("ready".into()),
            rates: [("joint_targets".to_owned(), 100.0)].into(),
            errors: Some(0),
            last_exit: None,
            swap_pid: None,
            program: "/x/hexapod".into(),
            message: None,
        };
        StatusReport {
            instance: "main".into(),
            supervisor_pid: 1,
            phase: "up".into(),
            uptime_s: 12.0,
            processes: vec![row("bus", "running", 0), row("ik", "backoff", 2)],
            bus: Some(BusReport {
                state: "running".into(),
                cycles: 1000,
                cycle_ms: 9.42,
                cycle_mean_ms: 9.40,
                cycle_hz: Some(106.0),
                age_ms: Some(3.0),
                stale: false,
                latency_p50_ms: Some(12.3),
                latency_p99_ms: Some(15.1),
                faults: [("timeouts".to_owned(), 2), ("clamps".to_owned(), 0)].into(),
                servos_offline: vec![7],
                servos_tripped: vec![12, 13],
            }),
            motion: Some(MotionReport {
                gait: "tripod".into(),
                vx_mps: 0.06,
                vy_mps: 0.0,
                yaw_rate_radps: 0.0,
                x_m: 0.5,
                y_m: 0.0,
                yaw_rad: 0.0,
                age_ms: Some(5.0),
            }),
            joints: Some(crate::control::JointsReport {
                angles_deg: (0..6)
                    .map(|leg| {
                        (0..5)
                            .map(|j| (leg != 5).then_some(10.0 * j as f64 - 20.0))
                            .collect()
                    })
                    .collect(),
                read: 25,
                oldest_ms: Some(6.0),
                tracking: Some(crate::control::TrackingReport {
                    readings: 600,
                    window_s: 2.0,
                    p50_deg: 0.4,
                    p90_deg: 1.2,
                    max_deg: 3.5,
                    worst: (2, 3),
                }),
            }),
        }
    }

    #[test]
    fn status_line_shows_what_matters() {
        let l = status_line(&report());
        assert!(l.contains("up 1/2 (down: ik)"), "{l}");
        assert!(l.contains("tripod 0.060 m/s"), "{l}");
        assert!(l.contains("bus running 9.42 ms"), "{l}");
        assert!(l.contains("p50 12.3 ms p99 15.1 ms"), "{l}");
        assert!(l.contains("faults 2 (timeouts 2)"), "{l}");
        assert!(l.contains("restarts 2"), "{l}");
        let mut bare = report();
        bare.bus = None;
        bare.motion = None;
        let l = status_line(&bare);
        assert!(l.contains("gait -") && l.contains("bus -"), "{l}");
    }

    #[test]
    fn status_table_lists_every_process() {
        let t = status_table(&report());
        let lines: Vec<_> = t.lines().collect();
        assert!(lines[0].starts_with("instance main"));
        assert!(lines[2].starts_with("bus") && lines[2].contains("running"));
        assert!(lines[2].contains("joint_targets 100 Hz"));
        assert!(lines[3].starts_with("ik") && lines[3].contains("backoff"));
        assert!(t.contains("input-to-wire p50 12.3 ms p99 15.1 ms"));
        assert!(t.contains("motion: tripod"));
        assert!(
            t.contains("joints (measured, °; 25 of 30 read, oldest 6 ms):"),
            "{t}"
        );
        assert!(
            t.contains("p50 0.40° p90 1.20° max 3.50° (leg 2 joint 3)"),
            "{t}"
        );
        assert!(
            t.contains("  leg 1:  -20.0  -10.0   +0.0  +10.0  +20.0"),
            "{t}"
        );
        assert!(
            t.contains("  leg 6:      -      -      -      -      -"),
            "{t}"
        );
        assert!(t.contains("servos offline (probed"), "{t}");
        assert!(
            t.contains(
                "servos whose protection tripped (error 2, motor off until re-enabled): [12, 13]"
            ),
            "{t}"
        );
    }
}

//! Command-line front ends: `hexapod trace check FILE` and `hexapod proc bus`.

use std::path::PathBuf;
use std::process::ExitCode;

use clap::{Args, Subcommand};

use crate::rules::Rules;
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
    /// Minimum time after a sync frame before the next frame to a servo it lists, µs.
    #[arg(long, default_value_t = Rules::THESIS.sync_busy_us)]
    pub sync_busy_us: u32,
    /// Minimum time from the start of one sync write to the start of the next, µs.
    #[arg(long, default_value_t = Rules::THESIS.sync_write_period_us)]
    pub sync_write_period_us: u32,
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
        sync_busy_us: a.sync_busy_us,
        sync_write_period_us: a.sync_write_period_us,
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
    /// Record every frame to this trace file (default: `bus.trace` of the configuration).
    #[arg(long)]
    pub trace: Option<PathBuf>,
    /// Spin this long before each frame deadline after the absolute sleep, µs.
    #[arg(long, default_value_t = hexapod_node::clock::DEFAULT_SPIN_US)]
    pub spin_us: u64,
    /// The arguments every process takes.
    #[command(flatten)]
    pub node: hexapod_node::NodeArgs,
}

impl BusArgs {
    /// Runs the bus process; exit status 0 after a clean stop, 1 on failure (logged).
    pub fn run(self) -> ExitCode {
        hexapod_node::exit_status("bus", crate::shell::run(&self))
    }
}

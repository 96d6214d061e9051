//! What every process of the controller shares: its arguments, its start-up, its clock, its
//! loops and its signal handling, so that each process shell says only what is particular to
//! it (which samples it reads and writes, and which node core it drives).
//!
//! # A process shell
//!
//! ```text
//!   let mut p = Process::start(ProcessKind::Ik, &args.node)?;      start-up (below)
//!   let cfg = p.config().clone();
//!   let mut core = IkNode::new(&cfg.robot)?;                        the clock-free node core
//!   let feet = p.subscriber::<FootTargets>()?;
//!   let wake = p.listener(Topic::FootTargets)?;
//!   let mut out = p.publisher::<JointTargets>(true)?;
//!   p.run_on_event(&wake, || u64::MAX, |w, now, health| { ...core.on_feet(..)...; Flow::Continue })?;
//!   p.finish();
//! ```
//!
//! # Start-up ([`Process::start`])
//!
//! 1. arm the parent-death signal when a supervisor started the process
//!    ([`supervised::die_with_supervisor`]), so no process outlives a killed supervisor;
//! 2. resolve the configuration (`--config`, `$HEXAPOD_CONFIG`, `./hexapod.toml`, built-in);
//! 3. the instance (`--instance`, `$HEXAPOD_INSTANCE`, `main`);
//! 4. SIGINT/SIGTERM set the stop flag ([`signals`]);
//! 5. the real-time settings of `[rt.process.<name>]` through `Config::rt_for` (SCHED_FIFO,
//!    affinity, mlockall; a warning and normal scheduling where refused), on this thread or
//!    ([`RealTime::OwnThread`]) on the process's own real-time thread;
//! 6. the iceoryx2 node `hexapod/<instance>/<name>/<pid>` (iceoryx2's signal handling off:
//!    the stop flag is the one signal handling);
//! 7. the heartbeat publisher, beating `Starting`;
//! 8. the log forwarder ([`log`]): from here on the process's log lines at `info` and above
//!    also go to `hexapod/<instance>/log` (the web process shows them on Foxglove's `/log`).
//!
//! # Loops
//!
//! | loop | wakes | used by |
//! |---|---|---|
//! | [`Process::run_periodic`] | every period, drift-free | (periodic publishers) |
//! | [`Process::run_on_event`] | on a notification, or a deadline of the body's | gait (command or tick), ik (foot targets) |
//! | [`Process::run_until_stopped`] | the body's own bounded wait | teleop (socket poll), servo-sim (pty poll), bus (telemetry) |
//!
//! Every loop beats the heartbeat ([`Health`], kept by the body) every 100 ms, and returns on
//! a stop request or at the end of `--duration`.
//!
//! # One clock
//!
//! [`clock`] is CLOCK_MONOTONIC, the clock of every message stamp. Node cores never read it:
//! they are given `now`, or a [`clock::Clock`] (the replay passes virtual time).

pub mod args;
pub mod clock;
pub mod error;
pub mod log;
mod process;
pub mod signals;
pub mod supervised;

pub use args::NodeArgs;
pub use error::NodeError;
pub use process::{next_period, Flow, Health, Process, RealTime, Wake};

/// The exit status of `hexapod proc <name>`: success, or failure with the error and its
/// causes logged and printed to stderr.
pub fn exit_status(name: &str, result: Result<(), NodeError>) -> std::process::ExitCode {
    match result {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            let mut chain = e.to_string();
            let mut cause = std::error::Error::source(&e).and_then(std::error::Error::source);
            while let Some(c) = cause {
                chain.push_str(": ");
                chain.push_str(&c.to_string());
                cause = c.source();
            }
            tracing::error!(process = name, error = %chain, "process failed");
            eprintln!("hexapod proc {name}: {chain}");
            supervised::leave_exit_reason(&chain);
            std::process::ExitCode::FAILURE
        }
    }
}

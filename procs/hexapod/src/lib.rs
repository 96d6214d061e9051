//! `hexapod`: the one user-facing binary. Every process of the controller is a subcommand;
//! this crate only parses arguments, installs the tracing subscriber and dispatches.
//!
//! The command line lives in this library, and `src/main.rs` only calls [`main`], so that
//! another package can build the very same program as its own binary: the workspace tests
//! (`tests/`, binary `hexapod-under-test`) and benches launch the real process set that way,
//! through Cargo's `CARGO_BIN_EXE_<name>`, without a nested `cargo build`.

use std::process::ExitCode;

use clap::{Parser, Subcommand};
use hexapod_node::exit_status;

/// Real-time multi-process hexapod controller.
#[derive(Debug, Parser)]
#[command(name = "hexapod", version, about)]
struct Cli {
    #[command(subcommand)]
    command: Option<Command>,
}

#[derive(Debug, Subcommand)]
enum Command {
    /// Run the whole process set under the supervisor (without a subcommand: against
    /// simulated servos, walking the demo square).
    Run(hexapod_supervisor::RunArgs),
    /// Show the processes of a running supervisor: PID, state, restarts, rates.
    Status(hexapod_supervisor::StatusArgs),
    /// Replace one process of a running supervisor, make before break (e.g. `swap teleop`).
    Swap(hexapod_supervisor::SwapArgs),
    /// Stop a running supervisor and its processes in reverse start order.
    Stop(hexapod_supervisor::StopArgs),
    /// Show or check the configuration.
    #[command(subcommand)]
    Config(rt_config::cli::ConfigCommand),
    /// Check this machine for the robot: SCHED_FIFO, RLIMIT_MEMLOCK, PREEMPT_RT, isolcpus,
    /// the UART and its RS485 support, timer latency at the bus's priority. Exit status 1 on
    /// any FAIL.
    Doctor(rt_config::doctor::DoctorArgs),
    /// Simulate and plot the gait planner offline.
    #[command(subcommand)]
    Gait(hexapod_gait::cli::GaitCommand),
    /// Leg kinematics from the command line: inverse (foot target -> joint angles and servo
    /// counts) and forward (joint angles -> foot point), in the body frame S0.
    #[command(subcommand)]
    Kin(hexapod_ik::cli::KinCommand),
    /// The robot as a URDF, generated from the configuration (links, joints, limits and the
    /// geometry the IK uses).
    Urdf(hexapod_ik::cli::UrdfArgs),
    /// Run one process of the controller.
    #[command(subcommand)]
    Proc(ProcCommand),
    /// The PC remote: drive the robot from a terminal (mouse and keys) or from a script.
    Remote(hexapod_teleop::remote::RemoteArgs),
    /// Servo tools: set-up over a serial line (scan, info, get, set, set-id, set-baud, move,
    /// monitor, assign-ids, calibrate) and offline (step response, calibration spline).
    #[command(subcommand)]
    Servo(hexapod_servo_tools::cli::ServoCommand),
    /// Bus trace tools: check a recorded trace against the CRCs and timing rules; record one
    /// from a teleop input log in virtual time.
    #[command(subcommand)]
    Trace(hexapod_replay::cli::TraceCommand),
    /// The simulated robot with its body: `sim walk` measures how well it walks, in virtual
    /// time.
    #[command(subcommand)]
    Sim(hexapod_replay::sim_cli::SimCommand),
}

/// The processes of the controller, each run as its own OS process by the supervisor.
#[derive(Debug, Subcommand)]
enum ProcCommand {
    /// Simulated servos (servo-fw + plant model) behind a pseudo-terminal.
    ServoSim(hexapod_servo_sim::cli::SimArgs),
    /// The UART bus scheduler: joint targets -> servo frames, feedback and statistics.
    Bus(hexapod_bus::cli::BusArgs),
    /// Gait planner: teleop commands -> foot targets, at a fixed period.
    Gait(hexapod_gait::process::GaitArgs),
    /// Inverse kinematics: foot targets -> joint targets, on every new sample.
    Ik(hexapod_ik::process::IkArgs),
    /// Network input: the teleop TCP server (and the demo path source).
    Teleop(hexapod_teleop::process::TeleopArgs),
    /// The browser view and joystick, Foxglove telemetry and MCAP recording (an observer).
    Web(hexapod_web::process::WebArgs),
}

/// Every process's own start-time check of the configuration (issue 25): `hexapod config
/// check`, `config show` and `run` refuse what a process would refuse after the launch, by
/// running the very code the process runs at its start.
pub const PROCESS_CHECKS: &[rt_config::ProcessCheck] = &[
    hexapod_bus::shell::check_config,
    hexapod_ik::check_config,
    hexapod_gait::check_config,
    hexapod_web::process::check_config,
];

/// The `hexapod` program: parses the command line and runs the subcommand.
pub fn main() -> ExitCode {
    use tracing_subscriber::layer::{Layer as _, SubscriberExt as _};
    use tracing_subscriber::util::SubscriberInitExt as _;
    // stderr as filtered by RUST_LOG (default info); and, once a process of the set has started,
    // its lines at info and above to shared memory for the web view and recordings.
    let stderr = tracing_subscriber::fmt::layer()
        .with_writer(std::io::stderr)
        .with_filter(
            tracing_subscriber::EnvFilter::try_from_default_env()
                .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("info")),
        );
    tracing_subscriber::registry()
        .with(stderr)
        .with(hexapod_node::log::ShmLogLayer)
        .init();
    let cli = Cli::parse();
    match cli.command {
        None => {
            hexapod_supervisor::run_checked(hexapod_supervisor::RunArgs::main_job(), PROCESS_CHECKS)
        }
        Some(Command::Run(args)) => hexapod_supervisor::run_checked(args, PROCESS_CHECKS),
        Some(Command::Status(args)) => hexapod_supervisor::status(args),
        Some(Command::Swap(args)) => hexapod_supervisor::swap(args),
        Some(Command::Stop(args)) => hexapod_supervisor::stop(args),
        Some(Command::Config(cmd)) => rt_config::cli::run_with(cmd, PROCESS_CHECKS),
        Some(Command::Doctor(args)) => rt_config::doctor::run(args),
        Some(Command::Gait(cmd)) => hexapod_gait::cli::run(cmd),
        Some(Command::Kin(cmd)) => hexapod_ik::cli::run(cmd),
        Some(Command::Urdf(args)) => hexapod_ik::cli::run_urdf(args),
        Some(Command::Proc(ProcCommand::ServoSim(args))) => {
            hexapod_servo_sim::cli::run_servo_sim(args)
        }
        Some(Command::Servo(cmd)) => hexapod_servo_tools::cli::run(cmd),
        Some(Command::Proc(ProcCommand::Bus(args))) => args.run(),
        Some(Command::Trace(cmd)) => cmd.run(),
        Some(Command::Sim(cmd)) => sim(cmd),
        Some(Command::Proc(ProcCommand::Teleop(args))) => hexapod_teleop::cli::run_teleop(args),
        Some(Command::Proc(ProcCommand::Gait(args))) => {
            exit_status("gait", hexapod_gait::process::run(args))
        }
        Some(Command::Proc(ProcCommand::Ik(args))) => {
            exit_status("ik", hexapod_ik::process::run(args))
        }
        Some(Command::Proc(ProcCommand::Web(args))) => {
            exit_status("web", hexapod_web::process::run(args))
        }
        Some(Command::Remote(args)) => hexapod_teleop::cli::run_remote(args),
    }
}

/// `hexapod sim ...`; with `walk --out FILE`, every bus cycle of the walk also goes to the web
/// crate's offline MCAP recorder (the channels of `hexapod run --record`, in simulated time).
fn sim(cmd: hexapod_replay::sim_cli::SimCommand) -> ExitCode {
    use hexapod_replay::sim_cli::SimCommand;
    match cmd {
        SimCommand::Walk(a) if a.out.is_some() => walk_recorded(&a),
        other => other.run(),
    }
}

fn walk_recorded(a: &hexapod_replay::sim_cli::WalkArgs) -> ExitCode {
    use hexapod_replay::sim_cli::{print_report, run_walk};
    use hexapod_web::offline::{Cycle, OfflineRecording};
    let Some(out) = a.out.clone() else {
        return ExitCode::from(2);
    };
    let fail = |e: String| {
        eprintln!("hexapod sim walk: {e}");
        ExitCode::from(2)
    };
    let cfg = match rt_config::Config::resolve(a.config.as_deref()) {
        Ok((cfg, _)) => cfg,
        Err(e) => return fail(e.to_string()),
    };
    // Opened first, so that an unwritable path fails before the walk, not after it.
    let mut rec = match OfflineRecording::create(&cfg, &out) {
        Ok(r) => r,
        Err(e) => return fail(e.to_string()),
    };
    let mut imu = Vec::new();
    let report = run_walk(a, |s, run| {
        imu.clear();
        if let Some(body) = run.sim_mut().body_mut() {
            while let Some(reading) = body.pop_imu() {
                imu.push(reading.to_sample());
            }
        }
        let truth = s.truth.to_sample();
        let (feedback, bus) = (run.bus().feedback(s.t_us), run.bus().stats());
        rec.on_cycle(&Cycle {
            now_ns: s.t_us.saturating_mul(1000),
            command: run.teleop_command(),
            feet: run.foot_targets(),
            joints: run.joint_targets(),
            feedback: &feedback,
            bus: &bus,
            bus_input_time_ns: run.bus().input_time_ns(),
            truth: Some(&truth),
            imu: &imu,
        });
    });
    let finished = rec.finish();
    let report = match report {
        Ok(r) => r,
        Err(e) => {
            // A walk refused for its arguments leaves no file behind.
            let _ = std::fs::remove_file(&out);
            return fail(e);
        }
    };
    match finished {
        Ok(file) => eprintln!("hexapod sim walk: wrote {}", file.display()),
        Err(e) => return fail(e.to_string()),
    }
    print_report(a, &report)
}

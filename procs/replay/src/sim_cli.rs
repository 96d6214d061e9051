//! `hexapod sim walk`: the whole pipeline with the robot's body in virtual time
//! ([`crate::walk`]), its summary as text or JSON.

use std::path::PathBuf;
use std::process::ExitCode;

use clap::{Args, Subcommand};
use shm_types::Gait;

use crate::walk::{walk, WalkReport, WalkSample, WalkSpec};

/// `hexapod sim ...`: the simulated robot with its body.
#[derive(Debug, Clone, Subcommand)]
pub enum SimCommand {
    /// Walk the simulated robot in virtual time (gait, IK, bus, the 30 servos and the rigid
    /// body on the ground) and measure how well it walks: true against commanded velocity,
    /// heading drift, body height and tilt, foot slip, currents, falls. Starts standing and
    /// settled (or `--lying`); t = 0 is the first command. Exit status 0 when it ran, whatever
    /// the figures; 2 for a bad argument or configuration.
    Walk(WalkArgs),
}

/// Arguments of `hexapod sim walk`.
#[derive(Debug, Clone, Args)]
pub struct WalkArgs {
    /// Gait: tripod, ripple or wave.
    #[arg(long, default_value = "tripod")]
    pub gait: Gait,
    /// Forward speed, m/s.
    #[arg(long, default_value_t = 0.05, allow_negative_numbers = true)]
    pub vx: f64,
    /// Sideways speed (left), m/s.
    #[arg(long, default_value_t = 0.0, allow_negative_numbers = true)]
    pub vy: f64,
    /// Turn rate (counter-clockwise), rad/s.
    #[arg(long, default_value_t = 0.0, allow_negative_numbers = true)]
    pub yaw_rate: f64,
    /// Body height, m (default: the standing height).
    #[arg(long)]
    pub height: Option<f64>,
    /// Seconds to walk after the first command.
    #[arg(long, default_value_t = 10.0)]
    pub seconds: f64,
    /// A teleop input log (docs/replay.md) instead of the constant command; its times count
    /// from the first command.
    #[arg(long, value_name = "LOG")]
    pub input: Option<PathBuf>,
    /// Start lying on the belly with the motors off: the robot stands up first.
    #[arg(long)]
    pub lying: bool,
    /// Configuration file (default: the usual search order).
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Print the summary as JSON.
    #[arg(long)]
    pub json: bool,
    /// Also write the run as an MCAP file with the channels of a live recording (`hexapod run
    /// --record`), the truth included, timestamped in simulated time; replaced if it exists.
    #[arg(long, value_name = "FILE")]
    pub out: Option<PathBuf>,
}

impl WalkArgs {
    /// The walk these arguments describe (reads `--input`).
    ///
    /// # Errors
    /// A message naming the bad argument.
    pub fn spec(&self) -> Result<WalkSpec, String> {
        let input = match &self.input {
            Some(p) => Some(
                std::fs::read_to_string(p)
                    .map_err(|e| format!("--input: cannot read {}: {e}", p.display()))?,
            ),
            None => None,
        };
        Ok(WalkSpec {
            gait: self.gait,
            vx: self.vx,
            vy: self.vy,
            yaw_rate: self.yaw_rate,
            height: self.height,
            seconds: self.seconds,
            lying: self.lying,
            input,
        })
    }
}

/// Runs `hexapod sim walk` with `on_sample` seeing every bus cycle (`--out` of the binary).
///
/// # Errors
/// A message naming the bad argument or the configuration's fault.
pub fn run_walk(
    a: &WalkArgs,
    on_sample: impl FnMut(&WalkSample<'_>, &mut crate::pipeline::Run<'_>),
) -> Result<WalkReport, String> {
    let (cfg, _) = rt_config::Config::resolve(a.config.as_deref()).map_err(|e| e.to_string())?;
    let spec = a.spec()?;
    walk(&cfg, &spec, on_sample).map_err(|e| e.to_string())
}

/// The summary as text.
pub fn report_text(r: &WalkReport) -> String {
    use std::fmt::Write as _;
    let mut s = String::new();
    let _ = writeln!(
        s,
        "{} walk, {:.1} s: commanded vx {:+.4} vy {:+.4} m/s yaw {:+.3} rad/s; true vx {:+.4} vy {:+.4} m/s yaw {:+.3} rad/s (speed error {:.1} %)",
        r.gait,
        r.seconds,
        r.commanded[0],
        r.commanded[1],
        r.commanded[2],
        r.true_velocity[0],
        r.true_velocity[1],
        r.true_velocity[2],
        r.speed_error_pct
    );
    let _ = writeln!(
        s,
        "walked {:.3} m, heading drift {:.2}°/m; height {:.4} m (start {:.4}); roll RMS {:.2}° max {:.2}°; pitch RMS {:.2}° max {:.2}°",
        r.distance_m,
        r.heading_drift_deg_per_m,
        r.height_m.mean,
        r.start_height_m,
        r.roll_deg.rms,
        r.roll_deg.max_abs,
        r.pitch_deg.rms,
        r.pitch_deg.max_abs
    );
    let _ = writeln!(
        s,
        "slip per stance mean {:.2} mm max {:.2} mm (path slid {:.2} mm, max {:.2}; {} stances); peak current {:.2} A (standing {:.2} A); protection trips {}",
        r.slip_per_step_mm[0],
        r.slip_per_step_mm[1],
        r.slip_path_per_step_mm[0],
        r.slip_path_per_step_mm[1],
        r.stances,
        r.peak_current_max_a,
        r.standing_current_max_a,
        r.protection_trips
    );
    let _ = writeln!(
        s,
        "fell: {}{}; simulation: {}; {:.1}x real time, {:.0} us CPU per simulated ms",
        if r.fell { "yes" } else { "no" },
        r.fall_reason
            .as_deref()
            .map(|w| format!(" ({w})"))
            .unwrap_or_default(),
        r.divergence.as_deref().unwrap_or("sound"),
        r.real_time_factor,
        r.cpu_us_per_sim_ms
    );
    s
}

/// Prints a finished walk's summary (`--json` or text).
pub fn print_report(a: &WalkArgs, r: &WalkReport) -> ExitCode {
    if a.json {
        match serde_json::to_string_pretty(r) {
            Ok(j) => println!("{j}"),
            Err(e) => {
                eprintln!("hexapod sim walk: {e}");
                return ExitCode::from(2);
            }
        }
    } else {
        print!("{}", report_text(r));
    }
    ExitCode::SUCCESS
}

impl SimCommand {
    /// Runs the command without recording (`--out` is the binary's: it needs the web crate's
    /// recorder, see `procs/hexapod`).
    pub fn run(self) -> ExitCode {
        match self {
            SimCommand::Walk(a) => match run_walk(&a, |_, _| {}) {
                Ok(r) => print_report(&a, &r),
                Err(e) => {
                    eprintln!("hexapod sim walk: {e}");
                    ExitCode::from(2)
                }
            },
        }
    }
}

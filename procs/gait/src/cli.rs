//! `hexapod gait ...`: run the planner offline and write its foot targets as CSV or a plot.
//!
//! ```text
//! hexapod gait sim  --gait tripod --vx 0.05 --vy 0 --yaw-rate 0 --seconds 10 --csv FILE [--config FILE]
//! hexapod gait sim  --gait tripod --vx 0.04 --switch 4:ripple,9:wave,15:tripod --seconds 20 --csv FILE
//! hexapod gait plot --gait tripod --vx 0.05 --seconds 4 --png FILE [--leg N] [--config FILE]
//! ```
//!
//! The simulation steps the planner at the configured period `T_s` (or `--dt`) under a
//! constant command, starting from standing on the configured default feet. `--switch
//! T:GAIT[,T:GAIT...]` asks for another gait from time T s on (while walking the planner
//! switches without stopping; see the crate docs); the CSV's `gait` column is the gait in use.

use std::fmt;
use std::fs::File;
use std::io::{self, BufWriter, Write};
use std::path::{Path, PathBuf};
use std::process::ExitCode;

use clap::{Args, Subcommand};

use crate::{Gait, GaitOutput, GaitParams, GaitPlanner, MotionCommand, LEGS};

/// Gait planner tools.
#[derive(Debug, Subcommand)]
pub enum GaitCommand {
    /// Simulate the planner under a constant command and write every step as CSV:
    /// `t,leg,x,y,z,stance,body_x,body_y,body_yaw,gait` (feet in S0, body pose by odometry,
    /// the gait in use).
    Sim {
        /// What to simulate.
        #[command(flatten)]
        spec: SimSpec,
        /// Output file (`-` for standard output).
        #[arg(long, value_name = "FILE", default_value = "-")]
        csv: PathBuf,
    },
    /// Simulate as `sim` and draw the foot paths: x–z of one leg (thesis fig. 6.8), the
    /// footprints seen from above, and z over time of every leg (fig. 6.11).
    Plot {
        /// What to simulate.
        #[command(flatten)]
        spec: SimSpec,
        /// Output PNG file.
        #[arg(long, value_name = "FILE")]
        png: PathBuf,
        /// Leg (1..6) whose x–z path is drawn.
        #[arg(long, default_value_t = 1, value_parser = clap::value_parser!(u8).range(1..=6))]
        leg: u8,
    },
}

/// The simulated command and set-up.
#[derive(Debug, Clone, Args)]
pub struct SimSpec {
    /// Gait: tripod, ripple or wave.
    #[arg(long, default_value = "tripod")]
    pub gait: Gait,
    /// Forward speed, m/s.
    #[arg(long, default_value_t = 0.05, allow_negative_numbers = true)]
    pub vx: f64,
    /// Leftward speed, m/s.
    #[arg(long, default_value_t = 0.0, allow_negative_numbers = true)]
    pub vy: f64,
    /// Yaw rate, rad/s (counter-clockwise seen from above).
    #[arg(long, default_value_t = 0.0, allow_negative_numbers = true)]
    pub yaw_rate: f64,
    /// Body height, m (default: the configured standing height).
    #[arg(long)]
    pub height: Option<f64>,
    /// Body yaw, rad.
    #[arg(long, default_value_t = 0.0, allow_negative_numbers = true)]
    pub yaw: f64,
    /// Body pitch, rad.
    #[arg(long, default_value_t = 0.0, allow_negative_numbers = true)]
    pub pitch: f64,
    /// Body roll, rad.
    #[arg(long, default_value_t = 0.0, allow_negative_numbers = true)]
    pub roll: f64,
    /// Gait switches: from time T s on, ask for GAIT (`T:GAIT[,T:GAIT...]`, times rising).
    #[arg(long, value_name = "T:GAIT", value_delimiter = ',', value_parser = parse_switch)]
    pub switch: Vec<SwitchAt>,
    /// Simulated time, s.
    #[arg(long, default_value_t = 10.0)]
    pub seconds: f64,
    /// Time step, s (default: the configured gait period T_s).
    #[arg(long)]
    pub dt: Option<f64>,
    /// Configuration file (else $HEXAPOD_CONFIG, ./hexapod.toml, the built-in defaults).
    #[arg(long, value_name = "FILE")]
    pub config: Option<PathBuf>,
}

/// A scripted gait switch of `hexapod gait sim --switch`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SwitchAt {
    /// From this time on, s.
    pub t: f64,
    /// The gait asked for.
    pub gait: Gait,
}

/// Parses `T:GAIT` (`4.5:wave`).
fn parse_switch(s: &str) -> Result<SwitchAt, String> {
    let (t, g) = s
        .split_once(':')
        .ok_or_else(|| format!("`{s}`: expected T:GAIT, e.g. 4.5:wave"))?;
    let t: f64 = t
        .trim()
        .parse()
        .map_err(|_| format!("`{s}`: the time must be a number of seconds"))?;
    if !(t.is_finite() && t >= 0.0) {
        return Err(format!("`{s}`: the time must be finite and not negative"));
    }
    let gait = g
        .trim()
        .parse::<Gait>()
        .map_err(|e| format!("`{s}`: {e}"))?;
    Ok(SwitchAt { t, gait })
}

/// Why a gait tool failed.
#[derive(Debug)]
#[non_exhaustive]
pub enum CliError {
    /// The configuration could not be loaded.
    Config(rt_config::ConfigError),
    /// The planner refused the configured parameters or geometry.
    Gait(crate::GaitError),
    /// A simulation argument is unusable.
    Arg(&'static str),
    /// Writing the output failed.
    Io(PathBuf, io::Error),
    /// Drawing the plot failed.
    Plot(PathBuf, String),
}

impl fmt::Display for CliError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            CliError::Config(e) => write!(f, "{e}"),
            CliError::Gait(e) => write!(f, "{e}"),
            CliError::Arg(m) => f.write_str(m),
            CliError::Io(p, e) => write!(f, "{}: {e}", p.display()),
            CliError::Plot(p, e) => write!(f, "{}: {e}", p.display()),
        }
    }
}

impl std::error::Error for CliError {}

/// Runs a gait subcommand; errors are printed to standard error.
pub fn run(cmd: GaitCommand) -> ExitCode {
    let result = match cmd {
        GaitCommand::Sim { spec, csv } => simulate(&spec).and_then(|sim| write_csv(&sim, &csv)),
        GaitCommand::Plot { spec, png, leg } => {
            simulate(&spec).and_then(|sim| plot(&sim, &png, usize::from(leg - 1)))
        }
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("hexapod gait: {e}");
            ExitCode::FAILURE
        }
    }
}

/// A finished simulation: the planner's output at every step.
#[derive(Debug, Clone)]
pub struct Simulation {
    /// Gait simulated.
    pub gait: Gait,
    /// The command held throughout (its gait is the starting one).
    pub command: MotionCommand,
    /// The scripted gait switches.
    pub switches: Vec<SwitchAt>,
    /// Time step, s.
    pub dt: f64,
    /// Step end times, s, and outputs.
    pub steps: Vec<(f64, GaitOutput)>,
    /// Default foot points in S0, m.
    pub default_feet: [nalgebra::Vector3<f64>; LEGS],
}

/// Runs the planner as `spec` says.
///
/// # Errors
/// Configuration, parameters or arguments that cannot be used.
pub fn simulate(spec: &SimSpec) -> Result<Simulation, CliError> {
    let (cfg, _) = rt_config::Config::resolve(spec.config.as_deref()).map_err(CliError::Config)?;
    let params = GaitParams::from_config(&cfg.gait);
    let feet = crate::config::default_feet(&cfg.robot);
    let mut planner = GaitPlanner::new(params, feet).map_err(CliError::Gait)?;
    let dt = spec.dt.unwrap_or(cfg.gait.period_s);
    if !(dt.is_finite() && dt > 0.0 && dt <= crate::MAX_DT) {
        return Err(CliError::Arg("--dt must be a number in (0, 0.05] seconds"));
    }
    if !(spec.seconds.is_finite() && spec.seconds >= 0.0 && spec.seconds <= 3600.0) {
        return Err(CliError::Arg("--seconds must be a number in [0, 3600]"));
    }
    let command = MotionCommand {
        vx: spec.vx,
        vy: spec.vy,
        yaw_rate: spec.yaw_rate,
        height: spec.height.unwrap_or(cfg.robot.standing_height_m),
        yaw: spec.yaw,
        pitch: spec.pitch,
        roll: spec.roll,
        gait: spec.gait,
    };
    command.validate().map_err(|_| {
        CliError::Arg("the command must be finite numbers with a positive --height")
    })?;
    if spec.switch.windows(2).any(|w| w[1].t < w[0].t) {
        return Err(CliError::Arg("--switch times must not decrease"));
    }
    // `seconds / dt` is bounded by the checks above (at most 3600 / tiny, but finite).
    let n = (spec.seconds / dt).round() as usize;
    let mut steps = Vec::with_capacity(n);
    let mut cmd = command;
    for k in 1..=n {
        let t = k as f64 * dt;
        // The step from t − dt to t runs under the switches asked for by its start.
        if let Some(s) = spec.switch.iter().rev().find(|s| s.t <= t - dt + 1e-9) {
            cmd.gait = s.gait;
        }
        steps.push((t, planner.step(&cmd, dt)));
    }
    Ok(Simulation {
        gait: spec.gait,
        command,
        switches: spec.switch.clone(),
        dt,
        steps,
        default_feet: feet,
    })
}

/// Writes the CSV of `sim` to `path` (`-` is standard output).
///
/// # Errors
/// When the file cannot be written.
pub fn write_csv(sim: &Simulation, path: &Path) -> Result<(), CliError> {
    let io_err = |e| CliError::Io(path.to_owned(), e);
    if path == Path::new("-") {
        let stdout = io::stdout();
        write_rows(sim, &mut BufWriter::new(stdout.lock())).map_err(io_err)
    } else {
        let file = File::create(path).map_err(io_err)?;
        write_rows(sim, &mut BufWriter::new(file)).map_err(io_err)
    }
}

/// Writes the CSV header and one row per step and leg.
///
/// # Errors
/// Whatever the writer returns.
pub fn write_rows(sim: &Simulation, w: &mut impl Write) -> io::Result<()> {
    writeln!(w, "t,leg,x,y,z,stance,body_x,body_y,body_yaw,gait")?;
    for (t, o) in &sim.steps {
        for (i, f) in o.feet.iter().enumerate() {
            writeln!(
                w,
                "{t:.4},{},{:.6},{:.6},{:.6},{},{:.6},{:.6},{:.6},{}",
                i + 1,
                f.x,
                f.y,
                f.z,
                u8::from(o.stance[i]),
                o.odometry.x,
                o.odometry.y,
                o.odometry.yaw,
                o.gait
            )?;
        }
    }
    w.flush()
}

/// Draws `sim` as a PNG at `path`; `leg` (0..6) is the leg of the x–z panel.
///
/// # Errors
/// When drawing or writing fails.
pub fn plot(sim: &Simulation, path: &Path, leg: usize) -> Result<(), CliError> {
    crate::plot::draw(sim, path, leg).map_err(|e| CliError::Plot(path.to_owned(), e))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn spec(gait: Gait, seconds: f64) -> SimSpec {
        SimSpec {
            gait,
            vx: 0.05,
            vy: 0.0,
            yaw_rate: 0.1,
            height: None,
            yaw: 0.0,
            pitch: 0.0,
            roll: 0.0,
            switch: Vec::new(),
            seconds,
            dt: None,
            config: None,
        }
    }

    #[test]
    fn csv_has_one_row_per_step_and_leg() {
        let sim = simulate(&spec(Gait::Tripod, 2.0)).unwrap();
        assert_eq!(sim.steps.len(), 200);
        let mut buf = Vec::new();
        write_rows(&sim, &mut buf).unwrap();
        let text = String::from_utf8(buf).unwrap();
        let mut lines = text.lines();
        assert_eq!(
            lines.next(),
            Some("t,leg,x,y,z,stance,body_x,body_y,body_yaw,gait")
        );
        let rows: Vec<Vec<f64>> = lines
            .map(|l| {
                let (nums, gait) = l.rsplit_once(',').unwrap();
                assert_eq!(gait, "tripod");
                nums.split(',').map(|f| f.parse::<f64>().unwrap()).collect()
            })
            .collect();
        assert_eq!(rows.len(), 200 * LEGS);
        assert!(rows.iter().all(|r| r.len() == 9));
        assert_eq!(rows[0][0], 0.01);
        assert_eq!(rows[5][1], 6.0);
        // The body moved forward by odometry, and some foot was in the air.
        assert!(rows.last().unwrap()[6] > 0.02);
        assert!(rows.iter().any(|r| r[5] == 0.0));
    }

    #[test]
    fn bad_arguments_are_errors() {
        let mut s = spec(Gait::Tripod, 1.0);
        s.dt = Some(0.0);
        assert!(matches!(simulate(&s), Err(CliError::Arg(_))));
        let mut s = spec(Gait::Tripod, f64::NAN);
        assert!(matches!(simulate(&s), Err(CliError::Arg(_))));
        s.seconds = 1.0;
        s.height = Some(-0.1);
        assert!(matches!(simulate(&s), Err(CliError::Arg(_))));
        s.height = None;
        s.config = Some(PathBuf::from("/nonexistent/hexapod.toml"));
        assert!(matches!(simulate(&s), Err(CliError::Config(_))));
    }

    #[test]
    fn plot_writes_a_png() {
        let sim = simulate(&spec(Gait::Ripple, 3.0)).unwrap();
        let dir = std::env::temp_dir().join(format!("hexapod-gait-plot-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("gait.png");
        plot(&sim, &path, 0).unwrap();
        let bytes = std::fs::read(&path).unwrap();
        assert!(bytes.starts_with(b"\x89PNG\r\n\x1a\n"));
        assert!(bytes.len() > 10_000);
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn scripted_switches_change_gait_while_walking() {
        let mut s = spec(Gait::Tripod, 14.0);
        s.vx = 0.03;
        s.switch = vec![
            parse_switch("4:ripple").unwrap(),
            parse_switch("9:wave").unwrap(),
        ];
        let sim = simulate(&s).unwrap();
        assert!(sim.steps[100..].iter().all(|(_, o)| o.walking));
        assert_eq!(sim.steps.last().unwrap().1.gait, Gait::Wave);
        assert!(sim.steps.iter().any(|(_, o)| o.gait == Gait::Ripple));
        let mut csv = Vec::new();
        write_rows(&sim, &mut csv).unwrap();
        let text = String::from_utf8(csv).unwrap();
        assert!(text.starts_with("t,leg,x,y,z,stance,body_x,body_y,body_yaw,gait\n"));
        assert!(text.lines().last().unwrap().ends_with(",wave"));
        assert!(parse_switch("x:wave").is_err());
        assert!(parse_switch("3:gallop").is_err());
        assert!(parse_switch("-1:wave").is_err());
        s.switch.reverse();
        assert!(simulate(&s).is_err());
    }
}

//! Command-line entry points: `hexapod proc servo-sim` and `hexapod servo step|spline`.
//!
//! The binary parses [`SimArgs`] / [`ServoCommand`] with clap and calls [`run_servo_sim`] /
//! [`run_servo`]; everything else happens here.
//!
//! # `hexapod proc servo-sim`
//!
//! Settings come from, in rising precedence: the project configuration (rt-config, resolved
//! as every process does: `--config FILE`, `$HEXAPOD_CONFIG`, `./hexapod.toml`, built-in
//! defaults; keys `servo_sim.*` and `bus.baud`), the plant file (`--plant FILE`, a
//! [`PlantFile`]: motor parameters, loads, per-servo overrides), and the flags `--link`,
//! `--servos`, `--baud`, `--seed`. Faults (`[servo_sim.faults]`, [`crate::faults`]) can be
//! added with `--fault-seed`, `--byte-error-rate`, `--drop-rate`, `--noise-bursts R:L`,
//! `--servo-down ID@AT+FOR`, `--brownout AT`, `--stuck AT+FOR`; what was injected is printed
//! with the per-servo counters.
//!
//! It is a process of the set like the others (`hexapod-node`: start-up, real-time set-up of
//! `[rt.process.servo-sim]`, heartbeat, signals). It stops cleanly on SIGINT or SIGTERM (the
//! link is removed) and prints the per-servo counters to stderr then; SIGUSR1 prints them
//! while it runs (`kill -USR1 <pid>`).

use std::path::PathBuf;
use std::process::ExitCode;

use hexapod_node::signals::{self, SignalFlag};
use hexapod_node::{Flow, NodeError, Process};
use shm_types::{Imu, ProcessKind, ProcessState, SimTruth};

use servo_fw::calibration::{Calibration, CalibrationError, CalibrationPoint};
use servo_fw::spline::{CubicSpline, SplineError};
use servo_fw::{PidGains, ProfileKind};

use crate::config::{ConfigError, PlantFile, SimConfig};
use crate::plant::{LoadTorque, MotorParams};
use crate::shell::{self, ShellOptions};
use crate::step::{simulate_step, StepResponse, StepSpec};

/// `hexapod proc servo-sim`: simulated servos behind a pseudo-terminal.
#[derive(Debug, Clone, clap::Args)]
pub struct SimArgs {
    /// Symbolic link to make to the pty's slave (default: `servo_sim.link_path`).
    #[arg(long)]
    pub link: Option<PathBuf>,
    /// Number of servos (default: `servo_sim.servo_count`).
    #[arg(long)]
    pub servos: Option<usize>,
    /// Baud rate stored in the servos and set on the pty (default: `bus.baud`).
    #[arg(long)]
    pub baud: Option<u32>,
    /// Seed of the servo-to-servo variation (default: `servo_sim.seed`).
    #[arg(long)]
    pub seed: Option<u64>,
    /// Plant model file: `[motor]`, `[load]`, `[[servo]]` overrides (see the crate docs).
    #[arg(long)]
    pub plant: Option<PathBuf>,
    /// Error of each servo's factory calibration points, ±degrees, drawn from the seed
    /// (default 0: calibrated exactly); `hexapod servo calibrate` corrects it.
    #[arg(long)]
    pub calibration_error_deg: Option<f64>,
    /// Fault injection (over `[servo_sim.faults]`, see docs/RELIABILITY.md): seed of the
    /// fault draws.
    #[arg(long)]
    pub fault_seed: Option<u64>,
    /// Probability that a byte on the wire gets one bit flipped (0..=1).
    #[arg(long)]
    pub byte_error_rate: Option<f64>,
    /// Probability that a byte on the wire is lost (0..=1).
    #[arg(long)]
    pub drop_rate: Option<f64>,
    /// Noise bursts `RATE_PER_S:LENGTH_US`, e.g. `0.5:300`.
    #[arg(long, value_name = "RATE_PER_S:LENGTH_US")]
    pub noise_bursts: Option<String>,
    /// A servo that dies and powers up again: `ID@AT_S+FOR_S`, e.g. `7@2.0+1.0` (repeatable).
    #[arg(long, value_name = "ID@AT_S+FOR_S")]
    pub servo_down: Vec<String>,
    /// A brown-out at `AT_S` seconds: every servo back to its power-up state (repeatable).
    #[arg(long, value_name = "AT_S")]
    pub brownout: Vec<f64>,
    /// A stuck line `AT_S+FOR_S`: nothing gets through (repeatable).
    #[arg(long, value_name = "AT_S+FOR_S")]
    pub stuck: Vec<String>,
    /// The arguments every process takes.
    #[command(flatten)]
    pub node: hexapod_node::NodeArgs,
}

/// `hexapod servo ...`: offline tools for one servo.
#[derive(Debug, Clone, clap::Subcommand)]
pub enum ServoCommand {
    /// Simulate a step response with the firmware's PID (like thesis fig. 2.7).
    Step(StepArgs),
    /// Evaluate the calibration spline through seven points (thesis 2.4.4).
    Spline(SplineArgs),
}

/// `hexapod servo step`.
#[derive(Debug, Clone, clap::Args)]
pub struct StepArgs {
    /// Proportional gain(s), comma separated: one curve each (K_P in V/V, servo-fw units).
    /// Default: the robot's `[bus.gains]` (what the bus writes to every servo).
    #[arg(long, value_delimiter = ',')]
    pub kp: Vec<f32>,
    /// Integral gain, 1/s (default: `[bus.gains] ki`).
    #[arg(long)]
    pub ki: Option<f32>,
    /// Derivative gain, s (default: `[bus.gains] kd`).
    #[arg(long)]
    pub kd: Option<f32>,
    /// Velocity feed-forward K_V, V·s/rad (register 24; default: `[bus.gains] kv`).
    #[arg(long)]
    pub kv: Option<f32>,
    /// Friction feed-forward K_F, V (register 25; default: `[bus.gains] kf`).
    #[arg(long)]
    pub kf: Option<f32>,
    /// Acceleration feed-forward K_A, V·s²/rad (register 26; default: `[bus.gains] ka`).
    #[arg(long)]
    pub ka: Option<f32>,
    /// Set-point speed limit, rad/s (register 27; 0 = none; default:
    /// `[bus.gains] speed_limit_radps`).
    #[arg(long)]
    pub speed_limit: Option<f32>,
    /// Set-point acceleration limit, rad/s² (register 28; 0 = none; default:
    /// `[bus.gains] accel_limit_radps2`).
    #[arg(long)]
    pub accel_limit: Option<f32>,
    /// Start from the thesis's gains instead of the configuration's: K_P 4, K_I 0.0001,
    /// K_D 0.01, no feed-forward, no set-point limits (the firmware's power-up values; thesis
    /// fig. 2.7 is `--thesis --kp 2.5,4,5.1,6`). Flags given still win.
    #[arg(long)]
    pub thesis: bool,
    /// Configuration file whose `[bus.gains]` are the defaults (default: the usual search
    /// order).
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Start angle, degrees (45..315).
    #[arg(long, default_value_t = 135.0)]
    pub from_deg: f64,
    /// Target angle, degrees (45..315).
    #[arg(long, default_value_t = 225.0)]
    pub to_deg: f64,
    /// Record length after the step, s.
    #[arg(long, default_value_t = 1.0)]
    pub seconds: f64,
    /// Motion profile (register 6): 0 linear, 1 quadratic, 2 cubic.
    #[arg(long, default_value_t = 0, value_parser = clap::value_parser!(u8).range(0..=2))]
    pub profile: u8,
    /// Period at which the host rewrites the target, ms (the bus's 10 ms); 0 writes it once
    /// and the firmware moves in its 200 ms maximum move time.
    #[arg(long, default_value_t = 10.0)]
    pub period_ms: f64,
    /// Current limit (register 10), A.
    #[arg(long, default_value_t = 2.5)]
    pub current_limit: f32,
    /// Control steps per current sample (register 12).
    #[arg(long, default_value_t = 1, value_parser = clap::value_parser!(u8).range(1..))]
    pub measurement_ratio: u8,
    /// Constant load torque on the output, N·m.
    #[arg(long, default_value_t = 0.0)]
    pub load_nm: f64,
    /// Output CSV: kp, t_s, target_deg, set_point_deg, position_deg, current_a, voltage_v.
    #[arg(long)]
    pub csv: PathBuf,
    /// Output PNG plot (position and current).
    #[arg(long)]
    pub png: Option<PathBuf>,
}

/// `hexapod servo spline`.
#[derive(Debug, Clone, clap::Args)]
pub struct SplineArgs {
    /// Seven points `angle_rad:adc`, comma separated, e.g. `0.785:1535,1.571:2262,...`.
    #[arg(long, value_delimiter = ',', required = true)]
    pub points: Vec<String>,
    /// Angles (rad) to evaluate the spline at, comma separated.
    #[arg(long, value_delimiter = ',', allow_negative_numbers = true)]
    pub eval: Vec<f64>,
}

/// The simulator's configuration for these arguments over the project configuration (see
/// the module docs for precedence).
///
/// # Errors
/// The configuration errors, as text naming the file or key.
pub fn sim_config(
    project: &rt_config::Config,
    args: &SimArgs,
) -> Result<(SimConfig, PathBuf, u32), String> {
    let ss = &project.servo_sim;
    let mut cfg = SimConfig::from_project(project);
    if !ss.pace_bytes {
        tracing::warn!(
            "servo_sim.pace_bytes = false is ignored: the simulated line is always paced"
        );
    }
    if let Some(path) = &args.plant {
        PlantFile::from_file(path)
            .map_err(|e| e.to_string())?
            .apply_to(&mut cfg);
    }
    if let Some(n) = args.servos {
        cfg.servos = n;
    }
    if let Some(b) = args.baud {
        cfg.baud = b;
    }
    if let Some(s) = args.seed {
        cfg.seed = s;
    }
    if let Some(e) = args.calibration_error_deg {
        cfg.calibration_error_deg = e;
    }
    apply_fault_args(&mut cfg.faults, args)?;
    cfg.validate().map_err(|e: ConfigError| e.to_string())?;
    let link = args.link.clone().unwrap_or_else(|| ss.link_path.clone());
    let baud = cfg.baud;
    Ok((cfg, link, baud))
}

fn parse_f64(what: &str, text: &str) -> Result<f64, String> {
    text.trim()
        .parse::<f64>()
        .map_err(|e| format!("{what}: `{text}` is not a number ({e})"))
}

/// `A+B` as two numbers.
fn parse_window(flag: &str, text: &str) -> Result<(f64, f64), String> {
    let (a, b) = text
        .split_once('+')
        .ok_or_else(|| format!("--{flag} `{text}`: expected AT_S+FOR_S, e.g. 2.0+0.5"))?;
    Ok((
        parse_f64(&format!("--{flag} AT_S"), a)?,
        parse_f64(&format!("--{flag} FOR_S"), b)?,
    ))
}

/// The fault flags over the configured faults (validated with the rest afterwards).
///
/// # Errors
/// A flag that does not parse, as text naming it.
pub fn apply_fault_args(f: &mut rt_config::SimFaults, args: &SimArgs) -> Result<(), String> {
    use rt_config::faults::{Brownout, ServoDown, Stuck};
    if let Some(s) = args.fault_seed {
        f.seed = s;
    }
    if let Some(r) = args.byte_error_rate {
        f.byte_error_rate = r;
    }
    if let Some(r) = args.drop_rate {
        f.drop_rate = r;
    }
    if let Some(text) = &args.noise_bursts {
        let (rate, len) = text.split_once(':').ok_or_else(|| {
            format!("--noise-bursts `{text}`: expected RATE_PER_S:LENGTH_US, e.g. 0.5:300")
        })?;
        f.burst_rate_per_s = parse_f64("--noise-bursts RATE_PER_S", rate)?;
        f.burst_length_us = len.trim().parse().map_err(|e| {
            format!("--noise-bursts LENGTH_US: `{len}` is not a whole number of us ({e})")
        })?;
    }
    for text in &args.servo_down {
        let (id, window) = text
            .split_once('@')
            .ok_or_else(|| format!("--servo-down `{text}`: expected ID@AT_S+FOR_S, e.g. 7@2+1"))?;
        let id = id
            .trim()
            .parse::<u8>()
            .map_err(|e| format!("--servo-down ID: `{id}` is not a servo ID ({e})"))?;
        let (at_s, for_s) = parse_window("servo-down", window)?;
        f.servo_down.push(ServoDown { id, at_s, for_s });
    }
    for &at_s in &args.brownout {
        f.brownout.push(Brownout { at_s });
    }
    for text in &args.stuck {
        let (at_s, for_s) = parse_window("stuck", text)?;
        f.stuck.push(Stuck { at_s, for_s });
    }
    Ok(())
}

/// Longest the line is served between two publications of the truth and the IMU.
const PUBLISH_EVERY: std::time::Duration = std::time::Duration::from_millis(5);
/// Period of the published ground truth, µs of simulated time (100 Hz).
const TRUTH_PERIOD_US: u64 = 10_000;

/// Runs `hexapod proc servo-sim` until SIGINT or SIGTERM (or `--duration`): the simulated
/// servos on their pty, a heartbeat for the supervisor, the per-servo table on SIGUSR1 and at
/// the end.
pub fn run_servo_sim(args: SimArgs) -> ExitCode {
    hexapod_node::exit_status("servo-sim", serve(&args))
}

fn serve(args: &SimArgs) -> Result<(), NodeError> {
    let mut p = Process::start(ProcessKind::ServoSim, &args.node)?;
    let (sim, link, baud) =
        sim_config(p.config(), args).map_err(|e| NodeError::setup("servo simulator", e))?;
    let dump = SignalFlag::on(signals::SIGUSR1).map_err(NodeError::Signals)?;
    let opts = ShellOptions { link, baud, sim };
    let mut shell =
        shell::Shell::open(&opts).map_err(|e| NodeError::setup("servo simulator", e))?;
    tracing::info!(
        link = %opts.link.display(),
        slave = %shell.pty().slave_path().display(),
        servos = opts.sim.servos,
        baud,
        "servo-sim ready"
    );
    // The body's ground truth (simulation only: observers read it, no controller does) and
    // its simulated IMU, published between polls of the line.
    let mut truth_tx = p.publisher::<SimTruth>(false)?;
    let mut imu_tx = p.publisher::<Imu>(false)?;
    let mut next_truth_us = 0u64;
    // How well the body keeps pace with the clock: the simulated time of its last step
    // against the shell's clock after each poll (it runs every step up to now, none skipped).
    let started = std::time::Instant::now();
    let mut lag_max_us = 0u64;
    let mut lag_over_2ms = 0u64;
    p.run_until_stopped(|_, wait, health| {
        if dump.take() {
            eprint!("{}", shell.report());
        }
        if let Err(e) = shell.poll(wait.min(PUBLISH_EVERY)) {
            return Flow::Fail(NodeError::run("servo simulator", e));
        }
        let now_us = shell.now_us();
        let Some(body) = shell.sim_mut().body_mut() else {
            return Flow::Continue;
        };
        if let Some(d) = body.take_new_divergence() {
            tracing::error!(
                reason = %d,
                sim_time_s = body.robot().time_s(),
                "the body's simulation diverged: its motion is stopped there"
            );
            health.errors += 1;
        }
        if body.divergence().is_some() {
            health.state = ProcessState::Degraded;
        }
        while let Some(r) = body.pop_imu() {
            if imu_tx.publish(r.to_sample(), 0).is_err() {
                health.errors += 1;
            }
        }
        let truth = body.truth();
        let t_us = (truth.time_s * 1e6) as u64;
        let lag = now_us.saturating_sub(t_us);
        lag_max_us = lag_max_us.max(lag);
        lag_over_2ms += u64::from(lag > 2_000);
        if t_us >= next_truth_us {
            next_truth_us = t_us + TRUTH_PERIOD_US;
            if truth_tx.publish(truth.to_sample(), 0).is_err() {
                health.errors += 1;
            }
        }
        Flow::Continue
    })?;
    if let Some(body) = shell.sim().body() {
        let wall = started.elapsed().as_secs_f64();
        let sim_s = body.robot().time_s();
        tracing::info!(
            steps = body.robot().steps(),
            sim_s,
            wall_s = wall,
            lag_max_ms = lag_max_us as f64 * 1e-3,
            polls_lagging_2ms = lag_over_2ms,
            "servo-sim body: simulated time against the clock"
        );
    }
    let summary = shell.finish();
    eprint!(
        "{}",
        shell::format_reports(&summary.reports, &summary.bus, summary.host_overrun_bytes)
    );
    p.finish();
    Ok(())
}

/// Runs `hexapod servo step|spline`.
pub fn run_servo(cmd: ServoCommand) -> ExitCode {
    let result = match cmd {
        ServoCommand::Step(a) => run_step(&a),
        ServoCommand::Spline(a) => run_spline(&a).map(|text| print!("{text}")),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("hexapod servo: {e}");
            ExitCode::from(2)
        }
    }
}

/// The gains of a step: each flag, else the configuration's `[bus.gains]` (or the thesis's
/// with `--thesis`).
#[derive(Debug, Clone, PartialEq)]
pub struct StepGains {
    /// K_P of each curve.
    pub kp: Vec<f32>,
    /// K_I.
    pub ki: f32,
    /// K_D.
    pub kd: f32,
    /// K_V.
    pub kv: f32,
    /// K_F.
    pub kf: f32,
    /// K_A.
    pub ka: f32,
    /// Set-point speed limit, rad/s.
    pub speed_limit: f32,
    /// Set-point acceleration limit, rad/s².
    pub accel_limit: f32,
}

/// The gains `a` asks for (see [`StepGains`]).
///
/// # Errors
/// The configuration's error, as text naming the file or key.
pub fn step_gains(a: &StepArgs) -> Result<StepGains, String> {
    let base = if a.thesis {
        StepGains {
            kp: vec![PidGains::THESIS.kp],
            ki: PidGains::THESIS.ki,
            kd: PidGains::THESIS.kd,
            kv: 0.0,
            kf: 0.0,
            ka: 0.0,
            speed_limit: 0.0,
            accel_limit: 0.0,
        }
    } else {
        let (cfg, _) =
            rt_config::Config::resolve(a.config.as_deref()).map_err(|e| e.to_string())?;
        // A key the configuration leaves unset is the firmware's power-up value, as on the
        // servo the bus leaves it alone.
        let b = &cfg.bus.gains;
        let t = PidGains::THESIS;
        StepGains {
            kp: vec![b.kp.unwrap_or(t.kp)],
            ki: b.ki.unwrap_or(t.ki),
            kd: b.kd.unwrap_or(t.kd),
            kv: b.kv.unwrap_or(0.0),
            kf: b.kf.unwrap_or(0.0),
            ka: b.ka.unwrap_or(0.0),
            speed_limit: b.speed_limit_radps.unwrap_or(0.0),
            accel_limit: b.accel_limit_radps2.unwrap_or(0.0),
        }
    };
    Ok(StepGains {
        kp: if a.kp.is_empty() {
            base.kp
        } else {
            a.kp.clone()
        },
        ki: a.ki.unwrap_or(base.ki),
        kd: a.kd.unwrap_or(base.kd),
        kv: a.kv.unwrap_or(base.kv),
        kf: a.kf.unwrap_or(base.kf),
        ka: a.ka.unwrap_or(base.ka),
        speed_limit: a.speed_limit.unwrap_or(base.speed_limit),
        accel_limit: a.accel_limit.unwrap_or(base.accel_limit),
    })
}

fn run_step(a: &StepArgs) -> Result<(), String> {
    if !(a.period_ms.is_finite() && a.period_ms >= 0.0) {
        return Err(format!("--period-ms {} must be >= 0", a.period_ms));
    }
    let load = LoadTorque {
        constant_nm: a.load_nm,
        ..LoadTorque::default()
    };
    load.validate().map_err(|e| format!("--load-nm: {e}"))?;
    let g = step_gains(a)?;
    let mut responses = Vec::new();
    for &kp in &g.kp {
        let spec = StepSpec {
            gains: PidGains {
                kp,
                ki: g.ki,
                kd: g.kd,
            },
            kv: g.kv,
            kf: g.kf,
            ka: g.ka,
            speed_limit_rad_s: g.speed_limit,
            accel_limit_rad_s2: g.accel_limit,
            from_deg: a.from_deg,
            to_deg: a.to_deg,
            seconds: a.seconds,
            profile: ProfileKind::from_u8(a.profile).unwrap_or_default(),
            measurement_ratio: a.measurement_ratio,
            current_limit_a: a.current_limit,
            motor: MotorParams::rds3225(),
            load,
            target_period_us: (a.period_ms > 0.0).then(|| (a.period_ms * 1000.0).round() as u64),
            ..StepSpec::default()
        };
        let r = simulate_step(&spec).map_err(|e| format!("K_P = {kp}: {e}"))?;
        println!("{}", summary_line(&r, a.from_deg, a.to_deg));
        responses.push(r);
    }
    std::fs::write(&a.csv, step_csv(&responses))
        .map_err(|e| format!("cannot write {}: {e}", a.csv.display()))?;
    if let Some(png) = &a.png {
        crate::plot::plot_steps(png, &responses, f64::from(a.current_limit))
            .map_err(|e| format!("{}: {e}", png.display()))?;
    }
    Ok(())
}

fn summary_line(r: &StepResponse, from: f64, to: f64) -> String {
    let t90 = r
        .samples
        .iter()
        .find(|s| (s.position_deg - from).abs() >= 0.9 * (to - from).abs())
        .map_or("-".to_string(), |s| format!("{:.3} s", s.t_s));
    let settle = r
        .settling_time_s
        .map_or("-".to_string(), |t| format!("{t:.3} s"));
    let end = r.samples.last().map_or(f64::NAN, |s| s.position_deg);
    format!(
        "K_P = {:<5} peak {:.3} A  t90 {t90}  2% settle {settle}  overshoot {:.2}°  end {:.2}°{}",
        r.gains.kp,
        r.peak_current_a,
        r.overshoot_deg,
        end,
        if r.tripped {
            "  PROTECTION TRIPPED"
        } else {
            ""
        }
    )
}

/// The step responses as CSV, one row per control cycle per gain.
pub fn step_csv(responses: &[StepResponse]) -> String {
    let mut s = String::from("kp,t_s,target_deg,set_point_deg,position_deg,current_a,voltage_v\n");
    for r in responses {
        for x in &r.samples {
            s.push_str(&format!(
                "{},{:.6},{:.4},{:.4},{:.4},{:.4},{:.4}\n",
                r.gains.kp,
                x.t_s,
                x.target_deg,
                x.set_point_deg,
                x.position_deg,
                x.current_a,
                x.voltage_v
            ));
        }
    }
    s
}

/// Parses the seven `angle:adc` points and evaluates the spline; returns the text to print:
/// each piece's coefficients (eq. 2.13), then one `p s(p)` line per evaluation point.
///
/// # Errors
/// A message naming the bad point or the spline error.
pub fn run_spline(a: &SplineArgs) -> Result<String, String> {
    if a.points.len() != 7 {
        return Err(format!("--points needs 7 points, got {}", a.points.len()));
    }
    let mut pts = [(0.0f64, 0.0f64); 7];
    for (k, p) in a.points.iter().enumerate() {
        let (xs, cs) = p
            .split_once(':')
            .ok_or_else(|| format!("point {} `{p}` is not ANGLE:ADC", k + 1))?;
        pts[k].0 = xs
            .trim()
            .parse()
            .map_err(|_| format!("point {}: bad angle `{xs}`", k + 1))?;
        pts[k].1 = cs
            .trim()
            .parse()
            .map_err(|_| format!("point {}: bad ADC value `{cs}`", k + 1))?;
    }
    // Points may be given in any order of angle; errors name the points as the user
    // numbered them (1-based, in the order given), not in sorted order.
    let mut order: [usize; 7] = core::array::from_fn(|k| k);
    order.sort_by(|&i, &j| pts[i].0.total_cmp(&pts[j].0));
    let x = order.map(|k| pts[k].0);
    let c = order.map(|k| pts[k].1);
    let user = |j: usize| order[j] + 1;
    let spline = CubicSpline::new(x, c).map_err(|e| match e {
        SplineError::NotFinite(j) => format!("point {}: angle and ADC must be finite", user(j)),
        SplineError::NotIncreasing(j) => {
            format!("points {} and {} have the same angle", user(j - 1), user(j))
        }
        e => e.to_string(),
    })?;
    // The firmware takes only a calibration it can invert: strictly monotonic between the
    // points (servo_fw::calibration::Calibration::new). Refuse what it would refuse.
    let cal_points = order.map(|k| CalibrationPoint {
        angle_rad: pts[k].0,
        adc: pts[k].1,
    });
    if let Err(e) = Calibration::new(cal_points) {
        return Err(match e {
            CalibrationError::NotMonotonic(j) => format!(
                "the spline is not monotonic between points {} and {} (angles {} and {} rad): \
                 the firmware rejects this calibration; the ADC values must rise (or fall) \
                 steadily with the angle",
                user(j),
                user(j + 1),
                x[j],
                x[j + 1]
            ),
            e => format!("the firmware rejects this calibration: {e}"),
        });
    }
    let mut out = String::from("# piece j: s_j(y) = k3 y^3 + k2 y^2 + k1 y + c_j, y = p - x_j\n");
    for j in 0..6 {
        let [k1, k2, k3] = spline.coefficients(j).unwrap_or([0.0; 3]);
        out.push_str(&format!(
            "# j={} x_j={:.6} c_j={:.6} k1={:.9e} k2={:.9e} k3={:.9e}\n",
            j + 1,
            x[j],
            c[j],
            k1,
            k2,
            k3
        ));
    }
    for &p in &a.eval {
        out.push_str(&format!("{p} {:.9}\n", spline.eval(p)));
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn step_args(dir: &std::path::Path) -> StepArgs {
        StepArgs {
            kp: vec![2.5, 4.0, 5.1, 6.0],
            ki: None,
            kd: None,
            kv: None,
            kf: None,
            ka: None,
            speed_limit: None,
            accel_limit: None,
            thesis: true,
            config: None,
            from_deg: 135.0,
            to_deg: 225.0,
            seconds: 1.0,
            profile: 0,
            period_ms: 10.0,
            current_limit: 2.5,
            measurement_ratio: 1,
            load_nm: 0.0,
            csv: dir.join("step.csv"),
            png: Some(dir.join("step.png")),
        }
    }

    #[test]
    fn step_writes_one_csv_block_per_gain_and_a_png() {
        let dir = tempfile::tempdir().unwrap();
        let a = step_args(dir.path());
        run_step(&a).unwrap();
        let csv = std::fs::read_to_string(&a.csv).unwrap();
        let mut lines = csv.lines();
        assert_eq!(
            lines.next(),
            Some("kp,t_s,target_deg,set_point_deg,position_deg,current_a,voltage_v")
        );
        let rows: Vec<Vec<f64>> = lines
            .map(|l| l.split(',').map(|v| v.parse().unwrap()).collect())
            .collect();
        assert_eq!(rows.len(), 4 * 468);
        assert!(rows
            .iter()
            .all(|r| r.len() == 7 && r.iter().all(|v| v.is_finite())));
        assert_eq!(rows[0][0], 2.5);
        assert_eq!(rows[3 * 468][0], 6.0);
        let png = std::fs::read(a.png.as_ref().unwrap()).unwrap();
        assert_eq!(&png[..8], b"\x89PNG\r\n\x1a\n");
    }

    #[test]
    fn step_gains_come_from_the_configuration_unless_the_thesis_is_asked_for() {
        let dir = tempfile::tempdir().unwrap();
        let mut a = step_args(dir.path());
        a.kp.clear();
        a.thesis = false;
        let file = dir.path().join("robot.toml");
        std::fs::write(&file, "[bus.gains]\nkp = 12.0\n").unwrap();
        a.config = Some(file);
        let g = step_gains(&a).unwrap();
        let builtin = rt_config::Config::default().bus.gains;
        // The file's K_P, the built-in rest: what the bus would write.
        assert_eq!(g.kp, vec![12.0]);
        assert_eq!(Some(g.ki), builtin.ki);
        assert_eq!(Some(g.accel_limit), builtin.accel_limit_radps2);
        a.thesis = true;
        a.kd = Some(0.05);
        let g = step_gains(&a).unwrap();
        assert_eq!(g.kp, vec![PidGains::THESIS.kp]);
        assert_eq!(
            (g.ki, g.kd, g.kv, g.speed_limit),
            (PidGains::THESIS.ki, 0.05, 0.0, 0.0)
        );
    }

    #[test]
    fn step_rejects_bad_arguments() {
        let dir = tempfile::tempdir().unwrap();
        let mut a = step_args(dir.path());
        a.config = Some(dir.path().join("missing.toml"));
        a.thesis = false;
        assert!(run_step(&a).unwrap_err().contains("missing.toml"));
        let mut a = step_args(dir.path());
        a.to_deg = 400.0;
        assert!(run_step(&a).unwrap_err().contains("45…315"));
        let mut a = step_args(dir.path());
        a.period_ms = f64::NAN;
        assert!(run_step(&a).is_err());
    }

    #[test]
    fn spline_prints_pieces_and_values() {
        // A straight line through seven points: the spline is the line itself.
        let pts: Vec<String> = (0..7)
            .map(|j| {
                format!(
                    "{}:{}",
                    1.0 + 0.5 * f64::from(j),
                    100.0 + 200.0 * f64::from(j)
                )
            })
            .collect();
        let mut shuffled = pts.clone();
        shuffled.swap(0, 6);
        let out = run_spline(&SplineArgs {
            points: shuffled,
            eval: vec![1.0, 1.25, 4.0, 0.0],
        })
        .unwrap();
        let values: Vec<(f64, f64)> = out
            .lines()
            .filter(|l| !l.starts_with('#'))
            .map(|l| {
                let mut it = l.split_whitespace().map(|v| v.parse::<f64>().unwrap());
                (it.next().unwrap(), it.next().unwrap())
            })
            .collect();
        assert_eq!(values.len(), 4);
        for (p, v) in values {
            // Inside and outside the knots (end pieces extrapolate the same line).
            assert!((v - (100.0 + 400.0 * (p - 1.0))).abs() < 1e-6, "{p} {v}");
        }
        assert_eq!(out.lines().filter(|l| l.starts_with("# j=")).count(), 6);
    }

    #[test]
    fn spline_reports_bad_points() {
        let run = |pts: &[&str]| {
            run_spline(&SplineArgs {
                points: pts.iter().map(|s| s.to_string()).collect(),
                eval: vec![],
            })
        };
        assert!(run(&["1:2"; 6]).unwrap_err().contains("7 points"));
        assert!(run(&["1:2", "2:3", "3:4", "4:5", "5:6", "6:7", "x:8"])
            .unwrap_err()
            .contains("point 7"));
        assert!(run(&["1:2", "2:3", "3:4", "4:5", "5:6", "6:7", "78"])
            .unwrap_err()
            .contains("ANGLE:ADC"));
        // Two equal angles: the spline refuses, naming the points as given.
        let e = run(&["1:2", "3:4", "4:5", "5:6", "1:3", "6:7", "7:8"]).unwrap_err();
        assert!(e.contains("points 1 and 5"), "{e}");
        // Non-monotonic ADC values: the firmware's check refuses them (issue 13, defect 8),
        // by the user's index even when the points are given out of order.
        let e = run(&["7:8", "1:2", "2:3", "3:9", "4:5", "5:6", "6:7"]).unwrap_err();
        assert!(e.contains("not monotonic"), "{e}");
        // Points 2..7 in order of angle, ADC 2, 3, 9, 5, ...: the fall is at point 4 (3 rad).
        assert!(e.contains("point"), "{e}");
    }

    #[test]
    fn sim_config_layers_project_plant_file_and_flags() {
        let dir = tempfile::tempdir().unwrap();
        let project = dir.path().join("hexapod.toml");
        std::fs::write(
            &project,
            "[servo_sim]\nseed = 5\nlink_path = \"/tmp/x-bus\"\n",
        )
        .unwrap();
        let plant = dir.path().join("plant.toml");
        std::fs::write(&plant, "[motor]\nresistance_ohm = 2.2\n").unwrap();
        let args = SimArgs {
            link: None,
            servos: Some(4),
            baud: None,
            seed: None,
            plant: Some(plant),
            calibration_error_deg: None,
            fault_seed: None,
            byte_error_rate: None,
            drop_rate: None,
            noise_bursts: None,
            servo_down: Vec::new(),
            brownout: Vec::new(),
            stuck: Vec::new(),
            node: hexapod_node::NodeArgs::default(),
        };
        let (project, _) = rt_config::Config::resolve(Some(&project)).unwrap();
        let (cfg, link, baud) = sim_config(&project, &args).unwrap();
        assert_eq!((cfg.servos, cfg.first_id, cfg.seed), (4, 1, 5));
        assert_eq!(cfg.motor.resistance_ohm, 2.2);
        assert_eq!(link, PathBuf::from("/tmp/x-bus"));
        assert_eq!(baud, 1_000_000);
        let bad = SimArgs {
            baud: Some(1234),
            ..args.clone()
        };
        assert!(sim_config(&project, &bad).unwrap_err().contains("baud"));
        // Fault flags add to the configured faults and are validated with them.
        let faulty = SimArgs {
            byte_error_rate: Some(1e-3),
            noise_bursts: Some("0.5:300".into()),
            servo_down: vec!["3@1.5+0.5".into()],
            brownout: vec![4.0],
            stuck: vec!["6+0.25".into()],
            ..args.clone()
        };
        let (cfg, _, _) = sim_config(&project, &faulty).unwrap();
        let f = &cfg.faults;
        assert_eq!(
            (f.byte_error_rate, f.burst_rate_per_s, f.burst_length_us),
            (1e-3, 0.5, 300)
        );
        assert_eq!(
            (
                f.servo_down[0].id,
                f.servo_down[0].at_s,
                f.servo_down[0].for_s
            ),
            (3, 1.5, 0.5)
        );
        assert_eq!(
            (f.brownout[0].at_s, f.stuck[0].at_s, f.stuck[0].for_s),
            (4.0, 6.0, 0.25)
        );
        let e = sim_config(
            &project,
            &SimArgs {
                servo_down: vec!["9@1+1".into()],
                ..args.clone()
            },
        );
        assert!(e.unwrap_err().contains("faults.servo_down[0].id"));
        let e = sim_config(
            &project,
            &SimArgs {
                stuck: vec!["6".into()],
                ..args.clone()
            },
        );
        assert!(e.unwrap_err().contains("AT_S+FOR_S"));
    }
}

//! `hexapod servo ...`: the servo tools on a serial line, beside the offline tools of the
//! simulator (`step`, `spline`), which this command line includes unchanged.
//!
//! The line: `--port` (default `bus.port`, else the simulator's link `servo_sim.link_path`),
//! `--baud` (default `bus.baud`), `--echo` (default `bus.echo`; the simulator echoes), from
//! the configuration resolved as every command does (`--config`, `$HEXAPOD_CONFIG`,
//! `./hexapod.toml`, defaults). The port is opened exclusively: a running bus holds it, and
//! the tools say so instead of disturbing it.
//!
//! Exit status: 0 done, 1 the servo or the line failed (the message says how: no answer,
//! CRC error, protection tripped, invalid request, in use), 2 bad arguments.

use std::io::{BufRead, Write};
use std::path::PathBuf;
use std::process::ExitCode;
use std::time::{Duration, Instant};

use rt_config::EchoMode;
use servo_fw::registers::{Baud, Register, RegisterValue};
use shm_types::JOINTS_PER_LEG;

use crate::link::{LinkOptions, ServoLink};
use crate::ops::{self, ScanEvent, ToolError};
use crate::regs;

/// `hexapod servo ...`.
#[derive(Debug, Clone, clap::Subcommand)]
pub enum ServoCommand {
    /// The offline tools (no serial line).
    #[command(flatten)]
    Offline(hexapod_servo_sim::cli::ServoCommand),
    /// Find the servos on the line: every ID at one baud rate or at all of them.
    Scan(ScanArgs),
    /// Every register of a servo, decoded, with units.
    Info(InfoArgs),
    /// Read one register (by number or name: `hexapod servo get 3 kp`).
    Get(GetArgs),
    /// Write one register, checked against its range before sending, then read back.
    Set(SetArgs),
    /// Give a servo a new ID (kept in its EEPROM), verified by reading it back.
    SetId(SetIdArgs),
    /// Give a servo a new baud rate (kept in its EEPROM), verified at the new speed.
    SetBaud(SetBaudArgs),
    /// Move a servo to an angle (switches its motor on).
    Move(MoveArgs),
    /// Live position, target, current and temperature of servos.
    Monitor(MonitorArgs),
    /// Guided set-up of new servos, one at a time: IDs of the configuration in bus order
    /// (1..30 by default) and the bus baud rate.
    AssignIds(AssignArgs),
    /// The seven-point calibration (thesis 2.4.4), guided: the servo goes to each reference
    /// angle, you enter the angle you measure; the spline is stored in the servo's EEPROM
    /// (registers 15..=22) and checked at other angles.
    Calibrate(CalibrateArgs),
}

/// `hexapod servo calibrate`.
#[derive(Debug, Clone, clap::Args)]
pub struct CalibrateArgs {
    /// The line.
    #[command(flatten)]
    pub line: LineArgs,
    /// Servo ID.
    pub id: u8,
    /// Take the true angles from the simulator's model (its potentiometer, from the
    /// configuration's seed) instead of asking: for the simulated servos only.
    #[arg(long)]
    pub truth_from_sim: bool,
    /// With --truth-from-sim: the simulated servo's index (default: ID - servo_sim.first_id).
    #[arg(long)]
    pub sim_index: Option<usize>,
    /// Angles to check the calibration at, degrees.
    #[arg(long, value_delimiter = ',', default_values_t = crate::calibrate::VERIFY_DEG)]
    pub verify_deg: Vec<f64>,
    /// Interval of the stand-still check, ms.
    #[arg(long, default_value_t = 300)]
    pub settle_ms: u64,
}

/// How to reach the servos.
#[derive(Debug, Clone, clap::Args)]
pub struct LineArgs {
    /// Serial device or simulator link (default: bus.port, else servo_sim.link_path).
    #[arg(long)]
    pub port: Option<PathBuf>,
    /// Line speed, bit/s (default: bus.baud).
    #[arg(long)]
    pub baud: Option<u32>,
    /// Echo handling of the line: echo, rs485 or none (default: bus.echo; echo for the
    /// simulator).
    #[arg(long, value_parser = parse_echo)]
    pub echo: Option<EchoMode>,
    /// Time to wait for an answer beyond its time on the wire, ms (default: 5; for the
    /// simulator 4 × servo_sim.host_response_timeout_us).
    #[arg(long)]
    pub timeout_ms: Option<f64>,
    /// Further attempts after no answer or a damaged one.
    #[arg(long, default_value_t = 1)]
    pub retries: u32,
    /// Configuration file (default: $HEXAPOD_CONFIG, ./hexapod.toml, built-in defaults).
    #[arg(long)]
    pub config: Option<PathBuf>,
}

fn parse_echo(s: &str) -> Result<EchoMode, String> {
    match s {
        "echo" => Ok(EchoMode::Echo),
        "rs485" => Ok(EchoMode::Rs485),
        "none" => Ok(EchoMode::None),
        _ => Err(format!("`{s}`: echo, rs485 or none")),
    }
}

/// `hexapod servo scan`.
#[derive(Debug, Clone, clap::Args)]
pub struct ScanArgs {
    /// The line (`--baud` picks the one speed to scan at).
    #[command(flatten)]
    pub line: LineArgs,
    /// Scan at every baud rate a servo supports (9600 first, the factory speed).
    #[arg(long, conflicts_with = "baud")]
    pub all_bauds: bool,
    /// IDs to ask, e.g. `1-30` or `1,5,7` (default: 0-253).
    #[arg(long, default_value = "0-253", value_parser = parse_ids)]
    pub ids: IdList,
}

/// `hexapod servo info`.
#[derive(Debug, Clone, clap::Args)]
pub struct InfoArgs {
    /// The line.
    #[command(flatten)]
    pub line: LineArgs,
    /// Servo ID.
    pub id: u8,
}

/// `hexapod servo get`.
#[derive(Debug, Clone, clap::Args)]
pub struct GetArgs {
    /// The line.
    #[command(flatten)]
    pub line: LineArgs,
    /// Servo ID.
    pub id: u8,
    /// Register: number or name (id, baud, response-mode, position, target, motor, profile,
    /// kp, ki, kd, current, response-delay, measurement-ratio, protocol, temperature).
    pub register: String,
}

/// `hexapod servo set`.
#[derive(Debug, Clone, clap::Args)]
pub struct SetArgs {
    /// The line.
    #[command(flatten)]
    pub line: LineArgs,
    /// Servo ID.
    pub id: u8,
    /// Register: number or name.
    pub register: String,
    /// Value: a number in the register's unit; `180deg` for a target, `200us` for the
    /// response delay, bit/s for the baud rate, names for profile, motor and response mode.
    #[arg(allow_negative_numbers = true)]
    pub value: String,
}

/// `hexapod servo set-id`.
#[derive(Debug, Clone, clap::Args)]
pub struct SetIdArgs {
    /// The line.
    #[command(flatten)]
    pub line: LineArgs,
    /// The servo's ID now.
    pub old: u8,
    /// Its new ID (0..=253, not taken by another servo).
    pub new: u8,
}

/// `hexapod servo set-baud`.
#[derive(Debug, Clone, clap::Args)]
pub struct SetBaudArgs {
    /// The line (`--baud`: the speed the servo runs at now).
    #[command(flatten)]
    pub line: LineArgs,
    /// Servo ID.
    pub id: u8,
    /// New baud rate, bit/s: 9600, 57600, 115200, 1000000 or 2000000.
    #[arg(value_name = "NEW_BAUD")]
    pub new_baud: u32,
}

/// `hexapod servo move`.
#[derive(Debug, Clone, clap::Args)]
pub struct MoveArgs {
    /// The line.
    #[command(flatten)]
    pub line: LineArgs,
    /// Servo ID.
    pub id: u8,
    /// Target angle, degrees (45..315, 180 is the centre).
    #[arg(long, allow_negative_numbers = true)]
    pub deg: f64,
    /// Motion profile: linear, quadratic or cubic (default: leave as set).
    #[arg(long, value_parser = parse_profile_arg)]
    pub profile: Option<servo_fw::ProfileKind>,
    /// Time to wait before reading where the servo stands, s.
    #[arg(long, default_value_t = 1.0)]
    pub wait_s: f64,
}

fn parse_profile_arg(s: &str) -> Result<servo_fw::ProfileKind, String> {
    regs::parse_profile(s).ok_or_else(|| format!("`{s}`: linear, quadratic or cubic (0, 1, 2)"))
}

/// `hexapod servo monitor`.
#[derive(Debug, Clone, clap::Args)]
pub struct MonitorArgs {
    /// The line.
    #[command(flatten)]
    pub line: LineArgs,
    /// Servo IDs.
    #[arg(required = true)]
    pub ids: Vec<u8>,
    /// CSV output: t_s,id,position_deg,target_deg,error_deg,current_a,temperature_c,tripped.
    #[arg(long)]
    pub csv: bool,
    /// Sample period, ms.
    #[arg(long, default_value_t = 100.0)]
    pub period_ms: f64,
    /// Stop after this many samples of each servo (default: until Ctrl-C).
    #[arg(long)]
    pub count: Option<u64>,
}

/// `hexapod servo assign-ids`.
#[derive(Debug, Clone, clap::Args)]
pub struct AssignArgs {
    /// The line (`--baud`: the baud rate to give the servos; default bus.baud).
    #[command(flatten)]
    pub line: LineArgs,
    /// Start at this joint in bus order (1-based; to continue an interrupted set-up).
    #[arg(long, default_value_t = 1)]
    pub from: usize,
    /// Set up only this many servos.
    #[arg(long)]
    pub count: Option<usize>,
    /// IDs to search a connected servo at (default: 0-253).
    #[arg(long, default_value = "0-253", value_parser = parse_ids)]
    pub search_ids: IdList,
    /// Do not wait for Enter before each servo (scripts, tests).
    #[arg(long)]
    pub yes: bool,
}

/// A list of servo IDs.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct IdList(pub Vec<u8>);

/// Parses `1-30`, `1,5,7`, `1-3,9`.
///
/// # Errors
/// A message naming the bad part.
pub fn parse_ids(s: &str) -> Result<IdList, String> {
    let mut ids = Vec::new();
    for part in s.split(',').map(str::trim).filter(|p| !p.is_empty()) {
        let id = |t: &str| -> Result<u8, String> {
            t.trim()
                .parse::<u8>()
                .ok()
                .filter(|v| *v <= servo_fw::registers::ID_MAX)
                .ok_or_else(|| format!("`{t}` is not a servo ID (0..=253)"))
        };
        match part.split_once('-') {
            Some((a, b)) => {
                let (a, b) = (id(a)?, id(b)?);
                if a > b {
                    return Err(format!("`{part}`: empty range"));
                }
                ids.extend(a..=b);
            }
            None => ids.push(id(part)?),
        }
    }
    if ids.is_empty() {
        return Err("no IDs".into());
    }
    Ok(IdList(ids))
}

/// The link options for `line` over the project configuration.
///
/// # Errors
/// The configuration's error, or a bad `--baud` / `--timeout-ms`.
pub fn link_options(line: &LineArgs) -> Result<(LinkOptions, rt_config::Config), String> {
    let (cfg, _) = rt_config::Config::resolve(line.config.as_deref()).map_err(|e| e.to_string())?;
    let simulated = line.port.is_none() && cfg.bus.port.is_none();
    let port = line
        .port
        .clone()
        .or_else(|| cfg.bus.port.clone())
        .unwrap_or_else(|| cfg.servo_sim.link_path.clone());
    let baud = line.baud.unwrap_or(cfg.bus.baud);
    if regs::baud_of(baud).is_none() {
        return Err(format!(
            "--baud {baud}: a servo runs at 9600, 57600, 115200, 1000000 or 2000000"
        ));
    }
    let echo = line.echo.unwrap_or(if simulated {
        EchoMode::Echo
    } else {
        cfg.bus.echo
    });
    let margin_us = match line.timeout_ms {
        Some(ms) if ms.is_finite() && ms >= 0.0 => (ms * 1000.0) as u64,
        Some(ms) => return Err(format!("--timeout-ms {ms} must be >= 0")),
        None if simulated => 4 * u64::from(cfg.servo_sim.host_response_timeout_us),
        None => 5_000,
    };
    Ok((
        LinkOptions {
            port,
            baud,
            echo: echo == EchoMode::Echo,
            rs485: echo == EchoMode::Rs485,
            answer_margin_us: margin_us,
            retries: line.retries,
        },
        cfg,
    ))
}

/// Runs `hexapod servo ...`.
pub fn run(cmd: ServoCommand) -> ExitCode {
    if let ServoCommand::Offline(c) = cmd {
        return hexapod_servo_sim::cli::run_servo(c);
    }
    let mut out = std::io::stdout().lock();
    match run_online(cmd, &mut out) {
        Ok(()) => ExitCode::SUCCESS,
        Err(Failure::Usage(e)) => {
            eprintln!("hexapod servo: {e}");
            ExitCode::from(2)
        }
        Err(Failure::Tool(e)) => {
            eprintln!("hexapod servo: {e}");
            ExitCode::from(1)
        }
    }
}

/// Why a command failed.
#[derive(Debug)]
pub enum Failure {
    /// Bad arguments or configuration (exit status 2).
    Usage(String),
    /// The line or a servo (exit status 1).
    Tool(ToolError),
}

impl From<ToolError> for Failure {
    fn from(e: ToolError) -> Self {
        Self::Tool(e)
    }
}

impl From<crate::link::LinkError> for Failure {
    fn from(e: crate::link::LinkError) -> Self {
        Self::Tool(ToolError::Link(e))
    }
}

impl std::fmt::Display for Failure {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Self::Usage(e) => f.write_str(e),
            Self::Tool(e) => write!(f, "{e}"),
        }
    }
}

fn open(line: &LineArgs) -> Result<(ServoLink, rt_config::Config), Failure> {
    let (opts, cfg) = link_options(line).map_err(Failure::Usage)?;
    Ok((ServoLink::open(opts)?, cfg))
}

fn io(e: std::io::Error) -> Failure {
    Failure::Usage(format!("cannot write the output: {e}"))
}

/// Runs a command that uses the line, printing to `out` (the tests call this).
///
/// # Errors
/// [`Failure`].
pub fn run_online(cmd: ServoCommand, out: &mut dyn Write) -> Result<(), Failure> {
    match cmd {
        ServoCommand::Offline(_) => Err(Failure::Usage("not a line command".into())),
        ServoCommand::Scan(a) => scan(&a, out),
        ServoCommand::Info(a) => {
            let (mut link, _) = open(&a.line)?;
            // A servo that does not answer its ID gets one message, not fifteen.
            ops::read(&mut link, a.id, Register::Id)?;
            let regs_read = ops::info(&mut link, a.id);
            writeln!(out, "servo {} at {} bit/s", a.id, link.baud()).map_err(io)?;
            let mut tripped = false;
            for (reg, r) in regs_read {
                let text = match r {
                    Ok(r) => {
                        tripped |= r.tripped;
                        regs::show(&r.value)
                    }
                    Err(e) => format!("({e})"),
                };
                writeln!(out, "{:>3} {:<18} {text}", reg as u8, regs::name(reg)).map_err(io)?;
            }
            if tripped {
                writeln!(
                    out,
                    "PROTECTION TRIPPED: the motor is off until motor is set to on"
                )
                .map_err(io)?;
            }
            Ok(())
        }
        ServoCommand::Get(a) => {
            let reg = regs::parse_register(&a.register).map_err(Failure::Usage)?;
            let (mut link, _) = open(&a.line)?;
            let r = ops::read(&mut link, a.id, reg)?;
            writeln!(
                out,
                "{}{}",
                regs::show(&r.value),
                if r.tripped {
                    "  (protection tripped)"
                } else {
                    ""
                }
            )
            .map_err(io)
        }
        ServoCommand::Set(a) => {
            let reg = regs::parse_register(&a.register).map_err(Failure::Usage)?;
            let value = regs::parse_value(reg, &a.value).map_err(Failure::Usage)?;
            let (mut link, _) = open(&a.line)?;
            match value {
                RegisterValue::Id(new) => {
                    ops::set_id(&mut link, a.id, new)?;
                    writeln!(out, "servo {} is now servo {new} (stored)", a.id).map_err(io)
                }
                RegisterValue::BaudRate(b) => {
                    ops::set_baud(&mut link, a.id, b)?;
                    writeln!(
                        out,
                        "servo {} now runs at {} bit/s (stored)",
                        a.id,
                        b.bits_per_second()
                    )
                    .map_err(io)
                }
                RegisterValue::Current(_) => {
                    // Register 10 reads the measured current, not the limit: no read-back.
                    ops::write(&mut link, a.id, value)?;
                    writeln!(out, "current limit {} written", regs::show(&value)).map_err(io)
                }
                _ => {
                    let r = ops::write_verified(&mut link, a.id, value)?;
                    writeln!(out, "{} = {}", regs::name(reg), regs::show(&r.value)).map_err(io)
                }
            }
        }
        ServoCommand::SetId(a) => {
            let (mut link, _) = open(&a.line)?;
            ops::set_id(&mut link, a.old, a.new)?;
            writeln!(out, "servo {} is now servo {} (stored)", a.old, a.new).map_err(io)
        }
        ServoCommand::SetBaud(a) => {
            let baud = regs::baud_of(a.new_baud).ok_or_else(|| {
                Failure::Usage(format!(
                    "{}: a servo runs at 9600, 57600, 115200, 1000000 or 2000000",
                    a.new_baud
                ))
            })?;
            let (mut link, _) = open(&a.line)?;
            ops::set_baud(&mut link, a.id, baud)?;
            writeln!(
                out,
                "servo {} now runs at {} bit/s (stored)",
                a.id,
                baud.bits_per_second()
            )
            .map_err(io)
        }
        ServoCommand::Move(a) => {
            if !(a.wait_s.is_finite() && a.wait_s >= 0.0) {
                return Err(Failure::Usage(format!(
                    "--wait-s {} must be >= 0",
                    a.wait_s
                )));
            }
            let (mut link, _) = open(&a.line)?;
            let target = ops::start_move(&mut link, a.id, a.deg, a.profile)?;
            std::thread::sleep(Duration::from_secs_f64(a.wait_s));
            let s = ops::sample(&mut link, a.id)?;
            let t = match target {
                RegisterValue::TargetPosition(c) => regs::counts_to_deg(c),
                _ => a.deg,
            };
            writeln!(
                out,
                "servo {} at {:.2}° (target {t:.2}°, error {:+.2}°), {:.3} A{}",
                a.id,
                s.position_deg,
                s.position_deg - t,
                s.current_a,
                if s.tripped {
                    ", PROTECTION TRIPPED"
                } else {
                    ""
                }
            )
            .map_err(io)
        }
        ServoCommand::Monitor(a) => monitor(&a, out),
        ServoCommand::AssignIds(a) => assign(&a, out, &mut std::io::stdin().lock()),
        ServoCommand::Calibrate(a) => calibrate(&a, out, &mut std::io::stdin().lock()),
    }
}

/// `calibrate`, reading the operator's measurements from `input`.
///
/// # Errors
/// [`Failure`].
pub fn calibrate(
    a: &CalibrateArgs,
    out: &mut dyn Write,
    input: &mut dyn BufRead,
) -> Result<(), Failure> {
    use crate::calibrate::Standing;
    let (mut link, cfg) = open(&a.line)?;
    let pot = if a.truth_from_sim {
        let sim = hexapod_servo_sim::config::SimConfig::from_project(&cfg);
        let index = match a.sim_index {
            Some(i) => i,
            None => usize::from(a.id.checked_sub(sim.first_id).ok_or_else(|| {
                Failure::Usage(format!(
                    "servo {} is below servo_sim.first_id {}: give --sim-index",
                    a.id, sim.first_id
                ))
            })?),
        };
        Some(hexapod_servo_sim::bus::potentiometer_of(&sim, index))
    } else {
        None
    };
    let mut truth = |s: &Standing| -> Result<f64, ToolError> {
        if let Some(pot) = &pot {
            return Ok(pot.angle_of_adc(f64::from(s.adc)));
        }
        loop {
            let _ = write!(
                out,
                "servo {} stands near {:.1}° (it reports {:.2}°). Measured angle, degrees: ",
                a.id, s.commanded_deg, s.reported_deg
            );
            let _ = out.flush();
            let mut line = String::new();
            match input.read_line(&mut line) {
                Ok(0) | Err(_) => {
                    return Err(ToolError::Refused(
                        "no measurement entered: calibration abandoned, nothing stored".into(),
                    ))
                }
                Ok(_) => {}
            }
            match line.trim().trim_end_matches('°').parse::<f64>() {
                Ok(v) if v.is_finite() && (0.0..=360.0).contains(&v) => return Ok(v),
                _ => {
                    let _ = writeln!(out, "  `{}` is not an angle in 0..360", line.trim());
                }
            }
        }
    };
    let report = crate::calibrate::calibrate(
        &mut link,
        a.id,
        &mut truth,
        &a.verify_deg,
        Duration::from_millis(a.settle_ms.max(20)),
    );
    let report = report?;
    writeln!(out, "servo {}: calibration stored", a.id).map_err(io)?;
    writeln!(
        out,
        "  ref °   true °   reported °  error °  ADC   stored ADC"
    )
    .map_err(io)?;
    for (m, c) in report.points.iter().zip(report.stored_adc) {
        writeln!(
            out,
            "  {:>5.1}  {:>7.2}  {:>10.2}  {:>+7.2}  {:>4}  {c:>9.2}",
            m.at.commanded_deg,
            m.true_deg,
            m.at.reported_deg,
            m.error_deg(),
            m.at.adc
        )
        .map_err(io)?;
    }
    writeln!(out, "  check:  true °   reported °  error °").map_err(io)?;
    for m in &report.verified {
        writeln!(
            out,
            "          {:>6.2}  {:>10.2}  {:>+7.3}",
            m.true_deg,
            m.at.reported_deg,
            m.error_deg()
        )
        .map_err(io)?;
    }
    writeln!(
        out,
        "largest error: {:.3}° before, {:.3}° after",
        report.max_error_before_deg(),
        report.max_error_after_deg()
    )
    .map_err(io)
}

fn scan(a: &ScanArgs, out: &mut dyn Write) -> Result<(), Failure> {
    let (mut link, _) = open(&a.line)?;
    let bauds: Vec<u32> = if a.all_bauds {
        ops::ALL_BAUDS.to_vec()
    } else {
        vec![link.baud()]
    };
    let mut write_err = None;
    let report = ops::scan(&mut link, &bauds, &a.ids.0, |ev| {
        let line = match ev {
            ScanEvent::Baud(b) => format!("# {b} bit/s, IDs {}", ids_text(&a.ids.0)),
            ScanEvent::Found(f) => format!(
                "ID {:<3} {:>7} bit/s  protocol {}  position {}{}",
                f.id,
                f.baud,
                f.protocol,
                f.position_deg
                    .map_or("-".to_string(), |d| format!("{d:.2}°")),
                if f.tripped {
                    "  PROTECTION TRIPPED"
                } else {
                    ""
                }
            ),
            ScanEvent::Error(b, id, e) => format!("ID {id:<3} {b:>7} bit/s  error: {e}"),
        };
        if let Err(e) = writeln!(out, "{line}") {
            write_err = Some(e);
        }
    })?;
    if let Some(e) = write_err {
        return Err(io(e));
    }
    writeln!(
        out,
        "{} servo(s) found, {} error(s)",
        report.found.len(),
        report.errors.len()
    )
    .map_err(io)
}

fn ids_text(ids: &[u8]) -> String {
    match (ids.first(), ids.last()) {
        (Some(a), Some(b)) if usize::from(*b - *a) + 1 == ids.len() => format!("{a}-{b}"),
        _ => format!("{ids:?}"),
    }
}

fn monitor(a: &MonitorArgs, out: &mut dyn Write) -> Result<(), Failure> {
    if !(a.period_ms.is_finite() && a.period_ms >= 0.0) {
        return Err(Failure::Usage(format!(
            "--period-ms {} must be >= 0",
            a.period_ms
        )));
    }
    let (mut link, _) = open(&a.line)?;
    if a.csv {
        writeln!(
            out,
            "t_s,id,position_deg,target_deg,error_deg,current_a,temperature_c,tripped"
        )
        .map_err(io)?;
    } else {
        writeln!(
            out,
            "{:>8} {:>3} {:>9} {:>9} {:>7} {:>7} {:>7}",
            "t s", "id", "pos °", "target °", "err °", "I A", "T °C"
        )
        .map_err(io)?;
    }
    let start = Instant::now();
    let period = Duration::from_secs_f64(a.period_ms / 1000.0);
    let mut k = 0u64;
    while a.count.is_none_or(|n| k < n) {
        let due = start + period.mul_f64(k as f64);
        let now = Instant::now();
        if due > now {
            std::thread::sleep(due - now);
        }
        for &id in &a.ids {
            let t = start.elapsed().as_secs_f64();
            let s = ops::sample(&mut link, id)?;
            let err = s.position_deg - s.target_deg;
            if a.csv {
                writeln!(
                    out,
                    "{t:.4},{id},{:.3},{:.3},{err:.3},{:.4},{:.2},{}",
                    s.position_deg,
                    s.target_deg,
                    s.current_a,
                    s.temperature_c,
                    u8::from(s.tripped)
                )
            } else {
                writeln!(
                    out,
                    "{t:>8.3} {id:>3} {:>9.2} {:>9.2} {err:>+7.2} {:>7.3} {:>7.1}{}",
                    s.position_deg,
                    s.target_deg,
                    s.current_a,
                    s.temperature_c,
                    if s.tripped { "  TRIPPED" } else { "" }
                )
            }
            .map_err(io)?;
        }
        out.flush().map_err(io)?;
        k += 1;
    }
    Ok(())
}

/// `assign-ids`, reading the operator's answers from `input`.
pub fn assign(a: &AssignArgs, out: &mut dyn Write, input: &mut dyn BufRead) -> Result<(), Failure> {
    let (mut link, cfg) = open(&a.line)?;
    let target_baud = regs::baud_of(link.baud()).unwrap_or(Baud::B1M);
    let joints: Vec<_> = cfg.robot.joints_in_bus_order().collect();
    let n = joints.len();
    if a.from == 0 || a.from > n {
        return Err(Failure::Usage(format!("--from {}: 1..={n}", a.from)));
    }
    let last = a.count.map_or(n, |c| (a.from - 1 + c).min(n));
    // Search at the factory speed first, then the others.
    let bauds = ops::ALL_BAUDS;
    link.set_retries(0);
    for (k, j) in joints.iter().enumerate().take(last).skip(a.from - 1) {
        let (leg, joint) = (k / JOINTS_PER_LEG + 1, k % JOINTS_PER_LEG + 1);
        writeln!(
            out,
            "[{}/{n}] connect only the servo of leg {leg} joint {joint} (it becomes ID {} at {} \
             bit/s){}",
            k + 1,
            j.servo_id,
            target_baud.bits_per_second(),
            if a.yes {
                ""
            } else {
                "; Enter to go on, s to skip, q to quit"
            }
        )
        .map_err(io)?;
        out.flush().map_err(io)?;
        if !a.yes {
            let mut answer = String::new();
            input.read_line(&mut answer).map_err(io)?;
            match answer.trim() {
                "q" => return Ok(()),
                "s" => continue,
                _ => {}
            }
        }
        let f = ops::assign_one(&mut link, j.servo_id, target_baud, &bauds, &a.search_ids.0)?;
        writeln!(
            out,
            "    found ID {} at {} bit/s -> ID {} at {} bit/s, verified",
            f.id,
            f.baud,
            j.servo_id,
            target_baud.bits_per_second()
        )
        .map_err(io)?;
    }
    Ok(())
}

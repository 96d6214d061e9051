//! `hexapod sim walk`: the whole pipeline in virtual time with the robot's body, and how well
//! the robot really walks.
//!
//! ```text
//!  0 ─── settle ──────────── t0 ──── ramp (one gait cycle) ──── steady part ─────── end
//!  power-up, motors on,       first command        figures of the summary over this part
//!  body released (standing)   (every 50 ms)
//!  or stand-up (--lying)
//! ```
//!
//! The run is [`crate::pipeline::Run`] with the body (`[sim] physics`), started standing
//! (held at the standing height until every motor is on, then let go) or lying. Time zero of
//! the summary is the first command; the figures are taken over the steady part, from one
//! cycle of the gait walked (`gait.step_time_s` for the tripod, 1.5 and 3 times it for ripple
//! and wave) after it to the end. Same configuration and arguments,
//! same summary, byte for byte.

use hexapod_physics::{FootTruth, Truth};
use hexapod_servo_sim::body::BodyStart;
use hexapod_teleop::protocol::Limits;
use nalgebra::Vector3;
use rt_config::Config;
use shm_types::{Gait, JOINTS_PER_LEG, LEGS, SERVOS};

use crate::log::TeleopLog;
use crate::pipeline::{sim_config, Options, ReplayError, Run};

/// Settling time before the first command when starting standing, µs: the motors come on
/// within about 40 ms, the body is let go 300 ms later and settles for a second.
pub const SETTLE_STANDING_US: u64 = 1_500_000;
/// Settling time before the first command when starting lying, µs: the stand-up takes about
/// a second at the servos' set-point limits.
pub const SETTLE_LYING_US: u64 = 3_000_000;
/// Commands are sent every this many µs (the PC remote's 20 Hz).
pub const COMMAND_PERIOD_US: u64 = 50_000;
/// Roll or pitch beyond this is a fall, degrees.
pub const FALL_TILT_DEG: f64 = 30.0;
/// A foot that has not touched the ground for this long has lifted off, µs: shorter gaps are
/// bounces within one stance.
pub const LIFT_OFF_US: u64 = 30_000;

/// One foot's stances, from its contact in each physics sample: a stance runs from touchdown
/// to lift-off, and a drop of the contact shorter than [`LIFT_OFF_US`] stays in it.
#[derive(Debug, Clone, Copy, Default)]
struct StanceTracker {
    /// The stance in progress.
    open: Option<OpenStance>,
}

/// A stance in progress.
#[derive(Debug, Clone, Copy)]
struct OpenStance {
    /// `FootTruth::slip_total_m` at touchdown, m.
    path_at: f64,
    /// `FootTruth::slid_m` at touchdown, m.
    slid_at: nalgebra::Vector2<f64>,
    /// Touchdown, µs.
    since_us: u64,
    /// The last time the foot touched, µs.
    touched_us: u64,
}

/// A stance that ended: how far the foot slid, net and along its path, m.
#[derive(Debug, Clone, Copy, PartialEq)]
struct StanceSlip {
    net_m: f64,
    path_m: f64,
}

impl StanceTracker {
    /// Feeds the foot's state at `t_us`; returns the slip of a stance that ended then, if it
    /// lasted at least 0.1 s and its last contact was at or after `counted_from_us`.
    fn update(&mut self, t_us: u64, foot: &FootTruth, counted_from_us: u64) -> Option<StanceSlip> {
        match (&mut self.open, foot.contact) {
            (None, true) => {
                self.open = Some(OpenStance {
                    path_at: foot.slip_total_m,
                    slid_at: foot.slid_m,
                    since_us: t_us,
                    touched_us: t_us,
                });
                None
            }
            (Some(open), true) => {
                open.touched_us = t_us;
                None
            }
            (Some(open), false) if t_us - open.touched_us >= LIFT_OFF_US => {
                let counted = open.touched_us >= counted_from_us
                    && open.touched_us - open.since_us >= 100_000;
                let slip = StanceSlip {
                    net_m: (foot.slid_m - open.slid_at).norm(),
                    path_m: foot.slip_total_m - open.path_at,
                };
                self.open = None;
                counted.then_some(slip)
            }
            _ => None,
        }
    }
}

/// What to walk.
#[derive(Debug, Clone, PartialEq)]
pub struct WalkSpec {
    /// The gait.
    pub gait: Gait,
    /// Forward speed, m/s.
    pub vx: f64,
    /// Sideways speed (left), m/s.
    pub vy: f64,
    /// Turn rate (counter-clockwise), rad/s.
    pub yaw_rate: f64,
    /// Body height, m (`None`: the standing height).
    pub height: Option<f64>,
    /// How long to walk after the first command, s.
    pub seconds: f64,
    /// Start lying on the belly with the motors off (stand up first).
    pub lying: bool,
    /// A teleop log instead of the constant command: its times count from the first command.
    pub input: Option<String>,
}

impl Default for WalkSpec {
    fn default() -> Self {
        Self {
            gait: Gait::Tripod,
            vx: 0.0,
            vy: 0.0,
            yaw_rate: 0.0,
            height: None,
            seconds: 10.0,
            lying: false,
            input: None,
        }
    }
}

/// Why a walk cannot run.
#[derive(Debug, Clone, PartialEq)]
#[non_exhaustive]
pub enum WalkError {
    /// An argument is unusable: its name and why.
    Argument(&'static str, String),
    /// The configuration has no body (`[sim] physics = false`).
    NoBody,
    /// The teleop log does not parse.
    Log(String),
    /// The pipeline refused to run.
    Replay(ReplayError),
}

impl core::fmt::Display for WalkError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            WalkError::Argument(name, why) => write!(f, "--{name}: {why}"),
            WalkError::NoBody => f.write_str(
                "the configuration simulates no body ([sim] physics = false): nothing can walk",
            ),
            WalkError::Log(e) => write!(f, "--input: {e}"),
            WalkError::Replay(e) => write!(f, "{e}"),
        }
    }
}

impl std::error::Error for WalkError {}

/// Mean, RMS and largest magnitude of a series.
#[derive(Debug, Clone, Copy, PartialEq, Default, serde::Serialize)]
pub struct Stat {
    /// Mean.
    pub mean: f64,
    /// Root mean square.
    pub rms: f64,
    /// Largest magnitude.
    pub max_abs: f64,
}

#[derive(Debug, Default)]
struct Acc {
    n: f64,
    sum: f64,
    sum2: f64,
    max_abs: f64,
}

impl Acc {
    fn add(&mut self, x: f64) {
        self.n += 1.0;
        self.sum += x;
        self.sum2 += x * x;
        self.max_abs = self.max_abs.max(x.abs());
    }

    fn stat(&self) -> Stat {
        if self.n == 0.0 {
            return Stat::default();
        }
        Stat {
            mean: self.sum / self.n,
            rms: (self.sum2 / self.n).sqrt(),
            max_abs: self.max_abs,
        }
    }
}

/// The figures of one walk (`hexapod sim walk --json`).
#[derive(Debug, Clone, PartialEq, Default, serde::Serialize)]
pub struct WalkReport {
    /// The gait walked.
    pub gait: String,
    /// Commanded velocity in the body frame: vx, vy (m/s), yaw rate (rad/s).
    pub commanded: [f64; 3],
    /// True mean velocity over the steady part, in the body frame: vx, vy (m/s), yaw rate
    /// (rad/s).
    pub true_velocity: [f64; 3],
    /// |true − commanded| / |commanded| of the horizontal velocity, per cent; of the yaw rate
    /// when turning on the spot; 0 standing.
    pub speed_error_pct: f64,
    /// Heading change beyond the commanded turn, per metre walked, degrees/m (0 when the body
    /// walked less than 5 cm: turning on the spot).
    pub heading_drift_deg_per_m: f64,
    /// Distance the body walked over the steady part, m.
    pub distance_m: f64,
    /// Height of S0 above the ground over the steady part, m.
    pub height_m: Stat,
    /// Body roll over the steady part, degrees.
    pub roll_deg: Stat,
    /// Body pitch over the steady part, degrees.
    pub pitch_deg: Stat,
    /// How far a foot slid on the ground during one stance (from where it touched down to
    /// where it lifted off, the contact point's own motion: rolling on the foot sphere is not
    /// slip), mm: mean and largest over every stance that ended in the steady part.
    pub slip_per_step_mm: [f64; 2],
    /// The length of the path the contact point slid along in one stance, mm (mean, largest):
    /// the slip plus the shivers of the contact back and forth, which cancel in the slip.
    pub slip_path_per_step_mm: [f64; 2],
    /// Stances counted for the slip.
    pub stances: u64,
    /// Peak motor current per joint over the walk (t ≥ 0), A, `[leg][joint]`.
    pub peak_current_a: [[f64; JOINTS_PER_LEG]; LEGS],
    /// Largest of them, A.
    pub peak_current_max_a: f64,
    /// RMS motor current per joint over the steady part, A, `[leg][joint]` (sampled each bus
    /// cycle): the load the motor carries on average, what heats it.
    pub rms_current_a: [[f64; JOINTS_PER_LEG]; LEGS],
    /// Largest motor current of any servo while standing settled before the first command
    /// (its last 0.5 s), A.
    pub standing_current_max_a: f64,
    /// Peak motor current of any servo before the first command (power-up, the stand-up from
    /// lying, settling), A.
    pub settle_peak_current_a: f64,
    /// Protection trips of all servos (the firmware's counter) over the whole run.
    pub protection_trips: u64,
    /// The body touched the ground, or tilted beyond 30°, after the first command.
    pub fell: bool,
    /// Why, when it fell.
    pub fall_reason: Option<String>,
    /// The simulation diverged (and stopped there): why.
    pub divergence: Option<String>,
    /// S0's height when the first command came, m (the settled stance).
    pub start_height_m: f64,
    /// Simulated seconds after the first command.
    pub seconds: f64,
    /// Wall-clock seconds the run took (settling included).
    pub wall_s: f64,
    /// Simulated time per wall time (settling included).
    pub real_time_factor: f64,
    /// CPU time of this thread per simulated millisecond, µs (settling included).
    pub cpu_us_per_sim_ms: f64,
}

/// One moment of a walk, for a caller that records it.
#[derive(Debug, Clone, Copy)]
pub struct WalkSample<'a> {
    /// Virtual time since power-up, µs.
    pub t_us: u64,
    /// Virtual time of the first command, µs.
    pub t0_us: u64,
    /// The ground truth.
    pub truth: &'a Truth,
}

/// The teleop command line of `spec`'s constant command (its gait and velocities) at body
/// height `height`, sequence number `seq`: a line of a teleop log after its time.
pub fn command_line(seq: u64, spec: &WalkSpec, height: f64) -> String {
    format!(
        "{{\"v\":1,\"seq\":{seq},\"vx\":{},\"vy\":{},\"yaw_rate\":{},\"height\":{height},\
         \"yaw\":0.0,\"pitch\":0.0,\"roll\":0.0,\"gait\":\"{}\"}}",
        spec.vx,
        spec.vy,
        spec.yaw_rate,
        spec.gait.name()
    )
}

/// The teleop log of a walk: the constant command every [`COMMAND_PERIOD_US`] from `t0_us`
/// for `spec.seconds`, or `spec.input` shifted to start at `t0_us`.
fn walk_log(spec: &WalkSpec, project: &Config, t0_us: u64) -> Result<TeleopLog, WalkError> {
    let end_us = t0_us + (spec.seconds * 1e6).round() as u64;
    let mut text = String::from("# hexapod-teleop-log v1\n");
    match &spec.input {
        Some(input) => {
            for line in input.lines() {
                let trimmed = line.trim_start();
                if trimmed.is_empty() || trimmed.starts_with('#') {
                    continue;
                }
                let (t, rest) = trimmed.split_once(' ').unwrap_or((trimmed, ""));
                let t: u64 = t
                    .parse()
                    .map_err(|_| WalkError::Log(format!("`{t}` is not a time in µs")))?;
                text.push_str(&format!("{} {rest}\n", t0_us + t));
            }
        }
        None => {
            let height = spec.height.unwrap_or(project.robot.standing_height_m);
            let mut t = t0_us;
            let mut seq = 1;
            while t < end_us {
                text.push_str(&format!("{t} {}\n", command_line(seq, spec, height)));
                seq += 1;
                t += COMMAND_PERIOD_US;
            }
        }
    }
    text.push_str(&format!("{end_us} !end\n"));
    crate::log::parse(&text, &Limits::from_config(project))
        .map_err(|e| WalkError::Log(e.to_string()))
}

fn check_args(spec: &WalkSpec) -> Result<(), WalkError> {
    let finite = |name: &'static str, v: f64| {
        if v.is_finite() {
            Ok(())
        } else {
            Err(WalkError::Argument(
                name,
                format!("{v} is not a finite number"),
            ))
        }
    };
    finite("vx", spec.vx)?;
    finite("vy", spec.vy)?;
    finite("yaw-rate", spec.yaw_rate)?;
    if let Some(h) = spec.height {
        finite("height", h)?;
    }
    if !(spec.seconds.is_finite() && spec.seconds > 0.0 && spec.seconds <= 3600.0) {
        return Err(WalkError::Argument(
            "seconds",
            format!("{} must be > 0 and at most 3600", spec.seconds),
        ));
    }
    Ok(())
}

/// Walks `spec` on the robot of `project` and measures it; `on_sample` sees every bus cycle's
/// ground truth.
///
/// # Errors
/// [`WalkError`] for a bad argument or a configuration that cannot run.
pub fn walk(
    project: &Config,
    spec: &WalkSpec,
    mut on_sample: impl FnMut(&WalkSample<'_>, &mut Run<'_>),
) -> Result<WalkReport, WalkError> {
    check_args(spec)?;
    let mut sim = sim_config(project);
    let body = sim.body.as_mut().ok_or(WalkError::NoBody)?;
    body.start = if spec.lying {
        BodyStart::Lying
    } else {
        BodyStart::Standing
    };
    let t0 = if spec.lying {
        SETTLE_LYING_US
    } else {
        SETTLE_STANDING_US
    };
    let log = walk_log(spec, project, t0)?;
    let end_us = log.duration_us();
    let mut run = Run::new(&log, project, &sim, &Options::default())
        .map_err(WalkError::Replay)?
        .without_trace();
    // One cycle of the gait walked: by then every foot has stepped and left the start-up's
    // reach guard behind (a wave's cycle is 3 T/2, three times a tripod's).
    let cycle_s = run.gait().planner().cycle_time(spec.gait);
    let steady_from = t0 + (cycle_s * 1e6).round() as u64;
    let wall = std::time::Instant::now();
    let cpu0 = thread_cpu_s();

    let mut report = WalkReport {
        gait: spec.gait.name().to_owned(),
        commanded: [spec.vx, spec.vy, spec.yaw_rate],
        seconds: spec.seconds,
        ..WalkReport::default()
    };
    let (mut height, mut roll, mut pitch) = (Acc::default(), Acc::default(), Acc::default());
    let mut first: Option<(f64, f64)> = None;
    let mut last: Option<(f64, f64)> = None;
    let mut yaw_unwrapped = 0.0f64;
    let mut prev_yaw: Option<f64> = None;
    let mut body_vel_sum: Vector3<f64> = Vector3::zeros();
    let mut body_vel_n = 0.0f64;
    let mut path = 0.0f64;
    let mut prev_pos: Option<Vector3<f64>> = None;
    let mut stances = [StanceTracker::default(); LEGS];
    let mut slips = Acc::default();
    let mut slip_paths = Acc::default();
    let mut standing_max = 0.0f64;
    let mut peaks_reset = false;
    let mut current_sq = [0.0f64; SERVOS];
    let mut current_n = 0.0f64;

    while run.now_us() < end_us {
        run.cycle().map_err(WalkError::Replay)?;
        let t = run.now_us();
        let Some(body) = run.sim().body() else {
            return Err(WalkError::NoBody);
        };
        let truth = body.truth();
        on_sample(
            &WalkSample {
                t_us: t,
                t0_us: t0,
                truth: &truth,
            },
            &mut run,
        );
        let (r, p, y) = truth.roll_pitch_yaw();
        if let Some(py) = prev_yaw {
            let mut d = y - py;
            while d > core::f64::consts::PI {
                d -= core::f64::consts::TAU;
            }
            while d < -core::f64::consts::PI {
                d += core::f64::consts::TAU;
            }
            yaw_unwrapped += d;
        } else {
            yaw_unwrapped = y;
        }
        prev_yaw = Some(y);
        if t + 500_000 >= t0 && t < t0 {
            for i in 0..SERVOS {
                if let Some(s) = run.sim().servo(i) {
                    standing_max = standing_max.max(s.plant().current_a().abs());
                }
            }
        }
        if t >= t0 && !peaks_reset {
            peaks_reset = true;
            report.start_height_m = truth.body.translation.vector.z;
            report.settle_peak_current_a = run
                .sim()
                .reports()
                .iter()
                .map(|r| r.peak_current_a)
                .fold(0.0, f64::max);
            for i in 0..run.sim().len() {
                if let Some(s) = run.sim_mut().servo_mut(i) {
                    s.reset_peak_current();
                }
            }
        }
        if t >= t0 && !report.fell {
            if truth.body_contact {
                report.fell = true;
                report.fall_reason = Some(format!(
                    "the body touched the ground at {:.2} s",
                    (t - t0) as f64 * 1e-6
                ));
            } else if r.to_degrees().abs() > FALL_TILT_DEG || p.to_degrees().abs() > FALL_TILT_DEG {
                report.fell = true;
                report.fall_reason = Some(format!(
                    "roll {:.1}° pitch {:.1}° at {:.2} s",
                    r.to_degrees(),
                    p.to_degrees(),
                    (t - t0) as f64 * 1e-6
                ));
            }
        }
        // Stances: slid distance from touchdown to lift-off.
        for (tracker, foot) in stances.iter_mut().zip(&truth.feet) {
            if let Some(slip) = tracker.update(t, foot, steady_from) {
                slips.add(slip.net_m * 1e3);
                slip_paths.add(slip.path_m * 1e3);
            }
        }
        if t >= steady_from {
            for (i, sq) in current_sq.iter_mut().enumerate() {
                if let Some(s) = run.sim().servo(i) {
                    *sq += s.plant().current_a().powi(2);
                }
            }
            current_n += 1.0;
            let pos = truth.body.translation.vector;
            height.add(pos.z);
            roll.add(r.to_degrees());
            pitch.add(p.to_degrees());
            let ts = t as f64 * 1e-6;
            if first.is_none() {
                first = Some((ts, yaw_unwrapped));
            }
            last = Some((ts, yaw_unwrapped));
            let body_frame_vel = truth
                .body
                .rotation
                .inverse_transform_vector(&truth.linear_velocity);
            body_vel_sum +=
                Vector3::new(body_frame_vel.x, body_frame_vel.y, truth.angular_velocity.z);
            body_vel_n += 1.0;
            if let Some(pp) = prev_pos {
                path += (pos - pp).xy().norm();
            }
            prev_pos = Some(pos);
        }
    }

    if let (Some((t1, y1)), Some((t2, y2))) = (first, last) {
        let dt = (t2 - t1).max(1e-9);
        let mean = body_vel_sum / body_vel_n.max(1.0);
        report.true_velocity = [mean.x, mean.y, (y2 - y1) / dt];
        let cmd = Vector3::new(spec.vx, spec.vy, 0.0);
        let got = Vector3::new(mean.x, mean.y, 0.0);
        report.speed_error_pct = if cmd.norm() > 1e-9 {
            100.0 * (got - cmd).norm() / cmd.norm()
        } else if spec.yaw_rate.abs() > 1e-9 {
            100.0 * (report.true_velocity[2] - spec.yaw_rate).abs() / spec.yaw_rate.abs()
        } else {
            0.0
        };
        let drift = (y2 - y1) - spec.yaw_rate * dt;
        // Per metre walked: meaningless when turning on the spot (a few mm of path).
        report.heading_drift_deg_per_m = if path > 0.05 {
            drift.to_degrees().abs() / path
        } else {
            0.0
        };
        report.distance_m = path;
    }
    report.height_m = height.stat();
    report.roll_deg = roll.stat();
    report.pitch_deg = pitch.stat();
    let slip = slips.stat();
    report.slip_per_step_mm = [slip.mean, slip.max_abs];
    let path = slip_paths.stat();
    report.slip_path_per_step_mm = [path.mean, path.max_abs];
    report.stances = slips.n as u64;
    let sim_ref = run.sim();
    for (i, r) in sim_ref.reports().iter().enumerate() {
        if i < SERVOS {
            report.peak_current_a[i / JOINTS_PER_LEG][i % JOINTS_PER_LEG] = r.peak_current_a;
            report.rms_current_a[i / JOINTS_PER_LEG][i % JOINTS_PER_LEG] =
                (current_sq[i] / current_n.max(1.0)).sqrt();
        }
        report.peak_current_max_a = report.peak_current_max_a.max(r.peak_current_a);
        report.protection_trips += r.counters.protection_trips;
    }
    report.standing_current_max_a = standing_max;
    report.divergence = sim_ref
        .body()
        .and_then(|b| b.divergence())
        .map(|d| d.to_string());
    let sim_s = run.now_us() as f64 * 1e-6;
    report.wall_s = wall.elapsed().as_secs_f64();
    report.real_time_factor = sim_s / report.wall_s.max(1e-9);
    report.cpu_us_per_sim_ms = (thread_cpu_s() - cpu0) * 1e6 / (sim_s * 1e3).max(1e-9);
    Ok(report)
}

/// CPU time of the calling thread, s.
fn thread_cpu_s() -> f64 {
    let t = rustix::time::clock_gettime(rustix::time::ClockId::ThreadCPUTime);
    t.tv_sec as f64 + t.tv_nsec as f64 * 1e-9
}

#[cfg(test)]
mod tests {
    use super::*;

    fn foot(contact: bool, slid_mm: f64) -> FootTruth {
        FootTruth {
            contact,
            slid_m: nalgebra::Vector2::new(slid_mm * 1e-3, 0.0),
            slip_total_m: slid_mm * 1e-3,
            ..FootTruth::default()
        }
    }

    /// Feeds (time µs, contact, slid mm) samples; the slips of the stances that ended, mm.
    fn slips(samples: &[(u64, bool, f64)], counted_from_us: u64) -> Vec<f64> {
        let mut tracker = StanceTracker::default();
        samples
            .iter()
            .filter_map(|&(t, c, mm)| tracker.update(t, &foot(c, mm), counted_from_us))
            .map(|s| (s.net_m * 1e3 * 1e6).round() / 1e6)
            .collect()
    }

    #[test]
    fn a_bounce_within_a_stance_does_not_end_it() {
        // Touchdown at 0, a 20 ms bounce at 200 ms, lift-off after 400 ms.
        let s = [
            (0, true, 0.0),
            (190_000, true, 0.1),
            (200_000, false, 0.1),
            (220_000, true, 0.1),
            (400_000, true, 0.3),
            (429_000, false, 0.3),
            (430_000, false, 0.3),
        ];
        assert_eq!(slips(&s, 0), vec![0.3]);
    }

    #[test]
    fn a_lift_of_the_foot_ends_the_stance_and_short_or_early_ones_are_not_counted() {
        let s = [
            (0, true, 0.0),
            (150_000, true, 0.5),
            (180_000, false, 0.5), // lifted 30 ms: a stance of 150 ms, 0.5 mm
            (300_000, true, 0.5),
            (350_000, true, 0.6),
            (400_000, false, 0.6), // 50 ms: too short to count
            (500_000, true, 0.6),
            (700_000, true, 1.6),
            (800_000, false, 1.6), // 200 ms, 1 mm
        ];
        assert_eq!(slips(&s, 0), vec![0.5, 1.0]);
        // Stances whose last contact came before the steady part are left out.
        assert_eq!(slips(&s, 200_000), vec![1.0]);
    }
}

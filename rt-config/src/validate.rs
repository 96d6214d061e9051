//! Range and consistency checks of a deserialized [`Config`].

use std::collections::{BTreeMap, BTreeSet};

use crate::bus::SUPPORTED_BAUDS;
use crate::error::Issue;
use crate::robot::{MAX_SERVO_ID, SERVO_MAX_DEG, SERVO_MIN_DEG};
use crate::rt::{RtSettings, MAX_FIFO_PRIORITY};
use crate::{Config, JointConfig};

/// Servo minimum idle line between frames, µs (thesis 2.5).
const MIN_INTER_FRAME_GAP_US: u32 = 180;
/// Servo busy time after a target write, µs (thesis 2.5).
const MIN_WRITE_BUSY_US: u32 = 5000;
/// Servo busy time after any other frame, µs (thesis 2.5).
const MIN_OTHER_BUSY_US: u32 = 2000;
/// Longest response frame: header 4, ID, error, length, 4 data bytes, CRC 2.
const MAX_RESPONSE_BYTES: u64 = 13;
/// Largest body Euler angle a limit may allow, degrees.
const MAX_POSE_ANGLE_DEG: f64 = 45.0;
/// Processes that are not launch entries but may have `[rt.process.<name>]`.
const NON_LAUNCHED: [&str; 1] = ["supervisor"];

/// Upper bounds of the safety-relevant durations, ms, each with the reason the error gives.
/// `rt-config/src/defaults.toml` says the same beside each key.
pub mod bounds {
    /// `safety.teleop_watchdog_ms`: a robot whose operator went quiet walks on blind until
    /// the watchdog fires; at most one second (0.1 m at the built-in top speed, a tenth of a
    /// step cycle's stride more at most before the ramp).
    pub const TELEOP_WATCHDOG_MS: u32 = 1000;
    /// Why [`TELEOP_WATCHDOG_MS`].
    pub const TELEOP_WATCHDOG_WHY: &str =
        "a robot whose operator is gone must start to stop within 1 s (it walks blind until then)";
    /// `safety.joint_hold_ms`: targets this old are held and reported; a stalled motion chain
    /// must show within half a second (the supervisor's heartbeat timeout acts after that).
    pub const JOINT_HOLD_MS: u32 = 500;
    /// Why [`JOINT_HOLD_MS`].
    pub const JOINT_HOLD_WHY: &str =
        "a motion chain that stopped must be reported within 0.5 s, before the supervisor acts";
    /// `safety.motors_off_ms`: with nothing commanding them the servos hold their last target
    /// against whatever is in the way; after at most 10 s they are switched off.
    pub const MOTORS_OFF_MS: u32 = 10_000;
    /// Why [`MOTORS_OFF_MS`].
    pub const MOTORS_OFF_WHY: &str =
        "servos must not hold a pose with no controller behind it for more than 10 s (stall current heats them)";
    /// `launch.heartbeat_timeout_ms`, lower bound: three heartbeat periods (100 ms each) are
    /// missed before a process counts as stale; the timeout must come after that.
    pub const HEARTBEAT_TIMEOUT_MIN_MS: u32 = 400;
    /// `launch.heartbeat_timeout_ms`, upper bound: a hung process is replaced within 5 s.
    pub const HEARTBEAT_TIMEOUT_MS: u32 = 5000;
    /// Why [`HEARTBEAT_TIMEOUT_MS`].
    pub const HEARTBEAT_TIMEOUT_WHY: &str =
        "a hung process (a bus holding stale targets, a silent teleop) must be replaced within 5 s";
    /// `launch.stop_timeout_ms`: six processes are stopped one after the other, each given
    /// this long; 6 × 3 s stays below the unit's `TimeoutStopSec=20`, after which systemd
    /// kills everything at once, out of order.
    pub const STOP_TIMEOUT_MS: u32 = 3000;
    /// Why [`STOP_TIMEOUT_MS`].
    pub const STOP_TIMEOUT_WHY: &str =
        "six processes stopped in turn must finish within systemd's TimeoutStopSec=20 (deploy/hexapod.service)";
    /// `launch.processes[].ready_timeout_ms`: a launch that hangs is given up within 30 s.
    pub const READY_TIMEOUT_MS: u32 = 30_000;
    /// Why [`READY_TIMEOUT_MS`].
    pub const READY_TIMEOUT_WHY: &str =
        "a process that never reports ready must fail the launch within 30 s";
    /// `teleop.hello_timeout_ms`: a connection that says nothing holds the control slot.
    pub const HELLO_TIMEOUT_MS: u32 = 10_000;
    /// Why [`HELLO_TIMEOUT_MS`].
    pub const HELLO_TIMEOUT_WHY: &str =
        "a client that says nothing must not hold the teleop server for more than 10 s";
    /// `web.header_timeout_ms`: a half-sent request holds a connection slot this long.
    pub const HEADER_TIMEOUT_MS: u32 = 30_000;
    /// `web.ws_idle_timeout_ms`: a page that answers no ping holds a slot this long.
    pub const WS_IDLE_TIMEOUT_MS: u32 = 600_000;
    /// `web.max_connections`: file descriptors; below the unit's `LimitNOFILE=4096` with room
    /// for the Foxglove clients, iceoryx2 and the recording.
    pub const MAX_CONNECTIONS: u32 = 2048;
}

struct Checker {
    issues: Vec<Issue>,
}

impl Checker {
    fn fail(&mut self, key: impl Into<String>, reason: impl Into<String>) {
        self.issues.push(Issue {
            key: key.into(),
            reason: reason.into(),
            location: None,
        });
    }

    /// Finite; returns whether it was.
    fn finite(&mut self, key: &str, v: f64) -> bool {
        if v.is_finite() {
            true
        } else {
            self.fail(key, format!("must be a finite number, got {v}"));
            false
        }
    }

    /// Finite and > 0; returns whether it was.
    fn positive(&mut self, key: &str, v: f64) -> bool {
        if !self.finite(key, v) {
            return false;
        }
        if v > 0.0 {
            true
        } else {
            self.fail(key, format!("must be positive, got {v}"));
            false
        }
    }

    /// Finite and within `[lo, hi]`.
    fn within(&mut self, key: &str, v: f64, lo: f64, hi: f64, unit: &str) -> bool {
        if !self.finite(key, v) {
            return false;
        }
        if (lo..=hi).contains(&v) {
            true
        } else {
            self.fail(key, format!("{v} {unit} is outside {lo}..={hi} {unit}"));
            false
        }
    }

    fn nonzero(&mut self, key: &str, v: u32) {
        if v == 0 {
            self.fail(key, "must be greater than 0");
        }
    }

    /// `v` ms at most `max` ms; `why` is the reason the bound exists.
    fn at_most_ms(&mut self, key: &str, v: u32, max: u32, why: &str) {
        if v > max {
            self.fail(key, format!("{v} ms is above the limit of {max} ms: {why}"));
        }
    }

    fn joint(&mut self, key: &str, j: &JointConfig) {
        if j.servo_id > MAX_SERVO_ID {
            self.fail(
                format!("{key}.servo_id"),
                format!(
                    "servo ID {} is outside 0..={MAX_SERVO_ID} (254 is broadcast)",
                    j.servo_id
                ),
            );
        }
        if j.direction != 1 && j.direction != -1 {
            self.fail(
                format!("{key}.direction"),
                format!("must be 1 or -1, got {}", j.direction),
            );
        }
        self.within(
            &format!("{key}.offset_deg"),
            j.offset_deg,
            -135.0,
            135.0,
            "deg",
        );
        let min_ok = self.within(
            &format!("{key}.min_deg"),
            j.min_deg,
            SERVO_MIN_DEG,
            SERVO_MAX_DEG,
            "deg",
        );
        let max_ok = self.within(
            &format!("{key}.max_deg"),
            j.max_deg,
            SERVO_MIN_DEG,
            SERVO_MAX_DEG,
            "deg",
        );
        if min_ok && max_ok && j.min_deg >= j.max_deg {
            self.fail(
                format!("{key}.min_deg"),
                format!("min_deg {} must be below max_deg {}", j.min_deg, j.max_deg),
            );
        }
    }

    fn rt(&mut self, key: &str, rt: &RtSettings) {
        if let Some(p) = rt.priority {
            if !(1..=MAX_FIFO_PRIORITY).contains(&p) {
                self.fail(
                    format!("{key}.priority"),
                    format!("SCHED_FIFO priority {p} is outside 1..={MAX_FIFO_PRIORITY}"),
                );
            }
        }
        let mut seen = BTreeSet::new();
        for (i, &cpu) in rt.cpus.iter().enumerate() {
            if cpu >= rustix::thread::CpuSet::MAX_CPU {
                self.fail(
                    format!("{key}.cpus[{i}]"),
                    format!(
                        "CPU {cpu} is beyond the largest CPU set ({})",
                        rustix::thread::CpuSet::MAX_CPU
                    ),
                );
            } else if !seen.insert(cpu) {
                self.fail(
                    format!("{key}.cpus[{i}]"),
                    format!("CPU {cpu} is listed twice"),
                );
            }
        }
    }
}

/// Two listen addresses that cannot both bind one port: equal, or one of them the wildcard
/// of the same family (`0.0.0.0` takes the port on every IPv4 address; `::` on Linux on IPv6
/// and, dual-stack by default, on IPv4 too).
fn addresses_overlap(a: std::net::IpAddr, b: std::net::IpAddr) -> bool {
    use std::net::IpAddr;
    a == b
        || match (a, b) {
            (IpAddr::V4(_), IpAddr::V4(_)) | (IpAddr::V6(_), IpAddr::V6(_)) => {
                a.is_unspecified() || b.is_unspecified()
            }
            (IpAddr::V6(v6), IpAddr::V4(_)) | (IpAddr::V4(_), IpAddr::V6(v6)) => {
                v6.is_unspecified()
            }
        }
}

/// |p3 p5| for a foot `radius` out and `height` below S0, foot link straight down.
fn reach(c: &Config, radius: f64, height: f64) -> f64 {
    let d = &c.robot.leg;
    (radius - d.d2).hypot(-height + d.a5 - d.d1)
}

impl Config {
    /// Every problem of the configuration (no locations; the loaders add them).
    pub(crate) fn issues(&self) -> Vec<Issue> {
        let mut ck = Checker { issues: Vec::new() };
        self.check_robot(&mut ck);
        self.check_gait(&mut ck);
        self.check_bus(&mut ck);
        self.check_teleop(&mut ck);
        self.check_safety(&mut ck);
        self.check_web(&mut ck);
        self.check_rt_launch(&mut ck);
        self.sim.check(&mut |key, reason| ck.fail(key, reason));
        ck.issues
    }

    fn check_robot(&self, ck: &mut Checker) {
        let r = &self.robot;
        ck.positive("robot.body_length_m", r.body_length_m);
        ck.positive("robot.body_width_m", r.body_width_m);
        let h_ok = ck.positive("robot.standing_height_m", r.standing_height_m);
        let r_ok = ck.positive("robot.stance_radius_m", r.stance_radius_m);
        let d = &r.leg;
        let mut links_ok = true;
        for (name, v) in [
            ("d1", d.d1),
            ("d2", d.d2),
            ("a3", d.a3),
            ("a4", d.a4),
            ("a5", d.a5),
        ] {
            if !v.is_finite() || v <= 0.0 {
                ck.fail(
                    format!("robot.leg.{name}"),
                    format!("link length must be positive, got {v}"),
                );
                links_ok = false;
            }
        }
        if links_ok && h_ok && r_ok {
            let (lo, hi) = ((d.a3 - d.a4).abs(), d.a3 + d.a4);
            let l = r.default_reach_m();
            if !(l > lo && l < hi) {
                ck.fail(
                    "robot.stance_radius_m",
                    format!(
                        "default foot point unreachable: |p3 p5| = {l:.4} m at stance radius {} m and \
                         height {} m is outside ({lo:.4}, {hi:.4}) m",
                        r.stance_radius_m, r.standing_height_m
                    ),
                );
            }
        }
        let mut names: BTreeMap<&str, usize> = BTreeMap::new();
        let mut ids: BTreeMap<u8, String> = BTreeMap::new();
        for (i, leg) in r.legs.iter().enumerate() {
            let key = format!("robot.legs[{i}]");
            if leg.name.trim().is_empty() {
                ck.fail(format!("{key}.name"), "must not be empty");
            } else if let Some(first) = names.insert(&leg.name, i) {
                ck.fail(
                    format!("{key}.name"),
                    format!("name {:?} is also leg robot.legs[{first}]", leg.name),
                );
            }
            ck.finite(&format!("{key}.mount_x_m"), leg.mount_x_m);
            ck.finite(&format!("{key}.mount_y_m"), leg.mount_y_m);
            ck.within(
                &format!("{key}.mount_yaw_deg"),
                leg.mount_yaw_deg,
                -360.0,
                360.0,
                "deg",
            );
            for (j, joint) in leg.joints.iter().enumerate() {
                let jkey = format!("{key}.joints[{j}]");
                ck.joint(&jkey, joint);
                if let Some(first) = ids.get(&joint.servo_id) {
                    ck.fail(
                        format!("{jkey}.servo_id"),
                        format!(
                            "servo ID {} is used twice (also by {first})",
                            joint.servo_id
                        ),
                    );
                } else {
                    ids.insert(joint.servo_id, jkey);
                }
            }
        }
        if self.bus.port.is_none() {
            let s = &self.servo_sim;
            let first = u32::from(s.first_id);
            let last = first + u32::from(s.servo_count.max(1)) - 1;
            if let Some((id, key)) = ids
                .iter()
                .find(|(id, _)| !(first..=last).contains(&u32::from(**id)))
            {
                ck.fail(
                    "servo_sim.servo_count",
                    format!(
                        "the simulator serves IDs {first}..={last}, but {key}.servo_id is {id} \
                         (bus.port is unset, so the bus talks to the simulator)"
                    ),
                );
            }
        }
    }

    fn check_gait(&self, ck: &mut Checker) {
        let g = &self.gait;
        let t_ok = ck.positive("gait.step_time_s", g.step_time_s);
        let te_ok = ck.positive("gait.lift_time_s", g.lift_time_s);
        let ts_ok = ck.positive("gait.period_s", g.period_s);
        if t_ok && te_ok && 2.0 * g.lift_time_s > g.step_time_s / 2.0 {
            ck.fail(
                "gait.lift_time_s",
                format!(
                    "lift and placement (2 T_e = {} s) must fit into the swing T/2 = {} s",
                    2.0 * g.lift_time_s,
                    g.step_time_s / 2.0
                ),
            );
        }
        if te_ok && ts_ok && g.period_s >= g.lift_time_s {
            ck.fail(
                "gait.period_s",
                format!(
                    "compute step T_s = {} s must be shorter than the lift time T_e = {} s",
                    g.period_s, g.lift_time_s
                ),
            );
        }
        let zd_ok = ck.positive("gait.lift_height_m", g.lift_height_m);
        ck.positive("gait.accel_max_mps2", g.accel_max_mps2);
        ck.positive("gait.max_speed_mps", g.max_speed_mps);
        if ck.finite("gait.max_yaw_rate_radps", g.max_yaw_rate_radps) && g.max_yaw_rate_radps < 0.0
        {
            ck.fail(
                "gait.max_yaw_rate_radps",
                format!("must not be negative, got {}", g.max_yaw_rate_radps),
            );
        }
        let lo_ok = ck.positive("gait.min_height_m", g.min_height_m);
        let hi_ok = ck.positive("gait.max_height_m", g.max_height_m);
        if lo_ok && hi_ok {
            if g.min_height_m >= g.max_height_m {
                ck.fail(
                    "gait.min_height_m",
                    format!(
                        "min_height_m {} must be below max_height_m {}",
                        g.min_height_m, g.max_height_m
                    ),
                );
            }
            let h = self.robot.standing_height_m;
            if h.is_finite() && !(g.min_height_m..=g.max_height_m).contains(&h) {
                ck.fail(
                    "robot.standing_height_m",
                    format!(
                        "{h} m is outside the gait's height range {}..={} m",
                        g.min_height_m, g.max_height_m
                    ),
                );
            }
            let d = &self.robot.leg;
            let r = self.robot.stance_radius_m;
            // Only meaningful with sane links; bad links are reported under robot.leg.
            let geometry_ok = [d.d1, d.d2, d.a3, d.a4, d.a5, r]
                .iter()
                .all(|v| v.is_finite() && *v > 0.0);
            if geometry_ok {
                let (lo, hi) = ((d.a3 - d.a4).abs(), d.a3 + d.a4);
                for (key, height) in [
                    ("gait.min_height_m", g.min_height_m),
                    ("gait.max_height_m", g.max_height_m),
                ] {
                    let l = reach(self, r, height);
                    if !(l > lo && l < hi) {
                        ck.fail(
                            key,
                            format!(
                                "the default foot point is unreachable at body height {height} m \
                                 (|p3 p5| = {l:.4} m outside ({lo:.4}, {hi:.4}) m)"
                            ),
                        );
                    }
                }
            }
            if zd_ok && g.lift_height_m >= g.min_height_m {
                ck.fail(
                    "gait.lift_height_m",
                    format!(
                        "lift height {} m must be below the lowest body height {} m",
                        g.lift_height_m, g.min_height_m
                    ),
                );
            }
        }
        ck.within(
            "gait.max_yaw_deg",
            g.max_yaw_deg,
            0.0,
            MAX_POSE_ANGLE_DEG,
            "deg",
        );
        ck.within(
            "gait.max_pitch_deg",
            g.max_pitch_deg,
            0.0,
            MAX_POSE_ANGLE_DEG,
            "deg",
        );
        ck.within(
            "gait.max_roll_deg",
            g.max_roll_deg,
            0.0,
            MAX_POSE_ANGLE_DEG,
            "deg",
        );
    }

    fn check_bus(&self, ck: &mut Checker) {
        let b = &self.bus;
        for (key, _, v) in b.gains.entries() {
            if let Some(v) = v {
                let key = format!("bus.gains.{key}");
                if ck.finite(&key, f64::from(v)) && v < 0.0 {
                    ck.fail(key, format!("must be >= 0, got {v}"));
                }
            }
        }
        if !SUPPORTED_BAUDS.contains(&b.baud) {
            ck.fail(
                "bus.baud",
                format!(
                    "{} is not a servo baud rate (one of {SUPPORTED_BAUDS:?})",
                    b.baud
                ),
            );
        }
        if b.port.as_ref().is_some_and(|p| p.as_os_str().is_empty()) {
            ck.fail(
                "bus.port",
                "must not be empty (leave it unset for the simulator)",
            );
        }
        if b.trace.as_ref().is_some_and(|p| p.as_os_str().is_empty()) {
            ck.fail(
                "bus.trace",
                "must not be empty (leave it unset for no trace)",
            );
        }
        if b.inter_frame_gap_us < MIN_INTER_FRAME_GAP_US {
            ck.fail(
                "bus.inter_frame_gap_us",
                format!(
                    "{} us is below the servo's minimum idle line of {MIN_INTER_FRAME_GAP_US} us",
                    b.inter_frame_gap_us
                ),
            );
        }
        if b.write_busy_us < MIN_WRITE_BUSY_US {
            ck.fail(
                "bus.write_busy_us",
                format!("{} us is below the servo's busy time after a target write, {MIN_WRITE_BUSY_US} us", b.write_busy_us),
            );
        }
        if b.other_busy_us < MIN_OTHER_BUSY_US {
            ck.fail(
                "bus.other_busy_us",
                format!(
                    "{} us is below the servo's busy time after a frame, {MIN_OTHER_BUSY_US} us",
                    b.other_busy_us
                ),
            );
        }
        if SUPPORTED_BAUDS.contains(&b.baud) {
            let wire_us = MAX_RESPONSE_BYTES * 10 * 1_000_000 / u64::from(b.baud);
            if u64::from(b.response_timeout_us) <= wire_us {
                ck.fail(
                    "bus.response_timeout_us",
                    format!(
                        "{} us is not longer than the longest response on the wire ({wire_us} us at {} baud)",
                        b.response_timeout_us, b.baud
                    ),
                );
            }
        }
        if usize::from(b.reads_per_cycle) > shm_types::SERVOS {
            ck.fail(
                "bus.reads_per_cycle",
                format!(
                    "{} is more than the {} servos",
                    b.reads_per_cycle,
                    shm_types::SERVOS
                ),
            );
        }
        if b.offline_after == 0 {
            ck.fail(
                "bus.offline_after",
                "must be at least 1 (failed reads in a row)",
            );
        }
        if b.probe_every == 0 {
            ck.fail(
                "bus.probe_every",
                "must be at least 1 (cycles between probes)",
            );
        }
        let s = &self.servo_sim;
        if s.link_path.as_os_str().is_empty() {
            ck.fail("servo_sim.link_path", "must not be empty");
        }
        if s.servo_count == 0 {
            ck.fail("servo_sim.servo_count", "must be at least 1");
        } else if u32::from(s.first_id) + u32::from(s.servo_count) - 1 > u32::from(MAX_SERVO_ID) {
            ck.fail(
                "servo_sim.servo_count",
                format!(
                    "IDs {} + {} servos run past {MAX_SERVO_ID}",
                    s.first_id, s.servo_count
                ),
            );
        }
        ck.finite("servo_sim.load_torque_nm", s.load_torque_nm);
        for (key, v) in [
            (
                "servo_sim.host_response_timeout_us",
                s.host_response_timeout_us,
            ),
            ("servo_sim.host_echo_timeout_us", s.host_echo_timeout_us),
        ] {
            if !(100..=1_000_000).contains(&v) {
                ck.fail(key, format!("{v} is outside 100 ..= 1000000 us"));
            }
        }
        if s.storage_dir
            .as_ref()
            .is_some_and(|p| p.as_os_str().is_empty())
        {
            ck.fail(
                "servo_sim.storage_dir",
                "must not be empty (leave it unset to keep registers in memory)",
            );
        }
        let last_id = s.first_id.saturating_add(s.servo_count.saturating_sub(1));
        for (key, reason) in s.faults.problems(s.first_id..=last_id) {
            ck.fail(format!("servo_sim.faults.{key}"), reason);
        }
    }

    fn check_teleop(&self, ck: &mut Checker) {
        let t = &self.teleop;
        match &t.token {
            None if !t.listen.is_loopback() => ck.fail(
                "teleop.listen",
                format!(
                    "{} is not a loopback address: set teleop.token to require authentication",
                    t.listen
                ),
            ),
            Some(tok) if tok.chars().count() < 8 => {
                ck.fail("teleop.token", "must be at least 8 characters");
            }
            _ => {}
        }
        if !(128..=65536).contains(&t.max_line_bytes) {
            ck.fail(
                "teleop.max_line_bytes",
                format!("{} is outside 128..=65536 bytes", t.max_line_bytes),
            );
        }
        ck.nonzero("teleop.max_lines_per_s", t.max_lines_per_s);
        ck.nonzero("teleop.status_period_ms", t.status_period_ms);
        ck.nonzero("teleop.hello_timeout_ms", t.hello_timeout_ms);
        ck.at_most_ms(
            "teleop.hello_timeout_ms",
            t.hello_timeout_ms,
            bounds::HELLO_TIMEOUT_MS,
            bounds::HELLO_TIMEOUT_WHY,
        );
    }

    fn check_web(&self, ck: &mut Checker) {
        let w = &self.web;
        match &w.token {
            None if !w.listen.is_loopback() => ck.fail(
                "web.listen",
                format!(
                    "{} is not a loopback address: set web.token to require authentication",
                    w.listen
                ),
            ),
            Some(tok) if tok.chars().count() < 8 => {
                ck.fail("web.token", "must be at least 8 characters");
            }
            Some(tok)
                if !tok
                    .bytes()
                    .all(|b| b.is_ascii_alphanumeric() || b"-_.~".contains(&b)) =>
            {
                ck.fail(
                    "web.token",
                    "may hold only ASCII letters, digits, '-', '_', '.' and '~' (it is part of the page's URL)",
                );
            }
            _ => {}
        }
        if !(1..=200).contains(&w.state_rate_hz) {
            ck.fail(
                "web.state_rate_hz",
                format!("{} is outside 1..=200 Hz", w.state_rate_hz),
            );
        }
        if !(100..=bounds::HEADER_TIMEOUT_MS).contains(&w.header_timeout_ms) {
            ck.fail(
                "web.header_timeout_ms",
                format!(
                    "{} ms is outside 100..={} ms (a half-sent request holds a connection this long)",
                    w.header_timeout_ms,
                    bounds::HEADER_TIMEOUT_MS
                ),
            );
        }
        if !(1000..=bounds::WS_IDLE_TIMEOUT_MS).contains(&w.ws_idle_timeout_ms) {
            ck.fail(
                "web.ws_idle_timeout_ms",
                format!(
                    "{} ms is outside 1000..={} ms (a page is pinged at a third of it)",
                    w.ws_idle_timeout_ms,
                    bounds::WS_IDLE_TIMEOUT_MS
                ),
            );
        }
        if !(1..=bounds::MAX_CONNECTIONS).contains(&w.max_connections) {
            ck.fail(
                "web.max_connections",
                format!(
                    "{} is outside 1..={} (each is a file descriptor; deploy/hexapod.service sets LimitNOFILE=4096)",
                    w.max_connections,
                    bounds::MAX_CONNECTIONS
                ),
            );
        } else if !(1..=w.max_connections).contains(&w.max_connections_per_peer) {
            ck.fail(
                "web.max_connections_per_peer",
                format!(
                    "{} is outside 1..={} (web.max_connections)",
                    w.max_connections_per_peer, w.max_connections
                ),
            );
        }
        let f = &self.foxglove;
        if f.enabled && !(1..=bounds::MAX_CONNECTIONS).contains(&f.max_clients) {
            ck.fail(
                "foxglove.max_clients",
                format!(
                    "{} is outside 1..={}",
                    f.max_clients,
                    bounds::MAX_CONNECTIONS
                ),
            );
        }
        if f.enabled && !(100..=bounds::HEADER_TIMEOUT_MS).contains(&f.handshake_timeout_ms) {
            ck.fail(
                "foxglove.handshake_timeout_ms",
                format!(
                    "{} ms is outside 100..={} ms",
                    f.handshake_timeout_ms,
                    bounds::HEADER_TIMEOUT_MS
                ),
            );
        }
        self.check_ports(ck);
        if f.enabled && !f.listen.is_loopback() && !f.allow_remote {
            ck.fail(
                "foxglove.listen",
                format!(
                    "{} is not a loopback address and the Foxglove protocol has no authentication: \
                     set foxglove.allow_remote = true to serve the telemetry to the network",
                    f.listen
                ),
            );
        }
    }

    /// The TCP servers of the set must not ask for the same port on overlapping addresses
    /// (port 0 picks a free one and never clashes): the second would fail at start with
    /// "Address already in use".
    fn check_ports(&self, ck: &mut Checker) {
        let mut servers = vec![
            ("teleop.port", self.teleop.listen, self.teleop.port),
            ("web.port", self.web.listen, self.web.port),
        ];
        if self.foxglove.enabled {
            servers.push(("foxglove.port", self.foxglove.listen, self.foxglove.port));
        }
        for (i, &(key, ip, port)) in servers.iter().enumerate() {
            if port == 0 {
                continue;
            }
            if let Some(&(other, other_ip, _)) = servers[..i]
                .iter()
                .find(|&&(_, oip, oport)| oport == port && addresses_overlap(ip, oip))
            {
                ck.fail(
                    key,
                    format!(
                        "port {port} on {ip} is also {other} (on {other_ip}): two servers cannot \
                         listen on one port"
                    ),
                );
            }
        }
    }

    fn check_safety(&self, ck: &mut Checker) {
        let s = &self.safety;
        ck.nonzero("safety.teleop_watchdog_ms", s.teleop_watchdog_ms);
        ck.nonzero("safety.joint_hold_ms", s.joint_hold_ms);
        ck.at_most_ms(
            "safety.teleop_watchdog_ms",
            s.teleop_watchdog_ms,
            bounds::TELEOP_WATCHDOG_MS,
            bounds::TELEOP_WATCHDOG_WHY,
        );
        ck.at_most_ms(
            "safety.joint_hold_ms",
            s.joint_hold_ms,
            bounds::JOINT_HOLD_MS,
            bounds::JOINT_HOLD_WHY,
        );
        ck.at_most_ms(
            "safety.motors_off_ms",
            s.motors_off_ms,
            bounds::MOTORS_OFF_MS,
            bounds::MOTORS_OFF_WHY,
        );
        let period_ms = self.gait.period_s * 1000.0;
        if period_ms.is_finite() && f64::from(s.joint_hold_ms) <= period_ms {
            ck.fail(
                "safety.joint_hold_ms",
                format!(
                    "{} ms must be longer than the gait period {period_ms} ms",
                    s.joint_hold_ms
                ),
            );
        }
        if period_ms.is_finite() && f64::from(s.teleop_watchdog_ms) <= period_ms {
            ck.fail(
                "safety.teleop_watchdog_ms",
                format!(
                    "{} ms must be longer than the gait period {period_ms} ms",
                    s.teleop_watchdog_ms
                ),
            );
        }
        if s.motors_off_ms <= s.joint_hold_ms {
            ck.fail(
                "safety.motors_off_ms",
                format!(
                    "{} ms must be longer than safety.joint_hold_ms {} ms",
                    s.motors_off_ms, s.joint_hold_ms
                ),
            );
        }
    }

    fn check_rt_launch(&self, ck: &mut Checker) {
        let l = &self.launch;
        ck.nonzero("launch.stop_timeout_ms", l.stop_timeout_ms);
        ck.at_most_ms(
            "launch.stop_timeout_ms",
            l.stop_timeout_ms,
            bounds::STOP_TIMEOUT_MS,
            bounds::STOP_TIMEOUT_WHY,
        );
        if l.heartbeat_timeout_ms < bounds::HEARTBEAT_TIMEOUT_MIN_MS {
            ck.fail(
                "launch.heartbeat_timeout_ms",
                format!(
                    "{} ms is below {} ms: a process is stale after three missed heartbeats \
                     (300 ms) and the timeout must come after that",
                    l.heartbeat_timeout_ms,
                    bounds::HEARTBEAT_TIMEOUT_MIN_MS
                ),
            );
        }
        ck.at_most_ms(
            "launch.heartbeat_timeout_ms",
            l.heartbeat_timeout_ms,
            bounds::HEARTBEAT_TIMEOUT_MS,
            bounds::HEARTBEAT_TIMEOUT_WHY,
        );
        let mut names: BTreeMap<&str, usize> = BTreeMap::new();
        for (i, p) in l.processes.iter().enumerate() {
            let key = format!("launch.processes[{i}]");
            if p.name.is_empty()
                || p.name
                    .chars()
                    .any(|c| !(c.is_ascii_alphanumeric() || c == '-' || c == '_'))
            {
                ck.fail(
                    format!("{key}.name"),
                    format!("{:?} must be non-empty letters, digits, '-' or '_'", p.name),
                );
            } else if let Some(first) = names.insert(&p.name, i) {
                ck.fail(
                    format!("{key}.name"),
                    format!("{:?} is also launch.processes[{first}]", p.name),
                );
            }
            if p.command.as_ref().is_some_and(|c| c.as_os_str().is_empty()) {
                ck.fail(
                    format!("{key}.command"),
                    "must not be empty (leave it unset for the own executable)",
                );
            }
            // An entry's settings copied from `[rt.process.<name>]` are checked (and reported,
            // with their line) there, once.
            if self.rt.process.get(&p.name) != Some(&p.rt) {
                ck.rt(&format!("{key}.rt"), &p.rt);
            }
            ck.nonzero(&format!("{key}.ready_timeout_ms"), p.ready_timeout_ms);
            ck.at_most_ms(
                &format!("{key}.ready_timeout_ms"),
                p.ready_timeout_ms,
                bounds::READY_TIMEOUT_MS,
                bounds::READY_TIMEOUT_WHY,
            );
            let r = &p.restart;
            if r.backoff_max_ms < r.backoff_initial_ms {
                ck.fail(
                    format!("{key}.restart.backoff_max_ms"),
                    format!(
                        "{} ms is below backoff_initial_ms {} ms",
                        r.backoff_max_ms, r.backoff_initial_ms
                    ),
                );
            }
            if r.kind != crate::RestartKind::Never && r.max_restarts_per_minute == 0 {
                ck.fail(
                    format!("{key}.restart.max_restarts_per_minute"),
                    "must be at least 1 unless kind = \"never\"",
                );
            }
        }
        for (name, rt) in &self.rt.process {
            let key = format!("rt.process.{name}");
            if !names.contains_key(name.as_str()) && !NON_LAUNCHED.contains(&name.as_str()) {
                let known: Vec<&str> = names.keys().copied().chain(NON_LAUNCHED).collect();
                ck.fail(
                    key.clone(),
                    format!("no process named {name:?} (known: {})", known.join(", ")),
                );
            }
            ck.rt(&key, rt);
        }
    }
}

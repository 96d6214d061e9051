//! The PC remote (`hexapod remote HOST:PORT`), thesis 6.4: a terminal program where the mouse
//! position relative to the terminal centre sets the walking velocity and keys set the body
//! pose, or a script runner (`--script FILE`) for tests and demos.
//!
//! Both send the current command every 20 ms over a [`Connection`] that reconnects by itself
//! when the robot goes away (a restart or a hot swap of the teleop process).
//!
//! Script format, one step a line, `#` starts a comment:
//!
//! ```text
//! # seconds  then the fields that change (the others keep their value)
//! 1.0   height=0.07
//! 4.0   vx=0.05 vy=0 yaw_rate=0
//! 3.0   vx=0.03 yaw_rate=0.3 gait=ripple
//! 2.0   vx=0 yaw_rate=0 pitch=0.05
//! ```

use std::io::{self, Read, Write};
use std::net::{SocketAddr, TcpStream, ToSocketAddrs};
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use shm_types::{Gait, Motion};

use crate::protocol::{self, CommandLine, RobotLine, StatusLine};

/// Arguments of `hexapod remote`.
#[derive(Debug, Clone, clap::Args)]
pub struct RemoteArgs {
    /// The robot's teleop address, HOST:PORT.
    pub addr: String,
    /// Token for the hello line (required when the robot listens on a non-loopback address).
    #[arg(long, env = "HEXAPOD_TELEOP_TOKEN")]
    pub token: Option<String>,
    /// Run this script instead of the interactive terminal.
    #[arg(long)]
    pub script: Option<PathBuf>,
    /// Append every line the robot sends to this file, prefixed with ms since start.
    #[arg(long)]
    pub status_log: Option<PathBuf>,
    /// Configuration file, for the speed and pose limits of the interactive remote.
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Send period. [ms]
    #[arg(long, default_value_t = 20)]
    pub period_ms: u64,
}

/// The command state a remote sends.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CommandState {
    /// Body velocity and pose.
    pub motion: Motion,
    /// Gait to request.
    pub gait: Gait,
}

impl CommandState {
    /// Standing still at `height`.
    pub fn standing(height: f64) -> Self {
        Self {
            motion: Motion::stand(height),
            gait: Gait::Tripod,
        }
    }

    /// The command line with sequence number `seq`.
    pub fn line(&self, seq: u64) -> CommandLine {
        CommandLine {
            seq,
            motion: self.motion,
            gait: Some(self.gait),
        }
    }

    /// The status text of thesis fig. 6.12 (height in mm, angles in degrees).
    pub fn status_text(&self) -> String {
        format!(
            "Height: {:.0} Yaw: {:03.0} Pitch: {:03.0} Roll: {:03.0} SpeedX: {:.4} SpeedY: {:.4} \
             YawRate: {:.2} Gait: {}",
            self.motion.height * 1000.0,
            self.motion.yaw.to_degrees(),
            self.motion.pitch.to_degrees(),
            self.motion.roll.to_degrees(),
            self.motion.vx,
            self.motion.vy,
            self.motion.yaw_rate,
            self.gait
        )
    }
}

/// One step of a script: hold `state` for `duration`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ScriptStep {
    /// How long. [s]
    pub duration: f64,
    /// What to send meanwhile.
    pub state: CommandState,
}

/// A script line that could not be read.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ScriptError {
    /// 1-based line number.
    pub line: usize,
    /// What is wrong.
    pub reason: String,
}

impl core::fmt::Display for ScriptError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        write!(f, "script line {}: {}", self.line, self.reason)
    }
}

impl std::error::Error for ScriptError {}

/// Parses a script (format in the module docs), starting from `initial`.
///
/// # Errors
/// The first bad line: its number and reason.
pub fn parse_script(text: &str, initial: CommandState) -> Result<Vec<ScriptStep>, ScriptError> {
    let mut state = initial;
    let mut steps = Vec::new();
    for (i, raw) in text.lines().enumerate() {
        let line = i + 1;
        let err = |reason: String| ScriptError { line, reason };
        let content = raw.split('#').next().unwrap_or("").trim();
        if content.is_empty() {
            continue;
        }
        let mut words = content.split_whitespace();
        let duration: f64 = words
            .next()
            .unwrap_or("")
            .parse()
            .map_err(|_| err("expected a duration in seconds first".into()))?;
        if !(duration.is_finite() && duration >= 0.0) {
            return Err(err(format!("duration {duration} is not a time")));
        }
        for word in words {
            let (key, value) = word
                .split_once('=')
                .ok_or_else(|| err(format!("`{word}` is not key=value")))?;
            if key == "gait" {
                state.gait =
                    Gait::from_name(value).ok_or_else(|| err(format!("unknown gait `{value}`")))?;
                continue;
            }
            let v: f64 = value
                .parse()
                .ok()
                .filter(|v: &f64| v.is_finite())
                .ok_or_else(|| err(format!("`{value}` is not a finite number")))?;
            match key {
                "vx" => state.motion.vx = v,
                "vy" => state.motion.vy = v,
                "yaw_rate" => state.motion.yaw_rate = v,
                "height" => state.motion.height = v,
                "yaw" => state.motion.yaw = v,
                "pitch" => state.motion.pitch = v,
                "roll" => state.motion.roll = v,
                other => return Err(err(format!("unknown field `{other}`"))),
            }
        }
        steps.push(ScriptStep { duration, state });
    }
    Ok(steps)
}

/// A connection to the robot that reconnects by itself.
#[derive(Debug)]
pub struct Connection {
    addr: String,
    token: Option<String>,
    stream: Option<TcpStream>,
    next_attempt: Instant,
    inbuf: Vec<u8>,
    /// Successful connections so far (the first one included).
    pub connects: u64,
    /// Lines that could not be sent (not connected, or the socket was full).
    pub unsent: u64,
}

/// Time between connection attempts while the robot is away.
const RETRY: Duration = Duration::from_millis(100);

impl Connection {
    /// A connection to `addr` (HOST:PORT), not yet connected.
    pub fn new(addr: &str, token: Option<String>) -> Self {
        Self {
            addr: addr.to_string(),
            token,
            stream: None,
            next_attempt: Instant::now(),
            inbuf: Vec::new(),
            connects: 0,
            unsent: 0,
        }
    }

    /// True while connected.
    pub fn is_connected(&self) -> bool {
        self.stream.is_some()
    }

    fn connect(&mut self) -> io::Result<TcpStream> {
        let addrs: Vec<SocketAddr> = self.addr.to_socket_addrs()?.collect();
        let mut last = io::Error::new(io::ErrorKind::NotFound, "address resolves to nothing");
        for a in addrs {
            match TcpStream::connect_timeout(&a, Duration::from_millis(500)) {
                Ok(s) => {
                    s.set_nodelay(true)?;
                    s.set_nonblocking(true)?;
                    return Ok(s);
                }
                Err(e) => last = e,
            }
        }
        Err(last)
    }

    /// Connects if not connected and an attempt is due; true when connected afterwards.
    pub fn ensure(&mut self) -> bool {
        if self.stream.is_some() {
            return true;
        }
        if Instant::now() < self.next_attempt {
            return false;
        }
        match self.connect() {
            Ok(s) => {
                self.stream = Some(s);
                self.inbuf.clear();
                self.connects += 1;
                if let Some(t) = self.token.clone() {
                    self.send_raw(&protocol::hello_line(&t));
                }
                self.stream.is_some()
            }
            Err(_) => {
                self.next_attempt = Instant::now() + RETRY;
                false
            }
        }
    }

    fn drop_stream(&mut self) {
        self.stream = None;
        self.next_attempt = Instant::now();
    }

    fn send_raw(&mut self, line: &str) -> bool {
        let Some(s) = self.stream.as_mut() else {
            self.unsent += 1;
            return false;
        };
        match s.write(line.as_bytes()) {
            Ok(n) if n == line.len() => true,
            Ok(_) | Err(_) => {
                // A partial or failed write leaves the line stream unusable: start over.
                self.unsent += 1;
                self.drop_stream();
                false
            }
        }
    }

    /// Sends one command line; false when it could not be sent (it is not retried: the next
    /// period sends a fresh one).
    pub fn send(&mut self, command: &CommandLine) -> bool {
        if !self.ensure() {
            self.unsent += 1;
            return false;
        }
        self.send_raw(&protocol::command_line(command))
    }

    /// Reads what the robot sent, calling `on_line` for each complete line.
    pub fn receive(&mut self, mut on_line: impl FnMut(&str)) {
        let mut closed = false;
        if let Some(s) = self.stream.as_mut() {
            let mut buf = [0u8; 4096];
            loop {
                match s.read(&mut buf) {
                    Ok(0) => {
                        closed = true;
                        break;
                    }
                    Ok(n) => self.inbuf.extend_from_slice(&buf[..n]),
                    Err(e) if e.kind() == io::ErrorKind::WouldBlock => break,
                    Err(e) if e.kind() == io::ErrorKind::Interrupted => continue,
                    Err(_) => {
                        closed = true;
                        break;
                    }
                }
                if self.inbuf.len() > 1 << 20 {
                    // A robot that sends no newlines: give up on this connection.
                    closed = true;
                    break;
                }
            }
        }
        while let Some(i) = self.inbuf.iter().position(|&b| b == b'\n') {
            let line: Vec<u8> = self.inbuf.drain(..=i).collect();
            if let Ok(text) = core::str::from_utf8(&line[..line.len() - 1]) {
                on_line(text);
            }
        }
        if closed {
            self.drop_stream();
        }
    }
}

/// Outcome of a script run.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct ScriptReport {
    /// Command lines sent.
    pub sent: u64,
    /// Lines that could not be sent.
    pub unsent: u64,
    /// Status lines received.
    pub status_lines: u64,
    /// Error lines received.
    pub error_lines: u64,
    /// Connections made (reconnects = connects - 1).
    pub connects: u64,
    /// Highest `ack` seen.
    pub last_ack: u64,
}

/// Runs `steps` against the robot at `addr`, sending every `period`.
///
/// # Errors
/// Only failures to write the status log; the robot being away is not an error (the
/// connection keeps retrying and the unsent lines are counted).
pub fn run_script(
    addr: &str,
    token: Option<String>,
    steps: &[ScriptStep],
    period: Duration,
    status_log: Option<&Path>,
) -> io::Result<ScriptReport> {
    let mut log = match status_log {
        Some(p) => Some(io::BufWriter::new(
            std::fs::OpenOptions::new()
                .create(true)
                .append(true)
                .open(p)?,
        )),
        None => None,
    };
    let mut conn = Connection::new(addr, token);
    let mut report = ScriptReport::default();
    let start = Instant::now();
    let mut next = start;
    let mut seq = 0u64;
    let mut step_end = start;
    for step in steps {
        step_end += Duration::from_secs_f64(step.duration);
        while Instant::now() < step_end {
            seq += 1;
            if conn.send(&step.state.line(seq)) {
                report.sent += 1;
            }
            let mut log_err = None;
            conn.receive(|line| {
                if let Some(w) = log.as_mut() {
                    let ms = start.elapsed().as_millis();
                    if let Err(e) = writeln!(w, "{ms} {line}") {
                        log_err = Some(e);
                    }
                }
                match protocol::parse_robot_line(line) {
                    Ok(RobotLine::Status(s)) => {
                        report.status_lines += 1;
                        report.last_ack = report.last_ack.max(s.ack);
                    }
                    Ok(RobotLine::Error { .. }) => report.error_lines += 1,
                    _ => {}
                }
            });
            if let Some(e) = log_err {
                return Err(e);
            }
            next += period;
            let now = Instant::now();
            if next > now {
                std::thread::sleep((next - now).min(step_end.saturating_duration_since(now)));
            } else {
                next = now;
            }
        }
    }
    if let Some(w) = log.as_mut() {
        w.flush()?;
    }
    report.unsent = conn.unsent;
    report.connects = conn.connects;
    Ok(report)
}

/// Limits the interactive remote respects.
#[derive(Debug, Clone, Copy)]
pub struct RemoteLimits {
    /// Full speed, reached with the mouse at the terminal edge. [m/s]
    pub max_speed: f64,
    /// Turn rate limit. [rad/s]
    pub max_yaw_rate: f64,
    /// Height range. [m]
    pub height: (f64, f64),
    /// Pose angle limits (yaw, pitch, roll). [rad]
    pub angles: (f64, f64, f64),
}

/// Maps the mouse cell (`col`, `row`) on a `cols` × `rows` terminal to (vx, vy): full speed
/// at the edge, up is forward and right is the robot's right (negative y).
pub fn mouse_to_velocity(col: u16, row: u16, cols: u16, rows: u16, max_speed: f64) -> (f64, f64) {
    let half_w = (f64::from(cols.max(2)) - 1.0) / 2.0;
    let half_h = (f64::from(rows.max(2)) - 1.0) / 2.0;
    let dx = ((f64::from(col) - half_w) / half_w).clamp(-1.0, 1.0);
    let dy = ((f64::from(row) - half_h) / half_h).clamp(-1.0, 1.0);
    (-dy * max_speed, -dx * max_speed)
}

/// What a key does to the command state (the interactive remote's key map).
pub fn apply_key(state: &mut CommandState, key: char, limits: &RemoteLimits) -> bool {
    let step_h = 0.005;
    let step_a = 1f64.to_radians();
    let step_w = limits.max_yaw_rate / 10.0;
    match key {
        'w' => state.motion.height = (state.motion.height + step_h).min(limits.height.1),
        's' => state.motion.height = (state.motion.height - step_h).max(limits.height.0),
        'a' => state.motion.yaw = (state.motion.yaw + step_a).min(limits.angles.0),
        'd' => state.motion.yaw = (state.motion.yaw - step_a).max(-limits.angles.0),
        'i' => state.motion.pitch = (state.motion.pitch + step_a).min(limits.angles.1),
        'k' => state.motion.pitch = (state.motion.pitch - step_a).max(-limits.angles.1),
        'j' => state.motion.roll = (state.motion.roll - step_a).max(-limits.angles.2),
        'l' => state.motion.roll = (state.motion.roll + step_a).min(limits.angles.2),
        'z' => state.motion.yaw_rate = (state.motion.yaw_rate + step_w).min(limits.max_yaw_rate),
        'x' => state.motion.yaw_rate = (state.motion.yaw_rate - step_w).max(-limits.max_yaw_rate),
        'g' => {
            state.gait = match state.gait {
                Gait::Tripod => Gait::Ripple,
                Gait::Ripple => Gait::Wave,
                Gait::Wave => Gait::Tripod,
            }
        }
        ' ' => {
            state.motion.vx = 0.0;
            state.motion.vy = 0.0;
            state.motion.yaw_rate = 0.0;
        }
        _ => return false,
    }
    true
}

/// Runs the interactive terminal remote until `q` or Ctrl-C.
///
/// # Errors
/// Terminal errors.
pub fn run_interactive(
    addr: &str,
    token: Option<String>,
    limits: RemoteLimits,
    initial_height: f64,
    period: Duration,
) -> io::Result<()> {
    use crossterm::event::{self, Event, KeyCode, KeyEventKind, KeyModifiers, MouseEventKind};
    use crossterm::{cursor, execute, terminal};

    let mut out = io::stdout();
    terminal::enable_raw_mode()?;
    execute!(
        out,
        terminal::EnterAlternateScreen,
        event::EnableMouseCapture,
        cursor::Hide
    )?;
    let result = (|| -> io::Result<()> {
        let mut state = CommandState::standing(initial_height);
        let mut conn = Connection::new(addr, token);
        let mut robot: Option<StatusLine> = None;
        let mut last_error = String::new();
        let mut seq = 0u64;
        let mut next = Instant::now();
        loop {
            let timeout = next.saturating_duration_since(Instant::now());
            if event::poll(timeout)? {
                match event::read()? {
                    Event::Key(k) if k.kind != KeyEventKind::Release => match k.code {
                        KeyCode::Char('q') | KeyCode::Esc => break,
                        KeyCode::Char('c') if k.modifiers.contains(KeyModifiers::CONTROL) => break,
                        KeyCode::Char(c) => {
                            apply_key(&mut state, c, &limits);
                        }
                        _ => {}
                    },
                    Event::Mouse(m)
                        if matches!(m.kind, MouseEventKind::Moved | MouseEventKind::Drag(_)) =>
                    {
                        let (cols, rows) = terminal::size()?;
                        let (vx, vy) =
                            mouse_to_velocity(m.column, m.row, cols, rows, limits.max_speed);
                        state.motion.vx = vx;
                        state.motion.vy = vy;
                    }
                    _ => {}
                }
            }
            if Instant::now() < next {
                continue;
            }
            next += period;
            seq += 1;
            conn.send(&state.line(seq));
            conn.receive(|line| match protocol::parse_robot_line(line) {
                Ok(RobotLine::Status(s)) => robot = Some(*s),
                Ok(RobotLine::Error { kind, detail }) | Ok(RobotLine::Notice { kind, detail }) => {
                    last_error = format!("{kind}: {detail}");
                }
                Err(_) => {}
            });
            let link = if conn.is_connected() {
                "connected"
            } else {
                "reconnecting"
            };
            let robot_text = match &robot {
                Some(r) => format!(
                    "robot: ack {} gait {} v=({:.3},{:.3}) w={:.2} bus {} us latency {} faults {}{}",
                    r.ack,
                    r.gait,
                    r.applied.vx,
                    r.applied.vy,
                    r.applied.yaw_rate,
                    r.bus_cycle_us,
                    r.latency_us
                        .map(|l| format!("p50 {} p99 {} us", l.p50, l.p99))
                        .unwrap_or_else(|| "-".into()),
                    r.faults.len(),
                    if r.watchdog { " WATCHDOG" } else { "" }
                ),
                None => "robot: no status yet".into(),
            };
            execute!(
                out,
                cursor::MoveTo(0, 0),
                terminal::Clear(terminal::ClearType::All),
                crossterm::style::Print(format!(
                    "{}\r\n{robot_text}\r\n{link} to {addr}  {last_error}\r\n\r\n\
                     mouse: speed and direction from the centre   w/s height  a/d yaw  \
                     i/k pitch  j/l roll  z/x yaw rate  g gait  space stop  q quit",
                    state.status_text()
                ))
            )?;
        }
        Ok(())
    })();
    let _ = execute!(
        out,
        cursor::Show,
        event::DisableMouseCapture,
        terminal::LeaveAlternateScreen
    );
    let _ = terminal::disable_raw_mode();
    result
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn scripts_carry_values_forward_and_report_bad_lines() {
        let text = "# demo\n1.0 height=0.07\n2 vx=0.05 gait=ripple # walk\n\n0.5 vx=0\n";
        let steps = parse_script(text, CommandState::standing(0.06)).unwrap();
        assert_eq!(steps.len(), 3);
        assert_eq!(steps[0].state.motion.height, 0.07);
        assert_eq!(steps[1].state.motion.vx, 0.05);
        assert_eq!(steps[1].state.motion.height, 0.07);
        assert_eq!(steps[2].state.gait, Gait::Ripple);
        assert_eq!(steps[2].state.motion.vx, 0.0);

        let bad = parse_script("1 vx=0\nfast vx=1\n", CommandState::standing(0.07));
        assert_eq!(bad.unwrap_err().line, 2);
        let bad = parse_script("1 turbo=1\n", CommandState::standing(0.07)).unwrap_err();
        assert!(bad.reason.contains("turbo"));
        assert!(parse_script("1 vx=nan\n", CommandState::standing(0.07)).is_err());
        assert!(parse_script("-1 vx=0\n", CommandState::standing(0.07)).is_err());
    }

    #[test]
    fn the_mouse_at_the_edges_commands_full_speed() {
        let (vx, vy) = mouse_to_velocity(40, 0, 81, 25, 0.1);
        assert!(
            (vx - 0.1).abs() < 1e-12 && vy.abs() < 1e-12,
            "top edge is forward"
        );
        let (vx, vy) = mouse_to_velocity(80, 12, 81, 25, 0.1);
        assert!(
            vx.abs() < 1e-12 && (vy + 0.1).abs() < 1e-12,
            "right edge is the robot's right"
        );
        let (vx, vy) = mouse_to_velocity(40, 12, 81, 25, 0.1);
        assert!(vx.abs() < 1e-12 && vy.abs() < 1e-12, "centre stands");
    }

    #[test]
    fn keys_stay_inside_the_limits_and_space_stops() {
        let limits = RemoteLimits {
            max_speed: 0.1,
            max_yaw_rate: 0.5,
            height: (0.04, 0.10),
            angles: (0.2, 0.1, 0.1),
        };
        let mut s = CommandState::standing(0.07);
        for _ in 0..100 {
            apply_key(&mut s, 'w', &limits);
            apply_key(&mut s, 'i', &limits);
            apply_key(&mut s, 'z', &limits);
        }
        assert_eq!(s.motion.height, 0.10);
        assert_eq!(s.motion.pitch, 0.1);
        assert!((s.motion.yaw_rate - 0.5).abs() < 1e-12);
        s.motion.vx = 0.05;
        apply_key(&mut s, ' ', &limits);
        assert_eq!(
            (s.motion.vx, s.motion.vy, s.motion.yaw_rate),
            (0.0, 0.0, 0.0)
        );
        apply_key(&mut s, 'g', &limits);
        assert_eq!(s.gait, Gait::Ripple);
        assert!(!apply_key(&mut s, '?', &limits));
        assert!(s
            .status_text()
            .starts_with("Height: 100 Yaw: 000 Pitch: 006"));
    }
}

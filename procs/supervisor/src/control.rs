//! The local control channel: a Unix domain socket speaking one JSON object per line.
//!
//! ```text
//! client                                   supervisor
//!   {"cmd":"status"}                  --->
//!                                     <---  {"ok":true,"status":{"instance":"main",...}}
//!   {"cmd":"swap","name":"teleop",
//!    "exec":"/abs/path","args":[...]} --->  (start new, wait ready, stop old)
//!                                     <---  {"ok":true,"swap":{"name":"teleop","old_pid":..,"new_pid":..}}
//!   {"cmd":"stop"}                    --->  (ordered shutdown)
//!                                     <---  {"ok":true,"stopped":{"outcome":"stopped"}}
//! ```
//!
//! - Requests: `status`; `swap` with `name`, optional absolute `exec` (default: the entry's
//!   current executable) and optional `args` (default: the entry's current arguments);
//!   `stop`. Unknown commands or fields are errors.
//! - Every request gets exactly one response line. `swap` answers when the swap has completed
//!   or failed, `stop` once every process has exited. A failure is
//!   `{"ok":false,"error":"..."}`; the connection stays usable after a bad line.
//! - Lines longer than [`MAX_LINE`] bytes are refused and the connection closed.
//! - Access: the socket lives in the 0700 runtime directory of the user and is itself 0600
//!   ([`crate::paths`]); there is no further authentication.

use std::collections::BTreeMap;
use std::fmt;
use std::io::{self, BufRead, BufReader, Read, Write};
use std::os::unix::net::UnixStream;
use std::path::{Path, PathBuf};
use std::time::Duration;

use serde::{Deserialize, Serialize};

/// Longest request or response line accepted, newline included (bytes).
pub const MAX_LINE: usize = 64 * 1024;

/// A request from a client (parsed by [`parse_request`], which is stricter than serde's
/// internally tagged enums: a field that does not belong to the command is an error).
#[derive(Debug, Clone, PartialEq, Serialize)]
#[serde(tag = "cmd", rename_all = "snake_case")]
pub enum Request {
    /// The process table.
    Status,
    /// Make-before-break replacement of one entry.
    Swap {
        /// Entry name, e.g. `teleop`.
        name: String,
        /// Absolute path of the new executable; `None` keeps the current one.
        #[serde(default, skip_serializing_if = "Option::is_none")]
        exec: Option<PathBuf>,
        /// New arguments; `None` keeps the current ones.
        #[serde(default, skip_serializing_if = "Option::is_none")]
        args: Option<Vec<String>>,
    },
    /// Ordered shutdown of the whole set.
    Stop,
}

/// One response line.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct Response {
    /// Whether the request succeeded.
    pub ok: bool,
    /// Why it failed.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub error: Option<String>,
    /// Answer to `status`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub status: Option<StatusReport>,
    /// Answer to `swap`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub swap: Option<SwapReport>,
    /// Answer to `stop`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub stopped: Option<StopReport>,
}

impl Response {
    /// A failure response.
    pub fn error(msg: impl Into<String>) -> Self {
        Self {
            ok: false,
            error: Some(msg.into()),
            ..Self::default()
        }
    }
}

/// The supervisor's view of the process set.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct StatusReport {
    /// Instance name.
    pub instance: String,
    /// PID of the supervisor.
    pub supervisor_pid: u32,
    /// `launching`, `up`, `stopping` or `stopped`.
    pub phase: String,
    /// Time since the supervisor started, s.
    pub uptime_s: f64,
    /// One row per manifest entry, in start order.
    pub processes: Vec<ProcessReport>,
    /// Latest bus statistics, when the bus publishes them.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub bus: Option<BusReport>,
    /// Motion last applied by gait, when it publishes foot targets.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub motion: Option<MotionReport>,
    /// Every joint's measured position, when the bus publishes feedback.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub joints: Option<JointsReport>,
}

/// The joints as the servos last reported them (the bus's position reads).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct JointsReport {
    /// Joint angle θ of joint j of leg i at `[i][j]` (legs 1..6, joints 1..5), degrees;
    /// `None` for a servo never read.
    pub angles_deg: Vec<Vec<Option<f64>>>,
    /// Joints with a reading.
    pub read: usize,
    /// Age of the oldest reading among them, ms (with sync reads every reading is at most a
    /// cycle old; with the thesis protocol's two reads a cycle, about 150 ms).
    pub oldest_ms: Option<f64>,
    /// How well the servos follow their targets over the last seconds.
    #[serde(default)]
    pub tracking: Option<TrackingReport>,
}

/// Tracking error: every position read in the window against the target last written to the
/// same servo, in servo degrees, while the bus was running. A servo that keeps up trails
/// its target by about its speed times one write interval (a few degrees while walking).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TrackingReport {
    /// Readings in the window.
    pub readings: usize,
    /// Window, s.
    pub window_s: f64,
    /// Median of |position − target|, degrees.
    pub p50_deg: f64,
    /// 90th percentile, degrees.
    pub p90_deg: f64,
    /// Largest, degrees.
    pub max_deg: f64,
    /// Where the largest was: leg 1..6, joint 1..5.
    pub worst: (usize, usize),
}

/// One row of the process table.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ProcessReport {
    /// Entry name.
    pub name: String,
    /// PID of the current instance.
    pub pid: Option<u32>,
    /// Supervisor-side state (`starting`, `ready`, `running`, `backoff`, `stopping`,
    /// `stopped`, `failed`).
    pub state: String,
    /// Restarts so far.
    pub restarts: u32,
    /// Time since the current instance was started, s.
    pub uptime_s: Option<f64>,
    /// Time since its last heartbeat, ms.
    pub heartbeat_age_ms: Option<f64>,
    /// Three heartbeats or more missed ([`STALE_AFTER`]): the process is stopped, hung or
    /// starved, and what the table shows of it is old. The supervisor acts later, at
    /// `launch.heartbeat_timeout_ms`.
    #[serde(default)]
    pub stale: bool,
    /// Heartbeat rate, Hz.
    pub heartbeat_hz: Option<f64>,
    /// State the process last reported in its heartbeat.
    pub reported: Option<String>,
    /// Rates of the messages the process publishes (topic → Hz), from their sequence numbers.
    #[serde(default)]
    pub rates: BTreeMap<String, f64>,
    /// Errors the process reported in its last heartbeat.
    #[serde(default)]
    pub errors: Option<u64>,
    /// How the previous instance ended.
    pub last_exit: Option<String>,
    /// PID of the instance being swapped in.
    pub swap_pid: Option<u32>,
    /// Executable.
    pub program: String,
    /// Last noteworthy event.
    pub message: Option<String>,
}

/// A process whose last heartbeat is older than this (three heartbeat periods) is shown
/// stale, and so are bus statistics this old (issue 25: a bus stopped by SIGSTOP showed
/// `running` with its last figures until the heartbeat timeout killed it).
pub const STALE_AFTER: std::time::Duration =
    std::time::Duration::from_nanos(3 * shm_types::ipc::HEARTBEAT_PERIOD_NS);

/// Whether something last heard of `age_ms` ago is stale ([`STALE_AFTER`]).
pub fn is_stale(age_ms: Option<f64>) -> bool {
    age_ms.is_some_and(|a| a > STALE_AFTER.as_secs_f64() * 1e3)
}

/// Bus statistics as shown in the status.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct BusReport {
    /// What the bus does with the servos (`waiting`, `running`, `holding`, `motors_off`,
    /// `link_down`: no servo answers or the port failed; the bus reopens it).
    pub state: String,
    /// Full-update cycles completed.
    pub cycles: u64,
    /// Last full-update cycle, ms.
    pub cycle_ms: f64,
    /// Mean full-update cycle, ms.
    pub cycle_mean_ms: f64,
    /// Cycles per second.
    pub cycle_hz: Option<f64>,
    /// Age of the newest statistics, ms.
    pub age_ms: Option<f64>,
    /// No statistics for [`STALE_AFTER`] or longer (the bus publishes them every cycle):
    /// the figures above are old.
    #[serde(default)]
    pub stale: bool,
    /// Input-to-wire latency, median, ms.
    pub latency_p50_ms: Option<f64>,
    /// Input-to-wire latency, 99th percentile, ms.
    pub latency_p99_ms: Option<f64>,
    /// Fault counters (CRC errors, timeouts, clamps, ...), name → count.
    pub faults: BTreeMap<String, u64>,
    /// Bus IDs of the servos the bus has marked offline (docs/RELIABILITY.md).
    #[serde(default)]
    pub servos_offline: Vec<u8>,
    /// Bus IDs of the servos whose last response reported a protection trip (error 2:
    /// over-current or over-temperature, motor off until the bus re-enables it); the bus's
    /// heartbeat is `degraded` meanwhile.
    #[serde(default)]
    pub servos_tripped: Vec<u8>,
}

/// Motion as last applied by gait (from its foot targets).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct MotionReport {
    /// Gait name.
    pub gait: String,
    /// Forward speed, m/s.
    pub vx_mps: f64,
    /// Leftward speed, m/s.
    pub vy_mps: f64,
    /// Turning rate, rad/s.
    pub yaw_rate_radps: f64,
    /// Odometry: distance walked forward since gait started, m.
    pub x_m: f64,
    /// Odometry: distance walked left, m.
    pub y_m: f64,
    /// Odometry: heading change, rad.
    pub yaw_rad: f64,
    /// Age of the newest foot targets, ms.
    pub age_ms: Option<f64>,
}

/// Result of a completed swap.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct SwapReport {
    /// Entry name.
    pub name: String,
    /// PID of the replaced instance (none if nothing was running).
    pub old_pid: Option<u32>,
    /// PID of the new instance.
    pub new_pid: u32,
}

/// Result of a stop.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct StopReport {
    /// `stopped`, or `launch-failed: <reason>`.
    pub outcome: String,
}

/// A failed exchange with a supervisor.
#[derive(Debug)]
#[non_exhaustive]
pub enum ClientError {
    /// No supervisor listens at the path (not running, or another instance name).
    NotRunning(PathBuf),
    /// Socket I/O failed.
    Io(io::Error),
    /// The answer was not a valid response line.
    BadResponse(String),
    /// The supervisor refused the request.
    Refused(String),
}

impl fmt::Display for ClientError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            ClientError::NotRunning(p) => {
                write!(f, "no supervisor is listening at {}", p.display())
            }
            ClientError::Io(e) => write!(f, "control socket: {e}"),
            ClientError::BadResponse(l) => write!(f, "malformed response from supervisor: {l}"),
            ClientError::Refused(e) => write!(f, "{e}"),
        }
    }
}

impl std::error::Error for ClientError {
    fn source(&self) -> Option<&(dyn std::error::Error + 'static)> {
        match self {
            ClientError::Io(e) => Some(e),
            _ => None,
        }
    }
}

impl From<io::Error> for ClientError {
    fn from(e: io::Error) -> Self {
        ClientError::Io(e)
    }
}

/// A connection to a supervisor's control socket.
#[derive(Debug)]
pub struct Client {
    reader: BufReader<UnixStream>,
    writer: UnixStream,
}

impl Client {
    /// Connects to the socket at `path`. `timeout` bounds each read and write (a swap can
    /// take the new instance's ready timeout plus the old one's stop timeout).
    ///
    /// # Errors
    /// [`ClientError::NotRunning`] if nothing listens there, else [`ClientError::Io`].
    pub fn connect(path: &Path, timeout: Duration) -> Result<Self, ClientError> {
        let stream = UnixStream::connect(path).map_err(|e| match e.kind() {
            io::ErrorKind::NotFound | io::ErrorKind::ConnectionRefused => {
                ClientError::NotRunning(path.to_owned())
            }
            _ => ClientError::Io(e),
        })?;
        stream.set_read_timeout(Some(timeout))?;
        stream.set_write_timeout(Some(timeout))?;
        let writer = stream.try_clone()?;
        Ok(Self {
            reader: BufReader::new(stream),
            writer,
        })
    }

    /// Sends one request and reads its response (which may report a failure: see
    /// [`Client::call`] for a `Result` of the success).
    ///
    /// # Errors
    /// I/O errors and malformed responses.
    pub fn request(&mut self, req: &Request) -> Result<Response, ClientError> {
        let mut line =
            serde_json::to_string(req).map_err(|e| ClientError::BadResponse(e.to_string()))?;
        line.push('\n');
        self.writer.write_all(line.as_bytes())?;
        let line = read_line(&mut self.reader)?
            .ok_or_else(|| ClientError::BadResponse("connection closed".into()))?;
        serde_json::from_str(&line).map_err(|e| ClientError::BadResponse(format!("{e}: {line}")))
    }

    /// Sends one request; a response with `ok: false` becomes [`ClientError::Refused`].
    ///
    /// # Errors
    /// As [`Client::request`], plus refusals.
    pub fn call(&mut self, req: &Request) -> Result<Response, ClientError> {
        let r = self.request(req)?;
        if r.ok {
            Ok(r)
        } else {
            Err(ClientError::Refused(
                r.error.unwrap_or_else(|| "request refused".into()),
            ))
        }
    }

    /// The process table.
    ///
    /// # Errors
    /// As [`Client::call`].
    pub fn status(&mut self) -> Result<StatusReport, ClientError> {
        self.call(&Request::Status)?
            .status
            .ok_or_else(|| ClientError::BadResponse("status response without status".into()))
    }

    /// Swaps entry `name` make-before-break and waits for the result.
    ///
    /// # Errors
    /// As [`Client::call`]; a failed swap is [`ClientError::Refused`] with the reason.
    pub fn swap(
        &mut self,
        name: &str,
        exec: Option<PathBuf>,
        args: Option<Vec<String>>,
    ) -> Result<SwapReport, ClientError> {
        self.call(&Request::Swap {
            name: name.to_owned(),
            exec,
            args,
        })?
        .swap
        .ok_or_else(|| ClientError::BadResponse("swap response without result".into()))
    }

    /// Stops the supervisor and waits until every process has exited.
    ///
    /// # Errors
    /// As [`Client::call`].
    pub fn stop(&mut self) -> Result<StopReport, ClientError> {
        self.call(&Request::Stop)?
            .stopped
            .ok_or_else(|| ClientError::BadResponse("stop response without result".into()))
    }
}

/// Reads one `\n`-terminated line of at most [`MAX_LINE`] bytes. `Ok(None)` at end of
/// stream.
///
/// # Errors
/// `InvalidData` for an over-long or non-UTF-8 line, and I/O errors.
pub(crate) fn read_line<R: BufRead>(r: &mut R) -> io::Result<Option<String>> {
    let mut buf = Vec::new();
    let n = r.take(MAX_LINE as u64 + 1).read_until(b'\n', &mut buf)?;
    if n == 0 {
        return Ok(None);
    }
    if buf.last() != Some(&b'\n') {
        if buf.len() > MAX_LINE {
            return Err(io::Error::new(
                io::ErrorKind::InvalidData,
                format!("line longer than {MAX_LINE} bytes"),
            ));
        }
        // Last line without a newline at end of stream: accept it.
    } else {
        buf.pop();
    }
    String::from_utf8(buf)
        .map(Some)
        .map_err(|_| io::Error::new(io::ErrorKind::InvalidData, "line is not UTF-8"))
}

/// The wire form of every request: all fields optional, none unknown.
#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawRequest {
    cmd: String,
    name: Option<String>,
    exec: Option<PathBuf>,
    args: Option<Vec<String>>,
}

/// Parses one request line.
///
/// # Errors
/// A message naming what is wrong (for the error response).
pub fn parse_request(line: &str) -> Result<Request, String> {
    let raw: RawRequest =
        serde_json::from_str(line.trim()).map_err(|e| format!("bad request: {e}"))?;
    let only_cmd = raw.name.is_none() && raw.exec.is_none() && raw.args.is_none();
    match raw.cmd.as_str() {
        "status" if only_cmd => Ok(Request::Status),
        "stop" if only_cmd => Ok(Request::Stop),
        "status" | "stop" => Err(format!("bad request: `{}` takes no fields", raw.cmd)),
        "swap" => Ok(Request::Swap {
            name: raw
                .name
                .ok_or_else(|| "bad request: `swap` needs `name`".to_owned())?,
            exec: raw.exec,
            args: raw.args,
        }),
        other => Err(format!(
            "bad request: unknown command `{other}` (status, swap, stop)"
        )),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn requests_round_trip_and_reject_unknowns() {
        assert_eq!(parse_request(r#"{"cmd":"status"}"#), Ok(Request::Status));
        assert_eq!(
            parse_request(r#"{"cmd":"swap","name":"teleop"}"#),
            Ok(Request::Swap {
                name: "teleop".into(),
                exec: None,
                args: None
            })
        );
        let req = Request::Swap {
            name: "teleop".into(),
            exec: Some("/opt/hexapod".into()),
            args: Some(vec!["proc".into(), "teleop".into()]),
        };
        let line = serde_json::to_string(&req).unwrap();
        assert_eq!(parse_request(&line), Ok(req));
        assert!(parse_request(r#"{"cmd":"reboot"}"#).is_err());
        assert!(parse_request(r#"{"cmd":"status","x":1}"#).is_err());
        assert!(parse_request(r#"{"cmd":"swap"}"#).is_err());
        assert!(parse_request("not json").is_err());
    }

    #[test]
    fn line_reader_limits_length() {
        let mut ok = io::Cursor::new(b"abc\ndef".to_vec());
        assert_eq!(read_line(&mut ok).unwrap().as_deref(), Some("abc"));
        assert_eq!(read_line(&mut ok).unwrap().as_deref(), Some("def"));
        assert_eq!(read_line(&mut ok).unwrap(), None);
        let mut long = io::Cursor::new(vec![b'x'; MAX_LINE + 10]);
        assert_eq!(
            read_line(&mut long).unwrap_err().kind(),
            io::ErrorKind::InvalidData
        );
        let mut bad = io::Cursor::new(vec![0xff, b'\n']);
        assert!(read_line(&mut bad).is_err());
    }
}

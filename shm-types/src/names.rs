//! Topics, instance names and the service names built from them.
//!
//! Every service lives under `hexapod/<instance>/`: `hexapod/main/joint_targets` carries the
//! joint targets of the default instance, `hexapod/main/joint_targets/event` wakes whoever waits
//! for them. Two process sets with different instance names share no service, which is how the
//! tests run many process sets in parallel on one machine.

use core::fmt;

/// First element of every service name.
pub const SERVICE_PREFIX: &str = "hexapod";
/// Instance name used when none is given.
pub const DEFAULT_INSTANCE: &str = "main";
/// Environment variable a process may read its instance name from.
pub const INSTANCE_ENV: &str = "HEXAPOD_INSTANCE";
/// Last element of an event (wake-up) service name.
pub const EVENT_SUFFIX: &str = "event";
/// Longest instance name, in bytes.
pub const INSTANCE_MAX_LEN: usize = 32;

/// Topic suffixes of the service names.
pub mod suffix {
    /// Suffix of the [`TeleopCommand`](crate::TeleopCommand) service.
    pub const TELEOP_COMMAND: &str = "teleop_command";
    /// Suffix of the [`FootTargets`](crate::FootTargets) service.
    pub const FOOT_TARGETS: &str = "foot_targets";
    /// Suffix of the [`JointTargets`](crate::JointTargets) service.
    pub const JOINT_TARGETS: &str = "joint_targets";
    /// Suffix of the [`ServoFeedback`](crate::ServoFeedback) service.
    pub const SERVO_FEEDBACK: &str = "servo_feedback";
    /// Suffix of the [`BusStats`](crate::BusStats) service.
    pub const BUS_STATS: &str = "bus_stats";
    /// Suffix of the [`Heartbeat`](crate::Heartbeat) service.
    pub const HEARTBEAT: &str = "heartbeat";
    /// Suffix of the [`LogLine`](crate::LogLine) service.
    pub const LOG: &str = "log";
    /// Suffix of the [`GaitState`](crate::GaitState) service.
    pub const GAIT_STATE: &str = "gait/state";
    /// Suffix of the [`SimTruth`](crate::SimTruth) service (simulation only).
    pub const SIM_TRUTH: &str = "sim/truth";
    /// Suffix of the [`Imu`](crate::Imu) service.
    pub const IMU: &str = "imu";
}

/// One publish-subscribe topic of the process graph; each has one message type.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Topic {
    /// [`TeleopCommand`](crate::TeleopCommand), teleop -> gait.
    TeleopCommand,
    /// [`FootTargets`](crate::FootTargets), gait -> ik.
    FootTargets,
    /// [`JointTargets`](crate::JointTargets), ik -> bus.
    JointTargets,
    /// [`ServoFeedback`](crate::ServoFeedback), bus -> anyone.
    ServoFeedback,
    /// [`BusStats`](crate::BusStats), bus -> supervisor, teleop status, benches.
    BusStats,
    /// [`Heartbeat`](crate::Heartbeat), every process -> supervisor.
    Heartbeat,
    /// [`LogLine`](crate::LogLine), every process -> web (the Foxglove `/log` channel, MCAP).
    Log,
    /// [`GaitState`](crate::GaitState), gait -> the gait process taking over (swap).
    GaitState,
    /// [`SimTruth`](crate::SimTruth), servo-sim -> observers only (simulation ground truth).
    SimTruth,
    /// [`Imu`](crate::Imu), servo-sim or an IMU driver -> anyone.
    Imu,
}

impl Topic {
    /// Every topic.
    pub const ALL: [Topic; 10] = [
        Topic::TeleopCommand,
        Topic::FootTargets,
        Topic::JointTargets,
        Topic::ServoFeedback,
        Topic::BusStats,
        Topic::Heartbeat,
        Topic::Log,
        Topic::GaitState,
        Topic::SimTruth,
        Topic::Imu,
    ];

    /// The service name suffix, one of [`suffix`].
    pub const fn suffix(self) -> &'static str {
        match self {
            Topic::TeleopCommand => suffix::TELEOP_COMMAND,
            Topic::FootTargets => suffix::FOOT_TARGETS,
            Topic::JointTargets => suffix::JOINT_TARGETS,
            Topic::ServoFeedback => suffix::SERVO_FEEDBACK,
            Topic::BusStats => suffix::BUS_STATS,
            Topic::Heartbeat => suffix::HEARTBEAT,
            Topic::Log => suffix::LOG,
            Topic::GaitState => suffix::GAIT_STATE,
            Topic::SimTruth => suffix::SIM_TRUTH,
            Topic::Imu => suffix::IMU,
        }
    }
}

impl fmt::Display for Topic {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.suffix())
    }
}

/// Why a string is not a valid instance name.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[non_exhaustive]
pub enum InstanceNameError {
    /// The name is empty.
    Empty,
    /// The name is longer than [`INSTANCE_MAX_LEN`] bytes.
    TooLong {
        /// Its length in bytes.
        len: usize,
    },
    /// The name (from the environment) is not valid UTF-8.
    NotUtf8,
    /// The name contains a byte other than ASCII letters, digits, `-`, `_` and `.`.
    InvalidByte {
        /// Byte offset of the first offending byte.
        index: usize,
        /// The byte.
        byte: u8,
    },
}

impl fmt::Display for InstanceNameError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            InstanceNameError::Empty => f.write_str("instance name is empty"),
            InstanceNameError::NotUtf8 => f.write_str("instance name is not valid UTF-8"),
            InstanceNameError::TooLong { len } => write!(
                f,
                "instance name is {len} bytes long, at most {INSTANCE_MAX_LEN} are allowed"
            ),
            InstanceNameError::InvalidByte { index, byte } => write!(
                f,
                "instance name has byte 0x{byte:02x} at offset {index}; only ASCII letters, \
                 digits, '-', '_' and '.' are allowed"
            ),
        }
    }
}

impl core::error::Error for InstanceNameError {}

/// A validated instance name: 1..=32 bytes of ASCII letters, digits, `-`, `_`, `.`.
///
/// Stored inline (no allocation), so it is `Copy` and usable without std.
#[derive(Clone, Copy, PartialEq, Eq, Hash)]
pub struct Instance {
    bytes: [u8; INSTANCE_MAX_LEN],
    len: u8,
}

impl Instance {
    /// The default instance, [`DEFAULT_INSTANCE`].
    pub const DEFAULT: Instance = match Instance::new(DEFAULT_INSTANCE) {
        Ok(i) => i,
        Err(_) => panic!("DEFAULT_INSTANCE is a valid instance name"),
    };

    /// Validates `name` as an instance name.
    ///
    /// # Errors
    /// [`InstanceNameError`] when `name` is empty, too long or has a forbidden byte.
    pub const fn new(name: &str) -> Result<Instance, InstanceNameError> {
        let src = name.as_bytes();
        if src.is_empty() {
            return Err(InstanceNameError::Empty);
        }
        if src.len() > INSTANCE_MAX_LEN {
            return Err(InstanceNameError::TooLong { len: src.len() });
        }
        let mut bytes = [0u8; INSTANCE_MAX_LEN];
        let mut i = 0;
        while i < src.len() {
            let b = src[i];
            if !(b.is_ascii_alphanumeric() || b == b'-' || b == b'_' || b == b'.') {
                return Err(InstanceNameError::InvalidByte { index: i, byte: b });
            }
            bytes[i] = b;
            i += 1;
        }
        Ok(Instance {
            bytes,
            len: src.len() as u8,
        })
    }

    /// The name.
    pub fn as_str(&self) -> &str {
        // Only ASCII is ever stored, so this is always valid UTF-8.
        core::str::from_utf8(&self.bytes[..usize::from(self.len)]).unwrap_or("")
    }

    /// The publish-subscribe service name of `topic`: `hexapod/<instance>/<suffix>`.
    pub fn service_name(&self, topic: Topic) -> ServiceNameBuf {
        let mut buf = ServiceNameBuf::new();
        buf.push(SERVICE_PREFIX);
        buf.push("/");
        buf.push(self.as_str());
        buf.push("/");
        buf.push(topic.suffix());
        buf
    }

    /// The event service name that wakes readers of `topic`:
    /// `hexapod/<instance>/<suffix>/event`.
    pub fn event_service_name(&self, topic: Topic) -> ServiceNameBuf {
        let mut buf = self.service_name(topic);
        buf.push("/");
        buf.push(EVENT_SUFFIX);
        buf
    }
}

impl Default for Instance {
    fn default() -> Self {
        Instance::DEFAULT
    }
}

impl fmt::Debug for Instance {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_tuple("Instance").field(&self.as_str()).finish()
    }
}

impl fmt::Display for Instance {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.as_str())
    }
}

impl core::str::FromStr for Instance {
    type Err = InstanceNameError;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        Instance::new(s)
    }
}

/// Capacity of [`ServiceNameBuf`]: prefix, the longest instance, the longest suffix and the
/// event suffix, with separators.
pub const SERVICE_NAME_CAPACITY: usize =
    SERVICE_PREFIX.len() + 1 + INSTANCE_MAX_LEN + 1 + 16 + 1 + EVENT_SUFFIX.len();

/// A service name built by [`Instance::service_name`], stored inline.
#[derive(Clone, Copy, PartialEq, Eq, Hash)]
pub struct ServiceNameBuf {
    bytes: [u8; SERVICE_NAME_CAPACITY],
    len: u8,
}

impl ServiceNameBuf {
    const fn new() -> Self {
        Self {
            bytes: [0; SERVICE_NAME_CAPACITY],
            len: 0,
        }
    }

    /// Appends `s`; the capacity covers every name this module builds (unit-tested), so the
    /// truncation branch is never taken.
    fn push(&mut self, s: &str) {
        let start = usize::from(self.len);
        let n = s.len().min(SERVICE_NAME_CAPACITY - start);
        self.bytes[start..start + n].copy_from_slice(&s.as_bytes()[..n]);
        self.len = (start + n) as u8;
    }

    /// The name.
    pub fn as_str(&self) -> &str {
        // Built from ASCII pieces only.
        core::str::from_utf8(&self.bytes[..usize::from(self.len)]).unwrap_or("")
    }
}

impl AsRef<str> for ServiceNameBuf {
    fn as_ref(&self) -> &str {
        self.as_str()
    }
}

impl fmt::Debug for ServiceNameBuf {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        fmt::Debug::fmt(self.as_str(), f)
    }
}

impl fmt::Display for ServiceNameBuf {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.as_str())
    }
}

/// The publish-subscribe service name of `topic` in `instance` (see [`Instance::service_name`]).
pub fn service_name(instance: &Instance, topic: Topic) -> ServiceNameBuf {
    instance.service_name(topic)
}

/// The wake-up event service name of `topic` in `instance` (see
/// [`Instance::event_service_name`]).
pub fn event_service_name(instance: &Instance, topic: Topic) -> ServiceNameBuf {
    instance.event_service_name(topic)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn service_names_live_under_the_instance() {
        let main = Instance::default();
        assert_eq!(main.as_str(), "main");
        assert_eq!(
            service_name(&main, Topic::JointTargets).as_str(),
            "hexapod/main/joint_targets"
        );
        assert_eq!(
            event_service_name(&main, Topic::FootTargets).as_str(),
            "hexapod/main/foot_targets/event"
        );
        let t = Instance::new("test-4711.3").unwrap();
        assert_eq!(
            t.service_name(Topic::TeleopCommand).as_str(),
            "hexapod/test-4711.3/teleop_command"
        );
    }

    #[test]
    fn every_name_fits_without_truncation() {
        let longest = Instance::new(&"x".repeat(INSTANCE_MAX_LEN)).unwrap();
        for topic in Topic::ALL {
            let expected = std::format!("hexapod/{}/{}/event", longest, topic.suffix());
            assert_eq!(longest.event_service_name(topic).as_str(), expected);
            assert!(topic.suffix().len() <= 16);
        }
    }

    #[test]
    fn distinct_topics_and_instances_give_distinct_names() {
        let a = Instance::new("a").unwrap();
        let b = Instance::new("b").unwrap();
        let mut names = std::vec::Vec::new();
        for inst in [a, b] {
            for topic in Topic::ALL {
                names.push(inst.service_name(topic));
                names.push(inst.event_service_name(topic));
            }
        }
        let n = names.len();
        names.sort_by(|x, y| x.as_str().cmp(y.as_str()));
        names.dedup();
        assert_eq!(names.len(), n);
    }

    #[test]
    fn bad_instance_names_are_rejected_with_a_reason() {
        assert_eq!(Instance::new(""), Err(InstanceNameError::Empty));
        assert_eq!(
            Instance::new(&"y".repeat(33)),
            Err(InstanceNameError::TooLong { len: 33 })
        );
        assert_eq!(
            Instance::new("a/b"),
            Err(InstanceNameError::InvalidByte {
                index: 1,
                byte: b'/'
            })
        );
        assert_eq!(
            Instance::new("ü"),
            Err(InstanceNameError::InvalidByte {
                index: 0,
                byte: 0xc3
            })
        );
        assert!("main".parse::<Instance>().is_ok());
        assert!(" main".parse::<Instance>().is_err());
    }
}

//! Typed configuration of the robot and the real-time set-up of a process.

//! Servo set-up tools over a serial line: what the owner of a real robot needs before the
//! controller can run, and what helps when a servo misbehaves (`hexapod servo ...`).
//!
//! ```text
//!  cli      hexapod servo scan | info | get | set | set-id | set-baud | move | monitor | assign-ids
//!   │        (parses, prints; `step` and `spline` are the simulator's offline tools, included)
//!  ops      typed reads and writes, verified EEPROM changes, scan, move, sample, assign one
//!   │
//!  link     ServoLink: the bus's own SerialLine (same exclusive open, same lock), the gap
//!   │        and busy-time rules, deadlines, retries
//!  exchange one request and its answer, sans-IO: echo check, servo_fw Receiver, verdict
//!  regs     register names, typed values from text (the firmware's range checks), units
//! ```
//!
//! Frames are built and parsed by `servo_fw::protocol` and values by
//! `servo_fw::registers`, the firmware's own codec: the tools refuse what a servo would
//! refuse, before sending. Every failure says what happened: no echo (adapter), a collision,
//! no answer, a damaged answer (CRC), the servo's error codes (1 CRC error in the request,
//! 2 protection tripped, 3 invalid request), a port held by a running bus.
//!
//! # New servos
//!
//! Thirty new servos answer to ID 1 at 9600 bit/s (the factory settings). `hexapod servo
//! assign-ids` asks for one servo at a time in bus order (leg 1 joint 1 first,
//! `RobotConfig::joints_in_bus_order`), finds it at any ID and baud rate, and gives it the
//! configured ID (1..30 by default) and the bus baud rate (`bus.baud`), each read back after
//! the change. With more than one servo connected it refuses (two servos at one ID answer at
//! once, a damaged answer).

pub mod calibrate;
pub mod cli;
pub mod exchange;
pub mod link;
pub mod ops;
pub mod regs;

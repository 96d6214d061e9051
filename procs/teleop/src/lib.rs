//! Network input: the teleop TCP server that turns a PC's lines into `TeleopCommand`s, and
//! the PC remote client (thesis 6.4, ARCHITECTURE.md section 9).
//!
//! ```text
//!  PC remote ──TCP, JSON lines──▶ Server ──Session──▶ CommandSink ──iceoryx2──▶ gait
//!  (remote.rs)  ◀──status lines── (server.rs)  (session.rs, protocol.rs)   (process.rs)
//! ```
//!
//! The parts, from the bytes up:
//! - [`protocol`]: the line format, its validation against the configured limits, and the
//!   robot's error, notice and status lines. Pure functions.
//! - [`session`]: one connection as a state machine fed with bytes and their arrival time:
//!   line framing with a length limit (a 1 MB line costs nothing and is refused once), a
//!   token-bucket flood limit, the `hello` token handshake, and a counter for every kind of
//!   rejected line. No socket, no clock.
//! - [`server`]: the TCP shell around sessions. One controlling client; a second one is
//!   refused (or takes over when configured), except that a client which has not driven yet
//!   (no correct hello, no accepted command) is replaced by the next (notice `replaced`), so
//!   silent connections cannot hold the slot. `SO_REUSEPORT`, so a new teleop instance can
//!   listen on the same port before the old one stops: the port survives a hot swap.
//! - [`port_claim`]: the port belongs to one instance (two process sets configured with one
//!   port are refused, not split); its own successor in a hot swap shares it.
//! - [`process`]: `hexapod proc teleop`, the server wired to iceoryx2, plus the demo path
//!   source ([`demo`]) for `hexapod run --demo square`.
//! - [`remote`]: `hexapod remote HOST:PORT`, the terminal remote (crossterm; the mouse vector
//!   from the terminal centre sets the velocity, keys the body pose) and the script runner.
//!
//! Bad input never changes the robot's command: the robot keeps the last valid command until
//! the gait's watchdog (default 250 ms) ramps it to a stop.

pub mod cli;
pub mod demo;
pub mod node;
pub mod port_claim;
pub mod process;
pub mod protocol;
pub mod remote;
pub mod server;
pub mod session;
mod status;

//! Thirty simulated servos (servo-fw + plant model) on a pseudo-terminal.

pub mod plant;
pub mod pty;
pub mod rng;

//! Thirty simulated servos (servo-fw + plant model) on a pseudo-terminal.

pub mod bus;
pub mod config;
pub mod plant;
pub mod pty;
pub mod rng;
pub mod step;
pub mod unit;

//! Thirty simulated servos (servo-fw + plant model) on a pseudo-terminal.

pub mod bus;
pub mod cli;
pub mod config;
pub mod eeprom;
pub mod plant;
pub mod plot;
pub mod pty;
pub mod rng;
pub mod shell;
pub mod step;
pub mod unit;

//! Thirty simulated servos (servo-fw + plant model) on a pseudo-terminal.

//! Simulated servos for the hexapod: the unchanged `servo-fw` firmware, thirty instances of
//! it, each against a physical model of its RDS3225 servo, on one simulated 1-wire bus behind
//! a pseudo-terminal. The host side (the bus scheduler) opens the pty's slave like a real
//! serial port and cannot tell the difference, down to the echo of its own bytes, the byte
//! timing at the baud rate, the response delays, the frames lost to a busy servo, and a
//! servo that trips its current protection.
//!
//! ```text
//!  host ──serialport──► LINK ─► /dev/pts/N ══ master ══► shell (real clock)
//!                                                          │ feed_host_bytes / advance / pop_wire_byte
//!                                                          ▼
//!                                     BusSim (sans-IO, virtual µs, deterministic)
//!                                  ┌────────┬────────┬─────┴──┬────────┐
//!                                  SimServo SimServo   …      SimServo      × 30
//!                                  │ servo_fw::Servo  (receiver, registers, PID, profile,
//!                                  │                   calibration, protection, busy rule)
//!                                  │ plant::Plant     (motor, H-bridge, gearbox, friction,
//!                                  │                   stops, heating)
//!                                  └ plant::Potentiometer (non-linear, 12-bit ADC)
//! ```
//!
//! # Parts
//!
//! | module | what |
//! |---|---|
//! | [`plant`] | the physical model of one servo, pure and fixed-step; its parameters and their sources |
//! | [`unit`] | [`unit::SimServo`]: firmware + plant, the control loop's sampling and zero-order hold |
//! | [`bus`] | [`bus::BusSim`]: the servos on one wire in virtual time: pacing, echo, collisions, baud rates |
//! | [`body`] | the robot's rigid body under the servos (`[sim] physics`): motor torques in, joint angles out, ground truth, simulated IMU |
//! | [`step`] | one servo's step response through real request frames (thesis fig. 2.7) |
//! | [`shell`] | the real-time loop: `BusSim` against the monotonic clock behind the [`pty`] |
//! | [`config`] | [`config::SimConfig`] (serde, validated), [`config::PlantFile`] |
//! | [`eeprom`] | where each servo keeps its ID and baud rate: memory or a file |
//! | [`cli`] | `hexapod proc servo-sim`, `hexapod servo step`, `hexapod servo spline` |
//! | [`plot`] | PNG plots of step responses |
//! | [`rng`] | the seeded generator of the servo-to-servo variation |
//! | [`faults`] | seeded fault injection on the wire: bit errors, lost bytes, noise bursts, dead servos, brown-outs, a stuck line |
//!
//! # Determinism
//!
//! Everything below the shell is sans-IO: time comes in as an argument, nothing reads a clock
//! or an OS random source, and every difference between servos (potentiometer characteristic,
//! control-loop phase) is drawn from the configuration's seed. The same host bytes fed at the
//! same virtual times give the same wire bytes at the same times, so recorded host traffic can
//! be replayed against [`bus::BusSim`] and its responses compared byte for byte.
//!
//! # The model against the thesis
//!
//! The parameters ([`plant::MotorParams::rds3225`]) come from the RDS3225 data sheet (0.13 s/60°
//! at 6 V, 25 kg·cm class) where it pins them down; the winding resistance and the inertia were
//! then chosen so that the firmware's PID, whose error is in volts at the ADC input (see
//! `servo_fw::pid`), reproduces thesis fig. 2.7 in a 90° step with the target streamed every
//! 10 ms: peak current 2.03 A at K_P = 4, 2.48 A at K_P = 5.1 (the highest gain that stays
//! under the 2.5 A limit, as the thesis found), over 2.5 A from K_P ≈ 5.3, where the
//! firmware's protection trips. With that error unit the loop is soft (2.5 V/rad at K_P = 4):
//! the step reaches 90 % in 0.71 s and stops about 2° short of the target where the gear
//! friction holds it, since K_I = 0.0001 /s integrates nothing. The `step` module's tests pin
//! these numbers.
//!
//! # Limits of the model
//!
//! The winding inductance, the PWM ripple, backlash and the potentiometer's noise are not
//! modelled; the current sense reads the magnitude of the averaged current.

pub mod body;
pub mod bus;
pub mod cli;
pub mod config;
pub mod eeprom;
pub mod faults;
pub mod plant;
pub mod plot;
pub mod pty;
pub mod rng;
pub mod shell;
pub mod step;
pub mod unit;

//! Servo firmware logic and the wire protocol codec (no_std, no alloc).
//!
//! The thesis replaced the electronics of each RDS3225 servo with its own board (SAMD09/SAMD11,
//! Cortex-M0+) and firmware (chapter 2). This crate is that firmware's logic, written so that
//! the same code runs on the chip, inside the servo simulator (30 instances against a physical
//! model) and in tests. It is sans-IO: bytes, ADC samples and time come in as arguments, the
//! motor voltage and the response frames go out as return values.
//!
//! | module | thesis | what |
//! |---|---|---|
//! | [`protocol`] | 2.5.1 | frames (single and sync), CRC-16/UMTS, streaming [`protocol::Receiver`]; also used by the host |
//! | [`registers`] | table 2.5 | register numbers, sizes, ranges, typed values |
//! | [`pid`] | 2.4.1, 2.4.3 | PID (eq. 2.2) with saturation and anti-windup; **units of the gains** |
//! | [`profile`] | 2.4.2 | motion profiles 0, 1, 2 (eq. 2.3–2.12) |
//! | [`limiter`] | beyond | set-point speed and acceleration limits, acceleration feed-forward (registers 26–28) |
//! | [`spline`] | 2.4.4 | not-a-knot cubic spline (eq. 2.13–2.18), solved in fixed arrays |
//! | [`calibration`] | 2.4.4 | angle ↔ ADC through the spline and its exact inverse |
//! | [`storage`] | 2.5.1 | ID and baud rate kept across power cycles |
//! | [`servo`] | all | [`Servo`]: the firmware of one servo, driven by the shell |
//!
//! # Wire format and registers
//!
//! ```text
//! request     F8 F0 08 00 | ID | R/W | LEN | REG | DATA (writes: LEN bytes) | CRC lo hi
//! response    F8 F0 08 00 | ID | ERR | LEN = data + 2 | DATA | CRC lo hi
//! sync write  F8 F0 08 00 | FE | 02  | len = N × (1 + size) | REG | (id, data) × N | CRC lo hi
//! sync read   F8 F0 08 00 | FE | 03  | N | REG | id × N | CRC lo hi
//! CRC-16/UMTS over header..data; little-endian values; f32 IEEE-754; ID FE = broadcast
//! ```
//!
//! Access bytes 2 and 3 are this project's protocol version 2 (docs/PROTOCOL.md); the
//! thesis protocol is version 1.
//!
//! | no | register | size | access | values |
//! |---|---|---|---|---|
//! | 0 | ID | 1 | rw, persistent | 0..=253 |
//! | 1 | baud rate | 1 | rw, persistent | 0 9600, 1 1M, 2 2M, 3 57600, 4 115200 |
//! | 2 | response mode | 1 | rw | 0 reads only, 1 always |
//! | 3 | present position | 2 | read-only | 0..=48496 counts = 0..360° |
//! | 4 | target position | 2 | rw | 6062 (45°) ..= 42434 (315°) |
//! | 5 | motor enable | 1 | rw | 0, 1 (1 also clears a protection trip) |
//! | 6 | profile | 1 | rw | 0 linear, 1 quadratic, 2 cubic |
//! | 7, 8, 9 | K_P, K_I, K_D | 4 | rw | f32 finite ≥ 0; V/V, 1/s, s |
//! | 10 | current | 4 | rw | f32 A: read measured, write limit (> 0) |
//! | 11 | response delay | 1 | rw | 0..=255 × 10 µs |
//! | 12 | measurement ratio | 1 | rw | 1..=255 position samples per current sample |
//! | 13 | protocol version | 1 | read-only | 2 (1: the thesis protocol; such a servo has no register 13) |
//! | 14 | temperature | 4 | read-only | f32 °C, last sample (NaN before one); extension, absent in a thesis servo |
//! | 15..=21 | calibration points | 4 | rw, staged, persistent | f32 ADC counts at 45° + 45°·k (extension) |
//! | 22 | calibration commit | 1 | rw | 1 apply and store the staged points (error 3 if not monotonic), 0 discard |
//! | 23 | position ADC | 2 | read-only | raw potentiometer sample, counts (extension) |
//! | 24, 25 | K_V, K_F | 4 | rw | f32 finite ≥ 0: velocity (V·s/rad) and friction (V) feed-forward, power-up 0 (extension) |
//! | 26 | K_A | 4 | rw | f32 finite ≥ 0: acceleration feed-forward, V·s²/rad, power-up 0 (extension) |
//! | 27, 28 | speed, acceleration limit | 4 | rw | f32 finite ≥ 0: set-point limits, rad/s and rad/s², 0 = none (power-up; extension) |
//!
//! Details and diagrams: [`protocol`], [`registers`].
//!
//! # Using it
//!
//! ```
//! use servo_fw::{Calibration, FirmwareConfig, MemStorage, Servo};
//! use servo_fw::protocol::{Request, Payload};
//! use servo_fw::registers::Register;
//!
//! let mut servo = Servo::new(MemStorage::new(), Calibration::nominal(), FirmwareConfig::default())
//!     .expect("default config is valid");
//! // The host asks servo 1 (factory ID) for its present position.
//! let mut frame = [0u8; 14];
//! let n = Request::read(1, Register::PresentPosition as u8, 2).emit(&mut frame).unwrap();
//! let mut t = 0;
//! for &b in &frame[..n] {
//!     t += 1042; // 9600 baud: one byte every 1.04 ms
//!     servo.on_rx_byte(b, t);
//! }
//! servo.control_step(t, 2048, None, None);
//! let response = servo.poll_tx(t + 1_000).expect("answered after the response delay");
//! assert_eq!(response.len(), 11);
//! ```
//!
//! # Rules the firmware keeps
//!
//! **Control.** Every T_cycle = 2.14 ms the shell calls [`Servo::control_step`] with the
//! potentiometer's ADC reading. The motion profile gives the set-point angle `p(t)`, the
//! calibration spline turns it into the ADC value to reach, and the PID turns the difference
//! (in volts at the ADC input) into the motor voltage, saturated to the 6 V supply and
//! returned in volts (PWM duty = V / supply). Gains and units: [`pid`]. The motor is off at
//! power-up ([`FirmwareConfig::motor_enabled_at_power_up`]): the host switches it on with
//! register 5, and until a target is written register 4 reads where the servo stands.
//!
//! **Move duration T.** The thesis fixes `T` for a move but not how. Here `T` is the interval
//! between the last two target writes, clamped to `[move_time_min, move_time_max]`
//! (default 2.14 ms .. 200 ms; the first write after power-up uses the maximum). When the host
//! streams targets every cycle, each move ends just as the next target arrives, so the set
//! point is continuous and lags the host by one period; an isolated write after a pause moves
//! in 200 ms. A move starts at the current set point (not the measured position), so the set
//! point never jumps; when the motor is switched on the set point starts at the measured
//! position and moves to the target (if one was written) in `move_time_max`.
//!
//! **Present position** (register 3) is the exact inverse of the calibration spline applied
//! to the last ADC sample (safeguarded Newton), in counts of 48496 per turn; see
//! [`calibration`].
//!
//! **Busy time** (ARCHITECTURE.md 7). After processing a frame addressed to it (its ID or
//! broadcast) the servo is busy for 5 ms after a write to register 4 (whatever its outcome) and
//! 2 ms after any other frame ([`FirmwareConfig::busy_target_us`], `busy_other_us`), counted
//! from the frame's last byte, and [`FirmwareConfig::busy_sync_us`] (100 µs) after a sync
//! frame that lists it; it is also busy while a response waits for its delay (or its slot).
//! A frame for it that completes while busy is lost and counted ([`Counters::lost_busy`]):
//! no state change, no response. It still parses every byte, so it stays in sync; frames for
//! other servos, sync frames that do not list it, broadcast reads and other servos'
//! responses never make it busy.
//!
//! **Responses.** Reads addressed to this ID are always answered; writes only in response
//! mode 1 (register 2), where the mode after the write decides (writing 1 is acknowledged).
//! Broadcasts are never answered (broadcast writes are applied, broadcast reads ignored). In
//! mode 0 a rejected write is silent too (the host is not listening), but counted. The error
//! byte is 3 for an invalid request, else 2 while a protection trip is latched (reads still
//! carry their data), else 0. The response carries the ID the request was addressed to (also
//! when it changed the ID).
//!
//! **Sync frames** (protocol version 2, docs/PROTOCOL.md). A sync write listing this
//! servo applies its entry like a broadcast write (same value checks, never answered, in any
//! response mode). In a sync read listing it k-th (from 0) it queues its normal response,
//! due at response delay + k × slot after the request's last byte, slot = the response's
//! time on the wire + 20 µs ([`protocol::sync_slot_us`]; [`Servo::response_due_us`] tells
//! the shell when). A sync frame that breaks a rule of the extension (N = 0, a length that is
//! not whole entries, an unknown or read-only register, an ID listed twice, `FE` or `FF`
//! listed) is rejected whole by every servo ([`Counters::invalid_frames`]). Built with
//! [`FirmwareConfig::protocol`] = [`protocol::ProtocolVersion::Thesis`] the firmware is an
//! old servo: its receiver drops sync frames as impossible, and register 13 is unknown.
//!
//! **Response delay** (register 11) is in units of **10 µs** (0..2.55 ms, default 20 = 200 µs),
//! counted from the request's last byte. The thesis's prototype host needed tens of ms to turn
//! the line around in software; this project's host reads its own echo instead and does not,
//! so a fine unit is more useful than a long range.
//!
//! **Error 1 (CRC error).** A frame with a bad CRC cannot be trusted to be for us, and a
//! wrong answer collides with other traffic. The servo answers error 1 (no data) only when a
//! complete candidate frame had an intact header, this servo's exact ID (never broadcast), a
//! valid access byte and length (so its extent was known), a bad CRC, no good frame was found
//! in the same bytes, a response would have been due for it (a read, or a write in response
//! mode 1), and the servo is not busy. Such a reply makes the servo busy like any other frame.
//!
//! **Baud rate** (register 1) changes after the response to the write has been sent (at once
//! if there is none); ID and baud rate are persisted through [`Storage`] when written (a
//! failing write keeps the new value in RAM and is counted).
//!
//! **Own echo.** On the 1-wire bus the servo receives its own response. After
//! [`Servo::poll_tx`] it expects those bytes back, each within its byte slot plus half a byte
//! time, and skips them; a different byte is a collision and is counted and parsed normally.
//! A shell that does not loop the servo's bytes back works as well. Should the echo arrive
//! outside its slots, it reaches the receiver and looks like a request to this ID: with a bad
//! CRC, or even a good one (a response with one data byte has the layout of a 10-byte read).
//! A good frame equal to the last response sent, or a bad-CRC candidate with its fixed fields,
//! is ignored and counted ([`Counters::own_echo_frames`], [`Counters::own_echo_crc`]), so the
//! servo never answers itself in a loop.
//!
//! **Protection.** The current is sampled every `measurement ratio` control steps (register
//! 12, default 50, i.e. every 107 ms): [`Servo::current_sample_due`] tells the shell when.
//! A sample whose magnitude exceeds the limit (register 10 write, default 2.5 A), or a
//! temperature sample above the configured limit (70 °C), turns the motor off and latches
//! error 2. Writing 1 to register 5 clears the latch and switches the motor on again; if the
//! fault persists it trips again at the next sample.
//!
//! **Bad input.** Garbage, truncated frames, bad CRCs, impossible lengths, unknown registers,
//! wrong lengths, out-of-range values: each has a documented reaction (error 3 or silence) and
//! a counter, and changes nothing else. No input panics; numeric outputs are never NaN.
//!
//! # Testing
//!
//! Unit tests beside the code check reference values (CRC check value, golden frames written
//! by hand from the architecture document, the spline against SciPy's not-a-knot spline to
//! 1e-9, each profile's boundary conditions); `tests/firmware.rs` drives whole servos through
//! the bus rules and runs property tests on random traffic and random register writes. The
//! crate builds for `thumbv6m-none-eabi` (no `std`). Fuzz targets (cargo-fuzz) live in the
//! repository's `fuzz/`, a separate workspace, with their checks in `tests/fuzz-checks` (which
//! `cargo test` also runs on the seeds and on seeded random inputs): `receiver` (the receivers
//! of both directions and protocol versions on arbitrary bytes, and frames of every kind built
//! from the input between garbage, all of which must come out), `register_write` (arbitrary
//! writes as single frames or sync-write entries; rejected ones change nothing) and `servo`
//! (arbitrary mixes of bus bytes, sync frames, control steps, polls and time; sync reads
//! answered in their slot). On a stable toolchain:
//! `cd fuzz && RUSTC_BOOTSTRAP=1 cargo fuzz run receiver corpus/receiver seeds/receiver`.
//! Figures of the runs: docs/RELIABILITY.md.
#![cfg_attr(not(any(test, feature = "std")), no_std)]

pub mod calibration;
pub mod limiter;
pub mod pid;
pub mod profile;
pub mod protocol;
pub mod registers;
pub mod servo;
pub mod spline;
pub mod storage;

pub use calibration::{Calibration, CalibrationError, CalibrationPoint};
pub use limiter::{Limiter, Limits};
pub use pid::{FeedForward, Pid, PidGains};
pub use profile::{Move, ProfileKind};
pub use protocol::ErrorCode;
pub use registers::{Baud, Register, RegisterValue, ResponseMode};
pub use servo::{ConfigError, Counters, FirmwareConfig, Servo, Trip};
pub use storage::{CalibrationRecord, MemStorage, Persistent, Storage, StorageError};

//! The sans-IO core of the simulator: servos with their plants on one 1-wire half-duplex bus,
//! in virtual time.
//!
//! ```text
//!   feed_host_bytes(bytes, t) ──► host UART: bytes queued on the wire at the host baud,
//!                                 10 bits each, back to back after the previous one
//!                                          │
//!           ┌──────────────────── the wire (one line, everyone hears everything) ───────┐
//!           │ each byte is delivered at the end of its stop bit to                      │
//!           │   • the host (its own bytes are the 1-wire echo) ──► pop_wire_byte()       │
//!           │   • every servo whose UART runs at the byte's baud (on_rx_byte), its own   │
//!           │     response bytes included: the firmware skips its echo                   │
//!           └───────────────────────────────────────────────────────────────────────────┘
//!                                          ▲
//!   servo i: poll_tx at the end of its response delay ──► its frame on the wire at its baud
//!   servo i: control_step every 2.14 ms at its own phase (plant integrated in between)
//! ```
//!
//! [`BusSim::advance`] processes every event up to a time in time order; events at the same
//! microsecond are ordered wire bytes first (in the order they were queued), then control
//! steps, then transmissions, each by servo index. There is no clock and no random source
//! inside: the servo-to-servo variation comes from [`SimConfig::seed`], so the same host bytes
//! at the same times give the same wire bytes at the same times, byte for byte. That is what
//! lets recorded host traffic be replayed against the simulator.
//!
//! # What the bus models
//!
//! * **Pacing.** A byte takes `10 / baud` s (start, 8 data, stop bits); a burst handed over at
//!   once leaves back to back. Byte `k` of a burst that starts at `s` ends at
//!   `s + ceil((k + 1) · 10⁷ / baud)` µs, so no rounding error accumulates.
//! * **Echo.** Everything on the wire comes back to the host, its own bytes included.
//! * **Baud rates.** A servo hears only bytes sent at its current baud rate; a byte at another
//!   rate is a framing error on its UART and is counted, not delivered
//!   ([`ServoReport::baud_mismatch_bytes`]). The firmware changes its rate after the response
//!   to a baud write; the host's rate is set with [`BusSim::set_host_baud`].
//! * **Collisions.** Two transmitters whose bytes overlap in time corrupt each other: the line
//!   is idle-high and driven low, so every listener gets the wired AND of the overlapping
//!   bytes, and both are counted ([`BusStats::collisions`]). Servos do not listen before they
//!   talk; a host that keeps the firmware's timing rules never causes one.
//! * **Busy servos.** A frame that reaches a servo still processing the previous one is lost;
//!   the firmware decides and counts it (`lost_busy` in its counters).
//! * **Broken data lines.** [`BusSim::set_connected`] cuts (or restores) one servo's data
//!   line: a disconnected servo hears nothing and sends nothing, so it stops answering, while
//!   its control loop and plant run on (fault injection for replay tests).

use std::collections::{BTreeMap, VecDeque};

use servo_fw::protocol::RESPONSE_MAX_LEN;
use servo_fw::{Baud, Counters, FirmwareConfig};

use crate::body::BodyCoupling;
use crate::config::{ConfigError, SimConfig};
use crate::faults::{FaultStats, Injector, PowerEvent};
use crate::plant::Potentiometer;
use crate::rng::SplitMix64;
use crate::step::T_CYCLE_US;
use crate::unit::{SimServo, UnitSpec};

/// Who put a byte on the wire.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Source {
    /// The host (bus scheduler) on the other side of the pty.
    Host,
    /// The servo with this index on the bus (0-based, not its ID).
    Servo(usize),
}

/// One byte on the wire.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct WireByte {
    /// Start bit begins, µs of virtual time.
    pub start_us: u64,
    /// Stop bit ends (when receivers get the byte), µs.
    pub end_us: u64,
    /// The value every listener receives (the wired AND when `collided`).
    pub byte: u8,
    /// The transmitter.
    pub source: Source,
    /// Baud rate it was sent at, bit/s.
    pub baud: u32,
    /// Whether it overlapped another transmitter's byte.
    pub collided: bool,
}

/// Bus-level counters.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct BusStats {
    /// Bytes the host sent.
    pub host_bytes: u64,
    /// Bytes the servos sent.
    pub servo_bytes: u64,
    /// Bytes corrupted by overlapping transmissions (each corrupted byte counted once).
    pub collisions: u64,
    /// Host bursts fed with a time earlier than the simulation's present (sent at once).
    pub late_host_feeds: u64,
}

/// A snapshot of one servo for reports.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ServoReport {
    /// Index on the bus.
    pub index: usize,
    /// Current ID (register 0).
    pub id: u8,
    /// Current UART baud rate, bit/s.
    pub baud: u32,
    /// The firmware's counters (frames, lost while busy, responses, trips, ...).
    pub counters: Counters,
    /// Frames the firmware's receiver accepted (good CRC, any addressee).
    pub rx_frames: u64,
    /// Candidates the receiver dropped for a bad CRC (any addressee).
    pub rx_crc_errors: u64,
    /// Bytes the receiver dropped as garbage.
    pub rx_garbage: u64,
    /// Bytes sent on the wire.
    pub bytes_sent: u64,
    /// Bytes heard at another baud rate (framing errors, not delivered).
    pub baud_mismatch_bytes: u64,
    /// Whether the motor is driven.
    pub motor_enabled: bool,
    /// Whether a protection trip is latched.
    pub tripped: bool,
    /// Whether the servo has power (false while a `servo_down` fault holds it dead).
    pub powered: bool,
    /// True output angle, degrees.
    pub angle_deg: f64,
    /// Motor current, A.
    pub current_a: f64,
    /// Largest current magnitude since start, A.
    pub peak_current_a: f64,
    /// Motor temperature, °C.
    pub temperature_c: f64,
}

#[derive(Debug)]
struct Slot {
    unit: SimServo,
    next_control_us: u64,
    /// When to ask the firmware for its response (`None`: nothing pending).
    tx_poll_us: Option<u64>,
    /// End of the servo's last scheduled byte.
    tx_free_us: u64,
    bytes_sent: u64,
    baud_mismatch_bytes: u64,
    /// The servo's data line is connected (see [`BusSim::set_connected`]).
    connected: bool,
}

impl AsMut<SimServo> for Slot {
    fn as_mut(&mut self) -> &mut SimServo {
        &mut self.unit
    }
}

/// Servos and their plants on one simulated bus. See the module docs.
#[derive(Debug)]
pub struct BusSim {
    slots: Vec<Slot>,
    now_us: u64,
    host_baud: u32,
    /// Start of the host's current back-to-back burst, its baud, and bytes in it so far.
    host_burst: (u64, u32, u64),
    host_free_us: u64,
    pending: BTreeMap<(u64, u64), WireByte>,
    seq: u64,
    delivered: VecDeque<WireByte>,
    stats: BusStats,
    faults: Injector,
    /// The robot's body, when the servos drive one ([`SimConfig::body`]).
    body: Option<BodyCoupling>,
}

/// End time of byte `k` (0-based) of a burst starting at `start` at `baud`.
fn byte_end(start: u64, baud: u32, k: u64) -> u64 {
    let baud = u64::from(baud.max(1));
    start + ((k + 1) * 10_000_000).div_ceil(baud)
}

/// Start time of byte `k` of a burst starting at `start`.
fn byte_start(start: u64, baud: u32, k: u64) -> u64 {
    let baud = u64::from(baud.max(1));
    start + (k * 10_000_000).div_ceil(baud)
}

fn baud_of(bits_per_second: u32) -> Option<Baud> {
    (0..=4)
        .filter_map(Baud::from_code)
        .find(|b| b.bits_per_second() == bits_per_second)
}

/// Largest gap between two bytes of one burst ([`BusSim::next_burst_end_us`]), µs: the
/// bytes of a frame follow each other without one.
pub const BURST_GAP_US: u64 = 2;
/// Longest burst handed over at once, µs (a long frame is delivered in parts this long).
pub const BURST_MAX_US: u64 = 1_000;

/// Seed mix of the calibration-error stream ([`SimConfig::calibration_error_deg`]).
const CALIBRATION_STREAM: u64 = 0xCA11_B4A7_E000_0001;

/// The potentiometer of servo `index` of `config`: its override or the one drawn from the
/// seed, exactly as [`BusSim::new`] builds it. This is the simulator's truth: the true angle
/// of an ADC reading is [`Potentiometer::angle_of_adc`] of it (`hexapod servo calibrate
/// --truth-from-sim`).
pub fn potentiometer_of(config: &SimConfig, index: usize) -> Potentiometer {
    let mut rng = SplitMix64::for_servo(config.seed, index);
    let drawn = Potentiometer::drawn(&mut rng);
    config
        .override_of(index)
        .and_then(|o| o.potentiometer)
        .unwrap_or(drawn)
}

impl BusSim {
    /// Builds the bus: servo `i` gets ID `first_id + i`, the configured baud rate in its
    /// EEPROM, a potentiometer drawn from the seed (or its override) with the calibration
    /// measured from it, and a control-loop phase drawn from the seed (servos are not
    /// synchronised: each ADC free-runs from its own power-up).
    ///
    /// # Errors
    /// [`ConfigError`] if the configuration is invalid.
    pub fn new(config: &SimConfig) -> Result<Self, ConfigError> {
        config.validate()?;
        let baud = baud_of(config.baud).ok_or_else(|| ConfigError::Invalid {
            key: "baud".into(),
            reason: "not a servo baud rate".into(),
        })?;
        let start_deg = |i: usize| {
            config
                .override_of(i)
                .and_then(|o| o.start_angle_deg)
                .unwrap_or(config.start_angle_deg)
        };
        let (body, body_start) = match &config.body {
            Some(spec) => {
                let (b, starts) =
                    BodyCoupling::new(spec, &config.motor, config.servos, config.first_id)
                        .map_err(|e| ConfigError::Invalid {
                            key: "sim".into(),
                            reason: e.to_string(),
                        })?;
                (Some(b), starts)
            }
            None => (None, vec![None; config.servos]),
        };
        let mut slots = Vec::with_capacity(config.servos);
        for i in 0..config.servos {
            let mut rng = SplitMix64::for_servo(config.seed, i);
            let drawn = Potentiometer::drawn(&mut rng);
            let phase = rng.below(T_CYCLE_US);
            let o = config.override_of(i);
            // A stream of its own, so the other draws stay as they were.
            let mut cal_rng = SplitMix64::for_servo(config.seed ^ CALIBRATION_STREAM, i);
            let calibration_error_deg = core::array::from_fn(|_| {
                if config.calibration_error_deg > 0.0 {
                    config.calibration_error_deg * cal_rng.symmetric()
                } else {
                    0.0
                }
            });
            let spec = UnitSpec {
                id: config.first_id + i as u8,
                baud,
                motor: config.motor,
                load: o.and_then(|o| o.load).unwrap_or(config.load),
                pot: o.and_then(|o| o.potentiometer).unwrap_or(drawn),
                calibration_error_deg,
                start_angle_deg: body_start
                    .get(i)
                    .copied()
                    .flatten()
                    .unwrap_or_else(|| start_deg(i)),
                firmware: FirmwareConfig {
                    protocol: config.protocol_of(i),
                    ..FirmwareConfig::default()
                },
                eeprom_file: config
                    .storage_dir
                    .as_ref()
                    .map(|d| d.join(format!("servo-{i}.eeprom"))),
            };
            let mut unit = SimServo::new(&spec).map_err(|e| ConfigError::Invalid {
                key: format!("servo {i}"),
                reason: e.to_string(),
            })?;
            if body.as_ref().is_some_and(|b| b.drives_joint(i)) {
                unit.set_external_mechanics(true, 0);
            }
            slots.push(Slot {
                unit,
                next_control_us: phase,
                tx_poll_us: None,
                tx_free_us: 0,
                bytes_sent: 0,
                baud_mismatch_bytes: 0,
                connected: true,
            });
        }
        Ok(Self {
            slots,
            now_us: 0,
            host_baud: config.baud,
            host_burst: (0, config.baud, 0),
            host_free_us: 0,
            pending: BTreeMap::new(),
            seq: 0,
            delivered: VecDeque::new(),
            stats: BusStats::default(),
            faults: Injector::new(&config.faults, |id| {
                let i = usize::from(id.checked_sub(config.first_id)?);
                (i < config.servos).then_some(i)
            }),
            body,
        })
    }

    /// The robot's body under the servos, if they drive one.
    pub fn body(&self) -> Option<&BodyCoupling> {
        self.body.as_ref()
    }

    /// The robot's body, mutable (to take its IMU readings).
    pub fn body_mut(&mut self) -> Option<&mut BodyCoupling> {
        self.body.as_mut()
    }

    /// The present of the simulation, µs of virtual time.
    pub fn now_us(&self) -> u64 {
        self.now_us
    }

    /// Number of servos.
    pub fn len(&self) -> usize {
        self.slots.len()
    }

    /// Whether there are no servos (never, for a validated configuration).
    pub fn is_empty(&self) -> bool {
        self.slots.is_empty()
    }

    /// The host's baud rate, bit/s.
    pub fn host_baud(&self) -> u32 {
        self.host_baud
    }

    /// Sets the host's baud rate for bytes fed from now on (a value of 0 is ignored).
    pub fn set_host_baud(&mut self, baud: u32) {
        if baud > 0 {
            self.host_baud = baud;
        }
    }

    /// Bus-level counters.
    pub fn stats(&self) -> BusStats {
        self.stats
    }

    /// Servo `index` (firmware and plant), if it exists.
    pub fn servo(&self, index: usize) -> Option<&SimServo> {
        self.slots.get(index).map(|s| &s.unit)
    }

    /// Servo `index`, mutable (e.g. to change its load), if it exists.
    pub fn servo_mut(&mut self, index: usize) -> Option<&mut SimServo> {
        self.slots.get_mut(index).map(|s| &mut s.unit)
    }

    /// A report of servo `index`.
    pub fn report(&self, index: usize) -> Option<ServoReport> {
        let slot = self.slots.get(index)?;
        let fw = slot.unit.firmware();
        let rx = fw.receiver_counters();
        let plant = slot.unit.plant();
        Some(ServoReport {
            index,
            id: fw.id(),
            baud: fw.baud().bits_per_second(),
            counters: *fw.counters(),
            rx_frames: rx.frames,
            rx_crc_errors: rx.crc_errors,
            rx_garbage: rx.garbage,
            bytes_sent: slot.bytes_sent,
            baud_mismatch_bytes: slot.baud_mismatch_bytes,
            motor_enabled: fw.motor_enabled(),
            tripped: fw.trip().is_some(),
            powered: slot.unit.is_powered(),
            angle_deg: plant.angle_deg(),
            current_a: plant.current_a(),
            peak_current_a: slot.unit.peak_current_a(),
            temperature_c: plant.temperature_c(),
        })
    }

    /// What the fault injector did so far ([`SimConfig::faults`]).
    pub fn fault_stats(&self) -> FaultStats {
        self.faults.stats()
    }

    /// Reports of every servo, by index.
    pub fn reports(&self) -> Vec<ServoReport> {
        (0..self.slots.len())
            .filter_map(|i| self.report(i))
            .collect()
    }

    /// Queues bytes the host handed to its UART at `t_us` (virtual µs). They go on the wire
    /// back to back at the host's baud, starting at `t_us` or when the host's previous byte
    /// ends, whichever is later. A `t_us` before [`BusSim::now_us`] is taken as now (and
    /// counted in [`BusStats::late_host_feeds`]). Returns the end time of the last byte.
    pub fn feed_host_bytes(&mut self, bytes: &[u8], t_us: u64) -> u64 {
        if bytes.is_empty() {
            return self.host_free_us.max(t_us);
        }
        let t = if t_us < self.now_us {
            self.stats.late_host_feeds += 1;
            self.now_us
        } else {
            t_us
        };
        let baud = self.host_baud;
        // Continue the burst if the line is still busy with it at the same baud.
        let (start, b, n) = self.host_burst;
        let (start, mut k) = if t < self.host_free_us && b == baud {
            (start, n)
        } else {
            (t.max(self.host_free_us), 0)
        };
        for &byte in bytes {
            let wb = WireByte {
                start_us: byte_start(start, baud, k),
                end_us: byte_end(start, baud, k),
                byte,
                source: Source::Host,
                baud,
                collided: false,
            };
            self.put_on_wire(wb);
            k += 1;
        }
        self.stats.host_bytes += bytes.len() as u64;
        self.host_burst = (start, baud, k);
        self.host_free_us = byte_end(start, baud, k - 1);
        self.host_free_us
    }

    fn put_on_wire(&mut self, mut wb: WireByte) {
        let mut overlapped = Vec::new();
        for (key, other) in &self.pending {
            if other.source != wb.source && other.start_us < wb.end_us && wb.start_us < other.end_us
            {
                overlapped.push(*key);
            }
        }
        if !overlapped.is_empty() {
            let mut value = wb.byte;
            for key in &overlapped {
                if let Some(o) = self.pending.get(key) {
                    value &= o.byte;
                }
            }
            for key in &overlapped {
                if let Some(o) = self.pending.get_mut(key) {
                    if !o.collided {
                        self.stats.collisions += 1;
                    }
                    o.collided = true;
                    o.byte &= value;
                }
            }
            wb.byte = value;
            wb.collided = true;
            self.stats.collisions += 1;
        }
        self.pending.insert((wb.end_us, self.seq), wb);
        self.seq += 1;
    }

    /// The earliest time at which something happens on the bus or in a servo, µs.
    pub fn next_event_us(&self) -> u64 {
        let wire = self.pending.keys().next().map_or(u64::MAX, |k| k.0);
        let wire = wire.min(self.faults.next_event_us()).min(
            self.body
                .as_ref()
                .map_or(u64::MAX, BodyCoupling::next_tick_us),
        );
        let slots = self
            .slots
            .iter()
            .map(|s| s.next_control_us.min(s.tx_poll_us.unwrap_or(u64::MAX)))
            .min()
            .unwrap_or(u64::MAX);
        wire.min(slots)
    }

    /// The earliest time at which a byte can appear on the wire or be delivered, µs
    /// (`u64::MAX` if none is pending): what a real-time shell must wake up for. Control
    /// steps never emit bytes, so they can be run late, in a batch.
    pub fn next_output_us(&self) -> u64 {
        let wire = self.pending.keys().next().map_or(u64::MAX, |k| k.0);
        wire.min(self.next_response_us())
    }

    /// When the next servo will start a response, µs (`u64::MAX`: none pending).
    fn next_response_us(&self) -> u64 {
        self.slots
            .iter()
            .filter_map(|s| s.tx_poll_us)
            .min()
            .unwrap_or(u64::MAX)
    }

    /// The end of the burst of bytes that starts with the next byte to be delivered: the
    /// last byte of the frames already on the wire that follow it back to back (gaps of at
    /// most [`BURST_GAP_US`]), at most [`BURST_MAX_US`] after it; or, if sooner, the next
    /// time a servo will start a response (which puts its frame on the wire). A real-time
    /// shell that wakes at this time instead of at every byte hands the host whole frames
    /// at the instant their last byte ends, which is when a host stamps a received frame
    /// (its end minus its duration) and when it may act on it: nothing it can observe
    /// changes, and it wakes once a frame instead of once a byte (`u64::MAX`: nothing
    /// pending).
    pub fn next_burst_end_us(&self) -> u64 {
        let tx = self.next_response_us();
        let mut it = self.pending.values();
        let Some(first) = it.next() else {
            return tx;
        };
        let mut end = first.end_us;
        for wb in it {
            if wb.start_us > end + BURST_GAP_US || wb.end_us > first.end_us + BURST_MAX_US {
                break;
            }
            end = end.max(wb.end_us);
        }
        end.min(tx.max(first.end_us))
    }

    /// Runs every event up to and including `t_us`; the present becomes `t_us` (never moves
    /// backwards).
    pub fn advance(&mut self, t_us: u64) {
        if t_us < self.now_us {
            return;
        }
        loop {
            let next = self.next_event_us();
            if next > t_us {
                break;
            }
            self.now_us = next;
            self.run_events_at(next);
        }
        self.now_us = t_us;
    }

    fn run_events_at(&mut self, t: u64) {
        // 0. Injected power faults.
        while let Some(ev) = self.faults.pop_event(t) {
            self.power_event(ev, t);
        }
        // 1. Wire bytes ending now, in queue order.
        while let Some((&key, _)) = self.pending.first_key_value() {
            if key.0 != t {
                break;
            }
            if let Some(wb) = self.pending.remove(&key) {
                self.deliver(wb);
            }
        }
        // 2. The body's physics step (the control steps at this µs sample its result).
        if let Some(body) = &mut self.body {
            if body.next_tick_us() == t {
                body.tick(t, &mut self.slots);
            }
        }
        // 3. Control steps.
        for slot in &mut self.slots {
            if slot.next_control_us == t {
                slot.unit.control_step(t);
                slot.next_control_us = t + T_CYCLE_US;
            }
        }
        // 4. Responses whose delay has passed.
        for i in 0..self.slots.len() {
            if self.slots[i].tx_poll_us == Some(t) {
                self.poll_tx(i, t);
            }
        }
    }

    fn power_event(&mut self, ev: PowerEvent, t: u64) {
        match ev {
            PowerEvent::Down(i) => {
                if let Some(slot) = self.slots.get_mut(i) {
                    slot.unit.power_off(t);
                    slot.tx_poll_us = None;
                }
            }
            PowerEvent::Up(i) => {
                if let Some(slot) = self.slots.get_mut(i) {
                    slot.unit.power_on(t);
                    slot.tx_poll_us = None;
                }
            }
            PowerEvent::Brownout => {
                // A servo still dead from a `servo_down` stays dead.
                for slot in self.slots.iter_mut().filter(|s| s.unit.is_powered()) {
                    slot.unit.power_on(t);
                    slot.tx_poll_us = None;
                }
            }
        }
    }

    fn deliver(&mut self, mut wb: WireByte) {
        // The noise is on the one wire: everybody gets the same byte, or nobody.
        match self.faults.on_byte(wb.byte, wb.end_us) {
            Some(b) => wb.byte = b,
            None => return,
        }
        for slot in &mut self.slots {
            if !slot.connected || !slot.unit.is_powered() {
                continue;
            }
            let fw = slot.unit.firmware_mut();
            if fw.baud().bits_per_second() != wb.baud {
                slot.baud_mismatch_bytes += 1;
                continue;
            }
            let was_pending = fw.response_pending();
            fw.on_rx_byte(wb.byte, wb.end_us);
            if !was_pending && fw.response_pending() {
                // The firmware says when its response is due (its response delay, and in a
                // sync read its slot, from the request's last byte); ask for it then.
                slot.tx_poll_us = fw.response_due_us();
            }
        }
        self.delivered.push_back(wb);
    }

    fn poll_tx(&mut self, i: usize, t: u64) {
        let mut frame = [0u8; RESPONSE_MAX_LEN];
        let slot = &mut self.slots[i];
        let powered = slot.unit.is_powered();
        let fw = slot.unit.firmware_mut();
        let n = match fw.poll_tx(t) {
            Some(f) => {
                let n = f.len().min(RESPONSE_MAX_LEN);
                frame[..n].copy_from_slice(&f[..n]);
                n
            }
            None => {
                // Not ready yet by the firmware's own reckoning: ask again each µs while a
                // response is waiting (keeps the bus exact even if the delay rule changes).
                slot.tx_poll_us = fw.response_pending().then_some(t + 1);
                return;
            }
        };
        slot.tx_poll_us = None;
        if !slot.connected || !powered {
            // The response was due when the line broke: it never reaches the wire.
            return;
        }
        // The frame goes out at the rate the UART runs at now (a baud change it carries
        // takes effect after it).
        let baud = fw.baud().bits_per_second();
        let start = t.max(slot.tx_free_us);
        slot.tx_free_us = byte_end(start, baud, n as u64 - 1);
        slot.bytes_sent += n as u64;
        self.stats.servo_bytes += n as u64;
        for (k, &byte) in frame[..n].iter().enumerate() {
            let k = k as u64;
            self.put_on_wire(WireByte {
                start_us: byte_start(start, baud, k),
                end_us: byte_end(start, baud, k),
                byte,
                source: Source::Servo(i),
                baud,
                collided: false,
            });
        }
    }

    /// The next byte delivered on the wire (in delivery order), for the host's receive line:
    /// the echo of its own bytes and the servos' responses.
    pub fn pop_wire_byte(&mut self) -> Option<WireByte> {
        self.delivered.pop_front()
    }

    /// Connects or disconnects the data line of servo `index` (a broken wire or connector),
    /// from the present on. A disconnected servo receives no byte and puts none on the wire
    /// (a response it was about to send is lost); bytes it already put on the wire stay
    /// there. Its control loop and plant keep running, holding the last target. Returns
    /// false if there is no such servo.
    pub fn set_connected(&mut self, index: usize, connected: bool) -> bool {
        match self.slots.get_mut(index) {
            Some(slot) => {
                slot.connected = connected;
                true
            }
            None => false,
        }
    }

    /// Whether the data line of servo `index` is connected (`None`: no such servo).
    pub fn is_connected(&self, index: usize) -> Option<bool> {
        self.slots.get(index).map(|s| s.connected)
    }

    /// Number of delivered bytes not yet popped.
    pub fn delivered_len(&self) -> usize {
        self.delivered.len()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use servo_fw::protocol::{Payload, Request, Response};
    use servo_fw::registers::{Register, RegisterValue};
    use servo_fw::ErrorCode;

    fn frame(req: Request) -> Vec<u8> {
        let mut buf = [0u8; servo_fw::protocol::MAX_FRAME_LEN];
        let n = req.emit(&mut buf).unwrap();
        buf[..n].to_vec()
    }

    fn read_pos(id: u8) -> Vec<u8> {
        frame(Request::read(id, Register::PresentPosition as u8, 2))
    }

    fn write(id: u8, reg: Register, data: Payload) -> Vec<u8> {
        frame(Request::write(id, reg as u8, data))
    }

    fn drain(sim: &mut BusSim) -> Vec<WireByte> {
        std::iter::from_fn(|| sim.pop_wire_byte()).collect()
    }

    fn small(servos: usize) -> SimConfig {
        SimConfig {
            servos,
            ..SimConfig::default()
        }
    }

    #[test]
    fn a_read_is_echoed_then_answered_after_the_response_delay() {
        let mut sim = BusSim::new(&small(3)).unwrap();
        sim.advance(10_000); // every servo has run a control step
        let req = read_pos(2);
        let end = sim.feed_host_bytes(&req, 10_000);
        assert_eq!(end, 10_000 + 10 * req.len() as u64); // 10 µs a byte at 1 Mbaud
        sim.advance(20_000);
        let wire = drain(&mut sim);
        let (echo, resp): (Vec<WireByte>, Vec<WireByte>) =
            wire.iter().partition(|w| w.source == Source::Host);
        assert_eq!(echo.iter().map(|w| w.byte).collect::<Vec<_>>(), req);
        assert!(echo.windows(2).all(|w| w[1].start_us == w[0].end_us));
        assert!(resp
            .iter()
            .all(|w| w.source == Source::Servo(1) && !w.collided));
        // Default response delay: 20 × 10 µs after the request's last byte.
        assert_eq!(resp[0].start_us, end + 200);
        let bytes: Vec<u8> = resp.iter().map(|w| w.byte).collect();
        let r = Response::parse_bytes(&bytes).unwrap();
        assert_eq!((r.id, r.error), (2, ErrorCode::None));
        let counts = u16::from_le_bytes([r.data.as_slice()[0], r.data.as_slice()[1]]);
        let deg = f64::from(counts) * 360.0 / 48496.0;
        // At rest at 180°, read through its own potentiometer and calibration.
        assert!((deg - 180.0).abs() < 0.5, "{deg}");
        let rep = sim.report(1).unwrap();
        assert_eq!(rep.counters.frames_for_me, 1);
        assert_eq!(rep.counters.responses, 1);
        assert_eq!(rep.bytes_sent, bytes.len() as u64);
        // Every servo skipped or ignored the frame; servo 0 saw it as someone else's.
        assert_eq!(sim.report(0).unwrap().counters.frames_for_others, 1);
        assert_eq!(sim.stats().collisions, 0);
    }

    #[test]
    fn same_input_same_output_byte_for_byte() {
        let run = || {
            let mut sim = BusSim::new(&SimConfig::default()).unwrap();
            let mut t = 3_000;
            let mut out = Vec::new();
            for round in 0..40u64 {
                for id in 1..=30u8 {
                    let f = if (round + u64::from(id)) % 3 == 0 {
                        read_pos(id)
                    } else {
                        write(
                            id,
                            Register::TargetPosition,
                            Payload::from_u16(20_000 + id as u16 * 100),
                        )
                    };
                    t = sim.feed_host_bytes(&f, t) + 180;
                    if f[5] == 0 {
                        t += 600; // leave room for the answer
                    }
                }
                sim.advance(t);
                out.extend(drain(&mut sim));
            }
            (out, sim.reports())
        };
        let (a, ra) = run();
        let (b, rb) = run();
        assert!(a.len() > 40 * 30 * 10);
        assert_eq!(a, b);
        assert_eq!(ra, rb);
    }

    #[test]
    fn a_frame_to_a_busy_servo_is_lost_and_counted() {
        let mut sim = BusSim::new(&small(2)).unwrap();
        let t = sim.feed_host_bytes(
            &write(1, Register::TargetPosition, Payload::from_u16(24_000)),
            1_000,
        );
        // 1 ms later: inside the 5 ms busy time after a target write.
        let t2 = sim.feed_host_bytes(&write(1, Register::Profile, Payload::from_u8(2)), t + 1_000);
        // Another servo is not busy.
        let t3 = sim.feed_host_bytes(&write(2, Register::Profile, Payload::from_u8(2)), t2 + 180);
        // After the busy time the same servo accepts frames again.
        sim.feed_host_bytes(
            &write(1, Register::Profile, Payload::from_u8(1)),
            t3 + 6_000,
        );
        sim.advance(t3 + 10_000);
        let r1 = sim.report(0).unwrap();
        assert_eq!(r1.counters.lost_busy, 1);
        assert_eq!(r1.counters.frames_for_me, 2);
        assert_eq!(
            sim.servo(0).unwrap().firmware().register(Register::Profile),
            RegisterValue::Profile(servo_fw::ProfileKind::Quadratic)
        );
        assert_eq!(sim.report(1).unwrap().counters.lost_busy, 0);
    }

    #[test]
    fn broadcast_baud_change_needs_the_host_to_follow() {
        let mut sim = BusSim::new(&small(3)).unwrap();
        sim.advance(5_000);
        let t = sim.feed_host_bytes(&write(0xFE, Register::BaudRate, Payload::from_u8(4)), 5_000);
        sim.advance(t + 3_000);
        assert!(sim.reports().iter().all(|r| r.baud == 115_200));
        // The host still at 1 Mbaud: the servos see framing errors, nobody answers.
        let t = sim.feed_host_bytes(&read_pos(1), t + 3_000);
        sim.advance(t + 5_000);
        let _ = drain(&mut sim);
        assert!(sim.reports().iter().all(|r| r.baud_mismatch_bytes == 10));
        assert_eq!(sim.stats().servo_bytes, 0);
        // The host follows: 10 bytes at 115200 take 10 × 86.8 µs.
        sim.set_host_baud(115_200);
        let start = t + 5_000;
        let end = sim.feed_host_bytes(&read_pos(1), start);
        assert_eq!(end, start + 869);
        sim.advance(end + 5_000);
        let resp: Vec<u8> = drain(&mut sim)
            .iter()
            .filter(|w| w.source != Source::Host)
            .map(|w| w.byte)
            .collect();
        assert_eq!(Response::parse_bytes(&resp).unwrap().id, 1);
        assert!(sim.reports().iter().all(|r| r.id as usize == r.index + 1));
    }

    #[test]
    fn talking_over_a_response_collides() {
        let mut sim = BusSim::new(&small(2)).unwrap();
        sim.advance(5_000);
        let end = sim.feed_host_bytes(&read_pos(1), 5_000);
        // The response starts 200 µs after the request; the host sends again 250 µs after.
        sim.feed_host_bytes(&read_pos(2), end + 250);
        sim.advance(end + 10_000);
        let wire = drain(&mut sim);
        assert!(sim.stats().collisions >= 2);
        assert!(wire
            .iter()
            .any(|w| w.collided && w.source == Source::Servo(0)));
        assert!(wire.iter().any(|w| w.collided && w.source == Source::Host));
        // The firmware saw its echo differ.
        assert!(sim.report(0).unwrap().counters.echo_mismatches >= 1);
    }

    #[test]
    fn a_commanded_servo_moves_and_reports_its_position() {
        let mut sim = BusSim::new(&small(4)).unwrap();
        let mut t =
            sim.feed_host_bytes(&write(3, Register::MotorEnable, Payload::from_u8(1)), 3_000);
        let target = servo_fw::registers::rad_to_counts(200f64.to_radians());
        // Stream the target every 10 ms for 2 s, as the bus scheduler would.
        for _ in 0..200 {
            t = sim.feed_host_bytes(
                &write(3, Register::TargetPosition, Payload::from_u16(target)),
                t + 10_000,
            );
            sim.advance(t);
        }
        sim.advance(t + 6_000);
        let r = sim.report(2).unwrap();
        assert!(r.motor_enabled && !r.tripped);
        assert!((r.angle_deg - 200.0).abs() < 3.0, "{}", r.angle_deg);
        // The others did not move.
        assert_eq!(sim.report(0).unwrap().angle_deg, 180.0);
        let _ = drain(&mut sim);
        let end = sim.feed_host_bytes(&read_pos(3), t + 6_000);
        sim.advance(end + 2_000);
        let resp: Vec<u8> = drain(&mut sim)
            .iter()
            .filter(|w| w.source != Source::Host)
            .map(|w| w.byte)
            .collect();
        let r = Response::parse_bytes(&resp).unwrap();
        let counts = u16::from_le_bytes([r.data.as_slice()[0], r.data.as_slice()[1]]);
        let reported = f64::from(counts) * 360.0 / 48496.0;
        let true_deg = sim.report(2).unwrap().angle_deg;
        assert!(
            (reported - true_deg).abs() < 0.5,
            "{reported} vs {true_deg}"
        );
    }

    #[test]
    fn a_disconnected_servo_stops_answering_and_answers_again_when_reconnected() {
        let mut sim = BusSim::new(&small(3)).unwrap();
        sim.advance(10_000);
        assert!(sim.set_connected(1, false));
        assert_eq!(sim.is_connected(1), Some(false));
        assert!(!sim.set_connected(3, false));
        let end = sim.feed_host_bytes(&read_pos(2), 10_000);
        sim.advance(end + 2_000);
        let wire = drain(&mut sim);
        // The host hears its echo and nothing else; the servo never saw the frame.
        assert!(wire.iter().all(|w| w.source == Source::Host));
        assert_eq!(sim.report(1).unwrap().counters.frames_for_me, 0);
        // Its neighbours still answer.
        let end = sim.feed_host_bytes(&read_pos(3), end + 2_000);
        sim.advance(end + 2_000);
        assert!(drain(&mut sim).iter().any(|w| w.source == Source::Servo(2)));
        // Reconnected, it answers again.
        sim.set_connected(1, true);
        let end = sim.feed_host_bytes(&read_pos(2), end + 2_000);
        sim.advance(end + 2_000);
        let resp: Vec<u8> = drain(&mut sim)
            .iter()
            .filter(|w| w.source == Source::Servo(1))
            .map(|w| w.byte)
            .collect();
        assert_eq!(Response::parse_bytes(&resp).unwrap().id, 2);
    }

    #[test]
    fn a_response_due_when_the_line_breaks_is_lost() {
        let mut sim = BusSim::new(&small(2)).unwrap();
        sim.advance(10_000);
        let end = sim.feed_host_bytes(&read_pos(1), 10_000);
        // The request has arrived; the response is due 200 µs later.
        sim.advance(end + 50);
        sim.set_connected(0, false);
        sim.advance(end + 2_000);
        assert!(drain(&mut sim).iter().all(|w| w.source == Source::Host));
        assert_eq!(sim.report(0).unwrap().bytes_sent, 0);
    }

    fn host_gets(sim: &mut BusSim, frame: &[u8], t: u64) -> (Vec<u8>, u64) {
        let _ = drain(sim);
        let end = sim.feed_host_bytes(frame, t);
        sim.advance(end + 2_000);
        let got = drain(sim)
            .iter()
            .filter(|w| w.source != Source::Host)
            .map(|w| w.byte)
            .collect();
        (got, end + 2_000)
    }

    #[test]
    fn a_servo_that_dies_is_silent_then_powers_up_with_its_motor_off() {
        use rt_config::faults::ServoDown;
        let mut cfg = small(3);
        cfg.faults.servo_down.push(ServoDown {
            id: 2,
            at_s: 0.05,
            for_s: 0.1,
        });
        let mut sim = BusSim::new(&cfg).unwrap();
        let t = sim.feed_host_bytes(
            &write(2, Register::MotorEnable, Payload::from_u8(1)),
            10_000,
        );
        sim.advance(t + 3_000);
        assert!(sim.report(1).unwrap().motor_enabled);
        sim.advance(60_000);
        assert!(!sim.report(1).unwrap().powered);
        let (got, t) = host_gets(&mut sim, &read_pos(2), 60_000);
        assert!(got.is_empty(), "a dead servo does not answer");
        let (got, _) = host_gets(&mut sim, &read_pos(3), t);
        assert_eq!(Response::parse_bytes(&got).unwrap().id, 3);
        sim.advance(160_000);
        let r = sim.report(1).unwrap();
        assert!(r.powered && !r.motor_enabled, "power-up state: motor off");
        let (got, _) = host_gets(&mut sim, &read_pos(2), 165_000);
        assert_eq!(Response::parse_bytes(&got).unwrap().id, 2);
        let f = sim.fault_stats();
        assert_eq!((f.servo_downs, f.servo_ups), (1, 1));
    }

    #[test]
    fn a_brownout_switches_every_motor_off_and_resets_the_ram_registers() {
        use rt_config::faults::Brownout;
        let mut cfg = small(4);
        cfg.faults.brownout.push(Brownout { at_s: 0.1 });
        let mut sim = BusSim::new(&cfg).unwrap();
        let mut t = sim.feed_host_bytes(
            &write(0xFE, Register::MotorEnable, Payload::from_u8(1)),
            10_000,
        );
        t = sim.feed_host_bytes(
            &write(0xFE, Register::ResponseDelay, Payload::from_u8(100)),
            t + 3_000,
        );
        sim.advance(t + 3_000);
        let delay = |sim: &BusSim| {
            sim.servo(0)
                .unwrap()
                .firmware()
                .register(Register::ResponseDelay)
        };
        let changed = delay(&sim);
        assert!(sim.reports().iter().all(|r| r.motor_enabled));
        sim.advance(100_000);
        assert!(sim.reports().iter().all(|r| !r.motor_enabled && r.powered));
        assert_ne!(delay(&sim), changed, "RAM registers back at their defaults");
        assert_eq!(sim.fault_stats().brownouts, 1);
        // The EEPROM survives: the IDs answer.
        let (got, _) = host_gets(&mut sim, &read_pos(4), 105_000);
        assert_eq!(Response::parse_bytes(&got).unwrap().id, 4);
    }

    #[test]
    fn a_stuck_line_passes_nothing_and_noise_is_seeded() {
        use rt_config::faults::Stuck;
        let mut cfg = small(2);
        cfg.faults.stuck.push(Stuck {
            at_s: 0.02,
            for_s: 0.01,
        });
        let mut sim = BusSim::new(&cfg).unwrap();
        let _ = drain(&mut sim);
        let end = sim.feed_host_bytes(&read_pos(1), 21_000);
        sim.advance(end + 2_000);
        assert!(drain(&mut sim).is_empty(), "not even the echo");
        assert_eq!(sim.report(0).unwrap().counters.frames_for_me, 0);
        assert_eq!(sim.fault_stats().stuck_bytes, 10);
        let (got, _) = host_gets(&mut sim, &read_pos(1), 31_000);
        assert_eq!(Response::parse_bytes(&got).unwrap().id, 1);

        // Bit errors: the same corrupted bytes in every run; the servo's receiver drops the
        // bad frames by their CRC.
        let run = || {
            let mut cfg = small(2);
            cfg.faults.byte_error_rate = 0.05;
            cfg.faults.seed = 9;
            let mut sim = BusSim::new(&cfg).unwrap();
            let mut t = 10_000;
            let mut wire = Vec::new();
            for _ in 0..200 {
                t = sim.feed_host_bytes(&read_pos(1), t) + 2_000;
                sim.advance(t);
                wire.extend(drain(&mut sim));
            }
            (wire, sim.fault_stats(), sim.report(0).unwrap())
        };
        let (a, fa, ra) = run();
        let (b, fb, _) = run();
        assert_eq!((a, fa), (b, fb));
        assert!(fa.corrupted_bytes > 50, "{fa:?}");
        assert!(ra.rx_crc_errors + ra.rx_garbage > 0);
        assert!(ra.counters.responses < 200 && ra.counters.responses > 100);
    }

    #[test]
    fn fault_config_errors_name_the_key() {
        let e = SimConfig::from_toml_str("[faults]\ndrop_rate = 2.0", "f").unwrap_err();
        assert!(matches!(e, ConfigError::Invalid { ref key, .. } if key == "faults.drop_rate"));
        let e = SimConfig::from_toml_str(
            "servos = 3\n[faults]\nservo_down = [{ id = 9, at_s = 1.0, for_s = 1.0 }]",
            "f",
        )
        .unwrap_err();
        assert!(e.to_string().contains("no simulated servo has ID 9"), "{e}");
    }

    #[test]
    fn late_feeds_are_sent_now_and_counted() {
        let mut sim = BusSim::new(&small(1)).unwrap();
        sim.advance(50_000);
        let end = sim.feed_host_bytes(&[0x55], 10_000);
        assert_eq!(end, 50_010);
        assert_eq!(sim.stats().late_host_feeds, 1);
        sim.advance(40_000); // backwards: nothing happens
        assert_eq!(sim.now_us(), 50_000);
    }

    #[test]
    fn byte_times_do_not_drift() {
        assert_eq!(byte_end(0, 9_600, 0), 1_042);
        assert_eq!(byte_end(0, 9_600, 95), 100_000);
        assert_eq!(byte_start(0, 115_200, 1), 87);
        assert_eq!(byte_end(0, 1_000_000, 11), 120);
    }

    // ---------------------------------------------------------------------------------
    // Sync write and sync read (servo protocol version 2) in virtual time
    // ---------------------------------------------------------------------------------

    use servo_fw::protocol::{
        sync_response_offset_us, sync_slot_us, Direction, Receiver, SyncRead, SyncWriter,
        MAX_FRAME_LEN,
    };

    fn sync_read(register: Register, ids: &[u8]) -> Vec<u8> {
        let mut buf = [0u8; MAX_FRAME_LEN];
        let n = SyncRead::new(register as u8, ids)
            .unwrap()
            .emit(&mut buf)
            .unwrap();
        buf[..n].to_vec()
    }

    fn sync_targets(targets: &[(u8, u16)]) -> Vec<u8> {
        let mut buf = [0u8; MAX_FRAME_LEN];
        let mut w = SyncWriter::new(&mut buf, Register::TargetPosition as u8).unwrap();
        for (id, c) in targets {
            w.push(*id, &c.to_le_bytes()).unwrap();
        }
        let n = w.finish().unwrap();
        buf[..n].to_vec()
    }

    /// The responses on the wire, one per transmitting servo, in wire order: (servo index,
    /// first byte's start, bytes).
    fn responses(wire: &[WireByte]) -> Vec<(usize, u64, Vec<u8>)> {
        let mut out: Vec<(usize, u64, Vec<u8>)> = Vec::new();
        for w in wire {
            if let Source::Servo(i) = w.source {
                match out.last_mut() {
                    Some((j, _, bytes)) if *j == i => bytes.push(w.byte),
                    _ => out.push((i, w.start_us, vec![w.byte])),
                }
            }
        }
        out
    }

    /// The goal of issue 15 in virtual time: a sync read of 30 positions comes back whole,
    /// without a collision, each response starting exactly (µs) at response delay + k × slot
    /// after the request's last byte, k the servo's place in the list (not its index).
    #[test]
    fn a_sync_read_of_30_positions_answers_in_slots_without_collisions() {
        let mut sim = BusSim::new(&SimConfig::default()).unwrap();
        sim.advance(10_000);
        // A permuted list, so that turn and bus index differ.
        let ids: Vec<u8> = (0..30u8).map(|k| (k * 7) % 30 + 1).collect();
        let req = sync_read(Register::PresentPosition, &ids);
        assert_eq!(req.len(), 40);
        let end = sim.feed_host_bytes(&req, 10_000);
        assert_eq!(end, 10_400);
        let slot = sync_slot_us(2, 1_000_000);
        assert_eq!(slot, 130);
        let last_end = end + sync_response_offset_us(29, 200, slot) + 110;
        sim.advance(last_end + 1_000);
        let wire = drain(&mut sim);
        assert_eq!(sim.stats().collisions, 0);
        assert!(wire.iter().all(|w| !w.collided));
        let got = responses(&wire);
        assert_eq!(got.len(), 30, "one response per listed servo");
        let mut host = Receiver::new(Direction::Responses);
        for (k, (index, start, bytes)) in got.iter().enumerate() {
            assert_eq!(usize::from(ids[k]), index + 1, "turn {k}");
            assert_eq!(
                *start,
                end + 200 + k as u64 * slot,
                "turn {k} starts on time"
            );
            assert_eq!(bytes.len(), 11);
            let r = Response::parse_bytes(bytes).unwrap();
            assert_eq!((r.id, r.error), (ids[k], ErrorCode::None));
            let counts = u16::from_le_bytes([r.data.as_slice()[0], r.data.as_slice()[1]]);
            let deg = f64::from(counts) * 360.0 / 48496.0;
            assert!((deg - 180.0).abs() < 0.5, "servo {}: {deg}", ids[k]);
            // The host's receiver takes the stream as it comes, response after response.
            let mut frames = 0;
            for &b in bytes {
                frames += usize::from(host.push(b).is_some());
            }
            assert_eq!(frames, 1);
        }
        // 20 µs of idle line between responses, and the whole read took 4.5 ms.
        for pair in got.windows(2) {
            assert_eq!(pair[1].1 - (pair[0].1 + 110), 20);
        }
        assert_eq!(last_end - 10_000, 400 + 200 + 29 * 130 + 110);
        for rep in sim.reports() {
            assert_eq!(rep.counters.sync_reads, 1);
            assert_eq!(rep.counters.responses, 1);
            assert_eq!(rep.counters.echo_mismatches, 0);
            assert_eq!(rep.counters.frames_seen(), rep.rx_frames);
        }
    }

    /// 30 targets in one 100-byte frame: 1.0 ms at 1 Mbaud, every servo applies its own,
    /// nobody answers (also in response mode 1), and the servos get there.
    #[test]
    fn a_sync_write_of_30_targets_is_applied_by_every_servo() {
        let mut sim = BusSim::new(&SimConfig::default()).unwrap();
        sim.advance(5_000);
        let t = sim.feed_host_bytes(
            &write(0xFE, Register::MotorEnable, Payload::from_u8(1)),
            5_000,
        );
        let t = sim.feed_host_bytes(
            &write(0xFE, Register::ResponseMode, Payload::from_u8(1)),
            t + 2_500,
        );
        let target = |id: u8| -> u16 {
            let deg = 150.0 + 2.0 * f64::from(id);
            servo_fw::registers::rad_to_counts(deg.to_radians())
        };
        let targets: Vec<(u8, u16)> = (1..=30u8).map(|id| (id, target(id))).collect();
        let frame = sync_targets(&targets);
        assert_eq!(frame.len(), 100);
        let start = t + 2_500;
        let end = sim.feed_host_bytes(&frame, start);
        assert_eq!(end - start, 1_000, "100 bytes at 1 Mbaud");
        sim.advance(end + 1);
        for (i, rep) in sim.reports().iter().enumerate() {
            let fw = sim.servo(i).unwrap().firmware();
            assert_eq!(
                fw.register(Register::TargetPosition),
                RegisterValue::TargetPosition(target(rep.id)),
                "servo {i}"
            );
            assert_eq!((rep.counters.sync_writes, rep.counters.lost_busy), (1, 0));
        }
        // Streamed every 10 ms for 2 s, as a bus would, the servos get there (the same
        // tolerance as the single-write test above).
        let mut t = end;
        for _ in 0..200 {
            t = sim.feed_host_bytes(&frame, t + 10_000);
            sim.advance(t);
        }
        sim.advance(t + 6_000);
        assert_eq!(sim.stats().servo_bytes, 0, "nobody answers a sync write");
        for rep in sim.reports() {
            let want = 150.0 + 2.0 * f64::from(rep.id);
            assert!(
                (rep.angle_deg - want).abs() < 3.0,
                "servo {}: {} vs {want}",
                rep.id,
                rep.angle_deg
            );
            assert_eq!((rep.counters.sync_writes, rep.counters.lost_busy), (201, 0));
        }
    }

    /// Cycles of sync write + sync read, the bus-scheduler pattern of issue 15: no frame lost
    /// to busy time, no collision, the same bytes at the same times in every run; an old
    /// servo on the bus leaves its slot empty and the others keep theirs.
    #[test]
    fn sync_cycles_with_an_old_servo_on_the_bus() {
        let run = || {
            let mut cfg = SimConfig::default();
            cfg.overrides.push(crate::config::ServoOverride {
                index: 4,
                protocol: Some(1),
                ..Default::default()
            });
            let mut sim = BusSim::new(&cfg).unwrap();
            sim.advance(5_000);
            let ids: Vec<u8> = (1..=30).collect();
            let read = sync_read(Register::PresentPosition, &ids);
            let mut t = 5_000;
            let mut wire = Vec::new();
            let mut starts = Vec::new();
            for round in 0..20u16 {
                let targets: Vec<(u8, u16)> = ids
                    .iter()
                    .map(|&id| (id, 20_000 + round * 10 + u16::from(id)))
                    .collect();
                let w_end = sim.feed_host_bytes(&sync_targets(&targets), t);
                let r_end = sim.feed_host_bytes(&read, w_end + 180);
                starts.push(r_end);
                // The last slot ends at delay + 29 slots + 110 µs; then the 180 µs gap.
                t = r_end + 200 + 29 * 130 + 110 + 180;
                sim.advance(t);
                wire.extend(drain(&mut sim));
            }
            (wire, starts, sim.reports(), sim.stats())
        };
        let (wire, starts, reports, stats) = run();
        assert_eq!(stats.collisions, 0);
        let got = responses(&wire);
        assert_eq!(got.len(), 20 * 29);
        for (n, (index, start, bytes)) in got.iter().enumerate() {
            let round = n / 29;
            assert_ne!(*index, 4, "the old servo never answers");
            let k = *index as u64; // ids 1..=30 in order: turn = index
            assert_eq!(*start, starts[round] + 200 + k * 130);
            assert!(Response::parse_bytes(bytes).is_ok());
        }
        for rep in &reports {
            if rep.index == 4 {
                assert_eq!((rep.counters.sync_writes, rep.counters.sync_reads), (0, 0));
                assert_eq!(rep.counters.frames_seen(), 0);
            } else {
                assert_eq!(
                    (rep.counters.sync_writes, rep.counters.sync_reads),
                    (20, 20)
                );
                assert_eq!(rep.counters.lost_busy, 0);
            }
        }
        let (wire2, _, reports2, _) = run();
        assert_eq!(wire, wire2);
        assert_eq!(reports, reports2);
    }
}

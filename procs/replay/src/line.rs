//! The servo simulator's bus ([`BusSim`]) as the bus scheduler's [`VirtualLine`], with line
//! faults injected at exact virtual times.
//!
//! ```text
//!   Scheduler ──send(bytes, t)──► SimLine ──feed_host_bytes──► BusSim (30 × servo-fw + plant)
//!             ◄─advance(t, out)──         ◄──pop_wire_byte────  (echo + responses, 1-wire)
//!                                   │
//!                                   └─ LineFault schedule: set_connected(servo, on/off) at t
//! ```
//!
//! Before the simulator is run past a fault's time, it is run up to that time (events at that
//! microsecond included) and the fault is applied, so a fault takes effect at the same point
//! of the simulation however the caller splits its calls. That is what lets the pipeline
//! and the firmware replay ([`crate::firmware`]) see the same servos.

use std::collections::VecDeque;

use hexapod_bus::virtual_time::VirtualLine;
use hexapod_servo_sim::bus::{BusSim, Source, WireByte};

use crate::log::{Event, TeleopLog};

/// A change of one servo's data line at a given time.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct LineFault {
    /// When, µs of virtual time.
    pub t_us: u64,
    /// The servo's bus ID.
    pub servo_id: u8,
    /// Connected (true) or broken (false) from `t_us` on.
    pub connected: bool,
    /// Line of the log entry it came from (0: not from a log).
    pub line: usize,
}

/// The line faults of a log's `!disconnect` and `!reconnect` directives, in time order.
pub fn faults_of(log: &TeleopLog) -> Vec<LineFault> {
    log.entries
        .iter()
        .filter_map(|e| {
            let (servo_id, connected) = match e.event {
                Event::Disconnect(id) => (id, false),
                Event::Reconnect(id) => (id, true),
                _ => return None,
            };
            Some(LineFault {
                t_us: e.t_us,
                servo_id,
                connected,
                line: e.line,
            })
        })
        .collect()
}

/// A fault names a servo the simulated bus does not have.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct UnknownServo {
    /// The fault.
    pub fault: LineFault,
}

impl core::fmt::Display for UnknownServo {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        let verb = if self.fault.connected {
            "reconnect"
        } else {
            "disconnect"
        };
        if self.fault.line > 0 {
            write!(f, "line {}: ", self.fault.line)?;
        }
        write!(
            f,
            "cannot {verb} servo {}: no simulated servo has that ID",
            self.fault.servo_id
        )
    }
}

impl std::error::Error for UnknownServo {}

/// Faults still to apply, by servo index, in time order.
#[derive(Debug, Clone, Default)]
pub(crate) struct FaultSchedule {
    pending: VecDeque<(u64, usize, bool)>,
}

impl FaultSchedule {
    /// Resolves the servo IDs of `faults` on `sim`.
    pub(crate) fn new(sim: &BusSim, faults: &[LineFault]) -> Result<Self, UnknownServo> {
        let mut pending: Vec<(u64, usize, bool)> = Vec::with_capacity(faults.len());
        for &f in faults {
            let index = (0..sim.len())
                .find(|&i| {
                    sim.servo(i)
                        .is_some_and(|s| s.firmware().id() == f.servo_id)
                })
                .ok_or(UnknownServo { fault: f })?;
            pending.push((f.t_us, index, f.connected));
        }
        // Stable: faults at the same time apply in the given order.
        pending.sort_by_key(|p| p.0);
        Ok(FaultSchedule {
            pending: pending.into(),
        })
    }

    /// Runs `sim` up to `t_us`, applying every fault due by then at its own time.
    pub(crate) fn run_to(&mut self, sim: &mut BusSim, t_us: u64) {
        while let Some(&(t, index, connected)) = self.pending.front() {
            if t > t_us {
                break;
            }
            sim.advance(t);
            sim.set_connected(index, connected);
            self.pending.pop_front();
        }
        sim.advance(t_us);
    }
}

/// [`BusSim`] as a [`VirtualLine`]: the host's frames go on the simulated wire at the times
/// the scheduler sends them; the host receives every byte on the wire (its own echo and the
/// servos' responses) at the end of the byte's stop bit.
#[derive(Debug)]
pub struct SimLine {
    sim: BusSim,
    faults: FaultSchedule,
    echo: bool,
    rx: VecDeque<WireByte>,
}

impl SimLine {
    /// The line of `sim`, without faults. With `echo` false the host's own bytes are not
    /// handed back (an RS485 or two-wire adapter; the simulated wire still carries them).
    pub fn new(sim: BusSim, echo: bool) -> Self {
        SimLine {
            sim,
            faults: FaultSchedule::default(),
            echo,
            rx: VecDeque::new(),
        }
    }

    /// The line of `sim` with `faults` applied at their times.
    ///
    /// # Errors
    /// [`UnknownServo`] when a fault names an ID no simulated servo has.
    pub fn with_faults(
        sim: BusSim,
        echo: bool,
        faults: &[LineFault],
    ) -> Result<Self, UnknownServo> {
        let schedule = FaultSchedule::new(&sim, faults)?;
        Ok(SimLine {
            faults: schedule,
            ..SimLine::new(sim, echo)
        })
    }

    /// The simulator (reports, counters).
    pub fn sim(&self) -> &BusSim {
        &self.sim
    }

    /// The simulated bus, mutable (e.g. to take the body's IMU readings).
    pub fn sim_mut(&mut self) -> &mut BusSim {
        &mut self.sim
    }

    /// Runs the simulation up to `t_us` (faults included) and queues the bytes the host
    /// received.
    fn run_to(&mut self, t_us: u64) {
        self.faults.run_to(&mut self.sim, t_us);
        while let Some(b) = self.sim.pop_wire_byte() {
            if self.echo || b.source != Source::Host {
                self.rx.push_back(b);
            }
        }
    }
}

impl VirtualLine for SimLine {
    fn send(&mut self, bytes: &[u8], t_us: u64) {
        self.run_to(t_us);
        self.sim.feed_host_bytes(bytes, t_us);
    }

    fn next_rx_us(&self) -> Option<u64> {
        if let Some(b) = self.rx.front() {
            return Some(b.end_us);
        }
        // The next thing that can put a byte on the wire (it may turn out to be nothing, a
        // lost response: the caller then finds no byte and polls on).
        let t = self.sim.next_output_us();
        (t != u64::MAX).then_some(t)
    }

    fn advance(&mut self, t_us: u64, out: &mut [u8]) -> usize {
        self.run_to(t_us);
        let mut n = 0;
        while n < out.len() {
            match self.rx.front() {
                Some(b) if b.end_us <= t_us => {
                    out[n] = b.byte;
                    n += 1;
                    self.rx.pop_front();
                }
                _ => break,
            }
        }
        n
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use hexapod_servo_sim::config::SimConfig;
    use servo_fw::protocol::{Request, Response};
    use servo_fw::registers::Register;

    fn read_pos(id: u8) -> Vec<u8> {
        let mut buf = [0u8; servo_fw::protocol::MAX_FRAME_LEN];
        let n = Request::read(id, Register::PresentPosition as u8, 2)
            .emit(&mut buf)
            .unwrap();
        buf[..n].to_vec()
    }

    fn sim(servos: usize) -> BusSim {
        BusSim::new(&SimConfig {
            servos,
            ..SimConfig::default()
        })
        .unwrap()
    }

    /// Sends `frame` at `t` and collects what the host receives in the next 2 ms.
    fn exchange(line: &mut SimLine, frame: &[u8], t: u64) -> Vec<u8> {
        line.send(frame, t);
        let mut got = Vec::new();
        let mut buf = [0u8; 4];
        while let Some(at) = line.next_rx_us().filter(|&at| at <= t + 2_000) {
            let n = line.advance(at, &mut buf);
            got.extend_from_slice(&buf[..n]);
        }
        got
    }

    #[test]
    fn the_host_gets_its_echo_then_the_response() {
        let mut line = SimLine::new(sim(2), true);
        let req = read_pos(2);
        let got = exchange(&mut line, &req, 5_000);
        assert_eq!(got[..req.len()], req[..]);
        assert_eq!(Response::parse_bytes(&got[req.len()..]).unwrap().id, 2);
        // Without echo only the response comes back.
        let mut line = SimLine::new(sim(2), false);
        let got = exchange(&mut line, &req, 5_000);
        assert_eq!(Response::parse_bytes(&got).unwrap().id, 2);
    }

    #[test]
    fn a_fault_applies_at_its_time_however_the_calls_are_split() {
        let faults = [
            LineFault {
                t_us: 10_000,
                servo_id: 1,
                connected: false,
                line: 0,
            },
            LineFault {
                t_us: 20_000,
                servo_id: 1,
                connected: true,
                line: 0,
            },
        ];
        let mut line = SimLine::with_faults(sim(2), false, &faults).unwrap();
        let req = read_pos(1);
        assert!(!exchange(&mut line, &req, 5_000).is_empty());
        // One big jump over the disconnection time still applies it.
        assert!(exchange(&mut line, &req, 15_000).is_empty());
        assert_eq!(line.sim().is_connected(0), Some(false));
        assert!(!exchange(&mut line, &req, 25_000).is_empty());
    }

    #[test]
    fn a_fault_on_an_unknown_servo_is_refused() {
        let f = LineFault {
            t_us: 0,
            servo_id: 9,
            connected: false,
            line: 4,
        };
        let e = SimLine::with_faults(sim(2), true, &[f]).unwrap_err();
        assert_eq!(e.fault, f);
        assert_eq!(
            e.to_string(),
            "line 4: cannot disconnect servo 9: no simulated servo has that ID"
        );
    }
}

//! The bus node core: the scheduler driven through whole cycles on a line and a clock, with
//! the joint targets taken before every target frame, and the statistics and feedback the
//! process publishes. No threads, no IPC: the bus process drives it on its serial port and
//! CLOCK_MONOTONIC ([`crate::port::RealIo`]), the replay, the tests and the benches on a
//! simulated line in virtual time ([`crate::virtual_time::VirtualIo`]). One driver, so a
//! replay runs exactly the loop the robot runs.
//!
//! ```text
//!   run_cycle(io, targets, on_wire):
//!     begin_cycle(now, targets.latest(now))
//!     loop match poll(now):
//!       Targets        -> offer_targets(now, targets.latest(now))    before every target frame
//!       Transmit(t)    -> io.write_frame(t.bytes); on_transmitted(io.now_us())
//!       WaitUntil(t)   -> io.sleep_until(t)
//!       WaitRx{d}      -> io.read_until(buf, d); on_rx_bytes(bytes, io.now_us())
//!       CycleDone(r)   -> statistics; return r
//!     every wire event of the scheduler's tap -> on_wire
//! ```
//!
//! The steady-state cycle allocates nothing and logs nothing (`tests/no_alloc.rs`).

use rustix::io::Errno;
use shm_types::{BusState, BusStats, JointTargets, LinkState, ServoFeedback, NOT_AVAILABLE_US};

mod state;
pub use state::LoopState;

use crate::schedule::{
    Action, CycleReport, SafetyState, ScheduleError, Scheduler, TargetsIn, WireEvent, MAX_SERVOS,
};

/// The line and the clock the loop runs on.
pub trait BusIo {
    /// Now, µs.
    fn now_us(&mut self) -> u64;
    /// Returns at `t_us` or soon after.
    fn sleep_until(&mut self, t_us: u64);
    /// Writes a whole frame.
    ///
    /// # Errors
    /// The OS error.
    fn write_frame(&mut self, bytes: &[u8]) -> Result<(), Errno>;
    /// Waits until bytes can be read or `deadline_us` comes, then reads what is there (0 at
    /// the deadline).
    ///
    /// # Errors
    /// The OS error.
    fn read_until(&mut self, buf: &mut [u8], deadline_us: u64) -> Result<usize, Errno>;
}

/// Where the loop gets its joint targets: the latest sample, if a new one arrived since the
/// last call (`None`: hold what it has).
pub trait TargetSource {
    /// The newest sample published by `now_us`, if it is new.
    fn latest(&mut self, now_us: u64) -> Option<JointTargets>;
}

impl<F: FnMut(u64) -> Option<JointTargets>> TargetSource for F {
    fn latest(&mut self, now_us: u64) -> Option<JointTargets> {
        self(now_us)
    }
}

/// Cycles in a row whose reads all went unanswered before the link counts as down
/// ([`BusLoop::link_down`]): about 0.1 s at the usual 10 ms cycle.
pub const LINK_DOWN_CYCLES: u32 = 10;

/// Counters of the loop itself (beyond the scheduler's).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize)]
pub struct LoopCounters {
    /// Port reads or writes that failed.
    pub io_errors: u64,
    /// Cycles in which a frame started more than one frame slot after its earliest time.
    pub missed_cycles: u64,
    /// Times the link went down ([`BusLoop::link_down`] became true).
    pub link_downs: u64,
    /// Times the port was reopened ([`BusLoop::on_reopened`]).
    pub reopens: u64,
}

/// The bus node core. See the module documentation.
#[derive(Debug)]
pub struct BusLoop {
    sched: Scheduler,
    angles: [f64; MAX_SERVOS],
    fresh: u64,
    have_targets: bool,
    targets_seq: u64,
    input_time_ns: u64,
    rx_buf: [u8; 64],
    counters: LoopCounters,
    stats: BusStats,
    cycle_sum_us: u64,
    cycle_n: u64,
    last_io_error: bool,
    /// Cycles in a row with reads and not one response.
    silent_cycles: u32,
    link_down: bool,
}

impl BusLoop {
    /// A loop around `sched`; with `tap`, every frame on the wire goes to the `on_wire` of
    /// [`BusLoop::run_cycle`] (the trace).
    pub fn new(mut sched: Scheduler, tap: bool) -> Self {
        sched.set_wire_tap(tap);
        BusLoop {
            sched,
            angles: [0.0; MAX_SERVOS],
            fresh: 0,
            have_targets: false,
            targets_seq: 0,
            input_time_ns: 0,
            rx_buf: [0; 64],
            counters: LoopCounters::default(),
            stats: BusStats::default(),
            cycle_sum_us: 0,
            cycle_n: 0,
            last_io_error: false,
            silent_cycles: 0,
            link_down: false,
        }
    }

    /// The scheduler.
    pub fn scheduler(&self) -> &Scheduler {
        &self.sched
    }

    /// The loop's own counters.
    pub fn counters(&self) -> &LoopCounters {
        &self.counters
    }

    /// Whether the last cycle had a port error.
    pub fn had_io_error(&self) -> bool {
        self.last_io_error
    }

    /// Whether the link is down: the last cycle had a port error, or no servo answered any
    /// read for [`LINK_DOWN_CYCLES`] cycles in a row. Published as [`BusState::LinkDown`]
    /// (never "running" while no servo answers); the process reopens the port.
    pub fn link_down(&self) -> bool {
        self.link_down
    }

    /// The port was reopened (the servos behind it may have restarted): the servos are
    /// re-initialised as after motors-off (targets, then motor enable; see
    /// [`Scheduler::reinitialise`]). The link stays down until a servo answers.
    pub fn on_reopened(&mut self) {
        self.counters.reopens += 1;
        self.sched.reinitialise();
    }

    /// Counts a port failure outside the cycle (a failed reopen).
    pub fn count_io_error(&mut self) {
        self.counters.io_errors += 1;
    }

    fn update_link(&mut self, r: &CycleReport) {
        if r.responses > 0 {
            self.silent_cycles = 0;
        } else if r.reads > 0 {
            self.silent_cycles = self.silent_cycles.saturating_add(1);
        }
        let down = self.last_io_error || self.silent_cycles >= LINK_DOWN_CYCLES;
        if down && !self.link_down {
            self.counters.link_downs += 1;
        }
        self.link_down = down;
    }

    /// Copies a new sample into the held angles.
    fn absorb(&mut self, t: Option<JointTargets>) {
        if let Some(t) = t {
            for (dst, src) in self.angles.iter_mut().zip(t.angles.iter().flatten()) {
                *dst = *src;
            }
            self.fresh = self.fresh.wrapping_add(1);
            self.have_targets = true;
            self.targets_seq = t.stamp.seq;
            self.input_time_ns = t.stamp.input_time_ns;
        }
    }

    /// Runs one cycle on `io`: the latest targets from `targets` at the start and before
    /// every target frame (a sample is copied whole; none new: the last one is held), every
    /// wire event to `on_wire` in wire order, and the statistics updated.
    ///
    /// # Errors
    /// [`ScheduleError`] from the scheduler (a sample with the wrong angle count).
    pub fn run_cycle<I: BusIo + ?Sized, T: TargetSource + ?Sized>(
        &mut self,
        io: &mut I,
        targets: &mut T,
        mut on_wire: impl FnMut(&WireEvent),
    ) -> Result<CycleReport, ScheduleError> {
        let now = io.now_us();
        self.absorb(targets.latest(now));
        let n = self.sched.servo_count();
        let view = targets_view(
            &self.angles[..n],
            self.have_targets,
            self.fresh,
            self.input_time_ns,
        );
        self.sched.begin_cycle(now, view)?;
        self.last_io_error = false;
        let report = loop {
            let now = io.now_us();
            let done = match self.sched.poll(now) {
                Action::Targets => {
                    let latest = targets.latest(now);
                    if latest.is_some() {
                        self.absorb(latest);
                        let view = targets_view(
                            &self.angles[..n],
                            self.have_targets,
                            self.fresh,
                            self.input_time_ns,
                        );
                        self.sched.offer_targets(now, view)?;
                    }
                    None
                }
                Action::Transmit(t) => {
                    let r = io.write_frame(t.bytes);
                    let after = io.now_us();
                    self.sched.on_transmitted(after);
                    if r.is_err() {
                        self.counters.io_errors += 1;
                        self.last_io_error = true;
                    }
                    None
                }
                Action::WaitUntil(t) => {
                    io.sleep_until(t);
                    None
                }
                Action::WaitRx { deadline } => {
                    match io.read_until(&mut self.rx_buf, deadline) {
                        Ok(0) => {}
                        Ok(k) => {
                            let at = io.now_us();
                            self.sched.on_rx_bytes(&self.rx_buf[..k], at);
                        }
                        Err(_) => {
                            self.counters.io_errors += 1;
                            self.last_io_error = true;
                            // Do not spin on a broken port: wait out the deadline.
                            io.sleep_until(deadline);
                        }
                    }
                    None
                }
                Action::CycleDone(r) => Some(r),
                // Not reachable after begin_cycle; end the cycle rather than spin.
                Action::Idle => Some(CycleReport::default()),
            };
            while let Some(ev) = self.sched.pop_wire_event() {
                on_wire(&ev);
            }
            if let Some(r) = done {
                break r;
            }
        };
        self.update_link(&report);
        self.update_stats(&report);
        Ok(report)
    }

    fn update_stats(&mut self, r: &CycleReport) {
        let c = self.sched.counters();
        let slot = crate::rules::frame_us(12, self.sched.config().baud)
            + u64::from(self.sched.config().rules.inter_frame_gap_us);
        if r.lateness_max_us > slot {
            self.counters.missed_cycles += 1;
        }
        let s = &mut self.stats;
        s.cycles = c.cycles;
        s.frames_tx = c.frames_tx;
        s.frames_rx = c.responses;
        s.crc_errors = c.crc_errors;
        s.timeouts = c.timeouts;
        s.retries = c.retries;
        s.clamps = c.clamps + c.invalid_targets;
        s.rule_violations = c.rule_violations;
        s.collisions = c.collisions;
        s.missed_cycles = self.counters.missed_cycles;
        s.targets_seq = self.targets_seq;
        if r.period_us > 0 {
            let p = u32::try_from(r.period_us).unwrap_or(u32::MAX);
            s.cycle_time_last_us = p;
            s.cycle_time_min_us = s.cycle_time_min_us.min(p);
            s.cycle_time_max_us = s.cycle_time_max_us.max(p);
            self.cycle_sum_us += r.period_us;
            self.cycle_n += 1;
            s.cycle_time_mean_us = (self.cycle_sum_us as f64 / self.cycle_n as f64) as f32;
        }
        // Input to wire, once per teleop input, in the cycle of its first target frame.
        s.input_time_ns = [0; shm_types::INPUTS_PER_STATS];
        s.input_to_wire_us = [NOT_AVAILABLE_US; shm_types::INPUTS_PER_STATS];
        let k = usize::from(r.inputs_on_wire).min(shm_types::INPUTS_PER_STATS);
        for i in 0..k {
            let lat = r.input_latency_ns[i];
            s.input_time_ns[i] = r.input_time_ns[i];
            s.input_to_wire_us[i] = u32::try_from(lat / 1000).unwrap_or(NOT_AVAILABLE_US - 1);
        }
        let mut mask = 0u32;
        for (i, st) in self.sched.servos().enumerate().take(32) {
            if st.health == crate::schedule::ServoHealth::Offline {
                mask |= 1 << i;
            }
        }
        s.offline_mask = mask;
        s.servos_offline = mask.count_ones() as u8;
        s.state = if self.link_down {
            BusState::LinkDown
        } else {
            bus_state(r.safety)
        }
        .code();
    }

    /// The statistics after the last cycle (unstamped).
    pub fn stats(&self) -> BusStats {
        self.stats
    }

    /// `input_time_ns` of the joint targets in use.
    pub fn input_time_ns(&self) -> u64 {
        self.input_time_ns
    }

    /// The servo feedback as of `now_us` (unstamped).
    pub fn feedback(&self, now_us: u64) -> ServoFeedback {
        let mut f = ServoFeedback::default();
        let age = |at: u64| u32::try_from(now_us.saturating_sub(at)).unwrap_or(u32::MAX - 1);
        for (i, st) in self.sched.servos().enumerate().take(f.position.len()) {
            if let Some(p) = st.position_counts {
                f.position[i] = p;
                f.position_age_us[i] = age(st.position_at_us);
            }
            if let Some(a) = st.current_a {
                f.current[i] = a;
                f.current_age_us[i] = age(st.current_at_us);
            }
            if let Some(t) = st.target_counts {
                f.target[i] = t;
            }
            f.error[i] = st.error;
            f.link[i] = if st.health == crate::schedule::ServoHealth::Offline {
                LinkState::Offline
            } else if st.consecutive_timeouts > 0 {
                LinkState::Timeout
            } else if st.last_response_us.is_some() {
                LinkState::Online
            } else {
                LinkState::Unknown
            }
            .code();
        }
        f
    }
}

fn targets_view(angles: &[f64], have: bool, seq: u64, input_time_ns: u64) -> Option<TargetsIn<'_>> {
    have.then_some(TargetsIn {
        seq,
        input_time_ns,
        angles_rad: angles,
    })
}

/// The published bus state of a safety state.
pub fn bus_state(s: SafetyState) -> BusState {
    match s {
        SafetyState::NoTargets => BusState::Waiting,
        SafetyState::Holding => BusState::Holding,
        SafetyState::MotorsOff => BusState::MotorsOff,
        _ => BusState::Running,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::schedule::{ScheduleConfig, Scheduler};
    use crate::virtual_time::{IdealServos, VirtualIo, VirtualLine};
    use servo_fw::protocol::{Operation, Request};
    use servo_fw::registers::Register;

    /// Ideal servos behind a line that can be cut (a dead simulator, an unplugged adapter):
    /// while cut nothing arrives, not even the echo.
    struct Cuttable {
        inner: IdealServos,
        cut: bool,
    }

    impl VirtualLine for Cuttable {
        fn send(&mut self, bytes: &[u8], t_us: u64) {
            if !self.cut {
                self.inner.send(bytes, t_us);
            }
        }
        fn next_rx_us(&self) -> Option<u64> {
            if self.cut {
                None
            } else {
                self.inner.next_rx_us()
            }
        }
        fn advance(&mut self, t_us: u64, out: &mut [u8]) -> usize {
            if self.cut {
                0
            } else {
                self.inner.advance(t_us, out)
            }
        }
    }

    /// Ideal servos whose every byte reaches the host `delay_us` late (a USB adapter that
    /// holds its receive buffer, a stalled host): echoes come after their timeout.
    struct Late {
        inner: IdealServos,
        delay_us: u64,
    }

    impl VirtualLine for Late {
        fn send(&mut self, bytes: &[u8], t_us: u64) {
            self.inner.send(bytes, t_us);
        }
        fn next_rx_us(&self) -> Option<u64> {
            self.inner.next_rx_us().map(|t| t + self.delay_us)
        }
        fn advance(&mut self, t_us: u64, out: &mut [u8]) -> usize {
            self.inner.advance(t_us.saturating_sub(self.delay_us), out)
        }
    }

    #[test]
    fn late_echo_bytes_are_never_recorded_or_parsed_as_servo_bytes() {
        // Issue 13, defect 6: the tail of a late echo and the echo of a read request were
        // recorded as one RX frame (and fed to the response parser).
        let cfg = rt_config::Config::default();
        let joints: Vec<_> = cfg.robot.joints_in_bus_order().collect();
        let mut sc = ScheduleConfig::from_config(&cfg.bus, &cfg.safety);
        sc.echo = rt_config::EchoMode::Echo;
        sc.echo_timeout_us = 100;
        sc.response_timeout_us = 2000;
        let ids: Vec<u8> = joints.iter().map(|j| j.servo_id).collect();
        let line = Late {
            inner: IdealServos::new(&ids, sc.baud, true, 40),
            delay_us: 300,
        };
        let mut lp = BusLoop::new(Scheduler::new(sc, &joints).unwrap(), true);
        let mut io = VirtualIo::new(line, 1000);
        let mut ev = Vec::new();
        for seq in 1..=20 {
            let mut t = JointTargets::default();
            t.stamp.seq = seq;
            let mut once = Some(t);
            lp.run_cycle(&mut io, &mut |_| once.take(), |e| ev.push(*e))
                .unwrap();
        }
        let tx: Vec<&[u8]> = ev.iter().filter(|e| e.tx).map(|e| e.frame()).collect();
        let echo_in_rx = ev
            .iter()
            .filter(|e| !e.tx)
            .filter(|e| {
                tx.iter()
                    .any(|f| e.frame().windows(f.len()).any(|w| w == *f))
            })
            .count();
        let c = lp.scheduler().counters();
        assert_eq!(echo_in_rx, 0, "RX records holding a host frame's echo");
        assert!(c.late_echo_bytes > 0, "{c:?}");
        assert!(c.responses > 0, "the reads were still answered: {c:?}");
    }

    fn rig() -> (BusLoop, VirtualIo<Cuttable>) {
        let mut cfg = rt_config::Config::default();
        // Single-servo frames, so that each servo's motor-enable write can be counted.
        cfg.bus.protocol = rt_config::BusProtocol::Thesis;
        let joints: Vec<_> = cfg.robot.joints_in_bus_order().collect();
        let sc = ScheduleConfig::from_config(&cfg.bus, &cfg.safety);
        let ids: Vec<u8> = joints.iter().map(|j| j.servo_id).collect();
        let line = Cuttable {
            inner: IdealServos::new(&ids, sc.baud, sc.echo == rt_config::EchoMode::Echo, 40),
            cut: false,
        };
        let lp = BusLoop::new(Scheduler::new(sc, &joints).unwrap(), true);
        (lp, VirtualIo::new(line, 1000))
    }

    fn cycle(lp: &mut BusLoop, io: &mut VirtualIo<Cuttable>, seq: u64, ev: &mut Vec<WireEvent>) {
        let mut t = JointTargets::default();
        t.stamp.seq = seq;
        let mut once = Some(t);
        lp.run_cycle(io, &mut |_| once.take(), |e| ev.push(*e))
            .unwrap();
    }

    fn motor_enables(ev: &[WireEvent]) -> usize {
        ev.iter()
            .filter(|e| e.tx)
            .filter_map(|e| Request::parse_bytes(e.frame()).ok())
            .filter(|r| {
                r.register == Register::MotorEnable as u8
                    && matches!(r.op, Operation::Write(p) if p.as_slice() == [1])
            })
            .count()
    }

    #[test]
    fn a_silent_line_is_link_down_never_running_and_a_reopen_reinitialises() {
        let (mut lp, mut io) = rig();
        let mut ev = Vec::new();
        let mut seq = 0;
        for _ in 0..20 {
            seq += 1;
            cycle(&mut lp, &mut io, seq, &mut ev);
        }
        assert_eq!(lp.stats().state(), Ok(BusState::Running));
        assert!(!lp.link_down());

        // The line goes dead: within LINK_DOWN_CYCLES cycles of fresh targets the bus says
        // so, and from then on never "running".
        io.line.cut = true;
        let mut states = Vec::new();
        for _ in 0..3 * LINK_DOWN_CYCLES {
            seq += 1;
            cycle(&mut lp, &mut io, seq, &mut ev);
            states.push(lp.stats().state().unwrap());
        }
        let first_down = states
            .iter()
            .position(|s| *s == BusState::LinkDown)
            .expect("link down reported");
        assert!(first_down < LINK_DOWN_CYCLES as usize, "{states:?}");
        assert!(states[first_down..]
            .iter()
            .all(|s| *s == BusState::LinkDown));
        assert_eq!(lp.counters().link_downs, 1);

        // Reopened onto servos that just powered up: targets, then motor enable again.
        io.line.cut = false;
        lp.on_reopened();
        ev.clear();
        for _ in 0..5 {
            seq += 1;
            cycle(&mut lp, &mut io, seq, &mut ev);
        }
        assert!(!lp.link_down());
        assert_eq!(lp.stats().state(), Ok(BusState::Running));
        // Every servo once by the re-enabling of the whole bus; a servo the outage had
        // marked offline and that answers afterwards is re-initialised once more on its own
        // (Scheduler::reinit_frames: target, then motor enable; harmless to a running servo).
        let enables = motor_enables(&ev);
        assert!((30..=30 + 2 * 5).contains(&enables), "{enables}");
        assert!(lp
            .scheduler()
            .servos()
            .all(|s| s.health != crate::schedule::ServoHealth::Offline));
        assert_eq!(lp.counters().reopens, 1);
    }
}

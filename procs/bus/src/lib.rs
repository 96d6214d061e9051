//! The UART bus scheduler of the hexapod: joint angles in, servo frames on one 1-wire
//! half-duplex line out, feedback and statistics back, and traces of it all.
//!
//! # Parts
//!
//! - [`schedule`]: the sans-IO scheduler. A state machine with `poll(now) -> Action`; it keeps
//!   the timing rules, converts joint angles to counts, handles echoes, responses, timeouts and
//!   retries, and runs the safety states. No clock, no port, no allocation.
//! - [`bus_loop`]: the bus node core, [`bus_loop::BusLoop`]: whole cycles of the scheduler on
//!   a [`bus_loop::BusIo`] (line + clock), with the latest joint targets taken before every
//!   target frame, and the statistics and feedback the process publishes. The one cycle
//!   driver: the process runs it on the serial port ([`port::RealIo`]), the replay, tests and
//!   benches in virtual time ([`virtual_time::VirtualIo`]).
//! - [`trace`]: the trace format of ARCHITECTURE.md section 8, its writer and parser, and a
//!   checker of CRCs and timing rules. The scheduler runs the same checker online on its own
//!   frames, so `BusStats::rule_violations` is the verdict `hexapod trace check` would give.
//! - [`rules`]: the rules themselves and the frame duration at a baud rate.
//! - [`virtual_time`]: the simulated line in virtual time, with a small ideal-servo line model.
//! - [`port`]: the serial line (a device or the simulator's pty) and the process's I/O.
//! - [`handoff`]: what the real-time thread exchanges with the rest of the process without
//!   blocking: its input from shared memory, its telemetry and its trace through wait-free rings.
//! - [`shell`]: the bus process (on `hexapod-node`): the real-time thread that owns the port and
//!   runs the loop, the main thread that publishes feedback, statistics and heartbeats over
//!   iceoryx2, and the trace writer.
//! - [`swap`]: `hexapod swap bus`, the hand-over of the open serial port and the loop's state
//!   to a new bus process at a cycle boundary (make before break).
//! - [`cli`]: `hexapod proc bus` and `hexapod trace check`.
//!
//! All framing comes from `servo_fw::protocol`, the codec the firmware runs.
//!
//! # Rules (ARCHITECTURE.md section 7)
//!
//! A frame of n bytes lasts n × 10 / baud (at 1 Mbaud a 12-byte target write is 120 µs).
//!
//! - At least 180 µs of idle line from the end of any frame (host or servo) to the start of
//!   the next host frame.
//! - Per servo, from the end of a host frame to it until the start of the next host frame to
//!   it: at least 5 ms after a target-position write, 2 ms after any other frame.
//! - A read holds the line until its response has ended (the gap counts from there) or until
//!   `response_timeout_us` after the request.
//!
//! The scheduler computes each frame's earliest start from these and never sends earlier; the
//! shell only ever makes frames later.
//!
//! # Cycle layout
//!
//! A cycle writes every servo's target once, in bus order (leg 1 joint 1 first), plus
//! `reads_per_cycle` reads rotating over the servos (present position; with `read_current`,
//! every second pass reads the current instead). A read of servo s goes right after the target
//! write of servo (s + 17) mod 30: 17 write slots of 300 µs are the first that cover s's 5 ms
//! busy time after its own write, so the read costs only its own line time and never stalls the
//! line (a read that wraps into the start of the cycle is still 13 slots = 3.9 ms before s's
//! next write, above the 2 ms rule). Cycles run back to back.
//!
//! Right before each target write the scheduler asks for the latest joint targets
//! ([`schedule::Action::Targets`]; in the process a shared-memory read, no system call), so a
//! new sample reaches the wire in the next frame slot, not at the next cycle: the servos
//! written after it in the same cycle get the new targets, the ones before get them in the
//! next cycle. The input-to-wire latency of each teleop input is measured once, at the first
//! target write that carries it.
//!
//! ```text
//!  t (µs)  0    300   600        5100  5400  5700       ...            9000 + reads
//!          |W1  |W2   |W3  ...   |W18  |W19 R2 |W20 ...        |W30    |W1 (next cycle)
//!          |<-->|                       |  |<>|
//!          120 µs frame + 180 µs gap    |  read of servo 2: 100 µs request, the servo's
//!                                       |  response delay, 110 µs response, 180 µs gap
//!  servo 2: written at 300..420, busy until 5420; read at ≥ 5400 + (its slot after W19)
//! ```
//!
//! With no reads a cycle is exactly the floor 30 × (120 + 180) µs = 9.0 ms; each read adds
//! its request (100 µs), the servo's response delay, its response (110 or 130 µs) and one gap
//! (180 µs). Measured in virtual time against the servo simulator (`cargo bench --bench
//! bus`): 9.000 ms with no reads, 10.2 ms with the default 2 reads, 12.6 ms with 6, and no
//! rule violation (online checker, trace checker and the firmware's own lost-frame count).
//! Failed frames (collision, timeout, CRC error) are retried once at the end of their cycle,
//! where the rules are enforced by waiting if needed.
//!
//! # Sync cycles (protocol version 2, docs/PROTOCOL.md)
//!
//! `[bus] protocol` (`rt_config::BusProtocol`): with `auto` (the default) or `sync` the first
//! cycle reads register 13 (protocol version) of every servo, one single read each (an old
//! servo answers error 3: version 1; no answer after the retry: unknown). Sync frames are
//! used only when every servo answered 2; otherwise `auto` stays on the thesis protocol and
//! `sync` refuses to run ([`schedule::ScheduleError::SyncRefused`], naming the servo). The
//! choice is [`schedule::Scheduler::protocol`]; `thesis` starts at once. A servo that is
//! offline at start therefore keeps an `auto` bus on the thesis protocol.
//!
//! A sync cycle is one sync write of every servo's target (100 bytes, 1.0 ms at 1 Mbaud; the
//! latest targets are asked for right before it, as before every single target write), then,
//! every `sync_read_every` cycles, a sync read of all 30 positions in bus order (40 bytes):
//! the k-th servo answers at its response delay + k × 130 µs after the request. A response
//! missing from its slot is a read timeout of that servo (counted, `consecutive_timeouts`),
//! seen when a later servo answers or at `response_timeout_us` + k × slot; the others keep
//! theirs. Sync reads are not retried; positions only (`read_current` is thesis-only).
//!
//! ```text
//!  t (µs)  0          1000  1180        1580    1780 (delay 200)          5660  5840
//!          |sync write 30 targets|gap|sync read|   R1 |R2 | ...         |R30  |gap|next cycle
//!  reads off: sync write, then the next one 2.2 ms after its start (one per servo control
//!  period): a new target to every servo every 2.2 ms
//! ```
//!
//! The rules add: a listed servo is busy 100 µs after a sync frame (`Rules::sync_busy_us`),
//! at most one sync write per 2.2 ms start to start (`Rules::sync_write_period_us`), and the
//! 180 µs gap counts from the end of the last response. In the second cycle of re-enabling,
//! a sync write of motor enable 1 follows the targets 2.2 ms after them (with a read between
//! when the cycle reads). Measured in virtual time against the servo simulator (`cargo bench
//! --bench bus_sync`): see benches/README.md.
//!
//! # Echo modes
//!
//! - `echo`: every byte sent comes back on the receive line. The scheduler compares the echo
//!   with what it sent, asynchronously (it does not wait for the echo before timing the next
//!   frame; the frame's start is the time the write returned, so its computed end is never
//!   before the real one). A mismatch, or an echo not complete `echo_timeout_us` after the frame
//!   ended, is a collision: counted, and a failed write is retried. Before a response, the
//!   request's echo is consumed from the byte stream first.
//! - `rs485`: the kernel's RS485 mode switches the driver; nothing comes back.
//! - `none`: a two-wire adapter; nothing comes back.
//!
//! # Safety states (ARCHITECTURE.md section 11)
//!
//! ```text
//!   NoTargets ──fresh──► Enabling ──► Enabled ──► Active ◄──fresh── Holding
//!   (motor-enable 0       (targets,    (targets +    (fresh          (targets older than
//!    every cycle,          motors      motor-enable  targets)         joint_hold_ms: the
//!    reads go on)          still off)  1 after each                    last ones again)
//!       ▲                              servo's busy time)                    │
//!       └────── MotorsOff ◄──── targets older than motors_off_ms ───────────┘
//!               (motor-enable 0 every cycle, reads go on; fresh targets → Enabling)
//! ```
//!
//! A sample is fresh when its `seq` differs from the last one. Its angles are converted with
//! each joint's mapping (`rt_config::JointConfig::theta_to_counts`): out-of-limit angles are
//! clamped and counted; a NaN or infinite angle is counted and that servo keeps its previous
//! target (none: it gets no target write), so no NaN or out-of-limit position reaches the
//! wire. Re-enabling writes the targets a whole cycle before the motors are switched on, so a
//! servo never powers up towards a stale position.
//!
//! # Traces
//!
//! With a trace, `TX` lines are the host's frames as sent and `RX` lines the servos'
//! responses as received (echoes are checked, not recorded, late ones included); see
//! [`trace`]. A bus restarted during a run appends to the run's trace after a
//! [`trace::RESTART_MARK`] line, on the same clock origin; a bus that took over from a running
//! one (`hexapod swap bus`) after a [`trace::HANDOVER_MARK`] line, across which the checker
//! keeps its per-servo timing (the spacing rules are checked across the swap).
//!
//! # Start-up and hot swap
//!
//! The bus process starts from the measured positions
//! ([`schedule::Scheduler::start_from_measured`]): its first cycle (after the protocol probe)
//! only reads every servo's position, so servos left holding by a crashed bus keep holding
//! (repeated, up to five cycles, while a servo has not answered); then each servo's targets ramp from where it is to the current target at no more than
//! [`schedule::RESUME_DEG_PER_S`] (360°/s: 3.6° per 10 ms, half the gait planner's largest
//! step per period while walking), never a jump. A bus started for a swap instead takes the
//! port and the whole state over from the running one ([`swap`]): its first frame keeps the
//! inter-frame gap and every servo's spacing after the old one's last frames.
//!
//! # Link down
//!
//! When no servo answers a read for [`bus_loop::LINK_DOWN_CYCLES`] cycles in a row, or the
//! port fails, the bus publishes `BusState::LinkDown` (never "running" while no servo
//! answers) and keeps cycling; the process reopens the port every 200 ms until servos answer,
//! and also reopens it when the port's path names another device (a restarted simulator's new
//! pseudo-terminal, a re-enumerated USB adapter). After a reopen the servos are
//! re-initialised: a cycle of targets, then motor enable (`Scheduler::reinitialise`).
//!
//! # Protection trips
//!
//! A servo whose over-current or over-temperature protection tripped answers with error 2
//! (`ErrorCode::Protection`, latched in the firmware, motor off) until its motor is enabled
//! again. The error byte of each servo's last response is published in
//! `ServoFeedback.error`; while any servo reports error 2 the bus process's health is
//! `degraded` (the STATE column of `hexapod status`), and the process logs a warning naming
//! the servos (`leg L joint J`) when one trips, and a note when none reports it any more.

//!
//! # Servo health
//!
//! The scheduler keeps a health table ([`schedule::ServoHealth`] in each
//! [`schedule::ServoState`]): a servo whose reads fail `offline_after` times in a row (3) is
//! offline: left out of the read rotation and the sync read, so the cycle does not wait for
//! it, and probed with one position read every `probe_every` cycles (10). When it answers it
//! is re-initialised by [`schedule::Scheduler::reinit_frames`] (its current target, then
//! motor enable; the one place to extend). While the motors run, one servo's motor enable is
//! read every `enable_check_every` cycles (5): a 0 is a reset (a brown-out) and every servo is
//! re-initialised. If no servo answers at all the line is at fault: nobody is left out, and
//! the link-down handling above takes over. Offline servos are published in
//! `BusStats.offline_mask` and `ServoFeedback.link`; teleop then stops walking (see
//! docs/RELIABILITY.md).

pub mod bus_loop;
pub mod cli;
pub mod handoff;
pub mod port;
pub mod rules;
pub mod schedule;
pub mod shell;
pub mod swap;
pub mod trace;
pub mod virtual_time;
mod wire;

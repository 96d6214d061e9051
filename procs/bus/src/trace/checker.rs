//! The online rule checker: fed the frames of a bus run in order, it verifies CRCs and the
//! timing rules of ARCHITECTURE.md section 7 and cuts the run into cycles. It does not
//! allocate, so the scheduler runs one on its own wire events.
//!
//! # What the checker verifies
//!
//! - every frame parses with the servo-fw codec (header, layout, CRC): "bad CRC at line 12";
//! - no frame starts before the previous one ended (the line is half duplex);
//! - before each host frame, at least the inter-frame gap of idle line since the end of the
//!   previous frame, whichever side sent it: "gap 150 us < 180 us before line 42";
//! - per servo, at least 5 ms from the end of a target-position write and 2 ms from the end of
//!   any other host frame to it before the next host frame to it (a broadcast counts for
//!   every servo): "frame to servo 7 at line 80 only 3.2 ms after its target write at line 51
//!   (minimum 5.0 ms)".
//!
//! A read "holds the line until its response ends or times out": the checker sees this as the
//! gap rule applied after the response. Without a response it can only check the gap after
//! the request, since the trace does not carry the timeout.
//!
//! # Sync frames (protocol version 2, docs/PROTOCOL.md)
//!
//! Host frames are parsed with `AnyRequest`, so sync writes and sync reads are frames like
//! the others. A sync frame addresses every servo it lists: the per-servo rule applies to
//! each (a sync frame inside a servo's thesis busy time is diagnosed like a single frame),
//! and after it a listed servo is busy for the sync busy time (100 µs) only. A sync write of
//! target positions is a target write for every listed servo (cycles, missed targets). Plus:
//!
//! - at most one sync write per 2.2 ms, start to start: "sync write at line 9 only 1.8 ms
//!   after the sync write at line 5 (minimum 2.2 ms)";
//! - the k-th listed servo's response (k from 0) starts no earlier than k slots after the
//!   end of the sync read (slot = response time on the wire + 20 µs; the servos' response
//!   delay comes on top, which the trace does not carry), and the responses come in list
//!   order: "response of servo 4 at line 12 starts 300 us after the sync read at line 8,
//!   before its slot 3 (minimum 390 us)";
//! - the host sends nothing before the last response could have ended (k = N − 1, no
//!   delay): "frame at line 20 starts 900 us after the sync read at line 8, before its 30
//!   responses could end (minimum 3880 us)"; after the last response the gap rule gives the
//!   180 µs of idle line.
//!
//! # Cycles
//!
//! The bus marks the first frame of each scheduler cycle with a comment line `# cycle` before
//! it ([`Checker::begin_cycle`]), and a cycle runs from one mark to the next (a cycle without
//! target writes, such as the motor-enable frames before the first targets, is not counted).
//! A trace without marks (written by hand, or by another tool) is cut into cycles from the
//! target writes: a cycle starts at each target write to the servo that received the first
//! target write of the trace, unless no other servo was written since the last start (then it
//! is a retry of that write, inside the cycle); a retried write to that servo at the end of a
//! cycle then looks like a short cycle.

use std::fmt;

use servo_fw::protocol::{self, AnyRequest, Operation, ParseError, Response};
use servo_fw::registers::Register;

use super::format::Dir;
use crate::rules::{frame_us, Rules};

/// A rule a trace breaks.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[non_exhaustive]
pub enum Violation {
    /// Less idle line before a host frame than the inter-frame gap.
    Gap {
        /// Line of the frame sent too early.
        line: usize,
        /// Idle time before it, µs.
        gap_us: u64,
        /// Required gap, µs.
        min_us: u64,
    },
    /// A frame started before the previous frame ended.
    Overlap {
        /// Line of the frame that started too early.
        line: usize,
        /// Line of the frame it overlaps.
        prev_line: usize,
        /// How long the two overlap, µs.
        overlap_us: u64,
    },
    /// A host frame to a servo inside that servo's busy time after the previous one.
    ServoBusy {
        /// Line of the frame sent too early.
        line: usize,
        /// Servo ID.
        servo: u8,
        /// Line of the previous frame to that servo.
        prev_line: usize,
        /// The previous frame was a target-position write.
        after_target: bool,
        /// Time from the end of the previous frame to this one's start, µs.
        since_us: u64,
        /// Required time, µs.
        min_us: u64,
    },
    /// A frame failed its CRC.
    BadCrc {
        /// Line of the frame.
        line: usize,
        /// Who sent it.
        dir: Dir,
    },
    /// A frame is not a valid request or response for another reason.
    BadFrame {
        /// Line of the frame.
        line: usize,
        /// Who sent it.
        dir: Dir,
        /// What the codec said.
        error: ParseError,
    },
    /// A frame's time is before the previous frame's time.
    TimeBackwards {
        /// Line of the frame.
        line: usize,
        /// Line of the previous frame.
        prev_line: usize,
    },
    /// A sync write less than the sync write period after the previous one (start to start).
    SyncWritePeriod {
        /// Line of the sync write sent too early.
        line: usize,
        /// Line of the previous sync write.
        prev_line: usize,
        /// Time between their starts, µs.
        since_us: u64,
        /// Required time, µs.
        min_us: u64,
    },
    /// A response to a sync read before its servo's slot, or out of list order.
    SyncSlot {
        /// Line of the response.
        line: usize,
        /// Servo ID.
        servo: u8,
        /// Line of the sync read.
        read_line: usize,
        /// The servo's turn k in the list (from 0).
        turn: usize,
        /// Start of the response after the end of the sync read, µs.
        offset_us: u64,
        /// Earliest allowed start, µs after the end of the sync read (k slots).
        min_us: u64,
    },
    /// A host frame before the responses of a sync read could have ended.
    SyncReadCut {
        /// Line of the host frame.
        line: usize,
        /// Line of the sync read.
        read_line: usize,
        /// Servos the sync read listed.
        listed: usize,
        /// Start of the host frame after the end of the sync read, µs.
        since_us: u64,
        /// Earliest allowed start, µs after the end of the sync read.
        min_us: u64,
    },
}

impl Violation {
    /// True for the timing rules (gap, overlap, per-servo busy time, time order), false for
    /// frames that do not parse.
    pub fn is_timing(&self) -> bool {
        !matches!(self, Violation::BadCrc { .. } | Violation::BadFrame { .. })
    }

    /// The line the violation is reported at.
    pub fn line(&self) -> usize {
        match *self {
            Violation::Gap { line, .. }
            | Violation::Overlap { line, .. }
            | Violation::ServoBusy { line, .. }
            | Violation::BadCrc { line, .. }
            | Violation::BadFrame { line, .. }
            | Violation::TimeBackwards { line, .. }
            | Violation::SyncWritePeriod { line, .. }
            | Violation::SyncSlot { line, .. }
            | Violation::SyncReadCut { line, .. } => line,
        }
    }
}

struct Us(u64);

impl fmt::Display for Us {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        if self.0 >= 1000 {
            write!(f, "{:.1} ms", self.0 as f64 / 1000.0)
        } else {
            write!(f, "{} us", self.0)
        }
    }
}

impl fmt::Display for Violation {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match *self {
            Violation::Gap {
                line,
                gap_us,
                min_us,
            } => write!(f, "gap {gap_us} us < {min_us} us before line {line}"),
            Violation::Overlap {
                line,
                prev_line,
                overlap_us,
            } => write!(
                f,
                "frame at line {line} starts {overlap_us} us before the frame at line {prev_line} ends"
            ),
            Violation::ServoBusy {
                line,
                servo,
                prev_line,
                after_target,
                since_us,
                min_us,
            } => write!(
                f,
                "frame to servo {servo} at line {line} only {} after its {} at line {prev_line} (minimum {})",
                Us(since_us),
                if after_target { "target write" } else { "frame" },
                Us(min_us)
            ),
            Violation::BadCrc { line, dir } => {
                write!(f, "bad CRC at line {line} ({})", dir.as_str())
            }
            Violation::BadFrame { line, dir, error } => {
                write!(f, "bad frame at line {line} ({}): {error}", dir.as_str())
            }
            Violation::TimeBackwards { line, prev_line } => {
                write!(f, "time at line {line} is before the time at line {prev_line}")
            }
            Violation::SyncWritePeriod {
                line,
                prev_line,
                since_us,
                min_us,
            } => write!(
                f,
                "sync write at line {line} only {} after the sync write at line {prev_line} (minimum {})",
                Us(since_us),
                Us(min_us)
            ),
            Violation::SyncSlot {
                line,
                servo,
                read_line,
                turn,
                offset_us,
                min_us,
            } => write!(
                f,
                "response of servo {servo} at line {line} starts {} after the sync read at line {read_line}, before its slot {turn} (minimum {})",
                Us(offset_us),
                Us(min_us)
            ),
            Violation::SyncReadCut {
                line,
                read_line,
                listed,
                since_us,
                min_us,
            } => write!(
                f,
                "frame at line {line} starts {} after the sync read at line {read_line}, before its {listed} responses could end (minimum {})",
                Us(since_us),
                Us(min_us)
            ),
        }
    }
}

/// Settings of the checker.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct CheckConfig {
    /// Line speed, baud (frame durations).
    pub baud: u32,
    /// Rules to verify.
    pub rules: Rules,
}

/// A completed cycle as the checker sees it (from one cycle start to the next).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct CycleSeen {
    /// Cycle number, from 0.
    pub index: usize,
    /// Line of the target write that started it.
    pub line: usize,
    /// Its start, µs.
    pub start_us: u64,
    /// Start of the next cycle minus its start, µs.
    pub period_us: u64,
    /// Servo IDs that received a target write in the cycle (bit i of word i / 64).
    pub targets: [u64; 4],
}

/// What a fed frame produced.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum CheckEvent {
    /// A broken rule.
    Violation(Violation),
    /// A cycle ended.
    Cycle(CycleSeen),
}

#[derive(Debug, Clone, Copy)]
struct LastToServo {
    end: u64,
    line: usize,
    target: bool,
    sync: bool,
}

/// A sync read whose responses are still coming.
#[derive(Debug, Clone, Copy)]
struct SyncPending {
    /// End of the request, µs.
    end: u64,
    line: usize,
    ids: [u8; 256],
    listed: usize,
    /// Turn of the next expected response.
    next: usize,
    slot_us: u64,
    response_us: u64,
}

/// What kind of frame a host request is (for the summary).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum TxKind {
    TargetWrite,
    OtherWrite,
    Read,
}

/// Streaming checker: feed it frames in order; it reports violations and cycles through a
/// callback. It does not allocate, so the scheduler runs one online on its own wire events.
#[derive(Debug, Clone)]
pub struct Checker {
    cfg: CheckConfig,
    last_start: Option<(u64, usize)>,
    last_end: Option<(u64, usize)>,
    servos: [Option<LastToServo>; 256],
    pending_read: Option<u8>,
    pending_sync: Option<SyncPending>,
    last_sync_write: Option<(u64, usize)>,
    cycle_servo: Option<u8>,
    cycle_start: Option<(u64, usize)>,
    cycle_targets: [u64; 4],
    cycles: usize,
    /// Cycles come from [`Checker::begin_cycle`] marks.
    marked: bool,
    /// Running totals.
    pub totals: Totals,
}

/// Counts a [`Checker`] keeps.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Totals {
    /// Host frames.
    pub tx: u64,
    /// Servo frames (including bytes that formed no frame).
    pub rx: u64,
    /// Target positions written (a sync write counts each servo it lists).
    pub target_writes: u64,
    /// Reads (a sync read counts each servo it lists).
    pub reads: u64,
    /// Host frames that are writes of another register (single or sync).
    pub other_writes: u64,
    /// Sync writes (frames, of any register).
    pub sync_writes: u64,
    /// Sync reads (frames).
    pub sync_reads: u64,
    /// Valid responses to a read of the same servo.
    pub answered_reads: u64,
    /// Valid responses that answered no pending read.
    pub unexpected_responses: u64,
    /// Responses carrying a non-zero error code.
    pub error_responses: u64,
    /// Violations.
    pub violations: u64,
    /// End of the last frame, µs.
    pub end_us: u64,
}

fn bit_set(set: &mut [u64; 4], id: u8) {
    set[usize::from(id / 64)] |= 1 << (id % 64);
}

/// True when servo `id` is in `set`.
pub fn bit_test(set: &[u64; 4], id: u8) -> bool {
    set[usize::from(id / 64)] & (1 << (id % 64)) != 0
}

impl Checker {
    /// A checker with these settings.
    pub fn new(cfg: CheckConfig) -> Self {
        Checker {
            cfg,
            last_start: None,
            last_end: None,
            servos: [None; 256],
            pending_read: None,
            pending_sync: None,
            last_sync_write: None,
            cycle_servo: None,
            cycle_start: None,
            cycle_targets: [0; 4],
            cycles: 0,
            marked: false,
            totals: Totals::default(),
        }
    }

    /// Checks one frame (`line` names it in the diagnoses).
    pub fn feed(
        &mut self,
        line: usize,
        t_us: u64,
        dir: Dir,
        bytes: &[u8],
        mut sink: impl FnMut(CheckEvent),
    ) {
        let mut report = |v: Violation, totals: &mut Totals| {
            totals.violations += 1;
            sink(CheckEvent::Violation(v));
        };
        let end = t_us + frame_us(bytes.len(), self.cfg.baud);
        if let Some((t0, l0)) = self.last_start {
            if t_us < t0 {
                report(
                    Violation::TimeBackwards {
                        line,
                        prev_line: l0,
                    },
                    &mut self.totals,
                );
            }
        }
        self.last_start = Some((t_us, line));
        if let Some((e0, l0)) = self.last_end {
            if t_us < e0 {
                report(
                    Violation::Overlap {
                        line,
                        prev_line: l0,
                        overlap_us: e0 - t_us,
                    },
                    &mut self.totals,
                );
            } else if dir == Dir::Tx {
                let gap = t_us - e0;
                let min = u64::from(self.cfg.rules.inter_frame_gap_us);
                if gap < min {
                    report(
                        Violation::Gap {
                            line,
                            gap_us: gap,
                            min_us: min,
                        },
                        &mut self.totals,
                    );
                }
            }
        }
        let prev_end = self.last_end.map_or(0, |(e, _)| e);
        if end >= prev_end {
            self.last_end = Some((end, line));
        }
        self.totals.end_us = self.totals.end_us.max(end);
        match dir {
            Dir::Tx => {
                self.totals.tx += 1;
                if let Some(p) = self.pending_sync.take() {
                    if p.next < p.listed {
                        // Responses outstanding: the last could end at the earliest k = N − 1
                        // slots after the request (no delay) plus its time on the wire.
                        let min = (p.listed as u64 - 1) * p.slot_us + p.response_us;
                        let since = t_us.saturating_sub(p.end);
                        if since < min {
                            report(
                                Violation::SyncReadCut {
                                    line,
                                    read_line: p.line,
                                    listed: p.listed,
                                    since_us: since,
                                    min_us: min,
                                },
                                &mut self.totals,
                            );
                        }
                    }
                }
                let req = match AnyRequest::parse_bytes(bytes) {
                    Ok(r) => r,
                    Err(e) => {
                        report(bad_frame(line, dir, e), &mut self.totals);
                        self.pending_read = None;
                        return;
                    }
                };
                // The servos the frame addresses, and what it does to them.
                let mut ids = [0u8; 256];
                let (listed, kind, sync) = match req {
                    AnyRequest::Single(req) => {
                        let kind = match req.op {
                            Operation::Read { .. } => TxKind::Read,
                            Operation::Write(_)
                                if req.register == Register::TargetPosition as u8 =>
                            {
                                TxKind::TargetWrite
                            }
                            Operation::Write(_) => TxKind::OtherWrite,
                        };
                        if req.id == protocol::BROADCAST_ID {
                            for (i, d) in ids.iter_mut().enumerate() {
                                *d = i as u8;
                            }
                            (256, kind, false)
                        } else {
                            ids[0] = req.id;
                            (1, kind, false)
                        }
                    }
                    AnyRequest::SyncWrite(w) => {
                        let mut n = 0;
                        for ((id, _), d) in w.entries().zip(ids.iter_mut()) {
                            *d = id;
                            n += 1;
                        }
                        let kind = if w.register() == Register::TargetPosition {
                            TxKind::TargetWrite
                        } else {
                            TxKind::OtherWrite
                        };
                        if let Some((t0, l0)) = self.last_sync_write {
                            let since = t_us.saturating_sub(t0);
                            let min = u64::from(self.cfg.rules.sync_write_period_us);
                            if since < min {
                                report(
                                    Violation::SyncWritePeriod {
                                        line,
                                        prev_line: l0,
                                        since_us: since,
                                        min_us: min,
                                    },
                                    &mut self.totals,
                                );
                            }
                        }
                        self.last_sync_write = Some((t_us, line));
                        (n, kind, true)
                    }
                    AnyRequest::SyncRead(r) => {
                        let n = r.count().min(ids.len());
                        ids[..n].copy_from_slice(&r.ids()[..n]);
                        let slot_us = r.slot_us(self.cfg.baud);
                        self.pending_sync = Some(SyncPending {
                            end,
                            line,
                            ids,
                            listed: n,
                            next: 0,
                            slot_us,
                            response_us: frame_us(r.response_len(), self.cfg.baud),
                        });
                        (n, TxKind::Read, true)
                    }
                };
                let ids = &ids[..listed];
                // Per-servo busy rule.
                let mut worst: Option<Violation> = None;
                for &id in ids {
                    if let Some(last) = self.servos[usize::from(id)] {
                        let min = if last.sync {
                            u64::from(self.cfg.rules.sync_busy_us)
                        } else {
                            self.cfg.rules.busy_us(last.target)
                        };
                        let since = t_us.saturating_sub(last.end);
                        if since < min {
                            let v = Violation::ServoBusy {
                                line,
                                servo: id,
                                prev_line: last.line,
                                after_target: last.target,
                                since_us: since,
                                min_us: min,
                            };
                            let shortfall = min - since;
                            let worse = match worst {
                                Some(Violation::ServoBusy {
                                    since_us, min_us, ..
                                }) => shortfall > min_us - since_us,
                                _ => true,
                            };
                            if worse {
                                worst = Some(v);
                            }
                        }
                    }
                }
                if let Some(v) = worst {
                    report(v, &mut self.totals);
                }
                let rec = LastToServo {
                    end,
                    line,
                    target: kind == TxKind::TargetWrite,
                    sync,
                };
                for &id in ids {
                    self.servos[usize::from(id)] = Some(rec);
                }
                self.pending_read = None;
                match kind {
                    TxKind::Read if sync => self.totals.reads += listed as u64,
                    TxKind::Read => {
                        self.totals.reads += 1;
                        if listed == 1 {
                            self.pending_read = Some(ids[0]);
                        }
                    }
                    TxKind::TargetWrite if sync => {
                        self.totals.target_writes += listed as u64;
                        for &id in ids {
                            self.cycle_mark(line, t_us, id, &mut sink);
                        }
                    }
                    TxKind::TargetWrite => {
                        self.totals.target_writes += 1;
                        self.cycle_mark(line, t_us, ids[0], &mut sink);
                    }
                    TxKind::OtherWrite => self.totals.other_writes += 1,
                }
                match (sync, kind) {
                    (true, TxKind::Read) => self.totals.sync_reads += 1,
                    (true, _) => self.totals.sync_writes += 1,
                    _ => {}
                }
            }
            Dir::Rx => {
                self.totals.rx += 1;
                match Response::parse_bytes(bytes) {
                    Ok(r) => {
                        if let Some(p) = self.pending_sync.as_mut() {
                            let turn = (p.next..p.listed).find(|&k| p.ids[k] == r.id);
                            match turn {
                                Some(k) => {
                                    p.next = k + 1;
                                    self.totals.answered_reads += 1;
                                    let min = k as u64 * p.slot_us;
                                    let offset = t_us.saturating_sub(p.end);
                                    if t_us < p.end + min {
                                        let v = Violation::SyncSlot {
                                            line,
                                            servo: r.id,
                                            read_line: p.line,
                                            turn: k,
                                            offset_us: offset,
                                            min_us: min,
                                        };
                                        report(v, &mut self.totals);
                                    }
                                }
                                None => {
                                    let earlier = p.ids[..p.next].contains(&r.id);
                                    if earlier {
                                        // Listed, but its turn has passed: out of order.
                                        let k = p.ids[..p.next]
                                            .iter()
                                            .position(|&i| i == r.id)
                                            .unwrap_or(0);
                                        let v = Violation::SyncSlot {
                                            line,
                                            servo: r.id,
                                            read_line: p.line,
                                            turn: k,
                                            offset_us: t_us.saturating_sub(p.end),
                                            min_us: p.next as u64 * p.slot_us,
                                        };
                                        report(v, &mut self.totals);
                                    }
                                    self.totals.unexpected_responses += 1;
                                }
                            }
                        } else if self.pending_read.take() == Some(r.id) {
                            self.totals.answered_reads += 1;
                        } else {
                            self.totals.unexpected_responses += 1;
                        }
                        if r.error != protocol::ErrorCode::None {
                            self.totals.error_responses += 1;
                        }
                    }
                    Err(e) => report(bad_frame(line, dir, e), &mut self.totals),
                }
            }
        }
    }

    /// Starts a cycle at the frame of `line` (a [`CYCLE_MARK`](super::CYCLE_MARK) before it) and ends the one
    /// before, if it wrote any target. From the first call on, cycles come from the marks only.
    pub fn begin_cycle(&mut self, line: usize, t_us: u64, mut sink: impl FnMut(CheckEvent)) {
        self.marked = true;
        self.start_cycle(line, t_us, &mut sink);
    }

    /// A restarted bus process follows (a [`RESTART_MARK`](super::RESTART_MARK) before the
    /// frame): it knew nothing of the frames before, so the timing state starts afresh (line
    /// gap, per-servo busy times, a pending read), and the cycle its predecessor left
    /// unfinished when it died is dropped, not reported as a cycle that missed servos.
    pub fn restart(&mut self) {
        self.last_start = None;
        self.last_end = None;
        self.servos = [None; 256];
        self.pending_read = None;
        self.cycle_servo = None;
        self.cycle_start = None;
        self.cycle_targets = [0; 4];
    }

    /// Servo IDs written in the open (last, incomplete) cycle, as in [`CycleSeen::targets`].
    pub(super) fn open_cycle_targets(&self) -> &[u64; 4] {
        &self.cycle_targets
    }

    /// Ends the open cycle, reporting it if it wrote any target (a cycle cut from the target
    /// writes always has), and starts one at the frame of `line`.
    fn start_cycle(&mut self, line: usize, t_us: u64, sink: &mut impl FnMut(CheckEvent)) {
        if let Some((start, l0)) = self.cycle_start {
            if self.cycle_targets.iter().any(|&w| w != 0) {
                sink(CheckEvent::Cycle(CycleSeen {
                    index: self.cycles,
                    line: l0,
                    start_us: start,
                    period_us: t_us - start.min(t_us),
                    targets: self.cycle_targets,
                }));
                self.cycles += 1;
            }
        }
        self.cycle_start = Some((t_us, line));
        self.cycle_targets = [0; 4];
    }

    fn cycle_mark(&mut self, line: usize, t_us: u64, id: u8, sink: &mut impl FnMut(CheckEvent)) {
        if self.marked {
            bit_set(&mut self.cycle_targets, id);
            return;
        }
        let first = *self.cycle_servo.get_or_insert(id);
        // A write to the first servo starts a new cycle, unless no other servo has been
        // written since the last start (a retry of the first servo's write).
        let others = self.cycle_targets.iter().enumerate().any(|(w, &bits)| {
            let own = if usize::from(first / 64) == w {
                1u64 << (first % 64)
            } else {
                0
            };
            bits & !own != 0
        });
        if id == first && (self.cycle_start.is_none() || others) {
            self.start_cycle(line, t_us, sink);
        }
        bit_set(&mut self.cycle_targets, id);
    }
}

fn bad_frame(line: usize, dir: Dir, e: ParseError) -> Violation {
    match e {
        ParseError::Crc { .. } => Violation::BadCrc { line, dir },
        error => Violation::BadFrame { line, dir, error },
    }
}

#[cfg(test)]
mod tests {
    use super::Violation;
    use crate::rules::Rules;
    use crate::trace::fixtures::{edit, good_sync_trace, good_trace, sync_targets, target};
    use crate::trace::{check, parse, write_frame, Dir};

    #[test]
    fn a_short_gap_is_diagnosed_at_its_line() {
        // Line 4 is the write to servo 2 at 300 µs: move it 30 µs earlier.
        let bad = edit(&good_trace(), 4, |l| l.replacen("300 ", "270 ", 1));
        let s = check(&parse(&bad).unwrap(), Rules::THESIS);
        assert_eq!(s.violations.len(), 1, "{s}");
        assert_eq!(
            s.violations[0].to_string(),
            "gap 150 us < 180 us before line 4"
        );
    }

    #[test]
    fn a_damaged_host_frame_is_a_violation() {
        // Line 3 is the first target write (to servo 1).
        let bad = edit(&good_trace(), 3, |l| {
            l.replace(" F8 ", " F9 ").replacen("F8 F0", "F8 F1", 1)
        });
        let s = check(&parse(&bad).unwrap(), Rules::THESIS);
        assert!(!s.passed(), "{s}");
        assert_eq!(s.violations[0].line(), 3, "{s}");
        assert!(s.line_faults.is_empty(), "{s}");
    }

    #[test]
    fn a_bad_crc_is_diagnosed_at_its_line() {
        let bad = edit(&good_trace(), 12, |l| {
            let mut w: Vec<String> = l.split(' ').map(str::to_string).collect();
            let last = w.len() - 1;
            w[last] = if w[last] == "00" {
                "01".into()
            } else {
                "00".into()
            };
            w.join(" ")
        });
        let s = check(&parse(&bad).unwrap(), Rules::THESIS);
        // A damaged response is a line fault the host handles, not a rule violation.
        assert!(s.violations.is_empty(), "{s}");
        assert!(s.passed());
        assert_eq!(s.line_faults.len(), 1, "{s}");
        assert_eq!(s.line_faults[0].to_string(), "bad CRC at line 12 (RX)");
        assert!(s.to_string().contains("line faults"), "{s}");
    }

    #[test]
    fn a_too_early_frame_to_one_servo_is_diagnosed() {
        // After the write to servo 8 (line 10), send servo 7 another target 3.2 ms after the
        // end of its write at line 9 (t = 1800 .. 1920 µs), before the read at 5500 µs.
        let mut text = good_trace();
        let l = {
            let mut v = Vec::new();
            write_frame(&mut v, 1920 + 3200, Dir::Tx, &target(7, 1)).unwrap();
            String::from_utf8(v).unwrap()
        };
        let lines: Vec<&str> = text.lines().collect();
        let mut v: Vec<String> = lines[..10].iter().map(|s| s.to_string()).collect();
        v.push(l.trim_end().to_string());
        v.extend(lines[10..].iter().map(|s| s.to_string()));
        text = v.join("\n");
        let s = check(&parse(&text).unwrap(), Rules::THESIS);
        // The extra write also makes the next cycle's write to servo 7 too early.
        assert_eq!(s.violations.len(), 2, "{s}");
        assert_eq!(
            s.violations[1].to_string(),
            "frame to servo 7 at line 20 only 4.2 ms after its target write at line 11 (minimum 5.0 ms)"
        );
        assert_eq!(
            s.violations[0].to_string(),
            "frame to servo 7 at line 11 only 3.2 ms after its target write at line 9 (minimum 5.0 ms)"
        );
        assert!(!s.passed());
    }

    fn sync_check(text: &str) -> crate::trace::Summary {
        check(&parse(text).unwrap(), Rules::THESIS)
    }

    /// The time of `line` in `text` replaced by `t_us`.
    fn retime(text: &str, line: usize, t_us: u64) -> String {
        edit(text, line, |l| {
            let rest = l.split_once(' ').unwrap().1;
            format!("{t_us} {rest}")
        })
    }

    fn time_of(text: &str, line: usize) -> u64 {
        let l = text.lines().nth(line - 1).unwrap();
        l.split(' ').next().unwrap().parse().unwrap()
    }

    #[test]
    fn a_correct_sync_trace_passes() {
        let s = sync_check(&good_sync_trace());
        assert!(s.passed(), "{s}");
        assert_eq!(s.totals.violations, 0, "{s}");
        assert_eq!(s.totals.target_writes, 24, "{s}");
        assert_eq!(s.totals.reads, 24, "{s}");
        assert_eq!(s.totals.answered_reads, 24, "{s}");
        assert_eq!(s.totals.unexpected_responses, 0, "{s}");
        assert!(s.every_servo_every_cycle(), "{s}");
    }

    #[test]
    fn sync_writes_closer_than_2_2_ms_are_diagnosed() {
        // Sync writes alone (reads off), the third 2.1 ms after the second.
        let ids: Vec<u8> = (1..=8).collect();
        let mut out = Vec::new();
        crate::trace::write_header(&mut out, 1_000_000, None).unwrap();
        for t in [0u64, 2200, 4300] {
            write_frame(&mut out, t, Dir::Tx, &sync_targets(&ids, 24000)).unwrap();
        }
        let text = String::from_utf8(out).unwrap();
        let s = sync_check(&text);
        assert_eq!(s.violations.len(), 1, "{s}");
        assert_eq!(
            s.violations[0].to_string(),
            "sync write at line 4 only 2.1 ms after the sync write at line 3 (minimum 2.2 ms)"
        );
    }

    #[test]
    fn a_response_before_its_slot_is_diagnosed() {
        let good = good_sync_trace();
        // Line 8 is the response of servo 4 (turn 3): slot 3 starts 390 µs after the read
        // ended. With no response delay, the first three keep their slots and the fourth
        // comes at 380 µs.
        let read_end = time_of(&good, 4) + 180;
        let mut bad = good.clone();
        for (line, at) in [(5, 0), (6, 130), (7, 260), (8, 380)] {
            bad = retime(&bad, line, read_end + at);
        }
        let s = sync_check(&bad);
        assert_eq!(s.violations.len(), 1, "{s}");
        assert_eq!(
            s.violations[0].to_string(),
            "response of servo 4 at line 8 starts 380 us after the sync read at line 4, before its slot 3 (minimum 390 us)"
        );
        // A response out of list order: servo 2's (line 6) again after servo 4's.
        let lines: Vec<&str> = good.lines().collect();
        let mut v: Vec<String> = lines.iter().map(|l| l.to_string()).collect();
        let dup = lines[5].split_once(' ').unwrap().1;
        let t = time_of(&good, 8) + 120;
        v.insert(8, format!("{t} {dup}"));
        let s = sync_check(&v.join("\n"));
        assert!(
            s.violations.iter().any(|v| matches!(
                v,
                Violation::SyncSlot {
                    line: 9,
                    servo: 2,
                    ..
                }
            )),
            "{s}"
        );
    }

    #[test]
    fn a_host_frame_before_the_responses_could_end_is_diagnosed() {
        // Give up on the sync read of cycle 0 after 3 responses (lines 5..=7): a target
        // write to servo 1 180 µs after the third response, 950 µs after the read ended;
        // 8 responses could not have ended before 7 × 130 + 110 = 1020 µs.
        let good = good_sync_trace();
        let lines: Vec<&str> = good.lines().collect();
        let mut v: Vec<String> = lines[..7].iter().map(|l| l.to_string()).collect();
        let t = time_of(&good, 7) + 110 + 180;
        let mut w = Vec::new();
        write_frame(&mut w, t, Dir::Tx, &target(1, 24001)).unwrap();
        v.push(String::from_utf8(w).unwrap().trim_end().to_string());
        let s = sync_check(&v.join("\n"));
        assert_eq!(s.violations.len(), 1, "{s}");
        assert_eq!(
            s.violations[0].to_string(),
            "frame at line 8 starts 950 us after the sync read at line 4, before its 8 responses could end (minimum 1.0 ms)"
        );
    }

    #[test]
    fn less_than_180_us_after_the_last_response_is_diagnosed() {
        let good = good_sync_trace();
        // Line 13 is cycle 1's sync write: 150 µs after the last response of cycle 0.
        let last_end = time_of(&good, 12) + 110;
        let t = last_end + 150;
        assert!(t >= 2200, "the spacing rule holds, only the gap is broken");
        let s = sync_check(&retime(&good, 13, t));
        assert_eq!(s.violations.len(), 1, "{s}");
        assert_eq!(
            s.violations[0].to_string(),
            "gap 150 us < 180 us before line 13"
        );
    }

    #[test]
    fn a_sync_frame_inside_a_thesis_busy_time_is_diagnosed() {
        // A single target write to servo 3 1 ms before the first sync write.
        let good = good_sync_trace();
        let mut lines: Vec<String> = good.lines().map(|l| l.to_string()).collect();
        let mut w = Vec::new();
        write_frame(&mut w, 0, Dir::Tx, &target(3, 24003)).unwrap();
        lines.insert(2, String::from_utf8(w).unwrap().trim_end().to_string());
        // Shift everything after it by 1000 µs.
        let shifted: Vec<String> = lines
            .iter()
            .enumerate()
            .map(|(i, l)| {
                if i < 3 || l.starts_with('#') {
                    return l.clone();
                }
                let (t, rest) = l.split_once(' ').unwrap();
                format!("{} {rest}", t.parse::<u64>().unwrap() + 1000)
            })
            .collect();
        let s = sync_check(&shifted.join("\n"));
        assert!(
            s.violations.iter().any(|v| v.to_string()
                == "frame to servo 3 at line 4 only 880 us after its target write at line 3 (minimum 5.0 ms)"),
            "{s}"
        );
    }
}

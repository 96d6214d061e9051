//! The bus loop allocates nothing in steady state.
//!
//! A counting global allocator wraps the system allocator; after a warm-up, thousands of
//! cycles of the real loop body ([`BusLoop::run_cycle`]: scheduler, online rule checker,
//! statistics, feedback, trace ring, and the telemetry hand-off [`Outbox::post`]) run
//! against a fake port in virtual time, with fresh targets every cycle, reads, corrupted responses, a silent servo and collisions, and the
//! test asserts that not one allocation happened. `harness = false`: the test harness itself
//! would allocate (threads, output capture) while we count.

// A `GlobalAlloc` implementation is `unsafe` by definition (its contract cannot be checked by
// the compiler); this test binary is the only place in the crate that needs it, and it only
// forwards to the system allocator.
#![allow(unsafe_code)]

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;
use std::rc::Rc;
use std::sync::atomic::{AtomicU64, Ordering};

use hexapod_bus::schedule::{ScheduleConfig, Scheduler};
use hexapod_bus::shell::{BusLoop, Clock, CycleTelemetry, Outbox, Port};
use hexapod_bus::virtual_time::{Faults, IdealServos, VirtualLine};
use shm_types::{JointTargets, ProcessState};

struct Counting;

static ALLOCATIONS: AtomicU64 = AtomicU64::new(0);

// SAFETY: every method forwards to `System` with the caller's arguments unchanged.
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        ALLOCATIONS.fetch_add(1, Ordering::Relaxed);
        unsafe { System.alloc(layout) }
    }
    unsafe fn alloc_zeroed(&self, layout: Layout) -> *mut u8 {
        ALLOCATIONS.fetch_add(1, Ordering::Relaxed);
        unsafe { System.alloc_zeroed(layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        ALLOCATIONS.fetch_add(1, Ordering::Relaxed);
        unsafe { System.realloc(ptr, layout, new_size) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        unsafe { System.dealloc(ptr, layout) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

/// Virtual time shared by the fake port and the fake clock.
struct FakeClock(Rc<Cell<u64>>);

impl Clock for FakeClock {
    fn now_us(&mut self) -> u64 {
        self.0.get()
    }
    fn sleep_until(&mut self, t_us: u64) {
        if t_us > self.0.get() {
            self.0.set(t_us);
        }
    }
}

struct FakePort {
    now: Rc<Cell<u64>>,
    line: IdealServos,
}

impl Port for FakePort {
    fn write_frame(&mut self, bytes: &[u8]) -> Result<(), rustix::io::Errno> {
        self.line.send(bytes, self.now.get());
        Ok(())
    }
    fn read_timeout(
        &mut self,
        buf: &mut [u8],
        timeout_us: u64,
    ) -> Result<usize, rustix::io::Errno> {
        let deadline = self.now.get() + timeout_us;
        let t = match self.line.next_rx_us() {
            Some(rx) if rx <= deadline => rx,
            _ => deadline,
        };
        self.now.set(self.now.get().max(t));
        Ok(self.line.advance(self.now.get(), buf))
    }
}

fn main() {
    let cfg = rt_config::Config::default();
    let joints: Vec<_> = cfg
        .robot
        .legs
        .iter()
        .flat_map(|l| l.joints.iter().copied())
        .collect();
    let ids: Vec<u8> = joints.iter().map(|j| j.servo_id).collect();
    let sc = ScheduleConfig {
        reads_per_cycle: 6,
        ..ScheduleConfig::from_config(&cfg.bus, &cfg.safety)
    };
    let sched = Scheduler::new(sc, &joints).expect("servo table");
    let (producer, mut consumer) = rtrb::RingBuffer::new(4096);
    let mut lp = BusLoop::new(sched, Some(producer), 0);
    let now = Rc::new(Cell::new(1_000));
    let mut clock = FakeClock(Rc::clone(&now));
    let mut port = FakePort {
        now: Rc::clone(&now),
        line: IdealServos::new(&ids, sc.baud, true, 40).with_faults(Faults {
            silent_id: Some(ids[7]),
            corrupt_every_nth_response: 5,
            corrupt_every_nth_echo: 97,
        }),
    };
    let mut targets = JointTargets::default();
    let (mut outbox, mut telemetry) = Outbox::new();
    outbox.set_publisher(std::thread::current());
    let mut run = |n: u32, lp: &mut BusLoop, targets: &mut JointTargets| {
        let mut frames = 0u64;
        for i in 0..n {
            targets.stamp.seq += 1;
            targets.stamp.input_time_ns = now.get() * 1000;
            for (k, a) in targets.angles.iter_mut().flatten().enumerate() {
                *a = 0.3 * ((i as f64) * 0.01 + k as f64).sin();
            }
            if i % 50 == 0 {
                targets.angles[2][1] = f64::NAN;
            }
            let r = lp
                .run_cycle(&mut port, &mut clock, Some(&*targets))
                .expect("cycle");
            // The hand-off to the publisher thread, as the RT thread does it (the heartbeat
            // every tenth cycle); this test thread stands in for the publisher.
            let heartbeat = (i % 10 == 0).then_some((ProcessState::Ready, u64::from(i)));
            let posted = outbox.post(CycleTelemetry {
                feedback: lp.feedback(now.get()),
                stats: lp.stats(),
                heartbeat,
                input_time_ns: lp.input_time_ns(),
            });
            assert!(posted, "the outbox is drained every cycle");
            while let Ok(t) = telemetry.pop() {
                std::hint::black_box(t);
            }
            std::hint::black_box(r);
            while let Ok(ev) = consumer.pop() {
                frames += u64::from(ev.len > 0);
            }
        }
        frames
    };
    // Warm-up: the line model's queue and the ring reach their working sizes.
    run(200, &mut lp, &mut targets);
    let before = ALLOCATIONS.load(Ordering::Relaxed);
    assert!(
        before > 0,
        "the counting allocator sees the set-up's allocations"
    );
    let frames = run(3000, &mut lp, &mut targets);
    let allocations = ALLOCATIONS.load(Ordering::Relaxed) - before;
    let c = *lp.scheduler().counters();
    assert!(c.cycles >= 3200 && frames > 3000 * 36, "{c:?} {frames}");
    assert!(
        c.timeouts > 0 && c.crc_errors > 0 && c.collisions > 0 && c.retries > 0,
        "{c:?}"
    );
    assert_eq!(c.rule_violations, 0, "{c:?}");
    assert_eq!(
        allocations, 0,
        "the bus loop allocated {allocations} times in 3000 cycles"
    );
    println!(
        "no_alloc: 3000 cycles, {frames} wire events, {} timeouts, {} CRC errors, {} collisions: 0 allocations",
        c.timeouts, c.crc_errors, c.collisions
    );
    println!("1 passed, 0 failed");
}

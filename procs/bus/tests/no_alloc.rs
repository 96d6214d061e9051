//! The bus loop allocates nothing in steady state.
//!
//! A counting global allocator (`count-alloc`) wraps the system allocator; after a warm-up,
//! thousands of cycles of the real loop body ([`BusLoop::run_cycle`]: scheduler, online rule
//! checker, statistics, feedback, the latest targets taken before target frames, trace ring,
//! and the telemetry hand-off [`Outbox::post`]) run in virtual time, with fresh targets every
//! cycle and within cycles, reads, corrupted responses, a silent servo and collisions, and the
//! test asserts that not one allocation happened. `harness = false`: the test harness itself
//! would allocate (threads, output capture) while we count.

use count_alloc::Counting;
use hexapod_bus::bus_loop::BusLoop;
use hexapod_bus::handoff::{CycleTelemetry, Outbox, TraceTap};
use hexapod_bus::schedule::{ScheduleConfig, Scheduler};
use hexapod_bus::virtual_time::{Faults, IdealServos, VirtualIo};
use shm_types::JointTargets;

#[global_allocator]
static ALLOC: Counting = Counting::new();

fn main() {
    let cfg = rt_config::Config::default();
    let joints: Vec<_> = cfg.robot.joints_in_bus_order().collect();
    let ids: Vec<u8> = joints.iter().map(|j| j.servo_id).collect();
    let sc = ScheduleConfig {
        reads_per_cycle: 6,
        ..ScheduleConfig::from_config(&cfg.bus, &cfg.safety)
    };
    let sched = Scheduler::new(sc, &joints).expect("servo table");
    let (producer, mut consumer) = rtrb::RingBuffer::new(4096);
    let mut lp = BusLoop::new(sched, true);
    let mut tap = TraceTap::new(Some(producer), 0);
    let mut io = VirtualIo::new(
        IdealServos::new(&ids, sc.baud, true, 40).with_faults(Faults {
            silent_id: Some(ids[7]),
            corrupt_every_nth_response: 5,
            corrupt_every_nth_echo: 97,
            drop_byte_of_nth_response: 11,
            drop_byte_at: 6,
            drop_byte_of_nth_echo: 89,
        }),
        1_000,
    );
    let mut targets = JointTargets::default();
    let (outbox, mut telemetry) = Outbox::new();
    let mut outbox = outbox.wake(std::thread::current());
    let mut run = |n: u32, lp: &mut BusLoop, targets: &mut JointTargets| {
        let mut frames = 0u64;
        for i in 0..n {
            // A new sample at the cycle start and, every third ask, one mid-cycle (the bus
            // takes the latest targets before every target frame).
            let mut asks = 0u32;
            let mut source = |now: u64| {
                asks += 1;
                if asks != 1 && !asks.is_multiple_of(3) {
                    return None;
                }
                targets.stamp.seq += 1;
                targets.stamp.input_time_ns = now * 1000;
                for (k, a) in targets.angles.iter_mut().flatten().enumerate() {
                    *a = 0.3 * ((i as f64) * 0.01 + k as f64).sin();
                }
                if i % 50 == 0 {
                    targets.angles[2][1] = f64::NAN;
                }
                Some(*targets)
            };
            let r = lp
                .run_cycle(&mut io, &mut source, |ev| tap.push(ev))
                .expect("cycle");
            // The hand-off to the main thread, as the RT thread does it; this test thread
            // stands in for the publisher.
            let posted = outbox.post(CycleTelemetry {
                feedback: lp.feedback(io.now_us),
                stats: lp.stats(),
                errors: u64::from(i),
                degraded: false,
                reopens: 0,
                input_time_ns: lp.input_time_ns(),
                gains_refused: 0,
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
    let before = ALLOC.allocations();
    assert!(
        before > 0,
        "the counting allocator sees the set-up's allocations"
    );
    let frames = run(3000, &mut lp, &mut targets);
    let allocations = ALLOC.allocations() - before;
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

//! The real-time read allocates nothing in steady state; publishing allocates only what
//! iceoryx2 itself does.
//!
//! A counting global allocator wraps the system allocator. After a warm-up (which sets up the
//! connections; that part may allocate), thousands of rounds of publishing joint targets,
//! notifying, collecting the notification and reading the sample with `ipc::latest` (the bus
//! thread's read at each cycle start), with and without a new sample waiting, run while
//! allocations are counted per step. The reads, the notification and its collection must not
//! allocate at all; a send may allocate at most once (iceoryx2 0.10 allocates one reference
//! count per loaned sample). `harness = false`: the test harness itself would allocate (threads, output
//! capture) while we count.

// A `GlobalAlloc` implementation is `unsafe` by definition (its contract cannot be checked by
// the compiler); this test binary is the only place in the crate that needs it, and it only
// forwards to the system allocator.
#![allow(unsafe_code)]

use std::alloc::{GlobalAlloc, Layout, System};
use std::sync::atomic::{AtomicU64, Ordering};

use iceoryx2::prelude::*;
use shm_types::ipc::{self, Ipc, StampedPublisher};
use shm_types::{Instance, JointTargets, Topic};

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

const WARM_UP: u64 = 100;
const ROUNDS: u64 = 10_000;

fn main() {
    set_log_level(LogLevel::Error);
    let instance =
        Instance::new(&format!("t{}-noalloc", std::process::id())).expect("instance name");
    let node =
        ipc::create_node::<Ipc>("no-alloc", &instance, SignalHandlingMode::Disabled).expect("node");
    let service =
        ipc::open_publish_subscribe::<Ipc, JointTargets>(&node, &instance).expect("service");
    let event = ipc::open_event(&node, &instance, Topic::JointTargets).expect("event");
    let rx = ipc::subscriber(&service).expect("subscriber");
    let mut tx = StampedPublisher::new(ipc::publisher(&service).expect("publisher"), None);
    let notifier = ipc::notifier(&event).expect("notifier");
    let listener = ipc::listener(&event).expect("listener");

    let mut targets = JointTargets::default();
    let mut round = |i: u64, counted: &mut [u64; 5]| {
        targets.angles[(i % 6) as usize][(i % 5) as usize] = i as f64 * 1e-4;

        let before = ALLOCATIONS.load(Ordering::Relaxed);
        let sent = tx.publish(targets, i).expect("publish");
        let after_send = ALLOCATIONS.load(Ordering::Relaxed);
        notifier.notify().expect("notify");
        let after_notify = ALLOCATIONS.load(Ordering::Relaxed);
        let notifications = listener.try_wait(|_| {}).expect("listener");
        let after_publish = ALLOCATIONS.load(Ordering::Relaxed);
        let got = ipc::latest(&rx).expect("latest").expect("a new sample");
        let after_read = ALLOCATIONS.load(Ordering::Relaxed);
        let none = ipc::latest(&rx).expect("latest");
        let after_idle_read = ALLOCATIONS.load(Ordering::Relaxed);

        assert_eq!(got.stamp, sent);
        assert_eq!(got.angles, targets.angles);
        assert!(none.is_none());
        assert!(notifications >= 1);
        counted[0] += after_send - before;
        counted[1] += after_notify - after_send;
        counted[2] += after_publish - after_notify;
        counted[3] += after_read - after_publish;
        counted[4] += after_idle_read - after_read;
    };

    let mut warm_up = [0u64; 5];
    for i in 0..WARM_UP {
        round(i, &mut warm_up);
    }
    let mut steady = [0u64; 5];
    for i in WARM_UP..WARM_UP + ROUNDS {
        round(i, &mut steady);
    }

    let [send, notify, try_wait, read, idle_read] = steady;
    println!(
        "no_alloc: {ROUNDS} rounds after {WARM_UP} warm-up: allocations in send {send}, \
         notify {notify}, listener try_wait {try_wait}, latest() with a new sample {read}, \
         latest() with nothing new {idle_read}"
    );
    assert_eq!(read, 0, "latest() allocated with a new sample waiting");
    assert_eq!(idle_read, 0, "latest() allocated with nothing new");
    assert_eq!(notify, 0, "notify allocated");
    assert_eq!(try_wait, 0, "listener try_wait allocated");
    // iceoryx2 0.10 puts the state of every loaned sample behind a fresh reference count
    // (`ChunkMutSharedState::new` -> `Rc::new`): one small allocation per sample sent, upstream.
    // Nothing of ours may add to it.
    assert!(
        send <= ROUNDS,
        "StampedPublisher::publish allocated more than iceoryx2's one per sample"
    );
    println!("no_alloc: ok");
}

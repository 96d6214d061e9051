//! The `ipc` helpers against real iceoryx2 shared memory: in one process, between two
//! processes, and after a process is killed.
//!
//! Every test uses its own instance name (`t<pid>-<counter>`), so the tests of this binary,
//! of other test binaries and a running controller never share a service. Child processes are
//! this test binary started again with `SHM_TYPES_CHILD_ROLE` set; they run only
//! [`child_process_role`].

use std::io::Read;
use std::process::{Child, Command, Stdio};
use std::sync::atomic::{AtomicU32, Ordering};
use std::time::{Duration, Instant};

use iceoryx2::prelude::*;
use shm_types::ipc::{self, Ipc, Liveness, StampedPublisher, Wake};
use shm_types::{
    BusStats, FootTargets, Heartbeat, Instance, JointTargets, Message, ProcessKind, ProcessState,
    ServoFeedback, Stamp, TeleopCommand, Topic,
};

const ROLE_ENV: &str = "SHM_TYPES_CHILD_ROLE";
const CHILD_INSTANCE_ENV: &str = "SHM_TYPES_CHILD_INSTANCE";
const ROLE_PUBLISH_JOINT_TARGETS: &str = "publish-joint-targets";
const ROLE_HOLD_PUBLISHER: &str = "hold-publisher";
/// Samples the publishing child sends.
const CHILD_SAMPLES: u64 = 3;
/// Generous bound so a broken test fails instead of hanging; never a timing assertion.
const GIVE_UP: Duration = Duration::from_secs(30);

fn unique_instance() -> Instance {
    static COUNTER: AtomicU32 = AtomicU32::new(0);
    let n = COUNTER.fetch_add(1, Ordering::Relaxed);
    Instance::new(&format!("t{}-{n}", std::process::id())).expect("valid instance name")
}

fn test_node(process: &str, instance: &Instance) -> Node<Ipc> {
    ipc::create_node::<Ipc>(process, instance, SignalHandlingMode::Disabled).expect("node")
}

/// The joint targets the publishing child sends as its `seq`-th sample: every angle distinct.
fn child_targets(seq: u64) -> JointTargets {
    let mut t = JointTargets::default();
    for (leg, joints) in t.angles.iter_mut().enumerate() {
        for (joint, a) in joints.iter_mut().enumerate() {
            *a = seq as f64 * 0.1 + leg as f64 * 0.01 + joint as f64 * 0.001 - 0.5;
        }
    }
    t.ik_status = [0, 1, 0, 2, 0, 0];
    t.clamp_flags = [0, shm_types::clamp::REACH, 0, 0, 0, 0];
    t
}

fn child_input_time(seq: u64) -> u64 {
    1_000_000 * seq
}

fn spawn_child(role: &str, instance: &Instance) -> Child {
    Command::new(std::env::current_exe().expect("test binary path"))
        .args([
            "--exact",
            "child_process_role",
            "--nocapture",
            "--test-threads=1",
        ])
        .env(ROLE_ENV, role)
        .env(CHILD_INSTANCE_ENV, instance.as_str())
        .stdin(Stdio::piped())
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .expect("spawn child")
}

/// Entry point of the child processes; does nothing in a normal test run.
#[test]
fn child_process_role() {
    let Ok(role) = std::env::var(ROLE_ENV) else {
        return;
    };
    let instance: Instance = std::env::var(CHILD_INSTANCE_ENV)
        .expect("child instance")
        .parse()
        .expect("valid child instance");
    match role.as_str() {
        ROLE_PUBLISH_JOINT_TARGETS => {
            let node = test_node("child-pub", &instance);
            let service = ipc::open_publish_subscribe::<Ipc, JointTargets>(&node, &instance)
                .expect("joint targets service");
            let event = ipc::open_event(&node, &instance, Topic::JointTargets).expect("event");
            let mut tx = StampedPublisher::new(
                ipc::publisher(&service).expect("publisher"),
                Some(ipc::notifier(&event).expect("notifier")),
            );
            for seq in 1..=CHILD_SAMPLES {
                let stamp = tx
                    .publish(child_targets(seq), child_input_time(seq))
                    .expect("publish");
                assert_eq!(stamp.seq, seq);
            }
            // Stay alive (ports open) until the parent has read everything and closes stdin.
            let mut rest = Vec::new();
            std::io::stdin().read_to_end(&mut rest).expect("stdin");
        }
        ROLE_HOLD_PUBLISHER => {
            let node = test_node("child-hold", &instance);
            let service = ipc::open_publish_subscribe::<Ipc, Heartbeat>(&node, &instance)
                .expect("heartbeat service");
            let mut tx = StampedPublisher::new(ipc::publisher(&service).expect("publisher"), None);
            let hb = Heartbeat::new(ProcessKind::Tool, std::process::id(), ProcessState::Ready);
            tx.publish(hb, 0).expect("publish");
            // Block until killed.
            let mut rest = Vec::new();
            let _ = std::io::stdin().read_to_end(&mut rest);
            panic!("the hold-publisher child must be killed, not released");
        }
        other => panic!("unknown child role {other:?}"),
    }
}

fn finish_child(mut child: Child) {
    drop(child.stdin.take());
    let status = child.wait().expect("wait for child");
    let mut err = String::new();
    if let Some(mut e) = child.stderr.take() {
        let _ = e.read_to_string(&mut err);
    }
    assert!(status.success(), "child failed ({status}):\n{err}");
}

fn type_name_and_qos_reach_iceoryx2<M: Message>(node: &Node<Ipc>, instance: &Instance) {
    let service = ipc::open_publish_subscribe::<Ipc, M>(node, instance).expect("service");
    let config = service.static_config();
    let payload = &config.message_type_details().payload;
    assert_eq!(payload.type_name().to_string(), M::TYPE_NAME);
    assert_eq!(payload.size(), core::mem::size_of::<M>());
    let q = M::TOPIC.qos();
    assert_eq!(config.history_size(), q.history_size);
    assert_eq!(
        config.subscriber_max_buffer_size(),
        q.subscriber_max_buffer_size
    );
    assert_eq!(config.max_publishers(), q.max_publishers);
    assert_eq!(config.max_subscribers(), q.max_subscribers);
    assert_eq!(config.max_nodes(), q.max_nodes);
    assert_eq!(config.has_safe_overflow(), q.enable_safe_overflow);
    assert_eq!(
        service.name().as_str(),
        instance.service_name(M::TOPIC).as_str()
    );
}

#[test]
fn services_carry_the_versioned_type_names_and_the_project_qos() {
    let instance = unique_instance();
    let node = test_node("types", &instance);
    type_name_and_qos_reach_iceoryx2::<TeleopCommand>(&node, &instance);
    type_name_and_qos_reach_iceoryx2::<FootTargets>(&node, &instance);
    type_name_and_qos_reach_iceoryx2::<JointTargets>(&node, &instance);
    type_name_and_qos_reach_iceoryx2::<ServoFeedback>(&node, &instance);
    type_name_and_qos_reach_iceoryx2::<BusStats>(&node, &instance);
    type_name_and_qos_reach_iceoryx2::<Heartbeat>(&node, &instance);
}

#[test]
fn a_service_refuses_another_message_type() {
    let instance = unique_instance();
    let node = test_node("types", &instance);
    let _joints = ipc::open_publish_subscribe::<Ipc, JointTargets>(&node, &instance).unwrap();
    let name = ServiceName::new(instance.service_name(Topic::JointTargets).as_str()).unwrap();
    let wrong = node
        .service_builder(&name)
        .publish_subscribe::<FootTargets>()
        .open_or_create();
    assert!(
        wrong.is_err(),
        "FootTargets must not open the joint_targets service"
    );
}

#[test]
fn pubsub_and_event_round_trip_in_one_process() {
    let instance = unique_instance();
    let node = test_node("roundtrip", &instance);
    let service = ipc::open_publish_subscribe::<Ipc, JointTargets>(&node, &instance).unwrap();
    let event = ipc::open_event(&node, &instance, Topic::JointTargets).unwrap();
    let rx = ipc::subscriber(&service).unwrap();
    let listener = ipc::listener(&event).unwrap();
    let mut tx = StampedPublisher::new(
        ipc::publisher(&service).unwrap(),
        Some(ipc::notifier(&event).unwrap()),
    );
    let waitset = ipc::waitset::<Ipc>(SignalHandlingMode::Disabled).unwrap();
    let guard = waitset.attach_notification(&listener).unwrap();

    // Nothing published: the wait times out and there is no sample.
    let wake = ipc::wait_for_notification(&waitset, &guard, &listener, Duration::from_millis(1));
    assert_eq!(wake.unwrap(), Wake::Timeout);
    assert_eq!(ipc::latest(&rx).unwrap(), None);

    let before = ipc::monotonic_ns();
    let sent = tx.publish(child_targets(7), 42).unwrap();
    assert_eq!(sent.seq, 1);
    assert_eq!(sent.input_time_ns, 42);
    assert!(sent.publish_time_ns >= before);

    let wake = ipc::wait_for_notification(&waitset, &guard, &listener, GIVE_UP).unwrap();
    assert_eq!(wake, Wake::Notified { notifications: 1 });
    let got = ipc::latest(&rx)
        .unwrap()
        .expect("a sample after the wake-up");
    assert_eq!(got.stamp, sent);
    assert_eq!(got.angles, child_targets(7).angles);
    assert_eq!(got.ik_status, child_targets(7).ik_status);
    assert_eq!(ipc::latest(&rx).unwrap(), None, "a sample is read once");

    // A burst: the latest read returns only the newest, the notifications were consumed.
    for i in 0..3 {
        tx.publish(child_targets(i), 100 + i).unwrap();
    }
    let wake = ipc::wait_for_notification(&waitset, &guard, &listener, GIVE_UP).unwrap();
    assert!(matches!(wake, Wake::Notified { notifications } if notifications >= 1));
    let got = ipc::latest(&rx).unwrap().unwrap();
    assert_eq!((got.stamp.seq, got.stamp.input_time_ns), (4, 102));
    assert_eq!(tx.last_seq(), 4);
    let wake = ipc::wait_for_notification(&waitset, &guard, &listener, Duration::from_millis(1));
    assert_eq!(wake.unwrap(), Wake::Timeout, "notifications were consumed");

    // Everything dropped: the services are gone.
    let name = ServiceName::new(instance.service_name(Topic::JointTargets).as_str()).unwrap();
    drop(guard);
    drop(waitset);
    drop((tx, listener, rx, event, service, node));
    let exists = Ipc::does_exist(
        &name,
        Config::global_config(),
        MessagingPattern::PublishSubscribe,
    );
    assert!(!exists.unwrap(), "service removed with its last port");
}

#[test]
fn latest_prefers_the_newest_publish_time_across_publishers() {
    let instance = unique_instance();
    let node = test_node("latest", &instance);
    let service = ipc::open_publish_subscribe::<Ipc, TeleopCommand>(&node, &instance).unwrap();
    let rx = ipc::subscriber(&service).unwrap();
    let old_teleop = ipc::publisher(&service).unwrap();
    let new_teleop = ipc::publisher(&service).unwrap();
    let stamped = |seq, publish_time_ns| TeleopCommand {
        stamp: Stamp {
            seq,
            input_time_ns: publish_time_ns - 10,
            publish_time_ns,
        },
        motion: shm_types::Motion {
            vx: publish_time_ns as f64 * 1e-3,
            ..Default::default()
        },
        ..TeleopCommand::default()
    };
    // The newer publisher sends first, the old one sends a sample stamped earlier afterwards.
    new_teleop.send_copy(stamped(1, 2_000)).unwrap();
    old_teleop.send_copy(stamped(9, 1_000)).unwrap();
    let got = ipc::latest(&rx).unwrap().unwrap();
    assert_eq!(got.stamp.publish_time_ns, 2_000);
    assert_eq!(got.motion.vx, 2.0);

    // QoS: a third publisher is refused (two overlap during a swap, no more).
    assert!(matches!(
        ipc::publisher(&service),
        Err(ipc::IpcError::Publisher(_))
    ));
}

#[test]
fn instances_share_no_service() {
    let a = unique_instance();
    let b = unique_instance();
    let node = test_node("isolation", &a);
    let in_a = ipc::open_publish_subscribe::<Ipc, FootTargets>(&node, &a).unwrap();
    let in_b = ipc::open_publish_subscribe::<Ipc, FootTargets>(&node, &b).unwrap();
    let rx_b = ipc::subscriber(&in_b).unwrap();
    let rx_a = ipc::subscriber(&in_a).unwrap();
    let mut tx_a = StampedPublisher::new(ipc::publisher(&in_a).unwrap(), None);
    tx_a.publish(FootTargets::default(), 5).unwrap();
    assert_eq!(ipc::latest(&rx_b).unwrap(), None);
    assert_eq!(ipc::latest(&rx_a).unwrap().unwrap().stamp.input_time_ns, 5);
}

#[test]
fn two_processes_exchange_joint_targets_with_event_wakeup() {
    let instance = unique_instance();
    let node = test_node("parent", &instance);
    let service = ipc::open_publish_subscribe::<Ipc, JointTargets>(&node, &instance).unwrap();
    let event = ipc::open_event(&node, &instance, Topic::JointTargets).unwrap();
    let rx = ipc::subscriber(&service).unwrap();
    let listener = ipc::listener(&event).unwrap();
    let waitset = ipc::waitset::<Ipc>(SignalHandlingMode::Disabled).unwrap();
    let guard = waitset.attach_notification(&listener).unwrap();

    let child = spawn_child(ROLE_PUBLISH_JOINT_TARGETS, &instance);
    let mut received: Vec<JointTargets> = Vec::new();
    let mut wakes = 0;
    let start = Instant::now();
    while (received.len() as u64) < CHILD_SAMPLES && start.elapsed() < GIVE_UP {
        match ipc::wait_for_notification(&waitset, &guard, &listener, GIVE_UP).unwrap() {
            Wake::Notified { .. } => {
                wakes += 1;
                // Every sample, not just the latest: the test checks each one arrived intact.
                while let Some(sample) = rx.receive().unwrap() {
                    received.push(*sample.payload());
                }
            }
            other => panic!("unexpected wake {other:?}"),
        }
    }
    finish_child(child);

    assert!(wakes >= 1);
    assert_eq!(received.len() as u64, CHILD_SAMPLES, "{received:?}");
    for (i, got) in received.iter().enumerate() {
        let seq = i as u64 + 1;
        assert_eq!(got.stamp.seq, seq);
        assert_eq!(got.stamp.input_time_ns, child_input_time(seq));
        assert!(got.stamp.publish_time_ns > got.stamp.input_time_ns);
        assert_eq!(
            got.angles,
            child_targets(seq).angles,
            "bit-exact across processes"
        );
        assert_eq!(got.ik_status, child_targets(seq).ik_status);
        assert_eq!(got.clamp_flags, child_targets(seq).clamp_flags);
    }
    assert!(received
        .windows(2)
        .all(|w| w[0].stamp.publish_time_ns <= w[1].stamp.publish_time_ns));
}

fn nodes_named(name: &str) -> Vec<ipc::NodeInfo> {
    ipc::list_nodes::<Ipc>()
        .expect("list nodes")
        .into_iter()
        .filter(|n| n.name == name)
        .collect()
}

#[test]
fn a_killed_childs_stale_node_is_cleaned_up() {
    let instance = unique_instance();
    let node = test_node("parent", &instance);
    let service = ipc::open_publish_subscribe::<Ipc, Heartbeat>(&node, &instance).unwrap();
    let rx = ipc::subscriber(&service).unwrap();

    let mut child = spawn_child(ROLE_HOLD_PUBLISHER, &instance);
    let child_pid = child.id();
    let child_node = ipc::node_name("child-hold", &instance, child_pid);

    // Wait until the child's publisher is registered and its heartbeat arrived.
    let start = Instant::now();
    let mut heartbeat = None;
    while heartbeat.is_none() && start.elapsed() < GIVE_UP {
        heartbeat = ipc::latest(&rx).unwrap();
        if heartbeat.is_none() {
            if let Ok(Some(status)) = child.try_wait() {
                panic!("child exited early: {status}");
            }
            std::thread::sleep(Duration::from_millis(5));
        }
    }
    let heartbeat = heartbeat.expect("the child's heartbeat");
    assert_eq!(heartbeat.pid, child_pid);
    assert_eq!(heartbeat.kind(), Ok(ProcessKind::Tool));
    assert_eq!(service.dynamic_config().number_of_publishers(), 1);
    let alive = nodes_named(&child_node);
    assert_eq!(alive.len(), 1, "{child_node} listed once");
    assert_eq!(alive[0].liveness, Liveness::Alive);
    assert_eq!(alive[0].pid, Some(child_pid as i32));

    // SIGKILL: the child cannot clean up after itself.
    child.kill().expect("kill child");
    child.wait().expect("reap child");
    for n in nodes_named(&child_node) {
        // Another process creating a node may already have removed it; if not, it is dead.
        assert_eq!(n.liveness, Liveness::Dead);
    }

    let removed = ipc::cleanup_dead_nodes::<Ipc>().expect("cleanup");
    for dead in removed.iter().filter(|d| d.name == child_node) {
        // Tests run in parallel and every node creation cleans dead nodes too: another
        // cleaner may be at it at this very moment.
        assert!(
            matches!(
                dead.result,
                Ok(())
                    | Err(iceoryx2::node::NodeCleanupFailure::AnotherInstanceIsCleaningUpTheNode)
            ),
            "{:?}",
            dead.result
        );
    }
    let deadline = std::time::Instant::now() + std::time::Duration::from_secs(5);
    while !nodes_named(&child_node).is_empty() && std::time::Instant::now() < deadline {
        std::thread::sleep(std::time::Duration::from_millis(10));
        let _ = ipc::cleanup_dead_nodes::<Ipc>();
    }
    assert!(nodes_named(&child_node).is_empty(), "stale node removed");
    assert_eq!(
        service.dynamic_config().number_of_publishers(),
        0,
        "the dead publisher port was removed from the service"
    );
}

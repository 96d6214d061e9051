//! The Foxglove channels of the web process in virtual time, in-process: two seconds of
//! samples at the rates of the process graph go through `hexapod_web::telemetry` into one
//! Foxglove context with both sinks, the Foxglove WebSocket server and an MCAP recording.
//!
//! - A Foxglove WebSocket client (`hexapod_tests::foxglove`) sees every channel advertised,
//!   subscribes to `/bus_stats` and `/robot_description` and receives their messages.
//! - The MCAP file, read back with the `mcap` crate, has every channel with its schema, the
//!   message counts the sample rates imply (decimated channels at their documented rates),
//!   log times that are the samples' stamps mapped to the wall clock and strictly increasing
//!   per channel, and the URDF as an attachment and as metadata.

use std::collections::BTreeMap;
use std::sync::Arc;
use std::time::Duration;

use hexapod_tests::foxglove::Client;
use hexapod_web::telemetry::{Telemetry, MEASURED_TF_HZ, SCENE_HZ, TOPICS};
use hexapod_web::view::View;
use shm_types::{BusStats, JointTargets, ServoFeedback, TeleopCommand};

const WALL0: u64 = 1_700_000_000_000_000_000;
const MONO0: u64 = 5_000_000_000;
/// Samples of 10 ms each: two seconds.
const STEPS: u64 = 200;

/// The wall-clock log time of a sample published at `k` steps of 10 ms.
fn log_time(k: u64) -> u64 {
    WALL0 + k * 10_000_000
}

struct Samples {
    view: View,
    k: u64,
}

impl Samples {
    /// Logs sample set `k`: joint targets, feedback, foot targets and bus statistics every
    /// 10 ms, teleop commands every 20 ms.
    fn step(&mut self, t: &mut Telemetry) {
        let k = self.k;
        self.k += 1;
        let stamp = |seq: u64| shm_types::Stamp {
            seq,
            input_time_ns: MONO0,
            publish_time_ns: MONO0 + k * 10_000_000,
        };
        let phase = k as f64 * 0.05;
        if k.is_multiple_of(2) {
            let c = TeleopCommand {
                stamp: stamp(k / 2 + 1),
                motion: shm_types::Motion {
                    vx: 0.03,
                    ..shm_types::Motion::stand(0.07)
                },
                ..TeleopCommand::default()
            };
            self.view.on_command(&c);
            t.on_command(&c);
        }
        let mut feet = *self.view.feet();
        feet.stamp = stamp(k + 1);
        feet.odometry.x = 0.03 * k as f64 * 0.01;
        self.view.on_feet(&feet);
        let support = hexapod_web::scene::support_polygon(&feet, &self.view.pose());
        t.on_feet(&feet, &support, self.view.path());
        let mut j = JointTargets {
            stamp: stamp(k + 1),
            ..JointTargets::default()
        };
        j.angles = self.view.commanded();
        j.angles[0][2] += 0.1 * phase.sin();
        self.view.on_joints(&j);
        t.on_joints(&j, &self.view.pose());
        let fb = ServoFeedback {
            stamp: stamp(k + 1),
            ..ServoFeedback::default()
        };
        self.view.on_feedback(&fb);
        t.on_feedback(&fb, &self.view.measured());
        let bus = BusStats {
            stamp: stamp(k + 1),
            cycles: k + 1,
            cycle_time_last_us: 10_200,
            ..BusStats::default()
        };
        t.on_bus(&bus);
    }
}

#[test]
fn foxglove_live_and_mcap_recording_carry_the_same_channels() {
    let cfg = rt_config::Config::default();
    let view = View::new(&cfg, MONO0).unwrap();
    let ctx = foxglove::Context::new();
    let mut telemetry = Telemetry::new(&ctx, &cfg, view.body(), WALL0, MONO0).unwrap();
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("run.mcap");
    let (recording, file) =
        hexapod_web::record::start(&ctx, &path, telemetry.urdf(), &cfg.to_toml_string(), WALL0)
            .unwrap();
    assert_eq!(file, path);
    telemetry.log_robot_description(MONO0);

    // The live server on a free port, on its own runtime.
    let runtime = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(1)
        .enable_all()
        .build()
        .unwrap();
    struct Urdf(Arc<foxglove::RawChannel>, Vec<u8>);
    impl foxglove::websocket::ServerListener for Urdf {
        fn on_subscribe(
            &self,
            client: foxglove::websocket::Client,
            channel: foxglove::websocket::ChannelView,
        ) {
            if channel.id() == self.0.id() {
                self.0.log_to_sink(&self.1, client.sink_id());
            }
        }
    }
    let server = runtime
        .block_on(
            ctx.websocket_server()
                .bind("127.0.0.1", 0)
                .tokio_runtime(runtime.handle())
                .listener(Arc::new(Urdf(
                    telemetry.robot_description_channel(),
                    Telemetry::robot_description_json(telemetry.urdf()),
                )))
                .start(),
        )
        .unwrap();

    let mut client = Client::connect(server.port()).unwrap();
    for (topic, schema) in TOPICS {
        let c = client.wait_channel(topic, Duration::from_secs(10)).unwrap();
        assert_eq!(c.schema_name, schema, "{topic}");
    }
    let bus = client.channels["/bus_stats"].clone();
    let urdf = client.channels["/robot_description"].clone();
    client.subscribe(1, &bus).unwrap();
    client.subscribe(2, &urdf).unwrap();
    let mut samples = Samples { view, k: 0 };
    // Samples are logged while the client waits: the subscription takes effect a moment
    // after it is sent, and messages logged before it do not reach the client.
    let got = client
        .receive(1, 5, Duration::from_secs(20), || {
            if samples.k < STEPS {
                samples.step(&mut telemetry);
                std::thread::sleep(Duration::from_millis(2));
            }
        })
        .unwrap();
    assert!(got.len() >= 5, "received {} /bus_stats messages", got.len());
    let v: serde_json::Value = serde_json::from_slice(&got[0].payload).unwrap();
    assert_eq!(v["cycle_time_us"], 10_200);
    assert!(got.windows(2).all(|w| w[0].log_time_ns < w[1].log_time_ns));
    let desc = client
        .receive(2, 1, Duration::from_secs(10), || {})
        .unwrap();
    let v: serde_json::Value = serde_json::from_slice(&desc[0].payload).unwrap();
    assert!(v["data"]
        .as_str()
        .unwrap()
        .contains("<robot name=\"hexapod\">"));
    while samples.k < STEPS {
        samples.step(&mut telemetry);
    }
    // One sample of the simulator's truth and IMU (what servo-sim publishes): `/sim/truth`,
    // `/imu`, the true body on `/tf` and its contact forces on `/scene`.
    let sim_stamp = shm_types::Stamp {
        seq: 1,
        input_time_ns: 0,
        publish_time_ns: MONO0 + STEPS * 10_000_000,
    };
    let truth = shm_types::SimTruth {
        stamp: sim_stamp,
        position: [0.0, 0.0, 0.07],
        foot_contact: 0x3f,
        foot_force: [[0.0, 0.0, 4.6]; 6],
        ..shm_types::SimTruth::default()
    };
    telemetry.on_truth(&truth, &samples.view.measured(), &[[0.0, 0.0]]);
    telemetry.on_imu(&shm_types::Imu {
        stamp: sim_stamp,
        accel: [0.0, 0.0, 9.81],
        ..shm_types::Imu::default()
    });
    telemetry.log(
        MONO0,
        foxglove::messages::log::Level::Info,
        "test",
        "done".into(),
    );
    let _ = server.stop();
    recording.close().unwrap();
    drop(runtime);

    // Read the recording back.
    let bytes = std::fs::read(&path).unwrap();
    let mut by_topic: BTreeMap<String, Vec<u64>> = BTreeMap::new();
    let mut schemas: BTreeMap<String, (String, String, String)> = BTreeMap::new();
    for m in mcap::MessageStream::new(&bytes).unwrap() {
        let m = m.unwrap();
        let schema = m.channel.schema.as_ref().unwrap();
        schemas.insert(
            m.channel.topic.clone(),
            (
                schema.name.clone(),
                schema.encoding.clone(),
                m.channel.message_encoding.clone(),
            ),
        );
        by_topic
            .entry(m.channel.topic.clone())
            .or_default()
            .push(m.log_time);
    }
    for (topic, schema) in TOPICS {
        let (name, encoding, message_encoding) = &schemas[topic];
        assert_eq!(name, schema, "{topic}");
        if schema.starts_with("foxglove.") {
            assert_eq!(
                (encoding.as_str(), message_encoding.as_str()),
                ("protobuf", "protobuf")
            );
        } else {
            assert_eq!(
                (encoding.as_str(), message_encoding.as_str()),
                ("jsonschema", "json")
            );
        }
    }
    let count = |t: &str| by_topic[t].len() as u64;
    // The truth's one sample adds one message to `/tf` and one to `/scene`.
    assert_eq!(count("/tf"), STEPS + 1);
    assert_eq!(count("/sim/truth"), 1);
    assert_eq!(count("/imu"), 1);
    for t in [
        "/joint_targets",
        "/servo_feedback",
        "/foot_targets",
        "/bus_stats",
    ] {
        assert_eq!(count(t), STEPS, "{t}");
    }
    assert_eq!(count("/teleop_command"), STEPS / 2);
    // Decimated channels: one message per period of their rate, over 2 s.
    assert_eq!(count("/tf_measured"), 2 * MEASURED_TF_HZ);
    assert_eq!(count("/scene"), 2 * SCENE_HZ + 1);
    assert_eq!(
        count("/robot_description"),
        1,
        "only the live client got the second copy"
    );
    assert_eq!(count("/log"), 1);
    for (topic, times) in &by_topic {
        assert!(
            times.windows(2).all(|w| w[0] < w[1]),
            "{topic}: log times not strictly increasing"
        );
    }
    // Log times are the publish stamps on the wall clock: 100 Hz exactly.
    let jt = &by_topic["/joint_targets"];
    assert_eq!(jt[0], log_time(0));
    assert_eq!(jt[jt.len() - 1], log_time(STEPS - 1));

    let summary = mcap::read::Summary::read(&bytes)
        .unwrap()
        .expect("a summary");
    assert_eq!(summary.attachment_indexes.len(), 1);
    let att = mcap::read::attachment(&bytes, &summary.attachment_indexes[0]).unwrap();
    assert_eq!(att.name, "robot.urdf");
    assert!(std::str::from_utf8(&att.data)
        .unwrap()
        .contains("leg6_foot"));
    let names: Vec<&str> = summary
        .metadata_indexes
        .iter()
        .map(|m| m.name.as_str())
        .collect();
    assert!(names.contains(&"robot_description") && names.contains(&"hexapod_config"));
}

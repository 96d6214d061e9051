//! `hexapod sim walk --out FILE` (issue 21, item 6): a 2 s walk in virtual time written as
//! MCAP, read back with the `mcap` crate: every channel of a live recording but `/log`, with
//! the live schemas; `/sim/truth` with the truth of each 10 ms of simulated time (six feet,
//! some on the ground, carrying the robot's weight); `/imu`; `world → truth/base_link` and the
//! `truth/` links on `/tf`; the contact forces on `/scene`; log times strictly increasing per channel and in
//! simulated time (the truth's log time is its `sim_time_ns`).

use std::collections::BTreeMap;
use std::process::Command;

use hexapod_web::telemetry::TOPICS;

const EXE: &str = env!("CARGO_BIN_EXE_hexapod-under-test");

#[test]
fn sim_walk_out_writes_the_channels_of_a_live_recording_in_simulated_time() {
    let dir = tempfile::tempdir().unwrap();
    let file = dir.path().join("walk.mcap");
    // The built-in configuration: no $HEXAPOD_CONFIG, no ./hexapod.toml.
    let out = Command::new(EXE)
        .args(["sim", "walk", "--seconds", "2", "--json", "--out"])
        .arg(&file)
        .env_remove("HEXAPOD_CONFIG")
        .current_dir(dir.path())
        .output()
        .expect("run hexapod sim walk");
    assert!(
        out.status.success(),
        "sim walk failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    let report: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(report["fell"], false, "{report}");

    let bytes = std::fs::read(&file).unwrap();
    let mut times: BTreeMap<String, Vec<u64>> = BTreeMap::new();
    let mut schemas: BTreeMap<String, String> = BTreeMap::new();
    let mut truths = Vec::new();
    let mut truth_tf = 0;
    let mut link_tf = 0;
    let mut arrows = 0;
    let mut accel_z = Vec::new();
    for m in mcap::MessageStream::new(&bytes).unwrap() {
        let m = m.unwrap();
        let topic = m.channel.topic.clone();
        if let Some(s) = &m.channel.schema {
            schemas.insert(topic.clone(), s.name.clone());
        }
        let has = |s: &str| m.data.windows(s.len()).any(|w| w == s.as_bytes());
        match topic.as_str() {
            "/sim/truth" => {
                let v: serde_json::Value = serde_json::from_slice(&m.data).unwrap();
                assert_eq!(v["sim_time_ns"].as_u64(), Some(m.log_time));
                truths.push(v);
            }
            "/tf" if has("truth/base_link") => {
                assert!(has("world") && has("truth/leg6_foot"));
                truth_tf += 1;
            }
            // The commanded robot: odom → base_link and the links to every foot.
            "/tf" if has("odom") && has("leg6_foot") => link_tf += 1,
            "/scene" if has("contact_forces") => arrows += 1,
            "/imu" => {
                let v: serde_json::Value = serde_json::from_slice(&m.data).unwrap();
                assert_eq!(v["sample_time_ns"].as_u64(), Some(m.log_time));
                accel_z.push(v["accel_mps2"][2].as_f64().unwrap());
            }
            _ => {}
        }
        times.entry(topic).or_default().push(m.log_time);
    }
    for (topic, schema) in TOPICS {
        if topic == "/log" {
            continue; // nothing logs in virtual time
        }
        assert_eq!(
            schemas.get(topic).map(String::as_str),
            Some(schema),
            "{topic}"
        );
    }
    for (topic, t) in &times {
        assert!(
            t.windows(2).all(|w| w[0] < w[1]),
            "{topic}: log times not increasing"
        );
        // Simulated time: settling (1.5 s) and the 2 s walk, not the wall clock.
        assert!(
            t[t.len() - 1] < 4_000_000_000,
            "{topic}: log time {} ns",
            t[t.len() - 1]
        );
    }
    // The truth every 10 ms of the 3.5 s, each with its true body frame on /tf.
    let n = truths.len();
    assert!((340..=360).contains(&n), "{n} truth samples");
    assert_eq!(truth_tf, n);
    assert_eq!(link_tf, times["/joint_targets"].len());
    assert!(arrows > 10, "{arrows} scenes with contact forces");
    let last = &truths[n - 1];
    let feet = last["feet"].as_array().unwrap();
    assert_eq!(feet.len(), 6);
    assert!(feet.iter().any(|f| f["contact"] == true), "{last}");
    // The feet carry the robot (2.82 kg, 27.7 N) while it walks: on average over the walk
    // (after the 1.5 s of settling), the body never on the ground.
    let walking: Vec<&serde_json::Value> = truths
        .iter()
        .filter(|v| v["sim_time_ns"].as_u64().unwrap() >= 1_500_000_000)
        .collect();
    let weight = walking
        .iter()
        .map(|v| v["weight_n"].as_f64().unwrap())
        .sum::<f64>()
        / walking.len() as f64;
    assert!((22.0..34.0).contains(&weight), "{weight} N on the feet");
    assert!(walking.iter().all(|v| v["body_contact"] == false));
    // 200 Hz; the body's specific force averages to g over a walk that does not fall (a
    // tripod's hand-over dips it towards free fall for a moment).
    assert!(accel_z.len() > 600, "{} IMU readings", accel_z.len());
    let mean = accel_z.iter().sum::<f64>() / accel_z.len() as f64;
    assert!(
        (9.0..10.6).contains(&mean),
        "mean vertical specific force {mean} m/s²"
    );
    assert!(times["/joint_targets"].len() > 200);
    assert!(times["/servo_feedback"].len() > 300);
    let summary = mcap::read::Summary::read(&bytes).unwrap().expect("summary");
    let att = mcap::read::attachment(&bytes, &summary.attachment_indexes[0]).unwrap();
    assert_eq!(att.name, "robot.urdf");
}

#[test]
fn sim_walk_out_refuses_an_unwritable_file_before_walking_and_leaves_none_for_bad_arguments() {
    let dir = tempfile::tempdir().unwrap();
    let run = |args: &[&str], file: &std::path::Path| {
        Command::new(EXE)
            .args(["sim", "walk"])
            .args(args)
            .arg("--out")
            .arg(file)
            .env_remove("HEXAPOD_CONFIG")
            .current_dir(dir.path())
            .output()
            .expect("run hexapod sim walk")
    };
    // A 10-minute walk into a directory that does not exist: refused at once.
    let t0 = std::time::Instant::now();
    let out = run(
        &["--seconds", "600"],
        &dir.path().join("missing").join("w.mcap"),
    );
    assert_eq!(out.status.code(), Some(2));
    assert!(t0.elapsed().as_secs() < 30, "it walked first");
    assert!(String::from_utf8_lossy(&out.stderr).contains("missing"));
    let file = dir.path().join("bad.mcap");
    let out = run(&["--seconds", "0"], &file);
    assert_eq!(out.status.code(), Some(2));
    assert!(!file.exists());
}

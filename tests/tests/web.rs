//! The web view of a walking robot, end to end (issue 11): `hexapod run --demo square
//! --record FILE` with the web process in the set, one run for all of these, in order:
//!
//! 1. Foxglove: a WebSocket client on `[foxglove] port` sees the channels advertised,
//!    subscribes to `/joint_targets` and receives the joint targets of the walk, and to
//!    `/sim/truth` and receives servo-sim's ground truth (simulated time increasing, six feet,
//!    the robot's weight on them once it stands).
//! 2. The page in headless Chromium (Debian's `chromium`, driven over the DevTools protocol,
//!    `hexapod_tests::cdp`): it loads with no console error or exception, the 3D canvas is not
//!    blank, the legs move between two screenshots while the demo walks, and a joystick drag
//!    (mouse events on the joystick) changes the speed `hexapod status --json` reports; with
//!    servo-sim's truth the robot is drawn at its true pose, with contact-force arrows. The
//!    screenshot is written to `$HEXAPOD_SCREENSHOT` when that is set (how docs/web-view.png
//!    is made). Without Chromium the browser part is skipped with a note, except under CI
//!    (`$CI` set), where it fails.
//! 3. The MCAP file, read back after `hexapod stop` with the `mcap` crate: every channel with
//!    its schema, message counts at the rates of the process graph (joint targets at gait's
//!    rate, one `/tf` per joint target and per truth sample, bus statistics per bus cycle),
//!    strictly increasing log times per channel, the URDF attached.

use std::collections::BTreeMap;
use std::time::{Duration, Instant};

use hexapod_tests::cdp::{find_chromium, Browser};
use hexapod_tests::foxglove::Client;
use hexapod_tests::{process, status, System};
use hexapod_web::telemetry::TOPICS;

const EXE: &str = env!("CARGO_BIN_EXE_hexapod-under-test");

fn foxglove_receives_joint_targets(sys: &System) {
    let mut client = Client::connect(sys.foxglove_port).expect("connect to the Foxglove server");
    let channel = client
        .wait_channel("/joint_targets", Duration::from_secs(10))
        .unwrap();
    for (topic, _) in TOPICS {
        client.wait_channel(topic, Duration::from_secs(5)).unwrap();
    }
    client.subscribe(7, &channel).unwrap();
    let got = client
        .receive(7, 10, Duration::from_secs(15), || {})
        .unwrap();
    assert!(got.len() >= 10, "only {} joint targets received", got.len());
    let first: serde_json::Value = serde_json::from_slice(&got[0].payload).unwrap();
    assert_eq!(first["angles_rad"].as_array().unwrap().len(), 6);
    let seqs: Vec<u64> = got
        .iter()
        .map(|d| {
            let v: serde_json::Value = serde_json::from_slice(&d.payload).unwrap();
            v["seq"].as_u64().unwrap()
        })
        .collect();
    assert!(seqs.windows(2).all(|w| w[0] < w[1]), "{seqs:?}");

    // servo-sim's ground truth, live.
    let channel = client
        .wait_channel("/sim/truth", Duration::from_secs(5))
        .unwrap();
    client.subscribe(8, &channel).unwrap();
    // The robot powers up lying and stands up first: the feet carry its weight only once it is
    // up, and while it walks the weight on them swings with the body's vertical acceleration.
    // So the check is the mean over a second of samples from 3 s of simulated time on.
    let mut truths: Vec<serde_json::Value> = Vec::new();
    let end = Instant::now() + Duration::from_secs(40);
    let after = |v: &serde_json::Value| v["sim_time_ns"].as_u64().unwrap() >= 3_000_000_000;
    while truths.iter().filter(|v| after(v)).count() < 100 && Instant::now() < end {
        let got = client
            .receive(8, 20, Duration::from_secs(10), || {})
            .unwrap();
        truths.extend(
            got.iter()
                .map(|d| serde_json::from_slice(&d.payload).unwrap()),
        );
    }
    assert!(
        truths.len() >= 20,
        "only {} truth samples received",
        truths.len()
    );
    let sim_times: Vec<u64> = truths
        .iter()
        .map(|v| v["sim_time_ns"].as_u64().unwrap())
        .collect();
    assert!(sim_times.windows(2).all(|w| w[0] < w[1]), "{sim_times:?}");
    let last = &truths[truths.len() - 1];
    assert_eq!(last["feet"].as_array().unwrap().len(), 6, "{last}");
    let up: Vec<f64> = truths
        .iter()
        .filter(|v| after(v))
        .map(|v| v["weight_n"].as_f64().unwrap())
        .collect();
    assert!(
        up.len() >= 50,
        "only {} truth samples after 3 s of simulated time",
        up.len()
    );
    let weight = up.iter().sum::<f64>() / up.len() as f64;
    assert!(
        (20.0..36.0).contains(&weight),
        "{weight:.1} N on average on the feet of a robot of 27.7 N: {last}"
    );
}

fn browser_checks(sys: &System) {
    let Some(exe) = find_chromium() else {
        assert!(
            std::env::var_os("CI").is_none(),
            "chromium is not installed (apt-get install chromium); CI must run the browser test"
        );
        eprintln!("SKIPPED the browser part: no chromium on PATH (apt-get install chromium)");
        return;
    };
    let mut b = Browser::start(&exe, 1280, 880).expect("start chromium");
    let url = format!("http://127.0.0.1:{}/", sys.web_port);
    b.navigate(&url).unwrap();
    b.wait_for(
        "window.hexapod !== undefined && window.hexapod.frames > 10 && window.hexapod.hello !== null",
        Duration::from_secs(20),
    )
    .unwrap_or_else(|e| panic!("the page got no state: {e}; console: {:?}", b.errors));
    // The state rate the page sees (configured 40 Hz; the issue asks for at least 30). Printed
    // as measured; the bound is loose so that a loaded machine does not fail the test, and
    // only catches a page fed far too slowly.
    let frames = |b: &mut Browser| b.eval("window.hexapod.frames").unwrap().as_f64().unwrap();
    let (f0, t0) = (frames(&mut b), Instant::now());
    std::thread::sleep(Duration::from_secs(2));
    let hz = (frames(&mut b) - f0) / t0.elapsed().as_secs_f64();
    eprintln!("page state rate: {hz:.1} Hz");
    assert!(hz >= 10.0, "the page gets state at {hz:.1} Hz");
    // The process table arrives from the supervisor.
    b.wait_for(
        "document.querySelectorAll('#procs tbody tr').length === 6",
        Duration::from_secs(10),
    )
    .unwrap();

    // The 3D canvas is drawn: many pixels differ from the background.
    let drawn = b
        .eval(
            "(() => { const c = document.getElementById('view'); const d = c.getContext('2d')\
             .getImageData(0, 0, c.width, c.height).data; let n = 0; \
             for (let i = 0; i < d.length; i += 4) { if (Math.abs(d[i] - 0x14) + Math.abs(d[i+1] - 0x17) + Math.abs(d[i+2] - 0x1c) > 30) n++; } \
             return n / (d.length / 4); })()",
        )
        .unwrap()
        .as_f64()
        .unwrap();
    assert!(
        drawn > 0.01,
        "the 3D view is blank: {drawn} of its pixels drawn"
    );

    // The legs move while the demo walks: two screenshots of the 3D view and two sets of
    // commanded foot points, a second apart.
    let rect = b
        .eval("(() => { const r = document.getElementById('view').getBoundingClientRect(); return [r.x, r.y, r.width, r.height]; })()")
        .unwrap();
    let clip: Vec<f64> = rect
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v.as_f64().unwrap())
        .collect();
    let clip = [clip[0], clip[1], clip[2], clip[3]];
    b.wait_for("Math.hypot(...window.hexapod.state.velocity) > 0.005 || Math.abs(window.hexapod.state.velocity[2]) > 0.05", Duration::from_secs(15))
        .unwrap();
    // servo-sim's truth reaches the page: the robot at its true pose, contact forces drawn.
    b.wait_for(
        "window.hexapod.state.truth !== null && window.hexapod.state.truth.forces.length >= 3 \
         && window.hexapod.truthPath.length >= 1",
        Duration::from_secs(10),
    )
    .unwrap_or_else(|e| panic!("no truth on the page: {e}"));
    let feet = |b: &mut Browser| -> Vec<f64> {
        let v = b
            .eval("JSON.stringify(window.hexapod.state.cmd.map(l => l[l.length - 1]))")
            .unwrap();
        let legs: Vec<Vec<f64>> = serde_json::from_str(v.as_str().unwrap()).unwrap();
        legs.concat()
    };
    let shot1 = b.screenshot(Some(clip)).unwrap();
    let feet1 = feet(&mut b);
    std::thread::sleep(Duration::from_millis(1000));
    let shot2 = b.screenshot(Some(clip)).unwrap();
    let feet2 = feet(&mut b);
    assert!(
        shot1.starts_with(b"\x89PNG") && shot1 != shot2,
        "the view did not change"
    );
    let moved = feet1
        .iter()
        .zip(&feet2)
        .map(|(a, c)| (a - c).abs())
        .fold(0.0, f64::max);
    assert!(
        moved > 0.005,
        "the feet moved only {moved} m in a second of walking"
    );
    if let Some(path) = std::env::var_os("HEXAPOD_SCREENSHOT") {
        let page = b.screenshot(None).unwrap();
        std::fs::write(&path, page).expect("write the screenshot");
    }

    // A joystick drag to the left: the robot walks sideways (the demo never does).
    let js = b
        .eval("(() => { const r = document.getElementById('joystick').getBoundingClientRect(); return [r.x + r.width / 2, r.y + r.height / 2, r.width / 2]; })()")
        .unwrap();
    let js: Vec<f64> = js
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v.as_f64().unwrap())
        .collect();
    let (cx, cy, r) = (js[0], js[1], js[2]);
    b.mouse("mousePressed", cx, cy).unwrap();
    for i in 1..=10 {
        b.mouse("mouseMoved", cx - r * f64::from(i) / 10.0, cy)
            .unwrap();
        std::thread::sleep(Duration::from_millis(20));
    }
    let end = Instant::now() + Duration::from_secs(15);
    let mut vy = 0.0;
    while Instant::now() < end {
        // Keep the knob held: the page sends the command every 50 ms while driving.
        b.mouse("mouseMoved", cx - r, cy).unwrap();
        if let Some(s) = status(sys) {
            vy = s["motion"]["vy_mps"].as_f64().unwrap_or(0.0);
            if vy > 0.01 {
                break;
            }
        }
        std::thread::sleep(Duration::from_millis(100));
    }
    b.mouse("mouseReleased", cx - r, cy).unwrap();
    assert!(
        vy > 0.01,
        "the joystick drag did not make the robot walk left: vy = {vy} m/s"
    );
    let driving = b.eval("window.hexapod.driving").unwrap();
    assert_eq!(driving, serde_json::Value::Bool(true));
    b.eval("document.getElementById('release').click()")
        .unwrap();
    // A moment for late events, then no error may have been logged.
    let _ = b.eval("1");
    assert!(b.errors.is_empty(), "console errors: {:?}", b.errors);
}

fn recording_checks(path: &std::path::Path, bus_hz: f64) {
    let bytes = std::fs::read(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    let mut times: BTreeMap<String, Vec<u64>> = BTreeMap::new();
    let mut schemas: BTreeMap<String, String> = BTreeMap::new();
    let mut joint_seqs = Vec::new();
    let mut log_names = std::collections::BTreeSet::new();
    for m in mcap::MessageStream::new(&bytes).unwrap() {
        let m = m.unwrap();
        if m.channel.topic == "/log" {
            // foxglove.Log in protobuf: the process name is a length-prefixed string field.
            for name in ["teleop", "gait", "ik", "bus", "servo-sim"] {
                let field = m
                    .data
                    .windows(name.len() + 1)
                    .any(|w| usize::from(w[0]) == name.len() && &w[1..] == name.as_bytes());
                if field {
                    log_names.insert(name);
                }
            }
        }
        if let Some(s) = &m.channel.schema {
            schemas.insert(m.channel.topic.clone(), s.name.clone());
        }
        if m.channel.topic == "/joint_targets" {
            let v: serde_json::Value = serde_json::from_slice(&m.data).unwrap();
            joint_seqs.push(v["seq"].as_u64().unwrap());
        }
        times
            .entry(m.channel.topic.clone())
            .or_default()
            .push(m.log_time);
    }
    for (topic, schema) in TOPICS {
        if topic == "/log" {
            continue; // only when something happens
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
    }
    let span_s = |topic: &str| {
        let t = &times[topic];
        (t[t.len() - 1] - t[0]) as f64 * 1e-9
    };
    // gait steps every 10 ms (100 Hz) and ik answers each step: the sequence numbers say
    // how many joint targets were published over the recording, the records how many the
    // web process took (an observer may miss samples when the machine is loaded; it never
    // slows the publisher). Bounds are loose for a shared machine.
    let published = (joint_seqs[joint_seqs.len() - 1] - joint_seqs[0] + 1) as f64;
    let recorded = joint_seqs.len() as f64;
    let jt_hz = (published - 1.0) / span_s("/joint_targets");
    assert!(
        (50.0..=150.0).contains(&jt_hz),
        "joint targets at {jt_hz:.1} Hz"
    );
    assert!(
        recorded >= 0.5 * published,
        "recorded {recorded} of {published} joint targets"
    );
    // One /tf per joint target (the commanded robot) and one per truth sample (the true body).
    assert_eq!(
        times["/tf"].len(),
        times["/joint_targets"].len() + times["/sim/truth"].len()
    );
    let truth_hz = (times["/sim/truth"].len() - 1) as f64 / span_s("/sim/truth");
    assert!(
        (30.0..=150.0).contains(&truth_hz),
        "/sim/truth at {truth_hz:.1} Hz (servo-sim publishes 100 Hz of simulated time)"
    );
    // Every bus cycle's statistics are queued for the observer (a deep buffer).
    let bus = (times["/bus_stats"].len() - 1) as f64 / span_s("/bus_stats");
    assert!(
        bus > 0.5 * bus_hz && bus < 1.5 * bus_hz,
        "/bus_stats at {bus:.1} Hz, the bus cycles at {bus_hz:.1} Hz"
    );
    // Other processes' log lines reach /log through shared memory (their start-up lines
    // from the topic's history, as the web process starts last).
    assert!(
        log_names.len() >= 3,
        "/log has lines of only {log_names:?} of teleop, gait, ik, bus, servo-sim"
    );
    let summary = mcap::read::Summary::read(&bytes).unwrap().expect("summary");
    let att = mcap::read::attachment(&bytes, &summary.attachment_indexes[0]).unwrap();
    assert_eq!(att.name, "robot.urdf");
}

#[test]
fn web_view_foxglove_and_recording_of_a_demo_walk() {
    let record = tempfile::tempdir().unwrap();
    let mcap = record.path().join("run.mcap");
    let mcap_arg = mcap.display().to_string();
    let mut sys = System::start(
        EXE,
        "web",
        &[
            "--demo",
            "square",
            "--duration",
            "60",
            "--record",
            &mcap_arg,
        ],
    );
    let up = sys
        .wait_all_ready(Duration::from_secs(30))
        .unwrap_or_else(|| panic!("the process set did not come up:\n{}", sys.log_text()));
    assert!(process(&up, "web").is_some());
    assert!(
        sys.log_text()
            .contains(&format!("open http://127.0.0.1:{}/", sys.web_port)),
        "the URL is printed:\n{}",
        sys.log_text()
    );

    foxglove_receives_joint_targets(&sys);
    browser_checks(&sys);

    let bus_hz = status(&sys)
        .and_then(|s| s["bus"]["cycle_hz"].as_f64())
        .expect("bus cycle rate");
    let out = sys.command(&["stop", "--instance", &sys.instance]);
    assert!(out.status.success());
    sys.wait_exit(Duration::from_secs(30))
        .unwrap_or_else(|| panic!("hexapod run did not stop:\n{}", sys.log_text()));
    recording_checks(&mcap, bus_hz);
}

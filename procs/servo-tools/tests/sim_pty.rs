//! The servo tools against the simulator on a pseudo-terminal, one simulator (own link in
//! its own temporary directory) per test, run in a thread of the test and stopped at the end.
//! Timeouts are failure bounds only; nothing asserts a duration.

use std::path::PathBuf;
use std::sync::atomic::Ordering;
use std::sync::Arc;
use std::time::Duration;

use hexapod_servo_sim::config::{ServoOverride, SimConfig};
use hexapod_servo_sim::shell::{self, ShellFlags, ShellOptions, ShellSummary};
use hexapod_servo_tools::cli::{self, LineArgs, ServoCommand};
use hexapod_servo_tools::exchange::ExchangeError;
use hexapod_servo_tools::link::{LinkError, LinkOptions, ServoLink};
use hexapod_servo_tools::ops::{self, ToolError};
use servo_fw::registers::{Baud, Register, RegisterValue};
use servo_fw::ErrorCode;

struct Sim {
    _dir: tempfile::TempDir,
    link: PathBuf,
    flags: Arc<ShellFlags>,
    thread: Option<std::thread::JoinHandle<Result<ShellSummary, shell::ShellError>>>,
}

impl Sim {
    fn start(sim: SimConfig) -> Self {
        let dir = tempfile::tempdir().unwrap();
        let link = dir.path().join("servo-bus");
        let opts = ShellOptions {
            link: link.clone(),
            baud: sim.baud,
            sim,
        };
        let flags = Arc::new(ShellFlags::default());
        let (tx, rx) = std::sync::mpsc::channel();
        let thread = {
            let flags = Arc::clone(&flags);
            std::thread::spawn(move || shell::run(&opts, &flags, |_| tx.send(()).unwrap()))
        };
        rx.recv_timeout(Duration::from_secs(30))
            .expect("simulator ready");
        Self {
            _dir: dir,
            link,
            flags,
            thread: Some(thread),
        }
    }

    fn options(&self, baud: u32) -> LinkOptions {
        LinkOptions {
            port: self.link.clone(),
            baud,
            echo: true,
            rs485: false,
            answer_margin_us: 30_000,
            retries: 2,
        }
    }

    fn open(&self, baud: u32) -> ServoLink {
        ServoLink::open(self.options(baud)).expect("open the simulated bus")
    }

    fn line(&self, baud: u32) -> LineArgs {
        LineArgs {
            port: Some(self.link.clone()),
            baud: Some(baud),
            echo: Some(rt_config::EchoMode::Echo),
            timeout_ms: Some(30.0),
            retries: 2,
            config: None,
        }
    }
}

impl Drop for Sim {
    fn drop(&mut self) {
        self.flags.stop.store(true, Ordering::Relaxed);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

fn sim(servos: usize, first_id: u8, baud: u32) -> SimConfig {
    SimConfig {
        servos,
        first_id,
        baud,
        ..SimConfig::default()
    }
}

fn run(cmd: ServoCommand) -> Result<String, cli::Failure> {
    let mut out = Vec::new();
    cli::run_online(cmd, &mut out)?;
    Ok(String::from_utf8(out).unwrap())
}

#[test]
fn scan_finds_the_servos_at_their_baud_rate() {
    let s = Sim::start(sim(3, 4, 115_200));
    let mut link = s.open(9_600);
    link.set_retries(1);
    let ids: Vec<u8> = (1..=8).collect();
    let report = ops::scan(&mut link, &ops::ALL_BAUDS, &ids, |_| {}).unwrap();
    assert!(report.errors.is_empty(), "{:?}", report.errors);
    let found: Vec<(u8, u32, u8)> = report
        .found
        .iter()
        .map(|f| (f.id, f.baud, f.protocol))
        .collect();
    assert_eq!(
        found,
        vec![(4, 115_200, 2), (5, 115_200, 2), (6, 115_200, 2)]
    );
    assert!(report
        .found
        .iter()
        .all(|f| (f.position_deg.unwrap() - 180.0).abs() < 1.0));
    drop(link);
    // The command line prints one line per servo and a summary.
    let out = run(ServoCommand::Scan(cli::ScanArgs {
        line: s.line(115_200),
        all_bauds: false,
        ids: cli::parse_ids("3-7").unwrap(),
    }))
    .unwrap();
    assert!(out.contains("3 servo(s) found, 0 error(s)"), "{out}");
    assert!(out.contains("ID 5 "), "{out}");
}

#[test]
fn registers_are_read_written_and_verified() {
    let s = Sim::start(sim(2, 1, 1_000_000));
    let info = run(ServoCommand::Info(cli::InfoArgs {
        line: s.line(1_000_000),
        id: 2,
    }))
    .unwrap();
    for want in [
        "baud               1000000 bit/s",
        "position",
        "°",
        "kp                 4 V/V",
        "protocol           2 (with sync",
        "temperature",
        "°C",
    ] {
        assert!(info.contains(want), "{want:?} not in\n{info}");
    }
    let out = run(ServoCommand::Set(cli::SetArgs {
        line: s.line(1_000_000),
        id: 2,
        register: "kp".into(),
        value: "5.5".into(),
    }))
    .unwrap();
    assert_eq!(out.trim(), "kp = 5.5 V/V");
    let out = run(ServoCommand::Get(cli::GetArgs {
        line: s.line(1_000_000),
        id: 2,
        register: "7".into(),
    }))
    .unwrap();
    assert_eq!(out.trim(), "5.5 V/V");
    // Out of range and read-only: refused before anything is sent.
    let e = run(ServoCommand::Set(cli::SetArgs {
        line: s.line(1_000_000),
        id: 2,
        register: "target".into(),
        value: "10deg".into(),
    }))
    .unwrap_err();
    assert!(
        matches!(e, cli::Failure::Usage(ref m) if m.contains("6062..=42434")),
        "{e}"
    );
    let e = run(ServoCommand::Set(cli::SetArgs {
        line: s.line(1_000_000),
        id: 2,
        register: "position".into(),
        value: "100".into(),
    }))
    .unwrap_err();
    assert!(e.to_string().contains("read-only"), "{e}");
    // No servo 9: a clear "no answer".
    let e = run(ServoCommand::Get(cli::GetArgs {
        line: s.line(1_000_000),
        id: 9,
        register: "id".into(),
    }))
    .unwrap_err();
    assert!(e.to_string().contains("no answer from servo 9"), "{e}");
}

#[test]
fn an_old_servo_answers_the_extension_registers_with_invalid_request() {
    let s = Sim::start(SimConfig {
        overrides: vec![ServoOverride {
            index: 0,
            protocol: Some(1),
            ..ServoOverride::default()
        }],
        ..sim(1, 1, 1_000_000)
    });
    let mut link = s.open(1_000_000);
    let e = ops::read(&mut link, 1, Register::Temperature).unwrap_err();
    assert!(matches!(
        e,
        ToolError::Servo {
            code: ErrorCode::InvalidRequest,
            ..
        }
    ));
    assert!(e.to_string().contains("invalid request"), "{e}");
    // monitor still works: temperature NaN.
    let sample = ops::sample(&mut link, 1).unwrap();
    assert!(sample.temperature_c.is_nan());
    assert!((sample.position_deg - 180.0).abs() < 1.0);
}

#[test]
fn set_id_and_set_baud_are_stored_and_verified() {
    let s = Sim::start(sim(2, 1, 1_000_000));
    let mut link = s.open(1_000_000);
    // ID 2 is taken.
    let e = ops::set_id(&mut link, 1, 2).unwrap_err();
    assert!(e.to_string().contains("ID 2 is taken"), "{e}");
    ops::set_id(&mut link, 1, 10).unwrap();
    assert_eq!(
        ops::read(&mut link, 10, Register::Id).unwrap().value,
        RegisterValue::Id(10)
    );
    assert!(matches!(
        ops::read(&mut link, 1, Register::Id),
        Err(ToolError::Exchange(ExchangeError::NoAnswer { id: 1 }))
    ));
    ops::set_baud(&mut link, 10, Baud::B115200).unwrap();
    assert_eq!(link.baud(), 115_200);
    assert_eq!(
        ops::read(&mut link, 10, Register::BaudRate).unwrap().value,
        RegisterValue::BaudRate(Baud::B115200)
    );
    // Servo 2 stayed at 1 Mbaud.
    link.set_baud(1_000_000).unwrap();
    ops::read(&mut link, 2, Register::Id).unwrap();
}

#[test]
fn move_reaches_the_target_and_monitor_prints_csv() {
    let s = Sim::start(sim(1, 3, 1_000_000));
    let out = run(ServoCommand::Move(cli::MoveArgs {
        line: s.line(1_000_000),
        id: 3,
        deg: 200.0,
        profile: Some(servo_fw::ProfileKind::Cubic),
        wait_s: 1.5,
    }))
    .unwrap();
    assert!(out.starts_with("servo 3 at "), "{out}");
    let mut link = s.open(1_000_000);
    let sample = ops::sample(&mut link, 3).unwrap();
    assert!(
        (sample.position_deg - 200.0).abs() < 3.0,
        "{} (the thesis gains stop a few degrees short)",
        sample.position_deg
    );
    assert_eq!(
        ops::read(&mut link, 3, Register::Profile).unwrap().value,
        RegisterValue::Profile(servo_fw::ProfileKind::Cubic)
    );
    drop(link);
    let out = run(ServoCommand::Monitor(cli::MonitorArgs {
        line: s.line(1_000_000),
        ids: vec![3],
        csv: true,
        period_ms: 20.0,
        count: Some(3),
    }))
    .unwrap();
    let lines: Vec<&str> = out.lines().collect();
    assert_eq!(
        lines[0],
        "t_s,id,position_deg,target_deg,error_deg,current_a,temperature_c,tripped"
    );
    assert_eq!(lines.len(), 4, "{out}");
    for l in &lines[1..] {
        let v: Vec<f64> = l.split(',').map(|x| x.parse().unwrap()).collect();
        assert_eq!(v.len(), 8);
        assert_eq!(v[1], 3.0);
        assert!((v[3] - 200.0).abs() < 0.01, "target {l}");
        assert!(v[6].is_finite() && v[6] > 0.0, "temperature {l}");
    }
}

#[test]
fn a_held_port_is_refused() {
    let s = Sim::start(sim(1, 1, 1_000_000));
    let _holder = hexapod_bus::port::SerialLine::open(&s.link, 1_000_000).unwrap();
    let e = ServoLink::open(s.options(1_000_000)).unwrap_err();
    assert!(
        matches!(
            e,
            LinkError::Port {
                error: hexapod_bus::port::PortError::InUse,
                ..
            }
        ),
        "{e}"
    );
    assert!(e.to_string().contains("in use"), "{e}");
}

#[test]
fn assign_ids_sets_up_a_factory_servo() {
    // One new servo: factory ID 1 at 9600 bit/s.
    let s = Sim::start(sim(1, 1, 9_600));
    let mut link = s.open(1_000_000);
    link.set_retries(1);
    let ids: Vec<u8> = (0..=3).collect();
    let found = ops::assign_one(&mut link, 7, Baud::B1M, &ops::ALL_BAUDS, &ids).unwrap();
    assert_eq!((found.id, found.baud), (1, 9_600));
    assert_eq!(link.baud(), 1_000_000);
    assert_eq!(
        ops::read(&mut link, 7, Register::BaudRate).unwrap().value,
        RegisterValue::BaudRate(Baud::B1M)
    );
    drop(link);
    // Through the command line: the joint in bus order 7 (leg 2 joint 2) gets ID 7, and a
    // second run finds it already set up.
    let out = run(ServoCommand::AssignIds(cli::AssignArgs {
        line: s.line(1_000_000),
        from: 7,
        count: Some(1),
        search_ids: cli::parse_ids("0-8").unwrap(),
        yes: true,
    }))
    .unwrap();
    assert!(out.contains("leg 2 joint 2"), "{out}");
    assert!(
        out.contains("found ID 7 at 1000000 bit/s -> ID 7 at 1000000"),
        "{out}"
    );
}

#[test]
fn assign_ids_refuses_two_servos() {
    let s = Sim::start(sim(2, 1, 1_000_000));
    let mut link = s.open(1_000_000);
    let ids: Vec<u8> = (0..=3).collect();
    let e = ops::assign_one(&mut link, 7, Baud::B1M, &[1_000_000], &ids).unwrap_err();
    assert!(e.to_string().contains("2 servos answer"), "{e}");
}

/// Issue 12, deliver 2: simulated servos with seeded calibration errors of up to ±3°;
/// after the seven-point procedure (the simulator's potentiometer model standing in for the
/// protractor) every servo reports its true angle within 0.2° at angles between the
/// references, and the calibration is in its EEPROM (register 22 reads 0, points read back).
#[test]
fn calibration_brings_every_servo_within_0_2_degrees() {
    let cfg = SimConfig {
        calibration_error_deg: 3.0,
        ..sim(2, 1, 1_000_000)
    };
    let s = Sim::start(cfg.clone());
    let mut link = s.open(1_000_000);
    for index in 0..cfg.servos {
        let id = cfg.first_id + index as u8;
        let pot = hexapod_servo_sim::bus::potentiometer_of(&cfg, index);
        let mut truth =
            |st: &hexapod_servo_tools::calibrate::Standing| Ok(pot.angle_of_adc(f64::from(st.adc)));
        let report = hexapod_servo_tools::calibrate::calibrate(
            &mut link,
            id,
            &mut truth,
            &hexapod_servo_tools::calibrate::VERIFY_DEG,
            Duration::from_millis(200),
        )
        .unwrap();
        let (before, after) = (report.max_error_before_deg(), report.max_error_after_deg());
        eprintln!("servo {id}: largest error {before:.3}° before, {after:.3}° after");
        assert!(
            before > 0.5,
            "servo {id}: the simulator had no error to correct"
        );
        assert!(after <= 0.2, "servo {id}: {after:.3}° after calibration");
        assert_eq!(report.verified.len(), 6);
        assert_eq!(
            ops::read(&mut link, id, Register::Cal0).unwrap().value,
            RegisterValue::Calibration {
                point: 0,
                adc: report.stored_adc[0]
            }
        );
    }
}

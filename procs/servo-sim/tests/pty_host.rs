//! A host talks to the real-time simulator through the pty with the `serialport` crate, as the
//! bus scheduler will: it writes a present-position read with the servo-fw codec and gets its
//! own echo followed by a valid response.
//!
//! The simulator runs in a thread of this test process with a unique link under a temporary
//! directory; the timeouts below are failure bounds only, nothing asserts a duration.

use std::io::{Read, Write};
use std::sync::Arc;
use std::time::Duration;

use hexapod_servo_sim::config::SimConfig;
use hexapod_servo_sim::shell::{self, ShellFlags, ShellOptions};
use servo_fw::protocol::{Payload, Request, Response, SyncRead, SyncWriter, MAX_FRAME_LEN};
use servo_fw::registers::{counts_to_rad, Register};
use servo_fw::ErrorCode;

fn emit(req: Request) -> Vec<u8> {
    let mut buf = [0u8; servo_fw::protocol::MAX_FRAME_LEN];
    let n = req.emit(&mut buf).unwrap();
    buf[..n].to_vec()
}

/// Reads exactly `n` bytes (the port's own timeout bounds each read).
fn read_n(port: &mut serialport::TTYPort, n: usize) -> Vec<u8> {
    let mut out = vec![0u8; n];
    port.read_exact(&mut out).expect("bytes from the simulator");
    out
}

#[test]
fn a_serialport_host_reads_a_position_through_the_pty() {
    let dir = tempfile::tempdir().unwrap();
    let link = dir.path().join("servo-bus");
    let opts = ShellOptions {
        link: link.clone(),
        baud: 1_000_000,
        sim: SimConfig {
            servos: 30,
            ..SimConfig::default()
        },
    };
    let sim = shell::spawn(&opts).expect("simulator ready");
    assert_eq!(std::fs::read_link(&link).unwrap(), sim.slave_path());

    let mut port = serialport::new(link.to_string_lossy(), 1_000_000)
        .timeout(Duration::from_secs(10))
        .open_native()
        .expect("open the simulated bus");

    // Servo 7: read its present position.
    let req = emit(Request::read(7, Register::PresentPosition as u8, 2));
    port.write_all(&req).unwrap();
    assert_eq!(read_n(&mut port, req.len()), req, "1-wire echo");
    let resp = read_n(&mut port, 11);
    let r = Response::parse_bytes(&resp).expect("a valid response");
    assert_eq!((r.id, r.error), (7, ErrorCode::None));
    let counts = u16::from_le_bytes([r.data.as_slice()[0], r.data.as_slice()[1]]);
    let deg = counts_to_rad(counts).to_degrees();
    assert!(
        (deg - 180.0).abs() < 0.5,
        "servo at rest at 180°, read {deg}°"
    );

    // A write in response mode 0 is echoed and not answered; then a read of what was written.
    let w = emit(Request::write(
        12,
        Register::Profile as u8,
        Payload::from_u8(2),
    ));
    port.write_all(&w).unwrap();
    assert_eq!(read_n(&mut port, w.len()), w);
    std::thread::sleep(Duration::from_millis(3)); // beyond servo 12's 2 ms busy time
    let rq = emit(Request::read(12, Register::Profile as u8, 1));
    port.write_all(&rq).unwrap();
    assert_eq!(read_n(&mut port, rq.len()), rq);
    let resp = read_n(&mut port, 10);
    let r = Response::parse_bytes(&resp).unwrap();
    assert_eq!((r.id, r.data.as_slice()), (12, &[2u8][..]));

    drop(port);
    let summary = sim.stop().expect("simulator ran");
    assert!(
        std::fs::symlink_metadata(&link).is_err(),
        "link removed on exit"
    );
    let s7 = &summary.reports[6];
    assert_eq!(
        (s7.id, s7.counters.frames_for_me, s7.counters.responses),
        (7, 1, 1)
    );
    let s12 = &summary.reports[11];
    assert_eq!((s12.counters.frames_for_me, s12.counters.responses), (2, 1));
    assert_eq!(
        summary.bus.host_bytes as usize,
        req.len() + w.len() + rq.len()
    );
    assert_eq!(summary.bus.collisions, 0);
    // Control loops ran in real time all along (468 per second of runtime per servo).
    let steps = s7.counters.control_steps;
    let expected = summary.elapsed_us / 2_140;
    assert!(
        steps + 2 >= expected && steps <= expected + 1,
        "{steps} vs {expected}"
    );
}

/// Sync write of 30 targets and sync read of 30 positions through the pty: the echo, then
/// the 30 responses in list order, each valid; nothing collides on the simulated wire.
#[test]
fn a_sync_read_of_30_servos_through_the_pty() {
    let dir = tempfile::tempdir().unwrap();
    let link = dir.path().join("servo-bus");
    let opts = ShellOptions {
        link: link.clone(),
        baud: 1_000_000,
        sim: SimConfig::default(),
    };
    let sim = shell::spawn(&opts).expect("simulator ready");
    let mut port = serialport::new(link.to_string_lossy(), 1_000_000)
        .timeout(Duration::from_secs(10))
        .open_native()
        .expect("open the simulated bus");

    let mut buf = [0u8; MAX_FRAME_LEN];
    let mut w = SyncWriter::new(&mut buf, Register::TargetPosition as u8).unwrap();
    for id in 1..=30u8 {
        w.push(id, &(20_000 + u16::from(id)).to_le_bytes()).unwrap();
    }
    let n = w.finish().unwrap();
    let sync_write = buf[..n].to_vec();
    port.write_all(&sync_write).unwrap();
    assert_eq!(read_n(&mut port, n), sync_write, "1-wire echo");

    let ids: Vec<u8> = (1..=30).rev().collect();
    let n = SyncRead::new(Register::TargetPosition as u8, &ids)
        .unwrap()
        .emit(&mut buf)
        .unwrap();
    let sync_read = buf[..n].to_vec();
    port.write_all(&sync_read).unwrap();
    assert_eq!(read_n(&mut port, n), sync_read, "1-wire echo");
    for &id in &ids {
        let r = Response::parse_bytes(&read_n(&mut port, 11)).expect("a valid response");
        assert_eq!((r.id, r.error), (id, ErrorCode::None));
        assert_eq!(r.data.as_slice(), &(20_000 + u16::from(id)).to_le_bytes());
    }

    drop(port);
    let summary = sim.stop().expect("simulator ran");
    assert_eq!(summary.bus.collisions, 0);
    assert!(summary
        .reports
        .iter()
        .all(|r| r.counters.sync_writes == 1 && r.counters.sync_reads == 1));
}

#[test]
fn the_link_is_replaced_if_stale_and_the_sim_stops_on_request() {
    let dir = tempfile::tempdir().unwrap();
    let link = dir.path().join("bus");
    std::os::unix::fs::symlink("/dev/pts/does-not-exist", &link).unwrap();
    let opts = ShellOptions {
        link: link.clone(),
        baud: 1_000_000,
        sim: SimConfig {
            servos: 2,
            ..SimConfig::default()
        },
    };
    let flags = Arc::new(ShellFlags::default());
    let (tx, rx) = std::sync::mpsc::channel();
    let sim = {
        let flags = Arc::clone(&flags);
        std::thread::spawn(move || {
            shell::run(&opts, &flags, |p| {
                tx.send(p.slave_path().to_owned()).unwrap()
            })
        })
    };
    let slave = rx.recv_timeout(Duration::from_secs(30)).unwrap();
    assert_eq!(std::fs::read_link(&link).unwrap(), slave);
    flags.dump.store(true, std::sync::atomic::Ordering::Relaxed);
    flags.stop.store(true, std::sync::atomic::Ordering::Relaxed);
    let summary = sim.join().unwrap().unwrap();
    assert_eq!(summary.reports.len(), 2);
    assert!(std::fs::symlink_metadata(&link).is_err());
}

//! servo-fw hot paths: what the firmware does per byte, per frame and per control cycle, and
//! what the host bus scheduler does per frame.
//!
//! On the servo (Cortex-M0+, 48 MHz, no FPU) these run far slower than here; the numbers are
//! for comparing changes and for the host side, where the codec runs in the bus thread.

use criterion::{criterion_main, Criterion};
use servo_fw::protocol::{Direction, Payload, Receiver, Request, MAX_FRAME_LEN};
use servo_fw::{Calibration, CalibrationPoint, Pid, PidGains};
use std::hint::black_box;

fn codec(c: &mut Criterion) {
    let mut g = c.benchmark_group("codec");
    let target = Request::write(5, 4, Payload::from_u16(24248));
    g.bench_function("emit_target_write_with_crc", |b| {
        let mut buf = [0u8; MAX_FRAME_LEN];
        b.iter(|| black_box(black_box(&target).emit(&mut buf)))
    });
    let mut frame = [0u8; MAX_FRAME_LEN];
    let n = target.emit(&mut frame).unwrap_or(0);
    g.bench_function("parse_target_write_with_crc", |b| {
        b.iter(|| black_box(Request::parse_bytes(black_box(&frame[..n]))))
    });
    // 30 target writes (one bus cycle) with a garbage byte between some of them.
    let mut stream = Vec::new();
    for id in 0..30u8 {
        let mut f = [0u8; MAX_FRAME_LEN];
        let len = Request::write(id, 4, Payload::from_u16(20_000 + u16::from(id)))
            .emit(&mut f)
            .unwrap_or(0);
        stream.extend_from_slice(&f[..len]);
        if id % 5 == 0 {
            stream.push(0x55);
        }
    }
    g.bench_function("receiver_30_target_writes", |b| {
        b.iter(|| {
            let mut rx = Receiver::new(Direction::Requests);
            let mut frames = 0u32;
            for &byte in black_box(&stream) {
                frames += u32::from(rx.push(byte).is_some());
            }
            black_box(frames)
        })
    });
    g.finish();
}

fn control(c: &mut Criterion) {
    let mut g = c.benchmark_group("control");
    let x = [0.75, 1.5, 2.4, 3.1, 3.95, 4.8, 5.55];
    let points: [CalibrationPoint; 7] = core::array::from_fn(|j| CalibrationPoint {
        angle_rad: x[j],
        adc: 2048.0 + 720.0 * (x[j] - core::f64::consts::PI) + 25.0 * (2.0 * x[j]).sin(),
    });
    g.bench_function("spline_solve_7_points", |b| {
        b.iter(|| black_box(Calibration::new(black_box(points))))
    });
    let cal = Calibration::new(points).unwrap_or_else(|_| Calibration::nominal());
    g.bench_function("spline_eval_angle_to_adc", |b| {
        let mut p = 0.8;
        b.iter(|| {
            p = if p > 5.5 { 0.8 } else { p + 0.013 };
            black_box(cal.angle_to_adc(black_box(p)))
        })
    });
    g.bench_function("spline_inverse_adc_to_angle", |b| {
        let mut a = 300.0;
        b.iter(|| {
            a = if a > 3800.0 { 300.0 } else { a + 7.0 };
            black_box(cal.adc_to_angle(black_box(a)))
        })
    });
    g.bench_function("pid_step", |b| {
        let mut pid = Pid::new(PidGains::THESIS, 0.00214, 6.0);
        let mut e = 0.0f32;
        b.iter(|| {
            e = if e > 1.0 { -1.0 } else { e + 0.001 };
            black_box(pid.step(black_box(e)))
        })
    });
    g.finish();
}

/// The group; `criterion_group!` generates an undocumented `pub fn`, hence the allow.
#[allow(missing_docs)]
mod group {
    use super::{codec, control};
    use criterion::{criterion_group, Criterion};
    use std::time::Duration;

    criterion_group! {
        name = benches;
        config = Criterion::default()
            .warm_up_time(Duration::from_millis(500))
            .measurement_time(Duration::from_secs(2));
        targets = codec, control
    }
}

criterion_main!(group::benches);

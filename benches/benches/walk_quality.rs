//! How well the simulated robot walks (issue 21): `hexapod sim walk` for tripod, ripple and
//! wave at 25, 50 and 100 % of each gait's top speed, straight, sideways and turning, on flat
//! ground with the built-in configuration; then the two checks that it is physics and not a
//! replay of the plan (friction 0.05: the feet slip; three times the body mass: the femur and
//! tibia currents rise) and the stand-up from lying.
//!
//! Virtual time, deterministic: the figures do not depend on the machine. The real-time
//! factor and the CPU time per simulated millisecond do (this thread's CPU time, the whole
//! pipeline: gait, IK, bus scheduler, 30 firmware instances and the rigid body).
//!
//! Goals (issue 21, flat ground, every gait at every speed up to its top speed): true velocity
//! within 5 % of the commanded one, heading drift ≤ 2°/m, body roll and pitch RMS ≤ 1° and
//! max ≤ 3°, slip in stance ≤ 2 mm per step, no protection trip, no fall; standing every servo
//! ≤ 1.5 A. A row's last column says which goals it misses.
//!
//! `cargo bench -p hexapod-benches --bench walk_quality` (about a minute; `WALK_SECONDS`
//! changes the walk's length, default 6 s).

use hexapod_gait::GaitNode;
use hexapod_replay::walk::{walk, WalkReport, WalkSpec};
use rt_config::Config;
use shm_types::Gait;

fn seconds() -> f64 {
    std::env::var("WALK_SECONDS")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(6.0)
}

fn misses(r: &WalkReport, moving: bool) -> String {
    let mut m = Vec::new();
    if moving && r.speed_error_pct > 5.0 {
        m.push("speed");
    }
    if r.heading_drift_deg_per_m > 2.0 {
        m.push("drift");
    }
    if r.roll_deg.rms > 1.0 || r.pitch_deg.rms > 1.0 {
        m.push("tilt rms");
    }
    if r.roll_deg.max_abs > 3.0 || r.pitch_deg.max_abs > 3.0 {
        m.push("tilt max");
    }
    if r.slip_per_step_mm[1] > 2.0 {
        m.push("slip");
    }
    if r.peak_current_max_a > 2.5 {
        m.push("peak current");
    }
    if r.protection_trips > 0 {
        m.push("trip");
    }
    if r.fell {
        m.push("FELL");
    }
    if r.divergence.is_some() {
        m.push("DIVERGED");
    }
    if m.is_empty() {
        "all met".into()
    } else {
        m.join(", ")
    }
}

fn row(name: &str, r: &WalkReport, moving: bool) {
    println!(
        "| {name} | {:+.4} {:+.4} {:+.3} | {:+.4} {:+.4} {:+.3} | {:.1} | {:.2} | {:.4} | {:.2} / {:.2} | {:.2} / {:.2} | {:.2} / {:.2} | {:.2} | {} | {:.1} | {:.0} | {} |",
        r.commanded[0],
        r.commanded[1],
        r.commanded[2],
        r.true_velocity[0],
        r.true_velocity[1],
        r.true_velocity[2],
        r.speed_error_pct,
        r.heading_drift_deg_per_m,
        r.height_m.mean,
        r.roll_deg.rms,
        r.roll_deg.max_abs,
        r.pitch_deg.rms,
        r.pitch_deg.max_abs,
        r.slip_per_step_mm[0],
        r.slip_per_step_mm[1],
        r.peak_current_max_a,
        r.protection_trips,
        r.real_time_factor,
        r.cpu_us_per_sim_ms,
        misses(r, moving)
    );
}

fn header() {
    println!(
        "| case | commanded vx vy (m/s) yaw (rad/s) | true vx vy yaw | speed err % | drift °/m | height m | roll RMS / max ° | pitch RMS / max ° | slip mean / max mm | peak A | trips | × real time | CPU µs / sim ms | goals |"
    );
    println!("|---|---|---|---|---|---|---|---|---|---|---|---|---|---|");
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(|a, b| a.total_cmp(b));
    v.get(v.len() / 2).copied().unwrap_or(0.0)
}

fn main() {
    let cfg = Config::default();
    let node = GaitNode::new(&cfg).expect("the built-in gait configuration is valid");
    let secs = seconds();
    println!("walk_quality: {secs} s walks after 1.5 s of settling, built-in configuration");
    println!();
    header();
    let mut rtf = Vec::new();
    let mut cpu = Vec::new();
    let mut met = 0;
    let mut total = 0;
    for gait in [Gait::Tripod, Gait::Ripple, Gait::Wave] {
        let v_top = node.planner().max_speed(gait);
        let w_top = node.planner().max_yaw_rate(gait);
        for pct in [25.0, 50.0, 100.0] {
            let k = pct / 100.0;
            for (dir, vx, vy, w) in [
                ("straight", k * v_top, 0.0, 0.0),
                ("sideways", 0.0, k * v_top, 0.0),
                ("turning", 0.0, 0.0, k * w_top),
            ] {
                let spec = WalkSpec {
                    gait,
                    vx,
                    vy,
                    yaw_rate: w,
                    seconds: secs,
                    ..WalkSpec::default()
                };
                match walk(&cfg, &spec, |_, _| {}) {
                    Ok(r) => {
                        row(
                            &format!("{} {pct:.0} % {dir}", gait.name()),
                            &r,
                            dir != "turning",
                        );
                        rtf.push(r.real_time_factor);
                        cpu.push(r.cpu_us_per_sim_ms);
                        total += 1;
                        if misses(&r, dir != "turning") == "all met" {
                            met += 1;
                        }
                    }
                    Err(e) => println!("| {} {pct:.0} % {dir} | error: {e} |", gait.name()),
                }
            }
        }
    }
    println!();
    println!(
        "{met} of {total} cases meet every goal; real-time factor median {:.1}x, CPU per simulated ms median {:.0} µs",
        median(rtf),
        median(cpu)
    );

    // Physics, not a replay of the plan.
    println!();
    println!("Physics checks (tripod, 50 % of top speed, straight):");
    println!();
    header();
    let v = 0.5 * node.planner().max_speed(Gait::Tripod);
    let base_spec = WalkSpec {
        vx: v,
        seconds: secs,
        ..WalkSpec::default()
    };
    let base = walk(&cfg, &base_spec, |_, _| {});
    if let Ok(r) = &base {
        row("built-in", r, true);
    }
    let mut slippery = cfg.clone();
    slippery.sim.ground.friction = 0.05;
    if let Ok(r) = walk(&slippery, &base_spec, |_, _| {}) {
        row("friction 0.05", &r, true);
    }
    let mut heavy = cfg.clone();
    heavy.sim.body.mass_kg *= 3.0;
    let heavy_r = walk(&heavy, &base_spec, |_, _| {});
    if let Ok(r) = &heavy_r {
        row("3 × body mass", r, true);
    }
    if let (Ok(a), Ok(b)) = (&base, &heavy_r) {
        for (j, name) in [(2, "femur (joint 3)"), (3, "tibia (joint 4)")] {
            let pa: f64 = a.peak_current_a.iter().map(|l| l[j]).sum::<f64>() / 6.0;
            let pb: f64 = b.peak_current_a.iter().map(|l| l[j]).sum::<f64>() / 6.0;
            let ra: f64 = a.rms_current_a.iter().map(|l| l[j]).sum::<f64>() / 6.0;
            let rb: f64 = b.rms_current_a.iter().map(|l| l[j]).sum::<f64>() / 6.0;
            println!(
                "{name}: mean peak current {pa:.2} A -> {pb:.2} A with 3 × body mass ({:+.0} %), \
                 RMS current {ra:.3} A -> {rb:.3} A ({:+.0} %)",
                100.0 * (pb / pa - 1.0),
                100.0 * (rb / ra - 1.0)
            );
        }
    }
    // Standing still, the currents are the load alone (walking, the swings' own
    // accelerations of the legs, which the body's mass does not change, are most of them).
    let still = WalkSpec {
        vx: 0.0,
        seconds: 2.0,
        ..WalkSpec::default()
    };
    if let (Ok(a), Ok(b)) = (
        walk(&cfg, &still, |_, _| {}),
        walk(&heavy, &still, |_, _| {}),
    ) {
        for (j, name) in [(2, "femur (joint 3)"), (3, "tibia (joint 4)")] {
            let ra: f64 = a.rms_current_a.iter().map(|l| l[j]).sum::<f64>() / 6.0;
            let rb: f64 = b.rms_current_a.iter().map(|l| l[j]).sum::<f64>() / 6.0;
            println!(
                "{name} standing: mean RMS current {ra:.3} A -> {rb:.3} A with 3 × body mass ({:+.0} %)",
                100.0 * (rb / ra - 1.0)
            );
        }
    }
    let lying = WalkSpec {
        vx: 0.0,
        seconds: 2.0,
        lying: true,
        ..WalkSpec::default()
    };
    if let Ok(r) = walk(&cfg, &lying, |_, _| {}) {
        println!(
            "stand-up from lying: height {:.4} m after {:.1} s (standing height {:.3}), peak current {:.2} A during it, protection trips {}, fell {}",
            r.start_height_m,
            hexapod_replay::walk::SETTLE_LYING_US as f64 * 1e-6,
            cfg.robot.standing_height_m,
            r.settle_peak_current_a,
            r.protection_trips,
            r.fell
        );
    }
}

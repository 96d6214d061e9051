//! The body on the ground with ideal position-controlled joints (a stiff PD per joint): the
//! mechanics alone, before any servo model.

use hexapod_physics::{standing_angles, JointDrive, Model, Robot, ServoMechanics, Start, JOINTS};

fn mech() -> ServoMechanics {
    ServoMechanics {
        inertia_kg_m2: 5.7e-3,
        stop_min_deg: 10.0,
        stop_max_deg: 350.0,
    }
}

fn pd(robot: &Robot, target: &[f64; JOINTS]) -> [JointDrive; JOINTS] {
    let (kp, kd) = (20.0, 0.5);
    core::array::from_fn(|i| JointDrive {
        torque_nm: kp * (target[i] - robot.joint_angles()[i]) + kd * 0.0,
        damping_nm_s_per_rad: kd,
    })
}

#[test]
fn a_held_robot_released_stands_on_six_feet() {
    let c = rt_config::Config::default();
    let model = Model::new(&c.robot, &c.sim, &mech()).unwrap();
    let mass = model.total_mass_kg();
    let angles = standing_angles(&c.robot).unwrap();
    let target: [f64; JOINTS] = core::array::from_fn(|i| angles[i / 5][i % 5]);
    let mut robot = Robot::new(
        model,
        &angles,
        Start::Held {
            height_m: c.robot.standing_height_m,
        },
    );
    for _ in 0..100 {
        let d = pd(&robot, &target);
        robot.step(&d);
    }
    robot.release();
    let t0 = std::time::Instant::now();
    for _ in 0..2000 {
        let d = pd(&robot, &target);
        robot.step(&d);
    }
    let per_step = t0.elapsed().as_secs_f64() / 2000.0;
    let truth = robot.truth();
    assert!(truth.divergence.is_none(), "{:?}", truth.divergence);
    let fz: f64 = truth.feet.iter().map(|f| f.force_n.z).sum();
    let z = truth.body.translation.vector.z;
    eprintln!(
        "step {:.1} us, height {z:.4} m, sum fz {fz:.2} N (weight {:.2} N), feet {:?}",
        per_step * 1e6,
        mass * 9.81,
        truth
            .feet
            .iter()
            .map(|f| (f.contact, f.force_n.z))
            .collect::<Vec<_>>()
    );
    assert!(truth.feet.iter().all(|f| f.contact));
    assert!((fz - mass * 9.81).abs() < 0.05 * mass * 9.81, "{fz}");
    assert!((z - c.robot.standing_height_m).abs() < 0.01, "{z}");
    let (roll, pitch, _) = truth.roll_pitch_yaw();
    assert!(roll.abs() < 0.02 && pitch.abs() < 0.02);
}

#[test]
fn a_lying_robot_with_limp_legs_rests_on_its_belly() {
    let c = rt_config::Config::default();
    let model = Model::new(&c.robot, &c.sim, &mech()).unwrap();
    let mut robot = Robot::new(model, &[[0.0; 5]; 6], Start::Lying);
    let limp = [JointDrive::default(); JOINTS];
    for _ in 0..2000 {
        robot.step(&limp);
    }
    let truth = robot.truth();
    assert!(truth.divergence.is_none(), "{:?}", truth.divergence);
    eprintln!(
        "lying: z {:.4}, body contact {}, feet {:?}",
        truth.body.translation.vector.z,
        truth.body_contact,
        truth
            .feet
            .iter()
            .map(|f| (f.contact, f.position.z))
            .collect::<Vec<_>>()
    );
    assert!(truth.body_contact);
}

#[test]
fn the_same_drives_give_the_same_motion_bit_for_bit() {
    let c = rt_config::Config::default();
    let run = || {
        let model = Model::new(&c.robot, &c.sim, &mech()).unwrap();
        let mut robot = Robot::new(model, &[[0.3, -0.2, 0.1, -0.5, 0.2]; 6], Start::Lying);
        for k in 0..300 {
            let d: [JointDrive; JOINTS] = core::array::from_fn(|i| JointDrive {
                torque_nm: 0.2 * ((k + i) as f64 * 0.05).sin(),
                damping_nm_s_per_rad: 0.2,
            });
            robot.step(&d);
        }
        (*robot.joint_angles(), robot.truth().body)
    };
    let (a, pa) = run();
    let (b, pb) = run();
    assert_eq!(a.map(f64::to_bits), b.map(f64::to_bits));
    assert_eq!(pa, pb);
}

#[test]
fn a_diverging_simulation_stops_there_and_hands_out_no_nan() {
    let c = rt_config::Config::default();
    let model = Model::new(&c.robot, &c.sim, &mech()).unwrap();
    let mut robot = Robot::new(model, &[[0.0; 5]; 6], Start::Lying);
    // A torque no servo can make: the body is flung away within a few steps.
    let crazy = [JointDrive {
        torque_nm: 1e7,
        damping_nm_s_per_rad: 0.0,
    }; JOINTS];
    for _ in 0..200 {
        robot.step(&crazy);
    }
    let d = robot.divergence().expect("the simulation notices");
    eprintln!("{d}");
    let before = *robot.joint_angles();
    assert!(before
        .iter()
        .chain(robot.joint_speeds())
        .all(|x| x.is_finite()));
    // Frozen: nothing moves any more, whatever the drives.
    robot.step(&[JointDrive::default(); JOINTS]);
    assert_eq!(before, *robot.joint_angles());
    // NaN drives are treated as none.
    let model = Model::new(&c.robot, &c.sim, &mech()).unwrap();
    let mut robot = Robot::new(model, &[[0.0; 5]; 6], Start::Lying);
    robot.step(
        &[JointDrive {
            torque_nm: f64::NAN,
            damping_nm_s_per_rad: f64::INFINITY,
        }; JOINTS],
    );
    assert!(robot.divergence().is_none());
    assert!(robot.joint_angles().iter().all(|x| x.is_finite()));
}

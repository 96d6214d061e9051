//! The simulation's ground truth is for observers only: no controller process (gait, ik, bus,
//! teleop) may read it, since a controller that needed it would not work on the robot
//! (issue 21). Their sources name neither the `SimTruth` type nor its topic or service.

use std::path::{Path, PathBuf};

fn rust_files(dir: &Path, out: &mut Vec<PathBuf>) {
    let Ok(entries) = std::fs::read_dir(dir) else {
        return;
    };
    for e in entries.flatten() {
        let p = e.path();
        if p.is_dir() {
            rust_files(&p, out);
        } else if p.extension().is_some_and(|x| x == "rs") {
            out.push(p);
        }
    }
}

#[test]
fn no_controller_process_reads_the_simulation_truth() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
    let mut checked = 0;
    for crate_dir in ["procs/gait", "procs/ik", "procs/bus", "procs/teleop"] {
        let mut files = Vec::new();
        rust_files(&root.join(crate_dir).join("src"), &mut files);
        assert!(!files.is_empty(), "{crate_dir} has sources");
        for f in files {
            let text = std::fs::read_to_string(&f).unwrap();
            for needle in [
                "SimTruth",
                "Topic::SimTruth",
                "SIM_TRUTH",
                "sim/truth",
                "hexapod_physics",
            ] {
                assert!(
                    !text.contains(needle),
                    "{} names `{needle}`: a controller must not read the simulation's truth",
                    f.display()
                );
            }
            checked += 1;
        }
        // Nor may the controller depend on the physics or the simulator (a test of the bus
        // may drive it against the simulator: dev-dependencies are not the process).
        let text = std::fs::read_to_string(root.join(crate_dir).join("Cargo.toml")).unwrap();
        let manifest = text.split("[dev-dependencies]").next().unwrap_or_default();
        assert!(
            !manifest.contains("hexapod-physics"),
            "{crate_dir} depends on the physics"
        );
        assert!(
            !manifest.contains("hexapod-servo-sim"),
            "{crate_dir} depends on the simulator"
        );
    }
    assert!(checked > 20);
}

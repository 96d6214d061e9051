//! Replays of the recorded bus traces under `tests/traces/` (ARCHITECTURE.md sections 7-8,
//! issue "Recorded bus traces replayed in tests"):
//!
//! 1. **rules**: every recorded trace passes the checker of `hexapod trace check`, and the
//!    hand-broken copies in `traces/broken/` are caught with the right diagnosis;
//! 2. **firmware**: the host frames of each trace, fed to fresh simulated servos (the real
//!    servo-fw) at their recorded times, bring back the recorded responses byte for byte;
//! 3. **pipeline**: each teleop input log, run through gait, IK, the bus scheduler and the
//!    servos in virtual time, produces its recorded trace byte for byte. A change that alters
//!    the bus output fails here until the trace is re-recorded on purpose (see
//!    `tests/traces/README.md`).

use std::path::{Path, PathBuf};
use std::process::Command;

use hexapod_bus::rules::Rules;
use hexapod_bus::trace::{self, Dir, Summary, Trace, Violation};
use hexapod_replay::cli::record_input;
use hexapod_replay::diff::first_mismatch;
use hexapod_replay::firmware::{recorded_servo_frames, servo_frames};
use hexapod_replay::line::faults_of;
use hexapod_replay::log::TeleopLog;
use hexapod_replay::pipeline::sim_config;
use hexapod_teleop::protocol::Limits;
use rt_config::Config;

/// The recorded scenarios: `traces/<name>.log` (input) and `traces/<name>.trace` (recording).
/// Recorded with the built-in configuration (`protocol = "auto"`: sync write and sync read
/// against the simulated servos), except the `-thesis` ones (see [`config_of`]).
const SCENARIOS: [&str; 7] = [
    "standing",
    "walk-tripod",
    "turn",
    "gait-switch",
    "body-pose",
    "servo-silent",
    "walk-tripod-thesis",
];

/// The configuration file a scenario was recorded with: `traces/thesis.toml` (the thesis
/// protocol) for the `-thesis` scenarios, none (the built-in one) for the others.
fn config_of(name: &str) -> Option<&'static str> {
    name.ends_with("-thesis")
        .then_some("tests/traces/thesis.toml")
}

fn traces() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("traces")
}

fn read(path: &Path) -> String {
    std::fs::read_to_string(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()))
}

fn trace_of(path: &Path) -> Trace {
    trace::parse(&read(path)).unwrap_or_else(|e| panic!("{}: {e}", path.display()))
}

fn log_of(name: &str) -> TeleopLog {
    let path = traces().join(format!("{name}.log"));
    let limits = Limits::from_config(&Config::default());
    hexapod_replay::log::parse(&read(&path), &limits)
        .unwrap_or_else(|e| panic!("{}: {e}", path.display()))
}

/// The rules the recordings were made with (the default configuration's).
fn rules() -> Rules {
    Rules::from(&Config::default().bus)
}

fn check(path: &Path) -> Summary {
    trace::check(&trace_of(path), rules())
}

fn rerecord(name: &str) -> String {
    let config = config_of(name).map_or(String::new(), |c| format!(" --config {c}"));
    format!(
        "cargo run -- trace record --input tests/traces/{name}.log --out tests/traces/{name}.trace{config}"
    )
}

/// The program of `procs/hexapod`, built in this package.
fn hexapod() -> Command {
    Command::new(env!("CARGO_BIN_EXE_hexapod-under-test"))
}

mod rules {
    use super::*;

    #[test]
    fn every_recorded_trace_passes_the_checker() {
        for name in SCENARIOS {
            let s = check(&traces().join(format!("{name}.trace")));
            assert!(s.passed(), "{name}: {s}");
            assert!(s.line_faults.is_empty(), "{name}: {s}");
            assert!(s.every_servo_every_cycle(), "{name}: {s}");
            assert_eq!(s.servos, (1..=30).collect::<Vec<u8>>(), "{name}");
            assert!(s.cycles >= 70, "{name}: {s}");
            // Back-to-back cycles, once the motors are on (the cycle that switches them on
            // is longer): thesis, 30 target writes and two reads: 10.18 ms, and 10.22 ms as
            // the median since one cycle in five also reads a servo's motor enable (the
            // brown-out check, docs/RELIABILITY.md); sync, one sync write and one sync read
            // of 30 positions: 5.84 ms.
            let c = s.cycle.unwrap();
            let want = if config_of(name).is_some() {
                10_220
            } else {
                5_840
            };
            assert_eq!(c.median_us, want, "{name}: {s}");
            assert_eq!(s.totals.error_responses + s.totals.unexpected_responses, 0);
            if name == "servo-silent" {
                // Servo 7's reads went unanswered while its line was broken.
                assert!(s.totals.reads > s.totals.answered_reads, "{name}: {s}");
            } else {
                assert_eq!(s.totals.reads, s.totals.answered_reads, "{name}: {s}");
            }
        }
    }

    #[test]
    fn the_broken_copies_are_caught_with_the_right_diagnosis() {
        let broken = traces().join("broken");
        let excerpt = check(&broken.join("excerpt.trace"));
        assert!(excerpt.passed(), "{excerpt}");
        assert_eq!(excerpt.cycles, 2, "{excerpt}");

        let gap = check(&broken.join("gap.trace"));
        assert_eq!(
            gap.violations,
            vec![Violation::Gap {
                line: 43,
                gap_us: 140,
                min_us: 180
            }],
            "{gap}"
        );

        let crc = check(&broken.join("crc.trace"));
        assert_eq!(
            crc.violations,
            vec![Violation::BadCrc {
                line: 44,
                dir: Dir::Tx
            }],
            "{crc}"
        );

        let early = check(&broken.join("early.trace"));
        assert_eq!(
            early.violations,
            vec![Violation::ServoBusy {
                line: 46,
                servo: 7,
                prev_line: 45,
                after_target: true,
                since_us: 180,
                min_us: 5000
            }],
            "{early}"
        );
        // Servo 8 lost its write in that cycle; the summary says so.
        assert_eq!(early.missing_targets.len(), 1);
        assert_eq!(early.missing_targets[0].servos, vec![8]);
    }

    #[test]
    fn the_hexapod_binary_checks_the_same() {
        let run = |path: &Path| {
            let out = hexapod()
                .args(["trace", "check"])
                .arg(path)
                .output()
                .expect("run hexapod trace check");
            (
                out.status.code(),
                String::from_utf8_lossy(&out.stdout).into_owned(),
            )
        };
        for name in SCENARIOS {
            let (code, out) = run(&traces().join(format!("{name}.trace")));
            assert_eq!(code, Some(0), "{name}: {out}");
            assert!(out.contains("violations: none"), "{name}: {out}");
        }
        let broken = traces().join("broken");
        let expected = [
            ("gap.trace", "gap 140 us < 180 us before line 43"),
            ("crc.trace", "bad CRC at line 44 (TX)"),
            (
                "early.trace",
                "frame to servo 7 at line 46 only 180 us after its target write at line 45",
            ),
        ];
        for (file, diagnosis) in expected {
            let (code, out) = run(&broken.join(file));
            assert_eq!(code, Some(1), "{file}: {out}");
            assert!(out.contains(diagnosis), "{file}: {out}");
        }
    }
}

mod firmware {
    use super::*;

    #[test]
    fn fresh_servos_answer_the_recorded_host_frames_byte_for_byte() {
        let sim = sim_config(&Config::default());
        for name in SCENARIOS {
            let trace = trace_of(&traces().join(format!("{name}.trace")));
            let recorded = recorded_servo_frames(&trace);
            let replayed = servo_frames(&trace, &sim, &faults_of(&log_of(name)))
                .unwrap_or_else(|e| panic!("{name}: {e}"));
            if let Some(i) = (0..recorded.len().max(replayed.len()))
                .find(|&i| recorded.get(i) != replayed.get(i))
            {
                panic!(
                    "{name}: servo frame {i} differs (of {} recorded, {} replayed)\n  recorded: {:?}\n  replayed: {:?}\n\
                     the firmware or the servo model changed what the servos answer; if that is \
                     intended, re-record: {}",
                    recorded.len(),
                    replayed.len(),
                    recorded.get(i),
                    replayed.get(i),
                    rerecord(name)
                );
            }
            assert!(
                recorded.len() >= 150,
                "{name}: {} responses",
                recorded.len()
            );
        }
    }

    #[test]
    fn without_its_fault_the_silent_servo_would_have_answered() {
        let trace = trace_of(&traces().join("servo-silent.trace"));
        let replayed = servo_frames(&trace, &sim_config(&Config::default()), &[]).unwrap();
        let recorded = recorded_servo_frames(&trace);
        assert!(replayed.len() > recorded.len());
        assert!(
            replayed.iter().filter(|f| f.bytes[4] == 7).count()
                > recorded.iter().filter(|f| f.bytes[4] == 7).count()
        );
    }
}

mod pipeline {
    use super::*;

    #[test]
    fn each_log_reproduces_its_trace_byte_for_byte() {
        for name in SCENARIOS {
            let input = traces().join(format!("{name}.log"));
            let config = config_of(name).map(|c| traces().join(Path::new(c).file_name().unwrap()));
            let rec =
                record_input(&input, config.as_deref(), None).unwrap_or_else(|e| panic!("{e}"));
            let produced = rec.trace_text();
            let recorded = read(&traces().join(format!("{name}.trace")));
            if let Some(m) = first_mismatch(&recorded, &produced) {
                let out = Path::new(env!("CARGO_TARGET_TMPDIR")).join(format!("{name}.trace"));
                let saved = std::fs::write(&out, &produced).is_ok();
                panic!(
                    "{name}: the pipeline no longer produces the recorded trace.\n{m}\n\
                     produced trace{}: {}\n\
                     If the change of the bus output is intended, re-record (from the \
                     repository root) and review the diff:\n  {}",
                    if saved {
                        " saved to"
                    } else {
                        " (could not be saved)"
                    },
                    out.display(),
                    rerecord(name)
                );
            }
            // What each scenario is about actually happened.
            let st = rec.stats;
            assert_eq!(rec.bus.rule_violations + rec.bus.collisions, 0, "{name}");
            assert!(
                st.inputs_on_wire > 0 && st.latency_max_us < 20_000,
                "{name}: {st:?}"
            );
            match name {
                "walk-tripod" | "walk-tripod-thesis" => {
                    assert!(st.watchdog_steps > 30, "{name}: {st:?}")
                }
                "gait-switch" => assert_eq!(rec.gait.gait_switches, 1, "{name}"),
                "servo-silent" => assert!(rec.bus.timeouts > 0, "{name}: {:?}", rec.bus),
                _ => assert_eq!(rec.bus.timeouts, 0, "{name}: {:?}", rec.bus),
            }
        }
    }

    #[test]
    fn the_hexapod_binary_records_the_same_trace() {
        let dir = tempfile::tempdir().unwrap();
        let out = dir.path().join("turn.trace");
        let status = hexapod()
            .args(["trace", "record", "--input"])
            .arg(traces().join("turn.log"))
            .arg("--out")
            .arg(&out)
            .output()
            .expect("run hexapod trace record");
        assert_eq!(
            status.status.code(),
            Some(0),
            "{}",
            String::from_utf8_lossy(&status.stderr)
        );
        let produced = read(&out);
        let recorded = read(&traces().join("turn.trace"));
        if let Some(m) = first_mismatch(&recorded, &produced) {
            panic!("hexapod trace record: {m}\nre-record: {}", rerecord("turn"));
        }
    }
}

//! `hexapod trace ...`: the bus crate's `trace check` and this crate's `trace record`.

use std::io::Write;
use std::path::{Path, PathBuf};
use std::process::ExitCode;

use clap::{Args, Subcommand};

use hexapod_bus::trace::Summary;

use crate::pipeline::{self, Options, Recording};

/// `hexapod trace ...`: bus trace tools.
#[derive(Debug, Clone, Subcommand)]
pub enum TraceCommand {
    /// The trace tools of the bus crate (`check`).
    #[command(flatten)]
    Bus(hexapod_bus::cli::TraceCommand),
    /// Replay a teleop input log through gait, IK, the bus scheduler and the simulated servos
    /// in virtual time and write the bus trace. The same log and configuration always give
    /// the same trace, byte for byte. Exit status 0 when the trace passes `trace check`, 1
    /// when it breaks a rule (it is written anyway), 2 when nothing could be recorded.
    Record(RecordArgs),
}

/// Arguments of `hexapod trace record`.
#[derive(Debug, Clone, Args)]
pub struct RecordArgs {
    /// The teleop input log (`# hexapod-teleop-log v1`, see docs/replay.md).
    #[arg(long)]
    pub input: PathBuf,
    /// Where to write the trace (`# hexapod-bus-trace v1`).
    #[arg(long)]
    pub out: PathBuf,
    /// Record this many seconds of virtual time (default: to the log's `!end`, else its last
    /// entry); the bus finishes the cycle in progress.
    #[arg(long)]
    pub seconds: Option<f64>,
    /// Configuration file. Default: the built-in defaults, not the usual search order, so
    /// that a recording never depends on $HEXAPOD_CONFIG or ./hexapod.toml.
    #[arg(long)]
    pub config: Option<PathBuf>,
}

impl TraceCommand {
    /// Runs the command (see the variants for the exit status).
    pub fn run(self) -> ExitCode {
        match self {
            TraceCommand::Bus(c) => c.run(),
            TraceCommand::Record(a) => match record_file(&a) {
                Ok(rec) => {
                    let summary = rec.check();
                    // A closed stdout (`| head`) is not an error of the recording.
                    let _ = print_report(&mut std::io::stdout().lock(), &a.out, &rec, &summary);
                    if summary.passed() {
                        ExitCode::SUCCESS
                    } else {
                        ExitCode::from(1)
                    }
                }
                Err(e) => {
                    eprintln!("error: {e}");
                    ExitCode::from(2)
                }
            },
        }
    }
}

fn print_report(
    w: &mut impl Write,
    out: &Path,
    rec: &Recording,
    summary: &Summary,
) -> std::io::Result<()> {
    let st = &rec.stats;
    writeln!(
        w,
        "{}: {} s of virtual time, {} bus cycles, {} teleop commands, {} gait steps ({} under the watchdog)",
        out.display(),
        rec.end_us as f64 / 1e6,
        st.cycles,
        st.teleop_commands,
        st.gait_steps,
        st.watchdog_steps
    )?;
    if let Some(mean) = st.latency_mean_us() {
        writeln!(
            w,
            "input to wire (teleop line to its first target frame): mean {:.1} ms, max {:.1} ms over {} inputs",
            mean / 1e3,
            st.latency_max_us as f64 / 1e3,
            st.inputs_on_wire
        )?;
    }
    writeln!(w, "{summary}")
}

fn file_name(p: &Path) -> String {
    p.file_name().map_or_else(
        || p.display().to_string(),
        |n| n.to_string_lossy().into_owned(),
    )
}

/// The comment line `hexapod trace record` writes after the trace header: where the trace
/// came from, by file name only, so the same recording made from any directory is the same
/// file.
pub fn record_comment(input: &Path, config: Option<&Path>, seconds: Option<f64>) -> String {
    let config = config.map_or_else(|| "built-in configuration".to_owned(), file_name);
    let length = seconds.map_or_else(String::new, |s| format!(", {s} s"));
    format!(
        "recorded by `hexapod trace record` from {} ({config}{length}) in virtual time",
        file_name(input)
    )
}

/// Reads the log `input` and the configuration (`config`, default the built-in one) and
/// records `seconds` of it (default: the log's length), with the comment of
/// [`record_comment`]: the trace `hexapod trace record` writes, without writing it.
///
/// # Errors
/// A message naming the file and what is wrong.
pub fn record_input(
    input: &Path,
    config: Option<&Path>,
    seconds: Option<f64>,
) -> Result<Recording, String> {
    let cfg = match config {
        Some(p) => rt_config::Config::load(p).map_err(|e| e.to_string())?,
        None => rt_config::Config::default(),
    };
    let end_us = match seconds {
        None => None,
        Some(s) if s.is_finite() && (0.0..1e6).contains(&s) => Some((s * 1e6).round() as u64),
        Some(s) => return Err(format!("--seconds {s}: expected a number of seconds >= 0")),
    };
    let text = std::fs::read_to_string(input)
        .map_err(|e| format!("cannot read {}: {e}", input.display()))?;
    let limits = hexapod_teleop::protocol::Limits::from_config(&cfg);
    let log = crate::log::parse(&text, &limits).map_err(|e| format!("{}: {e}", input.display()))?;
    let options = Options {
        end_us,
        comments: vec![record_comment(input, config, seconds)],
    };
    pipeline::record(&log, &cfg, &options).map_err(|e| format!("{}: {e}", input.display()))
}

/// What `trace record` does, without the printing: [`record_input`], then the trace file.
///
/// # Errors
/// A message naming the file and what is wrong.
pub fn record_file(a: &RecordArgs) -> Result<Recording, String> {
    let rec = record_input(&a.input, a.config.as_deref(), a.seconds)?;
    std::fs::write(&a.out, rec.trace_text())
        .map_err(|e| format!("cannot write {}: {e}", a.out.display()))?;
    Ok(rec)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn record_writes_the_trace_it_returns_and_names_its_input() {
        let dir = tempfile::tempdir().unwrap();
        let input = dir.path().join("short.log");
        std::fs::write(
            &input,
            "# hexapod-teleop-log v1\n20000 {\"v\":1,\"seq\":1,\"vx\":0.0,\"vy\":0.0,\"yaw_rate\":0.0,\
             \"height\":0.07,\"yaw\":0.0,\"pitch\":0.0,\"roll\":0.0}\n50000 !end\n",
        )
        .unwrap();
        let args = RecordArgs {
            input: input.clone(),
            out: dir.path().join("short.trace"),
            seconds: None,
            config: None,
        };
        let rec = record_file(&args).unwrap();
        let text = std::fs::read_to_string(&args.out).unwrap();
        assert_eq!(text, rec.trace_text());
        assert!(text
            .lines()
            .nth(1)
            .unwrap()
            .contains("from short.log (built-in configuration)"));
        assert!(rec.end_us >= 50_000 && rec.stats.cycles >= 4);
        // --seconds overrides the log's end.
        let longer = record_input(&input, None, Some(0.1)).unwrap();
        assert!(longer.end_us >= 100_000);
        assert!(longer.comments[0].ends_with(", 0.1 s) in virtual time"));
    }

    #[test]
    fn bad_inputs_are_errors_naming_the_file() {
        let dir = tempfile::tempdir().unwrap();
        let input = dir.path().join("bad.log");
        std::fs::write(&input, "# hexapod-teleop-log v1\n5 !explode\n").unwrap();
        let e = record_input(&input, None, None).unwrap_err();
        assert!(e.contains("bad.log: line 2: unknown directive"), "{e}");
        let e = record_input(&dir.path().join("missing.log"), None, None).unwrap_err();
        assert!(e.starts_with("cannot read"), "{e}");
        let e = record_input(&input, None, Some(f64::NAN)).unwrap_err();
        assert!(e.contains("--seconds"), "{e}");
    }
}

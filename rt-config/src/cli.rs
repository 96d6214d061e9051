//! `hexapod config show|check`.

use std::io::Write;
use std::path::{Path, PathBuf};
use std::process::ExitCode;

use clap::Subcommand;

use crate::{Config, ConfigError, ProcessCheck, Source};

/// Configuration subcommands.
#[derive(Debug, Clone, Subcommand)]
pub enum ConfigCommand {
    /// Print the effective configuration as TOML (stdout); its source goes to stderr.
    ///
    /// Search order: --config FILE, $HEXAPOD_CONFIG, ./hexapod.toml, built-in defaults.
    Show {
        /// Configuration file (merged over the built-in defaults).
        #[arg(long)]
        config: Option<PathBuf>,
    },
    /// Check a configuration file: exit 0 and print "ok: FILE", or print every problem
    /// (file:line:column: key: reason) and exit 1.
    Check {
        /// The file to check.
        file: PathBuf,
    },
}

/// `config show`: the effective configuration as TOML, and where it came from.
///
/// # Errors
/// When the chosen file cannot be read or is invalid.
pub fn show(config: Option<&Path>) -> Result<(String, Source), ConfigError> {
    show_with(config, &[])
}

fn show_with(
    config: Option<&Path>,
    checks: &[ProcessCheck],
) -> Result<(String, Source), ConfigError> {
    let (cfg, source) = Config::resolve_checked(config, checks)?;
    Ok((cfg.to_toml_string(), source))
}

/// `config check FILE`: the success line.
///
/// # Errors
/// When the file cannot be read or is invalid.
pub fn check(file: &Path) -> Result<String, ConfigError> {
    check_with(file, &[])
}

/// `config check FILE` with the processes' own start-time checks ([`ProcessCheck`]), as
/// `hexapod config check` runs it: what passes here, the processes accept at start.
///
/// # Errors
/// When the file cannot be read, is invalid, or a process check refuses it.
pub fn check_with(file: &Path, checks: &[ProcessCheck]) -> Result<String, ConfigError> {
    Config::load_checked(file, checks).map(|_| format!("ok: {}", file.display()))
}

/// Runs a configuration subcommand; prints its result and returns the exit status.
pub fn run(cmd: ConfigCommand) -> ExitCode {
    run_with(cmd, &[])
}

/// [`run`] with the processes' own start-time checks ([`ProcessCheck`]) for `config check`
/// and `config show`.
pub fn run_with(cmd: ConfigCommand, checks: &[ProcessCheck]) -> ExitCode {
    let result = match cmd {
        ConfigCommand::Show { config } => {
            show_with(config.as_deref(), checks).map(|(text, source)| {
                eprintln!("# configuration from {source}");
                let mut out = std::io::stdout().lock();
                // A closed pipe (`| head`) is reported, not a panic.
                if let Err(e) = out.write_all(text.as_bytes()).and_then(|()| out.flush()) {
                    eprintln!("error: writing the configuration: {e}");
                    return ExitCode::FAILURE;
                }
                ExitCode::SUCCESS
            })
        }
        ConfigCommand::Check { file } => check_with(&file, checks).map(|line| {
            println!("{line}");
            ExitCode::SUCCESS
        }),
    };
    result.unwrap_or_else(|e| {
        eprintln!("error: {e}");
        ExitCode::FAILURE
    })
}

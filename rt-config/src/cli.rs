//! `hexapod config show|check`.

use std::io::Write;
use std::path::PathBuf;
use std::process::ExitCode;

use clap::Subcommand;

use crate::Config;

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

/// Runs a configuration subcommand.
pub fn run(cmd: ConfigCommand) -> ExitCode {
    match cmd {
        ConfigCommand::Show { config } => match Config::resolve(config.as_deref()) {
            Ok((cfg, source)) => {
                eprintln!("# configuration from {source}");
                let mut out = std::io::stdout().lock();
                match out
                    .write_all(cfg.to_toml_string().as_bytes())
                    .and_then(|()| out.flush())
                {
                    Ok(()) => ExitCode::SUCCESS,
                    // A closed pipe (`| head`) is not worth a panic; report and fail.
                    Err(e) => {
                        eprintln!("error: writing the configuration: {e}");
                        ExitCode::FAILURE
                    }
                }
            }
            Err(e) => {
                eprintln!("error: {e}");
                ExitCode::FAILURE
            }
        },
        ConfigCommand::Check { file } => match Config::load(&file) {
            Ok(_) => {
                println!("ok: {}", file.display());
                ExitCode::SUCCESS
            }
            Err(e) => {
                eprintln!("error: {e}");
                ExitCode::FAILURE
            }
        },
    }
}

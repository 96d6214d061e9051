//! A process started by the supervisor ends with it.

use std::io;

/// The supervisor's PID, in the environment of every process it starts.
pub const ENV_SUPERVISOR_PID: &str = "HEXAPOD_SUPERVISOR_PID";

/// The PID of the instance a process replaces, in the environment of a process the
/// supervisor starts for a make-before-break swap (`hexapod swap NAME`): a process that can
/// take over its predecessor's state finds it through this PID (the bus: its hand-over
/// socket, `hexapod_bus::swap`). Unset for a first start or a restart.
pub const ENV_SWAP_FROM: &str = "HEXAPOD_SWAP_FROM";

/// A directory, in the environment of every process the supervisor starts, where a process
/// that fails leaves its reason: the file `<pid>.reason` (one line), which the supervisor
/// reads when it reaps the process, so that a launch failure's last line says why (issue 25:
/// it said only "exit status 1", the reason was lines above among other output).
pub const ENV_EXIT_DIR: &str = "HEXAPOD_EXIT_DIR";

/// Longest reason written, bytes (cut at a character boundary).
pub const MAX_REASON_BYTES: usize = 2000;

/// The reason file of process `pid` in `dir`.
pub fn reason_file(dir: &std::path::Path, pid: u32) -> std::path::PathBuf {
    dir.join(format!("{pid}.reason"))
}

/// Leaves `reason` for the supervisor (see [`ENV_EXIT_DIR`]); does nothing without a
/// supervisor. Best effort: a failure to write is only logged.
pub fn leave_exit_reason(reason: &str) {
    let Some(dir) = std::env::var_os(ENV_EXIT_DIR) else {
        return;
    };
    let mut end = reason.len().min(MAX_REASON_BYTES);
    while !reason.is_char_boundary(end) {
        end -= 1;
    }
    let line = reason[..end].replace('\n', " ");
    let path = reason_file(std::path::Path::new(&dir), std::process::id());
    if let Err(e) = std::fs::write(&path, line) {
        tracing::warn!(file = %path.display(), error = %e, "cannot leave the exit reason");
    }
}

/// The reason process `pid` left in `dir`, removing the file; `None` if it left none.
pub fn take_exit_reason(dir: &std::path::Path, pid: u32) -> Option<String> {
    let path = reason_file(dir, pid);
    let text = std::fs::read_to_string(&path).ok()?;
    let _ = std::fs::remove_file(&path);
    let text = text.trim();
    (!text.is_empty()).then(|| text.to_owned())
}

/// The PID in [`ENV_SWAP_FROM`], if this process was started to replace another one.
pub fn swap_from() -> Option<u32> {
    std::env::var(ENV_SWAP_FROM).ok()?.trim().parse().ok()
}

/// Makes the kernel send SIGTERM to this process when its supervisor dies (Linux
/// `PR_SET_PDEATHSIG`), so that no process of the set outlives a supervisor killed with
/// SIGKILL; it then stops through its normal path. Returns `false` (and does nothing) when
/// the process was not started by a supervisor ([`ENV_SUPERVISOR_PID`] unset, or not our
/// parent's PID at the time of the call).
///
/// If the supervisor already died before the call (the process was re-parented), the process
/// sends SIGTERM to itself.
///
/// # Errors
/// The OS error of `prctl` or `kill`.
pub fn die_with_supervisor() -> io::Result<bool> {
    let Some(supervisor) = std::env::var(ENV_SUPERVISOR_PID)
        .ok()
        .and_then(|s| s.parse::<i32>().ok())
    else {
        return Ok(false);
    };
    rustix::process::set_parent_process_death_signal(Some(rustix::process::Signal::TERM))?;
    let parent = rustix::process::Pid::as_raw(rustix::process::getppid());
    if parent != supervisor {
        // Re-parented already: the supervisor is gone (or this is not its child at all, in
        // which case the variable was inherited by accident and nothing is armed).
        rustix::process::set_parent_process_death_signal(None)?;
        if parent == 1 || parent == 0 {
            rustix::process::kill_process(
                rustix::process::getpid(),
                rustix::process::Signal::TERM,
            )?;
            return Ok(true);
        }
        return Ok(false);
    }
    Ok(true)
}

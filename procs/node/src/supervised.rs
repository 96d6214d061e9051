//! A process started by the supervisor ends with it.

use std::io;

/// The supervisor's PID, in the environment of every process it starts.
pub const ENV_SUPERVISOR_PID: &str = "HEXAPOD_SUPERVISOR_PID";

/// The PID of the instance a process replaces, in the environment of a process the
/// supervisor starts for a make-before-break swap (`hexapod swap NAME`): a process that can
/// take over its predecessor's state finds it through this PID (the bus: its hand-over
/// socket, `hexapod_bus::swap`). Unset for a first start or a restart.
pub const ENV_SWAP_FROM: &str = "HEXAPOD_SWAP_FROM";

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

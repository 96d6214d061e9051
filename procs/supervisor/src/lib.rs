//! The supervisor of the hexapod controller: launches the process set in order, watches it,
//! restarts what crashes, hot-swaps a process make-before-break, and stops everything in
//! reverse order (ARCHITECTURE.md section 10). Also the main job, `hexapod run`.
//!
//! # Parts
//!
//! - [`engine`]: the sans-IO state machine. Events in (child spawned, child exited with a
//!   status, heartbeat from a PID, swap or shutdown requested), each with its time;
//!   `poll(now)` returns [`engine::Action`]s (spawn, signal a PID, clean up dead iceoryx2
//!   nodes, notify). No clock, no process, no I/O inside; the tests drive it with a
//!   hand-advanced clock.
//! - [`policy`]: exponential back-off and the restart-rate limit.
//! - [`spec`]: what is supervised ([`spec::ProcessSpec`]), built from the rt-config launch
//!   manifest.
//! - [`shell`]: the OS side: `std::process::Command`, reaping, signals, the event loop,
//!   SIGINT/SIGTERM.
//! - [`telemetry`]: heartbeats, message rates, bus statistics and motion over iceoryx2, and
//!   the dead-node cleanup.
//! - [`control`]: the local control socket and its client.
//! - [`cli`]: `hexapod run`, `hexapod status`, `hexapod swap`, `hexapod stop`.
//!
//! # States of a managed process
//!
//! ```text
//!             spawn                ready heartbeat            up for stable_after
//!   (launch) ───────► Starting ─────────────────► Ready ───────────────────────► Running
//!                        │  ▲                       │ exit / heartbeats stop        │
//!   ready timeout /      │  │ back-off over         │ (SIGKILL when hung)           │
//!   exit before ready    │  │ (dead nodes cleaned)  ▼                               │
//!   (after launch) ──────┴──┴──────────────────── Backoff{until} ◄──────────────────┘
//!                                                   │ policy says no, or the
//!                                                   │ restart-rate limit is reached
//!                                                   ▼
//!                                                 Failed           Stopped ◄── exit 0 with
//!                                                                              on-failure/never
//!   shutdown / swapped out: any live state ──SIGTERM──► Stopping ──exit──► Stopped
//!                                            (SIGKILL after stop_timeout)
//! ```
//!
//! During the launch, a process that exits before it is ready, cannot be spawned, or is not
//! ready within its `ready_timeout` fails the launch: the supervisor reports which process
//! and why, stops what it started (reverse order) and `hexapod run` exits with status 1.
//!
//! # Restart policy
//!
//! Per entry ([`policy::RestartPolicy`], from `[[launch.processes]] restart = {...}`):
//! `always`, `on-failure` (non-zero exit, death by a signal, a liveness or ready timeout) or
//! `never`. The n-th consecutive restart waits `min(backoff_initial · 2ⁿ, backoff_max)`; an
//! instance that stays ready for [`engine::CoreConfig::stable_after`] (2 s) resets n to 0.
//! More than `max_restarts_per_minute` restarts in any sliding 60 s window and the entry is
//! `failed`: the rest of the set keeps running (the bus holds the last targets, then turns the
//! motors off, ARCHITECTURE.md section 11), `hexapod status` shows why, and `hexapod swap NAME`
//! can start it again. Before every restart the resources of dead iceoryx2 nodes are removed,
//! so the new instance does not meet the stale ports of the one that crashed.
//!
//! # Readiness and liveness
//!
//! Every process publishes a `shm_types::Heartbeat` (PID, kind, state, seq) about every
//! 100 ms on `hexapod/<instance>/heartbeat`. The first heartbeat from the child's PID with
//! state `ready` (or `degraded`) makes it ready; the launch then starts the next process.
//! After that, a process whose last heartbeat is older than `launch.heartbeat_timeout_ms`
//! (1 s by default) is hung: it gets SIGKILL and is restarted under its policy. Heartbeats are
//! matched by PID, so during a swap the old and the new instance are told apart.
//!
//! # Make-before-break swap
//!
//! `hexapod swap teleop [--exec PATH] [-- ARGS]`: the supervisor starts a second instance of
//! the entry (the given executable and arguments, else the current ones; the executable path
//! is looked up again, so a rebuilt binary is what starts), waits for its ready heartbeat,
//! and only then sends SIGTERM to the old instance. The answer comes when the old one has
//! exited. If the new one fails (cannot start, exits, not ready in time) it is stopped and the
//! old one keeps running untouched. Teleop's listening socket survives because teleop binds it
//! with `SO_REUSEPORT`; the message services allow two publishers for the overlap.
//!
//! A candidate started while the old instance runs gets the old one's PID in
//! `HEXAPOD_SWAP_FROM` ([`engine::Action::Spawn`]`::replaces`): gait and ik then stand by and take the old
//! process's state over when it stops (gait: its `GaitState` published as `FINAL` at a step
//! boundary; ik: its last joint targets, from its `Stopping` heartbeat on), so
//! `hexapod swap gait` and `hexapod swap ik` neither gap nor jump (gait crate `handover`,
//! ik crate `process`). Other processes ignore the variable.
//!
//! # Control protocol
//!
//! A Unix socket at `$XDG_RUNTIME_DIR/hexapod/<instance>.sock` (else
//! `/tmp/hexapod-<uid>/<instance>.sock`), directory 0700, socket 0600; one JSON object per
//! line, one response line per request; details in [`control`]:
//!
//! ```text
//! {"cmd":"status"}                                        -> {"ok":true,"status":{...}}
//! {"cmd":"swap","name":"teleop","exec":"/abs","args":[]}  -> {"ok":true,"swap":{...}}
//! {"cmd":"stop"}                                          -> {"ok":true,"stopped":{...}}
//! anything else                                           -> {"ok":false,"error":"..."}
//! ```
//!
//! # Shutdown order
//!
//! SIGINT, SIGTERM, `hexapod stop` or the end of `--duration` stop the entries one at a time in
//! reverse start order (teleop, gait, ik, bus, servo-sim): SIGTERM, wait for the exit, SIGKILL
//! after `launch.stop_timeout_ms`, then the next. A second SIGINT/SIGTERM kills everything at
//! once. Children run in their own process groups, so a terminal's Ctrl-C reaches only the
//! supervisor and the order holds. Afterwards the dead nodes' shared memory is removed, the
//! supervisor's own node is dropped (removing the services it held last), and the control
//! socket and the effective configuration file are deleted: no process and no stale shared
//! memory remain. Only children the supervisor spawned and has not reaped are ever signalled,
//! by PID.
//!
//! # Driving it from a test
//!
//! Either run `hexapod run --instance <unique> --config <file> [--duration S]` as a child
//! process and talk to [`paths::control_socket_path`]`(instance)` with [`control::Client`]
//! (`status`, `swap`, `stop`; the status carries the supervisor's PID and every child's PID),
//! or build a [`shell::Supervisor`] from [`shell::SupervisorOptions`] in-process (with
//! `handle_signals: false`), run it on a thread, and stop it through its
//! [`shell::SupervisorHandle`] or the socket.

pub mod cli;
pub mod control;
pub mod engine;
pub mod paths;
pub mod policy;
pub mod shell;
pub mod spec;
pub mod telemetry;

pub use cli::{run, run_checked, status, stop, swap, RunArgs, StatusArgs, StopArgs, SwapArgs};

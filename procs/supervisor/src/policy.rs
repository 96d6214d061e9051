//! Restart policy: when a process that exited is started again, and when the supervisor gives
//! up on it.
//!
//! Two mechanisms work together, as in systemd (`RestartSec` / `StartLimitBurst`) and Erlang/OTP
//! supervisors (restart intensity):
//!
//! - **Exponential back-off** damps a fast crash loop: the n-th consecutive restart waits
//!   `min(initial · 2ⁿ, max)`. The count resets once an instance has run *stable* (ready and up
//!   for [`crate::core::CoreConfig::stable_after`]), so a process that crashes once a day is
//!   always restarted after the initial delay.
//! - **A restart-rate limit** catches a slow crash loop that back-off alone would retry
//!   forever: more than `max_per_minute` restarts inside any sliding 60 s window and the
//!   process is declared failed.
//!
//! Everything here is sans-IO: time comes in as [`Instant`] arguments.

use std::collections::VecDeque;
use std::time::{Duration, Instant};

/// When an exited process is started again.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum RestartKind {
    /// Restart after every exit, successful or not.
    Always,
    /// Restart only after a failure: a non-zero exit status, death by a signal, a liveness or
    /// ready timeout. A zero exit status leaves the process stopped.
    OnFailure,
    /// Never restart: a zero exit leaves it stopped, anything else failed.
    Never,
}

/// Restart policy of one managed process.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct RestartPolicy {
    /// Which exits lead to a restart.
    pub kind: RestartKind,
    /// Delay before the first restart after a stable run.
    pub backoff_initial: Duration,
    /// Upper bound of the doubling delay.
    pub backoff_max: Duration,
    /// Restarts allowed within any sliding 60 s window; the next one fails the process.
    /// Zero means the process is never restarted automatically.
    pub max_restarts_per_minute: u32,
}

impl Default for RestartPolicy {
    fn default() -> Self {
        Self {
            kind: RestartKind::OnFailure,
            backoff_initial: Duration::from_millis(100),
            backoff_max: Duration::from_secs(5),
            max_restarts_per_minute: 10,
        }
    }
}

/// The window of the restart-rate limit.
pub const RATE_WINDOW: Duration = Duration::from_secs(60);

/// What the policy decided for an exit.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Decision {
    /// Start the process again after `delay`.
    Restart {
        /// Back-off delay before the new start.
        delay: Duration,
    },
    /// The exit was successful and the policy does not restart: the process stays stopped.
    Stop,
    /// The exit was a failure and the policy does not restart it.
    GiveUp,
    /// The policy would restart, but the restart-rate limit is reached.
    RateLimited {
        /// Restarts counted inside the window.
        restarts_in_window: u32,
    },
}

/// Restart book-keeping of one managed process: the back-off exponent and the restart times
/// inside the rate window.
#[derive(Debug, Clone, Default)]
pub struct RestartTracker {
    consecutive: u32,
    recent: VecDeque<Instant>,
}

impl RestartTracker {
    /// A tracker with no restarts behind it.
    pub fn new() -> Self {
        Self::default()
    }

    /// Decides what to do after an exit at `now`; `failed` tells whether the exit was a
    /// failure. A `Restart` decision is recorded (it counts toward the back-off and the rate
    /// window), the others leave the tracker unchanged.
    pub fn on_exit(&mut self, policy: &RestartPolicy, failed: bool, now: Instant) -> Decision {
        let wants_restart = match policy.kind {
            RestartKind::Always => true,
            RestartKind::OnFailure => failed,
            RestartKind::Never => false,
        };
        if !wants_restart {
            return if failed {
                Decision::GiveUp
            } else {
                Decision::Stop
            };
        }
        self.prune(now);
        let in_window = u32::try_from(self.recent.len()).unwrap_or(u32::MAX);
        if in_window >= policy.max_restarts_per_minute {
            return Decision::RateLimited {
                restarts_in_window: in_window,
            };
        }
        let delay = backoff_delay(policy, self.consecutive);
        self.consecutive = self.consecutive.saturating_add(1);
        self.recent.push_back(now);
        Decision::Restart { delay }
    }

    /// The instance ran stable: the next restart waits only the initial delay again.
    pub fn reset_backoff(&mut self) {
        self.consecutive = 0;
    }

    /// Restarts since the last stable run.
    pub fn consecutive(&self) -> u32 {
        self.consecutive
    }

    /// Restarts recorded inside the rate window ending at `now`.
    pub fn restarts_in_window(&mut self, now: Instant) -> u32 {
        self.prune(now);
        u32::try_from(self.recent.len()).unwrap_or(u32::MAX)
    }

    fn prune(&mut self, now: Instant) {
        while let Some(&t) = self.recent.front() {
            if now.saturating_duration_since(t) >= RATE_WINDOW {
                self.recent.pop_front();
            } else {
                break;
            }
        }
    }
}

/// Back-off before the restart that follows `consecutive` earlier restarts:
/// `min(initial · 2^consecutive, max)`, saturating (never overflows, never exceeds `max`
/// unless `initial` already does).
pub fn backoff_delay(policy: &RestartPolicy, consecutive: u32) -> Duration {
    let cap = policy.backoff_max.max(policy.backoff_initial);
    let factor = 1u32.checked_shl(consecutive.min(31)).unwrap_or(u32::MAX);
    policy
        .backoff_initial
        .checked_mul(factor)
        .map_or(cap, |d| d.min(cap))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn ms(v: u64) -> Duration {
        Duration::from_millis(v)
    }

    fn policy(kind: RestartKind) -> RestartPolicy {
        RestartPolicy {
            kind,
            backoff_initial: ms(100),
            backoff_max: ms(1000),
            max_restarts_per_minute: 5,
        }
    }

    #[test]
    fn backoff_doubles_and_saturates() {
        let p = policy(RestartKind::Always);
        let got: Vec<_> = (0..6).map(|n| backoff_delay(&p, n)).collect();
        assert_eq!(
            got,
            [ms(100), ms(200), ms(400), ms(800), ms(1000), ms(1000)]
        );
        assert_eq!(backoff_delay(&p, u32::MAX), ms(1000));
        let zero = RestartPolicy {
            backoff_initial: Duration::ZERO,
            ..p
        };
        assert_eq!(backoff_delay(&zero, 40), Duration::ZERO);
        let huge = RestartPolicy {
            backoff_initial: Duration::from_secs(u64::MAX / 2),
            backoff_max: Duration::from_secs(u64::MAX),
            ..p
        };
        assert_eq!(backoff_delay(&huge, 30), Duration::from_secs(u64::MAX));
    }

    #[test]
    fn kinds_decide_by_exit() {
        let t0 = Instant::now();
        let mut tr = RestartTracker::new();
        assert_eq!(
            tr.on_exit(&policy(RestartKind::Never), true, t0),
            Decision::GiveUp
        );
        assert_eq!(
            tr.on_exit(&policy(RestartKind::Never), false, t0),
            Decision::Stop
        );
        assert_eq!(
            tr.on_exit(&policy(RestartKind::OnFailure), false, t0),
            Decision::Stop
        );
        assert_eq!(
            tr.on_exit(&policy(RestartKind::OnFailure), true, t0),
            Decision::Restart { delay: ms(100) }
        );
        assert_eq!(
            tr.on_exit(&policy(RestartKind::Always), false, t0),
            Decision::Restart { delay: ms(200) }
        );
    }

    #[test]
    fn reset_returns_to_initial_delay() {
        let t0 = Instant::now();
        let p = policy(RestartKind::Always);
        let mut tr = RestartTracker::new();
        tr.on_exit(&p, true, t0);
        tr.on_exit(&p, true, t0);
        assert_eq!(tr.consecutive(), 2);
        tr.reset_backoff();
        assert_eq!(
            tr.on_exit(&p, true, t0),
            Decision::Restart { delay: ms(100) }
        );
    }

    #[test]
    fn rate_limit_uses_a_sliding_window() {
        let t0 = Instant::now();
        let p = policy(RestartKind::Always);
        let mut tr = RestartTracker::new();
        for i in 0..5 {
            let d = tr.on_exit(&p, true, t0 + Duration::from_secs(i * 10));
            assert!(matches!(d, Decision::Restart { .. }), "{i}: {d:?}");
            tr.reset_backoff();
        }
        // Sixth within 60 s of the first: refused.
        assert_eq!(
            tr.on_exit(&p, true, t0 + Duration::from_secs(59)),
            Decision::RateLimited {
                restarts_in_window: 5
            }
        );
        // Once the first has left the window, one more is allowed.
        assert_eq!(
            tr.on_exit(&p, true, t0 + Duration::from_secs(60)),
            Decision::Restart { delay: ms(100) }
        );
        assert_eq!(tr.restarts_in_window(t0 + Duration::from_secs(60)), 5);
        assert_eq!(tr.restarts_in_window(t0 + Duration::from_secs(200)), 0);
    }

    #[test]
    fn zero_rate_limit_never_restarts() {
        let p = RestartPolicy {
            max_restarts_per_minute: 0,
            ..policy(RestartKind::Always)
        };
        let mut tr = RestartTracker::new();
        assert_eq!(
            tr.on_exit(&p, true, Instant::now()),
            Decision::RateLimited {
                restarts_in_window: 0
            }
        );
    }
}

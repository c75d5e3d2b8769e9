//! Time for the task graph: virtual on the simulated head, the wall clock on
//! the real one, and the same tasks in both.
//!
//! Both clocks are tokio's. The simulated head runs on a current-thread
//! runtime whose clock is paused (`tokio::time::pause`): whenever every task
//! is waiting, time jumps straight to the earliest timer. Virtual time is
//! therefore as fast as the CPU allows, and, because a current-thread runtime
//! polls ready tasks in a fixed order, the same inputs give the same
//! interleaving and the same recording. With `--realtime` (or on hardware) the
//! clock runs at wall speed.
//!
//! Tasks only see a [`Clock`]: the time since the run started, and sleeping
//! until such a time. Pure cores never see it at all; they are handed times.
//!
//! Note: tokio's timer has a resolution of one millisecond, so a sleep until
//! 33.3 ms wakes at 34 ms. Tasks stamp data with [`Clock::now`], never with
//! the time they asked for, so stamps are always what really happened.

use std::time::Duration;

use tokio::time::Instant;

/// Which kind of time the runtime provides.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum TimeMode {
    /// Paused tokio clock: deterministic, as fast as the CPU allows.
    Virtual,
    /// Wall-clock speed.
    Wall,
}

/// The run's clock: the instant the run started, on tokio's clock.
#[derive(Debug, Clone, Copy)]
pub struct Clock {
    start: Instant,
}

impl Clock {
    /// Starts a clock now. Must be called inside the runtime that will run the
    /// tasks (for virtual time, after the clock was paused).
    pub fn start() -> Clock {
        Clock {
            start: Instant::now(),
        }
    }

    /// Time since the run started.
    pub fn now(&self) -> Duration {
        Instant::now().saturating_duration_since(self.start)
    }

    /// Sleeps until `at` (time since the start); returns at once if it passed.
    ///
    /// Cancellation: dropping the future cancels the sleep and nothing else.
    pub(crate) async fn sleep_until(&self, at: Duration) {
        tokio::time::sleep_until(self.start + at).await;
    }
}

/// Seconds as the recording writes them.
pub fn seconds(t: Duration) -> f64 {
    t.as_secs_f64()
}

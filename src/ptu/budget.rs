//! The command budget of a PTU link: at most `per_s` commands per second.
//!
//! The D-series processes about 10 ASCII commands per second (vendor FAQ,
//! ptu-d46.md) and has no flow control: the reply to one command must arrive
//! before the next is sent. The budget spaces commands by `1 / per_s`; a
//! command (or query) may go at [`CommandBudget::next_slot`] and not before.

use std::time::Duration;

#[derive(Debug, Clone, PartialEq)]
pub struct CommandBudget {
    interval: Duration,
    last: Option<Duration>,
    used: u64,
    /// Moving average of the time per command actually taken, seconds.
    measured_interval_s: Option<f64>,
}

/// Weight of the newest gap in the moving average (about the last ten).
const MEASURED_WEIGHT: f64 = 0.1;

impl CommandBudget {
    /// `per_s` must be positive and finite (the configuration guarantees it).
    pub fn new(per_s: f64) -> CommandBudget {
        CommandBudget {
            interval: Duration::from_secs_f64(1.0 / per_s),
            last: None,
            used: 0,
            measured_interval_s: None,
        }
    }

    /// The earliest time, not before `now`, at which the next command may go.
    pub(crate) fn next_slot(&self, now: Duration) -> Duration {
        match self.last {
            Some(last) => now.max(last + self.interval),
            None => now,
        }
    }

    /// Records that a command went at `at` (which must be a slot).
    #[cfg(test)]
    pub(crate) fn use_slot(&mut self, at: Duration) {
        self.use_slots(at, 1);
    }

    /// Records that an exchange of `n` commands (at least one) began at
    /// `at`: the next may go `n` intervals later.
    pub(crate) fn use_slots(&mut self, at: Duration, n: u32) {
        if let Some(last) = self.last {
            let gap = at.saturating_sub(last).as_secs_f64() / f64::from(n.max(1));
            // Idle gaps (nothing to send) are not the link's rate.
            if gap < 4.0 * self.interval.as_secs_f64() {
                self.measured_interval_s = Some(match self.measured_interval_s {
                    Some(m) => m + MEASURED_WEIGHT * (gap - m),
                    None => gap,
                });
            }
        }
        self.last = Some(at + self.interval * n.saturating_sub(1));
        self.used += u64::from(n.max(1));
    }

    /// Commands per second the link really sustains while busy (a moving
    /// average over about the last ten), `None` before two commands.
    pub fn measured_per_s(&self) -> Option<f64> {
        self.measured_interval_s
            .filter(|m| *m > 0.0)
            .map(|m| 1.0 / m)
    }

    #[cfg(test)]
    pub(crate) fn used(&self) -> u64 {
        self.used
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn spaces_commands_by_the_interval() {
        let mut budget = CommandBudget::new(10.0);
        let t0 = Duration::from_millis(5);
        assert_eq!(budget.next_slot(t0), t0);
        budget.use_slot(t0);
        assert_eq!(budget.next_slot(t0), Duration::from_millis(105));
        assert_eq!(
            budget.next_slot(Duration::from_millis(300)),
            Duration::from_millis(300)
        );
        budget.use_slot(Duration::from_millis(105));
        assert_eq!(budget.used(), 2);
        // Three commands at once: the next goes three intervals later.
        budget.use_slots(Duration::from_millis(300), 3);
        assert_eq!(
            budget.next_slot(Duration::from_millis(310)),
            Duration::from_millis(600)
        );
        assert_eq!(budget.used(), 5);
        // Commands 125 ms apart on a 10/s budget: 8 per second really.
        let mut steady = CommandBudget::new(10.0);
        for k in 0..50u64 {
            steady.use_slot(Duration::from_millis(125 * k));
        }
        let measured = steady.measured_per_s().unwrap_or(0.0);
        assert!((measured - 8.0).abs() < 0.01, "{measured}");
    }
}

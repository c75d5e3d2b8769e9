//! Which exchange the driver makes next, inside the command budget (pure).
//!
//! The link carries about 10 ASCII commands per second (ptu-d46.md), fewer
//! than a 30 Hz controller would like to send, so the driver chooses:
//! 1. a halt, before anything else;
//! 2. else the axis whose wanted target differs most from what the unit was
//!    last sent, if by more than the deadband (a target that has not changed
//!    enough is not sent);
//! 3. else, if a poll is due, the position of the axis polled least recently.
//!
//! Commands are never silently dropped: a newer target for an axis replaces
//! one not yet sent (there is no point sending a target the controller no
//! longer wants), and every replacement is counted in `superseded`.

use std::time::Duration;

use crate::messages::{Axis, PtuCommand};
use crate::ptu::budget::CommandBudget;

/// An exchange with the unit.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Exchange {
    Halt,
    Move(Axis, i32),
    Poll(Axis),
}

#[derive(Debug, Clone, PartialEq)]
pub struct Scheduler {
    budget: CommandBudget,
    deadband_pos: i32,
    poll_interval: Duration,
    halt: bool,
    wanted: [Option<i32>; 2],
    sent: [Option<i32>; 2],
    last_poll: [Option<Duration>; 2],
    pub superseded: u64,
}

fn index(axis: Axis) -> usize {
    match axis {
        Axis::Pan => 0,
        Axis::Tilt => 1,
    }
}

const AXES: [Axis; 2] = [Axis::Pan, Axis::Tilt];

impl Scheduler {
    pub fn new(budget: CommandBudget, deadband_pos: i32, poll_interval: Duration) -> Scheduler {
        Scheduler {
            budget,
            deadband_pos,
            poll_interval,
            halt: false,
            wanted: [None; 2],
            sent: [None; 2],
            last_poll: [None; 2],
            superseded: 0,
        }
    }

    /// What the controller wants now.
    pub fn want(&mut self, command: PtuCommand) {
        match command {
            PtuCommand::Halt => {
                self.halt = true;
                self.wanted = [None; 2];
            }
            PtuCommand::Position { axis, position_pos } => {
                let slot = &mut self.wanted[index(axis)];
                if slot.is_some_and(|p| p != position_pos) {
                    self.superseded += 1;
                }
                *slot = Some(position_pos);
            }
        }
    }

    /// Forgets what the unit was sent (after a reconnection or a reboot the
    /// unit's state is unknown, so wanted targets go again).
    pub fn forget_sent(&mut self) {
        self.sent = [None; 2];
    }

    /// The next exchange and the time it may start (possibly later than
    /// `now`: the caller waits for it, or for a new wish, whichever is first).
    pub fn next(&self, now: Duration) -> Option<(Duration, Exchange)> {
        let slot = self.budget.next_slot(now);
        if self.halt {
            return Some((slot, Exchange::Halt));
        }
        let biggest = AXES
            .into_iter()
            .filter_map(|axis| {
                let wanted = self.wanted[index(axis)]?;
                let change = match self.sent[index(axis)] {
                    Some(sent) => (wanted - sent).abs(),
                    None => i32::MAX,
                };
                (change > self.deadband_pos || (change > 0 && self.sent[index(axis)].is_none()))
                    .then_some((change, axis, wanted))
            })
            .max_by_key(|(change, axis, _)| (*change, std::cmp::Reverse(index(*axis))));
        if let Some((_, axis, wanted)) = biggest {
            return Some((slot, Exchange::Move(axis, wanted)));
        }
        // None (never polled) sorts first.
        let oldest = AXES.into_iter().min_by_key(|a| self.last_poll[index(*a)])?;
        let last_any = self.last_poll.iter().flatten().max().copied();
        let due = last_any.map_or(Duration::ZERO, |t| t + self.poll_interval);
        Some((slot.max(due), Exchange::Poll(oldest)))
    }

    /// Records that `exchange` went at `at` (whatever the unit answered).
    pub fn done(&mut self, exchange: Exchange, at: Duration, accepted: bool) {
        self.budget.use_slot(at);
        match exchange {
            Exchange::Halt => self.halt = false,
            Exchange::Move(axis, position) => {
                if accepted {
                    self.sent[index(axis)] = Some(position);
                } else {
                    // Refused: the unit keeps its old target; do not retry it.
                    self.wanted[index(axis)] = self.sent[index(axis)];
                }
            }
            Exchange::Poll(axis) => self.last_poll[index(axis)] = Some(at),
        }
    }

    pub fn budget(&self) -> &CommandBudget {
        &self.budget
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn scheduler() -> Scheduler {
        Scheduler::new(CommandBudget::new(10.0), 2, Duration::from_millis(100))
    }

    fn ms(n: u64) -> Duration {
        Duration::from_millis(n)
    }

    #[test]
    fn halt_goes_first_and_clears_wanted_moves() {
        let mut s = scheduler();
        s.want(PtuCommand::Position {
            axis: Axis::Pan,
            position_pos: 500,
        });
        s.want(PtuCommand::Halt);
        assert_eq!(s.next(ms(0)).map(|n| n.1), Some(Exchange::Halt));
        s.done(Exchange::Halt, ms(0), true);
        assert!(!matches!(
            s.next(ms(100)).map(|n| n.1),
            Some(Exchange::Move(..))
        ));
    }

    #[test]
    fn the_axis_that_changed_most_goes_first_and_small_changes_wait() {
        let mut s = scheduler();
        s.want(PtuCommand::Position {
            axis: Axis::Pan,
            position_pos: 100,
        });
        s.want(PtuCommand::Position {
            axis: Axis::Tilt,
            position_pos: 10,
        });
        s.done(Exchange::Move(Axis::Pan, 100), ms(0), true);
        s.done(Exchange::Move(Axis::Tilt, 10), ms(100), true);
        s.want(PtuCommand::Position {
            axis: Axis::Pan,
            position_pos: 101,
        });
        s.want(PtuCommand::Position {
            axis: Axis::Tilt,
            position_pos: 40,
        });
        let (slot, exchange) = s.next(ms(150)).unwrap();
        assert_eq!((slot, exchange), (ms(200), Exchange::Move(Axis::Tilt, 40)));
        s.done(exchange, slot, true);
        // Pan moved by 1 < deadband 2: not sent; a poll instead.
        assert!(matches!(
            s.next(ms(300)).map(|n| n.1),
            Some(Exchange::Poll(_))
        ));
    }

    #[test]
    fn a_newer_target_supersedes_and_is_counted() {
        let mut s = scheduler();
        s.want(PtuCommand::Position {
            axis: Axis::Pan,
            position_pos: 100,
        });
        s.want(PtuCommand::Position {
            axis: Axis::Pan,
            position_pos: 300,
        });
        assert_eq!(s.superseded, 1);
        assert_eq!(
            s.next(ms(0)).map(|n| n.1),
            Some(Exchange::Move(Axis::Pan, 300))
        );
    }

    #[test]
    fn polls_alternate_axes_within_the_budget() {
        let mut s = scheduler();
        let mut t = ms(0);
        let mut polled = Vec::new();
        for _ in 0..6 {
            let (slot, exchange) = s.next(t).unwrap_or((t + ms(50), Exchange::Halt));
            if let Exchange::Poll(axis) = exchange {
                s.done(exchange, slot, true);
                polled.push(axis);
            }
            t = slot + ms(50);
        }
        assert!(polled.windows(2).all(|w| w[0] != w[1]), "{polled:?}");
    }
}

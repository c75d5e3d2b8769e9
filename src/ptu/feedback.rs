//! What a link tells the controller after an exchange (pure): the command
//! the unit accepted and when, the speeds in force, the positions it read.
//! Shared by the serial driver and the simulated link, so both say the same.

use crate::messages::{AppliedCommand, Axis, PtuCommand, PtuFeedback};
use crate::ptu::LinkStats;
use crate::ptu::driver::scheduler::{ControlMode, Exchange};

/// What the unit answered to a query exchange.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Reading {
    pub pan_pos: Option<i32>,
    pub tilt_pos: Option<i32>,
}

/// How an exchange ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Outcome {
    /// The unit accepted it (a query: answered it).
    Done(Reading),
    /// The unit, or the driver before sending, refused it.
    Refused,
    /// No answer, a bad answer, or a lost link: nothing is known.
    Failed,
}

/// The commands an exchange applies, in the order the unit applies them.
fn commands(exchange: Exchange) -> Vec<PtuCommand> {
    match exchange {
        Exchange::Halt => vec![PtuCommand::Halt],
        Exchange::Move(axis, position_pos) => vec![PtuCommand::Position { axis, position_pos }],
        Exchange::Speed(axis, speed_pos_s) => vec![PtuCommand::Velocity { axis, speed_pos_s }],
        Exchange::Speeds {
            pan_pos_s,
            tilt_pos_s,
        } => vec![
            PtuCommand::Velocity {
                axis: Axis::Pan,
                speed_pos_s: pan_pos_s,
            },
            PtuCommand::Velocity {
                axis: Axis::Tilt,
                speed_pos_s: tilt_pos_s,
            },
        ],
        Exchange::Mode(_) | Exchange::Poll(_) | Exchange::PollAll => Vec::new(),
    }
}

/// Limit events the unit reported: counted in the feedback (so the status,
/// the event stream and the recording see each one) and the statistics.
pub(crate) fn note_limit_events(axes: &[Axis], state: &mut PtuFeedback, stats: &mut LinkStats) {
    for axis in axes {
        stats.limit_events += 1;
        state.limit_events[usize::from(*axis == Axis::Tilt)] += 1;
    }
}

/// Updates the feedback and the statistics after `exchange` at `at_s`.
pub fn account(
    exchange: Exchange,
    at_s: f64,
    outcome: Outcome,
    state: &mut PtuFeedback,
    stats: &mut LinkStats,
) {
    let reading = match outcome {
        Outcome::Done(reading) => reading,
        Outcome::Refused => {
            if !matches!(exchange, Exchange::Poll(_) | Exchange::PollAll) {
                stats.commands_refused += 1;
                state.commands_refused += 1;
            }
            return;
        }
        Outcome::Failed => return,
    };
    match exchange {
        Exchange::Poll(_) | Exchange::PollAll => {
            stats.polls += 1;
            if let Some(p) = reading.pan_pos {
                state.pan_pos = p;
            }
            if let Some(p) = reading.tilt_pos {
                state.tilt_pos = p;
            }
            state.read_at_s = at_s;
        }
        Exchange::Mode(mode) => {
            stats.mode_switches += 1;
            if mode == ControlMode::Independent {
                // Leaving CV stops an axis still driven by a speed.
                state.set_speed(Axis::Pan, 0, at_s);
                state.set_speed(Axis::Tilt, 0, at_s);
            }
        }
        _ => {
            stats.commands_applied += 1;
            state.commands_applied += 1;
            for command in commands(exchange) {
                match command {
                    PtuCommand::Velocity { axis, speed_pos_s } => {
                        state.set_speed(axis, speed_pos_s, at_s)
                    }
                    PtuCommand::Halt => {
                        state.set_speed(Axis::Pan, 0, at_s);
                        state.set_speed(Axis::Tilt, 0, at_s);
                    }
                    PtuCommand::Position { .. } => {}
                }
                state.last_applied = Some(AppliedCommand { command, at_s });
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_combined_command_sets_both_speeds_at_its_apply_time() {
        let mut state = PtuFeedback::initial(true);
        let mut stats = LinkStats::default();
        let speeds = Exchange::Speeds {
            pan_pos_s: -300,
            tilt_pos_s: 120,
        };
        account(
            speeds,
            1.25,
            Outcome::Done(Reading::default()),
            &mut state,
            &mut stats,
        );
        assert_eq!(state.speed(Axis::Pan), (-300, Some(1.25)));
        assert_eq!(state.speed(Axis::Tilt), (120, Some(1.25)));
        assert_eq!(state.commands_applied, 1);
        assert_eq!(
            state.last_applied.map(|a| a.command),
            Some(PtuCommand::Velocity {
                axis: Axis::Tilt,
                speed_pos_s: 120
            })
        );
        account(
            Exchange::Halt,
            2.0,
            Outcome::Done(Reading::default()),
            &mut state,
            &mut stats,
        );
        assert_eq!(state.speed(Axis::Pan), (0, Some(2.0)));
        account(
            Exchange::Speed(Axis::Pan, 50),
            2.1,
            Outcome::Refused,
            &mut state,
            &mut stats,
        );
        assert_eq!(state.speed(Axis::Pan), (0, Some(2.0)));
        assert_eq!((stats.commands_applied, stats.commands_refused), (2, 1));
    }

    #[test]
    fn a_poll_updates_what_it_read_and_when() {
        let mut state = PtuFeedback::initial(true);
        let mut stats = LinkStats::default();
        let reading = Reading {
            pan_pos: Some(17),
            tilt_pos: None,
        };
        account(
            Exchange::Poll(Axis::Pan),
            0.5,
            Outcome::Done(reading),
            &mut state,
            &mut stats,
        );
        assert_eq!(
            (state.pan_pos, state.tilt_pos, state.read_at_s),
            (17, 0, 0.5)
        );
        assert_eq!((stats.polls, state.commands_applied), (1, 0));
    }
}

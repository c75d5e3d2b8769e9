//! Which exchange a PTU link makes next, inside the command budget (pure).
//!
//! The link carries about 10 ASCII or 30 binary commands per second
//! (ptu-d46.md), fewer than a 30 Hz controller would like to send for two
//! axes and its position polls, so the link chooses, at each slot:
//! 1. a halt, before anything else;
//! 2. a control-mode switch (`CI` / `CV`) when the wishes need the other
//!    mode; the unit has one mode for both axes, so a wish of one kind
//!    supersedes a wish of the other kind on the other axis. A switch costs
//!    commands: `CV` one, `CI` three (the desired speeds are written back to
//!    the move speed, because in `CV` the same register held signed speeds);
//! 3. a forced poll when `poll_every_commands` commands went without one,
//!    so feedback keeps coming while the controller changes its wishes
//!    every frame;
//! 4. else the axis whose wish differs most from what the unit was last
//!    sent, if by more than the deadband (ties: the axis sent least
//!    recently). With combined commands (binary 234) both speeds go in one
//!    command;
//! 5. else, if a poll is due, the positions (both at once with the binary
//!    four-value query 223, else the axis polled least recently).
//!
//! Wishes are coalesced per axis, latest wins: a wish replaced before it was
//! sent is counted in `superseded`, never queued. Speeds are bounded before
//! they are kept: above the upper speed to the upper speed, a non-zero speed
//! below the unit's lower speed bound to 0 (the unit refuses such a speed;
//! a stepper cannot run slower), each counted in `bounded`.

use std::time::Duration;

use crate::config::PtuConfig;
use crate::messages::{Axis, PtuCommand};
use crate::ptu::budget::CommandBudget;

/// The unit's control mode.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum ControlMode {
    /// `CI`: position targets with unsigned move speeds.
    Independent,
    /// `CV`: pure velocity, signed speeds.
    Velocity,
}

/// An exchange with the unit.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Exchange {
    Halt,
    Mode(ControlMode),
    Move(Axis, i32),
    Speed(Axis, i32),
    /// Both signed speeds in one command (binary 234).
    Speeds {
        pan_pos_s: i32,
        tilt_pos_s: i32,
    },
    Poll(Axis),
    /// Both positions and both speeds in one query (binary 223).
    PollAll,
}

impl Exchange {
    /// Commands of the budget the exchange takes.
    pub fn cost(&self) -> u32 {
        match self {
            Exchange::Mode(ControlMode::Independent) => 3,
            _ => 1,
        }
    }
}

/// What an axis should do.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum Wish {
    Position(i32),
    Velocity(i32),
}

impl Wish {
    fn mode(self) -> ControlMode {
        match self {
            Wish::Position(_) => ControlMode::Independent,
            Wish::Velocity(_) => ControlMode::Velocity,
        }
    }
}

/// How the link may spend its budget.
#[derive(Debug, Clone, PartialEq)]
pub struct SchedulerSettings {
    /// Positions a target must change by to be sent again.
    pub(crate) deadband_pos: i32,
    /// Positions/s a speed must change by to be sent again (a change to 0
    /// always goes).
    pub(crate) deadband_speed_pos_s: i32,
    /// With nothing to send, positions are polled this often.
    pub(crate) poll_interval: Duration,
    /// At most this many commands go between two polls.
    pub(crate) poll_every_commands: u32,
    /// Combined binary commands (234, 223) are available.
    pub(crate) combined: bool,
    /// The unit's upper and lower speed bounds, positions/s.
    pub(crate) max_speed_pos_s: i32,
    pub(crate) min_speed_pos_s: i32,
}

impl SchedulerSettings {
    /// The settings of a link to `unit` in the ASCII or the binary protocol.
    pub fn for_unit(unit: &PtuConfig, binary: bool) -> SchedulerSettings {
        let per_s = unit.budget_per_s(binary);
        SchedulerSettings {
            deadband_pos: DEADBAND_POS,
            deadband_speed_pos_s: DEADBAND_SPEED_POS_S,
            // Idle, polls take every other slot, so a new command waits
            // for one poll at most.
            poll_interval: Duration::from_secs_f64(2.0 / per_s),
            poll_every_commands: POLL_EVERY_COMMANDS,
            combined: binary,
            max_speed_pos_s: i32::try_from(unit.max_speed_pos_s).unwrap_or(i32::MAX),
            min_speed_pos_s: i32::try_from(unit.min_speed_pos_s).unwrap_or(i32::MAX),
        }
    }
}

/// Positions a target must change by to be sent again.
pub(crate) const DEADBAND_POS: i32 = 2;
/// Positions/s a speed must change by to be sent again: 2 pos/s is 0.1
/// deg/s on the seed's unit, below what a frame's error can tell.
pub(crate) const DEADBAND_SPEED_POS_S: i32 = 2;
/// A poll after at most ten commands: in binary at 30 commands/s that is
/// speeds for both axes at 27 Hz and all positions and speeds at 3 Hz. The
/// controller integrates the speeds the unit accepted (`control::head_model`),
/// so a poll only corrects that model's drift, while every slot a poll takes
/// from a 30 Hz pursuit loses that frame's acceleration: with a poll every
/// third command the 0.9 Hz sinusoid of 7.3 was not held by pursuit alone
/// (README, tracking figures).
pub const POLL_EVERY_COMMANDS: u32 = 10;

#[derive(Debug, Clone, PartialEq)]
pub struct Scheduler {
    budget: CommandBudget,
    settings: SchedulerSettings,
    halt: bool,
    wanted: [Option<Wish>; 2],
    sent: [Option<Wish>; 2],
    sent_at: [Option<Duration>; 2],
    /// The unit's mode, when known.
    mode: Option<ControlMode>,
    last_poll: [Option<Duration>; 2],
    commands_since_poll: u32,
    /// Wishes replaced before they were sent.
    pub superseded: u64,
    /// Speeds bounded to what the unit accepts.
    pub bounded: u64,
}

fn other(axis: Axis) -> Axis {
    match axis {
        Axis::Pan => Axis::Tilt,
        Axis::Tilt => Axis::Pan,
    }
}

const AXES: [Axis; 2] = [Axis::Pan, Axis::Tilt];

impl Scheduler {
    /// A scheduler for a unit just initialised (in `CI`, nothing sent).
    pub fn new(budget: CommandBudget, settings: SchedulerSettings) -> Scheduler {
        Scheduler {
            budget,
            settings,
            halt: false,
            wanted: [None; 2],
            sent: [None; 2],
            sent_at: [None; 2],
            mode: Some(ControlMode::Independent),
            last_poll: [None; 2],
            commands_since_poll: 0,
            superseded: 0,
            bounded: 0,
        }
    }

    /// A new link (another protocol, another budget): wishes are kept.
    pub(crate) fn set_link(&mut self, budget: CommandBudget, settings: SchedulerSettings) {
        self.budget = budget;
        self.settings = settings;
    }

    /// What the controller wants now.
    pub fn want(&mut self, command: PtuCommand) {
        let (axis, wish) = match command {
            PtuCommand::Halt => {
                self.halt = true;
                self.wanted = [None; 2];
                return;
            }
            PtuCommand::Position { axis, position_pos } => (axis, Wish::Position(position_pos)),
            PtuCommand::Velocity { axis, speed_pos_s } => {
                (axis, Wish::Velocity(self.bound_speed(speed_pos_s)))
            }
        };
        let mine = axis.index();
        if self.wanted[mine].is_some_and(|w| w != wish && self.sent[mine] != Some(w)) {
            self.superseded += 1;
        }
        self.wanted[mine] = Some(wish);
        // One mode for both axes: the other axis' wish of the other kind is moot.
        let theirs = other(axis).index();
        if self.wanted[theirs].is_some_and(|w| w.mode() != wish.mode()) {
            if self.wanted[theirs] != self.sent[theirs] {
                self.superseded += 1;
            }
            self.wanted[theirs] = None;
        }
    }

    fn bound_speed(&mut self, speed: i32) -> i32 {
        let (max, min) = (self.settings.max_speed_pos_s, self.settings.min_speed_pos_s);
        let bounded = if speed.unsigned_abs() > max.unsigned_abs() {
            speed.signum() * max
        } else if speed != 0 && speed.unsigned_abs() < min.unsigned_abs() {
            0
        } else {
            speed
        };
        if bounded != speed {
            self.bounded += 1;
        }
        bounded
    }

    /// Forgets the speeds the controller wanted (a halt and position
    /// targets stay wanted): after the link was lost, a speed wished for a
    /// unit that could not be heard must not drive it when it comes back
    /// (the tracking controller wishes again every frame); a position
    /// target is inside the soft limits, and the scan controller waits for it.
    pub(crate) fn drop_speed_wishes(&mut self) {
        for wish in &mut self.wanted {
            if matches!(wish, Some(Wish::Velocity(_))) {
                *wish = None;
            }
        }
    }

    /// Forgets what the unit was sent: after a reconnection or a reboot the
    /// unit has been initialised again (in `CI`), so wanted targets go again.
    pub(crate) fn forget_sent(&mut self) {
        self.sent = [None; 2];
        self.mode = Some(ControlMode::Independent);
    }

    /// Whether `axis` has a wish the unit has not been sent yet, and how far
    /// it is from what was sent (`u64::MAX`: nothing comparable was sent).
    fn change(&self, axis: Axis) -> Option<(u64, Wish)> {
        let wanted = self.wanted[axis.index()]?;
        if wanted.mode() != self.mode? {
            return None;
        }
        let sent = self.sent[axis.index()];
        let change = match (wanted, sent) {
            (Wish::Position(w), Some(Wish::Position(s))) => {
                let d = u64::from(w.abs_diff(s));
                (d > self.settings.deadband_pos.unsigned_abs().into()).then_some(d)
            }
            (Wish::Velocity(w), Some(Wish::Velocity(s))) => {
                let d = u64::from(w.abs_diff(s));
                let big = d > self.settings.deadband_speed_pos_s.unsigned_abs().into();
                (big || (w == 0 && s != 0)).then_some(d)
            }
            _ => Some(u64::MAX),
        }?;
        Some((change, wanted))
    }

    /// The next exchange and the time it may start (possibly later than
    /// `now`: the caller waits for it, or for a new wish, whichever is first).
    pub fn next(&self, now: Duration) -> Option<(Duration, Exchange)> {
        let slot = self.budget.next_slot(now);
        if self.halt {
            return Some((slot, Exchange::Halt));
        }
        if let Some(mode) = self
            .wanted
            .iter()
            .flatten()
            .map(|w| w.mode())
            .find(|m| Some(*m) != self.mode)
        {
            return Some((slot, Exchange::Mode(mode)));
        }
        let command = self.next_command();
        if command.is_some() && self.commands_since_poll < self.settings.poll_every_commands {
            return command.map(|c| (slot, c));
        }
        let poll = self.next_poll();
        if command.is_some() {
            // A poll is overdue: it goes now, the command in the next slot.
            return Some((slot, poll));
        }
        let last_any = self.last_poll.iter().flatten().max().copied();
        let due = last_any.map_or(Duration::ZERO, |t| t + self.settings.poll_interval);
        Some((slot.max(due), poll))
    }

    fn next_command(&self) -> Option<Exchange> {
        let changes = AXES.map(|axis| self.change(axis));
        if self.settings.combined && self.mode == Some(ControlMode::Velocity) {
            if changes.iter().any(Option::is_some) {
                let speed = |axis: Axis| match self.wanted[axis.index()].or(self.sent[axis.index()])
                {
                    Some(Wish::Velocity(v)) => v,
                    _ => 0,
                };
                return Some(Exchange::Speeds {
                    pan_pos_s: speed(Axis::Pan),
                    tilt_pos_s: speed(Axis::Tilt),
                });
            }
            return None;
        }
        let (_, axis, wish) = AXES
            .into_iter()
            .zip(changes)
            .filter_map(|(axis, change)| change.map(|(d, wish)| (d, axis, wish)))
            // Biggest change first; on a tie, the axis sent least recently.
            .max_by_key(|(d, axis, _)| {
                (
                    *d,
                    std::cmp::Reverse(self.sent_at[axis.index()]),
                    std::cmp::Reverse(axis.index()),
                )
            })?;
        Some(match wish {
            Wish::Position(p) => Exchange::Move(axis, p),
            Wish::Velocity(v) => Exchange::Speed(axis, v),
        })
    }

    fn next_poll(&self) -> Exchange {
        if self.settings.combined {
            return Exchange::PollAll;
        }
        // None (never polled) sorts first.
        match AXES.into_iter().min_by_key(|a| self.last_poll[a.index()]) {
            Some(axis) => Exchange::Poll(axis),
            None => Exchange::Poll(Axis::Pan),
        }
    }

    /// Records that `exchange` went at `at` (whatever the unit answered).
    pub fn done(&mut self, exchange: Exchange, at: Duration, accepted: bool) {
        self.budget.use_slots(at, exchange.cost());
        let sent = |s: &mut Scheduler, axis: Axis, wish: Wish| {
            let i = axis.index();
            if accepted {
                s.sent[i] = Some(wish);
                s.sent_at[i] = Some(at);
            } else {
                // Refused: the unit keeps what it had; do not retry the wish.
                s.wanted[i] = s.sent[i];
            }
        };
        match exchange {
            Exchange::Halt => {
                self.halt = false;
                // Stopped: a speed in force is 0; a position target is gone.
                self.sent = match self.mode {
                    Some(ControlMode::Velocity) => [Some(Wish::Velocity(0)); 2],
                    _ => [None; 2],
                };
            }
            Exchange::Mode(mode) => {
                if accepted {
                    self.mode = Some(mode);
                    self.sent = [None; 2];
                } else {
                    self.mode = None;
                }
            }
            Exchange::Move(axis, p) => sent(self, axis, Wish::Position(p)),
            Exchange::Speed(axis, v) => sent(self, axis, Wish::Velocity(v)),
            Exchange::Speeds {
                pan_pos_s,
                tilt_pos_s,
            } => {
                sent(self, Axis::Pan, Wish::Velocity(pan_pos_s));
                sent(self, Axis::Tilt, Wish::Velocity(tilt_pos_s));
            }
            Exchange::Poll(axis) => self.last_poll[axis.index()] = Some(at),
            Exchange::PollAll => self.last_poll = [Some(at); 2],
        }
        if matches!(exchange, Exchange::Poll(_) | Exchange::PollAll) {
            self.commands_since_poll = 0;
        } else {
            self.commands_since_poll = self.commands_since_poll.saturating_add(exchange.cost());
        }
    }

    pub fn budget(&self) -> &CommandBudget {
        &self.budget
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn settings(combined: bool) -> SchedulerSettings {
        SchedulerSettings {
            deadband_pos: 2,
            deadband_speed_pos_s: 2,
            poll_interval: Duration::from_millis(200),
            poll_every_commands: 3,
            combined,
            max_speed_pos_s: 2902,
            min_speed_pos_s: 31,
        }
    }

    fn scheduler() -> Scheduler {
        Scheduler::new(CommandBudget::new(10.0), settings(false))
    }

    fn ms(n: u64) -> Duration {
        Duration::from_millis(n)
    }

    fn position(axis: Axis, position_pos: i32) -> PtuCommand {
        PtuCommand::Position { axis, position_pos }
    }

    fn velocity(axis: Axis, speed_pos_s: i32) -> PtuCommand {
        PtuCommand::Velocity { axis, speed_pos_s }
    }

    /// Runs the scheduler from `from` to `until`, each exchange accepted,
    /// with `wishes` given before each slot; returns what went and when.
    fn run(
        s: &mut Scheduler,
        from: Duration,
        until: Duration,
        mut wishes: impl FnMut(Duration, &mut Scheduler),
    ) -> Vec<(Duration, Exchange)> {
        let mut t = from;
        let mut out = Vec::new();
        while t < until {
            wishes(t, s);
            match s.next(t) {
                Some((slot, exchange)) if slot <= t => {
                    s.done(exchange, t, true);
                    out.push((t, exchange));
                }
                _ => {}
            }
            t += ms(1);
        }
        out
    }

    #[test]
    fn halt_goes_first_and_clears_wanted_moves() {
        let mut s = scheduler();
        s.want(position(Axis::Pan, 500));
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
        s.want(position(Axis::Pan, 100));
        s.want(position(Axis::Tilt, 10));
        s.done(Exchange::Move(Axis::Pan, 100), ms(0), true);
        s.done(Exchange::Move(Axis::Tilt, 10), ms(100), true);
        s.want(position(Axis::Pan, 101));
        s.want(position(Axis::Tilt, 40));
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
        s.want(position(Axis::Pan, 100));
        s.want(position(Axis::Pan, 300));
        assert_eq!(s.superseded, 1);
        assert_eq!(
            s.next(ms(0)).map(|n| n.1),
            Some(Exchange::Move(Axis::Pan, 300))
        );
    }

    #[test]
    fn polls_alternate_axes_within_the_budget() {
        let mut s = scheduler();
        let went = run(&mut s, ms(0), ms(2000), |_, _| {});
        let polled: Vec<Axis> = went
            .iter()
            .filter_map(|(_, e)| match e {
                Exchange::Poll(axis) => Some(*axis),
                _ => None,
            })
            .collect();
        assert!(polled.len() >= 9, "{polled:?}");
        assert!(polled.windows(2).all(|w| w[0] != w[1]), "{polled:?}");
        assert!(went.windows(2).all(|w| w[1].0 - w[0].0 >= ms(100)));
    }

    #[test]
    fn a_speed_switches_the_unit_to_velocity_mode_first() {
        let mut s = scheduler();
        s.want(velocity(Axis::Pan, -700));
        assert_eq!(
            s.next(ms(0)),
            Some((ms(0), Exchange::Mode(ControlMode::Velocity)))
        );
        s.done(Exchange::Mode(ControlMode::Velocity), ms(0), true);
        assert_eq!(
            s.next(ms(0)),
            Some((ms(100), Exchange::Speed(Axis::Pan, -700)))
        );
        s.done(Exchange::Speed(Axis::Pan, -700), ms(100), true);
        // Back to a position: CI costs three commands (CI, PS, TS).
        s.want(position(Axis::Tilt, 300));
        assert_eq!(
            s.next(ms(100)),
            Some((ms(200), Exchange::Mode(ControlMode::Independent)))
        );
        s.done(Exchange::Mode(ControlMode::Independent), ms(200), true);
        // Five commands without a poll: the poll is overdue and goes first.
        assert_eq!(s.next(ms(200)), Some((ms(500), Exchange::Poll(Axis::Pan))));
        s.done(Exchange::Poll(Axis::Pan), ms(500), true);
        assert_eq!(
            s.next(ms(500)),
            Some((ms(600), Exchange::Move(Axis::Tilt, 300)))
        );
    }

    #[test]
    fn a_wish_of_the_other_kind_supersedes_the_other_axis() {
        let mut s = scheduler();
        s.want(position(Axis::Tilt, 300));
        s.want(velocity(Axis::Pan, 500));
        assert_eq!(s.superseded, 1);
        s.done(Exchange::Mode(ControlMode::Velocity), ms(0), true);
        let went = run(&mut s, ms(1), ms(1000), |_, _| {});
        assert!(
            !went.iter().any(|(_, e)| matches!(e, Exchange::Move(..))),
            "{went:?}"
        );
    }

    #[test]
    fn speeds_are_bounded_and_zero_always_goes() {
        let mut s = scheduler();
        s.done(Exchange::Mode(ControlMode::Velocity), ms(0), true);
        s.want(velocity(Axis::Pan, 5000));
        assert_eq!(
            s.next(ms(0)).map(|n| n.1),
            Some(Exchange::Speed(Axis::Pan, 2902))
        );
        s.want(velocity(Axis::Pan, -20));
        assert_eq!(
            s.next(ms(0)).map(|n| n.1),
            Some(Exchange::Speed(Axis::Pan, 0))
        );
        assert_eq!(s.bounded, 2);
        s.want(velocity(Axis::Tilt, 1));
        s.done(Exchange::Speed(Axis::Tilt, 0), ms(0), true);
        s.done(Exchange::Speed(Axis::Pan, 2), ms(100), true);
        s.done(Exchange::PollAll, ms(200), true);
        s.want(velocity(Axis::Pan, 0));
        // |0 - 2| is within the deadband, but a stop always goes.
        assert_eq!(
            s.next(ms(300)).map(|n| n.1),
            Some(Exchange::Speed(Axis::Pan, 0))
        );
    }

    #[test]
    fn binary_sends_both_speeds_in_one_command_and_polls_all() {
        let mut s = Scheduler::new(CommandBudget::new(30.0), settings(true));
        s.done(Exchange::Mode(ControlMode::Velocity), ms(0), true);
        s.want(velocity(Axis::Tilt, 400));
        assert_eq!(
            s.next(ms(0)).map(|n| n.1),
            Some(Exchange::Speeds {
                pan_pos_s: 0,
                tilt_pos_s: 400
            })
        );
        s.want(velocity(Axis::Pan, -900));
        assert_eq!(
            s.next(ms(0)).map(|n| n.1),
            Some(Exchange::Speeds {
                pan_pos_s: -900,
                tilt_pos_s: 400
            })
        );
        let went = run(&mut s, ms(1), ms(400), |_, _| {});
        assert!(
            went.iter().any(|(_, e)| *e == Exchange::PollAll),
            "{went:?}"
        );
    }

    /// A 30 Hz controller that changes both speeds every frame: no stale wish
    /// ever goes, polls keep coming, the budget holds, both axes get turns.
    fn thirty_hz_speeds(combined: bool, per_s: f64) -> Vec<(Duration, Exchange)> {
        let mut s = Scheduler::new(CommandBudget::new(per_s), settings(combined));
        s.done(Exchange::Mode(ControlMode::Velocity), ms(0), true);
        let mut frame = 0u64;
        let frame_ms = |f: u64| f * 1000 / 30;
        let went = run(&mut s, ms(0), ms(3000), |t, s| {
            while ms(frame_ms(frame)) <= t {
                let k = i32::try_from(frame).unwrap_or(0);
                s.want(velocity(Axis::Pan, 100 + 10 * k));
                s.want(velocity(Axis::Tilt, -100 - 7 * k));
                frame += 1;
            }
        });
        let interval = Duration::from_secs_f64(1.0 / per_s);
        for pair in went.windows(2) {
            let (t0, e0) = pair[0];
            assert!(pair[1].0 - t0 >= interval * e0.cost(), "{pair:?}");
        }
        for (t, e) in &went {
            // What goes is the latest wish of its frame, never an older one.
            let latest = frame_ms_inverse(*t);
            let k = i32::try_from(latest).unwrap_or(0);
            match *e {
                Exchange::Speed(Axis::Pan, v) => assert_eq!(v, 100 + 10 * k),
                Exchange::Speed(Axis::Tilt, v) => assert_eq!(v, -100 - 7 * k),
                Exchange::Speeds {
                    pan_pos_s,
                    tilt_pos_s,
                } => assert_eq!((pan_pos_s, tilt_pos_s), (100 + 10 * k, -100 - 7 * k)),
                _ => {}
            }
        }
        went
    }

    /// The last frame whose wishes were given by time `t` (frames at 1000/30 ms).
    fn frame_ms_inverse(t: Duration) -> u64 {
        let t = t.as_millis() as u64;
        (0..).take_while(|f| f * 1000 / 30 <= t).last().unwrap_or(0)
    }

    #[test]
    fn ascii_at_ten_per_second_shares_the_budget_fairly() {
        let went = thirty_hz_speeds(false, 10.0);
        let count = |f: &dyn Fn(&Exchange) -> bool| went.iter().filter(|(_, e)| f(e)).count();
        let pan = count(&|e| matches!(e, Exchange::Speed(Axis::Pan, _)));
        let tilt = count(&|e| matches!(e, Exchange::Speed(Axis::Tilt, _)));
        let polls = count(&|e| matches!(e, Exchange::Poll(_)));
        assert!(went.len() <= 31, "{}", went.len());
        assert!(pan.abs_diff(tilt) <= 1, "pan {pan}, tilt {tilt}");
        assert!(polls >= 6, "{polls} polls");
    }

    #[test]
    fn binary_at_thirty_per_second_sends_both_axes_three_frames_in_four() {
        let went = thirty_hz_speeds(true, 30.0);
        let speeds = went
            .iter()
            .filter(|(_, e)| matches!(e, Exchange::Speeds { .. }))
            .count();
        let polls = went.iter().filter(|(_, e)| *e == Exchange::PollAll).count();
        // 90 slots in 3 s: a poll after every 3 commands.
        assert!((66..=69).contains(&speeds), "{speeds} combined commands");
        assert!((21..=24).contains(&polls), "{polls} polls");
    }
}

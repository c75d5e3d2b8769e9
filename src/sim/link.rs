//! The simulated PTU link: what the serial driver does, against a [`SimPtu`].
//!
//! It runs the serial driver's [`Scheduler`] inside the unit's command
//! budget, as the real driver must: wishes are coalesced per axis (latest
//! wins, never queued stale), mode switches and polls take their slots, and
//! what the controller learns of the head comes at the rate the real link
//! allows, not from the simulator's insides. The simulated unit has the
//! binary protocol, so `ptu.protocol = "auto"` or `"binary"` gives the
//! binary budget and combined commands, `"ascii"` the ASCII ones: the
//! configuration alone decides, as on the real link.
//!
//! Channel policy: commands arrive on a bounded `mpsc` and are taken at once
//! (the scheduler coalesces them, counting what it replaced); feedback goes
//! out on a `watch`: only the newest state matters.
//!
//! On stop the link halts the unit (`H`), as the real driver does.
//!
//! [`SimPtu`]: crate::ptu::motion::unit::SimPtu

use std::time::Duration;

use tokio::sync::{mpsc, watch};
use tokio_util::sync::CancellationToken;

use crate::clock::{Clock, seconds};
use crate::config::{PtuConfig, PtuProtocol};
use crate::messages::{Axis, LinkProtocol, PtuCommand, PtuFeedback, SideIndex};
use crate::ptu::LinkStats;
use crate::ptu::budget::CommandBudget;
use crate::ptu::driver::scheduler::{ControlMode, Exchange, Scheduler, SchedulerSettings};
use crate::ptu::feedback::{Outcome, Reading, account};
use crate::sim::scene::SharedScene;

pub(crate) struct SimLinkTask {
    pub(crate) side: SideIndex,
    pub(crate) clock: Clock,
    /// The unit: speed bounds, protocol and budgets.
    pub(crate) unit: PtuConfig,
    pub(crate) scene: SharedScene,
    pub(crate) commands: mpsc::Receiver<PtuCommand>,
    pub(crate) feedback: watch::Sender<PtuFeedback>,
    pub(crate) cancel: CancellationToken,
}

impl SimLinkTask {
    pub(crate) async fn run(mut self) -> LinkStats {
        let mut stats = LinkStats::default();
        let binary = self.unit.protocol != PtuProtocol::Ascii;
        let mut state = self.initial_feedback(binary);
        let mut scheduler = Scheduler::new(
            CommandBudget::new(state.commands_per_s),
            SchedulerSettings::for_unit(&self.unit, binary),
        );
        self.feedback.send_replace(state);
        // `next` is never None: a poll is always possible.
        while let Some((at, exchange)) = scheduler.next(self.clock.now()) {
            tokio::select! {
                biased;
                _ = self.cancel.cancelled() => break,
                command = self.commands.recv() => match command {
                    Some(command) => scheduler.want(command),
                    None => break,
                },
                _ = self.clock.sleep_until(at) => {
                    let at = self.clock.now();
                    let outcome = self.perform(exchange, at, &state);
                    scheduler.done(exchange, at, matches!(outcome, Outcome::Done(_)));
                    account(exchange, seconds(at), outcome, &mut state, &mut stats);
                    state.measured_commands_per_s =
                        scheduler.budget().measured_per_s().unwrap_or(0.0);
                    self.feedback.send_replace(state);
                }
            }
        }
        // Shutdown: halt the unit, whatever was in flight.
        let at = self.clock.now();
        let outcome = self.perform(Exchange::Halt, at, &state);
        account(Exchange::Halt, seconds(at), outcome, &mut state, &mut stats);
        stats.halted_on_stop = state.last_applied.map(|a| a.command) == Some(PtuCommand::Halt);
        stats
    }

    fn initial_feedback(&self, binary: bool) -> PtuFeedback {
        let (pan_pos, tilt_pos) = self.scene.lock().positions(self.side, Duration::ZERO);
        PtuFeedback {
            pan_pos,
            tilt_pos,
            protocol: if binary {
                LinkProtocol::Binary
            } else {
                LinkProtocol::Ascii
            },
            commands_per_s: self.unit.budget_per_s(binary),
            ..PtuFeedback::initial(true)
        }
    }

    fn perform(&self, exchange: Exchange, at: Duration, state: &PtuFeedback) -> Outcome {
        let mut scene = self.scene.lock();
        let mut apply = |command: PtuCommand| match scene.apply(self.side, at, &command) {
            Ok(()) => true,
            Err(refusal) => {
                tracing::warn!(
                    side = self.side,
                    ?command,
                    "PTU refused the command: {refusal}"
                );
                false
            }
        };
        let done = |ok: bool| {
            if ok {
                Outcome::Done(Reading::default())
            } else {
                Outcome::Refused
            }
        };
        match exchange {
            Exchange::Halt => done(apply(PtuCommand::Halt)),
            // The model switches mode with the first command of the other
            // kind; leaving CV stops what a speed still drives, as on the unit.
            Exchange::Mode(ControlMode::Independent) => {
                for axis in [Axis::Pan, Axis::Tilt] {
                    if state.speed(axis).0 != 0 {
                        apply(PtuCommand::Velocity {
                            axis,
                            speed_pos_s: 0,
                        });
                    }
                }
                done(true)
            }
            Exchange::Mode(ControlMode::Velocity) => done(true),
            Exchange::Move(axis, position_pos) => {
                done(apply(PtuCommand::Position { axis, position_pos }))
            }
            Exchange::Speed(axis, speed_pos_s) => {
                done(apply(PtuCommand::Velocity { axis, speed_pos_s }))
            }
            Exchange::Speeds {
                pan_pos_s,
                tilt_pos_s,
            } => {
                let pan = apply(PtuCommand::Velocity {
                    axis: Axis::Pan,
                    speed_pos_s: pan_pos_s,
                });
                let tilt = apply(PtuCommand::Velocity {
                    axis: Axis::Tilt,
                    speed_pos_s: tilt_pos_s,
                });
                done(pan && tilt)
            }
            Exchange::Poll(axis) => {
                let (pan, tilt) = scene.positions(self.side, at);
                Outcome::Done(match axis {
                    Axis::Pan => Reading {
                        pan_pos: Some(pan),
                        tilt_pos: None,
                    },
                    Axis::Tilt => Reading {
                        pan_pos: None,
                        tilt_pos: Some(tilt),
                    },
                })
            }
            Exchange::PollAll => {
                let (pan, tilt) = scene.positions(self.side, at);
                Outcome::Done(Reading {
                    pan_pos: Some(pan),
                    tilt_pos: Some(tilt),
                })
            }
        }
    }
}

//! The simulated PTU link: what the serial driver does, against a [`SimPtu`].
//!
//! It spends the unit's command budget (`CommandBudget`) as the real driver
//! must: commands first, and in the slots left over it polls the positions
//! (pan and tilt in turn), so that what the controller learns of the head comes
//! at the rate the real link allows, not from the simulator's insides.
//!
//! Channel policy: commands arrive on a bounded `mpsc` and are never dropped;
//! a controller that sends faster than the budget waits (back-pressure).
//! Feedback goes out on a `watch`: only the newest state matters.
//!
//! On stop the link halts the unit (`H`), as the real driver does.
//!
//! [`SimPtu`]: crate::sim::ptu_unit::SimPtu

use std::time::Duration;

use tokio::sync::{mpsc, watch};
use tokio_util::sync::CancellationToken;

use crate::clock::{Clock, seconds};
use crate::messages::{AppliedCommand, PtuCommand, PtuFeedback, SideIndex};
use crate::ptu::LinkStats;
use crate::ptu::budget::CommandBudget;
use crate::sim::scene::SharedScene;

pub struct SimLinkTask {
    pub side: SideIndex,
    pub clock: Clock,
    pub budget: CommandBudget,
    pub scene: SharedScene,
    pub commands: mpsc::Receiver<PtuCommand>,
    pub feedback: watch::Sender<PtuFeedback>,
    pub cancel: CancellationToken,
}

/// Which axis the next poll reads.
#[derive(Clone, Copy)]
enum PollTurn {
    Pan,
    Tilt,
}

impl SimLinkTask {
    pub async fn run(mut self) -> LinkStats {
        let mut stats = LinkStats::default();
        let mut state = self.initial_feedback();
        let mut turn = PollTurn::Pan;
        // Polls use at most every other slot, so commands never queue behind
        // more than one of them.
        let poll_every = self.budget.interval() * 2;
        let mut next_poll = Duration::ZERO;
        loop {
            tokio::select! {
                biased;
                _ = self.cancel.cancelled() => break,
                command = self.commands.recv() => match command {
                    Some(command) => self.send(command, &mut state, &mut stats).await,
                    None => break,
                },
                _ = self.clock.sleep_until(next_poll) => {
                    self.poll(turn, &mut state, &mut stats).await;
                    turn = match turn { PollTurn::Pan => PollTurn::Tilt, PollTurn::Tilt => PollTurn::Pan };
                    next_poll = self.clock.now() + poll_every;
                }
            }
        }
        // Shutdown: halt the unit, whatever was in flight.
        self.send(PtuCommand::Halt, &mut state, &mut stats).await;
        stats.halted_on_stop = state.last_applied.map(|a| a.command) == Some(PtuCommand::Halt);
        stats
    }

    fn initial_feedback(&self) -> PtuFeedback {
        let (pan_pos, tilt_pos) = self.scene.lock().positions(self.side, Duration::ZERO);
        PtuFeedback {
            pan_pos,
            tilt_pos,
            ..PtuFeedback::initial(true)
        }
    }

    async fn wait_for_slot(&mut self) -> Duration {
        let slot = self.budget.next_slot(self.clock.now());
        self.clock.sleep_until(slot).await;
        let at = self.clock.now();
        self.budget.use_slot(at);
        at
    }

    async fn send(&mut self, command: PtuCommand, state: &mut PtuFeedback, stats: &mut LinkStats) {
        let at = self.wait_for_slot().await;
        let result = self.scene.lock().apply(self.side, at, &command);
        match result {
            Ok(()) => {
                stats.commands_applied += 1;
                state.commands_applied += 1;
                state.last_applied = Some(AppliedCommand {
                    command,
                    at_s: seconds(at),
                });
            }
            Err(refusal) => {
                stats.commands_refused += 1;
                state.commands_refused += 1;
                tracing::warn!(
                    side = self.side,
                    ?command,
                    "PTU refused the command: {refusal}"
                );
            }
        }
        self.feedback.send_replace(*state);
    }

    async fn poll(&mut self, turn: PollTurn, state: &mut PtuFeedback, stats: &mut LinkStats) {
        let at = self.wait_for_slot().await;
        let (pan, tilt) = self.scene.lock().positions(self.side, at);
        match turn {
            PollTurn::Pan => state.pan_pos = pan,
            PollTurn::Tilt => state.tilt_pos = tilt,
        }
        state.read_at_s = seconds(at);
        stats.polls += 1;
        self.feedback.send_replace(*state);
    }
}

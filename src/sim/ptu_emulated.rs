//! The simulated head's PTU through the byte-level emulator, in virtual time
//! (`ptu.port = "sim"`, `ptu.link = "emulator"`).
//!
//! The real driver session (`ptu::driver::session`: ASCII or binary as
//! `ptu.protocol` says, event bytes, resynchronisation) talks to the
//! emulated PTU-D46 (`ptu::emulator::core`) over an in-memory byte link
//! (`EmulatorLink`), with the emulator's command-rate limits and every
//! byte's wire time, all in the run's virtual time: deterministic, as fast
//! as the CPU allows. The command scheduler is the serial driver's, with the
//! same budget accounting (`ptu::driver::task::processed_at`); what differs
//! from `ptu::driver::task` is only the clock and that there is no thread.
//!
//! Time: the session is synchronous, so each exchange runs to its end at
//! once, the emulator's clock going ahead to the time the reply is complete;
//! the task then sleeps until that time (taking the controller's commands
//! meanwhile, as the serial driver's thread leaves them in its channel), and
//! only then publishes the feedback. The cameras must see the unit at every
//! time in between: the emulator keeps a copy of its motion model after every
//! change, and [`MotionTrack`] gives the pose at any time from those copies.
//!
//! Before the run: the unit powers up, homes, and the session initialises it
//! (seconds of ASCII exchanges) and, for a run that starts on the target,
//! moves it there and waits for the end of the motion (`A`), all on the
//! emulator's own clock. The run's time 0 is the end of that preparation, so
//! the run starts with a ready unit, as the model link does.
//!
//! Channel policy: as `sim::link` (commands on a bounded `mpsc`, taken at
//! once and coalesced by the scheduler; feedback on a `watch`).

use std::collections::VecDeque;
use std::time::Duration;

use tokio::sync::{mpsc, watch};
use tokio_util::sync::CancellationToken;

use crate::clock::{Clock, seconds};
use crate::config::PtuConfig;
use crate::messages::{Axis, LinkProtocol, PtuCommand, PtuFeedback, SideIndex};
use crate::ptu::LinkStats;
use crate::ptu::ascii::command::{Command, UnitCommand};
use crate::ptu::budget::CommandBudget;
use crate::ptu::driver::link::{EmulatorLink, Link};
use crate::ptu::driver::scheduler::{Exchange, Scheduler, SchedulerSettings};
use crate::ptu::driver::session::{DriverError, Session, SessionSettings};
use crate::ptu::driver::task::processed_at;
use crate::ptu::emulator::core::EmulatorSettings;
use crate::ptu::feedback::{Outcome, Reading, account};
use crate::ptu::motion::unit::SimPtu;
use crate::sim::scene::SharedScene;

/// Homing time of the emulated unit at power-up, seconds of the emulator's
/// own clock before the run (a real D46 takes several; the wait is what
/// matters, not its length).
pub(crate) const HOMING_S: f64 = 2.0;

/// How far back a pose can still be asked for exactly.
const KEEP: Duration = Duration::from_secs(1);

/// The emulated unit's pose at any run time, from the copies of its motion
/// model the emulator kept after every change.
#[derive(Debug, Clone)]
pub(crate) struct MotionTrack {
    /// Emulator time at the run's time 0.
    offset: Duration,
    /// Copies in time order (each at its `SimPtu::time`).
    copies: VecDeque<SimPtu>,
    /// Absolute index of `copies[0]` since the track began.
    front: u64,
    /// The last pose handed out and the absolute index of its copy: advanced
    /// from there while no newer copy comes, instead of from the copy again.
    cursor: Option<(u64, SimPtu)>,
}

impl MotionTrack {
    /// A track starting with `copies` (at least one: the unit as it is at
    /// the run's time 0, `offset` on the emulator's clock).
    pub(crate) fn new(offset: Duration, first: SimPtu, copies: Vec<SimPtu>) -> MotionTrack {
        let mut track = MotionTrack {
            offset,
            copies: VecDeque::from([first]),
            front: 0,
            cursor: None,
        };
        track.extend(copies);
        track
    }

    /// The emulator time at the run's time 0.
    #[cfg(test)]
    pub(crate) fn offset(&self) -> Duration {
        self.offset
    }

    /// Adds the copies the emulator made since the last call.
    pub(crate) fn extend(&mut self, copies: Vec<SimPtu>) {
        self.copies.extend(copies);
    }

    /// The unit at run time `t`. Exact for any time not more than [`KEEP`]
    /// before the latest one asked (the cameras ask in time order); an older
    /// time gets the oldest copy kept.
    pub(crate) fn at(&mut self, t: Duration) -> &SimPtu {
        let te = t + self.offset;
        while self.copies.len() > 1 && self.copies[1].time() + KEEP <= te {
            self.copies.pop_front();
            self.front += 1;
        }
        // The last copy made at or before `te` (the first if none is).
        let newer = self.copies.partition_point(|c| c.time() <= te);
        let index = newer.saturating_sub(1);
        let absolute = self.front + index as u64;
        let reusable = matches!(&self.cursor, Some((i, ptu)) if *i == absolute && ptu.time() <= te);
        if !reusable {
            self.cursor = None;
        }
        let (_, ptu) = self
            .cursor
            .get_or_insert_with(|| (absolute, self.copies[index].clone()));
        ptu.advance_to(te);
        ptu
    }
}

/// An emulated unit initialised through the driver session, before the run.
pub(crate) struct EmulatedUnit {
    session: Session<EmulatorLink>,
    /// Emulator time at the run's time 0.
    offset: Duration,
    /// The unit's `O` reply, read during the preparation.
    health: Option<String>,
    /// What the link knows at the run's time 0.
    feedback: PtuFeedback,
    /// The host's scheduling jitter (`sim.plant.command_jitter_s`).
    jitter: CommandJitter,
}

/// Each exchange goes out late by a uniform draw in `[0, max]` from its own
/// seeded stream (deterministic): the jitter of a host thread that wakes late.
#[derive(Debug, Clone)]
struct CommandJitter {
    max_s: f64,
    rng: rand_chacha::ChaCha8Rng,
}

impl CommandJitter {
    fn new(max_s: f64, seed: u64) -> CommandJitter {
        use rand::SeedableRng;
        CommandJitter {
            max_s,
            rng: rand_chacha::ChaCha8Rng::seed_from_u64(seed ^ 0x6a69_7474_6572),
        }
    }

    fn draw(&mut self) -> Duration {
        use rand::RngExt;
        if self.max_s <= 0.0 {
            return Duration::ZERO;
        }
        Duration::from_secs_f64(self.max_s * self.rng.random::<f64>())
    }
}

impl EmulatedUnit {
    /// Powers up an emulated D46 described by `unit` (its rate limits: the
    /// configured budgets, the vendor FAQ's 10 ASCII and 30 binary commands
    /// per second), initialises it with the driver session, moves it to
    /// `start` (pan, tilt positions) if that is not where it homed, and
    /// reads its health; returns the unit and its motion track.
    ///
    /// `plant` says how the emulated motors and the host really behave apart
    /// from the unit's figures (`[sim.plant]`); `seed` draws its jitter.
    pub(crate) fn prepare(
        unit: &PtuConfig,
        start: (i32, i32),
        plant: &crate::config::PlantConfig,
        seed: u64,
    ) -> Result<(EmulatedUnit, MotionTrack), DriverError> {
        let settings = EmulatorSettings {
            baud: unit.baud,
            commands_per_s: unit.command_budget_per_s,
            homing_s: HOMING_S,
            true_motion: crate::ptu::motion::axis::TrueMotion::of_plant(plant),
            ..EmulatorSettings::d46(unit.clone())
        };
        let link = EmulatorLink::new(settings);
        let mut session = Session::new(link, unit.clone(), SessionSettings::default());
        session.initialise()?;
        // The homing runs into every limit: expected.
        session.take_events();
        if start != (0, 0) {
            session.move_to(Axis::Pan, start.0)?;
            session.move_to(Axis::Tilt, start.1)?;
            session.execute(Command::Unit(UnitCommand::Await))?;
        }
        let health = session.execute(Command::Unit(UnitCommand::Health)).ok();
        let reading = session.perform(Exchange::PollAll)?;
        session.take_events();
        let offset = session.link().now();
        let core = session.link_mut().core_mut();
        core.advance(offset);
        core.record_motion();
        let copies = core.take_motion();
        let first = core.ptu().clone();
        let binary = session.protocol() == LinkProtocol::Binary;
        let feedback = PtuFeedback {
            pan_pos: reading.pan_pos.unwrap_or(start.0),
            tilt_pos: reading.tilt_pos.unwrap_or(start.1),
            protocol: session.protocol(),
            commands_per_s: unit.budget_per_s(binary),
            ..PtuFeedback::initial(true)
        };
        let track = MotionTrack::new(offset, first, copies);
        Ok((
            EmulatedUnit {
                session,
                offset,
                health,
                feedback,
                jitter: CommandJitter::new(plant.command_jitter_s, seed),
            },
            track,
        ))
    }

    /// What the link knows at the run's time 0.
    pub(crate) fn feedback(&self) -> PtuFeedback {
        self.feedback
    }
}

/// The link task of a side whose unit is emulated in virtual time.
pub(crate) struct EmulatedLinkTask {
    pub(crate) side: SideIndex,
    pub(crate) side_name: String,
    pub(crate) clock: Clock,
    /// The configured unit (soft limits, budgets, baud).
    pub(crate) config: PtuConfig,
    pub(crate) unit: EmulatedUnit,
    /// The scene renders from the unit's motion track, extended here.
    pub(crate) scene: SharedScene,
    pub(crate) commands: mpsc::Receiver<PtuCommand>,
    pub(crate) feedback: watch::Sender<PtuFeedback>,
    pub(crate) health: watch::Sender<Option<String>>,
    pub(crate) cancel: CancellationToken,
}

impl EmulatedLinkTask {
    pub(crate) async fn run(mut self) -> LinkStats {
        let mut stats = LinkStats::default();
        let mut state = self.unit.feedback;
        let binary = state.protocol == LinkProtocol::Binary;
        let mut scheduler = Scheduler::new(
            CommandBudget::new(state.commands_per_s),
            SchedulerSettings::for_unit(&self.config, binary),
        );
        self.health.send_replace(self.unit.health.clone());
        self.feedback.send_replace(state);
        let mut stopping = false;
        // `next` is never None: a poll is always possible.
        while let Some((at, exchange)) = scheduler.next(self.clock.now()) {
            if stopping {
                break;
            }
            tokio::select! {
                biased;
                _ = self.cancel.cancelled() => break,
                command = self.commands.recv() => match command {
                    Some(command) => scheduler.want(command),
                    None => break,
                },
                _ = self.clock.sleep_until(at) => {
                    let late = self.unit.jitter.draw();
                    if !late.is_zero() {
                        let until = self.clock.now() + late;
                        if !self.wait_for_reply(until, &mut scheduler).await {
                            break;
                        }
                    }
                    let sent = self.clock.now();
                    let (result, replied) = self.exchange(exchange, sent);
                    // The exchange takes its time on the wire and in the
                    // unit: the controller hears of it when the reply is in.
                    stopping = !self.wait_for_reply(replied, &mut scheduler).await;
                    let outcome = match &result {
                        Ok(reading) => Outcome::Done(*reading),
                        Err(e) if e.is_refusal() => Outcome::Refused,
                        Err(_) => Outcome::Failed,
                    };
                    // The unit processed it (took the speeds, read the
                    // positions) when its reply began, not when it ended.
                    let processed = self
                        .unit
                        .session
                        .last_processed()
                        .map(|p| p.saturating_sub(self.unit.offset).clamp(sent, replied))
                        .unwrap_or_else(|| processed_at(sent, replied, self.config.baud));
                    tracing::trace!(side = %self.side_name, ?exchange, ?sent, ?processed, ?replied, "PTU exchange");
                    scheduler.done(exchange, processed, matches!(outcome, Outcome::Done(_)));
                    account(exchange, seconds(processed), outcome, &mut state, &mut stats);
                    state.measured_commands_per_s =
                        scheduler.budget().measured_per_s().unwrap_or(0.0);
                    for axis in self.unit.session.take_events() {
                        stats.limit_events += 1;
                        tracing::warn!(side = %self.side_name, ?axis, "PTU limit hit");
                    }
                    self.feedback.send_replace(state);
                    if let Err(e) = result {
                        tracing::warn!(side = %self.side_name, "PTU exchange failed: {e}");
                    }
                    if self.unit.session.rebooted() {
                        stopping |= !self.initialise_again(&mut scheduler, &mut state, &mut stats);
                    }
                }
            }
        }
        // Shutdown: halt the unit, whatever was in flight.
        let (result, _) = self.exchange(Exchange::Halt, self.clock.now());
        stats.halted_on_stop = result.is_ok();
        if result.is_ok() {
            let at = seconds(self.clock.now());
            account(
                Exchange::Halt,
                at,
                Outcome::Done(Reading::default()),
                &mut state,
                &mut stats,
            );
        }
        stats
    }

    /// Runs one exchange from run time `sent`; returns its result and the
    /// run time its reply was complete. The motion it caused goes to the scene.
    fn exchange(
        &mut self,
        exchange: Exchange,
        sent: Duration,
    ) -> (Result<Reading, DriverError>, Duration) {
        let offset = self.unit.offset;
        self.unit.session.link_mut().idle_until(sent + offset);
        let result = self.unit.session.perform(exchange);
        let replied = self.unit.session.link().now().saturating_sub(offset);
        self.publish_motion();
        (result, replied.max(sent))
    }

    fn publish_motion(&mut self) {
        let copies = self.unit.session.link_mut().core_mut().take_motion();
        self.scene.lock().extend_track(self.side, copies);
    }

    /// Sleeps until the reply is in, taking commands meanwhile; false if the
    /// run stops meanwhile.
    async fn wait_for_reply(&mut self, replied: Duration, scheduler: &mut Scheduler) -> bool {
        loop {
            tokio::select! {
                biased;
                _ = self.cancel.cancelled() => return false,
                command = self.commands.recv() => match command {
                    Some(command) => scheduler.want(command),
                    None => return false,
                },
                _ = self.clock.sleep_until(replied) => return true,
            }
        }
    }

    /// The unit printed its banner: initialise it again, as the serial
    /// driver does (in the emulator's time: the run waits for it).
    fn initialise_again(
        &mut self,
        scheduler: &mut Scheduler,
        state: &mut PtuFeedback,
        stats: &mut LinkStats,
    ) -> bool {
        tracing::warn!(side = %self.side_name, "PTU rebooted: initialising again");
        stats.reconnects += 1;
        if let Err(e) = self.unit.session.initialise() {
            tracing::warn!(side = %self.side_name, "PTU initialisation failed: {e}");
            return false;
        }
        self.unit.session.take_events();
        self.publish_motion();
        scheduler.forget_sent();
        let binary = self.unit.session.protocol() == LinkProtocol::Binary;
        let per_s = self.config.budget_per_s(binary);
        scheduler.set_link(
            CommandBudget::new(per_s),
            SchedulerSettings::for_unit(&self.config, binary),
        );
        state.protocol = self.unit.session.protocol();
        state.commands_per_s = per_s;
        true
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::Config;

    fn unit() -> PtuConfig {
        let config = Config::embedded_default().expect("the embedded default is valid");
        config.sides[0].ptu.clone()
    }

    #[test]
    fn the_track_gives_the_emulators_own_pose_at_every_time() {
        // The oracle: the emulator core itself, advanced in small steps
        // while commands arrive; the track sees only its copies.
        let config = unit();
        let mut core = crate::ptu::emulator::core::EmulatorCore::new(
            EmulatorSettings {
                homing_s: 0.0,
                ..EmulatorSettings::d46(config.clone())
            },
            Duration::ZERO,
        );
        core.advance(Duration::from_millis(10));
        core.record_motion();
        let first = core.ptu().clone();
        let offset = Duration::from_millis(10);
        let mut oracle = core.clone();
        let sends: [(u64, &[u8]); 4] = [
            (20, b"CV "),
            (50, b"PS800 "),
            (300, b"TS-400 "),
            (700, b"PS-1200 "),
        ];
        for (ms, bytes) in sends {
            core.receive(Duration::from_millis(ms), bytes);
        }
        core.advance(Duration::from_secs(2));
        let mut track = MotionTrack::new(offset, first, core.take_motion());
        let mut next = 0;
        for step in 0..180u64 {
            let te = Duration::from_millis(10 + step * 10);
            while next < sends.len() && Duration::from_millis(sends[next].0) <= te {
                oracle.receive(Duration::from_millis(sends[next].0), sends[next].1);
                next += 1;
            }
            oracle.advance(te);
            let seen = track.at(te - offset).angles_deg();
            assert_eq!(seen, oracle.ptu().angles_deg(), "at {te:?}");
        }
        assert!(oracle.ptu().angles_deg().0.abs() > 1.0, "the unit moved");
    }

    #[test]
    fn preparation_initialises_and_points_the_unit_before_time_zero() {
        let config = unit();
        let (unit, mut track) = EmulatedUnit::prepare(&config, (850, -40), &Default::default(), 1)
            .expect("the emulated unit prepares");
        // Homing (2 s) and some twenty exchanges at 10 per second.
        assert!(
            track.offset() > Duration::from_secs(3),
            "{:?}",
            track.offset()
        );
        let feedback = unit.feedback();
        assert_eq!((feedback.pan_pos, feedback.tilt_pos), (850, -40));
        assert_eq!(feedback.protocol, LinkProtocol::Binary);
        assert_eq!(feedback.commands_per_s, config.binary_command_budget_per_s);
        let at_zero = track.at(Duration::ZERO);
        assert_eq!(
            (
                at_zero.axis(Axis::Pan).position(),
                at_zero.axis(Axis::Tilt).position()
            ),
            (850, -40)
        );
        assert!(unit.health.is_some_and(|h| h.contains("VDC")));
    }
}

//! The PTU driver task: a [`Session`] on its own thread, fed by the controller.
//!
//! Serial I/O blocks, so the session lives on a dedicated thread; the async
//! side forwards commands to it and receives its feedback. The thread:
//! - opens the port and initialises the unit, retrying with a backoff
//!   (250 ms doubling to 5 s) when the port is missing or the unit does not
//!   answer, and says `available = false` meanwhile;
//! - speaks the protocol the session chose at initialisation (binary or
//!   ASCII, `ptu.protocol`) and spends that protocol's budget as the
//!   [`Scheduler`] decides (halt, mode switches, forced polls, then the axis
//!   that changed most, then position polls); publishes, after every
//!   exchange, what the unit actually accepted and when, the speeds in
//!   force, the positions it read, the protocol and its budget;
//! - on a lost link (unplugged cable, vanished device, power cycle, a unit
//!   silent beyond [`silence_bound`]) reports the head unavailable, drops
//!   the controller's wishes (it must not get a speed it sent to a unit it
//!   could not hear), reconnects and re-initialises; on a reboot seen on
//!   the line it reports the head unavailable and re-initialises;
//! - a configuration the unit does not match is not retried: the task ends
//!   with `configuration_refused` (the run exits 2) and says why;
//! - never sends a target outside the soft limits (the session refuses it);
//! - on stop halts the unit at once, abandoning the exchange in flight
//!   (`Session::stop`, within [`HALT_BOUND`]), and says when the halt was
//!   not acknowledged.
//!
//! Channel policy: commands cross to the thread on an unbounded std channel
//! and are coalesced by the scheduler (counted, never silently lost);
//! feedback is a `watch` (newest only).

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, mpsc as std_mpsc};
use std::time::Duration;

use tokio::sync::{mpsc, watch};
use tokio_util::sync::CancellationToken;

use crate::clock::{Clock, seconds};
use crate::config::PtuConfig;
use crate::messages::{Axis, LinkProtocol, PtuCommand, PtuFeedback, SideIndex};
use crate::ptu::LinkStats;
use crate::ptu::ascii::command::{Command, UnitCommand};
use crate::ptu::budget::CommandBudget;
use crate::ptu::driver::link::{Link, SerialLink};
use crate::ptu::driver::scheduler::{Scheduler, SchedulerSettings};
use crate::ptu::driver::session::{DriverError, Session, SessionSettings};
use crate::ptu::feedback::{Outcome, account, note_limit_events};

pub struct DriverTask {
    pub side: SideIndex,
    pub side_name: String,
    pub clock: Clock,
    pub port: String,
    pub unit: PtuConfig,
    pub settings: SessionSettings,
    pub commands: mpsc::Receiver<PtuCommand>,
    pub feedback: watch::Sender<PtuFeedback>,
    /// The unit's `O` reply (supply voltage and temperature), read at every
    /// connection and then every [`HEALTH_PERIOD`], for the live status.
    pub health: watch::Sender<Option<String>>,
    pub cancel: CancellationToken,
}

/// How often the unit's health (`O`) is read again: it changes slowly, and
/// each read takes one of the link's few command slots.
pub(crate) const HEALTH_PERIOD: Duration = Duration::from_secs(60);

impl DriverTask {
    pub async fn run(mut self) -> LinkStats {
        let (to_thread, from_task) = std_mpsc::channel();
        let stop = Arc::new(AtomicBool::new(false));
        let in_session = Arc::new(AtomicBool::new(false));
        let worker = Worker {
            side_name: self.side_name.clone(),
            clock: self.clock,
            port: self.port.clone(),
            unit: self.unit.clone(),
            settings: self.settings.clone(),
            commands: from_task,
            feedback: self.feedback.clone(),
            health: self.health.clone(),
            stop: stop.clone(),
            in_session: in_session.clone(),
        };
        let mut thread = tokio::task::spawn_blocking(move || worker.drive());
        loop {
            tokio::select! {
                biased;
                _ = self.cancel.cancelled() => break,
                command = self.commands.recv() => match command {
                    // The thread only goes away when told to stop.
                    Some(command) => { let _ = to_thread.send(command); }
                    None => break,
                },
            }
        }
        stop.store(true, Ordering::Relaxed);
        drop(to_thread);
        if in_session.load(Ordering::Relaxed) {
            return thread.await.unwrap_or_default();
        }
        // Still connecting or initialising: the unit runs none of our commands,
        // so there is nothing to halt, and the session only returns once the
        // unit has finished booting and homing (seconds). Do not hold the stop
        // for it; a thread that enters the session meanwhile halts the unit.
        match tokio::time::timeout(STOP_WHILE_INITIALISING, &mut thread).await {
            Ok(stats) => stats.unwrap_or_default(),
            Err(_) => {
                tracing::info!(side = %self.side_name, "stopping while the PTU initialises: not waiting for it");
                LinkStats::default()
            }
        }
    }
}

/// How long a stop waits for a worker that is still initialising the unit.
pub(crate) const STOP_WHILE_INITIALISING: Duration = Duration::from_millis(100);

/// How long the stop repeats the halt waiting for an acknowledgement: the
/// daemon must exit within 200 ms whatever the link does (systemd's
/// `TimeoutStopSec` must never be what stops a moving unit), and the rest of
/// the stop (tasks, the recording) takes the remainder.
pub const HALT_BOUND: Duration = Duration::from_millis(150);

/// How long a unit may answer nothing, once initialised, before the link
/// counts as lost: one command timeout (a reply can be that late and still
/// come) plus four command slots of the protocol in use (0.73 s in binary at
/// 30 commands/s, 1.0 s in ASCII at 10).
pub fn silence_bound(commands_per_s: f64, command_timeout: Duration) -> Duration {
    command_timeout + Duration::from_secs_f64(4.0 / commands_per_s.max(1.0))
}

/// How a connection attempt ended.
enum Connected {
    Ready(Box<Session<SerialLink>>),
    Retry,
    /// The configuration does not describe the unit: retrying cannot help.
    Refused,
}

struct Worker {
    side_name: String,
    clock: Clock,
    port: String,
    unit: PtuConfig,
    settings: SessionSettings,
    commands: std_mpsc::Receiver<PtuCommand>,
    feedback: watch::Sender<PtuFeedback>,
    health: watch::Sender<Option<String>>,
    stop: Arc<AtomicBool>,
    /// True while the unit is initialised and exchanging (it may be moving).
    in_session: Arc<AtomicBool>,
}

/// When the unit processed an exchange sent at `sent` whose reply was
/// complete at `replied`, when the session could not tell
/// (`Session::last_processed`): as if the reply were one byte, which it is
/// for a set command's status.
/// The unit's own rate limit counts from there, so the budget does too:
/// counting from `sent` would keep a lag forever once the unit made one
/// command wait; counting from `replied` would lose the reply's wire time
/// at every slot.
pub fn processed_at(sent: Duration, replied: Duration, baud: u32) -> Duration {
    let byte = Duration::from_secs_f64(10.0 / f64::from(baud.max(1)));
    replied.saturating_sub(byte).max(sent)
}

const BACKOFF_START: Duration = Duration::from_millis(250);
const BACKOFF_MAX: Duration = Duration::from_secs(5);

impl Worker {
    fn drive(self) -> LinkStats {
        let mut stats = LinkStats::default();
        let mut state = PtuFeedback::initial(false);
        let mut scheduler = Scheduler::new(
            CommandBudget::new(self.unit.command_budget_per_s),
            SchedulerSettings::for_unit(&self.unit, false),
        );
        let mut backoff = BACKOFF_START;
        while !self.stopping() {
            let mut session = match self.connect(&mut backoff, &mut stats) {
                Connected::Ready(session) => *session,
                Connected::Retry => continue,
                Connected::Refused => {
                    stats.configuration_refused = true;
                    break;
                }
            };
            backoff = BACKOFF_START;
            // Speeds wished while the unit could not be heard are not for now.
            while let Ok(command) = self.commands.try_recv() {
                scheduler.want(command);
            }
            scheduler.drop_speed_wishes();
            // The homing runs into every limit: expected, not worth a warning.
            let homing = session.take_events();
            tracing::debug!(side = %self.side_name, ?homing, "limit events during initialisation");
            self.link_ready(&session, &mut scheduler, &mut state);
            state.available = true;
            self.feedback.send_replace(state);
            tracing::info!(side = %self.side_name, port = %self.port, "PTU ready");
            self.read_health(&mut session);
            self.in_session.store(true, Ordering::Relaxed);
            let stopping =
                self.exchange_until_lost(&mut session, &mut scheduler, &mut state, &mut stats);
            stats.rejected_readings += session.rejected_readings();
            if stopping {
                stats.halted_on_stop = self.halt_on_stop(&mut session);
                break;
            }
            self.in_session.store(false, Ordering::Relaxed);
            state.available = false;
            self.feedback.send_replace(state);
            scheduler.drop_speed_wishes();
            stats.reconnects += 1;
        }
        stats
    }

    /// The stop: the halt goes at once, whatever the link was doing.
    fn halt_on_stop(&self, session: &mut Session<SerialLink>) -> bool {
        let report = session.stop(HALT_BOUND);
        if report.acknowledged {
            tracing::info!(side = %self.side_name, took = ?report.took, "PTU halted");
        } else {
            tracing::error!(
                side = %self.side_name,
                halts_sent = report.sent,
                "PTU halt NOT acknowledged within {HALT_BOUND:?}: the unit may still be moving"
            );
        }
        report.acknowledged
    }

    fn stopping(&self) -> bool {
        self.stop.load(Ordering::Relaxed)
    }

    /// Sleeps, waking early to stop.
    fn pause(&self, duration: Duration) {
        let mut left = duration;
        while !left.is_zero() && !self.stopping() {
            let step = left.min(Duration::from_millis(50));
            std::thread::sleep(step);
            left -= step;
        }
    }

    fn connect(&self, backoff: &mut Duration, stats: &mut LinkStats) -> Connected {
        let outcome = SerialLink::open(&self.port, self.unit.baud)
            .map_err(DriverError::from)
            .and_then(|link| {
                let mut session = Session::new(link, self.unit.clone(), self.settings.clone());
                let stop = self.stop.clone();
                session.set_interrupt(Arc::new(move |_| stop.load(Ordering::Relaxed)));
                session.initialise()?;
                let per_s = self
                    .unit
                    .budget_per_s(session.protocol() == LinkProtocol::Binary);
                session.set_silence_bound(silence_bound(per_s, self.settings.command_timeout));
                Ok(session)
            });
        match outcome {
            Ok(session) => Connected::Ready(Box::new(session)),
            Err(DriverError::Interrupted) => Connected::Retry,
            Err(e) if e.is_configuration() => {
                tracing::error!(side = %self.side_name, port = %self.port, "PTU configuration refused: {e}");
                Connected::Refused
            }
            Err(e) => {
                stats.connect_failures += 1;
                tracing::warn!(side = %self.side_name, port = %self.port, retry_in = ?*backoff, "PTU unavailable: {e}");
                self.pause(*backoff);
                *backoff = (*backoff * 2).min(BACKOFF_MAX);
                Connected::Retry
            }
        }
    }

    /// Runs exchanges until the link is lost (false) or a stop is asked (true).
    fn exchange_until_lost(
        &self,
        session: &mut Session<SerialLink>,
        scheduler: &mut Scheduler,
        state: &mut PtuFeedback,
        stats: &mut LinkStats,
    ) -> bool {
        let mut health_read = std::time::Instant::now();
        loop {
            if self.stopping() {
                return true;
            }
            if health_read.elapsed() >= HEALTH_PERIOD {
                health_read = std::time::Instant::now();
                self.read_health(session);
            }
            while let Ok(command) = self.commands.try_recv() {
                scheduler.want(command);
            }
            let now = self.clock.now();
            let Some((at, exchange)) = scheduler.next(now) else {
                self.wait_for_wish(scheduler, Duration::from_millis(20));
                continue;
            };
            if at > now {
                self.wait_for_wish(scheduler, at - now);
                continue;
            }
            let result = session.perform(exchange);
            // The reply is complete (`at`).
            let at = self.clock.now();
            let outcome = match &result {
                Ok(reading) => Outcome::Done(*reading),
                Err(e) if e.is_refusal() => Outcome::Refused,
                Err(_) => Outcome::Failed,
            };
            // The unit processed it (took the speeds, read the positions)
            // when its reply began; the session measures that on the link's
            // clock, how long ago is the same on the run's.
            let processed = match session.last_processed() {
                Some(p) => at
                    .saturating_sub(session.link().now().saturating_sub(p))
                    .clamp(now, at),
                None => processed_at(now, at, self.unit.baud),
            };
            scheduler.done(exchange, processed, matches!(outcome, Outcome::Done(_)));
            account(exchange, seconds(processed), outcome, state, stats);
            state.measured_commands_per_s = scheduler.budget().measured_per_s().unwrap_or(0.0);
            let events = session.take_events();
            for axis in &events {
                tracing::warn!(side = %self.side_name, ?axis, "PTU limit hit");
            }
            note_limit_events(&events, state, stats);
            self.feedback.send_replace(*state);
            match result {
                Err(DriverError::Interrupted) => return true,
                Err(e @ DriverError::Silent { .. }) => {
                    stats.silences += 1;
                    tracing::warn!(side = %self.side_name, "PTU link lost: {e}");
                    return false;
                }
                Err(e) if e.is_link_lost() => {
                    tracing::warn!(side = %self.side_name, "PTU link lost: {e}");
                    return false;
                }
                Err(e) => tracing::warn!(side = %self.side_name, "PTU exchange failed: {e}"),
                Ok(_) => {}
            }
            if session.rebooted() {
                tracing::warn!(side = %self.side_name, "PTU rebooted: initialising again");
                // Homing: the unit cannot be commanded, and says nothing.
                state.available = false;
                self.feedback.send_replace(*state);
                scheduler.drop_speed_wishes();
                match session.initialise() {
                    Ok(_) => {}
                    Err(DriverError::Interrupted) => return true,
                    Err(e) => {
                        tracing::warn!(side = %self.side_name, "PTU initialisation failed: {e}");
                        return false;
                    }
                }
                let _ = session.take_events();
                while let Ok(command) = self.commands.try_recv() {
                    scheduler.want(command);
                }
                scheduler.drop_speed_wishes();
                self.link_ready(session, scheduler, state);
                tracing::info!(side = %self.side_name, "PTU ready again after its reboot");
                state.available = true;
                self.feedback.send_replace(*state);
            }
        }
    }

    /// `O`: the unit's supply voltage and temperature, published as the unit
    /// words it; a failed read leaves the last one.
    fn read_health(&self, session: &mut Session<SerialLink>) {
        match session.execute(Command::Unit(UnitCommand::Health)) {
            Ok(reply) => {
                self.health.send_replace(Some(reply));
            }
            Err(e) => tracing::debug!(side = %self.side_name, "PTU health not read: {e}"),
        }
    }

    /// After an initialisation: the unit is in `CI` with nothing sent, and
    /// the protocol (hence the budget) is the one just chosen. The feedback
    /// takes the positions the initialisation read and no speed in force
    /// (`CI`), not what was read or in force before a reboot (the unit has
    /// homed since) or a reconnection.
    fn link_ready(
        &self,
        session: &Session<SerialLink>,
        scheduler: &mut Scheduler,
        state: &mut PtuFeedback,
    ) {
        let now = self.clock.now();
        // The session's times are on the link's clock; how long ago is the
        // same on the run's.
        let link_now = session.link().now();
        let on_run_clock = |at: Duration| seconds(now.saturating_sub(link_now.saturating_sub(at)));
        let pan = session.last_accepted(Axis::Pan);
        let tilt = session.last_accepted(Axis::Tilt);
        if let Some((position, _)) = pan {
            state.pan_pos = position;
        }
        if let Some((position, _)) = tilt {
            state.tilt_pos = position;
        }
        if let Some(read) = [pan, tilt].into_iter().flatten().map(|(_, at)| at).min() {
            state.read_at_s = on_run_clock(read);
        }
        for axis in [Axis::Pan, Axis::Tilt] {
            if state.speed(axis).1.is_some() {
                state.set_speed(axis, 0, seconds(now));
            }
        }
        scheduler.forget_sent();
        let binary = session.protocol() == LinkProtocol::Binary;
        let per_s = self.unit.budget_per_s(binary);
        scheduler.set_link(
            CommandBudget::new(per_s),
            SchedulerSettings::for_unit(&self.unit, binary),
        );
        state.protocol = session.protocol();
        state.commands_per_s = per_s;
    }

    fn wait_for_wish(&self, scheduler: &mut Scheduler, timeout: Duration) {
        match self.commands.recv_timeout(timeout) {
            Ok(command) => scheduler.want(command),
            Err(std_mpsc::RecvTimeoutError::Timeout) => {}
            Err(std_mpsc::RecvTimeoutError::Disconnected) => {
                self.stop.store(true, Ordering::Relaxed)
            }
        }
    }
}

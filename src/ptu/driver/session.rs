//! One session with a PTU-D46: ASCII, and binary where the unit has it.
//!
//! Frame layout: commands are ASCII words ended by a space; replies are lines
//! ended by CR LF (`*`, `* <value>`, `! <message>`), with asynchronous `!P` /
//! `!T` limit events anywhere (see `ptu::ascii`). Units: the unit's positions
//! and positions per second; the session reads the resolution from the unit.
//!
//! What the session guarantees:
//! - one command in flight; a reply is taken as the reply to the command in
//!   flight only if it is a `*` or `!` line; banners and noise are skipped and
//!   limit events are kept as events, never mistaken for a reply;
//! - a timeout per command (long ones for `R` and `A`); after a timeout or
//!   anything unexpected the link is resynchronised, so that a late or lost
//!   reply cannot shift every later request/reply pair. Waiting for quiet is
//!   not enough (a reply can be later than any quiet period), so the
//!   resynchronisation is a barrier: spaces end any half-parsed command, then
//!   `V` is sent and every line is discarded until the version string comes
//!   back. The unit answers in order, so whatever was late has arrived by
//!   then; a stale version string arriving later is recognised and skipped;
//! - at start-up it waits out the banner and homing instead of failing,
//!   sets echo, feedback, control, execution and limit modes explicitly
//!   (each reply read), sets the unit's speed bounds, base speed and
//!   acceleration to the configured ones where they differ (`PU`, `PL`,
//!   `PB`, `PA`, each read back; a value the unit refuses or does not keep
//!   is an error naming the key), reads what the unit is (resolution,
//!   limits, speed bounds, acceleration, version) and refuses configured
//!   soft limits that lie outside the unit's;
//! - bytes read past a reply (a `!T` in the same read) are kept for the
//!   next read, never dropped;
//! - a power-up banner while a reply is due ends the exchange at once
//!   ([`DriverError::Rebooted`]): the unit lost the command and is homing;
//! - every position reading is checked against the motion the unit can have
//!   made since the last one (`plausible`) and asked again when it cannot
//!   be true; the first one (at initialisation), with nothing to check it
//!   against, is read twice and taken only when both agree; an ambiguous
//!   binary reply is asked again too;
//! - with a silence bound set ([`Session::set_silence_bound`]), a unit that
//!   answers nothing for that long is a lost link ([`DriverError::Silent`]);
//! - with an interrupt set ([`Session::set_interrupt`]), every wait ends
//!   within [`INTERRUPT_POLL`] of a stop, abandoning the exchange in flight,
//!   and [`Session::stop`] halts the unit at once (`session/stop.rs`);
//! - it never sends a position outside the soft limits ([`Session::move_to`])
//!   nor a speed above the configured upper speed;
//! - at the end of initialisation it chooses the protocol of the exchanges
//!   (`ptu.protocol`; binary when the unit has it, see `session/binary.rs`);
//!   initialisation, the barrier and the bench tool's commands stay ASCII.
//!
//! On stop the owner halts the unit (`Session::halt`).

use std::sync::Arc;
use std::time::Duration;

use crate::config::PtuConfig;
use crate::messages::Axis;
use crate::messages::LinkProtocol;
use crate::ptu::ascii::command::{AxisItem, Command, UnitCommand};
use crate::ptu::ascii::error::UnitError;
use crate::ptu::ascii::reply::{LineReply, ReplyParser, decimal_value, integer_value};
use crate::ptu::binary::status::Status;
use crate::ptu::driver::link::{Link, LinkError};
use crate::ptu::driver::plausible::MotionEnvelope;
use crate::ptu::driver::scheduler::{ControlMode, Exchange};
use crate::ptu::feedback::Reading;

mod binary;
mod stop;

/// A stop asked for, as seen at a time on the link's clock (the serial
/// driver's flag ignores the time; a test in virtual time uses it).
pub(crate) type Interrupt = Arc<dyn Fn(Duration) -> bool + Send + Sync>;

/// With an interrupt set, no wait on the link is longer than this.
pub(crate) const INTERRUPT_POLL: Duration = Duration::from_millis(10);

/// Times a position is read before the reading is given up (an ambiguous
/// or implausible reading is asked again).
pub(crate) const READ_ATTEMPTS: usize = 3;

/// Timing of a session.
#[derive(Debug, Clone, PartialEq)]
pub struct SessionSettings {
    /// Wait for a reply to an ordinary command.
    pub command_timeout: Duration,
    /// Wait for `R` (homing) and `A` (end of motion).
    pub(crate) long_timeout: Duration,
    /// How long start-up waits for a unit that is booting or homing.
    pub(crate) ready_timeout: Duration,
    /// Input quiet for this long ends a resynchronisation; before one after
    /// a binary exchange the driver also pauses this long, so that a
    /// half-received binary command is dropped by the unit.
    pub(crate) quiet: Duration,
    /// A binary reply that more bytes could still change (an event-like
    /// byte where a value's low byte is due) is read once the line has been
    /// quiet this long. USB serial adapters deliver in chunks up to 16 ms apart.
    pub(crate) binary_quiet: Duration,
    /// Set the unit's speed bounds, base speed and acceleration to the
    /// configured ones at initialisation (the daemon); the bench tool only
    /// reads them.
    pub(crate) set_motion: bool,
}

impl Default for SessionSettings {
    fn default() -> SessionSettings {
        SessionSettings {
            // At 10 commands/s and 9600 baud a reply takes at most ~140 ms.
            command_timeout: Duration::from_millis(600),
            // Homing takes "several seconds"; the manual's advice is 30 s or more.
            long_timeout: Duration::from_secs(40),
            ready_timeout: Duration::from_secs(60),
            quiet: Duration::from_millis(60),
            binary_quiet: Duration::from_millis(20),
            set_motion: true,
        }
    }
}

/// What the unit says it is.
#[derive(Debug, Clone, PartialEq)]
pub struct UnitInfo {
    pub version: String,
    pub pan: AxisInfo,
    pub tilt: AxisInfo,
}

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AxisInfo {
    pub resolution_arcsec: f64,
    pub min_pos: i32,
    pub max_pos: i32,
    pub upper_speed_pos_s: i32,
    pub lower_speed_pos_s: i32,
    pub base_speed_pos_s: i32,
    pub accel_pos_s2: i32,
}

impl UnitInfo {
    pub(crate) fn axis(&self, axis: Axis) -> &AxisInfo {
        match axis {
            Axis::Pan => &self.pan,
            Axis::Tilt => &self.tilt,
        }
    }
}

#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum DriverError {
    #[error(transparent)]
    Link(#[from] LinkError),
    #[error("no reply to `{command}` within {waited:?}{heard}")]
    Timeout {
        command: String,
        waited: Duration,
        /// What came instead, if anything (`; the unit sent ...`).
        heard: String,
    },
    #[error("the unit refused `{command}`: {error}")]
    Unit { command: String, error: UnitError },
    #[error("unexpected reply to `{command}`: {reply:?}")]
    BadReply { command: String, reply: String },
    #[error("the unit did not become ready within {0:?} (still booting or homing, or not a PTU)")]
    NotReady(Duration),
    #[error(
        "configured {axis:?} soft limits {configured:?} lie outside the unit's {unit:?}: fix side.*.ptu.{{pan,tilt}}_{{min,max}}_pos"
    )]
    LimitsOutsideUnit {
        axis: Axis,
        configured: (i32, i32),
        unit: (i32, i32),
    },
    #[error(
        "configured resolution_arcsec {configured} differs from the unit's {unit} (another step mode?): fix side.*.ptu.resolution_arcsec"
    )]
    ResolutionMismatch { configured: f64, unit: f64 },
    #[error(
        "configured max_speed_pos_s {configured} exceeds the unit's upper speed bound {unit} on {axis:?}"
    )]
    SpeedAboveUnit {
        axis: Axis,
        configured: u32,
        unit: i32,
    },
    #[error("{axis:?} speed {speed} exceeds the configured max_speed_pos_s {max}; not sent")]
    SpeedAboveMax { axis: Axis, speed: i32, max: u32 },
    #[error("the unit refused binary command {command}: {status}")]
    BinaryRefused { command: String, status: Status },
    #[error(
        "the reply to binary command {command} fits more than one reading (an event byte inside a value); not used"
    )]
    AmbiguousReply { command: String },
    #[error("binary protocol required (ptu.protocol = \"binary\") but not available: {0}")]
    BinaryUnavailable(String),
    #[error("{axis:?} position {position} is outside the soft limits {limits:?}; not sent")]
    OutsideSoftLimits {
        axis: Axis,
        position: i32,
        limits: (i32, i32),
    },
    /// A stop was asked for: the exchange in flight was abandoned.
    #[error("stopping: the exchange in flight was abandoned")]
    Interrupted,
    #[error(
        "the first position readings after initialisation did not agree with each other (last {readings:?}); not used"
    )]
    Unconfirmed { readings: Vec<(Axis, i32)> },
    /// The power-up banner came while a reply was due: the command was lost.
    #[error(
        "the unit rebooted (its power-up banner came) while `{command}` was waiting for its reply"
    )]
    Rebooted { command: String },
    #[error("the unit has answered nothing for {silent_for:?} (powered off, or its cable out)")]
    Silent { silent_for: Duration },
    #[error(
        "{axis:?} read at {position} where it was at {last} and could have moved {allowed_pos:.0} positions at most; not used"
    )]
    Implausible {
        axis: Axis,
        position: i32,
        last: i32,
        allowed_pos: f64,
    },
    #[error("the unit refused {axis:?} {key} = {value} ({error}): fix side.*.ptu.{key}")]
    SettingRefused {
        key: &'static str,
        axis: Axis,
        value: i32,
        error: UnitError,
    },
    #[error(
        "the unit kept {axis:?} {key} at {unit} after being set to {wanted}: fix side.*.ptu.{key}"
    )]
    SettingNotKept {
        key: &'static str,
        axis: Axis,
        wanted: i32,
        unit: i32,
    },
}

impl DriverError {
    /// Whether the link itself failed (reconnect) rather than one exchange.
    pub fn is_link_lost(&self) -> bool {
        matches!(self, DriverError::Link(_) | DriverError::Silent { .. })
    }

    /// Whether the configuration does not describe the unit: retrying
    /// cannot help, the daemon exits 2 with this error.
    pub fn is_configuration(&self) -> bool {
        matches!(
            self,
            DriverError::BinaryUnavailable(_)
                | DriverError::LimitsOutsideUnit { .. }
                | DriverError::ResolutionMismatch { .. }
                | DriverError::SpeedAboveUnit { .. }
                | DriverError::SettingRefused { .. }
                | DriverError::SettingNotKept { .. }
        )
    }

    /// Whether the command was refused (by the unit, or by the driver
    /// before sending) rather than lost.
    pub fn is_refusal(&self) -> bool {
        matches!(
            self,
            DriverError::Unit { .. }
                | DriverError::OutsideSoftLimits { .. }
                | DriverError::SpeedAboveMax { .. }
        ) || matches!(self, DriverError::BinaryRefused { status, .. } if *status != Status::ChecksumError)
    }
}

pub struct Session<L: Link> {
    binary_events: u64,
    /// The last bytes read outside replies (see `note_stray`).
    stray: Vec<u8>,
    link: L,
    parser: ReplyParser,
    settings: SessionSettings,
    soft: PtuConfig,
    info: Option<UnitInfo>,
    events: Vec<Axis>,
    protocol: LinkProtocol,
    /// Set when a power-up banner went by: the unit lost its modes.
    rebooted: bool,
    exchanges: u64,
    resyncs: u64,
    /// When the unit processed the last command whose reply came, on the
    /// link's clock (see [`Session::last_processed`]).
    processed: Option<Duration>,
    /// Bytes read past a reply, for the next read.
    backlog: Vec<u8>,
    interrupt: Option<Interrupt>,
    silence_bound: Option<Duration>,
    /// When the first command went that has not been answered yet.
    unanswered_since: Option<Duration>,
    /// What the exchange in flight still owes, for a stop that abandons it.
    in_flight: Option<InFlight>,
    envelope: Option<MotionEnvelope>,
    rejected_readings: u64,
    /// The readings of the last poll passed on, each with when the unit took it.
    accepted: Vec<(Axis, i32, Duration)>,
}

/// The reply an abandoned exchange still owes.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum InFlight {
    /// An ASCII command; `bare`: its reply is a bare `*` (or a `!`).
    Ascii { bare: bool },
    /// Binary commands; this many reply bytes not yet received.
    Binary { owed: usize },
}

impl<L: Link> Session<L> {
    /// A session over `link`, not yet initialised. `soft` holds the
    /// configured soft limits the session enforces.
    pub fn new(link: L, soft: PtuConfig, settings: SessionSettings) -> Session<L> {
        Session {
            link,
            parser: ReplyParser::new(),
            settings,
            soft,
            info: None,
            events: Vec::new(),
            protocol: LinkProtocol::Ascii,
            binary_events: 0,
            stray: Vec::new(),
            rebooted: false,
            exchanges: 0,
            resyncs: 0,
            processed: None,
            backlog: Vec::new(),
            interrupt: None,
            silence_bound: None,
            unanswered_since: None,
            in_flight: None,
            envelope: None,
            rejected_readings: 0,
            accepted: Vec::new(),
        }
    }

    /// From now on every wait checks `interrupt` (a stop).
    pub fn set_interrupt(&mut self, interrupt: Interrupt) {
        self.interrupt = Some(interrupt);
    }

    /// A unit that answers nothing for `bound` once initialised is a lost
    /// link (initialisation waits out a homing whatever this says).
    pub fn set_silence_bound(&mut self, bound: Duration) {
        self.silence_bound = Some(bound);
    }

    /// The readings the last poll passed on, each axis with the time (on
    /// the link's clock) the unit took it.
    pub fn accepted_readings(&self) -> &[(Axis, i32, Duration)] {
        &self.accepted
    }

    /// Readings not used: ambiguous, or implausible for the unit's motion.
    pub fn rejected_readings(&self) -> u64 {
        self.rejected_readings
    }

    fn interrupted(&self) -> bool {
        self.interrupt
            .as_ref()
            .is_some_and(|stop| stop(self.link.now()))
    }

    /// Sends bytes, noting when the unit began to owe an answer.
    fn send(&mut self, bytes: &[u8]) -> Result<(), DriverError> {
        if self.unanswered_since.is_none() {
            self.unanswered_since = Some(self.link.now());
        }
        self.link.send(bytes)?;
        Ok(())
    }

    /// The unit answered.
    fn heard(&mut self) {
        self.unanswered_since = None;
    }

    /// Reads what has arrived (the backlog first), waiting at most
    /// `timeout`, ending early for a stop or a silence beyond the bound.
    fn read(&mut self, buf: &mut [u8], timeout: Duration) -> Result<usize, DriverError> {
        if !self.backlog.is_empty() {
            let n = self.backlog.len().min(buf.len());
            buf[..n].copy_from_slice(&self.backlog[..n]);
            self.backlog.drain(..n);
            return Ok(n);
        }
        if self.interrupted() {
            return Err(DriverError::Interrupted);
        }
        let mut wait = timeout;
        if let (Some(bound), Some(since)) = (self.silence_bound, self.unanswered_since) {
            let silent = self.link.now().saturating_sub(since);
            if silent >= bound {
                return Err(DriverError::Silent { silent_for: silent });
            }
            wait = wait.min(bound - silent);
        }
        if self.interrupt.is_some() {
            wait = wait.min(INTERRUPT_POLL);
        }
        Ok(self.link.receive(buf, wait)?)
    }

    pub fn link(&self) -> &L {
        &self.link
    }

    pub fn link_mut(&mut self) -> &mut L {
        &mut self.link
    }

    /// The link, the session done with.
    pub fn into_link(self) -> L {
        self.link
    }

    pub fn exchanges(&self) -> u64 {
        self.exchanges
    }

    /// When the unit processed the last command that was answered, on the
    /// link's clock: when the first bytes of its reply arrived, less their
    /// wire time (a unit answers as it processes). A query's value is the
    /// unit's state at that time, not when the reply was complete: a 223
    /// reply is 8 bytes, 8 ms at 9600 baud, in which the head moves up to 0.4
    /// degrees at 800 positions/s. `None` before any reply.
    pub(crate) fn last_processed(&self) -> Option<Duration> {
        self.processed
    }

    /// When the unit began to send a byte that arrived `from_end` bytes
    /// before the end of the read just made (1: the read's last byte): the
    /// bytes of a read came one byte time apart, the last one now.
    fn sent_at(&self, from_end: usize) -> Duration {
        let byte = Duration::from_secs_f64(10.0 / f64::from(self.soft.baud.max(1)));
        let wire = byte * u32::try_from(from_end).unwrap_or(u32::MAX);
        self.link.now().saturating_sub(wire)
    }

    /// Limit events seen since the last call.
    pub fn take_events(&mut self) -> Vec<Axis> {
        std::mem::take(&mut self.events)
    }

    /// Whether the unit rebooted (a banner went by) since the last initialisation.
    pub fn rebooted(&self) -> bool {
        self.rebooted
    }

    /// Waits for the unit, sets its modes, reads what it is, checks the soft limits.
    pub fn initialise(&mut self) -> Result<&UnitInfo, DriverError> {
        // Initialisation waits out a homing: silence is expected.
        let silence = self.silence_bound.take();
        let result = self.initialise_unit();
        self.silence_bound = silence;
        self.unanswered_since = None;
        result?;
        self.info
            .as_ref()
            .ok_or(DriverError::NotReady(Duration::ZERO))
    }

    fn initialise_unit(&mut self) -> Result<(), DriverError> {
        self.envelope = None;
        self.wait_ready()?;
        self.rebooted = false;
        for mode in [
            UnitCommand::EchoDisable,
            UnitCommand::FeedbackTerse,
            UnitCommand::ControlIndependent,
            UnitCommand::Immediate,
            UnitCommand::LimitsEnable,
        ] {
            self.execute(Command::Unit(mode))?;
        }
        let version = self.execute(Command::Unit(UnitCommand::Version))?;
        if self.settings.set_motion {
            for axis in [Axis::Pan, Axis::Tilt] {
                self.set_motion(axis)?;
            }
        }
        let pan = self.read_axis(Axis::Pan)?;
        let tilt = self.read_axis(Axis::Tilt)?;
        let info = UnitInfo { version, pan, tilt };
        self.check_against_unit(&info)?;
        let move_speed = f64::from(info.pan.upper_speed_pos_s.max(info.tilt.upper_speed_pos_s));
        let accel = [info.pan.accel_pos_s2, info.tilt.accel_pos_s2].map(f64::from);
        self.envelope = Some(MotionEnvelope::new(move_speed, accel, self.link.now()));
        self.info = Some(info);
        self.protocol = LinkProtocol::Ascii;
        self.anchor_readings()?;
        self.protocol = self.choose_protocol(self.soft.protocol)?;
        Ok(())
    }

    /// The first readings, with nothing to check them against, are read
    /// twice and taken when both agree (`poll_checked`): here, in ASCII,
    /// not in the exchanges' budget. A glitch is read again.
    fn anchor_readings(&mut self) -> Result<(), DriverError> {
        let mut last = None;
        for _ in 0..READ_ATTEMPTS {
            match self.poll_checked(Exchange::PollAll) {
                Ok(_) => return Ok(()),
                Err(
                    e @ (DriverError::Link(_)
                    | DriverError::Interrupted
                    | DriverError::Rebooted { .. }),
                ) => return Err(e),
                Err(e) => last = Some(e),
            }
        }
        Err(last.unwrap_or(DriverError::NotReady(Duration::ZERO)))
    }

    /// The last reading of an axis taken as true, and when the unit took it.
    pub fn last_accepted(&self, axis: Axis) -> Option<(i32, Duration)> {
        self.envelope.as_ref().and_then(|e| e.last(axis))
    }

    /// The configured speed bounds, base speed and acceleration of an axis
    /// go into the unit where they differ (upper bound first, so that the
    /// others fit under it), each read back. The manual: these must not
    /// change while the unit moves (it recomputes its tables), so this is
    /// done here, once, never in the loop.
    fn set_motion(&mut self, axis: Axis) -> Result<(), DriverError> {
        let soft = &self.soft;
        let wanted = [
            (
                AxisItem::UpperSpeed,
                "max_speed_pos_s",
                soft.max_speed_pos_s,
            ),
            (
                AxisItem::LowerSpeed,
                "min_speed_pos_s",
                soft.min_speed_pos_s,
            ),
            (
                AxisItem::BaseSpeed,
                "base_speed_pos_s",
                soft.base_speed_pos_s,
            ),
            (AxisItem::Acceleration, "accel_pos_s2", soft.accel_pos_s2),
        ];
        for (item, key, value) in wanted {
            let value = i32::try_from(value).unwrap_or(i32::MAX);
            let before = self.query(axis, item)?;
            if before == value {
                continue;
            }
            match self.execute(Command::Set(axis, item, value)) {
                Err(DriverError::Unit { error, .. }) => {
                    return Err(DriverError::SettingRefused {
                        key,
                        axis,
                        value,
                        error,
                    });
                }
                other => other?,
            };
            let after = self.query(axis, item)?;
            if after != value {
                return Err(DriverError::SettingNotKept {
                    key,
                    axis,
                    wanted: value,
                    unit: after,
                });
            }
            tracing::info!(?axis, key, before, after, "PTU set to the configured value");
        }
        Ok(())
    }

    /// Waits until the unit answers the resynchronisation barrier: a unit
    /// that is booting or homing ignores input, so this is also the wait.
    fn wait_ready(&mut self) -> Result<(), DriverError> {
        let bound = self.settings.ready_timeout;
        self.wait_answering(bound)
    }

    /// Repeats the barrier until the unit answers it or `bound` passes
    /// (a unit that is homing ignores input for seconds). Each barrier waits
    /// one command timeout, not the four of a resynchronisation: a homing
    /// unit drops what it is sent, so only a `V` sent after the homing ends
    /// is answered, and the wait should not outlast the homing by more than
    /// that. A late answer to an earlier `V` is the version string all the
    /// same, and a stale one is skipped later.
    pub fn wait_answering(&mut self, bound: Duration) -> Result<(), DriverError> {
        let start = self.link.now();
        loop {
            match self.barrier(self.settings.command_timeout) {
                Ok(()) => return Ok(()),
                Err(e @ (DriverError::Link(_) | DriverError::Interrupted)) => return Err(e),
                Err(e) => tracing::debug!("unit not ready yet: {e}"),
            }
            if self.link.now().saturating_sub(start) >= bound {
                return Err(DriverError::NotReady(bound));
            }
        }
    }

    fn read_axis(&mut self, axis: Axis) -> Result<AxisInfo, DriverError> {
        let resolution = self.execute(Command::Query(axis, AxisItem::Resolution))?;
        let resolution_arcsec =
            decimal_value(&resolution)
                .filter(|r| *r > 0.0)
                .ok_or_else(|| DriverError::BadReply {
                    command: Command::Query(axis, AxisItem::Resolution).to_string(),
                    reply: resolution.clone(),
                })?;
        Ok(AxisInfo {
            resolution_arcsec,
            min_pos: self.query(axis, AxisItem::MinPosition)?,
            max_pos: self.query(axis, AxisItem::MaxPosition)?,
            upper_speed_pos_s: self.query(axis, AxisItem::UpperSpeed)?,
            lower_speed_pos_s: self.query(axis, AxisItem::LowerSpeed)?,
            base_speed_pos_s: self.query(axis, AxisItem::BaseSpeed)?,
            accel_pos_s2: self.query(axis, AxisItem::Acceleration)?,
        })
    }

    /// The configuration must describe this unit: soft limits inside its
    /// limits, the same resolution (the controller converts angles with the
    /// configured one), speeds within its bounds. Nothing is assumed.
    fn check_against_unit(&self, info: &UnitInfo) -> Result<(), DriverError> {
        let soft = &self.soft;
        for axis in [Axis::Pan, Axis::Tilt] {
            let unit = info.axis(axis);
            let relative =
                (unit.resolution_arcsec - soft.resolution_arcsec).abs() / soft.resolution_arcsec;
            if relative > 1e-4 {
                return Err(DriverError::ResolutionMismatch {
                    configured: soft.resolution_arcsec,
                    unit: unit.resolution_arcsec,
                });
            }
            if i64::from(soft.max_speed_pos_s) > i64::from(unit.upper_speed_pos_s) {
                return Err(DriverError::SpeedAboveUnit {
                    axis,
                    configured: soft.max_speed_pos_s,
                    unit: unit.upper_speed_pos_s,
                });
            }
        }
        for axis in [Axis::Pan, Axis::Tilt] {
            let configured = soft.limits_pos(axis);
            let unit = info.axis(axis);
            if configured.0 < unit.min_pos || configured.1 > unit.max_pos {
                return Err(DriverError::LimitsOutsideUnit {
                    axis,
                    configured,
                    unit: (unit.min_pos, unit.max_pos),
                });
            }
        }
        Ok(())
    }

    /// Replaces the soft limits (checked against the unit at the next initialisation).
    pub(crate) fn set_soft_limits(&mut self, soft: PtuConfig) {
        self.soft = soft;
    }

    /// The soft limits of an axis.
    pub(crate) fn soft_limits(&self, axis: Axis) -> (i32, i32) {
        self.soft.limits_pos(axis)
    }

    fn check_position(&self, axis: Axis, position: i32) -> Result<(), DriverError> {
        let limits = self.soft_limits(axis);
        if position < limits.0 || position > limits.1 {
            return Err(DriverError::OutsideSoftLimits {
                axis,
                position,
                limits,
            });
        }
        Ok(())
    }

    fn check_speed(&self, axis: Axis, speed: i32) -> Result<(), DriverError> {
        let max = self.soft.max_speed_pos_s;
        if speed.unsigned_abs() > max {
            return Err(DriverError::SpeedAboveMax { axis, speed, max });
        }
        Ok(())
    }

    /// Sends an absolute position target, refusing one outside the soft limits.
    pub fn move_to(&mut self, axis: Axis, position: i32) -> Result<(), DriverError> {
        self.check_position(axis, position)?;
        self.execute(Command::Set(axis, AxisItem::Position, position))
            .map(|_| ())
    }

    /// Sends a desired speed (`PS<n>` / `TS<n>`; signed in `CV`), refusing
    /// one above the configured upper speed.
    pub(crate) fn set_speed(&mut self, axis: Axis, speed: i32) -> Result<(), DriverError> {
        self.check_speed(axis, speed)?;
        self.execute(Command::Set(axis, AxisItem::Speed, speed))
            .map(|_| ())
    }

    /// `CI` or `CV`. Going to `CI` also writes the configured upper speed
    /// back as both axes' move speed: in `CV` the desired-speed register
    /// held the signed speeds (three commands in all).
    pub(crate) fn set_control_mode(&mut self, mode: ControlMode) -> Result<(), DriverError> {
        match mode {
            ControlMode::Velocity => {
                self.execute(Command::Unit(UnitCommand::ControlVelocity))?;
            }
            ControlMode::Independent => {
                self.execute(Command::Unit(UnitCommand::ControlIndependent))?;
                let speed = i32::try_from(self.soft.max_speed_pos_s).unwrap_or(i32::MAX);
                for axis in [Axis::Pan, Axis::Tilt] {
                    self.execute(Command::Set(axis, AxisItem::Speed, speed))?;
                }
            }
        }
        Ok(())
    }

    /// The protocol the session speaks in its exchanges.
    pub fn protocol(&self) -> LinkProtocol {
        self.protocol
    }

    /// Makes one exchange of the scheduler. Position readings are checked
    /// (`plausible`) and asked again up to [`READ_ATTEMPTS`] times.
    pub fn perform(&mut self, exchange: Exchange) -> Result<Reading, DriverError> {
        if matches!(exchange, Exchange::Poll(_) | Exchange::PollAll) {
            return self.poll_checked(exchange);
        }
        let at = self.link.now();
        if let Some(envelope) = &mut self.envelope {
            match exchange {
                Exchange::Speed(axis, speed) => envelope.speed_sent(axis, speed, at),
                Exchange::Speeds {
                    pan_pos_s,
                    tilt_pos_s,
                } => {
                    envelope.speed_sent(Axis::Pan, pan_pos_s, at);
                    envelope.speed_sent(Axis::Tilt, tilt_pos_s, at);
                }
                Exchange::Move(axis, target) => envelope.target_sent(axis, target, at),
                _ => {}
            }
        }
        let result = self.perform_once(exchange);
        let at = self.processed.unwrap_or_else(|| self.link.now());
        if let (Ok(_), Some(envelope)) = (&result, &mut self.envelope) {
            match exchange {
                Exchange::Speed(axis, speed) => envelope.speed_taken(axis, speed, at),
                Exchange::Speeds {
                    pan_pos_s,
                    tilt_pos_s,
                } => {
                    envelope.speed_taken(Axis::Pan, pan_pos_s, at);
                    envelope.speed_taken(Axis::Tilt, tilt_pos_s, at);
                }
                Exchange::Halt | Exchange::Mode(ControlMode::Independent) => envelope.halted(at),
                _ => {}
            }
        }
        result
    }

    /// A position poll whose readings the unit's motion can explain: an
    /// ambiguous or implausible one is asked again; two readings in a row
    /// that agree with each other are the unit, wherever the last accepted
    /// reading was (it moved without being told, or that reading was bad).
    fn poll_checked(&mut self, exchange: Exchange) -> Result<Reading, DriverError> {
        let mut previous: Option<Vec<(Axis, i32, Duration)>> = None;
        let mut last_error = None;
        for _ in 0..READ_ATTEMPTS {
            let readings = match self.poll_once(exchange) {
                Ok(readings) => readings,
                Err(e @ DriverError::AmbiguousReply { .. }) => {
                    self.rejected_readings += 1;
                    tracing::debug!("asking again: {e}");
                    last_error = Some(e);
                    continue;
                }
                Err(e) => return Err(e),
            };
            let Some(envelope) = &mut self.envelope else {
                return Ok(reading_of(&readings));
            };
            let implausible = readings
                .iter()
                .find_map(|&(axis, position, at)| envelope.check(axis, position, at).err());
            let agreed = previous.as_ref().is_some_and(|before| {
                before.len() == readings.len()
                    && before
                        .iter()
                        .zip(&readings)
                        .all(|(a, b)| a.0 == b.0 && envelope.agree((a.1, a.2), (b.1, b.2)))
            });
            // Nothing to check a first reading against (after an
            // initialisation): it must agree with a second one.
            let unanchored = readings
                .iter()
                .any(|&(axis, _, _)| envelope.last(axis).is_none());
            if unanchored && !agreed {
                if previous.is_some() {
                    self.rejected_readings += 1;
                    tracing::warn!(
                        ?readings,
                        ?previous,
                        "first PTU readings disagree: asked again"
                    );
                    if self.protocol == LinkProtocol::Binary {
                        self.binary_resync(&format!("{exchange:?}"))?;
                    } else {
                        self.resync()?;
                    }
                }
                last_error = Some(DriverError::Unconfirmed {
                    readings: readings.iter().map(|&(axis, p, _)| (axis, p)).collect(),
                });
                previous = Some(readings);
                continue;
            }
            match implausible {
                Some(why) if !agreed => {
                    self.rejected_readings += 1;
                    tracing::warn!("PTU reading asked again: {why:?}");
                    // The line may be out of step (a stray byte before the
                    // reply): the barrier first, or the same shift could
                    // repeat and agree with itself.
                    if self.protocol == LinkProtocol::Binary {
                        self.binary_resync(&format!("{exchange:?}"))?;
                    } else {
                        self.resync()?;
                    }
                    last_error = Some(DriverError::Implausible {
                        axis: why.axis,
                        position: why.position,
                        last: why.last,
                        allowed_pos: why.allowed_pos,
                    });
                    previous = Some(readings);
                }
                _ => {
                    if implausible.is_some() {
                        tracing::warn!(
                            ?readings,
                            "PTU readings agree twice where the unit was not expected: taken"
                        );
                    }
                    for &(axis, position, at) in &readings {
                        envelope.accept(axis, position, at);
                    }
                    let reading = reading_of(&readings);
                    self.accepted = readings;
                    return Ok(reading);
                }
            }
        }
        Err(last_error.unwrap_or(DriverError::NotReady(Duration::ZERO)))
    }

    /// One poll, unchecked: each axis read and when the unit took it.
    fn poll_once(&mut self, exchange: Exchange) -> Result<Vec<(Axis, i32, Duration)>, DriverError> {
        let mut readings = Vec::with_capacity(2);
        if self.protocol == LinkProtocol::Binary {
            let reading = self.perform_once(exchange)?;
            let at = self.processed.unwrap_or_else(|| self.link.now());
            if let Some(p) = reading.pan_pos {
                readings.push((Axis::Pan, p, at));
            }
            if let Some(p) = reading.tilt_pos {
                readings.push((Axis::Tilt, p, at));
            }
            return Ok(readings);
        }
        let axes: &[Axis] = match exchange {
            Exchange::Poll(Axis::Pan) => &[Axis::Pan],
            Exchange::Poll(Axis::Tilt) => &[Axis::Tilt],
            _ => &[Axis::Pan, Axis::Tilt],
        };
        for &axis in axes {
            self.processed = None;
            let position = self.query(axis, AxisItem::Position)?;
            let at = self.processed.unwrap_or_else(|| self.link.now());
            readings.push((axis, position, at));
        }
        Ok(readings)
    }

    /// One exchange, its readings unchecked.
    fn perform_once(&mut self, exchange: Exchange) -> Result<Reading, DriverError> {
        self.processed = None;
        if self.protocol == LinkProtocol::Binary {
            return self.perform_binary(exchange);
        }
        let none = Reading::default();
        match exchange {
            Exchange::Halt => self.halt().map(|_| none),
            Exchange::Mode(mode) => self.set_control_mode(mode).map(|_| none),
            Exchange::Move(axis, position) => self.move_to(axis, position).map(|_| none),
            Exchange::Speed(axis, speed) => self.set_speed(axis, speed).map(|_| none),
            Exchange::Speeds {
                pan_pos_s,
                tilt_pos_s,
            } => {
                self.set_speed(Axis::Pan, pan_pos_s)?;
                self.set_speed(Axis::Tilt, tilt_pos_s).map(|_| none)
            }
            Exchange::Poll(axis) => {
                let position = self.query(axis, AxisItem::Position)?;
                Ok(match axis {
                    Axis::Pan => Reading {
                        pan_pos: Some(position),
                        ..none
                    },
                    Axis::Tilt => Reading {
                        tilt_pos: Some(position),
                        ..none
                    },
                })
            }
            Exchange::PollAll => Ok(Reading {
                pan_pos: Some(self.query(Axis::Pan, AxisItem::Position)?),
                tilt_pos: Some(self.query(Axis::Tilt, AxisItem::Position)?),
            }),
        }
    }

    /// Reads an integer item of an axis.
    pub fn query(&mut self, axis: Axis, item: AxisItem) -> Result<i32, DriverError> {
        let command = Command::Query(axis, item);
        let text = self.execute(command)?;
        match integer_value(&text).and_then(|v| i32::try_from(v).ok()) {
            Some(value) => Ok(value),
            None => {
                // Something unexpected: resynchronise before anything else.
                self.resync()?;
                Err(DriverError::BadReply {
                    command: command.to_string(),
                    reply: text,
                })
            }
        }
    }

    /// `H`: halt both axes.
    pub fn halt(&mut self) -> Result<(), DriverError> {
        self.execute(Command::Unit(UnitCommand::Halt)).map(|_| ())
    }

    /// Sends one command and returns the text of its `*` reply.
    pub fn execute(&mut self, command: Command) -> Result<String, DriverError> {
        self.in_flight = Some(InFlight::Ascii {
            bare: !command.expects_value(),
        });
        let result = self.execute_ascii(command);
        if !matches!(result, Err(DriverError::Interrupted)) {
            self.in_flight = None;
        }
        result
    }

    fn execute_ascii(&mut self, command: Command) -> Result<String, DriverError> {
        let timeout = if command.is_long() {
            self.settings.long_timeout
        } else {
            self.settings.command_timeout
        };
        self.exchanges += 1;
        self.send(&command.encode())?;
        let deadline = self.link.now() + timeout;
        let mut buf = [0u8; 256];
        // When the line being read began, and its `*`: the reply's time is
        // its own first byte's, not that of an event or a stale line read
        // before it.
        let mut line_began = None;
        let mut star = None;
        // Lines that came instead of the reply, to say what happened.
        let mut instead: Vec<String> = Vec::new();
        loop {
            let left = deadline.saturating_sub(self.link.now());
            if left.is_zero() {
                if self.parser.is_mid_line() {
                    instead.push("(a line without its end)".to_string());
                }
                let mut heard = if instead.is_empty() {
                    String::new()
                } else {
                    format!("; the unit sent {instead:?} instead")
                };
                match self.resync() {
                    Ok(()) => {}
                    Err(DriverError::Timeout { waited, .. }) => {
                        heard.push_str(&format!(
                            "; nor to the barrier after it within {waited:?} (the unit is silent)"
                        ));
                    }
                    Err(e) => return Err(e),
                }
                return Err(DriverError::Timeout {
                    command: command.to_string(),
                    waited: timeout,
                    heard,
                });
            }
            let n = self.read(&mut buf, left)?;
            for (i, &byte) in buf[..n].iter().enumerate() {
                if !self.parser.is_mid_line() {
                    line_began = Some(self.sent_at(n - i));
                    star = None;
                }
                if byte == b'*' && star.is_none() {
                    star = Some(self.sent_at(n - i));
                }
                let Some(line) = self.parser.push(byte) else {
                    continue;
                };
                self.events.extend(&line.events);
                let answer = match line.reply {
                    LineReply::Ok(text) if command != VERSION && is_version(&text) => {
                        tracing::debug!("stale version reply from a resynchronisation skipped");
                        None
                    }
                    // A value where a bare `*` is due: the late reply to an
                    // earlier query. Skipping it realigns the pairs at once.
                    LineReply::Ok(text) if !command.expects_value() && !text.is_empty() => {
                        tracing::debug!(%command, stale = %text, "stale reply skipped");
                        instead.push(format!("* {text}"));
                        None
                    }
                    // A bare `*` where a value is due: cannot tell which
                    // reply is whose, so resynchronise.
                    LineReply::Ok(text) if command.expects_value() && text.is_empty() => {
                        self.heard();
                        self.backlog.extend_from_slice(&buf[i + 1..n]);
                        self.resync()?;
                        return Err(DriverError::BadReply {
                            command: command.to_string(),
                            reply: "*".to_string(),
                        });
                    }
                    LineReply::Ok(text) => Some(Ok(text)),
                    LineReply::Error(error) => Some(Err(DriverError::Unit {
                        command: command.to_string(),
                        error,
                    })),
                    // The power-up banner: the unit rebooted, and lost
                    // the command; no reply will come.
                    LineReply::Other(text) if is_version(&text) => {
                        self.banner_seen();
                        Some(Err(DriverError::Rebooted {
                            command: command.to_string(),
                        }))
                    }
                    LineReply::Other(text) => {
                        self.unsolicited(&text);
                        if !text.is_empty() {
                            instead.push(text);
                        }
                        None
                    }
                };
                if let Some(answer) = answer {
                    self.processed = star.or(line_began);
                    // What came after the reply in the same read (a `!T`)
                    // is the next read's.
                    self.backlog.extend_from_slice(&buf[i + 1..n]);
                    self.heard();
                    return answer;
                }
            }
        }
    }

    /// Raw bytes read outside a reply: a power-up banner split over two
    /// reads (or half swallowed by a binary reply) is still seen. The banner
    /// begins a line; the `V` reply says `* ` first.
    fn note_stray(&mut self, bytes: &[u8]) {
        const BANNER: &[u8] = b"\nPan-Tilt Controller";
        self.stray.extend_from_slice(bytes);
        if self.stray.windows(BANNER.len()).any(|w| w == BANNER) {
            self.banner_seen();
            self.stray.clear();
        }
        let keep = self.stray.len().saturating_sub(BANNER.len());
        self.stray.drain(..keep);
    }

    /// A power-up banner: a reboot once the unit was initialised; before
    /// that, the power-up the initialisation waits out (not worth a warning).
    fn banner_seen(&mut self) {
        if self.rebooted {
            return;
        }
        if self.info.is_some() {
            tracing::warn!("the unit printed its power-up banner: it rebooted");
        } else {
            tracing::debug!("the unit's power-up banner");
        }
        self.rebooted = true;
    }

    fn unsolicited(&mut self, text: &str) {
        if text.contains("Pan-Tilt Controller") {
            self.banner_seen();
        } else if !text.is_empty() {
            tracing::debug!(line = text, "unsolicited line from the unit");
        }
    }

    /// The barrier: ends any half-parsed command, then sends `V` and
    /// discards every line until the version string comes back.
    pub(crate) fn resync(&mut self) -> Result<(), DriverError> {
        self.barrier(self.settings.command_timeout * 4)
    }

    /// The barrier, waiting `wait` for the version string.
    fn barrier(&mut self, wait: Duration) -> Result<(), DriverError> {
        self.resyncs += 1;
        self.send(b"   ")?;
        self.parser.clear();
        self.send(&VERSION.encode())?;
        let deadline = self.link.now() + wait;
        let mut buf = [0u8; 256];
        while self.link.now() < deadline {
            let left = deadline.saturating_sub(self.link.now());
            let n = self.read(&mut buf, left)?;
            self.note_stray(&buf[..n]);
            for (i, &byte) in buf[..n].iter().enumerate() {
                let Some(line) = self.parser.push(byte) else {
                    continue;
                };
                self.events.extend(&line.events);
                match &line.reply {
                    LineReply::Ok(text) if is_version(text) => {
                        self.backlog.extend_from_slice(&buf[i + 1..n]);
                        self.heard();
                        return Ok(());
                    }
                    LineReply::Other(text) => self.unsolicited(text),
                    _ => {} // a late reply to an abandoned command
                }
            }
        }
        Err(DriverError::Timeout {
            command: "V (resynchronisation)".to_string(),
            waited: wait,
            heard: String::new(),
        })
    }
}

/// The readings of a poll as the feedback takes them.
fn reading_of(readings: &[(Axis, i32, Duration)]) -> Reading {
    let mut reading = Reading::default();
    for &(axis, position, _) in readings {
        match axis {
            Axis::Pan => reading.pan_pos = Some(position),
            Axis::Tilt => reading.tilt_pos = Some(position),
        }
    }
    reading
}

const VERSION: Command = Command::Unit(UnitCommand::Version);

/// Whether a reply is the firmware version string (the barrier's answer).
fn is_version(text: &str) -> bool {
    text.contains("Pan-Tilt Controller")
}

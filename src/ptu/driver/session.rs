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
//!   (each reply read), reads what the unit is (resolution, limits, speed
//!   bounds, acceleration, version) and refuses configured soft limits that
//!   lie outside the unit's;
//! - it never sends a position outside the soft limits ([`Session::move_to`])
//!   nor a speed above the configured upper speed;
//! - at the end of initialisation it chooses the protocol of the exchanges
//!   (`ptu.protocol`; binary when the unit has it, see `session/binary.rs`);
//!   initialisation, the barrier and the bench tool's commands stay ASCII.
//!
//! On stop the owner halts the unit (`Session::halt`).

use std::time::Duration;

use crate::config::PtuConfig;
use crate::messages::Axis;
use crate::messages::LinkProtocol;
use crate::ptu::ascii::command::{AxisItem, Command, UnitCommand};
use crate::ptu::ascii::error::UnitError;
use crate::ptu::ascii::reply::{LineReply, ReplyParser, decimal_value, integer_value};
use crate::ptu::binary::status::Status;
use crate::ptu::driver::link::{Link, LinkError};
use crate::ptu::driver::scheduler::{ControlMode, Exchange};
use crate::ptu::feedback::Reading;

mod binary;

/// Timing of a session.
#[derive(Debug, Clone, PartialEq)]
pub struct SessionSettings {
    /// Wait for a reply to an ordinary command.
    pub command_timeout: Duration,
    /// Wait for `R` (homing) and `A` (end of motion).
    pub long_timeout: Duration,
    /// How long start-up waits for a unit that is booting or homing.
    pub ready_timeout: Duration,
    /// Input quiet for this long ends a resynchronisation; before one after
    /// a binary exchange the driver also pauses this long, so that a
    /// half-received binary command is dropped by the unit.
    pub quiet: Duration,
    /// A binary reply that more bytes could still change (an event-like
    /// byte where a value's low byte is due) is read once the line has been
    /// quiet this long. USB serial adapters deliver in chunks up to 16 ms apart.
    pub binary_quiet: Duration,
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
    pub fn axis(&self, axis: Axis) -> &AxisInfo {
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
    #[error("no reply to `{command}` within {waited:?}")]
    Timeout { command: String, waited: Duration },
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
}

impl DriverError {
    /// Whether the link itself failed (reconnect) rather than one exchange.
    pub fn is_link_lost(&self) -> bool {
        matches!(self, DriverError::Link(_))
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
        }
    }

    pub fn link(&self) -> &L {
        &self.link
    }

    pub fn link_mut(&mut self) -> &mut L {
        &mut self.link
    }

    pub fn info(&self) -> Option<&UnitInfo> {
        self.info.as_ref()
    }

    pub fn exchanges(&self) -> u64 {
        self.exchanges
    }

    pub fn resyncs(&self) -> u64 {
        self.resyncs
    }

    /// When the unit processed the last command that was answered, on the
    /// link's clock: when the first bytes of its reply arrived, less their
    /// wire time (a unit answers as it processes). A query's value is the
    /// unit's state at that time, not when the reply was complete: a 223
    /// reply is 8 bytes, 8 ms at 9600 baud, in which the head moves up to 0.4
    /// degrees at 800 positions/s. `None` before any reply.
    pub fn last_processed(&self) -> Option<Duration> {
        self.processed
    }

    /// The first `n` bytes of a reply just arrived.
    fn reply_began(&mut self, n: usize) {
        let byte = Duration::from_secs_f64(10.0 / f64::from(self.soft.baud.max(1)));
        let wire = byte * u32::try_from(n).unwrap_or(u32::MAX);
        self.processed = Some(self.link.now().saturating_sub(wire));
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
        let pan = self.read_axis(Axis::Pan)?;
        let tilt = self.read_axis(Axis::Tilt)?;
        let info = UnitInfo { version, pan, tilt };
        self.check_against_unit(&info)?;
        self.info = Some(info);
        self.protocol = LinkProtocol::Ascii;
        self.protocol = self.choose_protocol(self.soft.protocol)?;
        self.info
            .as_ref()
            .ok_or(DriverError::NotReady(Duration::ZERO))
    }

    /// Waits until the unit answers the resynchronisation barrier: a unit
    /// that is booting or homing ignores input, so this is also the wait.
    fn wait_ready(&mut self) -> Result<(), DriverError> {
        let start = self.link.now();
        loop {
            match self.resync() {
                Ok(()) => return Ok(()),
                Err(DriverError::Link(e)) => return Err(DriverError::Link(e)),
                Err(e) => tracing::debug!("unit not ready yet: {e}"),
            }
            if self.link.now().saturating_sub(start) >= self.settings.ready_timeout {
                return Err(DriverError::NotReady(self.settings.ready_timeout));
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
    pub fn set_soft_limits(&mut self, soft: PtuConfig) {
        self.soft = soft;
    }

    /// The soft limits of an axis.
    pub fn soft_limits(&self, axis: Axis) -> (i32, i32) {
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
    pub fn set_speed(&mut self, axis: Axis, speed: i32) -> Result<(), DriverError> {
        self.check_speed(axis, speed)?;
        self.execute(Command::Set(axis, AxisItem::Speed, speed))
            .map(|_| ())
    }

    /// `CI` or `CV`. Going to `CI` also writes the configured upper speed
    /// back as both axes' move speed: in `CV` the desired-speed register
    /// held the signed speeds (three commands in all).
    pub fn set_control_mode(&mut self, mode: ControlMode) -> Result<(), DriverError> {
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

    /// Makes one exchange of the scheduler.
    pub fn perform(&mut self, exchange: Exchange) -> Result<Reading, DriverError> {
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
        let timeout = if command.is_long() {
            self.settings.long_timeout
        } else {
            self.settings.command_timeout
        };
        self.exchanges += 1;
        self.link.send(&command.encode())?;
        let deadline = self.link.now() + timeout;
        let mut buf = [0u8; 256];
        let mut replying = false;
        loop {
            let left = deadline.saturating_sub(self.link.now());
            if left.is_zero() {
                self.resync()?;
                return Err(DriverError::Timeout {
                    command: command.to_string(),
                    waited: timeout,
                });
            }
            let n = self.link.receive(&mut buf, left)?;
            if n > 0 && !replying {
                replying = true;
                self.reply_began(n);
            }
            for &byte in &buf[..n] {
                let Some(line) = self.parser.push(byte) else {
                    continue;
                };
                self.events.extend(&line.events);
                match line.reply {
                    LineReply::Ok(text) if command != VERSION && is_version(&text) => {
                        tracing::debug!("stale version reply from a resynchronisation skipped");
                    }
                    // A value where a bare `*` is due: the late reply to an
                    // earlier query. Skipping it realigns the pairs at once.
                    LineReply::Ok(text) if !command.expects_value() && !text.is_empty() => {
                        tracing::debug!(%command, stale = %text, "stale reply skipped");
                    }
                    // A bare `*` where a value is due: cannot tell which
                    // reply is whose, so resynchronise.
                    LineReply::Ok(text) if command.expects_value() && text.is_empty() => {
                        self.resync()?;
                        return Err(DriverError::BadReply {
                            command: command.to_string(),
                            reply: text,
                        });
                    }
                    LineReply::Ok(text) => return Ok(text),
                    LineReply::Error(error) => {
                        return Err(DriverError::Unit {
                            command: command.to_string(),
                            error,
                        });
                    }
                    LineReply::Other(text) => self.unsolicited(&text),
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
    pub fn resync(&mut self) -> Result<(), DriverError> {
        self.resyncs += 1;
        self.link.send(b"   ")?;
        self.parser.clear();
        self.link.send(&VERSION.encode())?;
        let deadline = self.link.now() + self.settings.command_timeout * 4;
        let mut buf = [0u8; 256];
        while self.link.now() < deadline {
            let left = deadline.saturating_sub(self.link.now());
            let n = self.link.receive(&mut buf, left)?;
            self.note_stray(&buf[..n]);
            for &byte in &buf[..n] {
                let Some(line) = self.parser.push(byte) else {
                    continue;
                };
                self.events.extend(&line.events);
                match &line.reply {
                    LineReply::Ok(text) if is_version(text) => return Ok(()),
                    LineReply::Other(text) => self.unsolicited(text),
                    _ => {} // a late reply to an abandoned command
                }
            }
        }
        Err(DriverError::Timeout {
            command: "V (resynchronisation)".to_string(),
            waited: self.settings.command_timeout * 4,
        })
    }
}

const VERSION: Command = Command::Unit(UnitCommand::Version);

/// Whether a reply is the firmware version string (the barrier's answer).
fn is_version(text: &str) -> bool {
    text.contains("Pan-Tilt Controller")
}

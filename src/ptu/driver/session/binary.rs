//! The binary half of a [`Session`]: support detection, pipelined binary
//! exchanges, event bytes.
//!
//! Initialisation, queries of what the unit is and the resynchronisation
//! barrier stay ASCII (the same link takes both); the exchanges of the
//! control loop go binary when the unit has it:
//! - detection: the firmware version (`V`) must name a v2 or later
//!   controller, then a harmless probe: the binary pan position query (145)
//!   must answer the position ASCII `PP` just read. Otherwise ASCII, with a
//!   log line that says why (`ptu.protocol = "auto"`), or an error
//!   (`"binary"`);
//! - several commands may go back to back before their replies are read
//!   (pipelining, as the vendor's library does); the replies are decoded as
//!   one sequence of fields by `ptu::binary::reply`, event bytes stripped
//!   wherever they come and reported: limit events as the ASCII `!P` / `!T`
//!   are, the others counted and logged;
//! - a reply that fits more than one reading is an error, never a guess;
//!   one that fits none, or none in time, resynchronises: a pause (the unit
//!   drops a half-received binary command), then the ASCII barrier;
//! - a power-up banner instead of a reply (its first bytes fit no value, or
//!   its CR reads as status 13) ends the exchange with
//!   [`DriverError::Rebooted`] after that pause, as in ASCII: no barrier,
//!   which a homing unit would not answer, and no refusal counted; once a
//!   banner has gone by nothing binary is sent until the next
//!   initialisation.

use std::time::Duration;

use crate::config::PtuProtocol;
use crate::messages::{Axis, LinkProtocol};
use crate::ptu::ascii::command::AxisItem;
use crate::ptu::ascii::reply::LineReply;
use crate::ptu::binary::command::{BinaryCommand, ReplyKind};
use crate::ptu::binary::reply::{Datum, Decode, Field, decode};
use crate::ptu::binary::status::{Event, Status, is_event};
use crate::ptu::driver::link::Link;
use crate::ptu::driver::scheduler::{ControlMode, Exchange};
use crate::ptu::feedback::Reading;

use super::{DriverError, InFlight, Session};

/// Positions a probe's answer may differ from `PP` by (the unit may creep).
const PROBE_TOLERANCE_POS: i32 = 50;

/// Times the probe (`PP`, then 145) is tried before the unit is said not
/// to have the binary protocol: one noise hit must not decide the session.
pub(crate) const PROBE_ATTEMPTS: usize = 3;

/// The major version in a firmware string like `Pan-Tilt Controller v2.12.1d1(C14/E), ...`.
pub(crate) fn firmware_major(version: &str) -> Option<u32> {
    let start = version.find(" v").map(|i| i + 2)?;
    let digits: String = version[start..]
        .chars()
        .take_while(char::is_ascii_digit)
        .collect();
    digits.parse().ok()
}

impl<L: Link> Session<L> {
    /// Decides the protocol of the exchanges (see the module's comment).
    pub(super) fn choose_protocol(
        &mut self,
        wanted: PtuProtocol,
    ) -> Result<LinkProtocol, DriverError> {
        if wanted == PtuProtocol::Ascii {
            tracing::info!("PTU protocol: ASCII (ptu.protocol = \"ascii\")");
            return Ok(LinkProtocol::Ascii);
        }
        let version = self
            .info
            .as_ref()
            .map(|i| i.version.clone())
            .unwrap_or_default();
        let unsupported = match firmware_major(&version) {
            None => Some(format!("firmware version {version:?} not recognised")),
            Some(major) if major < 2 => Some(format!("firmware v{major} ({version:?})")),
            Some(_) => {
                let mut failed = None;
                for attempt in 1..=PROBE_ATTEMPTS {
                    match self.probe_binary() {
                        Ok(()) => {
                            failed = None;
                            break;
                        }
                        Err(DriverError::Link(e)) => return Err(DriverError::Link(e)),
                        Err(DriverError::Interrupted) => return Err(DriverError::Interrupted),
                        Err(e) => {
                            tracing::debug!(attempt, "binary probe failed: {e}");
                            failed = Some(format!(
                                "the binary probe (PP, then 145) failed {PROBE_ATTEMPTS} times, last: {e}"
                            ));
                        }
                    }
                }
                failed
            }
        };
        match unsupported {
            None => {
                tracing::info!(%version, "PTU protocol: binary (firmware and probe agree)");
                Ok(LinkProtocol::Binary)
            }
            Some(reason) if wanted == PtuProtocol::Binary => {
                Err(DriverError::BinaryUnavailable(reason))
            }
            Some(reason) => {
                tracing::warn!(
                    "PTU binary protocol not available ({reason}): falling back to ASCII at {} commands/s",
                    self.soft.command_budget_per_s
                );
                Ok(LinkProtocol::Ascii)
            }
        }
    }

    /// The harmless probe: binary 145 must answer what ASCII `PP` says.
    fn probe_binary(&mut self) -> Result<(), DriverError> {
        let ascii = self.query(Axis::Pan, AxisItem::Position)?;
        let data = self.binary(&[BinaryCommand::QueryPosition(Axis::Pan)])?;
        match data.as_slice() {
            [Datum::Value(v)] if (i32::from(*v) - ascii).abs() <= PROBE_TOLERANCE_POS => Ok(()),
            other => Err(DriverError::BadReply {
                command: "the binary probe (145)".to_string(),
                reply: format!("{other:?} where PP says {ascii}"),
            }),
        }
    }

    /// The fields a command's reply holds.
    fn fields(&self, command: &BinaryCommand) -> Vec<Field> {
        let range = |axis: Axis| {
            let (lo, hi) = self
                .info
                .as_ref()
                .map(|i| (i.axis(axis).min_pos, i.axis(axis).max_pos))
                .unwrap_or((i32::from(i16::MIN), i32::from(i16::MAX)));
            Field::Value {
                min: i16::try_from(lo).unwrap_or(i16::MIN),
                max: i16::try_from(hi).unwrap_or(i16::MAX),
            }
        };
        let speed = |axis: Axis| {
            let upper = self
                .info
                .as_ref()
                .map_or(i32::from(i16::MAX), |i| i.axis(axis).upper_speed_pos_s);
            let upper = i16::try_from(upper).unwrap_or(i16::MAX);
            Field::Value {
                min: -upper,
                max: upper,
            }
        };
        match (command, command.reply_kind()) {
            (BinaryCommand::QueryPosition(axis), _) => vec![range(*axis)],
            (BinaryCommand::QueryPositionsAndSpeeds, _) => vec![
                range(Axis::Pan),
                range(Axis::Tilt),
                speed(Axis::Pan),
                speed(Axis::Tilt),
            ],
            (_, ReplyKind::Status) => vec![Field::Status],
            // Lines (196) are not pipelined; the driver reads V in ASCII.
            (_, _) => Vec::new(),
        }
    }

    /// Sends `commands` back to back and reads all their replies; a status
    /// other than OK is an error naming the command.
    pub fn binary(&mut self, commands: &[BinaryCommand]) -> Result<Vec<Datum>, DriverError> {
        let name = format!("{commands:?}");
        let shape: Vec<Field> = commands.iter().flat_map(|c| self.fields(c)).collect();
        let bytes: Vec<u8> = commands.iter().flat_map(BinaryCommand::encode).collect();
        self.exchanges += commands.len() as u64;
        let expected: usize = shape.iter().map(Field::len).sum();
        self.in_flight = Some(InFlight::Binary { owed: expected });
        let result = self.binary_exchange(commands, &shape, &bytes, &name);
        if !matches!(result, Err(DriverError::Interrupted)) {
            self.in_flight = None;
        }
        result
    }

    fn binary_exchange(
        &mut self,
        commands: &[BinaryCommand],
        shape: &[Field],
        bytes: &[u8],
        name: &str,
    ) -> Result<Vec<Datum>, DriverError> {
        let name = name.to_string();
        // Bytes already waiting are no reply to these commands (a stray
        // byte after the last reply was complete): read as events and
        // banners, never as the start of this reply.
        let mut stale = [0u8; 256];
        loop {
            let n = self.read(&mut stale, Duration::ZERO)?;
            if n == 0 {
                break;
            }
            self.read_as_ascii(&stale[..n]);
            for event in stale[..n].iter().filter_map(|b| Event::from_byte(*b)) {
                self.note_events(&[event]);
            }
        }
        // A power-up banner among them (or before): the unit is homing and
        // would lose the commands; nothing goes until it is initialised again.
        if self.rebooted {
            return Err(DriverError::Rebooted { command: name });
        }
        self.send(bytes)?;
        let timeout = self.settings.command_timeout;
        let deadline = self.link.now() + timeout;
        let mut received = Vec::new();
        let mut buf = [0u8; 256];
        let mut began = false;
        loop {
            let left = deadline.saturating_sub(self.link.now());
            if left.is_zero() {
                self.read_as_ascii(&received);
                self.binary_resync(&name)?;
                return Err(DriverError::Timeout {
                    command: name,
                    waited: timeout,
                    heard: if received.is_empty() {
                        String::new()
                    } else {
                        format!("; the unit sent {received:?}, no reply of that shape")
                    },
                });
            }
            let n = self.read(&mut buf, left.min(self.settings.binary_quiet))?;
            // The reply's time is its first data byte's, not an event's.
            if !began {
                if let Some(i) = buf[..n].iter().position(|b| !is_event(*b)) {
                    began = true;
                    self.processed = Some(self.sent_at(n - i));
                }
            }
            received.extend_from_slice(&buf[..n]);
            if let Some(InFlight::Binary { owed }) = &mut self.in_flight {
                let data = buf[..n].iter().filter(|b| !is_event(**b)).count();
                *owed = owed.saturating_sub(data);
            }
            if received.is_empty() {
                continue;
            }
            match decode(shape, &received, n == 0) {
                Decode::Incomplete => {}
                Decode::Done(decoded) => {
                    self.heard();
                    self.note_events(&decoded.events);
                    let refused = decoded
                        .data
                        .iter()
                        .any(|d| matches!(d, Datum::Status(s) if *s != Status::Ok));
                    if refused {
                        // The banner begins with CR, status 13: what follows
                        // tells a refusal from a reboot.
                        self.pause_as_ascii(self.settings.quiet)?;
                        if self.rebooted {
                            return Err(DriverError::Rebooted { command: name });
                        }
                    }
                    return self.check_statuses(commands, decoded.data, &name);
                }
                Decode::Ambiguous { events } => {
                    self.heard();
                    self.note_events(&events);
                    return Err(DriverError::AmbiguousReply { command: name });
                }
                Decode::Invalid => {
                    self.read_as_ascii(&received);
                    self.binary_resync(&name)?;
                    return Err(DriverError::BadReply {
                        command: name,
                        reply: format!("{received:?}"),
                    });
                }
            }
        }
    }

    /// Bytes that are no binary reply may be ASCII: a power-up banner (the
    /// unit rebooted) or limit events must not go unnoticed.
    fn read_as_ascii(&mut self, bytes: &[u8]) {
        self.note_stray(bytes);
        for &byte in bytes {
            if let Some(line) = self.parser.push(byte) {
                self.events.extend(&line.events);
                if let LineReply::Other(text) = &line.reply {
                    self.unsolicited(text);
                }
            }
        }
    }

    pub(super) fn note_events(&mut self, events: &[Event]) {
        for event in events {
            match event {
                Event::Limit(axis) => self.events.push(*axis),
                other => {
                    self.binary_events += 1;
                    tracing::warn!(?other, "PTU event byte");
                }
            }
        }
    }

    fn check_statuses(
        &mut self,
        commands: &[BinaryCommand],
        data: Vec<Datum>,
        name: &str,
    ) -> Result<Vec<Datum>, DriverError> {
        let refused = data.iter().find_map(|d| match d {
            Datum::Status(status) if *status != Status::Ok => Some(*status),
            _ => None,
        });
        match refused {
            Some(status) => Err(DriverError::BinaryRefused {
                command: if commands.len() == 1 {
                    format!("{:?}", commands[0])
                } else {
                    name.to_string()
                },
                status,
            }),
            None => Ok(data),
        }
    }

    /// A pause (the unit drops a half-received binary command), then the
    /// barrier. A power-up banner seen by then ends it instead: the unit
    /// rebooted while `command` was due and ignores input while it homes
    /// (seconds: no barrier would be answered).
    pub(super) fn binary_resync(&mut self, command: &str) -> Result<(), DriverError> {
        self.pause_as_ascii(self.settings.quiet)?;
        if self.rebooted {
            return Err(DriverError::Rebooted {
                command: command.to_string(),
            });
        }
        self.resync()
    }

    /// Reads for `pause`, everything as ASCII (a banner, `!P` lines).
    fn pause_as_ascii(&mut self, pause: Duration) -> Result<(), DriverError> {
        let until = self.link.now() + pause;
        let mut buf = [0u8; 256];
        while self.link.now() < until {
            let left = until.saturating_sub(self.link.now());
            let n = self.read(&mut buf, left)?;
            self.read_as_ascii(&buf[..n]);
        }
        Ok(())
    }

    fn word(&self, axis: Axis, value: i32) -> Result<i16, DriverError> {
        i16::try_from(value).map_err(|_| DriverError::OutsideSoftLimits {
            axis,
            position: value,
            limits: self.soft_limits(axis),
        })
    }

    /// One exchange of the scheduler in the binary protocol.
    pub(super) fn perform_binary(&mut self, exchange: Exchange) -> Result<Reading, DriverError> {
        use BinaryCommand as B;
        let none = Reading::default();
        let commands = match exchange {
            Exchange::Halt => vec![B::Halt],
            Exchange::Mode(ControlMode::Velocity) => vec![B::PureVelocity],
            Exchange::Mode(ControlMode::Independent) => {
                // The move speed goes back into the desired-speed register.
                let max = i16::try_from(self.soft.max_speed_pos_s).unwrap_or(i16::MAX);
                vec![
                    B::Independent,
                    B::Speed(Axis::Pan, max),
                    B::Speed(Axis::Tilt, max),
                ]
            }
            Exchange::Move(axis, position) => {
                self.check_position(axis, position)?;
                vec![B::Position(axis, self.word(axis, position)?)]
            }
            Exchange::Speed(axis, speed) => {
                self.check_speed(axis, speed)?;
                vec![B::Speed(axis, self.word(axis, speed)?)]
            }
            Exchange::Speeds {
                pan_pos_s,
                tilt_pos_s,
            } => {
                self.check_speed(Axis::Pan, pan_pos_s)?;
                self.check_speed(Axis::Tilt, tilt_pos_s)?;
                vec![B::Speeds {
                    pan: self.word(Axis::Pan, pan_pos_s)?,
                    tilt: self.word(Axis::Tilt, tilt_pos_s)?,
                }]
            }
            Exchange::Poll(axis) => vec![B::QueryPosition(axis)],
            Exchange::PollAll => vec![B::QueryPositionsAndSpeeds],
        };
        let data = self.binary(&commands)?;
        let value = |i: usize| match data.get(i) {
            Some(Datum::Value(v)) => Some(i32::from(*v)),
            _ => None,
        };
        Ok(match exchange {
            Exchange::Poll(Axis::Pan) => Reading {
                pan_pos: value(0),
                ..none
            },
            Exchange::Poll(Axis::Tilt) => Reading {
                tilt_pos: value(0),
                ..none
            },
            Exchange::PollAll => Reading {
                pan_pos: value(0),
                tilt_pos: value(1),
            },
            _ => none,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_firmware_major_version_is_read_from_the_banner() {
        assert_eq!(
            firmware_major("Pan-Tilt Controller v2.12.1d1(C14/E), (C)1988-2006 DPerception"),
            Some(2)
        );
        assert_eq!(firmware_major("Pan-Tilt Controller v1.9"), Some(1));
        assert_eq!(firmware_major("something else"), None);
    }
}

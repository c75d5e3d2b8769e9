//! The bench tool's work on a unit (`chameleon ptu info/move/halt/reset/monitor`),
//! over any [`Link`]: a serial port, or the emulator in virtual time (tests).
//!
//! A bench command survives the link's glitches as the daemon does: after
//! a garbled, dropped or late reply the barrier (`Session::wait_answering`)
//! is repeated until the unit answers or [`ANSWER_WAIT`] passes, a unit
//! that rebooted meanwhile is initialised again, and the command goes
//! again, up to [`ATTEMPTS`] times. Each retry is a note (stderr); a
//! failure says every attempt's error. Bad input (an angle that is not a
//! number, or outside the unit's limits) is refused before anything that
//! moves is sent ([`BadMove`]; the tool exits 2).

use std::io::Write;
use std::time::Duration;

use crate::config::PtuConfig;
use crate::messages::Axis;
use crate::ptu::ascii::command::{AxisItem, Command, UnitCommand};
use crate::ptu::driver::link::Link;
use crate::ptu::driver::session::{AxisInfo, DriverError, Session, SessionSettings, UnitInfo};

/// Attempts of a bench command (and of the initialisation) before it is given up.
pub(crate) const ATTEMPTS: u32 = 5;

/// How long the barrier is repeated after a failed command: a unit that
/// rebooted ignores input while it homes (the manual: 30 s or more).
pub const ANSWER_WAIT: Duration = Duration::from_secs(40);

/// How often `monitor` reads the positions.
pub(crate) const MONITOR_PERIOD: Duration = Duration::from_millis(200);

/// An angle the tool refuses before sending anything that moves the unit.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum BadMove {
    #[error("--{axis} {value} is not an angle in degrees; nothing sent")]
    NotAnAngle { axis: &'static str, value: f64 },
    #[error(
        "--{axis} {deg} deg ({position} pos) lies outside the unit's {min_deg:.2}..{max_deg:.2} deg ({min_pos}..{max_pos} pos); no motion sent"
    )]
    OutsideUnit {
        axis: &'static str,
        deg: f64,
        position: f64,
        min_deg: f64,
        max_deg: f64,
        min_pos: i32,
        max_pos: i32,
    },
}

/// A bench command that failed: every attempt's error, the last one's kind.
#[derive(Debug, thiserror::Error)]
#[error("`{what}` failed after {} attempt(s): {}", .history.len(), .history.join("; then "))]
pub struct Failed {
    pub(crate) what: String,
    /// What went wrong at each attempt (and in the recovery after it).
    pub(crate) history: Vec<String>,
    /// The last attempt's error (its kind: refusal, lost link...).
    pub(crate) last: DriverError,
}

/// Refuses angles that are not numbers, before the port is opened.
pub(crate) fn check_angles(pan_deg: f64, tilt_deg: f64) -> Result<(), BadMove> {
    for (axis, value) in [("pan", pan_deg), ("tilt", tilt_deg)] {
        if !value.is_finite() {
            return Err(BadMove::NotAnAngle { axis, value });
        }
    }
    Ok(())
}

/// Degrees to the unit's positions, refused when not a number or outside
/// the unit's limits (read from it).
pub(crate) fn move_positions(
    pan_deg: f64,
    tilt_deg: f64,
    info: &UnitInfo,
) -> Result<(i32, i32), BadMove> {
    check_angles(pan_deg, tilt_deg)?;
    let to_position = |axis: &'static str, deg: f64, unit: &AxisInfo| {
        let position = (deg * 3600.0 / unit.resolution_arcsec).round();
        let (min, max) = (f64::from(unit.min_pos), f64::from(unit.max_pos));
        if !(min..=max).contains(&position) {
            let deg_per_pos = unit.resolution_arcsec / 3600.0;
            return Err(BadMove::OutsideUnit {
                axis,
                deg,
                position,
                min_deg: min * deg_per_pos,
                max_deg: max * deg_per_pos,
                min_pos: unit.min_pos,
                max_pos: unit.max_pos,
            });
        }
        // Inside the unit's i32 limits: exact.
        Ok(position as i32)
    };
    Ok((
        to_position("pan", pan_deg, &info.pan)?,
        to_position("tilt", tilt_deg, &info.tilt)?,
    ))
}

/// A unit initialised for the bench tool: its soft limits are the unit's
/// own (the tool may go wherever the unit allows, nowhere else); it reads
/// the unit's speeds and acceleration, never sets them.
pub struct Bench<L: Link> {
    pub session: Session<L>,
    pub(crate) info: UnitInfo,
}

impl<L: Link> Bench<L> {
    /// Waits for the unit and initialises it, again after a glitch (up to
    /// [`ATTEMPTS`] times); retries are noted on `notes`. `template` gives
    /// what the unit does not say (the baud, the protocol to use).
    pub fn open(link: L, template: PtuConfig, notes: &mut dyn Write) -> Result<Bench<L>, Failed> {
        // Until the unit has said what it is, nothing may move: soft limits
        // 0..0 and the lowest speed pass any unit's check; the resolution
        // is taken from a first reading.
        let mut inside = PtuConfig {
            pan_min_pos: 0,
            pan_max_pos: 0,
            tilt_min_pos: 0,
            tilt_max_pos: 0,
            max_speed_pos_s: 1,
            ..template
        };
        let settings = SessionSettings {
            set_motion: false,
            ..SessionSettings::default()
        };
        let mut session = Session::new(link, inside.clone(), settings);
        let mut history = Vec::new();
        let info = loop {
            let error = match session.initialise() {
                Ok(info) => break info.clone(),
                // The resolution is the unit's: take it and start again
                // (not an attempt lost).
                Err(DriverError::ResolutionMismatch { unit, .. })
                    if inside.resolution_arcsec != unit =>
                {
                    inside.resolution_arcsec = unit;
                    session.set_soft_limits(inside.clone());
                    continue;
                }
                Err(e) => e,
            };
            history.push(error.to_string());
            // `NotReady`: the barrier was already repeated for the whole wait.
            let last = history.len() >= ATTEMPTS as usize
                || error.is_link_lost()
                || error.is_configuration()
                || matches!(error, DriverError::NotReady(_));
            if last {
                return Err(Failed {
                    what: "initialisation".to_string(),
                    history,
                    last: error,
                });
            }
            let _ = writeln!(
                notes,
                "initialisation: attempt {} failed ({error}); starting again",
                history.len()
            );
        };
        // The homing ran into every limit: not news.
        session.take_events();
        inside.pan_min_pos = info.pan.min_pos;
        inside.pan_max_pos = info.pan.max_pos;
        inside.tilt_min_pos = info.tilt.min_pos;
        inside.tilt_max_pos = info.tilt.max_pos;
        inside.max_speed_pos_s =
            u32::try_from(info.pan.upper_speed_pos_s.min(info.tilt.upper_speed_pos_s)).unwrap_or(1);
        session.set_soft_limits(inside);
        Ok(Bench { session, info })
    }

    /// Runs `command` with retries (see the module's comment). A refusal
    /// (the unit's `!`, or the driver's limits), a configuration error and a
    /// lost link are final.
    pub(crate) fn with_retries<T>(
        &mut self,
        what: &str,
        notes: &mut dyn Write,
        mut command: impl FnMut(&mut Session<L>) -> Result<T, DriverError>,
    ) -> Result<T, Failed> {
        let mut history = Vec::new();
        loop {
            let error = match command(&mut self.session) {
                Ok(value) => return Ok(value),
                Err(e) => e,
            };
            history.push(error.to_string());
            let last = history.len() >= ATTEMPTS as usize
                || error.is_refusal()
                || error.is_link_lost()
                || error.is_configuration();
            if last {
                return Err(Failed {
                    what: what.to_string(),
                    history,
                    last: error,
                });
            }
            let _ = writeln!(
                notes,
                "{what}: attempt {} failed ({error}); resynchronising",
                history.len()
            );
            if let Err(error) = self.recover(notes) {
                history.push(format!("recovering: {error}"));
                return Err(Failed {
                    what: what.to_string(),
                    history,
                    last: error,
                });
            }
        }
    }

    /// After a failed command: the barrier until the unit answers, and a
    /// new initialisation if it rebooted.
    fn recover(&mut self, notes: &mut dyn Write) -> Result<(), DriverError> {
        let start = self.session.link().now();
        self.session.wait_answering(ANSWER_WAIT)?;
        let waited = self.session.link().now().saturating_sub(start);
        if self.session.rebooted() {
            let _ = writeln!(
                notes,
                "the unit rebooted (its power-up banner went by; answering again after {:.1} s): initialising it again",
                waited.as_secs_f64()
            );
            self.session.initialise()?;
        }
        Ok(())
    }

    /// `info`: what the unit is, and its health (`O`).
    pub(crate) fn info(
        &mut self,
        out: &mut dyn Write,
        notes: &mut dyn Write,
    ) -> anyhow::Result<()> {
        let health = self.with_retries("O", notes, |s| {
            s.execute(Command::Unit(UnitCommand::Health))
        })?;
        let info = &self.info;
        writeln!(out, "version: {}", info.version)?;
        writeln!(out, "protocol: {:?}", self.session.protocol())?;
        for (name, axis) in [("pan", &info.pan), ("tilt", &info.tilt)] {
            let deg = axis.resolution_arcsec / 3600.0;
            writeln!(
                out,
                "{name}: resolution {} arcsec/pos ({deg:.5} deg), limits {}..{} pos ({:.2}..{:.2} deg), \
                 speed {}..{} pos/s (base {}), acceleration {} pos/s^2",
                axis.resolution_arcsec,
                axis.min_pos,
                axis.max_pos,
                f64::from(axis.min_pos) * deg,
                f64::from(axis.max_pos) * deg,
                axis.lower_speed_pos_s,
                axis.upper_speed_pos_s,
                axis.base_speed_pos_s,
                axis.accel_pos_s2,
            )?;
        }
        writeln!(out, "health: {health}")?;
        Ok(())
    }

    /// `move`: both targets, then `A` (the end of the motion), then the
    /// positions read back. Both angles are checked before anything is sent.
    pub fn move_to(
        &mut self,
        pan_deg: f64,
        tilt_deg: f64,
        out: &mut dyn Write,
        notes: &mut dyn Write,
    ) -> anyhow::Result<(i32, i32)> {
        let (pan, tilt) = move_positions(pan_deg, tilt_deg, &self.info)?;
        self.with_retries("move", notes, |s| {
            s.move_to(Axis::Pan, pan)?;
            s.move_to(Axis::Tilt, tilt)?;
            s.execute(Command::Unit(UnitCommand::Await))
        })?;
        let read = self.with_retries("PP, TP", notes, |s| {
            Ok((
                s.query(Axis::Pan, AxisItem::Position)?,
                s.query(Axis::Tilt, AxisItem::Position)?,
            ))
        })?;
        writeln!(out, "pan {} pos, tilt {} pos", read.0, read.1)?;
        Ok(read)
    }

    /// `halt`.
    pub(crate) fn halt(&mut self, notes: &mut dyn Write) -> Result<(), Failed> {
        self.with_retries("H", notes, |s| s.halt())
    }

    /// `reset`: homing, the reply when it is done.
    pub(crate) fn reset(&mut self, notes: &mut dyn Write) -> Result<(), Failed> {
        self.with_retries("R", notes, |s| {
            s.execute(Command::Unit(UnitCommand::Reset)).map(|_| ())
        })
    }

    /// `monitor`: positions and limit events every [`MONITOR_PERIOD`], each
    /// line stamped with the seconds since the start, for `duration` (or
    /// until the process is stopped). A glitch, a silent unit or a power
    /// cycle is a line too, and the monitor carries on: one barrier after a
    /// failed reading, a new initialisation after a reboot.
    pub fn monitor(
        &mut self,
        duration: Option<Duration>,
        out: &mut dyn Write,
    ) -> anyhow::Result<()> {
        let start = self.session.link().now();
        let stamp = |now: Duration| now.saturating_sub(start).as_secs_f64();
        let mut initialise = false;
        loop {
            let now = self.session.link().now();
            if duration.is_some_and(|d| now.saturating_sub(start) >= d) {
                return Ok(());
            }
            if self.session.rebooted() || initialise {
                writeln!(
                    out,
                    "{:9.3} s  the unit rebooted: waiting for it, initialising it again",
                    stamp(now)
                )?;
                match self.session.initialise() {
                    Ok(_) => {
                        initialise = false;
                        self.session.take_events();
                        writeln!(
                            out,
                            "{:9.3} s  initialised again",
                            stamp(self.session.link().now())
                        )?;
                    }
                    Err(e) => {
                        initialise = true;
                        writeln!(
                            out,
                            "{:9.3} s  initialisation failed: {e}",
                            stamp(self.session.link().now())
                        )?;
                    }
                }
                continue;
            }
            let read = (|| {
                Ok::<_, DriverError>((
                    self.session.query(Axis::Pan, AxisItem::Position)?,
                    self.session.query(Axis::Tilt, AxisItem::Position)?,
                ))
            })();
            let t = stamp(self.session.link().now());
            let events = self.session.take_events();
            let events = if events.is_empty() {
                String::new()
            } else {
                format!("  limit hit: {events:?}")
            };
            match read {
                Ok((pan, tilt)) => writeln!(out, "{t:9.3} s  pan {pan:6} tilt {tilt:6}{events}")?,
                Err(e) => {
                    writeln!(out, "{t:9.3} s  no reading: {e}{events}")?;
                    if !self.session.rebooted() {
                        if let Err(e) = self.session.resync() {
                            let t = stamp(self.session.link().now());
                            writeln!(out, "{t:9.3} s  the unit does not answer: {e}")?;
                        }
                    }
                }
            }
            out.flush()?;
            self.session.link_mut().pause(MONITOR_PERIOD);
        }
    }
}

/// The unit's keys of `[side.NAME.ptu]` as read from it.
pub(crate) fn unit_toml(info: &UnitInfo, baud: u32) -> String {
    let (pan, tilt) = (&info.pan, &info.tilt);
    let mut text = format!(
        "# Read from the unit ({}). Paste under [side.NAME.ptu].\n",
        info.version
    );
    text.push_str(&format!("baud = {baud}\n"));
    text.push_str(&format!("resolution_arcsec = {}\n", pan.resolution_arcsec));
    if (tilt.resolution_arcsec - pan.resolution_arcsec).abs() > 1e-9 {
        text.push_str(&format!(
            "# The tilt axis reports another resolution: {} arcsec/pos (another step mode)\n",
            tilt.resolution_arcsec
        ));
    }
    for (key, value) in [
        ("pan_min_pos", pan.min_pos),
        ("pan_max_pos", pan.max_pos),
        ("tilt_min_pos", tilt.min_pos),
        ("tilt_max_pos", tilt.max_pos),
        (
            "max_speed_pos_s",
            pan.upper_speed_pos_s.min(tilt.upper_speed_pos_s),
        ),
        (
            "min_speed_pos_s",
            pan.lower_speed_pos_s.max(tilt.lower_speed_pos_s),
        ),
        ("base_speed_pos_s", pan.base_speed_pos_s),
        ("accel_pos_s2", pan.accel_pos_s2.min(tilt.accel_pos_s2)),
    ] {
        text.push_str(&format!("{key} = {value}\n"));
    }
    for (what, p, t) in [
        ("upper speed", pan.upper_speed_pos_s, tilt.upper_speed_pos_s),
        ("lower speed", pan.lower_speed_pos_s, tilt.lower_speed_pos_s),
        ("base speed", pan.base_speed_pos_s, tilt.base_speed_pos_s),
        ("acceleration", pan.accel_pos_s2, tilt.accel_pos_s2),
    ] {
        if p != t {
            text.push_str(&format!(
                "# The axes differ in {what}: pan {p}, tilt {t} (one key serves both; the driver sets both to it)\n"
            ));
        }
    }
    text
}

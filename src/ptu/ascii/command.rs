//! PTU-D46 ASCII commands and their encoding.
//!
//! A command is a few letters, an optional signed decimal argument, and a
//! delimiter: the unit accepts a space or a CR. We send a space, which also
//! terminates a half-parsed command left by someone else (ptu-d46.md).
//! Units: positions (steps of the unit's resolution) and positions per second.

use std::fmt;

use crate::messages::Axis;

/// A query or setting of one axis, by its second letter(s) after `P`/`T`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum AxisItem {
    /// `PP`: absolute position (set: target; query: current position).
    Position,
    /// `PO`: offset from the current position (query: desired position).
    Offset,
    /// `PS`: desired speed (signed in pure velocity mode).
    Speed,
    /// `PD`: current speed (query only).
    CurrentSpeed,
    /// `PA`: acceleration, positions/s^2.
    Acceleration,
    /// `PB`: base (start) speed.
    BaseSpeed,
    /// `PU`: upper speed bound.
    UpperSpeed,
    /// `PL`: lower speed bound.
    LowerSpeed,
    /// `PN`: minimum position (query only).
    MinPosition,
    /// `PX`: maximum position (query only).
    MaxPosition,
    /// `PR`: resolution, arc-seconds per position (query only).
    Resolution,
}

impl AxisItem {
    pub const ALL: [AxisItem; 11] = [
        AxisItem::Position,
        AxisItem::Offset,
        AxisItem::Speed,
        AxisItem::CurrentSpeed,
        AxisItem::Acceleration,
        AxisItem::BaseSpeed,
        AxisItem::UpperSpeed,
        AxisItem::LowerSpeed,
        AxisItem::MinPosition,
        AxisItem::MaxPosition,
        AxisItem::Resolution,
    ];

    pub(crate) fn letter(self) -> char {
        match self {
            AxisItem::Position => 'P',
            AxisItem::Offset => 'O',
            AxisItem::Speed => 'S',
            AxisItem::CurrentSpeed => 'D',
            AxisItem::Acceleration => 'A',
            AxisItem::BaseSpeed => 'B',
            AxisItem::UpperSpeed => 'U',
            AxisItem::LowerSpeed => 'L',
            AxisItem::MinPosition => 'N',
            AxisItem::MaxPosition => 'X',
            AxisItem::Resolution => 'R',
        }
    }

    pub(crate) fn from_letter(letter: char) -> Option<AxisItem> {
        AxisItem::ALL
            .into_iter()
            .find(|item| item.letter() == letter.to_ascii_uppercase())
    }

    /// Whether the unit accepts a value for this item.
    pub(crate) fn settable(self) -> bool {
        !matches!(
            self,
            AxisItem::CurrentSpeed
                | AxisItem::MinPosition
                | AxisItem::MaxPosition
                | AxisItem::Resolution
        )
    }
}

/// Unit-wide modes and actions.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum UnitCommand {
    EchoDisable,
    EchoEnable,
    EchoQuery,
    FeedbackTerse,
    FeedbackVerbose,
    FeedbackQuery,
    /// `CI`: independent control (unsigned speed, position targets).
    ControlIndependent,
    /// `CV`: pure velocity control (signed speed drives the axis).
    ControlVelocity,
    ControlQuery,
    /// `I`: execute commands immediately.
    Immediate,
    /// `S`: hold position commands until `A`.
    Slaved,
    /// `A`: await the completion of the motion (the reply comes after it).
    Await,
    LimitsEnable,
    LimitsDisable,
    LimitsQuery,
    /// `H`: halt both axes.
    Halt,
    HaltPan,
    HaltTilt,
    /// `R`: reset and recalibrate; the reply comes after the homing.
    Reset,
    /// `V`: firmware version.
    Version,
    /// `O`: supply voltage and temperature.
    Health,
    /// `DS`: save the current settings as power-up defaults (EEPROM: limited
    /// write life, never in a loop).
    SaveDefaults,
    /// `DR`: restore the saved defaults.
    RestoreDefaults,
    /// `DF`: restore the factory defaults.
    FactoryDefaults,
}

impl UnitCommand {
    pub const ALL: [UnitCommand; 24] = [
        UnitCommand::EchoDisable,
        UnitCommand::EchoEnable,
        UnitCommand::EchoQuery,
        UnitCommand::FeedbackTerse,
        UnitCommand::FeedbackVerbose,
        UnitCommand::FeedbackQuery,
        UnitCommand::ControlIndependent,
        UnitCommand::ControlVelocity,
        UnitCommand::ControlQuery,
        UnitCommand::Immediate,
        UnitCommand::Slaved,
        UnitCommand::Await,
        UnitCommand::LimitsEnable,
        UnitCommand::LimitsDisable,
        UnitCommand::LimitsQuery,
        UnitCommand::Halt,
        UnitCommand::HaltPan,
        UnitCommand::HaltTilt,
        UnitCommand::Reset,
        UnitCommand::Version,
        UnitCommand::Health,
        UnitCommand::SaveDefaults,
        UnitCommand::RestoreDefaults,
        UnitCommand::FactoryDefaults,
    ];

    pub(crate) fn text(self) -> &'static str {
        match self {
            UnitCommand::EchoDisable => "ED",
            UnitCommand::EchoEnable => "EE",
            UnitCommand::EchoQuery => "E",
            UnitCommand::FeedbackTerse => "FT",
            UnitCommand::FeedbackVerbose => "FV",
            UnitCommand::FeedbackQuery => "F",
            UnitCommand::ControlIndependent => "CI",
            UnitCommand::ControlVelocity => "CV",
            UnitCommand::ControlQuery => "C",
            UnitCommand::Immediate => "I",
            UnitCommand::Slaved => "S",
            UnitCommand::Await => "A",
            UnitCommand::LimitsEnable => "LE",
            UnitCommand::LimitsDisable => "LD",
            UnitCommand::LimitsQuery => "L",
            UnitCommand::Halt => "H",
            UnitCommand::HaltPan => "HP",
            UnitCommand::HaltTilt => "HT",
            UnitCommand::Reset => "R",
            UnitCommand::Version => "V",
            UnitCommand::Health => "O",
            UnitCommand::SaveDefaults => "DS",
            UnitCommand::RestoreDefaults => "DR",
            UnitCommand::FactoryDefaults => "DF",
        }
    }

    pub(crate) fn from_text(text: &str) -> Option<UnitCommand> {
        UnitCommand::ALL
            .into_iter()
            .find(|c| c.text().eq_ignore_ascii_case(text))
    }
}

/// Step modes (`W<P/T><F/H/Q/E/A>`); the resolution depends on it.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum StepMode {
    Full,
    Half,
    Quarter,
    Eighth,
    /// Newer firmware: chosen by the unit.
    Auto,
}

impl StepMode {
    pub(crate) const ALL: [StepMode; 5] = [
        StepMode::Full,
        StepMode::Half,
        StepMode::Quarter,
        StepMode::Eighth,
        StepMode::Auto,
    ];

    pub(crate) fn letter(self) -> char {
        match self {
            StepMode::Full => 'F',
            StepMode::Half => 'H',
            StepMode::Quarter => 'Q',
            StepMode::Eighth => 'E',
            StepMode::Auto => 'A',
        }
    }

    /// Resolution relative to half-step mode (the seed's unit's mode).
    pub(crate) fn relative_to_half(self) -> f64 {
        match self {
            StepMode::Full => 2.0,
            StepMode::Half | StepMode::Auto => 1.0,
            StepMode::Quarter => 0.5,
            StepMode::Eighth => 0.25,
        }
    }
}

/// One ASCII command.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Command {
    Unit(UnitCommand),
    /// `PP`, `TS`, ...: read an axis item.
    Query(Axis, AxisItem),
    /// `PP1234`, `TS-500`, ...: set an axis item.
    Set(Axis, AxisItem, i32),
    /// `WPH`, `WTE`, ...: the step mode of an axis.
    StepMode(Axis, StepMode),
    /// `@(38400,0,F)`: baud rate, inter-byte delay in ms, keep at power-up.
    Baud {
        rate: u32,
        delay_ms: u32,
        persist: bool,
    },
}

fn axis_letter(axis: Axis) -> char {
    match axis {
        Axis::Pan => 'P',
        Axis::Tilt => 'T',
    }
}

impl fmt::Display for Command {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match *self {
            Command::Unit(c) => f.write_str(c.text()),
            Command::Query(axis, item) => write!(f, "{}{}", axis_letter(axis), item.letter()),
            Command::Set(axis, item, value) => {
                write!(f, "{}{}{}", axis_letter(axis), item.letter(), value)
            }
            Command::StepMode(axis, mode) => write!(f, "W{}{}", axis_letter(axis), mode.letter()),
            Command::Baud {
                rate,
                delay_ms,
                persist,
            } => write!(
                f,
                "@({rate},{delay_ms},{})",
                if persist { 'T' } else { 'F' }
            ),
        }
    }
}

impl Command {
    /// The bytes on the wire, delimiter included.
    pub(crate) fn encode(&self) -> Vec<u8> {
        let mut bytes = self.to_string().into_bytes();
        bytes.push(b' ');
        bytes
    }

    /// Parses one command as the unit does (case-insensitive, no delimiter);
    /// `None` for anything it would call an illegal command.
    pub fn parse(text: &str) -> Option<Command> {
        let upper = text.trim().to_ascii_uppercase();
        if let Some(unit) = UnitCommand::from_text(&upper) {
            return Some(Command::Unit(unit));
        }
        if let Some(baud) = upper.strip_prefix("@(").and_then(|r| r.strip_suffix(')')) {
            let mut fields = baud.split(',');
            let rate = fields.next()?.trim().parse().ok()?;
            let delay_ms = fields.next()?.trim().parse().ok()?;
            let persist = match fields.next()?.trim() {
                "T" => true,
                "F" => false,
                _ => return None,
            };
            return fields.next().is_none().then_some(Command::Baud {
                rate,
                delay_ms,
                persist,
            });
        }
        if let Some(step) = upper.strip_prefix('W') {
            let mut chars = step.chars();
            let axis = match chars.next()? {
                'P' => Axis::Pan,
                'T' => Axis::Tilt,
                _ => return None,
            };
            let letter = chars.next()?;
            let mode = StepMode::ALL.into_iter().find(|m| m.letter() == letter)?;
            return chars
                .as_str()
                .is_empty()
                .then_some(Command::StepMode(axis, mode));
        }
        let mut chars = upper.chars();
        let axis = match chars.next()? {
            'P' => Axis::Pan,
            'T' => Axis::Tilt,
            _ => return None,
        };
        let item = AxisItem::from_letter(chars.next()?)?;
        let rest = chars.as_str();
        if rest.is_empty() {
            return Some(Command::Query(axis, item));
        }
        let value: i32 = rest.parse().ok()?;
        item.settable().then_some(Command::Set(axis, item, value))
    }

    /// Whether the reply carries a value (`* <value>`); the others answer a
    /// bare `*`. A reply of the wrong kind is a stale reply.
    pub(crate) fn expects_value(&self) -> bool {
        match self {
            Command::Query(..) => true,
            Command::Unit(unit) => matches!(
                unit,
                UnitCommand::EchoQuery
                    | UnitCommand::FeedbackQuery
                    | UnitCommand::ControlQuery
                    | UnitCommand::LimitsQuery
                    | UnitCommand::Version
                    | UnitCommand::Health
            ),
            Command::Set(..) | Command::StepMode(..) | Command::Baud { .. } => false,
        }
    }

    /// Commands whose reply comes only after the motion or homing ends.
    pub(crate) fn is_long(&self) -> bool {
        matches!(self, Command::Unit(UnitCommand::Reset | UnitCommand::Await))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    #[test]
    fn encodes_as_the_manual_writes_them() {
        assert_eq!(
            Command::Set(Axis::Pan, AxisItem::Position, -1234).encode(),
            b"PP-1234 "
        );
        assert_eq!(
            Command::Query(Axis::Tilt, AxisItem::Resolution).encode(),
            b"TR "
        );
        assert_eq!(Command::Unit(UnitCommand::Halt).encode(), b"H ");
        assert_eq!(Command::Unit(UnitCommand::FeedbackTerse).encode(), b"FT ");
    }

    #[test]
    fn parses_case_insensitively_and_refuses_the_rest() {
        assert_eq!(
            Command::parse("pp500"),
            Some(Command::Set(Axis::Pan, AxisItem::Position, 500))
        );
        assert_eq!(
            Command::parse("ts"),
            Some(Command::Query(Axis::Tilt, AxisItem::Speed))
        );
        assert_eq!(
            Command::parse("le"),
            Some(Command::Unit(UnitCommand::LimitsEnable))
        );
        assert_eq!(Command::parse("PR100"), None, "resolution is read-only");
        assert_eq!(Command::parse("PPx"), None);
        assert_eq!(Command::parse("Q"), None);
        assert_eq!(
            Command::parse("wte"),
            Some(Command::StepMode(Axis::Tilt, StepMode::Eighth))
        );
        assert_eq!(
            Command::parse("@(38400,0,F)"),
            Some(Command::Baud {
                rate: 38400,
                delay_ms: 0,
                persist: false
            })
        );
    }

    fn any_command() -> impl Strategy<Value = Command> {
        let axis = prop_oneof![Just(Axis::Pan), Just(Axis::Tilt)];
        let item = (0..AxisItem::ALL.len()).prop_map(|i| AxisItem::ALL[i]);
        let mode = (0..StepMode::ALL.len()).prop_map(|i| StepMode::ALL[i]);
        prop_oneof![
            (0..UnitCommand::ALL.len()).prop_map(|i| Command::Unit(UnitCommand::ALL[i])),
            (axis.clone(), mode).prop_map(|(a, m)| Command::StepMode(a, m)),
            (any::<u32>(), any::<u32>(), any::<bool>()).prop_map(|(rate, delay_ms, persist)| {
                Command::Baud {
                    rate,
                    delay_ms,
                    persist,
                }
            }),
            (axis.clone(), item.clone()).prop_map(|(a, i)| Command::Query(a, i)),
            (axis, item, any::<i32>())
                .prop_filter("settable", |(_, i, _)| i.settable())
                .prop_map(|(a, i, v)| Command::Set(a, i, v)),
        ]
    }

    proptest! {
        #[test]
        fn encode_parse_round_trip(command in any_command()) {
            let bytes = command.encode();
            let text = std::str::from_utf8(&bytes).unwrap();
            prop_assert_eq!(Command::parse(text), Some(command));
        }
    }
}

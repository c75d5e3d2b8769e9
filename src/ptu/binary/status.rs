//! Status bytes and asynchronous event bytes of the binary protocol.

use crate::messages::Axis;

/// The status byte that answers a set, mode, halt or await command.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum Status {
    #[error("ok")]
    Ok,
    #[error("illegal command")]
    IllegalCommand,
    #[error("bad position")]
    BadPosition,
    #[error("bad speed")]
    BadSpeed,
    #[error("acceleration table exceeded")]
    AccelTableExceeded,
    #[error("EEPROM fault")]
    EepromFault,
    #[error("saved defaults corrupted")]
    DefaultsCorrupted,
    #[error("limit hit")]
    LimitHit,
    #[error("cable disconnected")]
    CableDisconnected,
    #[error("bad unit id")]
    BadUnitId,
    #[error("bad power mode")]
    BadPowerMode,
    #[error("reset failed")]
    ResetFailed,
    #[error("illegal parameters")]
    IllegalParameters,
    #[error("not supported by this firmware")]
    NotSupported,
    #[error("checksum error")]
    ChecksumError,
    #[error("unknown status {0}")]
    Other(u8),
}

impl Status {
    pub(crate) fn from_byte(byte: u8) -> Status {
        match byte {
            0 => Status::Ok,
            2 => Status::IllegalCommand,
            3 => Status::BadPosition,
            4 => Status::BadSpeed,
            5 => Status::AccelTableExceeded,
            6 => Status::EepromFault,
            7 => Status::DefaultsCorrupted,
            8 => Status::LimitHit,
            9 => Status::CableDisconnected,
            10 => Status::BadUnitId,
            11 => Status::BadPowerMode,
            12 => Status::ResetFailed,
            13 => Status::IllegalParameters,
            17 => Status::NotSupported,
            20 => Status::ChecksumError,
            other => Status::Other(other),
        }
    }

    pub(crate) fn byte(self) -> u8 {
        match self {
            Status::Ok => 0,
            Status::IllegalCommand => 2,
            Status::BadPosition => 3,
            Status::BadSpeed => 4,
            Status::AccelTableExceeded => 5,
            Status::EepromFault => 6,
            Status::DefaultsCorrupted => 7,
            Status::LimitHit => 8,
            Status::CableDisconnected => 9,
            Status::BadUnitId => 10,
            Status::BadPowerMode => 11,
            Status::ResetFailed => 12,
            Status::IllegalParameters => 13,
            Status::NotSupported => 17,
            Status::ChecksumError => 20,
            Status::Other(b) => b,
        }
    }
}

/// An asynchronous event byte (220-239).
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub(crate) enum Event {
    /// 220 / 221: a limit hit on the axis.
    Limit(Axis),
    /// 222.
    CableDisconnected,
    /// 223-226: trigger inputs 1-4.
    Trigger(u8),
    /// 227-239: not described in the note.
    Other(u8),
}

/// Bytes 220-239 are events wherever they come.
pub(crate) const EVENT_BYTES: std::ops::RangeInclusive<u8> = 220..=239;

pub(crate) fn is_event(byte: u8) -> bool {
    EVENT_BYTES.contains(&byte)
}

impl Event {
    /// The event a byte stands for, if it is one.
    pub(crate) fn from_byte(byte: u8) -> Option<Event> {
        Some(match byte {
            220 => Event::Limit(Axis::Pan),
            221 => Event::Limit(Axis::Tilt),
            222 => Event::CableDisconnected,
            223..=226 => Event::Trigger(byte - 222),
            227..=239 => Event::Other(byte),
            _ => return None,
        })
    }

    #[cfg(test)]
    pub(crate) fn byte(self) -> u8 {
        match self {
            Event::Limit(Axis::Pan) => 220,
            Event::Limit(Axis::Tilt) => 221,
            Event::CableDisconnected => 222,
            Event::Trigger(n) => 222 + n,
            Event::Other(b) => b,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn status_and_event_bytes_round_trip() {
        for byte in 0..=255u8 {
            assert_eq!(Status::from_byte(byte).byte(), byte);
            match Event::from_byte(byte) {
                Some(event) => {
                    assert!(is_event(byte));
                    assert_eq!(event.byte(), byte);
                }
                None => assert!(!is_event(byte)),
            }
        }
        assert_eq!(Event::from_byte(221), Some(Event::Limit(Axis::Tilt)));
        assert_eq!(Event::from_byte(226), Some(Event::Trigger(4)));
        assert_eq!(Status::from_byte(20), Status::ChecksumError);
    }
}

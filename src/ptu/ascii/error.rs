//! The unit's `!` messages as typed errors (PTU-D46 manual, ptu-d46.md).

use crate::messages::Axis;

#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum UnitError {
    #[error("Maximum allowable {} position is {limit}", axis_word(*.axis))]
    PositionAboveMax { axis: Axis, limit: i32 },
    #[error("Minimum allowable {} position is {limit}", axis_word(*.axis))]
    PositionBelowMin { axis: Axis, limit: i32 },
    #[error("{} speed cannot exceed {limit} positions/sec", axis_word(*.axis))]
    SpeedAboveMax { axis: Axis, limit: i32 },
    #[error("Motor speed cannot be less than {limit} pos/sec")]
    SpeedBelowMin { limit: i32 },
    #[error("Illegal command")]
    IllegalCommand,
    /// Any other message, kept whole.
    #[error("{0}")]
    Other(String),
}

pub(crate) fn axis_word(axis: Axis) -> &'static str {
    match axis {
        Axis::Pan => "Pan",
        Axis::Tilt => "Tilt",
    }
}

fn last_integer(message: &str) -> Option<i32> {
    message
        .split(|c: char| !(c.is_ascii_digit() || c == '-'))
        .filter(|w| !w.is_empty() && *w != "-")
        .filter_map(|w| w.parse().ok())
        .next_back()
}

fn axis_in(message: &str) -> Option<Axis> {
    let lower = message.to_ascii_lowercase();
    if lower.contains("pan") {
        Some(Axis::Pan)
    } else if lower.contains("tilt") {
        Some(Axis::Tilt)
    } else {
        None
    }
}

impl UnitError {
    /// Reads a message (the text after `!`).
    pub(crate) fn from_message(message: &str) -> UnitError {
        let lower = message.to_ascii_lowercase();
        let limit = last_integer(message);
        let axis = axis_in(message);
        match (limit, axis) {
            (Some(limit), Some(axis)) if lower.contains("maximum allowable") => {
                UnitError::PositionAboveMax { axis, limit }
            }
            (Some(limit), Some(axis)) if lower.contains("minimum allowable") => {
                UnitError::PositionBelowMin { axis, limit }
            }
            (Some(limit), Some(axis)) if lower.contains("cannot exceed") => {
                UnitError::SpeedAboveMax { axis, limit }
            }
            (Some(limit), _) if lower.contains("cannot be less than") => {
                UnitError::SpeedBelowMin { limit }
            }
            _ if lower.contains("illegal") => UnitError::IllegalCommand,
            _ => UnitError::Other(message.to_string()),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_manuals_messages_round_trip() {
        for error in [
            UnitError::PositionAboveMax {
                axis: Axis::Pan,
                limit: 3090,
            },
            UnitError::PositionBelowMin {
                axis: Axis::Tilt,
                limit: -907,
            },
            UnitError::SpeedAboveMax {
                axis: Axis::Pan,
                limit: 2902,
            },
            UnitError::SpeedBelowMin { limit: 31 },
            UnitError::IllegalCommand,
        ] {
            assert_eq!(UnitError::from_message(&error.to_string()), error);
        }
        assert_eq!(
            UnitError::from_message("Something new"),
            UnitError::Other("Something new".into())
        );
    }
}

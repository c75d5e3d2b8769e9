//! Binary commands: opcodes and big-endian arguments (ptu-d46.md).
//!
//! Positions and speeds are 16-bit (signed positions; speeds signed in pure
//! velocity mode). Only the commands the driver uses are here; each one's
//! opcode, arguments and reply are tested against the note's numbers.

use crate::messages::Axis;

/// Opcodes (decimal, as in the note).
pub(crate) mod opcode {
    pub(crate) const PAN_POSITION: u8 = 129;
    pub(crate) const TILT_POSITION: u8 = 130;
    pub(crate) const PAN_SPEED: u8 = 135;
    pub(crate) const TILT_SPEED: u8 = 136;
    pub(crate) const QUERY_PAN_POSITION: u8 = 145;
    pub(crate) const QUERY_TILT_POSITION: u8 = 146;
    pub(crate) const HALT: u8 = 168;
    pub(crate) const VERSION: u8 = 196;
    pub(crate) const INDEPENDENT: u8 = 204;
    pub(crate) const PURE_VELOCITY: u8 = 205;
    pub(crate) const POSITIONS_AND_SPEEDS: u8 = 222;
    pub(crate) const QUERY_POSITIONS_AND_SPEEDS: u8 = 223;
    pub(crate) const SPEEDS_WITH_CHECKSUM: u8 = 234;
}

/// A binary command.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum BinaryCommand {
    /// 129 / 130: absolute position target.
    Position(Axis, i16),
    /// 135 / 136: absolute desired speed (signed in `CV`).
    Speed(Axis, i16),
    /// 145 / 146: current position; answers the raw 16-bit value.
    QueryPosition(Axis),
    /// 168: halt both axes.
    Halt,
    /// 196: firmware version; answers an ASCII line.
    Version,
    /// 204 / 205: independent / pure velocity control.
    Independent,
    PureVelocity,
    /// 222: pan and tilt positions, pan and tilt speeds in one command.
    PositionsAndSpeeds {
        pan_pos: i16,
        tilt_pos: i16,
        pan_speed: i16,
        tilt_speed: i16,
    },
    /// 223: answers pan and tilt positions, then pan and tilt current speeds.
    QueryPositionsAndSpeeds,
    /// 234: both signed speeds and a checksum byte, in `CV`.
    Speeds {
        pan: i16,
        tilt: i16,
    },
}

/// What a command answers.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum ReplyKind {
    /// One status byte.
    Status,
    /// This many raw 16-bit values, no status byte.
    Values(usize),
    /// An ASCII line up to `\n`.
    Line,
}

/// The checksum of 234: the 8-bit sum of the four argument bytes (the
/// vendor's comment calls it XOR; the code sums).
pub(crate) fn checksum(args: &[u8]) -> u8 {
    args.iter().fold(0u8, |sum, b| sum.wrapping_add(*b))
}

/// Argument bytes after `opcode`, if the opcode is one of ours.
pub fn argument_len(opcode: u8) -> Option<usize> {
    use opcode::*;
    Some(match opcode {
        PAN_POSITION | TILT_POSITION | PAN_SPEED | TILT_SPEED => 2,
        QUERY_PAN_POSITION
        | QUERY_TILT_POSITION
        | HALT
        | VERSION
        | INDEPENDENT
        | PURE_VELOCITY
        | QUERY_POSITIONS_AND_SPEEDS => 0,
        POSITIONS_AND_SPEEDS => 8,
        SPEEDS_WITH_CHECKSUM => 5,
        _ => return None,
    })
}

fn be(value: i16) -> [u8; 2] {
    value.to_be_bytes()
}

fn axis_opcode(axis: Axis, pan: u8, tilt: u8) -> u8 {
    match axis {
        Axis::Pan => pan,
        Axis::Tilt => tilt,
    }
}

/// Why argument bytes do not make a command.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum DecodeError {
    #[error("unknown opcode {0}")]
    UnknownOpcode(u8),
    #[error("opcode {opcode} takes {expected} argument bytes, got {got}")]
    Length {
        opcode: u8,
        expected: usize,
        got: usize,
    },
    #[error("checksum {got} where the arguments sum to {expected}")]
    Checksum { got: u8, expected: u8 },
}

impl BinaryCommand {
    pub(crate) fn opcode(&self) -> u8 {
        use opcode::*;
        match *self {
            BinaryCommand::Position(axis, _) => axis_opcode(axis, PAN_POSITION, TILT_POSITION),
            BinaryCommand::Speed(axis, _) => axis_opcode(axis, PAN_SPEED, TILT_SPEED),
            BinaryCommand::QueryPosition(axis) => {
                axis_opcode(axis, QUERY_PAN_POSITION, QUERY_TILT_POSITION)
            }
            BinaryCommand::Halt => HALT,
            BinaryCommand::Version => VERSION,
            BinaryCommand::Independent => INDEPENDENT,
            BinaryCommand::PureVelocity => PURE_VELOCITY,
            BinaryCommand::PositionsAndSpeeds { .. } => POSITIONS_AND_SPEEDS,
            BinaryCommand::QueryPositionsAndSpeeds => QUERY_POSITIONS_AND_SPEEDS,
            BinaryCommand::Speeds { .. } => SPEEDS_WITH_CHECKSUM,
        }
    }

    /// The bytes on the wire.
    pub fn encode(&self) -> Vec<u8> {
        let mut bytes = vec![self.opcode()];
        match *self {
            BinaryCommand::Position(_, v) | BinaryCommand::Speed(_, v) => {
                bytes.extend(be(v));
            }
            BinaryCommand::PositionsAndSpeeds {
                pan_pos,
                tilt_pos,
                pan_speed,
                tilt_speed,
            } => {
                for v in [pan_pos, tilt_pos, pan_speed, tilt_speed] {
                    bytes.extend(be(v));
                }
            }
            BinaryCommand::Speeds { pan, tilt } => {
                let mut args = [0u8; 4];
                args[..2].copy_from_slice(&be(pan));
                args[2..].copy_from_slice(&be(tilt));
                bytes.extend(args);
                bytes.push(checksum(&args));
            }
            _ => {}
        }
        bytes
    }

    /// The command an opcode and its arguments make (the emulator's side).
    pub fn decode(opcode: u8, args: &[u8]) -> Result<BinaryCommand, DecodeError> {
        use opcode::*;
        let expected = argument_len(opcode).ok_or(DecodeError::UnknownOpcode(opcode))?;
        if args.len() != expected {
            return Err(DecodeError::Length {
                opcode,
                expected,
                got: args.len(),
            });
        }
        let word = |i: usize| i16::from_be_bytes([args[2 * i], args[2 * i + 1]]);
        Ok(match opcode {
            PAN_POSITION => BinaryCommand::Position(Axis::Pan, word(0)),
            TILT_POSITION => BinaryCommand::Position(Axis::Tilt, word(0)),
            PAN_SPEED => BinaryCommand::Speed(Axis::Pan, word(0)),
            TILT_SPEED => BinaryCommand::Speed(Axis::Tilt, word(0)),
            QUERY_PAN_POSITION => BinaryCommand::QueryPosition(Axis::Pan),
            QUERY_TILT_POSITION => BinaryCommand::QueryPosition(Axis::Tilt),
            HALT => BinaryCommand::Halt,
            VERSION => BinaryCommand::Version,
            INDEPENDENT => BinaryCommand::Independent,
            PURE_VELOCITY => BinaryCommand::PureVelocity,
            POSITIONS_AND_SPEEDS => BinaryCommand::PositionsAndSpeeds {
                pan_pos: word(0),
                tilt_pos: word(1),
                pan_speed: word(2),
                tilt_speed: word(3),
            },
            QUERY_POSITIONS_AND_SPEEDS => BinaryCommand::QueryPositionsAndSpeeds,
            SPEEDS_WITH_CHECKSUM => {
                let expected = checksum(&args[..4]);
                if args[4] != expected {
                    return Err(DecodeError::Checksum {
                        got: args[4],
                        expected,
                    });
                }
                BinaryCommand::Speeds {
                    pan: word(0),
                    tilt: word(1),
                }
            }
            other => return Err(DecodeError::UnknownOpcode(other)),
        })
    }

    pub(crate) fn reply_kind(&self) -> ReplyKind {
        match self {
            BinaryCommand::QueryPosition(_) => ReplyKind::Values(1),
            BinaryCommand::QueryPositionsAndSpeeds => ReplyKind::Values(4),
            BinaryCommand::Version => ReplyKind::Line,
            _ => ReplyKind::Status,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    #[test]
    fn every_opcode_has_the_notes_number_and_big_endian_arguments() {
        use BinaryCommand as B;
        let cases: Vec<(BinaryCommand, Vec<u8>, ReplyKind)> = vec![
            (
                B::Position(Axis::Pan, -3090),
                vec![129, 0xF3, 0xEE],
                ReplyKind::Status,
            ),
            (
                B::Position(Axis::Tilt, 604),
                vec![130, 0x02, 0x5C],
                ReplyKind::Status,
            ),
            (
                B::Speed(Axis::Pan, 2902),
                vec![135, 0x0B, 0x56],
                ReplyKind::Status,
            ),
            (
                B::Speed(Axis::Tilt, -1),
                vec![136, 0xFF, 0xFF],
                ReplyKind::Status,
            ),
            (B::QueryPosition(Axis::Pan), vec![145], ReplyKind::Values(1)),
            (
                B::QueryPosition(Axis::Tilt),
                vec![146],
                ReplyKind::Values(1),
            ),
            (B::Halt, vec![168], ReplyKind::Status),
            (B::Version, vec![196], ReplyKind::Line),
            (B::Independent, vec![204], ReplyKind::Status),
            (B::PureVelocity, vec![205], ReplyKind::Status),
            (
                B::PositionsAndSpeeds {
                    pan_pos: 1,
                    tilt_pos: -2,
                    pan_speed: 256,
                    tilt_speed: 1000,
                },
                vec![222, 0, 1, 0xFF, 0xFE, 1, 0, 0x03, 0xE8],
                ReplyKind::Status,
            ),
            (B::QueryPositionsAndSpeeds, vec![223], ReplyKind::Values(4)),
            // 0x01 + 0x2C + 0xFE + 0xD4 = 0x1FF: the checksum keeps 0xFF.
            (
                B::Speeds {
                    pan: 300,
                    tilt: -300,
                },
                vec![234, 0x01, 0x2C, 0xFE, 0xD4, 0xFF],
                ReplyKind::Status,
            ),
        ];
        for (command, bytes, reply) in cases {
            assert_eq!(command.encode(), bytes, "{command:?}");
            assert_eq!(command.reply_kind(), reply, "{command:?}");
            assert_eq!(argument_len(bytes[0]), Some(bytes.len() - 1));
            assert_eq!(BinaryCommand::decode(bytes[0], &bytes[1..]), Ok(command));
        }
    }

    #[test]
    fn a_wrong_checksum_is_refused() {
        assert_eq!(
            BinaryCommand::decode(234, &[0x01, 0x2C, 0xFE, 0xD4, 0xFE]),
            Err(DecodeError::Checksum {
                got: 0xFE,
                expected: 0xFF
            })
        );
        assert_eq!(checksum(&[0x80, 0x80, 0x01, 0x02]), 0x03);
    }

    proptest! {
        #[test]
        fn decoding_arbitrary_bytes_never_panics_and_round_trips(opcode in any::<u8>(), args in proptest::collection::vec(any::<u8>(), 0..12)) {
            if let Ok(command) = BinaryCommand::decode(opcode, &args) {
                let mut bytes = vec![opcode];
                bytes.extend(&args);
                prop_assert_eq!(command.encode(), bytes);
            }
        }

        #[test]
        fn speeds_round_trip(pan in any::<i16>(), tilt in any::<i16>()) {
            let bytes = BinaryCommand::Speeds { pan, tilt }.encode();
            prop_assert_eq!(BinaryCommand::decode(bytes[0], &bytes[1..]), Ok(BinaryCommand::Speeds { pan, tilt }));
        }
    }
}

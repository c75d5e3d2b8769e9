//! The PTU-D46 ASCII protocol: commands, replies and the unit's errors, as
//! pure encoders and byte-at-a-time parsers (no I/O).

pub mod command;
pub mod error;
pub(crate) mod reply;

//! The PTU-D46 binary protocol (pure: encoders and a reply decoder, no I/O).
//!
//! Facts from the vendor's C programmer's interface as collected in
//! ptu-d46.md: same port and parser as ASCII (bytes >= 128 are opcodes), one
//! opcode byte then fixed-size big-endian arguments, no header or length.
//! Set, mode, halt commands answer one status byte; queries answer the raw
//! value only; asynchronous event bytes 220-239 may arrive at any time, also
//! inside a reply, and are stripped by [`reply::decode`] and reported.
//! Units: positions and positions/s, as in ASCII.

pub mod command;
pub mod reply;
pub mod status;

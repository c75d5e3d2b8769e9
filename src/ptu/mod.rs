//! PTU-D46 pan-tilt units: what every driver shares.
//!
//! `ascii` and `binary` are the protocols (pure), `emulator` a byte-level
//! emulated unit speaking both, `driver` the serial driver (its scheduler is
//! shared with the simulated head's model link, `sim::link`), `feedback`
//! what both links tell the controller. Both links report [`LinkStats`].

pub mod ascii;
pub mod bench;
pub mod binary;
pub mod budget;
pub mod cli;
pub mod driver;
pub mod emulator;
pub mod feedback;
pub mod motion;

/// What a PTU link did during a run.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct LinkStats {
    pub commands_applied: u64,
    pub commands_refused: u64,
    pub polls: u64,
    /// `CI` / `CV` switches the unit accepted.
    pub mode_switches: u64,
    /// Limit events (`!P`, `!T`) the unit reported.
    pub(crate) limit_events: u64,
    /// Times the link was lost and the driver reconnected.
    pub reconnects: u64,
    /// Failed attempts to open the port or initialise the unit.
    pub connect_failures: u64,
    pub halted_on_stop: bool,
    /// The unit does not match the configuration (or lacks the binary
    /// protocol `ptu.protocol = "binary"` requires): the link gave up, and
    /// the run exits 2.
    pub configuration_refused: bool,
    /// Times the unit answered nothing for longer than the silence bound.
    pub(crate) silences: u64,
    /// Position readings not used (ambiguous, or implausible for the motion).
    pub(crate) rejected_readings: u64,
}

//! PTU-D46 pan-tilt units: what every driver shares.
//!
//! The serial drivers (ASCII and binary protocols) arrive with their own
//! issues; the simulated head's link lives in `sim::link`.

pub mod ascii;
pub mod budget;
pub mod cli;
pub mod driver;
pub mod emulator;

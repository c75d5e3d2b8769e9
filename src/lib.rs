//! `chameleon`: the controller of a chameleon-inspired active-vision head.
//!
//! Two cameras, each on its own PTU-D46 pan-tilt unit, scan the surroundings
//! independently and track a target once found. Every algorithm is a pure core
//! (no I/O, no clock, no tokio) in the folder of the part it belongs to; the
//! `daemon` wires the cores into a tokio task graph.
//!
//! The library exists for the binary, the integration tests and the benches:
//! its items are `pub(crate)` unless one of them uses them. Its documentation
//! is read with `cargo doc --document-private-items`, where the links of the
//! public items to crate-private ones resolve.

#![allow(rustdoc::private_intra_doc_links)]

pub mod calibrate;
pub mod clock;
pub mod config;
pub mod control;
pub mod daemon;
pub mod live;
pub mod messages;
pub mod mpc;
pub mod planner;
pub mod ptu;
pub(crate) mod range;
pub mod recorder;
pub mod replay;
pub mod sim;
pub mod vision;

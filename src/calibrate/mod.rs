//! Self-calibration with the pan-tilt unit as a rotation stage (`chameleon calibrate`).
//!
//! The unit steps through a grid of poses in front of a static textured scene; patches of
//! the scene are tracked across the frames ([`patches`]); one fit over every observation
//! ([`fit`]) recovers the camera's intrinsics, distortion and rotation on its unit, with
//! the unit's reported angles as the known rotations. [`sim`] is the simulated scene the
//! tests calibrate against known truth.

pub mod cli;
pub(crate) mod fit;
pub(crate) mod patches;
pub(crate) mod sim;
pub(crate) mod unit;

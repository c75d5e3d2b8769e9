//! The range of a target two cameras hold: the chameleon's two eyes on one prey.
//!
//! `pairing` is the pure core: it pairs the two sides' lines of sight of the
//! same instant and triangulates them (`vision::triangulate`); `task` runs it
//! on the sightings every side's vision sends and records each range
//! (`recorder::format::RangeRecord`), which the live status shows.

pub(crate) mod pairing;
pub(crate) mod task;

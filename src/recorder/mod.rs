//! Recording every control cycle to a JSON-lines file.
//!
//! `format` is the versioned line format; `task` owns the file, which
//! `rotate` rotates by size.

pub(crate) mod format;
pub mod plot;
pub(crate) mod rotate;
pub(crate) mod task;

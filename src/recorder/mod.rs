//! Recording every control cycle to a JSON-lines file.
//!
//! `format` is the versioned line format; `task` owns the file, which
//! `rotate` rotates by size.

pub mod format;
pub mod plot;
pub mod rotate;
pub mod task;

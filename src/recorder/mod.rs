//! Recording every control cycle to a JSON-lines file.
//!
//! `format` is the versioned line format; `task` owns the file.

pub mod format;
pub mod task;

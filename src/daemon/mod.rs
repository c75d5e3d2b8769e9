//! The daemon: builds the task graph for a configuration, runs it under a
//! supervisor, and reports what happened.
//!
//! `graph` spawns the tasks; `supervisor` decides when to stop (a duration,
//! SIGTERM or Ctrl-C, or a task that ended on its own) and shuts everything
//! down in order: cancel, let each PTU link halt its unit, collect every
//! task's statistics, then close and flush the recording.

pub mod graph;
pub mod summary;
pub mod supervisor;

pub use summary::{StopReason, Summary};
pub use supervisor::{RunError, RunOptions, run};

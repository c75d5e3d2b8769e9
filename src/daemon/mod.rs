//! The daemon: builds the task graph for a configuration, runs it under a
//! supervisor, and reports what happened.
//!
//! `graph` spawns the tasks; `supervisor` decides when to stop (a duration,
//! SIGTERM or Ctrl-C, or a task that ended on its own) and shuts everything
//! down in order: cancel, let each PTU link halt its unit, collect every
//! task's statistics, then close and flush the recording.
//!
//! Running as a service (`operations`): start-up checks (`resources`), the
//! live status and events (`status`) on a Unix socket (`socket`, read by
//! `chameleon status`: `status_cli`), systemd notifications and the watchdog
//! (`service`), SIGHUP reloads (`reload`).

pub mod fault;
pub mod graph;
pub mod operations;
pub(crate) mod reload;
pub mod resources;
pub mod service;
pub(crate) mod signals;
pub(crate) mod socket;
pub(crate) mod status;
pub mod status_cli;
pub(crate) mod summary;
pub(crate) mod supervisor;

pub use summary::{StopReason, Summary};
pub use supervisor::{RunError, RunOptions, run};

//! Seeing the head: the live view for Foxglove (WebSocket protocol) and the
//! MCAP recording, one set of channels for both (docs/live-view.md,
//! docs/recording.md).
//!
//! `topics` is the pure part (what is on each channel, made from the
//! recorder's records and the cameras' frames); `view` is the shell (the
//! Foxglove context, its WebSocket server and MCAP writer, and the task
//! that feeds them without ever making a producer wait).

pub(crate) mod summary_order;
pub(crate) mod topics;
pub(crate) mod view;

pub use view::{LiveError, LiveStats, LiveView};

//! The PTU-D46 serial driver: a session over a [`link::Link`], a scheduler
//! inside the command budget, and the task that runs them.

pub mod link;
pub mod plausible;
pub mod scheduler;
pub mod session;
pub mod task;

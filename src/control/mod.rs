//! Low-level control of one side: where its PTU goes, cycle by cycle.
//!
//! `scan` is the pure core; `task` is the shell (measurement in, commands out).

pub(crate) mod braking;
pub(crate) mod estimator;
pub(crate) mod head_model;
pub(crate) mod law;
pub mod law_source;
pub(crate) mod pid;
pub mod scan;
pub mod side;
pub(crate) mod task;
pub mod tracking;

//! Low-level control of one side: where its PTU goes, cycle by cycle.
//!
//! `scan` is the pure core; `task` is the shell (measurement in, commands out).

pub mod braking;
pub mod estimator;
pub mod head_model;
pub mod law;
pub mod law_source;
pub mod pid;
pub mod scan;
pub mod side;
pub mod task;
pub mod tracking;

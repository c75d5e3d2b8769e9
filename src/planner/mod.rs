//! Scanning planner: regions, the Markov target model, Bayesian updates and the DP of chapter 5.
//!
//! `region_sweep` is the raster scan the daemon runs until the chapter-5
//! planner drives it; `task` is the planner's shell in the task graph.

pub mod region_sweep;
pub mod task;

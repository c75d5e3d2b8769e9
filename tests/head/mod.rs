//! Integration tests of the daemon, one binary with a module per topic.

mod calibrate;
mod config_errors;
mod determinism;
mod emulated_link;
mod hardware;
mod live_view;
mod ptu_bench;
mod ptu_driver;
mod ptu_faults;
mod range;
pub(crate) mod relay;
mod run;
mod service;
pub(crate) mod support;

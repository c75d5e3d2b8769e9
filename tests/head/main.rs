//! Integration tests of the daemon, one binary with a module per topic.

mod config_errors;
mod determinism;
mod ptu_driver;
mod run;
mod support;

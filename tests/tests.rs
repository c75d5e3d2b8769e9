//! The integration tests: one binary with a module per topic, as ripgrep's
//! `tests/tests.rs`, so the crate is linked once instead of once per file.
//! `cargo test --test tests TOPIC::` runs one topic (`head::service::` the
//! daemon's service tests, `tracking_scenarios::` the tracking scenarios).

mod architecture;
mod head;
mod mpc_cli;
mod mpc_counts;
mod mpc_head;
mod mpc_head_oracle;
mod mpc_locate;
mod mpc_mintime;
mod mpc_oracle;
mod mpc_regression;
mod mpc_table;
mod mpc_tables_fresh;
mod planner_cli;
mod planner_options;
mod planner_oracle;
mod planner_quality;
mod planner_seed_cases;
mod tracking_scenarios;
mod vision_alloc;
mod vision_cameras;
mod vision_cli;
mod vision_motion;
mod vision_truth;

// The daemon tests' helpers, where their modules name them (`crate::support`).
use head::{relay, support};

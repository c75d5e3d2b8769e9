//! Replaying targets: tracking scenarios run through the whole pipeline of the
//! simulated head in virtual time (`chameleon sim`), with the figures and plots
//! of the thesis' tracking experiments (7.3).
//!
//! - [`scenario`]: the scenario file and the configuration it makes;
//! - [`metrics`]: the figures, from a recording and the simulator's truth;
//! - [`plot`]: Fig. 7.5 / 7.6 style plots;
//! - [`cli`]: `chameleon sim`.

pub mod cli;
pub mod metrics;
pub(crate) mod plot;
pub mod scenario;

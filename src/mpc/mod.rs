//! Explicit MPC: the multi-parametric generator (offline) and table evaluation (online).
//!
//! Offline, a linear MPC problem (seed thesis 6.2/6.3; BBM 2017 ch. 10-11) is condensed into
//! a multi-parametric program in the state and solved exactly: the optimal input is
//! piecewise affine over a polyhedral partition of the feasible states. Online, the region
//! holding the state is found by a search tree and its affine law applied.
//!
//! Modules, in the order data flows:
//! - [`problem`]: the generic LTI MPC problem (TOML file, validated) and its condensed
//!   mpQP (p = 2) or mpLP (p = 1, ∞), with an optional known constant disturbance.
//! - [`lqr`]: Riccati penalty and LQR invariant set (terminal ingredients).
//! - [`mpqp`]: the exact mpQP solver (and mpLP through an exact regulariser).
//! - [`polytope`]: H-polytopes and the set operations of explicit MPC.
//! - [`solve`]: the one place that calls clarabel (dense LPs and QPs).
//! - [`locate`]: [`ExplicitLaw`], online evaluation by a binary search tree that keeps the
//!   outer boundary; no allocation.
//! - [`online`]: the online baseline (clarabel at one state) the benchmarks compare with.
//! - [`mintime`]: minimum-time control from the family f_1..f_Nmax (saccade, 6.3).
//! - [`table`]: versioned, checked, deterministic table files.
//! - [`cli`]: the `chameleon tables ...` commands ([`cli::TablesCommand`], [`cli::run`]).
//!
//! Typical use:
//! ```no_run
//! use chameleon::mpc::table::Table;
//! # fn main() -> Result<(), Box<dyn std::error::Error>> {
//! let t = Table::load(std::path::Path::new("mpc_tables/double_integrator_lqr.json"), None)?;
//! let mut u = [0.0];
//! match t.law().evaluate(&[1.0, -0.5], &mut u) {
//!     Some(_region) => println!("u = {}", u[0]),
//!     None => println!("outside the domain"),
//! }
//! # Ok(())
//! # }
//! ```
// Names follow the mathematics (A, B, Q, R, P, H, F, G, S), as in the papers cited in each module.
#![allow(non_snake_case)]
// Dense linear algebra reads as in the papers with explicit indices.
#![allow(clippy::needless_range_loop)]

pub mod axis;
pub mod cli;
pub(crate) mod error;
pub mod head;
mod head_embedded;
pub mod inputs;
pub(crate) mod invariant;
pub(crate) mod locate;
pub(crate) mod lqr;
pub(crate) mod minmax;
pub mod mintime;
pub mod mpqp;
pub mod online;
pub mod plot;
pub mod polytope;
pub mod problem;
pub mod solve;
pub mod table;

#[cfg(test)]
pub(crate) use axis::AxisModel;
pub(crate) use axis::AxisState;
pub use locate::ExplicitLaw;
pub use polytope::Polytope;

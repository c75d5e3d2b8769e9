//! Explicit MPC: the multi-parametric generator (offline) and table evaluation (online).
//!
//! - [`solve`]: the one place that calls clarabel (dense LPs and QPs).
//! - [`polytope`]: H-polytopes and the set operations of explicit MPC.
//! - [`mpqp`]: the exact mpQP solver (and mpLP through a regulariser).
//! - [`lqr`]: Riccati penalty and LQR invariant set (terminal ingredients).
//! - [`mintime`]: minimum-time control from the family f_1..f_Nmax (saccade, 6.3).
//! - [`locate`]: online evaluation, binary search tree with the outer boundary kept.
//! - [`table`]: versioned, checked table files.
//! - [`cli`]: the `chameleon tables ...` commands ([`cli::TablesCommand`], [`cli::run`]).
//! - [`problem`]: the generic LTI MPC problem (TOML) and its condensed mp-program.
// Names follow the mathematics (A, B, Q, R, P, H, F, G, S), as in the papers cited in each module.
#![allow(non_snake_case)]
// Dense linear algebra reads as in the papers with explicit indices.
#![allow(clippy::needless_range_loop)]

pub mod cli;
pub mod error;
pub mod locate;
pub mod lqr;
pub mod mintime;
pub mod mpqp;
pub mod polytope;
pub mod problem;
pub mod solve;
pub mod table;

pub use error::MpcError;
pub use locate::ExplicitLaw;
pub use polytope::Polytope;

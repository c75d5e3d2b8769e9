//! Errors of the explicit-MPC generator and tables.
//!
//! A solver status (infeasible, unbounded, ...) is an answer and is returned as data by
//! [`crate::mpc::solve`]; these errors are misuse (wrong dimensions, non-finite data, a cost
//! that is not convex) or problems the generator cannot handle as stated.

use thiserror::Error;

/// Everything that can go wrong in `crate::mpc`.
#[derive(Debug, Error)]
#[non_exhaustive]
pub enum MpcError {
    /// Two pieces of data that must agree in size do not.
    #[error("dimension mismatch in {what}: expected {expected}, found {found}")]
    Dimension {
        what: &'static str,
        expected: usize,
        found: usize,
    },
    /// A number is NaN or infinite where a finite value is needed.
    #[error("non-finite value in {what}")]
    NonFinite { what: &'static str },
    /// The quadratic cost is not positive definite (the mpQP needs a unique optimiser).
    #[error("{what} is not positive definite")]
    NotPositiveDefinite { what: &'static str },
    /// clarabel refused the problem data (its own dimension or settings check).
    #[error("clarabel refused the problem: {0}")]
    Solver(String),
    /// An LP or QP that must have an answer ended with a status that is not one.
    #[error("{what}: solver ended with status {status}")]
    SolverFailed { what: &'static str, status: String },
    /// A set that must be bounded is not.
    #[error("{what} is unbounded")]
    Unbounded { what: &'static str },
    /// A set that must be non-empty is empty.
    #[error("{what} is empty")]
    Empty { what: &'static str },
    /// Configuration values that make no table problem, with the keys and why.
    #[error("{keys}: {why}")]
    Settings { keys: String, why: String },
    /// An iteration that must converge did not.
    #[error("{what} did not converge in {iterations} iterations")]
    NoConvergence {
        what: &'static str,
        iterations: usize,
    },
    /// The geometric mpQP exploration could not continue (a degenerate point it cannot
    /// resolve); [`crate::mpc::mpqp::Mpqp::solve`] then falls back to the exhaustive method.
    #[error("mpQP exploration: {reason} (at theta = {theta:?})")]
    Exploration {
        reason: &'static str,
        theta: Vec<f64>,
    },
    /// A problem file could not be read or understood.
    #[error("problem {name}: {message}")]
    Problem { name: String, message: String },
}

pub(crate) type Result<T> = std::result::Result<T, MpcError>;

/// Checks that every entry is finite.
pub(crate) fn check_finite<'a>(
    what: &'static str,
    values: impl IntoIterator<Item = &'a f64>,
) -> Result<()> {
    if values.into_iter().all(|v| v.is_finite()) {
        Ok(())
    } else {
        Err(MpcError::NonFinite { what })
    }
}

/// Checks one dimension.
pub(crate) fn check_dim(what: &'static str, expected: usize, found: usize) -> Result<()> {
    if expected == found {
        Ok(())
    } else {
        Err(MpcError::Dimension {
            what,
            expected,
            found,
        })
    }
}

//! The maximal robust control invariant set (Bertsekas 1972; Kerrigan 2000, Algorithm 2.1):
//!
//! ```text
//! Ω_0 = X,   Ω_{k+1} = Ω_k ∩ Pre(Ω_k),   Pre(Ω) = { x : ∃ u ∈ U, A x + B u + E d ∈ Ω  ∀ d ∈ D }
//! ```
//!
//! stopping when `Ω_k ⊆ Pre(Ω_k)`: then from every state of `Ω_k` some admissible input keeps
//! the next state in `Ω_k` whatever the disturbance, and `Ω_k` is the largest such set in `X`
//! (`C_∞`). Used as the terminal set of the pursuit (so its domain is robustly invariant)
//! and of the saccades (so that pursuit is feasible when a saccade ends).

use nalgebra::DMatrix;

use super::error::{MpcError, Result};
use super::polytope::Polytope;

/// Iterations before giving up (the sequence need not be finitely determined).
const MAX_ITER: usize = 200;

/// `C_∞` inside `X` for `x+ = A x + B u + E d`, `u ∈ U`, `d ∈ [lo, hi]` (module doc).
pub(crate) fn max_robust_control_invariant(
    A: &DMatrix<f64>,
    B: &DMatrix<f64>,
    U: &Polytope,
    X: &Polytope,
    E: &DMatrix<f64>,
    lo: &[f64],
    hi: &[f64],
) -> Result<Polytope> {
    let mut omega = X.minimal()?;
    for _ in 0..MAX_ITER {
        if omega.is_empty()? {
            return Err(MpcError::Empty {
                what: "robust control invariant set (the disturbance overpowers the input)",
            });
        }
        let pre = omega.pre(A, B, U, Some((E, lo, hi)))?;
        if omega.is_subset_of(&pre)? {
            return Ok(omega);
        }
        omega = omega.intersect(&pre)?.minimal()?;
    }
    Err(MpcError::NoConvergence {
        what: "robust control invariant set",
        iterations: MAX_ITER,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::DVector;

    #[test]
    fn integrator_with_a_weaker_disturbance_keeps_the_whole_box() {
        // x+ = x + u + d, |u| <= 1, |d| <= 0.5, X = [-1, 1]: every x can be held.
        let one = DMatrix::from_element(1, 1, 1.0);
        let X = Polytope::from_box(&[-1.0], &[1.0]).unwrap();
        let U = Polytope::from_box(&[-1.0], &[1.0]).unwrap();
        let C = max_robust_control_invariant(&one, &one, &U, &X, &one, &[-0.5], &[0.5]).unwrap();
        assert!(C.contains(&DVector::from_element(1, 1.0)));
        assert!(!C.contains(&DVector::from_element(1, 1.01)));
    }

    #[test]
    fn double_integrator_set_is_robustly_invariant() {
        let A = DMatrix::from_row_slice(2, 2, &[1.0, 1.0, 0.0, 1.0]);
        let B = DMatrix::from_row_slice(2, 1, &[0.5, 1.0]);
        let E = B.clone();
        let X = Polytope::from_box(&[-5.0, -2.0], &[5.0, 2.0]).unwrap();
        let U = Polytope::from_box(&[-1.0], &[1.0]).unwrap();
        let C = max_robust_control_invariant(&A, &B, &U, &X, &E, &[-0.3], &[0.3]).unwrap();
        assert!(C.is_subset_of(&X).unwrap());
        let pre = C.pre(&A, &B, &U, Some((&E, &[-0.3], &[0.3]))).unwrap();
        assert!(C.is_subset_of(&pre).unwrap());
        // Strictly smaller than X: at x = 5 moving outwards nothing helps.
        assert!(!C.contains(&DVector::from_column_slice(&[5.0, 2.0])));
    }
}

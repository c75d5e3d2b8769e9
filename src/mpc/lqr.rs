//! The unconstrained LQR and its maximal positively invariant set: the terminal ingredients
//! "LQR set with Riccati penalty" of the MPC problem builder.
//!
//! - Riccati: `P = Q + A'PA - A'PB (R + B'PB)⁻¹ B'PA`, `K = -(R + B'PB)⁻¹ B'PA`, so that
//!   `u = K x` minimises `Σ x'Qx + u'Ru` (discrete algebraic Riccati equation).
//! - Invariant set (Gilbert and Tan 1991, Algorithm 3.2): `O_0 = { x ∈ X : K x ∈ U }`,
//!   `O_{k+1} = O_k ∩ { x : (A + BK) x ∈ O_k }`, stopping when `O_{k+1} = O_k`, which is
//!   then the maximal positively invariant set `O_∞` of `x+ = (A + BK) x` under the constraints.

use nalgebra::DMatrix;

use super::error::{MpcError, Result};
use super::polytope::Polytope;

/// The solution of the DARE and the LQR gain.
#[derive(Debug, Clone)]
pub(crate) struct Lqr {
    pub(crate) P: DMatrix<f64>,
    pub(crate) K: DMatrix<f64>,
}

/// Iterates the Riccati difference equation to its fixed point.
pub(crate) fn dare(
    A: &DMatrix<f64>,
    B: &DMatrix<f64>,
    Q: &DMatrix<f64>,
    R: &DMatrix<f64>,
) -> Result<Lqr> {
    const MAX_ITER: usize = 100_000;
    let mut P = Q.clone();
    for _ in 0..MAX_ITER {
        let S = R + B.transpose() * &P * B;
        let Sinv = S
            .try_inverse()
            .ok_or(MpcError::NotPositiveDefinite { what: "R + B'PB" })?;
        let APB = A.transpose() * &P * B;
        let next = Q + A.transpose() * &P * A - &APB * &Sinv * APB.transpose();
        let next = (&next + next.transpose()) * 0.5;
        let delta = (&next - &P).amax();
        P = next;
        if delta <= 1e-13 * (1.0 + P.amax()) {
            let S = R + B.transpose() * &P * B;
            let Sinv = S
                .try_inverse()
                .ok_or(MpcError::NotPositiveDefinite { what: "R + B'PB" })?;
            let K = -Sinv * B.transpose() * &P * A;
            return Ok(Lqr { P, K });
        }
        if !delta.is_finite() {
            break;
        }
    }
    Err(MpcError::NoConvergence {
        what: "Riccati iteration (is (A, B) stabilisable and (Q, A) detectable?)",
        iterations: MAX_ITER,
    })
}

/// The maximal positively invariant set of `x+ = A_cl x` inside `C` (module doc).
pub(crate) fn max_invariant_set(A_cl: &DMatrix<f64>, C: &Polytope) -> Result<Polytope> {
    const MAX_ITER: usize = 500;
    let mut O = C.minimal()?;
    for _ in 0..MAX_ITER {
        let pre = O.preimage(A_cl, None)?;
        // O ∩ pre = O exactly when O ⊆ pre.
        if O.is_subset_of(&pre)? {
            return Ok(O);
        }
        O = O.intersect(&pre)?.minimal()?;
    }
    Err(MpcError::NoConvergence {
        what: "maximal invariant set (is A + BK stable?)",
        iterations: MAX_ITER,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::DVector;

    #[test]
    fn riccati_solution_satisfies_the_dare() {
        let A = DMatrix::from_row_slice(2, 2, &[1.0, 1.0, 0.0, 1.0]);
        let B = DMatrix::from_row_slice(2, 1, &[1.0, 0.5]);
        let Q = DMatrix::identity(2, 2);
        let R = DMatrix::identity(1, 1);
        let Lqr { P, K } = dare(&A, &B, &Q, &R).unwrap();
        let residual = &Q + A.transpose() * &P * &A
            - A.transpose()
                * &P
                * &B
                * (&R + B.transpose() * &P * &B).try_inverse().unwrap()
                * B.transpose()
                * &P
                * &A
            - &P;
        assert!(residual.amax() < 1e-9);
        // The closed loop is stable.
        let eig = (&A + &B * &K).complex_eigenvalues();
        assert!(eig.iter().all(|l| l.norm() < 1.0));
    }

    #[test]
    fn invariant_set_is_invariant() {
        let A = DMatrix::from_row_slice(2, 2, &[1.0, 1.0, 0.0, 1.0]);
        let B = DMatrix::from_row_slice(2, 1, &[1.0, 0.5]);
        let lqr = dare(&A, &B, &DMatrix::identity(2, 2), &DMatrix::identity(1, 1)).unwrap();
        let X = Polytope::from_box(&[-5.0, -5.0], &[5.0, 5.0]).unwrap();
        let U = Polytope::from_box(&[-1.0], &[1.0]).unwrap();
        let C = X.intersect(&U.preimage(&lqr.K, None).unwrap()).unwrap();
        let A_cl = &A + &B * &lqr.K;
        let O = max_invariant_set(&A_cl, &C).unwrap();
        assert!(O.is_subset_of(&O.preimage(&A_cl, None).unwrap()).unwrap());
        assert!(O.is_subset_of(&C).unwrap());
        assert!(O.contains(&DVector::zeros(2)));
    }
}

//! The one place that talks to clarabel: dense LPs and convex QPs.
//!
//! Problem solved (clarabel's standard form with the cone `{0}^p x R_+^q`):
//!
//! ```text
//! min 1/2 x'Px + q'x   s.t.  A_eq x = b_eq,  A_in x <= b_in
//! ```
//!
//! The outcome is a status: infeasible and unbounded are answers. Misuse (sizes, non-finite
//! data) is an [`MpcError`], caught before clarabel sees the data.

use clarabel::algebra::CscMatrix;
use clarabel::solver::{
    DefaultSettingsBuilder, DefaultSolver, IPSolver, SolverStatus, SupportedConeT,
};
use nalgebra::{DMatrix, DVector};

use super::error::{MpcError, Result, check_dim, check_finite};

/// What clarabel answered.
#[derive(Debug, Clone)]
pub enum Outcome {
    /// Solved (to full or reduced accuracy): primal point, inequality multipliers, objective.
    Optimal {
        x: DVector<f64>,
        /// Multipliers of the inequality rows (>= 0), in row order.
        z_in: DVector<f64>,
        objective: f64,
    },
    /// No point satisfies the constraints.
    Infeasible,
    /// The objective is unbounded below on the feasible set.
    Unbounded,
    /// Anything else (iteration limit, numerical trouble): no answer.
    Failed(SolverStatus),
}

/// A dense problem for [`solve`]. `P = None` is an LP.
#[derive(Debug, Clone, Copy)]
pub struct Problem<'a> {
    pub P: Option<&'a DMatrix<f64>>,
    pub q: &'a DVector<f64>,
    pub A_in: &'a DMatrix<f64>,
    pub b_in: &'a DVector<f64>,
    pub eq: Option<(&'a DMatrix<f64>, &'a DVector<f64>)>,
}

/// Dense to CSC, dropping exact zeros; `upper` keeps the upper triangle only (clarabel reads
/// only the upper triangle of P).
fn csc(M: &DMatrix<f64>, upper: bool) -> CscMatrix<f64> {
    let (m, n) = M.shape();
    let mut colptr = Vec::with_capacity(n + 1);
    let mut rowval = Vec::new();
    let mut nzval = Vec::new();
    colptr.push(0);
    for j in 0..n {
        for i in 0..m {
            if upper && i > j {
                break;
            }
            let v = M[(i, j)];
            if v != 0.0 {
                rowval.push(i);
                nzval.push(v);
            }
        }
        colptr.push(rowval.len());
    }
    CscMatrix::new(m, n, colptr, rowval, nzval)
}

/// Solves one problem. Errors only on misuse.
pub fn solve(p: Problem<'_>) -> Result<Outcome> {
    let out = solve_once(p)?;
    if let Outcome::Failed(_) = out {
        // clarabel can fail to certify infeasibility (seen on random mpQPs at parameters
        // where the feasible set is nearly a point). The margin LP is always feasible and
        // bounded, so it answers reliably: clearly negative means infeasible.
        match feasibility_margin(p.A_in, p.b_in, p.eq)? {
            Some(margin) if margin >= -MARGIN_TOL => {}
            _ => return Ok(Outcome::Infeasible),
        }
    }
    Ok(out)
}

fn solve_once(p: Problem<'_>) -> Result<Outcome> {
    let n = p.q.len();
    check_dim("A_in columns", n, p.A_in.ncols())?;
    check_dim("b_in length", p.A_in.nrows(), p.b_in.len())?;
    check_finite("q", p.q.iter())?;
    check_finite("A_in", p.A_in.iter())?;
    check_finite("b_in", p.b_in.iter())?;
    if let Some(P) = p.P {
        check_dim("P rows", n, P.nrows())?;
        check_dim("P columns", n, P.ncols())?;
        check_finite("P", P.iter())?;
    }
    let (n_eq, A_eq, b_eq) = match p.eq {
        Some((A, b)) => {
            check_dim("A_eq columns", n, A.ncols())?;
            check_dim("b_eq length", A.nrows(), b.len())?;
            check_finite("A_eq", A.iter())?;
            check_finite("b_eq", b.iter())?;
            (A.nrows(), A.clone(), b.clone())
        }
        None => (0, DMatrix::zeros(0, n), DVector::zeros(0)),
    };
    let n_in = p.A_in.nrows();
    // Stack [A_eq; A_in] to match the cone order {0}^p x R_+^q.
    let mut A = DMatrix::zeros(n_eq + n_in, n);
    A.rows_mut(0, n_eq).copy_from(&A_eq);
    A.rows_mut(n_eq, n_in).copy_from(p.A_in);
    let mut b = Vec::with_capacity(n_eq + n_in);
    b.extend(b_eq.iter());
    b.extend(p.b_in.iter());
    let mut cones = Vec::new();
    if n_eq > 0 {
        cones.push(SupportedConeT::ZeroConeT(n_eq));
    }
    if n_in > 0 {
        cones.push(SupportedConeT::NonnegativeConeT(n_in));
    }
    let P = match p.P {
        Some(P) => csc(P, true),
        None => CscMatrix::zeros((n, n)),
    };
    let A = csc(&A, false);
    let mut solver = run(&P, p.q.as_slice(), &A, &b, &cones, true)?;
    if !is_answer(solver.solution.status) {
        // The tight tolerances occasionally end in NumericalError or InsufficientProgress on
        // problems that are infeasible or sit on a boundary; clarabel's defaults (1e-8) then
        // usually give a clear answer, which is still far inside our own tolerances.
        solver = run(&P, p.q.as_slice(), &A, &b, &cones, false)?;
    }
    let s = &solver.solution;
    Ok(match s.status {
        SolverStatus::Solved | SolverStatus::AlmostSolved => Outcome::Optimal {
            x: DVector::from_column_slice(&s.x),
            z_in: DVector::from_iterator(n_in, s.z[n_eq..].iter().copied()),
            objective: s.obj_val,
        },
        SolverStatus::PrimalInfeasible | SolverStatus::AlmostPrimalInfeasible => {
            Outcome::Infeasible
        }
        SolverStatus::DualInfeasible | SolverStatus::AlmostDualInfeasible => Outcome::Unbounded,
        other => Outcome::Failed(other),
    })
}

/// Margins below this count as infeasible in [`solve`]'s fallback.
pub(crate) const MARGIN_TOL: f64 = 1e-9;

/// The feasibility margin `max r s.t. A_in x + ||a_i|| r <= b_in, A_eq x = b_eq, r <= 1`: the
/// radius (capped at 1) of the largest ball around a feasible point inside every half-space.
/// Negative when the inequalities cannot hold together; `None` when the equalities alone
/// are inconsistent. The LP is feasible (r may be very negative) and bounded, so clarabel
/// answers it reliably even where the original problem is degenerate.
pub fn feasibility_margin(
    A_in: &DMatrix<f64>,
    b_in: &DVector<f64>,
    eq: Option<(&DMatrix<f64>, &DVector<f64>)>,
) -> Result<Option<f64>> {
    let (m, n) = A_in.shape();
    check_dim("b_in length", m, b_in.len())?;
    let mut A = DMatrix::zeros(m + 1, n + 1);
    A.view_mut((0, 0), (m, n)).copy_from(A_in);
    for i in 0..m {
        A[(i, n)] = A_in.row(i).norm();
    }
    A[(m, n)] = 1.0;
    let b = DVector::from_iterator(m + 1, b_in.iter().copied().chain(std::iter::once(1.0)));
    let eq_ext = eq.map(|(E, e)| (E.clone().insert_column(n, 0.0), e.clone()));
    let mut c = DVector::zeros(n + 1);
    c[n] = -1.0;
    match solve_once(Problem {
        P: None,
        q: &c,
        A_in: &A,
        b_in: &b,
        eq: eq_ext.as_ref().map(|(E, e)| (E, e)),
    })? {
        Outcome::Optimal { x, .. } => Ok(Some(x[n])),
        Outcome::Infeasible => Ok(None),
        Outcome::Unbounded => Err(MpcError::Unbounded {
            what: "feasibility margin (cannot happen: r <= 1)",
        }),
        Outcome::Failed(s) => Err(MpcError::SolverFailed {
            what: "feasibility margin LP",
            status: format!("{s:?}"),
        }),
    }
}

fn is_answer(s: SolverStatus) -> bool {
    matches!(
        s,
        SolverStatus::Solved
            | SolverStatus::AlmostSolved
            | SolverStatus::PrimalInfeasible
            | SolverStatus::AlmostPrimalInfeasible
            | SolverStatus::DualInfeasible
            | SolverStatus::AlmostDualInfeasible
    )
}

fn run(
    P: &CscMatrix<f64>,
    q: &[f64],
    A: &CscMatrix<f64>,
    b: &[f64],
    cones: &[SupportedConeT<f64>],
    tight: bool,
) -> Result<DefaultSolver<f64>> {
    let mut builder = DefaultSettingsBuilder::default();
    builder.verbose(false).max_iter(400);
    if tight {
        // Tighter than the defaults: the generator compares costs to 1e-6 relative and
        // decides redundancy and full dimension from these answers.
        builder
            .tol_gap_abs(1e-10)
            .tol_gap_rel(1e-10)
            .tol_feas(1e-10);
    }
    let settings = builder
        .build()
        .map_err(|e| MpcError::Solver(e.to_string()))?;
    let mut solver = DefaultSolver::new(P, q, A, b, cones, settings)
        .map_err(|e| MpcError::Solver(e.to_string()))?;
    solver.solve();
    Ok(solver)
}

/// `min c'x s.t. A x <= b`.
pub fn lp(c: &DVector<f64>, A: &DMatrix<f64>, b: &DVector<f64>) -> Result<Outcome> {
    solve(Problem {
        P: None,
        q: c,
        A_in: A,
        b_in: b,
        eq: None,
    })
}

//! The online baseline of `chameleon tables bench` and `benches/mpc_head.rs`: clarabel
//! solving a table's own problem at one state, as a controller without the table would.
//!
//! Fair to clarabel: the problem actually posed (for 1- and ∞-norm costs the LP itself,
//! not the regularised QP the generator explores), clarabel's default settings, and the
//! solver built once: per state only `q(θ)` and `b(θ)` are written into it
//! (`update_q`/`update_b`, which clarabel allows when its presolve removes nothing, as
//! here: every bound is finite), so the setup (equilibration, KKT structure, symbolic
//! factorisation) is not timed. clarabel has no warm start of the iterates.

use clarabel::algebra::CscMatrix;
use clarabel::solver::{
    DefaultSettingsBuilder, DefaultSolver, IPSolver, SolverStatus, SupportedConeT,
};
use nalgebra::DMatrix;

use super::error::{MpcError, Result, check_dim};
use super::problem::{Condensed, MpcProblem};

/// Dense to CSC without the exact zeros (the structure does not depend on `θ`); `upper`
/// keeps the upper triangle (clarabel reads only that of `P`).
fn csc(M: &DMatrix<f64>, upper: bool) -> CscMatrix<f64> {
    let (m, n) = M.shape();
    let mut colptr = vec![0];
    let (mut rowval, mut nzval) = (Vec::new(), Vec::new());
    for j in 0..n {
        for i in 0..m {
            if upper && i > j {
                break;
            }
            if M[(i, j)] != 0.0 {
                rowval.push(i);
                nzval.push(M[(i, j)]);
            }
        }
        colptr.push(rowval.len());
    }
    CscMatrix::new(m, n, colptr, rowval, nzval)
}

/// The condensed problem of a table, with a clarabel solver ready for any `θ`:
/// `min 1/2 z'Pz + (q0 + Q θ)'z  s.t.  G z <= b0 + S θ`, `u_0 = z[..m]`.
pub struct OnlineMpc {
    solver: DefaultSolver<f64>,
    q0: Vec<f64>,
    Q: DMatrix<f64>,
    b0: Vec<f64>,
    S: DMatrix<f64>,
    q: Vec<f64>,
    b: Vec<f64>,
    n_u: usize,
}

impl OnlineMpc {
    /// Condenses `problem` (as the generator does) and sets clarabel up once.
    pub fn new(problem: &MpcProblem) -> Result<Self> {
        let (P, q0, Q, G, w, S) = match problem.condense()? {
            Condensed::Lp(l) => (
                DMatrix::zeros(l.G.ncols(), l.G.ncols()),
                l.c.clone(),
                l.C.transpose(),
                l.G,
                l.w,
                l.S,
            ),
            Condensed::Qp(p) => (p.H.clone(), p.f.clone(), p.F.transpose(), p.G, p.w, p.S),
        };
        let (q0, b0): (Vec<f64>, Vec<f64>) =
            (q0.iter().copied().collect(), w.iter().copied().collect());
        let settings = DefaultSettingsBuilder::default()
            .verbose(false)
            .build()
            .map_err(|e| MpcError::Solver(e.to_string()))?;
        let cones = [SupportedConeT::NonnegativeConeT(G.nrows())];
        let solver =
            DefaultSolver::new(&csc(&P, true), &q0, &csc(&G, false), &b0, &cones, settings)
                .map_err(|e| MpcError::Solver(e.to_string()))?;
        Ok(Self {
            solver,
            q: q0.clone(),
            b: b0.clone(),
            q0,
            Q,
            b0,
            S,
            n_u: problem.n_u(),
        })
    }

    /// Solves at `theta`: `Ok(true)` and `u_0` written to `u` if feasible, `Ok(false)` if
    /// infeasible.
    pub fn solve(&mut self, theta: &[f64], u: &mut [f64]) -> Result<bool> {
        check_dim("theta", self.Q.ncols(), theta.len())?;
        check_dim("u", self.n_u, u.len())?;
        for (i, qi) in self.q.iter_mut().enumerate() {
            *qi = self.q0[i]
                + (0..theta.len())
                    .map(|j| self.Q[(i, j)] * theta[j])
                    .sum::<f64>();
        }
        for (i, bi) in self.b.iter_mut().enumerate() {
            *bi = self.b0[i]
                + (0..theta.len())
                    .map(|j| self.S[(i, j)] * theta[j])
                    .sum::<f64>();
        }
        self.solver
            .update_q(&self.q)
            .map_err(|e| MpcError::Solver(format!("updating q: {e}")))?;
        self.solver
            .update_b(&self.b)
            .map_err(|e| MpcError::Solver(format!("updating b: {e}")))?;
        self.solver.solve();
        let s = &self.solver.solution;
        match s.status {
            SolverStatus::Solved | SolverStatus::AlmostSolved => {
                u.copy_from_slice(&s.x[..self.n_u]);
                Ok(true)
            }
            SolverStatus::PrimalInfeasible | SolverStatus::AlmostPrimalInfeasible => Ok(false),
            other => Err(MpcError::SolverFailed {
                what: "online MPC",
                status: format!("{other:?}"),
            }),
        }
    }
}

/// Up to `count` states drawn uniformly from the box `lo..=hi` that `law` locates (the
/// states `tables bench` and the benches time both sides on), from `seed`, giving up after
/// `1000 * count` draws.
pub fn domain_states(
    law: &super::locate::ExplicitLaw,
    lo: &[f64],
    hi: &[f64],
    count: usize,
    seed: u64,
) -> Vec<Vec<f64>> {
    use rand::{RngExt, SeedableRng};
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    let mut states = Vec::with_capacity(count);
    for _ in 0..1000 * count {
        if states.len() == count {
            break;
        }
        let x: Vec<f64> = lo
            .iter()
            .zip(hi)
            .map(|(a, b)| rng.random_range(*a..=*b))
            .collect();
        if law.locate(&x).is_some() {
            states.push(x);
        }
    }
    states
}

//! Minimum-time control from a family of explicit CFTOCs (seed thesis, 6.3).
//!
//! Problem (6.3) is solved offline for every horizon `N = 1..N_max`, each with the terminal
//! constraint `x_N ∈ T_set`; `f_N` is defined on the N-step controllable set `K_N` (its
//! table's domain). Online the controller uses `f_N` with the smallest `N` whose domain
//! holds the state: with no model mismatch the state then reaches `T_set` in minimum time,
//! because the tail of an optimal N-step sequence is feasible for N - 1 steps, so the next
//! state is in `K_{N-1}`.
//!
//! It is an invariant that `laws[k]` is the law of horizon `k + 1`.

use super::error::{MpcError, Result};
use super::locate::ExplicitLaw;
use super::problem::{MpcProblem, RawProblem, TerminalKind};

/// The family `f_1, ..., f_{N_max}`.
#[derive(Debug, Clone)]
pub struct MinTime {
    laws: Vec<ExplicitLaw>,
}

impl MinTime {
    /// Generates `f_N` for `N = 1..=n_max` from one problem (its `horizon` is ignored).
    /// The problem must have a terminal set: without one "reaching T_set" means nothing.
    pub fn generate(raw: &RawProblem, n_max: usize) -> Result<Self> {
        if raw.terminal == TerminalKind::None {
            return Err(MpcError::Problem {
                name: raw.name.clone(),
                message: "minimum-time control needs a terminal set".into(),
            });
        }
        let mut laws = Vec::with_capacity(n_max);
        for N in 1..=n_max {
            let mut r = raw.clone();
            r.horizon = N;
            let p = MpcProblem::from_raw(&r)?;
            let sol = p.condense()?.mpqp(p.rho)?.solve()?;
            if sol.regions.is_empty() {
                return Err(MpcError::Empty {
                    what: "an N-step controllable set of the minimum-time family",
                });
            }
            laws.push(ExplicitLaw::new(&sol.regions, p.n_u())?);
        }
        Ok(Self { laws })
    }

    /// The law of horizon `N` (1-based).
    pub fn law(&self, N: usize) -> Option<&ExplicitLaw> {
        N.checked_sub(1).and_then(|k| self.laws.get(k))
    }

    /// `u = f_N(θ)` with the smallest feasible `N`, written to `u`; that `N`, or `None` when
    /// `θ` is outside every `K_N` (then the caller falls back to the controller without
    /// terminal set, as the seed does). No allocation.
    pub fn evaluate(&self, theta: &[f64], u: &mut [f64]) -> Option<usize> {
        self.laws
            .iter()
            .position(|l| l.evaluate(theta, u).is_some())
            .map(|k| k + 1)
    }
}

//! The generic LTI MPC problem and its condensed multi-parametric form.
//!
//! Problem (the CFTOC of Borrelli, Bemporad, Morari, *Predictive Control*, 2017, eq. (11.1)
//! for p = 2 and (10.2) for p = 1, ∞; the saccade problem (6.3) of the seed thesis is one
//! instance):
//!
//! ```text
//! min_{u_0..u_{N-1}}  ℓ_N(x_N) + Σ_{k=0}^{N-1} ℓ(x_k, u_k)
//! s.t. x_{k+1} = A x_k + B u_k,   x_k ∈ X (k = 0..N),   u_k ∈ U (k = 0..N-1),   x_N ∈ X_f
//! ```
//!
//! with `ℓ = x'Qx + u'Ru`, `ℓ_N = x'Px` (p = 2) or `ℓ = ‖Qx‖_p + ‖Ru‖_p`, `ℓ_N = ‖Px‖_p`.
//! This is the convention of MPT3 (state constraints on `x_0..x_N`, cost without 1/2), so its
//! published region counts apply. The parameter is `θ = x_0`, the parameter set `Θ = X`.
//!
//! Condensing (BBM 2017, eq. (11.9)): `x_k = A^k x_0 + Σ_{j<k} A^{k-1-j} B u_j =: Φ_k θ + Γ_k U`.
//! For p = 2 this gives the mpQP `1/2 U'HU + θ'F U` with `H = 2(Γ'Q̄Γ + R̄)`, `F = 2Φ'Q̄Γ`.
//! For p = 1, ∞ epigraph variables `t` turn it into an mpLP (eq. (10.8)-(10.10)), solved
//! with a unique optimiser by the regulariser of [`crate::mpc::mpqp::Mplp`].
//!
//! Problem files: see [`RawProblem`]; every field is checked, unknown fields are refused, and
//! every error names the problem.

use std::path::Path;

use nalgebra::{DMatrix, DVector};
use serde::{Deserialize, Serialize};

use super::error::{MpcError, Result};
use super::lqr;
use super::mpqp::{Mplp, Mpqp};
use super::polytope::Polytope;

/// The norm of the stage and terminal costs.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize, Serialize)]
pub enum Norm {
    #[serde(rename = "1")]
    One,
    #[serde(rename = "2")]
    Two,
    #[serde(rename = "inf")]
    Inf,
}

/// The terminal ingredients.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize, Serialize)]
#[serde(rename_all = "lowercase")]
pub(crate) enum TerminalKind {
    /// No terminal set; penalty `P` as given (default `Q`).
    None,
    /// The maximal LQR-invariant set under the constraints, with the Riccati penalty.
    Lqr,
    /// The set `[terminal_set]` of the file; penalty `P` as given (default `Q`).
    Given,
    /// The maximal robust control invariant set `C_∞` inside `X ∩ [terminal_set]` under the
    /// disturbance `[invariant_disturbance]` (default `[disturbance]`): from every state of
    /// it some input keeps the next state in it for every disturbance (see
    /// [`crate::mpc::invariant`]). Penalty `P` as given (default `Q`).
    #[serde(rename = "robust_invariant")]
    RobustInvariant,
}

/// An unknown disturbance `x+ = A x + B u + E d` with `d` in the box `[min, max]`.
#[derive(Debug, Clone, PartialEq, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub(crate) struct RawDisturbance {
    pub(crate) E: Vec<Vec<f64>>,
    pub(crate) min: Vec<f64>,
    pub(crate) max: Vec<f64>,
}

/// A validated [`RawDisturbance`]: `E` is `n x n_d`, `lo <= hi` entry by entry.
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct Disturbance {
    pub(crate) E: DMatrix<f64>,
    pub(crate) lo: Vec<f64>,
    pub(crate) hi: Vec<f64>,
}

impl Disturbance {
    /// The corners of the box, in a fixed order (bit `j` of the index picks `hi[j]`).
    pub(crate) fn vertices(&self) -> Vec<DVector<f64>> {
        let nd = self.lo.len();
        (0..1usize << nd)
            .map(|k| {
                DVector::from_fn(nd, |j, _| {
                    if k >> j & 1 == 1 {
                        self.hi[j]
                    } else {
                        self.lo[j]
                    }
                })
            })
            .collect()
    }
}

/// A set of the file: a box (`min`, `max`), half-spaces (`A x <= b`), or both (intersected).
#[derive(Debug, Clone, Default, PartialEq, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub(crate) struct RawSet {
    pub(crate) min: Option<Vec<f64>>,
    pub(crate) max: Option<Vec<f64>>,
    pub(crate) A: Option<Vec<Vec<f64>>>,
    pub(crate) b: Option<Vec<f64>>,
}

/// A problem file as written (first stage: close to the file).
#[derive(Debug, Clone, PartialEq, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct RawProblem {
    pub name: String,
    pub(crate) A: Vec<Vec<f64>>,
    pub(crate) B: Vec<Vec<f64>>,
    pub horizon: usize,
    pub(crate) norm: Norm,
    pub(crate) Q: Vec<Vec<f64>>,
    pub(crate) R: Vec<Vec<f64>>,
    /// Terminal penalty; default `Q` (ignored with `terminal = "lqr"`, which uses Riccati's).
    pub(crate) P: Option<Vec<Vec<f64>>>,
    pub(crate) terminal: TerminalKind,
    pub(crate) x: RawSet,
    pub(crate) u: RawSet,
    pub(crate) terminal_set: Option<RawSet>,
    /// Regulariser `ρ` of the 1-/∞-norm mpLP (default [`DEFAULT_RHO`]).
    pub(crate) regularization: Option<f64>,
    /// Known constant disturbance `x+ = A x + B u + E w̄` (the saccade model of (6.3)):
    /// `w̄` becomes part of the parameter, `θ = (x_0, w̄)`, over the set `[w]`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub(crate) E: Option<Vec<Vec<f64>>>,
    /// The values of `w̄` the table covers (bounded); needed with `E`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub(crate) w: Option<RawSet>,
    /// Unknown bounded disturbance: the problem becomes the closed-loop min-max MPC of the
    /// seed's smooth pursuit (6.2): constraints for every disturbance sequence, worst-case
    /// cost, inputs that may react to the disturbances seen so far (norm 1 or ∞ only).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub(crate) disturbance: Option<RawDisturbance>,
    /// The disturbance of `terminal = "robust_invariant"` when it is not `[disturbance]`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub(crate) invariant_disturbance: Option<RawDisturbance>,
    /// How the explicit solution is computed (default: [`Method::Batch`] for a nominal
    /// problem, [`Method::Dp`] for the min-max problem, whose batch form is its oracle).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub(crate) method: Option<Method>,
}

/// How a problem is solved explicitly; both are exact and give an optimal first input.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize, Serialize)]
#[serde(rename_all = "lowercase")]
pub(crate) enum Method {
    /// One mpQP / mpLP over the whole input sequence (condensed, BBM 2017 ch. 10-11).
    Batch,
    /// Dynamic programming, one small mpLP per stage with the convex piecewise-affine
    /// cost-to-go as a maximum of affine pieces (1- and ∞-norm only; see
    /// [`crate::mpc::minmax::solve_dp`]). The stage LPs have a few variables where the
    /// batch LP has `3 N`, which keeps the exploration's degenerate points small.
    Dp,
}

/// Default regulariser of the 1-/∞-norm problems: small enough that the LP cost moves by
/// far less than 1e-6 relative on problems scaled to units of order one.
pub(crate) const DEFAULT_RHO: f64 = 1e-7;

/// A validated MPC problem (second stage: what the generator uses).
#[derive(Debug, Clone)]
pub struct MpcProblem {
    pub(crate) name: String,
    pub A: DMatrix<f64>,
    pub B: DMatrix<f64>,
    pub N: usize,
    pub norm: Norm,
    pub Q: DMatrix<f64>,
    pub R: DMatrix<f64>,
    pub P: DMatrix<f64>,
    pub X: Polytope,
    pub U: Polytope,
    pub X_f: Option<Polytope>,
    pub rho: f64,
    /// `n x n_w` (`n_w = 0` without a disturbance parameter).
    pub E: DMatrix<f64>,
    /// The set of `w̄` (dimension `n_w`).
    pub(crate) W: Polytope,
    /// The unknown disturbance of the min-max problem, if any.
    pub(crate) disturbance: Option<Disturbance>,
    /// How the explicit solution is computed (resolved default of [`RawProblem::method`]).
    pub(crate) method: Method,
}

/// The multi-parametric program of a problem.
#[derive(Debug, Clone)]
pub enum Condensed {
    Qp(Mpqp),
    Lp(Mplp),
}

impl Condensed {
    /// The mpQP actually solved (for an mpLP, the regularised one).
    pub fn mpqp(&self, rho: f64) -> Result<Mpqp> {
        match self {
            Condensed::Qp(q) => Ok(q.clone()),
            Condensed::Lp(l) => l.regularized(rho),
        }
    }
}

fn err(name: &str, message: impl Into<String>) -> MpcError {
    MpcError::Problem {
        name: name.to_string(),
        message: message.into(),
    }
}

fn matrix(
    name: &str,
    what: &str,
    rows: &[Vec<f64>],
    shape: (usize, usize),
) -> Result<DMatrix<f64>> {
    if rows.len() != shape.0 || rows.iter().any(|r| r.len() != shape.1) {
        return Err(err(
            name,
            format!(
                "{what} must be {}x{} (a list of {} rows of {})",
                shape.0, shape.1, shape.0, shape.1
            ),
        ));
    }
    if rows.iter().flatten().any(|v| !v.is_finite()) {
        return Err(err(name, format!("{what} has a non-finite entry")));
    }
    Ok(DMatrix::from_fn(shape.0, shape.1, |i, j| rows[i][j]))
}

fn disturbance(name: &str, what: &str, raw: &RawDisturbance, n: usize) -> Result<Disturbance> {
    let nd = raw.E.first().map_or(0, Vec::len);
    if nd == 0 {
        return Err(err(name, format!("{what}.E needs at least one column")));
    }
    let E = matrix(name, &format!("{what}.E"), &raw.E, (n, nd))?;
    if raw.min.len() != nd || raw.max.len() != nd {
        return Err(err(
            name,
            format!("{what}.min and {what}.max need {nd} entries each (the columns of E)"),
        ));
    }
    if raw
        .min
        .iter()
        .zip(&raw.max)
        .any(|(l, h)| !(l.is_finite() && h.is_finite() && l <= h))
    {
        return Err(err(
            name,
            format!("{what}.min must be <= {what}.max entry by entry, all finite"),
        ));
    }
    Ok(Disturbance {
        E,
        lo: raw.min.clone(),
        hi: raw.max.clone(),
    })
}

fn set(name: &str, what: &str, raw: &RawSet, n: usize) -> Result<Polytope> {
    let mut p = Polytope::universe(n);
    match (&raw.min, &raw.max) {
        (Some(lo), Some(hi)) => {
            if lo.len() != n || hi.len() != n {
                return Err(err(
                    name,
                    format!("{what}.min and {what}.max need {n} entries each"),
                ));
            }
            if lo.iter().zip(hi).any(|(l, h)| l > h) {
                return Err(err(
                    name,
                    format!("{what}.min must be <= {what}.max entry by entry"),
                ));
            }
            p = Polytope::from_box(lo, hi).map_err(|e| err(name, format!("{what}: {e}")))?;
        }
        (None, None) => {}
        _ => {
            return Err(err(
                name,
                format!("{what} needs both min and max, or neither"),
            ));
        }
    }
    match (&raw.A, &raw.b) {
        (Some(A), Some(b)) => {
            let A = matrix(name, &format!("{what}.A"), A, (b.len(), n))?;
            let h = Polytope::new(A, DVector::from_column_slice(b))
                .map_err(|e| err(name, format!("{what}: {e}")))?;
            p = p
                .intersect(&h)
                .map_err(|e| err(name, format!("{what}: {e}")))?;
        }
        (None, None) => {}
        _ => return Err(err(name, format!("{what} needs both A and b, or neither"))),
    }
    Ok(p)
}

impl MpcProblem {
    /// Reads and validates a problem file.
    pub fn from_file(path: &Path) -> Result<Self> {
        let label = path.display().to_string();
        let text =
            std::fs::read_to_string(path).map_err(|e| err(&label, format!("cannot read: {e}")))?;
        Self::from_toml(&text, &label)
    }

    /// Parses and validates; `label` names the source in errors until the name is known.
    pub fn from_toml(text: &str, label: &str) -> Result<Self> {
        let raw: RawProblem = toml::from_str(text).map_err(|e| err(label, e.to_string()))?;
        Self::from_raw(&raw)
    }

    pub fn from_raw(raw: &RawProblem) -> Result<Self> {
        let name = raw.name.as_str();
        let n = raw.A.len();
        if n == 0 {
            return Err(err(name, "A is empty"));
        }
        let A = matrix(name, "A", &raw.A, (n, n))?;
        let m = raw.B.first().map_or(0, Vec::len);
        if m == 0 {
            return Err(err(name, "B needs at least one column"));
        }
        let B = matrix(name, "B", &raw.B, (n, m))?;
        let Q = matrix(name, "Q", &raw.Q, (raw.Q.len(), n))?;
        let R = matrix(name, "R", &raw.R, (raw.R.len(), m))?;
        if raw.horizon == 0 {
            return Err(err(name, "horizon must be at least 1"));
        }
        let X = set(name, "x", &raw.x, n)?;
        let U = set(name, "u", &raw.u, m)?;
        for (what, s) in [("x", &X), ("u", &U)] {
            if !is_bounded(s).map_err(|e| err(name, e.to_string()))? {
                return Err(err(
                    name,
                    format!(
                        "the {what} constraint set must be bounded (it is the parameter set, or bounds the inputs)"
                    ),
                ));
            }
        }
        let rho = raw.regularization.unwrap_or(DEFAULT_RHO);
        if !(rho > 0.0 && rho.is_finite()) {
            return Err(err(name, "regularization must be positive"));
        }
        let given_P = match &raw.P {
            Some(P) => matrix(name, "P", P, (P.len(), n))?,
            None => Q.clone(),
        };
        if raw.norm == Norm::Two {
            for (what, W) in [("Q", &Q), ("R", &R), ("P", &given_P)] {
                if W.nrows() != W.ncols() || (W - W.transpose()).amax() > 1e-12 * (1.0 + W.amax()) {
                    return Err(err(
                        name,
                        format!("{what} must be square and symmetric for norm = \"2\""),
                    ));
                }
            }
            if R.clone().cholesky().is_none() {
                return Err(err(name, "R must be positive definite for norm = \"2\""));
            }
        }
        let (P, X_f) = match raw.terminal {
            TerminalKind::None => (given_P, None),
            TerminalKind::Given => {
                let t = raw
                    .terminal_set
                    .as_ref()
                    .ok_or_else(|| err(name, "terminal = \"given\" needs a [terminal_set]"))?;
                (given_P, Some(set(name, "terminal_set", t, n)?))
            }
            TerminalKind::RobustInvariant => {
                let d = raw
                    .invariant_disturbance
                    .as_ref()
                    .or(raw.disturbance.as_ref())
                    .ok_or_else(|| {
                        err(
                            name,
                            "terminal = \"robust_invariant\" needs [invariant_disturbance] or [disturbance]",
                        )
                    })?;
                let d = disturbance(name, "invariant_disturbance", d, n)?;
                let within = match &raw.terminal_set {
                    Some(t) => X
                        .intersect(&set(name, "terminal_set", t, n)?)
                        .map_err(|e| err(name, e.to_string()))?,
                    None => X.clone(),
                };
                let C = super::invariant::max_robust_control_invariant(
                    &A, &B, &U, &within, &d.E, &d.lo, &d.hi,
                )
                .map_err(|e| err(name, format!("robust invariant terminal set: {e}")))?;
                (given_P, Some(C))
            }
            TerminalKind::Lqr => {
                if raw.norm != Norm::Two {
                    return Err(err(name, "terminal = \"lqr\" needs norm = \"2\""));
                }
                let l = lqr::dare(&A, &B, &Q, &R).map_err(|e| err(name, e.to_string()))?;
                let C = X
                    .intersect(
                        &U.preimage(&l.K, None)
                            .map_err(|e| err(name, e.to_string()))?,
                    )
                    .map_err(|e| err(name, e.to_string()))?;
                let O = lqr::max_invariant_set(&(&A + &B * &l.K), &C)
                    .map_err(|e| err(name, e.to_string()))?;
                (l.P, Some(O))
            }
        };
        if !matches!(
            raw.terminal,
            TerminalKind::Given | TerminalKind::RobustInvariant
        ) && raw.terminal_set.is_some()
        {
            return Err(err(
                name,
                "[terminal_set] is only read with terminal = \"given\" or \"robust_invariant\"",
            ));
        }
        let disturbance = match &raw.disturbance {
            None => None,
            Some(d) => {
                if raw.norm == Norm::Two {
                    return Err(err(
                        name,
                        "[disturbance] (the min-max problem) needs norm = \"1\" or \"inf\"",
                    ));
                }
                let d = disturbance(name, "disturbance", d, n)?;
                if d.lo.len() > 4 {
                    return Err(err(
                        name,
                        "[disturbance] has more than 4 entries (the scenario tree has 2^n_d branches per step)",
                    ));
                }
                Some(d)
            }
        };
        let (E, W) = match (&raw.E, &raw.w) {
            (None, None) => (DMatrix::zeros(n, 0), Polytope::universe(0)),
            (Some(E), Some(w)) => {
                let nw = E.first().map_or(0, Vec::len);
                if nw == 0 {
                    return Err(err(name, "E needs at least one column"));
                }
                let E = matrix(name, "E", E, (n, nw))?;
                let W = set(name, "w", w, nw)?;
                if !is_bounded(&W).map_err(|e| err(name, e.to_string()))? || W.n_rows() == 0 {
                    return Err(err(name, "the w set must be bounded"));
                }
                (E, W)
            }
            _ => return Err(err(name, "E and [w] go together")),
        };
        let method = match raw.method {
            Some(m) => m,
            None if disturbance.is_some() => Method::Dp,
            None => Method::Batch,
        };
        if method == Method::Dp && raw.norm == Norm::Two {
            return Err(err(
                name,
                "method = \"dp\" needs norm = \"1\" or \"inf\" (the cost-to-go as a maximum of affine pieces)",
            ));
        }
        Ok(Self {
            method,
            E,
            W,
            disturbance,
            name: raw.name.clone(),
            A,
            B,
            N: raw.horizon,
            norm: raw.norm,
            Q,
            R,
            P,
            X,
            U,
            X_f,
            rho,
        })
    }

    pub fn n_x(&self) -> usize {
        self.A.nrows()
    }
    pub fn n_u(&self) -> usize {
        self.B.ncols()
    }
    /// Number of constant-disturbance parameters.
    pub(crate) fn n_w(&self) -> usize {
        self.E.ncols()
    }
    /// Parameter dimension: `θ = (x_0, w̄)`.
    pub(crate) fn n_theta(&self) -> usize {
        self.n_x() + self.n_w()
    }
    /// The parameter set `Θ = X × W`.
    pub fn parameter_set(&self) -> Result<Polytope> {
        self.X.product(&self.W)
    }

    /// `(Φ_k, Γ_k)` for k = 0..N: `x_k = Φ_k θ + Γ_k U` with `θ = (x_0, w̄)`, so
    /// `Φ_k = [A^k, Σ_{j<k} A^j E]`.
    pub(crate) fn prediction(&self) -> Vec<(DMatrix<f64>, DMatrix<f64>)> {
        let (n, m, N) = (self.n_x(), self.n_u(), self.N);
        let nt = self.n_theta();
        let mut out = Vec::with_capacity(N + 1);
        let mut Phi = DMatrix::identity(n, nt);
        let mut Gamma = DMatrix::zeros(n, N * m);
        out.push((Phi.clone(), Gamma.clone()));
        for k in 0..N {
            // x_{k+1} = A x_k + B u_k
            Gamma = &self.A * &Gamma;
            Gamma.view_mut((0, k * m), (n, m)).copy_from(&self.B);
            Phi = &self.A * &Phi;
            // + E w̄ each step
            let mut ew = Phi.columns_mut(n, nt - n);
            ew += &self.E;
            out.push((Phi.clone(), Gamma.clone()));
        }
        out
    }

    /// The multi-parametric program in `θ = x_0` (module doc). The first `N m` entries of the
    /// decision vector are `U = (u_0, ..., u_{N-1})`.
    pub fn condense(&self) -> Result<Condensed> {
        let (m, N) = (self.n_u(), self.N);
        let nt = self.n_theta();
        let nU = N * m;
        let pred = self.prediction();
        // Constraint rows on U alone; the epigraph rows are added below for p = 1, ∞.
        let mut Gr: Vec<DMatrix<f64>> = Vec::new();
        let mut Sr: Vec<DMatrix<f64>> = Vec::new();
        let mut wr: Vec<DVector<f64>> = Vec::new();
        // H_X (Φ_k θ + Γ_k U) <= h_X  ->  H_X Γ_k U <= h_X - H_X Φ_k θ
        let mut state_rows = |P: &Polytope, k: usize| {
            let (Phi, Gamma) = &pred[k];
            Gr.push(P.A() * Gamma);
            Sr.push(-(P.A() * Phi));
            wr.push(P.b().clone());
        };
        for k in 1..=N {
            state_rows(&self.X, k);
        }
        if let Some(T) = &self.X_f {
            state_rows(T, N);
        }
        for k in 0..N {
            let mut g = DMatrix::zeros(self.U.n_rows(), nU);
            g.view_mut((0, k * m), (self.U.n_rows(), m))
                .copy_from(self.U.A());
            Gr.push(g);
            Sr.push(DMatrix::zeros(self.U.n_rows(), nt));
            wr.push(self.U.b().clone());
        }
        match self.norm {
            Norm::Two => {
                let mut H = DMatrix::zeros(nU, nU);
                let mut Ft = DMatrix::zeros(nU, nt);
                for k in 1..=N {
                    let (Phi, Gamma) = &pred[k];
                    let W = if k == N { &self.P } else { &self.Q };
                    H += Gamma.transpose() * W * Gamma * 2.0;
                    Ft += Gamma.transpose() * W * Phi * 2.0;
                }
                for k in 0..N {
                    let mut block = H.view_mut((k * m, k * m), (m, m));
                    block += &self.R * 2.0;
                }
                let (G, S, w) = stack(&Gr, &Sr, &wr, nU, nt);
                Ok(Condensed::Qp(Mpqp::new(
                    H,
                    DVector::zeros(nU),
                    Ft.transpose(),
                    G,
                    w,
                    S,
                    self.parameter_set()?,
                )?))
            }
            Norm::One | Norm::Inf => match &self.disturbance {
                Some(d) => Ok(Condensed::Lp(super::minmax::condense(self, d)?)),
                None => self.condense_lp(&pred, Gr, Sr, wr),
            },
        }
    }

    /// Epigraph form of the 1-/∞-norm cost (BBM 2017, eqs. (10.8)-(10.10)): one `t` per row
    /// of each weight (p = 1) or one `t` per term (p = ∞), `±W y <= t`.
    fn condense_lp(
        &self,
        pred: &[(DMatrix<f64>, DMatrix<f64>)],
        Gr: Vec<DMatrix<f64>>,
        Sr: Vec<DMatrix<f64>>,
        wr: Vec<DVector<f64>>,
    ) -> Result<Condensed> {
        let (m, N) = (self.n_u(), self.N);
        let nt = self.n_theta();
        let nU = N * m;
        // Each cost term: (weight, map from (θ, U) to the weighted vector's argument).
        // y = Φ θ + Γ U for states, y = u_k for inputs.
        let mut terms: Vec<(DMatrix<f64>, DMatrix<f64>, DMatrix<f64>)> = Vec::new();
        for k in 1..=N {
            let (Phi, Gamma) = &pred[k];
            let W = if k == N { &self.P } else { &self.Q };
            terms.push((W * Gamma, W * Phi, W.clone()));
        }
        for k in 0..N {
            let mut sel = DMatrix::zeros(m, nU);
            sel.view_mut((0, k * m), (m, m))
                .copy_from(&DMatrix::identity(m, m));
            terms.push((
                &self.R * sel,
                DMatrix::zeros(self.R.nrows(), nt),
                self.R.clone(),
            ));
        }
        let n_t: usize = match self.norm {
            Norm::One => terms.iter().map(|t| t.0.nrows()).sum(),
            _ => terms.len(),
        };
        let nz = nU + n_t;
        let widen = |g: &DMatrix<f64>| {
            let mut w = DMatrix::zeros(g.nrows(), nz);
            w.view_mut((0, 0), (g.nrows(), nU)).copy_from(g);
            w
        };
        let mut G: Vec<DMatrix<f64>> = Gr.iter().map(widen).collect();
        let mut S = Sr;
        let mut w = wr;
        let mut t0 = nU;
        for (WG, WPhi, _) in &terms {
            let r = WG.nrows();
            for sign in [1.0, -1.0] {
                // ±(WG U + WΦ θ) - t <= 0  ->  ±WG U - t <= ∓WΦ θ
                let mut g = DMatrix::zeros(r, nz);
                g.view_mut((0, 0), (r, nU)).copy_from(&(WG * sign));
                for i in 0..r {
                    let col = if self.norm == Norm::One { t0 + i } else { t0 };
                    g[(i, col)] = -1.0;
                }
                G.push(g);
                S.push(-(WPhi * sign));
                w.push(DVector::zeros(r));
            }
            t0 += if self.norm == Norm::One { r } else { 1 };
        }
        let (G, S, w) = stack(&G, &S, &w, nz, nt);
        let mut c = DVector::zeros(nz);
        c.rows_mut(nU, n_t).fill(1.0);
        Ok(Condensed::Lp(Mplp {
            c,
            C: DMatrix::zeros(nt, nz),
            G,
            w,
            S,
            Theta: self.parameter_set()?,
        }))
    }

    /// Simulates `U` from `x_0`: the cost of the problem (including `ℓ(x_0, ·)`'s state part)
    /// and the largest constraint violation (<= 0 when feasible). An oracle independent of
    /// the condensed matrices.
    ///
    /// `theta` is `(x_0, w̄)`; `w̄` is applied at every step.
    pub fn simulate(&self, theta: &DVector<f64>, U: &[f64]) -> (f64, f64) {
        let (m, N) = (self.n_u(), self.N);
        let x0 = theta.rows(0, self.n_x()).into_owned();
        let wbar = theta.rows(self.n_x(), self.n_w()).into_owned();
        let norm = |v: DVector<f64>| match self.norm {
            Norm::One => v.iter().map(|x| x.abs()).sum::<f64>(),
            Norm::Inf => v.amax(),
            Norm::Two => 0.0,
        };
        let stage = |W: &DMatrix<f64>, y: &DVector<f64>| match self.norm {
            Norm::Two => y.dot(&(W * y)),
            _ => norm(W * y),
        };
        let mut x = x0.clone();
        let mut cost = 0.0;
        let mut viol = self.X.max_violation(&x);
        for k in 0..N {
            let u = DVector::from_column_slice(&U[k * m..(k + 1) * m]);
            cost += stage(&self.Q, &x) + stage(&self.R, &u);
            viol = viol.max(self.U.max_violation(&u));
            x = &self.A * &x + &self.B * &u + &self.E * &wbar;
            viol = viol.max(self.X.max_violation(&x));
        }
        cost += stage(&self.P, &x);
        if let Some(T) = &self.X_f {
            viol = viol.max(T.max_violation(&x));
        }
        (cost, viol)
    }
}

fn stack(
    G: &[DMatrix<f64>],
    S: &[DMatrix<f64>],
    w: &[DVector<f64>],
    nz: usize,
    nt: usize,
) -> (DMatrix<f64>, DMatrix<f64>, DVector<f64>) {
    let rows: usize = G.iter().map(|g| g.nrows()).sum();
    let mut Gs = DMatrix::zeros(rows, nz);
    let mut Ss = DMatrix::zeros(rows, nt);
    let mut ws = DVector::zeros(rows);
    let mut r = 0;
    for ((g, s), b) in G.iter().zip(S).zip(w) {
        Gs.view_mut((r, 0), (g.nrows(), nz)).copy_from(g);
        Ss.view_mut((r, 0), (g.nrows(), nt)).copy_from(s);
        ws.rows_mut(r, g.nrows()).copy_from(b);
        r += g.nrows();
    }
    (Gs, Ss, ws)
}

fn is_bounded(p: &Polytope) -> Result<bool> {
    for i in 0..p.dim() {
        for s in [1.0, -1.0] {
            let mut a = DVector::zeros(p.dim());
            a[i] = s;
            if p.support(&a)?.is_none() {
                return Ok(false);
            }
        }
    }
    Ok(true)
}

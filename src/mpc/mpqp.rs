//! Exact multi-parametric quadratic (and, as the limit of a regulariser, linear) programming.
//!
//! Problem (notation of Bemporad, Morari, Dua, Pistikopoulos 2002, eq. (9), with the linear
//! term of Tøndel, Johansen, Bemporad 2003):
//!
//! ```text
//! J*(θ) = min_z 1/2 z'Hz + (f + F'θ)'z   s.t.  G z <= w + S θ,   θ ∈ Θ
//! ```
//!
//! with `H ≻ 0`, so the optimiser `z*(θ)` is unique, continuous and piecewise affine over a
//! polyhedral partition of the feasible parameter set (BMDP 2002, Theorem 2).
//!
//! # Method: combinatorial active-set enumeration (Gupta, Bhartiya, Nataraj 2011)
//!
//! For an active set `𝒜` whose rows `G_𝒜` are linearly independent (LICQ), the KKT conditions
//! `H z + f + F'θ + G_𝒜'λ = 0`, `G_𝒜 z = w_𝒜 + S_𝒜 θ` give (BMDP 2002, eqs. (13)-(15))
//!
//! ```text
//! λ(θ) = -(G_𝒜 H⁻¹ G_𝒜')⁻¹ (w_𝒜 + S_𝒜 θ + G_𝒜 H⁻¹ (f + F'θ))
//! z(θ) = -H⁻¹ (f + F'θ + G_𝒜' λ(θ))
//! ```
//!
//! and the critical region `CR_𝒜 = { θ ∈ Θ : λ(θ) >= 0, G_ℐ z(θ) <= w_ℐ + S_ℐ θ }`
//! (eq. (16)). Every candidate set is enumerated by size, and two exact facts prune the tree:
//! if no `(z, θ)` satisfies `G_𝒜 z = w_𝒜 + S_𝒜 θ, G z <= w + S θ, θ ∈ Θ` (an LP), no superset
//! is feasible either; if `G_𝒜` violates LICQ, so does every superset. There is no stepping
//! across facets, so no region can be missed however thin it is; regions whose Chebyshev
//! radius is below [`tol::FULL_DIM`] are lower-dimensional and discarded.
//!
//! Degeneracy: when LICQ fails on a full-dimensional set (primal degeneracy), the multiplier
//! set has vertices supported on independent rows, so independent subsets still cover it;
//! their regions carry the same (unique) optimiser and may overlap, which makes the law
//! single-valued anyway. A region found twice with the same law is kept once.
//! Rows that can never be active (redundant in the joint `(z, θ)` space) are removed first.
//!
//! # Method: geometric exploration with exact facet crossing ([`Method::Geometric`], default)
//!
//! Enumeration is exhaustive but visits far more active sets than there are regions (over a
//! million for a 1-norm MPC with N = 3). The default explores region by region instead, like
//! Tøndel, Johansen, Bemporad (2003), but without stepping an ε across facets:
//! - a facet `F` of a region is covered piece by piece: take the Chebyshev centre `θ_f` of an
//!   uncovered piece (ball inside the facet's hyperplane), solve the QP at `θ_f`, and let `T`
//!   be the rows tight there and `𝒮 ⊆ T` those with a positive multiplier. Every region
//!   containing `θ_f` has its active set between `𝒮` and `T` (continuity of the optimiser,
//!   and of the multipliers where LICQ holds), so the neighbours at `θ_f` are found by
//!   computing the critical regions of the independent sets `𝒮 ⊆ 𝒜 ⊆ T` (all subsets of `T`
//!   if that finds nothing new); each neighbour is subtracted from the piece, and the
//!   remaining pieces are treated the same way;
//! - a piece with no neighbour is on the boundary of the feasible parameter set, which is
//!   checked exactly: the LP `max t s.t. G z <= w + S (θ_f + t a), θ_f + t a ∈ Θ, t <= 1`
//!   (`a` the facet's outward normal) must have `t* = 0`, otherwise a region was missed and
//!   the generator reports it as an error rather than leaving a hole.
//!
//! - where the multipliers at `θ_f` still leave no neighbour, the optimiser a step of
//!   1e-5 across the facet (for an mpLP the least-norm LP optimiser: an LP for the cost,
//!   then `min |z|²` on the optimal face) names the rows tight on the far side, and the
//!   independent subsets of the rows tight on both sides are tried (`regions_across`).
//!
//! # Laws by QR, and mpLPs in the limit ρ -> 0+
//!
//! Each active set's law comes from a thin QR factorisation of its rows (in the metric of
//! `H`), never from the normal equations `G_𝒜 H⁻¹ G_𝒜'`. For an mpLP the regularised
//! problem `H = ρ I` is not solved at ρ = 1e-7 but in the limit (see [`ActiveLaw`]): the
//! optimiser is the least-norm LP optimiser `G_𝒜⁺ b_𝒜(θ)`, and the multipliers split into
//! the LP's own `λ₀` and the tie-breaking `λ₁`, both of order one. Formed at ρ = 1e-7, the
//! normal equations multiplied rounding of `λ₀` by `1/ρ`: facets moved by 1e-7..1e-6, the
//! laws missed their own active rows by as much, and the exploration misidentified
//! neighbours (tests/mpc_regression.rs).
//!
//! It is an invariant of [`MpqpSolution`] that every region is full-dimensional, in minimal
//! H-representation, and carries `z(θ) = Z θ + ζ` valid (optimal) on all of it.

use std::collections::HashSet;

use nalgebra::{DMatrix, DVector};

use super::error::{MpcError, Result, check_dim, check_finite};
use super::polytope::{Chebyshev, Polytope, tol};
use super::solve::{Outcome, Problem, solve};

/// The mpQP data; see the module doc for the problem.
#[derive(Debug, Clone)]
pub struct Mpqp {
    pub(crate) H: DMatrix<f64>,
    pub(crate) f: DVector<f64>,
    /// `n_θ x n_z`: the linear term is `(f + F'θ)'z`.
    pub(crate) F: DMatrix<f64>,
    pub G: DMatrix<f64>,
    pub w: DVector<f64>,
    pub S: DMatrix<f64>,
    /// The parameter set (bounded: it is where the partition is computed).
    pub(crate) Theta: Polytope,
    /// `H = ρ I` is the regulariser of an mpLP ([`Mplp::regularized`]): the laws are those of
    /// the limit `ρ -> 0+`, the least-norm LP optimiser, computed without `1/ρ` (see
    /// [`ActiveLaw`]). The partition is the same as for any `ρ` below the exact-regularisation
    /// threshold (Mangasarian and Meyer 1979), but no quantity of order `1/ρ` is ever formed.
    pub(crate) lp_limit: bool,
}

/// One critical region and its affine optimiser.
#[derive(Debug, Clone)]
pub struct Region {
    /// Where the law holds, minimal H-representation.
    pub polytope: Polytope,
    /// Active rows, as indices into the caller's `G`.
    pub active: Vec<usize>,
    /// `z*(θ) = Z θ + ζ`.
    pub(crate) Z: DMatrix<f64>,
    pub(crate) zeta: DVector<f64>,
}

impl Region {
    pub fn z(&self, theta: &DVector<f64>) -> DVector<f64> {
        &self.Z * theta + &self.zeta
    }
}

/// Counts that say how much work the enumeration did.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct Stats {
    /// Rows of `G` left after removing those that can never be active.
    pub(crate) rows_kept: usize,
    /// Active sets for which the feasibility LP was solved.
    pub(crate) candidates: usize,
    /// Of those, the feasible ones.
    pub(crate) feasible: usize,
}

/// How the critical regions are found (both exact; see the module doc).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Method {
    /// Every independent feasible active set, by size: simple, exhaustive, exponential in the
    /// number of variables (minutes for the small 1-norm MPC problems).
    Combinatorial,
    /// Region to region across facets, with the neighbours found exactly at facet points.
    Geometric,
}

/// The explicit solution.
#[derive(Debug, Clone)]
pub struct MpqpSolution {
    pub regions: Vec<Region>,
    pub stats: Stats,
}

impl MpqpSolution {
    /// The first region holding `θ` and `z*(θ)` there, by linear scan (for tests; the online
    /// evaluation uses [`crate::mpc::locate`]).
    pub fn evaluate(&self, theta: &DVector<f64>) -> Option<(usize, DVector<f64>)> {
        // Strictly inside first, then within the membership slack (as the online tree).
        self.regions
            .iter()
            .position(|r| r.polytope.max_violation(theta) <= 1e-12)
            .or_else(|| self.regions.iter().position(|r| r.polytope.contains(theta)))
            .map(|i| (i, self.regions[i].z(theta)))
    }
}

impl Mpqp {
    /// Checks sizes, finiteness, symmetry and positive definiteness of `H`.
    pub fn new(
        H: DMatrix<f64>,
        f: DVector<f64>,
        F: DMatrix<f64>,
        G: DMatrix<f64>,
        w: DVector<f64>,
        S: DMatrix<f64>,
        Theta: Polytope,
    ) -> Result<Self> {
        let nz = f.len();
        let nt = Theta.dim();
        check_dim("H rows", nz, H.nrows())?;
        check_dim("H columns", nz, H.ncols())?;
        check_dim("F rows (n_theta)", nt, F.nrows())?;
        check_dim("F columns (n_z)", nz, F.ncols())?;
        check_dim("G columns", nz, G.ncols())?;
        check_dim("w length", G.nrows(), w.len())?;
        check_dim("S rows", G.nrows(), S.nrows())?;
        check_dim("S columns", nt, S.ncols())?;
        for (what, M) in [("H", &H), ("F", &F), ("G", &G), ("S", &S)] {
            check_finite(what, M.iter())?;
        }
        check_finite("f", f.iter())?;
        check_finite("w", w.iter())?;
        let asym = (&H - H.transpose()).amax();
        if asym > 1e-9 * (1.0 + H.amax()) || H.clone().cholesky().is_none() {
            return Err(MpcError::NotPositiveDefinite {
                what: "mpQP Hessian H",
            });
        }
        Ok(Self {
            H,
            f,
            F,
            G,
            w,
            S,
            Theta,
            lp_limit: false,
        })
    }

    pub(crate) fn n_z(&self) -> usize {
        self.f.len()
    }
    pub(crate) fn n_theta(&self) -> usize {
        self.Theta.dim()
    }

    /// The QP at one parameter, solved online by clarabel (the oracle of the tests and the
    /// baseline of the benchmarks).
    pub fn solve_at(&self, theta: &DVector<f64>) -> Result<Outcome> {
        check_dim("theta", self.n_theta(), theta.len())?;
        let q = &self.f + self.F.transpose() * theta;
        let b = &self.w + &self.S * theta;
        solve(Problem {
            P: Some(&self.H),
            q: &q,
            A_in: &self.G,
            b_in: &b,
            eq: None,
        })
    }

    /// The cost `1/2 z'Hz + (f + F'θ)'z`.
    pub fn cost(&self, z: &DVector<f64>, theta: &DVector<f64>) -> f64 {
        0.5 * z.dot(&(&self.H * z)) + (&self.f + self.F.transpose() * theta).dot(z)
    }

    /// The explicit solution by [`Method::Geometric`] (module doc), falling back to
    /// [`Method::Combinatorial`] (exact, much slower) if the exploration meets a degenerate
    /// point it cannot resolve; the fallback is logged as a warning.
    pub fn solve(&self) -> Result<MpqpSolution> {
        match self.solve_with(Method::Geometric) {
            Err(MpcError::Exploration { reason, theta }) => {
                tracing::warn!(
                    reason,
                    ?theta,
                    "mpQP exploration stopped; falling back to the exhaustive enumeration"
                );
                self.solve_with(Method::Combinatorial)
            }
            other => other,
        }
    }

    /// The explicit solution by the chosen method.
    pub fn solve_with(&self, method: Method) -> Result<MpqpSolution> {
        let prepared = Prepared::new(self)?;
        match method {
            Method::Combinatorial => prepared.enumerate(),
            Method::Geometric => prepared.explore(),
        }
    }
}

/// The problem after normalising rows, moving `z`-free rows into `Θ` and dropping rows that
/// can never be active.
struct Prepared<'a> {
    p: &'a Mpqp,
    /// `L⁻¹` of the Cholesky factor `H = L L'` (unused in the LP limit).
    Linv: DMatrix<f64>,
    G: DMatrix<f64>,
    w: DVector<f64>,
    S: DMatrix<f64>,
    /// Index of each kept row in the caller's `G`.
    origin: Vec<usize>,
    Theta: Polytope,
    /// Bounding box of `Θ`, for the exact interval screen of candidate regions.
    theta_box: (Vec<f64>, Vec<f64>),
}

impl<'a> Prepared<'a> {
    fn new(p: &'a Mpqp) -> Result<Self> {
        let (nz, nt) = (p.n_z(), p.n_theta());
        let Lc =
            p.H.clone()
                .cholesky()
                .ok_or(MpcError::NotPositiveDefinite {
                    what: "mpQP Hessian H",
                })?
                .unpack();
        let Linv = Lc
            .solve_lower_triangular(&DMatrix::identity(nz, nz))
            .ok_or(MpcError::NotPositiveDefinite {
                what: "mpQP Hessian H",
            })?;
        // Normalise each row of [G, -S | w] by the norm of [G, -S]; rows without z go to Θ.
        let mut theta_rows = Vec::new();
        let mut rows = Vec::new();
        for i in 0..p.G.nrows() {
            let gz = p.G.row(i).norm();
            let n = (gz * gz + p.S.row(i).norm_squared()).sqrt();
            if gz <= tol::ZERO_COEFF * n.max(1.0) {
                theta_rows.push(i);
            } else {
                rows.push((i, n));
            }
        }
        let mut Theta = p.Theta.clone();
        if !theta_rows.is_empty() {
            let mut A = DMatrix::zeros(theta_rows.len(), nt);
            let mut b = DVector::zeros(theta_rows.len());
            for (k, &i) in theta_rows.iter().enumerate() {
                A.set_row(k, &(-p.S.row(i)));
                b[k] = p.w[i];
            }
            Theta = Theta.intersect(&Polytope::new(A, b)?)?;
        }
        let Theta = Theta.minimal()?;
        let theta_box = Theta.bounding_box()?;
        let m = rows.len();
        let mut G = DMatrix::zeros(m, nz);
        let mut S = DMatrix::zeros(m, nt);
        let mut w = DVector::zeros(m);
        for (k, &(i, n)) in rows.iter().enumerate() {
            G.set_row(k, &(p.G.row(i) / n));
            S.set_row(k, &(p.S.row(i) / n));
            w[k] = p.w[i] / n;
        }
        let mut me = Self {
            p,
            Linv,
            G,
            w,
            S,
            origin: rows.iter().map(|r| r.0).collect(),
            Theta,
            theta_box,
        };
        me.drop_never_active()?;
        Ok(me)
    }

    /// Joint `(z, θ)` rows: `[G, -S] (z, θ) <= w` and `[0, A_Θ] (z, θ) <= b_Θ`.
    fn joint(&self, skip: Option<usize>, keep: &[bool]) -> (DMatrix<f64>, DVector<f64>) {
        let (nz, nt) = (self.G.ncols(), self.S.ncols());
        let idx: Vec<usize> = (0..self.G.nrows())
            .filter(|&i| keep[i] && Some(i) != skip)
            .collect();
        let mt = self.Theta.n_rows();
        let mut A = DMatrix::zeros(idx.len() + mt, nz + nt);
        let mut b = DVector::zeros(idx.len() + mt);
        for (k, &i) in idx.iter().enumerate() {
            A.view_mut((k, 0), (1, nz)).copy_from(&self.G.row(i));
            A.view_mut((k, nz), (1, nt)).copy_from(&(-self.S.row(i)));
            b[k] = self.w[i];
        }
        A.view_mut((idx.len(), nz), (mt, nt))
            .copy_from(self.Theta.A());
        b.rows_mut(idx.len(), mt).copy_from(self.Theta.b());
        (A, b)
    }

    /// Removes rows redundant in the joint space: they hold strictly whenever the others do,
    /// so they are inactive at every feasible point and never enter an active set.
    fn drop_never_active(&mut self) -> Result<()> {
        let (nz, nt) = (self.G.ncols(), self.S.ncols());
        let m = self.G.nrows();
        let mut keep = vec![true; m];
        for i in 0..m {
            let (mut A, mut b) = self.joint(Some(i), &keep);
            let r = A.nrows();
            A = A.insert_row(r, 0.0);
            b = b.insert_row(r, self.w[i] + 1.0);
            let mut c = DVector::zeros(nz + nt);
            for j in 0..nz {
                A[(r, j)] = self.G[(i, j)];
                c[j] = -self.G[(i, j)];
            }
            for j in 0..nt {
                A[(r, nz + j)] = -self.S[(i, j)];
                c[nz + j] = self.S[(i, j)];
            }
            if let Outcome::Optimal { objective, .. } = super::solve::lp(&c, &A, &b)? {
                // Row redundant when its maximum over the others stays (almost) below w_i;
                // "almost" may only drop rows that touch but never cut: those are weakly
                // active at most, and the remaining rows describe the same set.
                if -objective <= self.w[i] + tol::REDUNDANT {
                    keep[i] = false;
                }
            }
        }
        let idx: Vec<usize> = (0..m).filter(|&i| keep[i]).collect();
        self.G = self.G.select_rows(idx.iter());
        self.S = self.S.select_rows(idx.iter());
        self.w = self.w.select_rows(idx.iter());
        self.origin = idx.iter().map(|&i| self.origin[i]).collect();
        Ok(())
    }

    /// LICQ: the rows `G_𝒜` are linearly independent.
    fn licq(&self, set: &[usize]) -> bool {
        let GA = self.G.select_rows(set.iter());
        let sv = GA.singular_values();
        let max = sv.max();
        sv.min() > 1e-9 * max.max(1.0)
    }

    /// Is there `(z, θ)` with `G_𝒜 z = w_𝒜 + S_𝒜 θ`, `G z <= w + S θ`, `θ ∈ Θ`?
    fn feasible(&self, set: &[usize]) -> Result<bool> {
        let keep = vec![true; self.G.nrows()];
        let (A, b) = self.joint(None, &keep);
        let n = A.ncols();
        let mut Aeq = DMatrix::zeros(set.len(), n);
        let mut beq = DVector::zeros(set.len());
        for (k, &i) in set.iter().enumerate() {
            Aeq.set_row(k, &A.row(i));
            beq[k] = b[i];
        }
        let c = DVector::zeros(n);
        Ok(
            match solve(Problem {
                P: None,
                q: &c,
                A_in: &A,
                b_in: &b,
                eq: Some((&Aeq, &beq)),
            })? {
                Outcome::Optimal { .. } | Outcome::Unbounded => true,
                Outcome::Infeasible => false,
                // Keeping a doubtful set only costs time (its region is tested exactly below);
                // pruning it could lose regions.
                Outcome::Failed(_) => true,
            },
        )
    }

    /// The critical region of an independent active set (module doc), if full-dimensional.
    fn region(&self, set: &[usize]) -> Result<Option<Region>> {
        self.region_holding(set, None)
    }

    /// [`Self::region`], but `None` at once (before any LP) if the region misses `at`.
    fn region_holding(&self, set: &[usize], at: Option<&DVector<f64>>) -> Result<Option<Region>> {
        let (nz, nt) = (self.G.ncols(), self.S.ncols());
        let Some(law) = self.active_law(set) else {
            return Ok(None);
        };
        // λ(θ) >= 0 (eq. (16)), one row per active row (module doc of [`ActiveLaw`]).
        let mut dual_rows: Vec<(DVector<f64>, f64)> = Vec::new();
        for i in 0..set.len() {
            let (Lrow, l) = law.dual_row(i);
            if Lrow.amax() <= tol::ZERO_COEFF * (1.0 + l.abs()) {
                if l < -DUAL_ZERO * law.dual_scale {
                    return Ok(None); // a negative constant multiplier: no region
                }
                continue; // a positive constant multiplier: the row always holds
            }
            dual_rows.push((-Lrow, l));
        }
        let (Z, zeta) = (law.Z, law.zeta);
        let inactive: Vec<usize> = (0..self.G.nrows()).filter(|i| !set.contains(i)).collect();
        let n_lam = dual_rows.len();
        let rows = n_lam + inactive.len() + self.Theta.n_rows();
        let mut A = DMatrix::zeros(rows, nt);
        let mut b = DVector::zeros(rows);
        for (k, (a, c)) in dual_rows.iter().enumerate() {
            A.set_row(k, &a.transpose());
            b[k] = *c;
        }
        // G_ℐ (Z θ + ζ) <= w_ℐ + S_ℐ θ  ->  (G_ℐ Z - S_ℐ) θ <= w_ℐ - G_ℐ ζ
        for (k, &i) in inactive.iter().enumerate() {
            let g = self.G.row(i);
            A.set_row(n_lam + k, &(g * &Z - self.S.row(i)));
            b[n_lam + k] = self.w[i] - g.dot(&zeta.transpose());
        }
        let off = n_lam + inactive.len();
        A.rows_mut(off, self.Theta.n_rows())
            .copy_from(self.Theta.A());
        b.rows_mut(off, self.Theta.n_rows())
            .copy_from(self.Theta.b());
        if let Some(theta) = at {
            // Cheap exact screen: the row-normalised violation at the point.
            for i in 0..A.nrows() {
                let v = A.row(i).transpose().dot(theta) - b[i];
                if v > HOLDS * A.row(i).norm().max(1e-300) && v > 0.0 {
                    return Ok(None);
                }
            }
        }
        // The Θ rows are kept by the screen unless implied by the box, so `cr ⊆ Θ` still.
        let Some(cr) = Polytope::new(A, b)?.screen_with_box(&self.theta_box.0, &self.theta_box.1)
        else {
            return Ok(None);
        };
        match cr.chebyshev()? {
            Chebyshev::Ball { radius, .. } if radius > tol::FULL_DIM => {}
            Chebyshev::Unbounded => {
                return Err(MpcError::Unbounded {
                    what: "parameter set Θ",
                });
            }
            _ => return Ok(None),
        }
        let _ = nz;
        Ok(Some(Region {
            polytope: cr.minimal()?,
            active: set.iter().map(|&i| self.origin[i]).collect(),
            Z,
            zeta,
        }))
    }

    fn enumerate(&self) -> Result<MpqpSolution> {
        let m = self.G.nrows();
        let nz = self.G.ncols();
        let mut stats = Stats {
            rows_kept: m,
            ..Stats::default()
        };
        let mut regions: Vec<Region> = Vec::new();
        stats.candidates += 1;
        if !self.feasible(&[])? {
            return Ok(MpqpSolution { regions, stats });
        }
        stats.feasible += 1;
        if let Some(r) = self.region(&[])? {
            regions.push(r);
        }
        let mut level: Vec<Vec<usize>> = vec![Vec::new()];
        let mut known: HashSet<Vec<usize>> = level.iter().cloned().collect();
        for k in 1..=nz.min(m) {
            let mut next = Vec::new();
            for set in &level {
                let start = set.last().map_or(0, |&l| l + 1);
                for j in start..m {
                    let mut cand = set.clone();
                    cand.push(j);
                    // Every (k-1)-subset must be feasible and independent (Gupta et al. 2011).
                    let subsets_ok = (0..k - 1).all(|drop| {
                        let mut s = cand.clone();
                        s.remove(drop);
                        known.contains(&s)
                    });
                    if !subsets_ok || !self.licq(&cand) {
                        continue;
                    }
                    stats.candidates += 1;
                    if !self.feasible(&cand)? {
                        continue;
                    }
                    stats.feasible += 1;
                    if let Some(r) = self.region(&cand)? {
                        push_unless_duplicate(&mut regions, r)?;
                    }
                    next.push(cand);
                }
            }
            if next.is_empty() {
                break;
            }
            known = next.iter().cloned().collect();
            level = next;
        }
        Ok(MpqpSolution { regions, stats })
    }
}

/// Keeps one copy of a region found again with the same law (weakly active rows).
fn push_unless_duplicate(regions: &mut Vec<Region>, r: Region) -> Result<()> {
    for q in regions.iter() {
        let same_law = (&q.Z - &r.Z).amax() <= 1e-8 * (1.0 + q.Z.amax())
            && (&q.zeta - &r.zeta).amax() <= 1e-8 * (1.0 + q.zeta.amax());
        if same_law && r.polytope.is_subset_of(&q.polytope)? {
            return Ok(());
        }
    }
    regions.push(r);
    Ok(())
}

/// Multi-parametric LP `min (c + C'θ)'z  s.t.  G z <= w + S θ,  θ ∈ Θ`, made to have a unique
/// optimiser by the regulariser `ρ/2 ||z||²`. For `ρ` below a problem-dependent threshold
/// the regularised optimiser is exactly the least-norm LP optimiser (exact regularisation,
/// Mangasarian and Meyer 1979; Friedlander and Tseng 2007); above it the LP cost is still
/// within `ρ/2 max ||z||²` of optimal. Either way the law is single-valued and continuous,
/// so regions do not overlap, unlike the dual-degenerate partitions of plain mpLP solvers.
///
/// This holds for parameters in the right-hand side only (`C = 0`), which is the MPC case
/// (the 1-/∞-norm epigraph form has a constant cost). With `C ≠ 0` the LP optimiser must jump
/// between vertices; the regularised law then crosses over in bands of width `O(ρ)`, which
/// are lower-dimensional to [`tol::FULL_DIM`] and discarded, so points inside such a band
/// are located only within that tolerance.
#[derive(Debug, Clone)]
pub struct Mplp {
    pub c: DVector<f64>,
    /// `n_θ x n_z`.
    pub C: DMatrix<f64>,
    pub G: DMatrix<f64>,
    pub w: DVector<f64>,
    pub S: DMatrix<f64>,
    pub Theta: Polytope,
}

impl Mplp {
    /// The regularised mpQP: `H = ρ I`, `f = c`, `F = C`.
    pub fn regularized(&self, rho: f64) -> Result<Mpqp> {
        if !(rho > 0.0 && rho.is_finite()) {
            return Err(MpcError::NotPositiveDefinite {
                what: "mpLP regulariser rho I",
            });
        }
        let n = self.c.len();
        let mut qp = Mpqp::new(
            DMatrix::identity(n, n) * rho,
            self.c.clone(),
            self.C.clone(),
            self.G.clone(),
            self.w.clone(),
            self.S.clone(),
            self.Theta.clone(),
        )?;
        qp.lp_limit = true;
        Ok(qp)
    }

    /// The LP at one parameter, solved online by clarabel.
    pub fn solve_at(&self, theta: &DVector<f64>) -> Result<Outcome> {
        let q = &self.c + self.C.transpose() * theta;
        let b = &self.w + &self.S * theta;
        super::solve::lp(&q, &self.G, &b)
    }

    /// The LP cost `(c + C'θ)'z`.
    pub fn cost(&self, z: &DVector<f64>, theta: &DVector<f64>) -> f64 {
        (&self.c + self.C.transpose() * theta).dot(z)
    }
}

/// Rows within this slack of equality are tight at a facet point.
const TIGHT: f64 = 1e-7;
/// The looser tightness of the second pass at start points (see `explore`).
const START_TIGHT: f64 = 1e-4;
/// Facet pieces thinner than this (ball radius inside the hyperplane) are covered.
const PIECE_RADIUS: f64 = 1e-6;
/// A region holds a facet point if no row is violated by more than this.
const HOLDS: f64 = 1e-6;
/// At most this many candidate active sets are tried at one facet point.
const MAX_LOCAL: usize = 200_000;

/// The cost's residual outside the span of the active rows (relative) below which it is
/// rounding (LP limit): the data are of order one, a genuine residual is too.
const NULL_RESIDUAL: f64 = 1e-9;
/// A constant multiplier below this (relative to the set's largest) is zero: it is a fixed
/// number of the LP data, not a function of θ, so rounding is the only way it is near zero.
const DUAL_ZERO: f64 = 1e-9;

/// `z(θ) = Z θ + ζ` and `λ(θ) = L θ + l` of one independent active set.
///
/// In the LP limit ([`Mpqp::lp_limit`]) the regularised multiplier is `λ₀(θ) + ρ λ₁(θ)`; a row
/// with `λ₀ᵢ ≢ 0` is decided by `λ₀ᵢ` alone (for `ρ` small enough), a row with `λ₀ᵢ ≡ 0`
/// (dual degeneracy: a tie between LP optimisers) by `λ₁ᵢ(θ) >= 0`, the condition for the
/// least-norm optimiser. Both are formed with numbers of order one: no `1/ρ` anywhere.
struct ActiveLaw {
    Z: DMatrix<f64>,
    zeta: DVector<f64>,
    /// First-order multipliers (the only ones outside the LP limit).
    L: DMatrix<f64>,
    l: DVector<f64>,
    /// Second-order multipliers, used on the rows where `tie` is set.
    L1: DMatrix<f64>,
    l1: DVector<f64>,
    tie: Vec<bool>,
    /// The largest first-order multiplier coefficient (at least 1), for relative tests.
    dual_scale: f64,
}

impl ActiveLaw {
    /// The multiplier that decides active row `i`, as `(L_i, l_i)` with `λ_i(θ) = L_i θ + l_i`.
    fn dual_row(&self, i: usize) -> (DVector<f64>, f64) {
        if self.tie[i] {
            (self.L1.row(i).transpose(), self.l1[i])
        } else {
            (self.L.row(i).transpose(), self.l[i])
        }
    }
}

/// Regions found at a point, each with its active set in prepared rows.
type Found = Vec<(Vec<usize>, Region)>;

/// The step across a facet at which [`Prepared::regions_across`] looks at the optimiser.
const ACROSS_STEP: f64 = 1e-5;
/// Rows within this slack of equality are tight at the optimiser across (computed by
/// clarabel, so looser than [`TIGHT`]; every candidate is checked exactly).
const ACROSS_TIGHT: f64 = 1e-6;
/// The optimal face of the least-norm problem: cost within this (relative) of the LP's.
const OPTIMAL_FACE: f64 = 1e-9;

/// A piece of a facet: the points of `piece` on the hyperplane `a'θ = c`.
struct Piece {
    piece: Polytope,
}

impl<'a> Prepared<'a> {
    /// The QP at `θ` on the prepared rows.
    fn qp_at(&self, theta: &DVector<f64>) -> Result<Outcome> {
        let q = &self.p.f + self.p.F.transpose() * theta;
        let b = &self.w + &self.S * theta;
        solve(Problem {
            P: Some(&self.p.H),
            q: &q,
            A_in: &self.G,
            b_in: &b,
            eq: None,
        })
    }

    /// The multipliers of an independent active set at `θ` (BMDP 2002, eq. (14)); in the LP
    /// limit, the rows whose first-order multiplier vanishes carry the second-order one
    /// (its sign is what decides, see [`ActiveLaw`]).
    fn lambda_at(&self, set: &[usize], theta: &DVector<f64>) -> Result<DVector<f64>> {
        if set.is_empty() {
            return Ok(DVector::zeros(0));
        }
        let law = self.active_law(set).ok_or(MpcError::Exploration {
            reason: "a region's own active set has no affine law",
            theta: theta.iter().copied().collect(),
        })?;
        Ok(DVector::from_fn(set.len(), |i, _| {
            let (L, l) = law.dual_row(i);
            L.dot(theta) + l
        }))
    }

    /// The affine optimiser and multipliers of an independent active set by a QR
    /// factorisation of its rows (never the normal equations `G_𝒜 H⁻¹ G_𝒜'`, whose condition
    /// is the square of the rows' and, with `H = ρ I`, carries `1/ρ`). `None` when the set
    /// has no law: in the LP limit, when the cost is not in the span of the active rows (the
    /// least-norm optimiser would be of order `1/ρ`, which no feasible set allows).
    fn active_law(&self, set: &[usize]) -> Option<ActiveLaw> {
        let (nz, nt) = (self.G.ncols(), self.S.ncols());
        let k = set.len();
        let Ft = self.p.F.transpose(); // n_z x n_θ
        let f = &self.p.f;
        let GA = self.G.select_rows(set.iter());
        let SA = self.S.select_rows(set.iter());
        let wA = self.w.select_rows(set.iter());
        // In the LP limit the rows are G_𝒜 itself; otherwise G_𝒜 L⁻ᵀ (y = L'z makes H = I).
        let Mt = if self.p.lp_limit {
            GA.transpose()
        } else {
            &self.Linv * GA.transpose()
        };
        // M' = Q₁ R₁ (thin QR, n_z x k), so range(M') = range(Q₁), and P = I - Q₁Q₁'
        // projects on the null space of the active rows.
        let (Q1, R1) = if k == 0 {
            (DMatrix::zeros(nz, 0), DMatrix::zeros(0, 0))
        } else if k > nz {
            // More active rows than variables: dependent (the thin QR's R
            // would not be square, and its diagonal would panic).
            return None;
        } else {
            let qr = Mt.qr();
            let R1 = qr.r();
            let d = R1.diagonal().amax();
            if (0..k).any(|i| R1[(i, i)].abs() <= 1e-12 * d.max(1e-300)) {
                return None; // dependent rows (the callers check LICQ first)
            }
            (qr.q(), R1)
        };
        // R₁⁻ᵀ X and R₁⁻¹ X by triangular solves.
        let rt = |X: &DMatrix<f64>| -> DMatrix<f64> {
            if k == 0 {
                return DMatrix::zeros(0, X.ncols());
            }
            R1.transpose()
                .solve_lower_triangular(X)
                .unwrap_or_else(|| DMatrix::zeros(k, X.ncols()))
        };
        let ri = |X: &DMatrix<f64>| -> DMatrix<f64> {
            if k == 0 {
                return DMatrix::zeros(0, X.ncols());
            }
            R1.solve_upper_triangular(X)
                .unwrap_or_else(|| DMatrix::zeros(k, X.ncols()))
        };
        let proj_null = |X: &DMatrix<f64>| -> DMatrix<f64> { X - &Q1 * (Q1.transpose() * X) };
        // Affine data as [θ-part | constant] columns: b_𝒜(θ) = [S_𝒜 | w_𝒜], q(θ) = [F' | f].
        let mut bA = DMatrix::zeros(k, nt + 1);
        bA.view_mut((0, 0), (k, nt)).copy_from(&SA);
        bA.set_column(nt, &wA);
        let mut q = DMatrix::zeros(nz, nt + 1);
        q.view_mut((0, 0), (nz, nt)).copy_from(&Ft);
        q.set_column(nt, f);
        let RtB = rt(&bA); // R₁⁻ᵀ b_𝒜(θ)
        let split = |X: DMatrix<f64>| -> (DMatrix<f64>, DVector<f64>) {
            (X.columns(0, nt).into_owned(), X.column(nt).into_owned())
        };
        if self.p.lp_limit {
            // ρz + q + G_𝒜'λ = 0, G_𝒜 z = b_𝒜 as ρ -> 0+: q ∈ range(G_𝒜'), z = G_𝒜⁺ b_𝒜
            // (least norm), λ = λ₀ + ρ λ₁ with λ₀ = -R₁⁻¹Q₁'q, λ₁ = -R₁⁻¹R₁⁻ᵀ b_𝒜.
            let residual = proj_null(&q);
            if residual.amax() > NULL_RESIDUAL * q.amax().max(1.0) {
                return None;
            }
            let (Z, zeta) = split(&Q1 * &RtB);
            let (L0, l0) = split(-ri(&(Q1.transpose() * &q)));
            let (L1, l1) = split(-ri(&RtB));
            let dual_scale = l0.amax().max(L0.amax()).max(1.0);
            // λ₀ᵢ vanishing identically: the tie is broken by λ₁ᵢ (the least-norm choice).
            let tie = (0..k)
                .map(|i| {
                    L0.row(i).amax() <= DUAL_ZERO * dual_scale
                        && l0[i].abs() <= DUAL_ZERO * dual_scale
                })
                .collect();
            Some(ActiveLaw {
                Z,
                zeta,
                L: L0,
                l: l0,
                L1,
                l1,
                tie,
                dual_scale,
            })
        } else {
            // y = L'z: y = Q₁R₁⁻ᵀ b_𝒜 - P L⁻¹ q, λ = -R₁⁻¹(R₁⁻ᵀ b_𝒜 + Q₁'L⁻¹ q).
            let Lq = &self.Linv * &q;
            let y = &Q1 * &RtB - proj_null(&Lq);
            let (Z, zeta) = split(self.Linv.transpose() * y);
            let (L, l) = split(-ri(&(&RtB + Q1.transpose() * &Lq)));
            let dual_scale = l.amax().max(L.amax()).max(1.0);
            Some(ActiveLaw {
                Z,
                zeta,
                L,
                l,
                L1: DMatrix::zeros(k, nt),
                l1: DVector::zeros(k),
                tie: vec![false; k],
                dual_scale,
            })
        }
    }

    /// The regions holding `θ` whose active sets lie between the strongly active and the
    /// tight rows at `θ` (module doc), skipping active sets already in `seen`.
    ///
    /// `known` is the optimiser at `θ` and the rows with a positive multiplier there, when a
    /// region's law gives them exactly. At facet points strict complementarity fails and an
    /// interior-point solver is only accurate to about the square root of its tolerance
    /// (1e-5 seen here), too coarse to tell which rows are tight; the law is exact.
    fn regions_at(
        &self,
        theta: &DVector<f64>,
        known: Option<(DVector<f64>, Vec<usize>)>,
        seen: &HashSet<Vec<usize>>,
        all_subsets: bool,
    ) -> Result<Vec<(Vec<usize>, Region)>> {
        self.regions_at_tol(theta, known, seen, all_subsets, TIGHT)
    }

    /// [`Self::regions_at`] with rows counted as tight within `tight_tol` (relative): every
    /// candidate is checked exactly, so a looser tolerance only costs time.
    fn regions_at_tol(
        &self,
        theta: &DVector<f64>,
        known: Option<(DVector<f64>, Vec<usize>)>,
        seen: &HashSet<Vec<usize>>,
        all_subsets: bool,
        tight_tol: f64,
    ) -> Result<Vec<(Vec<usize>, Region)>> {
        let (z, strong) = match known {
            Some(k) => k,
            None => match self.qp_at(theta)? {
                Outcome::Optimal { x, z_in, .. } => {
                    let scale = z_in.amax().max(1.0);
                    let strong = (0..z_in.len())
                        .filter(|&i| z_in[i] > tight_tol * scale)
                        .collect();
                    (x, strong)
                }
                _ => return Ok(Vec::new()),
            },
        };
        let slack = &self.w + &self.S * theta - &self.G * &z;
        let tight: Vec<usize> = (0..self.G.nrows())
            .filter(|&i| slack[i] <= tight_tol * (1.0 + self.w[i].abs()))
            .collect();
        let strong: Vec<usize> = if all_subsets {
            Vec::new()
        } else {
            strong.into_iter().filter(|i| tight.contains(i)).collect()
        };
        let free: Vec<usize> = tight
            .iter()
            .copied()
            .filter(|i| !strong.contains(i))
            .collect();
        let nz = self.G.ncols();
        if !strong.is_empty() && !self.licq(&strong) {
            // The law's own active set is independent, so this only happens with the
            // solver's multipliers: at a primal-degenerate optimum the multiplier set is not
            // a point and an interior-point solver returns its relative interior, where
            // more rows are positive than any independent active set has. The regions at
            // θ are then among the independent subsets of the tight rows.
            return self.regions_at_tol(theta, Some((z, Vec::new())), seen, true, tight_tol);
        }
        let mut out = Vec::new();
        let mut budget = MAX_LOCAL;
        // Depth-first over subsets D of the free rows with |strong ∪ D| <= n_z; an
        // independent set is needed at every step, and dependence is inherited by supersets.
        let mut stack: Vec<(Vec<usize>, usize)> = vec![(strong.clone(), 0)];
        while let Some((set, next)) = stack.pop() {
            budget = budget.checked_sub(1).ok_or_else(|| MpcError::Exploration {
                reason: "too many degenerate rows at a facet point",
                theta: theta.iter().copied().collect(),
            })?;
            let mut key = set.clone();
            key.sort_unstable();
            if !seen.contains(&key) {
                if let Some(r) = self.region_holding(&key, Some(theta))? {
                    if r.polytope.max_violation(theta) <= HOLDS {
                        out.push((key, r));
                    }
                }
            }
            if set.len() == nz {
                continue;
            }
            for k in next..free.len() {
                let mut child = set.clone();
                child.push(free[k]);
                if self.licq(&child) {
                    stack.push((child, k + 1));
                }
            }
        }
        Ok(out)
    }

    /// Start points inside the feasible parameter set: around the centre `θ*` of the
    /// largest ball in `(z, θ)` space (radius `r`; its projection holds the ball of radius `r`
    /// around `θ*` in `θ`), at `θ* + r/2 d` for a few fixed directions `d`. The centre itself is
    /// a poor start for MPC: it sits at the origin, where every epigraph row of a 1-/∞-norm
    /// cost is tight.
    fn start_points(&self) -> Result<Vec<DVector<f64>>> {
        let keep = vec![true; self.G.nrows()];
        let (A, b) = self.joint(None, &keep);
        let nz = self.G.ncols();
        let nt = self.S.ncols();
        let (center, r) = match Polytope::new(A, b)?.chebyshev()? {
            Chebyshev::Ball { center, radius } if radius > tol::FULL_DIM => (center, radius),
            _ => return Ok(Vec::new()),
        };
        let theta = center.rows(nz, nt).into_owned();
        let mut out = Vec::new();
        for k in 0..8 {
            // Fixed, "generic" directions (no symmetry with the axes).
            let d = DVector::from_fn(nt, |i, _| {
                ((i + 1) as f64 * 1.618_033_988_75 + k as f64 * 2.414_213_562).sin()
            });
            let d = d.normalize();
            out.push(&theta + d * (0.5 * r));
        }
        out.push(theta);
        Ok(out)
    }

    /// Largest ball of a facet piece inside the hyperplane `a'θ = c` (`a` unit).
    fn piece_center(
        piece: &Polytope,
        a: &DVector<f64>,
        c: f64,
    ) -> Result<Option<(DVector<f64>, f64)>> {
        let (m, n) = (piece.n_rows(), piece.dim());
        let mut A = DMatrix::zeros(m + 1, n + 1);
        for i in 0..m {
            let row = piece.A().row(i).transpose();
            // Norm of the row's component inside the hyperplane.
            let inplane = (&row - a * a.dot(&row)).norm();
            A.view_mut((i, 0), (1, n)).copy_from(&row.transpose());
            A[(i, n)] = inplane;
        }
        A[(m, n)] = 1.0;
        let b = DVector::from_iterator(m + 1, piece.b().iter().copied().chain([1.0]));
        let Aeq = DMatrix::from_fn(1, n + 1, |_, j| if j < n { a[j] } else { 0.0 });
        let beq = DVector::from_element(1, c);
        let mut q = DVector::zeros(n + 1);
        q[n] = -1.0;
        Ok(
            match solve(Problem {
                P: None,
                q: &q,
                A_in: &A,
                b_in: &b,
                eq: Some((&Aeq, &beq)),
            })? {
                Outcome::Optimal { x, .. } => Some((x.rows(0, n).into_owned(), x[n])),
                _ => None,
            },
        )
    }

    /// How far the feasible parameter set extends beyond `θ` along `a`:
    /// `max t s.t. G z <= w + S (θ + t a), A_Θ (θ + t a) <= b_Θ, t <= 1`.
    fn extent_beyond(&self, theta: &DVector<f64>, a: &DVector<f64>) -> Result<f64> {
        let (m, nz) = self.G.shape();
        let mt = self.Theta.n_rows();
        let mut A = DMatrix::zeros(m + mt + 1, nz + 1);
        A.view_mut((0, 0), (m, nz)).copy_from(&self.G);
        A.view_mut((0, nz), (m, 1)).copy_from(&(-(&self.S * a)));
        A.view_mut((m, nz), (mt, 1))
            .copy_from(&(self.Theta.A() * a));
        A[(m + mt, nz)] = 1.0;
        let mut b = DVector::zeros(m + mt + 1);
        b.rows_mut(0, m).copy_from(&(&self.w + &self.S * theta));
        b.rows_mut(m, mt)
            .copy_from(&(self.Theta.b() - self.Theta.A() * theta));
        b[m + mt] = 1.0;
        let mut q = DVector::zeros(nz + 1);
        q[nz] = -1.0;
        Ok(match super::solve::lp(&q, &A, &b)? {
            Outcome::Optimal { x, .. } => x[nz],
            _ => 0.0,
        })
    }

    /// The optimiser at `θ`: the least-norm LP optimiser in the LP limit (an LP for the
    /// optimal cost, then the well-conditioned QP `min |z|²` on the optimal face), the QP's
    /// otherwise.
    fn optimiser_at(&self, theta: &DVector<f64>) -> Result<Option<DVector<f64>>> {
        let b = &self.w + &self.S * theta;
        let q = &self.p.f + self.p.F.transpose() * theta;
        if !self.p.lp_limit {
            return Ok(match self.qp_at(theta)? {
                Outcome::Optimal { x, .. } => Some(x),
                _ => None,
            });
        }
        let Outcome::Optimal { objective, .. } = super::solve::lp(&q, &self.G, &b)? else {
            return Ok(None);
        };
        let nz = self.G.ncols();
        let A = self.G.clone().insert_row(self.G.nrows(), 0.0);
        let mut A = A;
        A.row_mut(self.G.nrows()).copy_from(&q.transpose());
        let bb = b.insert_row(
            self.G.nrows(),
            objective + OPTIMAL_FACE * (1.0 + objective.abs()),
        );
        let I = DMatrix::identity(nz, nz);
        Ok(
            match solve(Problem {
                P: Some(&I),
                q: &DVector::zeros(nz),
                A_in: &A,
                b_in: &bb,
                eq: None,
            })? {
                Outcome::Optimal { x, .. } => Some(x),
                _ => None,
            },
        )
    }

    /// The regions holding the facet point `θ_f` of `region` (facet `a'θ = c`) that reach
    /// beyond the facet, among the independent subsets of the rows tight both at `θ_f` (under
    /// `region`'s law) and at the optimiser a small step across; and, when there are none,
    /// why each candidate was refused (for the log).
    fn regions_across(
        &self,
        region: &Region,
        theta_f: &DVector<f64>,
        a: &DVector<f64>,
        c: f64,
    ) -> Result<(Found, String)> {
        let step = (0.5 * self.extent_beyond(theta_f, a)?).min(ACROSS_STEP);
        let theta_p = theta_f + a * step;
        let Some(z_p) = self.optimiser_at(&theta_p)? else {
            return Ok((Vec::new(), format!("no optimiser at {step} across")));
        };
        let z_f = region.z(theta_f);
        let slack_f = &self.w + &self.S * theta_f - &self.G * &z_f;
        let slack_p = &self.w + &self.S * &theta_p - &self.G * &z_p;
        let rows: Vec<usize> = (0..self.G.nrows())
            .filter(|&i| {
                let s = 1.0 + self.w[i].abs();
                slack_f[i] <= TIGHT * s && slack_p[i] <= ACROSS_TIGHT * s
            })
            .collect();
        let beyond = Polytope::halfspace(&(-a), -c)?;
        let nz = self.G.ncols();
        let mut out = Vec::new();
        let mut why = format!("rows tight at both {rows:?}; ");
        let mut stack: Vec<(Vec<usize>, usize)> = vec![(Vec::new(), 0)];
        let mut budget = MAX_LOCAL;
        while let Some((set, next)) = stack.pop() {
            budget = budget.checked_sub(1).ok_or_else(|| MpcError::Exploration {
                reason: "too many degenerate rows across a facet",
                theta: theta_f.iter().copied().collect(),
            })?;
            let verdict = if self.active_law(&set).is_none() {
                "no law"
            } else {
                match self.region(&set)? {
                    None => "no full-dimensional region",
                    Some(r) if r.polytope.max_violation(theta_f) > HOLDS => "misses the point",
                    Some(r) if !r.polytope.intersect(&beyond)?.is_full_dimensional()? => {
                        "not beyond"
                    }
                    Some(r) => {
                        out.push((set.clone(), r));
                        "ok"
                    }
                }
            };
            if out.is_empty() && why.len() < 4000 {
                why.push_str(&format!("{set:?}: {verdict}; "));
            }
            if set.len() == nz {
                continue;
            }
            for k in next..rows.len() {
                let mut child = set.clone();
                child.push(rows[k]);
                if self.licq(&child) {
                    stack.push((child, k + 1));
                }
            }
        }
        Ok((out, why))
    }

    fn explore(&self) -> Result<MpqpSolution> {
        let mut stats = Stats {
            rows_kept: self.G.nrows(),
            ..Stats::default()
        };
        let starts = self.start_points()?;
        if starts.is_empty() {
            // Empty or lower-dimensional feasible set: nothing full-dimensional to find, but
            // let the exhaustive method decide rather than trust one LP.
            return self.enumerate();
        }
        let mut seen: HashSet<Vec<usize>> = HashSet::new();
        let mut regions: Vec<Region> = Vec::new();
        let mut queue: Vec<usize> = Vec::new();
        let mut first = Vec::new();
        // At a start point the active set comes from clarabel's solution alone; on the
        // nearly-LP problems of the regulariser its slacks of degenerate rows are only
        // accurate to about 1e-5, so looser tolerances are tried before giving up.
        'starts: for tol in [TIGHT, START_TIGHT] {
            for theta0 in &starts {
                // A degenerate start (too many undecided rows) is skipped for the next one.
                first = match self.regions_at_tol(theta0, None, &seen, false, tol) {
                    Ok(f) => f,
                    Err(MpcError::Exploration { .. }) => continue,
                    Err(e) => return Err(e),
                };
                if !first.is_empty() {
                    break 'starts;
                }
            }
        }
        if first.is_empty() {
            return Err(MpcError::Exploration {
                reason: "no region at any start point",
                theta: Vec::new(),
            });
        }
        // Prepared-row active set of each region, for its multipliers at facet points.
        let mut local: Vec<Vec<usize>> = Vec::new();
        for (key, r) in first {
            seen.insert(key.clone());
            queue.push(regions.len());
            regions.push(r);
            local.push(key);
        }
        while let Some(ri) = queue.pop() {
            let facets = regions[ri].polytope.clone();
            for fi in 0..facets.n_rows() {
                let a = facets.A().row(fi).transpose();
                let c = facets.b()[fi];
                let mut pieces = vec![Piece {
                    piece: facets.clone(),
                }];
                let mut guard = 0usize;
                while let Some(Piece { piece }) = pieces.pop() {
                    guard += 1;
                    if guard > 20_000 {
                        return Err(MpcError::NoConvergence {
                            what: "facet covering",
                            iterations: guard,
                        });
                    }
                    let Some((theta_f, radius)) = Self::piece_center(&piece, &a, c)? else {
                        continue;
                    };
                    if radius <= PIECE_RADIUS {
                        continue;
                    }
                    stats.candidates += 1;
                    let lam = self.lambda_at(&local[ri], &theta_f)?;
                    let scale = lam.amax().max(1.0);
                    let strong: Vec<usize> = local[ri]
                        .iter()
                        .zip(lam.iter())
                        .filter(|(_, l)| **l > TIGHT * scale)
                        .map(|(i, _)| *i)
                        .collect();
                    let z_f = regions[ri].z(&theta_f);
                    let active_ri = local[ri].clone();
                    // Regions on the far side of the facet that hold θ_f cover a piece of it:
                    // first the known ones, then new ones between 𝒮 and T, then (degenerate
                    // points only) any independent subset of T.
                    let beyond = Polytope::halfspace(&(-&a), -c)?;
                    let mut covering: Vec<Polytope> = Vec::new();
                    for (k, r) in regions.iter().enumerate() {
                        if k != ri
                            && r.polytope.max_violation(&theta_f) <= HOLDS
                            && r.polytope.intersect(&beyond)?.is_full_dimensional()?
                        {
                            covering.push(r.polytope.clone());
                        }
                    }
                    let found =
                        self.regions_at(&theta_f, Some((z_f.clone(), strong)), &seen, false)?;
                    let mut adopt = |found: Vec<(Vec<usize>, Region)>,
                                     covering: &mut Vec<Polytope>,
                                     regions: &mut Vec<Region>,
                                     seen: &mut HashSet<Vec<usize>>|
                     -> Result<()> {
                        for (key, r) in found {
                            stats.feasible += 1;
                            seen.insert(key.clone());
                            if r.polytope.intersect(&beyond)?.is_full_dimensional()? {
                                covering.push(r.polytope.clone());
                            }
                            let before = regions.len();
                            push_unless_duplicate(regions, r)?;
                            if regions.len() > before {
                                queue.push(before);
                                local.push(key);
                            }
                        }
                        Ok(())
                    };
                    adopt(found, &mut covering, &mut regions, &mut seen)?;
                    // Where LICQ fails at θ_f the multipliers are not unique and the far
                    // side may drop rows the near side has positive: try every subset.
                    if covering.is_empty() && self.extent_beyond(&theta_f, &a)? > TIGHT {
                        let found =
                            self.regions_at(&theta_f, Some((z_f, Vec::new())), &seen, true)?;
                        adopt(found, &mut covering, &mut regions, &mut seen)?;
                    }
                    // Still nothing: the optimiser just across the facet (least-norm LP
                    // optimiser, or the QP's) names the rows that stay tight on the far side,
                    // and the neighbour's active set is among their independent subsets.
                    if covering.is_empty() && self.extent_beyond(&theta_f, &a)? > TIGHT {
                        let (found, why) = self.regions_across(&regions[ri], &theta_f, &a, c)?;
                        if found.is_empty() {
                            tracing::warn!(
                                active = ?active_ri,
                                theta = ?theta_f.as_slice(),
                                why,
                                "no neighbour across a facet"
                            );
                        }
                        adopt(found, &mut covering, &mut regions, &mut seen)?;
                    }
                    if covering.is_empty() {
                        if self.extent_beyond(&theta_f, &a)? > TIGHT {
                            return Err(MpcError::Exploration {
                                reason: "a facet point with the feasible set beyond it but no neighbouring region",
                                theta: theta_f.iter().copied().collect(),
                            });
                        }
                        continue;
                    }
                    let mut rest = vec![piece];
                    for p in &covering {
                        rest = rest
                            .into_iter()
                            .map(|q| difference(&q, p, &a))
                            .collect::<Result<Vec<_>>>()?
                            .into_iter()
                            .flatten()
                            .collect();
                    }
                    pieces.extend(rest.into_iter().map(|piece| Piece { piece }));
                }
            }
        }
        Ok(MpqpSolution { regions, stats })
    }
}

/// `P \ Q` inside the hyperplane with unit normal `a` (which `Q` touches from the far side),
/// as a list of polytopes: for each row `k` of `Q`, `P ∩ {rows < k of Q} ∩ {row k reversed}`.
/// Rows of `Q` parallel to `a` hold on the whole hyperplane near the facet (`Q` holds the
/// facet point), so they are skipped: reversing them would give the facet back unchanged.
/// Pieces without relative interior are dropped by the caller.
fn difference(P: &Polytope, Q: &Polytope, a: &DVector<f64>) -> Result<Vec<Polytope>> {
    let mut out = Vec::new();
    let mut acc = P.clone();
    for k in 0..Q.n_rows() {
        let row = Q.A().row(k).transpose();
        if (row.dot(a).abs() - row.norm()).abs() <= 1e-9 * row.norm() {
            continue;
        }
        out.push(acc.intersect(&Polytope::halfspace(&(-&row), -Q.b()[k])?)?);
        acc = acc.intersect(&Polytope::halfspace(&row, Q.b()[k])?)?;
    }
    Ok(out)
}

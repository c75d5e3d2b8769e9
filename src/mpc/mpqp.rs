//! Exact multi-parametric quadratic (and, through a regulariser, linear) programming.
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
    pub H: DMatrix<f64>,
    pub f: DVector<f64>,
    /// `n_θ x n_z`: the linear term is `(f + F'θ)'z`.
    pub F: DMatrix<f64>,
    pub G: DMatrix<f64>,
    pub w: DVector<f64>,
    pub S: DMatrix<f64>,
    /// The parameter set (bounded: it is where the partition is computed).
    pub Theta: Polytope,
}

/// One critical region and its affine optimiser.
#[derive(Debug, Clone)]
pub struct Region {
    /// Where the law holds, minimal H-representation.
    pub polytope: Polytope,
    /// Active rows, as indices into the caller's `G`.
    pub active: Vec<usize>,
    /// `z*(θ) = Z θ + ζ`.
    pub Z: DMatrix<f64>,
    pub zeta: DVector<f64>,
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
    pub rows_kept: usize,
    /// Active sets for which the feasibility LP was solved.
    pub candidates: usize,
    /// Of those, the feasible ones.
    pub feasible: usize,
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
        self.regions
            .iter()
            .position(|r| r.polytope.contains(theta))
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
        })
    }

    pub fn n_z(&self) -> usize {
        self.f.len()
    }
    pub fn n_theta(&self) -> usize {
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

    /// The explicit solution (module doc).
    pub fn solve(&self) -> Result<MpqpSolution> {
        let prepared = Prepared::new(self)?;
        prepared.enumerate()
    }
}

/// The problem after normalising rows, moving `z`-free rows into `Θ` and dropping rows that
/// can never be active.
struct Prepared<'a> {
    p: &'a Mpqp,
    Hinv: DMatrix<f64>,
    G: DMatrix<f64>,
    w: DVector<f64>,
    S: DMatrix<f64>,
    /// Index of each kept row in the caller's `G`.
    origin: Vec<usize>,
    Theta: Polytope,
}

impl<'a> Prepared<'a> {
    fn new(p: &'a Mpqp) -> Result<Self> {
        let (nz, nt) = (p.n_z(), p.n_theta());
        let Hinv =
            p.H.clone()
                .cholesky()
                .ok_or(MpcError::NotPositiveDefinite {
                    what: "mpQP Hessian H",
                })?
                .inverse();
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
            Hinv,
            G,
            w,
            S,
            origin: rows.iter().map(|r| r.0).collect(),
            Theta,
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
        let (nz, nt) = (self.G.ncols(), self.S.ncols());
        let Ft = self.p.F.transpose(); // n_z x n_θ
        let (Z, zeta, lam) = if set.is_empty() {
            (-&self.Hinv * &Ft, -&self.Hinv * &self.p.f, None)
        } else {
            let GA = self.G.select_rows(set.iter());
            let SA = self.S.select_rows(set.iter());
            let wA = self.w.select_rows(set.iter());
            let K = &GA * &self.Hinv * GA.transpose();
            let Kinv = K.try_inverse().ok_or(MpcError::NotPositiveDefinite {
                what: "G_A H^-1 G_A'",
            })?;
            // λ = L θ + l  (BMDP 2002, eq. (14))
            let L = -&Kinv * (&SA + &GA * &self.Hinv * &Ft);
            let l = -&Kinv * (&wA + &GA * &self.Hinv * &self.p.f);
            // z = Z θ + ζ  (eq. (15))
            let Z = -&self.Hinv * (&Ft + GA.transpose() * &L);
            let zeta = -&self.Hinv * (&self.p.f + GA.transpose() * &l);
            (Z, zeta, Some((L, l)))
        };
        let inactive: Vec<usize> = (0..self.G.nrows()).filter(|i| !set.contains(i)).collect();
        let n_lam = set.len();
        let rows = n_lam + inactive.len() + self.Theta.n_rows();
        let mut A = DMatrix::zeros(rows, nt);
        let mut b = DVector::zeros(rows);
        if let Some((L, l)) = &lam {
            // λ(θ) >= 0  ->  -L θ <= l
            A.rows_mut(0, n_lam).copy_from(&(-L));
            b.rows_mut(0, n_lam).copy_from(l);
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
        let cr = Polytope::new(A, b)?;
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
        Mpqp::new(
            DMatrix::identity(n, n) * rho,
            self.c.clone(),
            self.C.clone(),
            self.G.clone(),
            self.w.clone(),
            self.S.clone(),
            self.Theta.clone(),
        )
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

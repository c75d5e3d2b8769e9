//! Polyhedra in H-representation `P = { x in R^n : A x <= b }` and the operations the explicit-MPC
//! generator needs: normalisation, redundancy removal, the Chebyshev ball, emptiness and full
//! dimension, intersection, affine pre-images, the Pontryagin difference with a (mapped) box,
//! exact projection and the robust one-step set `Pre`.
//!
//! Every LP is solved by clarabel through [`crate::mpc::solve`].
//!
//! It is an invariant that `A` has `n` columns and as many rows as `b` has entries, all finite.
//! Rows are not kept normalised: [`Polytope::normalized`] and [`Polytope::minimal`] make them so.

use nalgebra::{DMatrix, DVector, RowDVector};

use super::error::{MpcError, Result, check_dim, check_finite};
use super::solve::{Outcome, lp};

/// Tolerances of the geometric tests, in the units of `b` for unit-norm rows.
pub(crate) mod tol {
    /// A row is redundant when dropping it lets `a'x` grow by at most this much.
    pub(crate) const REDUNDANT: f64 = 1e-9;
    /// Chebyshev radius above which a polytope counts as full-dimensional. Regions thinner
    /// than this are discarded as lower-dimensional; it is far below any physical resolution
    /// of the head (positions of 0.05 deg) yet well above clarabel's 1e-10 accuracy.
    pub(crate) const FULL_DIM: f64 = 1e-7;
    /// Membership slack for points: twice [`FULL_DIM`]. Discarding regions thinner than
    /// `FULL_DIM` leaves slivers up to `2 FULL_DIM` wide between kept regions (seen with the
    /// regulariser of 1-norm problems: bands of width O(ρ)); with this slack every point of
    /// such a sliver is in a neighbouring region, whose law is continuous with the dropped
    /// one, so no hole opens. The price: the domain is enlarged by this distance at most.
    pub(crate) const CONTAINS: f64 = 2.0 * FULL_DIM;
    /// Coefficients below this (relative to the row norm) are zero in Fourier-Motzkin.
    pub(crate) const ZERO_COEFF: f64 = 1e-12;
}

/// Result of the Chebyshev-ball LP.
#[derive(Debug, Clone, PartialEq)]
pub enum Chebyshev {
    /// Largest inscribed ball; `radius <= 0` means no interior (empty or lower-dimensional).
    Ball { center: DVector<f64>, radius: f64 },
    /// No point at all satisfies the rows.
    Empty,
    /// Balls of any radius fit.
    Unbounded,
}

/// `{ x : A x <= b }`.
#[derive(Debug, Clone, PartialEq)]
pub struct Polytope {
    A: DMatrix<f64>,
    b: DVector<f64>,
}

impl Polytope {
    /// Checks sizes and finiteness.
    pub fn new(A: DMatrix<f64>, b: DVector<f64>) -> Result<Self> {
        check_dim("polytope rows of A and b", A.nrows(), b.len())?;
        check_finite("polytope A", A.iter())?;
        check_finite("polytope b", b.iter())?;
        Ok(Self { A, b })
    }

    /// `R^n` (no rows).
    pub(crate) fn universe(n: usize) -> Self {
        Self {
            A: DMatrix::zeros(0, n),
            b: DVector::zeros(0),
        }
    }

    /// A canonical empty set: `0'x <= -1`.
    pub(crate) fn empty(n: usize) -> Self {
        Self {
            A: DMatrix::zeros(1, n),
            b: DVector::from_element(1, -1.0),
        }
    }

    /// The half-space `a'x <= c`.
    pub(crate) fn halfspace(a: &DVector<f64>, c: f64) -> Result<Self> {
        Self::new(
            DMatrix::from_row_slice(1, a.len(), a.as_slice()),
            DVector::from_element(1, c),
        )
    }

    /// The box `lo <= x <= hi`.
    pub fn from_box(lo: &[f64], hi: &[f64]) -> Result<Self> {
        check_dim("box bounds", lo.len(), hi.len())?;
        let n = lo.len();
        let mut A = DMatrix::zeros(2 * n, n);
        let mut b = DVector::zeros(2 * n);
        for i in 0..n {
            A[(i, i)] = 1.0;
            b[i] = hi[i];
            A[(n + i, i)] = -1.0;
            b[n + i] = -lo[i];
        }
        Self::new(A, b)
    }

    pub(crate) fn dim(&self) -> usize {
        self.A.ncols()
    }
    pub fn n_rows(&self) -> usize {
        self.A.nrows()
    }
    pub fn A(&self) -> &DMatrix<f64> {
        &self.A
    }
    pub fn b(&self) -> &DVector<f64> {
        &self.b
    }

    /// `A x <= b + tol::CONTAINS` row by row.
    pub fn contains(&self, x: &DVector<f64>) -> bool {
        self.max_violation(x) <= tol::CONTAINS
    }

    /// `max_i (a_i x - b_i)`, or `-inf` without rows.
    pub fn max_violation(&self, x: &DVector<f64>) -> f64 {
        (0..self.n_rows())
            .map(|i| self.A.row(i).dot(&x.transpose()) - self.b[i])
            .fold(f64::NEG_INFINITY, f64::max)
    }

    /// `P ∩ Q`: the rows stacked (not minimal).
    pub(crate) fn intersect(&self, other: &Polytope) -> Result<Polytope> {
        check_dim("intersected polytopes", self.dim(), other.dim())?;
        let (m1, m2) = (self.n_rows(), other.n_rows());
        let mut A = DMatrix::zeros(m1 + m2, self.dim());
        A.rows_mut(0, m1).copy_from(&self.A);
        A.rows_mut(m1, m2).copy_from(&other.A);
        let b = DVector::from_iterator(m1 + m2, self.b.iter().chain(other.b.iter()).copied());
        Ok(Polytope { A, b })
    }

    /// The Cartesian product `P × Q = { (x, y) : x ∈ P, y ∈ Q }`.
    pub(crate) fn product(&self, other: &Polytope) -> Result<Polytope> {
        let (m1, n1, m2, n2) = (self.n_rows(), self.dim(), other.n_rows(), other.dim());
        let mut A = DMatrix::zeros(m1 + m2, n1 + n2);
        A.view_mut((0, 0), (m1, n1)).copy_from(&self.A);
        A.view_mut((m1, n1), (m2, n2)).copy_from(&other.A);
        let b = DVector::from_iterator(m1 + m2, self.b.iter().chain(other.b.iter()).copied());
        Polytope::new(A, b)
    }

    /// The pre-image under `x -> M x + c`: `{ x : A (M x + c) <= b }`.
    pub(crate) fn preimage(&self, M: &DMatrix<f64>, c: Option<&DVector<f64>>) -> Result<Polytope> {
        check_dim("pre-image map rows", self.dim(), M.nrows())?;
        let A = &self.A * M;
        let b = match c {
            Some(c) => {
                check_dim("pre-image offset", self.dim(), c.len())?;
                &self.b - &self.A * c
            }
            None => self.b.clone(),
        };
        Polytope::new(A, b)
    }

    /// Rows scaled to unit Euclidean norm; zero rows that hold (`0 <= b_i`) dropped, zero rows
    /// that fail kept (so the set stays empty).
    pub(crate) fn normalized(&self) -> Polytope {
        let mut rows = Vec::with_capacity(self.n_rows());
        let mut bs = Vec::with_capacity(self.n_rows());
        for i in 0..self.n_rows() {
            let a = self.A.row(i);
            let norm = a.norm();
            if norm <= tol::ZERO_COEFF {
                if self.b[i] < -tol::REDUNDANT {
                    return Polytope::empty(self.dim());
                }
                continue;
            }
            rows.push(a / norm);
            bs.push(self.b[i] / norm);
        }
        from_rows(self.dim(), &rows, &bs)
    }

    /// Chebyshev ball: `max r s.t. a_i'x + ||a_i|| r <= b_i` (r free, so the LP is feasible
    /// whenever the rows are consistent... and `r < 0` says there is no interior).
    pub fn chebyshev(&self) -> Result<Chebyshev> {
        // Unit rows keep the LP well scaled (regions of regularised mpLPs mix rows of very
        // different norms).
        let this = self.normalized();
        let (m, n) = (this.n_rows(), this.dim());
        if m == 0 {
            return Ok(Chebyshev::Unbounded);
        }
        // r <= R_CAP keeps the LP bounded, so its dual is compact and clarabel converges even
        // on the nearly degenerate regions of regularised mpLPs (without the cap it reached its
        // iteration limit there); a radius at the cap means unbounded for every use here.
        const R_CAP: f64 = 1e6;
        let mut A = DMatrix::zeros(m + 1, n + 1);
        for i in 0..m {
            let a = this.A.row(i);
            A.view_mut((i, 0), (1, n)).copy_from(&a);
            A[(i, n)] = a.norm();
        }
        A[(m, n)] = 1.0;
        let b = DVector::from_iterator(m + 1, this.b.iter().copied().chain([R_CAP]));
        let mut c = DVector::zeros(n + 1);
        c[n] = -1.0;
        match lp(&c, &A, &b)? {
            Outcome::Optimal { x, .. } if x[n] >= 0.5 * R_CAP => Ok(Chebyshev::Unbounded),
            Outcome::Optimal { x, .. } => Ok(Chebyshev::Ball {
                center: x.rows(0, n).into_owned(),
                radius: x[n],
            }),
            Outcome::Infeasible => Ok(Chebyshev::Empty),
            Outcome::Unbounded => Ok(Chebyshev::Unbounded),
            Outcome::Failed(s) => Err(MpcError::SolverFailed {
                what: "Chebyshev ball LP",
                status: format!("{s:?}"),
            }),
        }
    }

    /// Is there no point at all? (Feasibility LP.)
    pub(crate) fn is_empty(&self) -> Result<bool> {
        if self.n_rows() == 0 {
            return Ok(false);
        }
        match lp(&DVector::zeros(self.dim()), &self.A, &self.b)? {
            Outcome::Infeasible => Ok(true),
            Outcome::Optimal { .. } | Outcome::Unbounded => Ok(false),
            Outcome::Failed(s) => Err(MpcError::SolverFailed {
                what: "feasibility LP",
                status: format!("{s:?}"),
            }),
        }
    }

    /// Does the set contain a ball of radius [`tol::FULL_DIM`]?
    pub(crate) fn is_full_dimensional(&self) -> Result<bool> {
        Ok(match self.chebyshev()? {
            Chebyshev::Ball { radius, .. } => radius > tol::FULL_DIM,
            Chebyshev::Empty => false,
            Chebyshev::Unbounded => true,
        })
    }

    /// `max a'x` over the set (`None`: unbounded; `Err` if empty or the LP fails).
    pub(crate) fn support(&self, a: &DVector<f64>) -> Result<Option<f64>> {
        match lp(&(-a), &self.A, &self.b)? {
            Outcome::Optimal { objective, .. } => Ok(Some(-objective)),
            Outcome::Unbounded => Ok(None),
            Outcome::Infeasible => Err(MpcError::Empty {
                what: "polytope in support function",
            }),
            Outcome::Failed(s) => Err(MpcError::SolverFailed {
                what: "support LP",
                status: format!("{s:?}"),
            }),
        }
    }

    /// The bounding box `[lo, hi]` (2n support LPs); `Err(Unbounded)` if there is none.
    pub fn bounding_box(&self) -> Result<(Vec<f64>, Vec<f64>)> {
        let n = self.dim();
        let (mut lo, mut hi) = (vec![0.0; n], vec![0.0; n]);
        for i in 0..n {
            let mut e = DVector::zeros(n);
            e[i] = 1.0;
            let up = self.support(&e)?;
            let down = self.support(&(-e))?;
            match (up, down) {
                (Some(u), Some(d)) => {
                    hi[i] = u;
                    lo[i] = -d;
                }
                _ => {
                    return Err(MpcError::Unbounded {
                        what: "polytope (bounding box)",
                    });
                }
            }
        }
        Ok((lo, hi))
    }

    /// Interval-arithmetic screen against a box known to contain the set of interest:
    /// `None` if some row fails everywhere on the box (so `self ∩ box` is empty), otherwise
    /// `self` without the rows that hold everywhere on the box. Exact, and it removes the
    /// badly scaled rows (huge `b`) that otherwise stall the LPs.
    pub(crate) fn screen_with_box(&self, lo: &[f64], hi: &[f64]) -> Option<Polytope> {
        let mut keep = Vec::with_capacity(self.n_rows());
        for i in 0..self.n_rows() {
            let (mut min, mut max) = (0.0, 0.0);
            for j in 0..self.dim() {
                let a = self.A[(i, j)];
                let (p, q) = (a * lo[j], a * hi[j]);
                min += p.min(q);
                max += p.max(q);
            }
            let slack = tol::REDUNDANT * (1.0 + self.b[i].abs());
            if min > self.b[i] + slack {
                return None;
            }
            if max > self.b[i] - slack {
                keep.push(i);
            }
        }
        Some(Polytope {
            A: self.A.select_rows(keep.iter()),
            b: self.b.select_rows(keep.iter()),
        })
    }

    /// Minimal H-representation: normalised rows, duplicates merged, and every row whose
    /// removal does not enlarge the set dropped (one LP per row:
    /// `max a_i'x s.t. the other kept rows, a_i'x <= b_i + 1`; redundant when the maximum is
    /// at most `b_i + tol::REDUNDANT`). An empty set comes back as [`Polytope::empty`].
    pub(crate) fn minimal(&self) -> Result<Polytope> {
        let p = self.normalized();
        if p.n_rows() == 0 {
            return Ok(p);
        }
        if p.is_empty()? {
            return Ok(Polytope::empty(self.dim()));
        }
        // Merge duplicate rows (same direction, keep the smallest b): cheap, and it keeps the
        // LPs below from seeing two copies of the same facet, where each makes the other
        // look redundant (only one may go, the sequential removal handles that too).
        let (rows, bs) = dedup_rows(&p);
        let m = rows.len();
        let mut keep = vec![true; m];
        for i in 0..m {
            let idx: Vec<usize> = (0..m).filter(|&j| keep[j] && j != i).collect();
            let mut A = DMatrix::zeros(idx.len() + 1, self.dim());
            let mut b = DVector::zeros(idx.len() + 1);
            for (k, &j) in idx.iter().enumerate() {
                A.set_row(k, &rows[j]);
                b[k] = bs[j];
            }
            A.set_row(idx.len(), &rows[i]);
            b[idx.len()] = bs[i] + 1.0;
            let c = -rows[i].transpose();
            match lp(&c, &A, &b)? {
                Outcome::Optimal { objective, .. } => {
                    if -objective <= bs[i] + tol::REDUNDANT {
                        keep[i] = false;
                    }
                }
                // Relaxing row i cannot make a non-empty set empty; numerical trouble here
                // keeps the row, which is always safe (a redundant row changes nothing).
                Outcome::Infeasible | Outcome::Failed(_) => {}
                Outcome::Unbounded => {}
            }
        }
        let kr: Vec<_> = (0..m)
            .filter(|&i| keep[i])
            .map(|i| rows[i].clone())
            .collect();
        let kb: Vec<_> = (0..m).filter(|&i| keep[i]).map(|i| bs[i]).collect();
        Ok(from_rows(self.dim(), &kr, &kb))
    }

    /// Is `self ⊆ other`? (One support LP per row of `other`.)
    pub(crate) fn is_subset_of(&self, other: &Polytope) -> Result<bool> {
        check_dim("subset test", self.dim(), other.dim())?;
        if self.is_empty()? {
            return Ok(true);
        }
        for i in 0..other.n_rows() {
            let a = other.A.row(i).transpose();
            match self.support(&a)? {
                Some(h) if h <= other.b[i] + tol::REDUNDANT * (1.0 + a.norm()) => {}
                _ => return Ok(false),
            }
        }
        Ok(true)
    }

    /// Pontryagin difference with a mapped box, `P ⊖ E W = { x : x + E w ∈ P  ∀ w ∈ W }` with
    /// `W = { lo <= w <= hi }` (`E = None` is the identity). Exact row by row:
    /// `a_i'x <= b_i - h_{EW}(a_i)` with the support function of the box
    /// `h_{EW}(a) = (E'a)'c + |E'a|'r` (centre `c`, half-widths `r`).
    pub(crate) fn pontryagin_diff_box(
        &self,
        E: Option<&DMatrix<f64>>,
        lo: &[f64],
        hi: &[f64],
    ) -> Result<Polytope> {
        check_dim("box bounds", lo.len(), hi.len())?;
        let ea = match E {
            Some(E) => {
                check_dim("E rows", self.dim(), E.nrows())?;
                check_dim("E columns and box", E.ncols(), lo.len())?;
                &self.A * E
            }
            None => {
                check_dim("box and polytope", self.dim(), lo.len())?;
                self.A.clone()
            }
        };
        let mut b = self.b.clone();
        for i in 0..self.n_rows() {
            let mut h = 0.0;
            for j in 0..lo.len() {
                let (c, r) = (0.5 * (lo[j] + hi[j]), 0.5 * (hi[j] - lo[j]));
                h += ea[(i, j)] * c + ea[(i, j)].abs() * r;
            }
            b[i] -= h;
        }
        Polytope::new(self.A.clone(), b)
    }

    /// Exact projection onto the first `k` coordinates by Fourier-Motzkin elimination of the
    /// last `n - k` ones, one at a time, each followed by [`Polytope::minimal`] (without it
    /// the row count grows doubly exponentially; with it this is practical for the few
    /// eliminated coordinates of one-step sets).
    pub(crate) fn project(&self, k: usize) -> Result<Polytope> {
        if k > self.dim() {
            return Err(MpcError::Dimension {
                what: "projection target",
                expected: self.dim(),
                found: k,
            });
        }
        let mut p = self.minimal()?;
        while p.dim() > k {
            p = p.eliminate_last()?.minimal()?;
        }
        Ok(p)
    }

    /// One Fourier-Motzkin step: eliminate the last coordinate.
    fn eliminate_last(&self) -> Result<Polytope> {
        let n = self.dim();
        let j = n - 1;
        let (mut pos, mut neg, mut zero) = (Vec::new(), Vec::new(), Vec::new());
        for i in 0..self.n_rows() {
            let a = self.A[(i, j)];
            let norm = self.A.row(i).norm().max(tol::ZERO_COEFF);
            if a > tol::ZERO_COEFF * norm {
                pos.push(i);
            } else if a < -tol::ZERO_COEFF * norm {
                neg.push(i);
            } else {
                zero.push(i);
            }
        }
        let mut rows = Vec::new();
        let mut bs = Vec::new();
        for &i in &zero {
            rows.push(self.A.row(i).columns(0, j).into_owned());
            bs.push(self.b[i]);
        }
        // a_p x' + alpha_p y <= b_p (alpha_p > 0) and a_n x' + alpha_n y <= b_n (alpha_n < 0)
        // give (-alpha_n) a_p + alpha_p a_n  <=  (-alpha_n) b_p + alpha_p b_n.
        for &p in &pos {
            for &q in &neg {
                let (ap, an) = (self.A[(p, j)], -self.A[(q, j)]);
                let row = self.A.row(p).columns(0, j) * an + self.A.row(q).columns(0, j) * ap;
                rows.push(row.into_owned());
                bs.push(an * self.b[p] + ap * self.b[q]);
            }
        }
        Ok(from_rows(j, &rows, &bs))
    }

    /// Robust one-step set (the `Pre` operator of controllable sets):
    /// `Pre(Ω) = { x : ∃ u ∈ U, A x + B u + E w ∈ Ω  ∀ w ∈ W }`
    /// `       = proj_x { (x, u) : H_Ω (A x + B u) <= h_Ω - h_{EW}(H_Ω),  u ∈ U }`
    /// with `W` a box (`disturbance = None` is the nominal `Pre`). Exact: the Pontryagin
    /// difference is row-wise exact for a box and the projection is Fourier-Motzkin.
    pub(crate) fn pre(
        &self,
        A: &DMatrix<f64>,
        B: &DMatrix<f64>,
        U: &Polytope,
        disturbance: Option<(&DMatrix<f64>, &[f64], &[f64])>,
    ) -> Result<Polytope> {
        let n = self.dim();
        check_dim("A rows", n, A.nrows())?;
        check_dim("A columns", n, A.ncols())?;
        check_dim("B rows", n, B.nrows())?;
        check_dim("U dimension", B.ncols(), U.dim())?;
        let target = match disturbance {
            Some((E, lo, hi)) => self.pontryagin_diff_box(Some(E), lo, hi)?,
            None => self.clone(),
        };
        let m = B.ncols();
        let (r1, r2) = (target.n_rows(), U.n_rows());
        let mut L = DMatrix::zeros(r1 + r2, n + m);
        L.view_mut((0, 0), (r1, n)).copy_from(&(&target.A * A));
        L.view_mut((0, n), (r1, m)).copy_from(&(&target.A * B));
        L.view_mut((r1, n), (r2, m)).copy_from(&U.A);
        let b = DVector::from_iterator(r1 + r2, target.b.iter().chain(U.b.iter()).copied());
        Polytope::new(L, b)?.project(n)
    }
}

fn from_rows(n: usize, rows: &[RowDVector<f64>], bs: &[f64]) -> Polytope {
    let mut A = DMatrix::zeros(rows.len(), n);
    for (i, r) in rows.iter().enumerate() {
        A.set_row(i, r);
    }
    Polytope {
        A,
        b: DVector::from_column_slice(bs),
    }
}

/// Rows of a normalised polytope with exact-direction duplicates merged (smallest `b` kept).
fn dedup_rows(p: &Polytope) -> (Vec<RowDVector<f64>>, Vec<f64>) {
    let mut rows: Vec<RowDVector<f64>> = Vec::new();
    let mut bs: Vec<f64> = Vec::new();
    'outer: for i in 0..p.n_rows() {
        let a = p.A.row(i).into_owned();
        for (k, r) in rows.iter().enumerate() {
            if (r - &a).amax() <= 1e-12 {
                bs[k] = bs[k].min(p.b[i]);
                continue 'outer;
            }
        }
        rows.push(a);
        bs.push(p.b[i]);
    }
    (rows, bs)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn square() -> Polytope {
        Polytope::from_box(&[-1.0, -1.0], &[1.0, 1.0]).unwrap()
    }

    #[test]
    fn redundant_rows_go_and_facets_stay() {
        // The square plus x + y <= 5 (redundant), a duplicate of x <= 1 scaled by 3, and
        // x + y <= 1.5 (cuts a corner: a facet).
        let mut A = square().A().clone().insert_rows(4, 3, 0.0);
        let mut b = square().b().clone().insert_rows(4, 3, 0.0);
        A.set_row(4, &RowDVector::from_row_slice(&[1.0, 1.0]));
        b[4] = 5.0;
        A.set_row(5, &RowDVector::from_row_slice(&[3.0, 0.0]));
        b[5] = 3.0;
        A.set_row(6, &RowDVector::from_row_slice(&[1.0, 1.0]));
        b[6] = 1.5;
        let p = Polytope::new(A, b).unwrap().minimal().unwrap();
        assert_eq!(p.n_rows(), 5);
        assert!(p.contains(&DVector::from_column_slice(&[0.75, 0.75])));
        assert!(!p.contains(&DVector::from_column_slice(&[0.9, 0.9])));
    }

    #[test]
    fn chebyshev_of_a_box_and_of_an_empty_set() {
        let p = Polytope::from_box(&[0.0, 0.0], &[4.0, 2.0]).unwrap();
        match p.chebyshev().unwrap() {
            Chebyshev::Ball { center, radius } => {
                assert!((radius - 1.0).abs() < 1e-7);
                assert!((center[1] - 1.0).abs() < 1e-6);
            }
            other => panic!("{other:?}"),
        }
        let e = Polytope::from_box(&[1.0], &[0.0]).unwrap();
        assert!(e.is_empty().unwrap());
        assert!(!e.is_full_dimensional().unwrap());
        let flat = Polytope::from_box(&[0.0, 0.0], &[1.0, 0.0]).unwrap();
        assert!(!flat.is_empty().unwrap());
        assert!(!flat.is_full_dimensional().unwrap());
    }

    #[test]
    fn pontryagin_difference_of_boxes_is_a_box() {
        let d = Polytope::from_box(&[-2.0, -3.0], &[2.0, 3.0])
            .unwrap()
            .pontryagin_diff_box(None, &[-0.5, -1.0], &[1.0, 1.0])
            .unwrap();
        let want = Polytope::from_box(&[-1.5, -2.0], &[1.0, 2.0]).unwrap();
        assert!(d.is_subset_of(&want).unwrap() && want.is_subset_of(&d).unwrap());
    }

    #[test]
    fn projection_of_a_rotated_square_is_an_interval() {
        // |x| + |y| <= 1 projected on x is [-1, 1].
        let A = DMatrix::from_row_slice(4, 2, &[1.0, 1.0, 1.0, -1.0, -1.0, 1.0, -1.0, -1.0]);
        let p = Polytope::new(A, DVector::from_element(4, 1.0)).unwrap();
        let x = p.project(1).unwrap();
        let want = Polytope::from_box(&[-1.0], &[1.0]).unwrap();
        assert!(x.is_subset_of(&want).unwrap() && want.is_subset_of(&x).unwrap());
    }

    #[test]
    fn pre_of_a_box_under_an_integrator() {
        // x+ = x + u + w, |u| <= 1, |w| <= 0.25, target |x+| <= 1: Pre = |x| <= 1.75.
        let omega = Polytope::from_box(&[-1.0], &[1.0]).unwrap();
        let U = Polytope::from_box(&[-1.0], &[1.0]).unwrap();
        let one = DMatrix::from_element(1, 1, 1.0);
        let pre = omega
            .pre(&one, &one, &U, Some((&one, &[-0.25], &[0.25])))
            .unwrap();
        let want = Polytope::from_box(&[-1.75], &[1.75]).unwrap();
        assert!(pre.is_subset_of(&want).unwrap() && want.is_subset_of(&pre).unwrap());
    }
}

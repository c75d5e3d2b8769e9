//! Online evaluation of an explicit law: point location by a binary search tree over
//! hyperplanes (Tøndel, Johansen, Bemporad, "Evaluation of piecewise affine control via
//! binary search tree", Automatica 39, 2003), with the outer boundary kept.
//!
//! The law is `u(θ) = K_j θ + k_j` on region `R_i = { θ : A_i θ <= b_i }`, `j = law(i)`.
//! Each inner node holds a hyperplane `h'θ = c` (a facet of some region) and sends `θ` left
//! when `h'θ <= c`. Each leaf holds two lists of regions:
//! - the **primary** regions: those with points clearly on the leaf's side of every
//!   hyperplane above it (by more than [`PRIMARY_TOL`]). The tree splits until one primary
//!   region is left, so a point inside the domain is normally decided by one region, and
//!   only by the rows of it that the leaf's cell does not already imply: none in the
//!   interior of the domain, the outer-boundary rows near it. That test is what makes
//!   "outside the domain" exact (a tree that stops at one law per leaf without it answers
//!   "inside" everywhere; MPT3's does).
//! - the **fallback** regions: every region that comes within [`SPLIT_TOL`] of the cell
//!   (primary ones included, in region order), tested only when no primary region holds
//!   the point strictly, so that the slack [`CONTAINS_TOL`] closes the slivers left by
//!   discarded thin regions exactly as `ExplicitLaw::locate_scan` (the tests' reference) does.
//!
//! Layout, and why (issue 3 asks for under 100 ns): every inner node is one stride of a
//! flat `f64` array, `(h, c, children)`, the two child indices packed into the bits of the
//! last slot, so one node is one cache line at most (40 bytes in 3-D); leaf rows are stored
//! as `(a, b + strict tol, b + slack tol)`, so the strict and the slack test come from the
//! same dot product in one pass; the parameter dimension is a const generic for `n <= 4`
//! (dispatched once per call), so the dot products unroll. Everything is checked once at
//! load ([`ExplicitLaw::validate`]); evaluation allocates nothing.
//!
//! The outer box: a primary region's rows that are the domain's outermost axis-aligned
//! faces (`±θ_j <= c`, the parameter box of most tables) are not stored in the leaf; one
//! comparison per coordinate against that box, before the leaf, decides them for every
//! region at once (a point outside it goes to the exact fallback test). For the small
//! tables that is most of the leaf's work.
//!
//! The file stores the regions, the laws, the tree by index and the leaves' row lists as
//! indices into the regions' rows (not copies): the in-memory layout is rebuilt from it at
//! load in one linear pass, no LP, deterministic.

use std::collections::HashMap;

use nalgebra::DVector;
use serde::{Deserialize, Deserializer, Serialize, Serializer};

use super::error::{MpcError, Result, check_dim};
use super::mpqp::Region;
use super::polytope::Polytope;

/// Slack of the point-in-region test (unit rows): the generator's, see
/// [`crate::mpc::polytope::tol::CONTAINS`].
pub(crate) const CONTAINS_TOL: f64 = crate::mpc::polytope::tol::CONTAINS;
/// The strict test (a point inside by this margin is in the region without slack).
pub(crate) const STRICT_TOL: f64 = 1e-12;
/// A region is sent to both sides of a hyperplane unless it clears it by this much: larger
/// than [`CONTAINS_TOL`], so a point on a hyperplane always reaches every region holding it
/// (in the fallback lists).
pub(crate) const SPLIT_TOL: f64 = 10.0 * CONTAINS_TOL;
/// A region is primary on a side of a hyperplane when it reaches past it by more than this:
/// below the regions' minimum width (`2 FULL_DIM`), so every region is primary on at least
/// one side, and above the disagreement between two neighbours' copies of their shared facet
/// (LP error, and the 1e-8 quantisation that merges them into one hyperplane), so that
/// facet separates them. Only the fast path depends on it: the fallback lists decide.
pub(crate) const PRIMARY_TOL: f64 = 0.5 * crate::mpc::polytope::tol::FULL_DIM;
/// A region's row is left out of a leaf's test when the cell gives `a'θ <= b + IMPLIED_TOL`
/// anyway: below [`CONTAINS_TOL`], so a point let through by a dropped row is one the slack
/// test would accept too (the answer "inside" never changes), and above the disagreement of
/// the cell's copy of a shared facet with the region's own (see [`PRIMARY_TOL`]).
const IMPLIED_TOL: f64 = 1e-8;
/// Deepest tree built (a bound on the explicit stack, never reached by the tables).
const MAX_DEPTH: usize = 48;
/// A child index with this bit set is a leaf.
const LEAF: u32 = 1 << 31;

/// What the file stores (format version 2; see the module doc).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct LawFile {
    n: usize,
    m: usize,
    /// Region `i` has rows `row_start[i]..row_start[i+1]` (unit normals).
    row_start: Vec<u32>,
    row_a: Vec<f64>,
    row_b: Vec<f64>,
    region_law: Vec<u32>,
    /// Law `j`: `K` row-major `m x n` at `j*m*n`, `k` at `j*m`.
    law_K: Vec<f64>,
    law_k: Vec<f64>,
    hyper_a: Vec<f64>,
    hyper_b: Vec<f64>,
    /// Split `k` tests hyperplane `split_hyper[k]`; `split_child[k]` = (left, right), each a
    /// later split or `LEAF | leaf`.
    split_hyper: Vec<u32>,
    split_child: Vec<[u32; 2]>,
    /// A split index or `LEAF | leaf`.
    root: u32,
    /// Leaf `l`: primary entries `leaf_primary[l]..leaf_primary[l+1]`.
    leaf_primary: Vec<u32>,
    /// Primary entry `e`: its region and the rows to test, `primary_rows[primary_row_start[e]
    /// ..primary_row_start[e+1]]`, as indices into the region rows.
    primary_region: Vec<u32>,
    primary_row_start: Vec<u32>,
    primary_rows: Vec<u32>,
    /// Leaf `l`: fallback regions `fallback_region[leaf_fallback[l]..leaf_fallback[l+1]]`,
    /// tested with all their rows.
    leaf_fallback: Vec<u32>,
    fallback_region: Vec<u32>,
    depth: u32,
}

/// One region to test in a leaf: rows `rows.0..rows.1` of [`Flat::rows`].
#[derive(Debug, Clone, Copy)]
struct Entry {
    region: u32,
    law: u32,
    rows: (u32, u32),
}

/// A leaf: entries `primary` and `fallback` (ranges of [`Flat::entries`]).
#[derive(Debug, Clone, Copy)]
struct Leaf {
    primary: (u32, u32),
    fallback: (u32, u32),
}

/// The evaluation layout, built from a [`LawFile`] at load (module doc).
#[derive(Debug, Clone)]
struct Flat {
    /// Split `k`: `split[k*(n+2)..]` = `h` (n), `c`, the children packed as
    /// `left | right << 32` in the bits of an `f64` (never used as a number).
    split: Vec<f64>,
    root: u32,
    leaves: Vec<Leaf>,
    entries: Vec<Entry>,
    /// Stride `n+2`: `a` (n), `b + STRICT_TOL`, `b + CONTAINS_TOL`. The regions' own rows
    /// first (region `i` at `row_start[i]`), then the leaves' reduced rows.
    rows: Vec<f64>,
    /// Law `j`, output `r`: `laws[(j*m + r)*(n+1)..]` = `K_r` (n), `k_r`.
    laws: Vec<f64>,
    /// The outer box (module doc), already widened by [`STRICT_TOL`]: `lo[j] <= θ_j <=
    /// hi[j]` decides every dropped row strictly (`±inf` where no row was dropped).
    box_lo: Vec<f64>,
    box_hi: Vec<f64>,
    /// Whether any row was dropped for the box (else the comparison is skipped).
    has_box: bool,
}

/// How a region holds a point.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Held {
    Strictly,
    WithSlack,
    No,
}

/// The parameter dimension, known at compile time ([`Fixed`]) or not ([`Runtime`]).
trait Dim: Copy {
    fn n(self) -> usize;
}
#[derive(Clone, Copy)]
struct Fixed<const N: usize>;
impl<const N: usize> Dim for Fixed<N> {
    #[inline(always)]
    fn n(self) -> usize {
        N
    }
}
#[derive(Clone, Copy)]
struct Runtime(usize);
impl Dim for Runtime {
    #[inline(always)]
    fn n(self) -> usize {
        self.0
    }
}

#[inline(always)]
fn dot<D: Dim>(d: D, a: &[f64], x: &[f64]) -> f64 {
    let (a, x) = (&a[..d.n()], &x[..d.n()]);
    let mut v = 0.0;
    for j in 0..d.n() {
        v += a[j] * x[j];
    }
    v
}

/// Depth and leaf statistics of a tree (`chameleon tables bench` prints them).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct TreeStats {
    pub(crate) regions: usize,
    pub(crate) laws: usize,
    pub(crate) splits: usize,
    pub(crate) leaves: usize,
    pub(crate) depth_max: usize,
    /// Over leaves, each counted once.
    pub(crate) depth_mean: f64,
    pub(crate) primary_max: usize,
    pub(crate) primary_mean: f64,
    /// Rows tested in a leaf's primary entries (what a point inside the domain costs).
    pub(crate) primary_rows_max: usize,
    pub(crate) primary_rows_mean: f64,
    pub(crate) fallback_max: usize,
    pub(crate) fallback_mean: f64,
}

/// A piecewise-affine law with its search tree.
#[derive(Debug, Clone)]
pub struct ExplicitLaw {
    file: LawFile,
    flat: Flat,
}

impl PartialEq for ExplicitLaw {
    /// The evaluation layout is a function of the file data.
    fn eq(&self, other: &Self) -> bool {
        self.file == other.file
    }
}

impl Serialize for ExplicitLaw {
    fn serialize<S: Serializer>(&self, s: S) -> std::result::Result<S::Ok, S::Error> {
        self.file.serialize(s)
    }
}

impl<'de> Deserialize<'de> for ExplicitLaw {
    /// Validates everything, so a law read from a file cannot index out of bounds or loop.
    fn deserialize<D: Deserializer<'de>>(d: D) -> std::result::Result<Self, D::Error> {
        let file = LawFile::deserialize(d)?;
        Self::from_file(file)
            .map_err(|e| serde::de::Error::custom(format!("inconsistent law: {e}")))
    }
}

/// Which sides of a hyperplane a region reaches: within [`SPLIT_TOL`] (`left`, `right`) and
/// clearly, by more than [`PRIMARY_TOL`] (`primary_left`, `primary_right`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
struct Side {
    left: bool,
    right: bool,
    primary_left: bool,
    primary_right: bool,
}

/// A cell of the tree: half-spaces `h'θ <= c`.
type Cell = Vec<(Vec<f64>, f64)>;

/// One node to build: its slot, primary and fallback regions, depth, cell.
struct Pending {
    slot: Slot,
    primary: Vec<usize>,
    fallback: Vec<usize>,
    depth: usize,
    cell: Cell,
}

/// Where a built node's index goes.
#[derive(Clone, Copy)]
enum Slot {
    Root,
    Child(usize, usize),
}

impl ExplicitLaw {
    /// Builds the law from the first `m` outputs of each region's optimiser (for MPC, the
    /// first input `u_0`), merging regions whose laws agree to 1e-9 into one law.
    pub fn new(regions: &[Region], m: usize) -> Result<Self> {
        let Some(first) = regions.first() else {
            return Err(MpcError::Empty {
                what: "explicit law (no regions)",
            });
        };
        let n = first.polytope.dim();
        let mut f = LawFile {
            n,
            m,
            row_start: vec![0],
            row_a: Vec::new(),
            row_b: Vec::new(),
            region_law: Vec::new(),
            law_K: Vec::new(),
            law_k: Vec::new(),
            hyper_a: Vec::new(),
            hyper_b: Vec::new(),
            split_hyper: Vec::new(),
            split_child: Vec::new(),
            root: LEAF,
            leaf_primary: vec![0],
            primary_region: Vec::new(),
            primary_row_start: vec![0],
            primary_rows: Vec::new(),
            leaf_fallback: vec![0],
            fallback_region: Vec::new(),
            depth: 0,
        };
        let mut laws: Vec<(Vec<f64>, Vec<f64>)> = Vec::new();
        for r in regions {
            check_dim("region dimension", n, r.polytope.dim())?;
            if r.Z.nrows() < m {
                return Err(MpcError::Dimension {
                    what: "law outputs",
                    expected: m,
                    found: r.Z.nrows(),
                });
            }
            let p = r.polytope.normalized();
            for i in 0..p.n_rows() {
                f.row_a.extend(p.A().row(i).iter());
                f.row_b.push(p.b()[i]);
            }
            f.row_start.push(f.row_b.len() as u32);
            let K: Vec<f64> = (0..m)
                .flat_map(|i| (0..n).map(move |j| (i, j)))
                .map(|(i, j)| r.Z[(i, j)])
                .collect();
            let k: Vec<f64> = (0..m).map(|i| r.zeta[i]).collect();
            let same = |a: &[f64], b: &[f64]| {
                a.iter()
                    .zip(b)
                    .all(|(x, y)| (x - y).abs() <= 1e-9 * (1.0 + x.abs().max(y.abs())))
            };
            let j = match laws
                .iter()
                .position(|(K2, k2)| same(K2, &K) && same(k2, &k))
            {
                Some(j) => j,
                None => {
                    f.law_K.extend(&K);
                    f.law_k.extend(&k);
                    laws.push((K, k));
                    laws.len() - 1
                }
            };
            f.region_law.push(j as u32);
        }
        build(&mut f, regions)?;
        // Cannot fail for a tree built here; checked all the same.
        Self::from_file(f).map_err(|message| MpcError::Problem {
            name: "explicit law".into(),
            message: format!("the built search tree is inconsistent: {message}"),
        })
    }

    /// Checks the file data and builds the evaluation layout.
    fn from_file(file: LawFile) -> std::result::Result<Self, String> {
        validate_file(&file)?;
        let flat = flatten(&file);
        Ok(Self { file, flat })
    }

    pub fn n_regions(&self) -> usize {
        self.file.region_law.len()
    }
    pub fn n_laws(&self) -> usize {
        self.file.law_k.len() / self.file.m.max(1)
    }
    /// Inner nodes and leaves.
    pub fn n_nodes(&self) -> usize {
        self.file.split_hyper.len() + self.flat.leaves.len()
    }
    pub fn depth(&self) -> usize {
        self.file.depth as usize
    }
    pub fn n_theta(&self) -> usize {
        self.file.n
    }
    pub fn n_out(&self) -> usize {
        self.file.m
    }

    /// Depth and leaf sizes (the cost model of [`Self::locate`]).
    pub fn stats(&self) -> TreeStats {
        let f = &self.file;
        let mut depths = Vec::with_capacity(self.flat.leaves.len());
        let mut stack = vec![(f.root, 0usize)];
        while let Some((node, d)) = stack.pop() {
            if node & LEAF != 0 {
                depths.push(d);
            } else {
                let [l, r] = f.split_child[node as usize];
                stack.push((l, d + 1));
                stack.push((r, d + 1));
            }
        }
        let leaves = &self.flat.leaves;
        let count = leaves.len().max(1) as f64;
        let primary = |l: &Leaf| (l.primary.1 - l.primary.0) as usize;
        let fallback = |l: &Leaf| (l.fallback.1 - l.fallback.0) as usize;
        let rows = |l: &Leaf| {
            self.flat.entries[l.primary.0 as usize..l.primary.1 as usize]
                .iter()
                .map(|e| (e.rows.1 - e.rows.0) as usize)
                .sum::<usize>()
        };
        TreeStats {
            regions: self.n_regions(),
            laws: self.n_laws(),
            splits: f.split_hyper.len(),
            leaves: leaves.len(),
            depth_max: depths.iter().copied().max().unwrap_or(0),
            depth_mean: depths.iter().sum::<usize>() as f64 / depths.len().max(1) as f64,
            primary_max: leaves.iter().map(primary).max().unwrap_or(0),
            primary_mean: leaves.iter().map(primary).sum::<usize>() as f64 / count,
            primary_rows_max: leaves.iter().map(rows).max().unwrap_or(0),
            primary_rows_mean: leaves.iter().map(rows).sum::<usize>() as f64 / count,
            fallback_max: leaves.iter().map(fallback).max().unwrap_or(0),
            fallback_mean: leaves.iter().map(fallback).sum::<usize>() as f64 / count,
        }
    }

    /// The region holding `theta`, or `None` outside the domain (or for a non-finite
    /// `theta`). No allocation.
    ///
    /// # Panics
    /// If `theta.len()` is not the parameter dimension (a programming error).
    #[inline]
    pub fn locate(&self, theta: &[f64]) -> Option<usize> {
        self.find(theta).map(|e| e.region as usize)
    }

    /// The leaf entry holding `theta` (dimension dispatch, once per call).
    #[inline]
    fn find(&self, theta: &[f64]) -> Option<Entry> {
        assert_eq!(theta.len(), self.file.n, "parameter dimension");
        match self.file.n {
            1 => self.find_in(Fixed::<1>, theta),
            2 => self.find_in(Fixed::<2>, theta),
            3 => self.find_in(Fixed::<3>, theta),
            4 => self.find_in(Fixed::<4>, theta),
            n => self.find_in(Runtime(n), theta),
        }
    }

    #[inline(always)]
    fn find_in<D: Dim>(&self, d: D, theta: &[f64]) -> Option<Entry> {
        let n = d.n();
        let theta = &theta[..n];
        // NaN would fail every comparison and could reach a leaf with nothing to test.
        if !theta.iter().all(|x| x.is_finite()) {
            return None;
        }
        let fl = &self.flat;
        let stride = n + 2;
        let mut node = fl.root;
        while node & LEAF == 0 {
            let k = node as usize * stride;
            debug_assert!(k + stride <= fl.split.len());
            // SAFETY: `validate_file` checked every child index: a split index is below
            // the split count (and `flatten` wrote `stride` numbers per split).
            let w = unsafe { fl.split.get_unchecked(k..k + stride) };
            let v = dot(d, w, theta);
            let children = w[n + 1].to_bits();
            node = if v <= w[n] {
                children as u32
            } else {
                (children >> 32) as u32
            };
        }
        let l = (node & !LEAF) as usize;
        debug_assert!(l < fl.leaves.len());
        // SAFETY: a leaf index is below the leaf count (`validate_file`), and `flatten`
        // made one `Leaf` per leaf with ranges inside `entries`.
        let leaf = unsafe { *fl.leaves.get_unchecked(l) };
        let entries = |(s, e): (u32, u32)| {
            debug_assert!(s <= e && e as usize <= fl.entries.len());
            // SAFETY: as above.
            unsafe { fl.entries.get_unchecked(s as usize..e as usize) }
        };
        let in_box = !fl.has_box
            || (0..n).all(|j| {
                // SAFETY: `flatten` made `box_lo` and `box_hi` of length `n`.
                let (lo, hi) =
                    unsafe { (*fl.box_lo.get_unchecked(j), *fl.box_hi.get_unchecked(j)) };
                theta[j] >= lo && theta[j] <= hi
            });
        if in_box {
            for e in entries(leaf.primary) {
                if self.strictly_held(d, e, theta) {
                    return Some(*e);
                }
            }
        }
        // Only in a slack band or outside the domain: the exact test of every region near
        // the cell, first strictly, else with slack (as `locate_scan`).
        let mut slack = None;
        for e in entries(leaf.fallback) {
            match self.held(d, e, theta) {
                Held::Strictly => return Some(*e),
                Held::WithSlack if slack.is_none() => slack = Some(*e),
                _ => {}
            }
        }
        slack
    }

    /// An entry's rows (stride `n+2`).
    #[inline(always)]
    fn entry_rows(&self, stride: usize, e: &Entry) -> &[f64] {
        let (s, t) = (e.rows.0 as usize * stride, e.rows.1 as usize * stride);
        debug_assert!(s <= t && t <= self.flat.rows.len());
        // SAFETY: `flatten` made every entry's row range inside `rows` (from validated
        // region offsets and row indices).
        unsafe { self.flat.rows.get_unchecked(s..t) }
    }

    /// Whether the entry's rows hold `theta` strictly (the fast path: one compare per row).
    #[inline(always)]
    fn strictly_held<D: Dim>(&self, d: D, e: &Entry, theta: &[f64]) -> bool {
        let n = d.n();
        self.entry_rows(n + 2, e)
            .chunks_exact(n + 2)
            .all(|w| dot(d, w, theta) <= w[n])
    }

    /// One pass over an entry's rows: the strict and the slack test from the same products.
    // `!(v <= b)`: a NaN product (huge finite θ can overflow to inf - inf) counts as outside.
    #[allow(clippy::neg_cmp_op_on_partial_ord)]
    #[inline(always)]
    fn held<D: Dim>(&self, d: D, e: &Entry, theta: &[f64]) -> Held {
        let n = d.n();
        let mut strict = true;
        for w in self.entry_rows(n + 2, e).chunks_exact(n + 2) {
            let v = dot(d, w, theta);
            if !(v <= w[n + 1]) {
                return Held::No;
            }
            strict &= v <= w[n];
        }
        if strict {
            Held::Strictly
        } else {
            Held::WithSlack
        }
    }

    /// `u = K θ + k` of the region holding `theta` written to `u`; the region, or `None`
    /// (and `u` untouched) outside the domain. No allocation.
    ///
    /// # Panics
    /// If the slices do not have the law's dimensions (a programming error).
    #[inline]
    pub fn evaluate(&self, theta: &[f64], u: &mut [f64]) -> Option<usize> {
        assert_eq!(u.len(), self.file.m, "output dimension");
        let e = self.find(theta)?;
        let (n, m) = (self.file.n, self.file.m);
        let stride = n + 1;
        let base = e.law as usize * m * stride;
        debug_assert!(base + m * stride <= self.flat.laws.len());
        // SAFETY: an entry's law is a validated region's law (`validate_file`: below the
        // law count), and `flatten` wrote `m (n+1)` numbers per law.
        let law = unsafe { self.flat.laws.get_unchecked(base..base + m * stride) };
        for (w, ur) in law.chunks_exact(stride).zip(u.iter_mut()) {
            *ur = w[n] + w[..n].iter().zip(theta).map(|(x, y)| x * y).sum::<f64>();
        }
        Some(e.region as usize)
    }

    /// Checks every index and length (done at load; see [`Self::validate`]'s callers).
    pub(crate) fn validate(&self) -> std::result::Result<(), String> {
        validate_file(&self.file)
    }

    /// Region `i` as `A θ <= b` (rows in row-major order).
    pub fn region_rows(&self, i: usize) -> (Vec<f64>, Vec<f64>) {
        let f = &self.file;
        let (s, e) = (f.row_start[i] as usize, f.row_start[i + 1] as usize);
        (f.row_a[s * f.n..e * f.n].to_vec(), f.row_b[s..e].to_vec())
    }

    /// The law index of region `i`.
    pub(crate) fn region_law(&self, i: usize) -> usize {
        self.file.region_law[i] as usize
    }

    /// How region `i` holds `theta`, by its own rows.
    fn region_holds(&self, i: usize, theta: &[f64]) -> Held {
        let f = &self.file;
        let e = Entry {
            region: i as u32,
            law: f.region_law[i],
            rows: (f.row_start[i], f.row_start[i + 1]),
        };
        self.held(Runtime(f.n), &e, theta)
    }

    /// The first region holding `theta` with slack [`CONTAINS_TOL`], testing every region
    /// (the reference for feasibility in tests).
    pub fn locate_linear(&self, theta: &[f64]) -> Option<usize> {
        if !theta.iter().all(|x| x.is_finite()) {
            return None;
        }
        (0..self.n_regions()).find(|&i| self.region_holds(i, theta) != Held::No)
    }

    /// What [`Self::locate`] answers, by testing every region: the first region holding
    /// `theta` strictly, else the first holding it with slack (the reference for tests).
    /// The tree answers the same except within [`PRIMARY_TOL`] of a facet shared by two
    /// regions, where it may return the other one (both hold the point).
    #[cfg(test)]
    pub(crate) fn locate_scan(&self, theta: &[f64]) -> Option<usize> {
        if !theta.iter().all(|x| x.is_finite()) {
            return None;
        }
        let mut slack = None;
        for i in 0..self.n_regions() {
            match self.region_holds(i, theta) {
                Held::Strictly => return Some(i),
                Held::WithSlack if slack.is_none() => slack = Some(i),
                _ => {}
            }
        }
        slack
    }
}

/// Checks every index and length of the file data, so that [`flatten`] and evaluation
/// cannot index out of bounds or loop: children always come after their parent.
fn validate_file(f: &LawFile) -> std::result::Result<(), String> {
    let (n, m) = (f.n, f.m);
    let r = f.region_law.len();
    if n == 0 || m == 0 {
        return Err("zero parameter or output dimension".into());
    }
    if r == 0 || r >= LEAF as usize {
        return Err("no regions, or too many".into());
    }
    let offsets = |v: &[u32], len: usize, total: usize, what: &str| {
        if v.len() != len + 1
            || v.first() != Some(&0)
            || v.windows(2).any(|w| w[0] > w[1])
            || v.last().map(|&x| x as usize) != Some(total)
        {
            Err(format!("{what} offsets are inconsistent"))
        } else {
            Ok(())
        }
    };
    let rows = f.row_b.len();
    offsets(&f.row_start, r, rows, "region row")?;
    if f.row_a.len() != rows * n || rows >= LEAF as usize {
        return Err("region rows do not match their offsets".into());
    }
    let laws = f.law_k.len() / m;
    if f.law_k.len() != laws * m || f.law_K.len() != laws * m * n {
        return Err("law arrays have inconsistent lengths".into());
    }
    if f.region_law.iter().any(|&j| j as usize >= laws) {
        return Err("a region refers to a missing law".into());
    }
    let hyp = f.hyper_b.len();
    if f.hyper_a.len() != hyp * n {
        return Err("hyperplane arrays have inconsistent lengths".into());
    }
    let splits = f.split_hyper.len();
    let leaves = f.leaf_primary.len().saturating_sub(1);
    if f.split_child.len() != splits || splits >= LEAF as usize || leaves >= LEAF as usize {
        return Err("split arrays have inconsistent lengths".into());
    }
    let child_ok = |c: u32, parent: Option<usize>| {
        if c & LEAF != 0 {
            ((c & !LEAF) as usize) < leaves
        } else {
            (c as usize) < splits && parent.is_none_or(|p| c as usize > p)
        }
    };
    if !child_ok(f.root, None) {
        return Err("the root is an invalid index".into());
    }
    for (k, (&h, &[l, rr])) in f.split_hyper.iter().zip(&f.split_child).enumerate() {
        if h as usize >= hyp || !child_ok(l, Some(k)) || !child_ok(rr, Some(k)) {
            return Err(format!("tree node {k} has an invalid index"));
        }
    }
    let entries = f.primary_region.len();
    offsets(&f.leaf_primary, leaves, entries, "leaf primary")?;
    offsets(
        &f.primary_row_start,
        entries,
        f.primary_rows.len(),
        "primary row",
    )?;
    offsets(
        &f.leaf_fallback,
        leaves,
        f.fallback_region.len(),
        "leaf fallback",
    )?;
    if f.primary_region.iter().any(|&i| i as usize >= r)
        || f.fallback_region.iter().any(|&i| i as usize >= r)
    {
        return Err("a leaf entry refers to a missing region".into());
    }
    if f.primary_rows.iter().any(|&k| k as usize >= rows) {
        return Err("a leaf entry refers to a missing row".into());
    }
    if rows + f.primary_rows.len() >= LEAF as usize {
        return Err("too many rows".into());
    }
    let finite = |v: &[f64]| v.iter().all(|x| x.is_finite());
    if !(finite(&f.row_a)
        && finite(&f.row_b)
        && finite(&f.law_K)
        && finite(&f.law_k)
        && finite(&f.hyper_a)
        && finite(&f.hyper_b))
    {
        return Err("non-finite number".into());
    }
    Ok(())
}

/// The evaluation layout of validated file data (module doc). Linear in the file's size.
fn flatten(f: &LawFile) -> Flat {
    let n = f.n;
    let mut split = Vec::with_capacity(f.split_hyper.len() * (n + 2));
    for (&h, &[l, r]) in f.split_hyper.iter().zip(&f.split_child) {
        let h = h as usize;
        split.extend_from_slice(&f.hyper_a[h * n..(h + 1) * n]);
        split.push(f.hyper_b[h]);
        split.push(f64::from_bits(u64::from(l) | (u64::from(r) << 32)));
    }
    let outer = OuterBox::of(f);
    let mut rows = Vec::with_capacity((f.row_b.len() + f.primary_rows.len()) * (n + 2));
    let push_row = |rows: &mut Vec<f64>, k: usize| {
        rows.extend_from_slice(&f.row_a[k * n..(k + 1) * n]);
        rows.push(f.row_b[k] + STRICT_TOL);
        rows.push(f.row_b[k] + CONTAINS_TOL);
    };
    for k in 0..f.row_b.len() {
        push_row(&mut rows, k);
    }
    let mut entries = Vec::with_capacity(f.primary_region.len() + f.fallback_region.len());
    let mut leaves = Vec::with_capacity(f.leaf_primary.len().saturating_sub(1));
    for l in 0..f.leaf_primary.len().saturating_sub(1) {
        let p0 = entries.len() as u32;
        for e in f.leaf_primary[l] as usize..f.leaf_primary[l + 1] as usize {
            let r0 = (rows.len() / (n + 2)) as u32;
            let (s, t) = (
                f.primary_row_start[e] as usize,
                f.primary_row_start[e + 1] as usize,
            );
            for &k in &f.primary_rows[s..t] {
                if !outer.decides(f, k as usize) {
                    push_row(&mut rows, k as usize);
                }
            }
            let region = f.primary_region[e];
            entries.push(Entry {
                region,
                law: f.region_law[region as usize],
                rows: (r0, (rows.len() / (n + 2)) as u32),
            });
        }
        let p1 = entries.len() as u32;
        for &region in
            &f.fallback_region[f.leaf_fallback[l] as usize..f.leaf_fallback[l + 1] as usize]
        {
            let i = region as usize;
            entries.push(Entry {
                region,
                law: f.region_law[i],
                rows: (f.row_start[i], f.row_start[i + 1]),
            });
        }
        leaves.push(Leaf {
            primary: (p0, p1),
            fallback: (p1, entries.len() as u32),
        });
    }
    let mut laws = Vec::with_capacity(f.law_k.len() * (n + 1));
    for jr in 0..f.law_k.len() {
        laws.extend_from_slice(&f.law_K[jr * n..(jr + 1) * n]);
        laws.push(f.law_k[jr]);
    }
    let widen = |c: f64, by: f64| if c.is_finite() { c + by } else { c };
    let has_box = (0..f.row_b.len()).any(|k| outer.decides(f, k));
    Flat {
        split,
        root: f.root,
        leaves,
        entries,
        rows,
        laws,
        box_lo: outer.lo.iter().map(|&c| widen(c, -STRICT_TOL)).collect(),
        box_hi: outer.hi.iter().map(|&c| widen(c, STRICT_TOL)).collect(),
        has_box,
    }
}

/// The outermost axis-aligned faces of the regions (module doc): `hi[j]` the largest `c`
/// of a row `θ_j <= c`, `lo[j]` the smallest `-c` of a row `-θ_j <= c` (`±inf` if none).
struct OuterBox {
    lo: Vec<f64>,
    hi: Vec<f64>,
}

impl OuterBox {
    fn of(f: &LawFile) -> OuterBox {
        let n = f.n;
        let mut me = OuterBox {
            lo: vec![f64::INFINITY; n],
            hi: vec![f64::NEG_INFINITY; n],
        };
        for k in 0..f.row_b.len() {
            match Self::axis(f, k) {
                Some((j, true)) => me.hi[j] = me.hi[j].max(f.row_b[k]),
                Some((j, false)) => me.lo[j] = me.lo[j].min(-f.row_b[k]),
                None => {}
            }
        }
        for j in 0..n {
            if me.hi[j] == f64::NEG_INFINITY {
                me.hi[j] = f64::INFINITY;
            }
            if me.lo[j] == f64::INFINITY {
                me.lo[j] = f64::NEG_INFINITY;
            }
        }
        me
    }

    /// `Some((j, true))` for a row `θ_j <= c` exactly (`false`: `-θ_j <= c`): its product
    /// is then `±θ_j` exactly, so the box comparison is the row's own strict test.
    fn axis(f: &LawFile, k: usize) -> Option<(usize, bool)> {
        let a = &f.row_a[k * f.n..(k + 1) * f.n];
        let j = a.iter().position(|&x| x != 0.0)?;
        let rest_zero = a.iter().enumerate().all(|(i, &x)| i == j || x == 0.0);
        match a[j] {
            1.0 if rest_zero => Some((j, true)),
            -1.0 if rest_zero => Some((j, false)),
            _ => None,
        }
    }

    /// Whether row `k` is an outermost face, so the box decides it.
    fn decides(&self, f: &LawFile, k: usize) -> bool {
        match Self::axis(f, k) {
            Some((j, true)) => f.row_b[k] >= self.hi[j],
            Some((j, false)) => -f.row_b[k] <= self.lo[j],
            None => false,
        }
    }
}

/// The rows of region `i` that the cell does not imply (to [`IMPLIED_TOL`]), as indices
/// into the region rows. A point reaches the leaf only inside the cell, so a row with
/// `max_cell a'θ <= b` holds there anyway: what is left is mostly the outer boundary.
fn leaf_rows(f: &LawFile, i: usize, cell: Option<&Polytope>) -> Result<Vec<u32>> {
    let n = f.n;
    let mut out = Vec::new();
    for k in f.row_start[i] as usize..f.row_start[i + 1] as usize {
        let a = &f.row_a[k * n..(k + 1) * n];
        let implied = match cell {
            Some(cp) => match cp.support(&DVector::from_column_slice(a)) {
                Ok(Some(h)) => h <= f.row_b[k] + IMPLIED_TOL,
                _ => false,
            },
            None => false,
        };
        if !implied {
            out.push(k as u32);
        }
    }
    Ok(out)
}

/// Builds the tree (Tøndel et al. 2003, Algorithm 1, with sides decided per region rather
/// than per cell, module doc): split on the facet hyperplane that minimises the larger
/// side's primary regions (then their sum, then the fallback lists' sum) until one primary
/// region is left or no hyperplane separates them.
fn build(f: &mut LawFile, regions: &[Region]) -> Result<()> {
    let n = f.n;
    // Unique hyperplanes, sign-normalised (first non-zero entry positive).
    let mut hyper: Vec<(Vec<f64>, f64)> = Vec::new();
    let mut index: HashMap<Vec<i64>, usize> = HashMap::new();
    let mut region_hyper: Vec<Vec<usize>> = Vec::with_capacity(regions.len());
    for i in 0..regions.len() {
        let mut hs = Vec::new();
        for r in f.row_start[i] as usize..f.row_start[i + 1] as usize {
            let mut a = f.row_a[r * n..(r + 1) * n].to_vec();
            let mut c = f.row_b[r];
            if a.iter().find(|x| x.abs() > 1e-12).is_some_and(|x| *x < 0.0) {
                a.iter_mut().for_each(|x| *x = -*x);
                c = -c;
            }
            // Quantised key: equal hyperplanes from neighbouring regions coincide to far
            // better than 1e-8.
            let key: Vec<i64> = a
                .iter()
                .chain(std::iter::once(&c))
                .map(|x| (x * 1e8).round() as i64)
                .collect();
            let h = *index.entry(key).or_insert_with(|| {
                hyper.push((a, c));
                hyper.len() - 1
            });
            hs.push(h);
        }
        region_hyper.push(hs);
    }
    let boxes: Vec<(Vec<f64>, Vec<f64>)> = regions
        .iter()
        .map(|r| r.polytope.bounding_box())
        .collect::<Result<_>>()?;
    let mut sides: HashMap<(usize, usize), Side> = HashMap::new();
    let mut side = |r: usize, h: usize| -> Result<Side> {
        if let Some(s) = sides.get(&(r, h)) {
            return Ok(*s);
        }
        let (a, c) = &hyper[h];
        let (lo, hi) = &boxes[r];
        let (mut min, mut max) = (0.0, 0.0);
        for j in 0..n {
            let (p, q) = (a[j] * lo[j], a[j] * hi[j]);
            min += p.min(q);
            max += p.max(q);
        }
        // The box bounds are conservative; decide straddling regions exactly by LP.
        if min <= c + SPLIT_TOL && max >= c - SPLIT_TOL {
            let av = DVector::from_column_slice(a);
            let p: &Polytope = &regions[r].polytope;
            max = p.support(&av)?.unwrap_or(f64::INFINITY);
            min = -p.support(&(-av))?.unwrap_or(f64::INFINITY);
        }
        let s = Side {
            left: min <= c + SPLIT_TOL,
            right: max >= c - SPLIT_TOL,
            primary_left: min < c - PRIMARY_TOL,
            primary_right: max > c + PRIMARY_TOL,
        };
        sides.insert((r, h), s);
        Ok(s)
    };
    let mut used_hyper: HashMap<usize, u32> = HashMap::new();
    let all: Vec<usize> = (0..regions.len()).collect();
    let mut stack = vec![Pending {
        slot: Slot::Root,
        primary: all.clone(),
        fallback: all,
        depth: 0,
        cell: Vec::new(),
    }];
    let mut depth_max = 0;
    // Depth first, left before right: the node order (and so the file) is deterministic.
    while let Some(p) = stack.pop() {
        depth_max = depth_max.max(p.depth);
        let mut best: Option<(usize, (usize, usize, usize))> = None;
        if p.primary.len() > 1 && p.depth < MAX_DEPTH {
            let mut cands: Vec<usize> = p
                .primary
                .iter()
                .flat_map(|&i| region_hyper[i].iter().copied())
                .collect();
            cands.sort_unstable();
            cands.dedup();
            for h in cands {
                let (mut pl, mut pr, mut fl) = (0, 0, 0);
                for &i in &p.primary {
                    let s = side(i, h)?;
                    pl += usize::from(s.primary_left);
                    pr += usize::from(s.primary_right);
                }
                if pl.max(pr) >= p.primary.len() {
                    continue;
                }
                for &i in &p.fallback {
                    let s = side(i, h)?;
                    fl += usize::from(s.left) + usize::from(s.right);
                }
                let score = (pl.max(pr), pl + pr, fl);
                if best.is_none_or(|(_, b)| score < b) {
                    best = Some((h, score));
                }
            }
        }
        let node = match best {
            Some((h, _)) => {
                let hid = *used_hyper.entry(h).or_insert_with(|| {
                    f.hyper_a.extend(&hyper[h].0);
                    f.hyper_b.push(hyper[h].1);
                    (f.hyper_b.len() - 1) as u32
                });
                let k = f.split_hyper.len();
                f.split_hyper.push(hid);
                f.split_child.push([LEAF, LEAF]);
                let (a, c) = hyper[h].clone();
                let mut halves = Vec::with_capacity(2);
                for go_left in [true, false] {
                    let (mut primary, mut fallback) = (Vec::new(), Vec::new());
                    for &i in &p.primary {
                        let s = side(i, h)?;
                        if (go_left && s.primary_left) || (!go_left && s.primary_right) {
                            primary.push(i);
                        }
                    }
                    for &i in &p.fallback {
                        let s = side(i, h)?;
                        if (go_left && s.left) || (!go_left && s.right) {
                            fallback.push(i);
                        }
                    }
                    let mut cell = p.cell.clone();
                    if go_left {
                        cell.push((a.clone(), c));
                    } else {
                        cell.push((a.iter().map(|x| -x).collect(), -c));
                    }
                    halves.push(Pending {
                        slot: Slot::Child(k, usize::from(!go_left)),
                        primary,
                        fallback,
                        depth: p.depth + 1,
                        cell,
                    });
                }
                // Right pushed first so that the left subtree is built (numbered) first.
                stack.extend(halves.into_iter().rev());
                k as u32
            }
            None => {
                let cell = if p.cell.is_empty() {
                    None
                } else {
                    let A = nalgebra::DMatrix::from_fn(p.cell.len(), n, |r, j| p.cell[r].0[j]);
                    let b = DVector::from_iterator(p.cell.len(), p.cell.iter().map(|x| x.1));
                    Some(Polytope::new(A, b)?)
                };
                let l = f.leaf_primary.len() - 1;
                for &i in &p.primary {
                    let rows = leaf_rows(f, i, cell.as_ref())?;
                    f.primary_region.push(i as u32);
                    f.primary_rows.extend(rows);
                    f.primary_row_start.push(f.primary_rows.len() as u32);
                }
                f.leaf_primary.push(f.primary_region.len() as u32);
                f.fallback_region
                    .extend(p.fallback.iter().map(|&i| i as u32));
                f.leaf_fallback.push(f.fallback_region.len() as u32);
                LEAF | l as u32
            }
        };
        match p.slot {
            Slot::Root => f.root = node,
            Slot::Child(k, side) => f.split_child[k][side] = node,
        }
    }
    f.depth = depth_max as u32;
    Ok(())
}

#[cfg(test)]
mod tests {
    use std::path::Path;

    use rand::{RngExt, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    use super::*;
    use crate::mpc::problem::MpcProblem;
    use crate::mpc::table::Table;

    /// Every committed table, with the box of its parameter set grown by a fifth.
    fn tables() -> Vec<(String, ExplicitLaw, Vec<f64>, Vec<f64>)> {
        let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("mpc_tables");
        let mut files: Vec<_> = std::fs::read_dir(&dir)
            .unwrap()
            .map(|e| e.unwrap().path())
            .filter(|p| p.extension().is_some_and(|e| e == "json"))
            .filter(|p| !p.ends_with(crate::mpc::inputs::MANIFEST_FILE))
            .collect();
        files.sort();
        assert!(files.len() >= 6);
        files
            .iter()
            .map(|path| {
                let t = Table::load(path, None).unwrap();
                let p = MpcProblem::from_raw(&t.header.problem).unwrap();
                let (lo, hi) = p.parameter_set().unwrap().bounding_box().unwrap();
                let grow: Vec<f64> = lo.iter().zip(&hi).map(|(a, b)| 0.2 * (b - a)).collect();
                let lo = lo.iter().zip(&grow).map(|(a, g)| a - g).collect();
                let hi = hi.iter().zip(&grow).map(|(b, g)| b + g).collect();
                (t.header.problem.name.clone(), t.law().clone(), lo, hi)
            })
            .collect()
    }

    fn uniform(rng: &mut ChaCha8Rng, lo: &[f64], hi: &[f64]) -> Vec<f64> {
        lo.iter()
            .zip(hi)
            .map(|(a, b)| rng.random_range(*a..=*b))
            .collect()
    }

    /// The tree answers what the scan of every region answers (first strict, else first
    /// with slack), at 100,000 uniform points per table around its domain.
    #[test]
    fn tree_matches_the_scan_of_every_region_on_every_table() {
        for (name, law, lo, hi) in tables() {
            let mut rng = ChaCha8Rng::seed_from_u64(11);
            let (mut inside, mut outside) = (0, 0);
            for _ in 0..100_000 {
                let x = uniform(&mut rng, &lo, &hi);
                let tree = law.locate(&x);
                assert_eq!(tree, law.locate_scan(&x), "{name} at {x:?}");
                assert_eq!(tree.is_some(), law.locate_linear(&x).is_some(), "{name}");
                match tree {
                    Some(_) => inside += 1,
                    None => outside += 1,
                }
            }
            let s = law.stats();
            eprintln!("{name}: {inside} inside, {outside} outside; {s:?}");
            // f_1's domain is small in its parameter box: a few hundred points.
            assert!(
                inside > 100 && outside > 1000,
                "{name}: {inside} / {outside}"
            );
        }
    }

    /// Points just outside the outer boundary, on it, and on the boundaries between regions
    /// (slivers included), found by bisection with the scan: the tree agrees on feasibility
    /// everywhere, and inside it returns a region that holds the point.
    #[test]
    fn tree_is_exact_at_the_boundaries() {
        for (name, law, lo, hi) in tables() {
            let mut rng = ChaCha8Rng::seed_from_u64(12);
            let n = law.n_theta();
            let mut checked = 0;
            while checked < 2000 {
                let a = uniform(&mut rng, &lo, &hi);
                let b = uniform(&mut rng, &lo, &hi);
                let (ra, rb) = (law.locate_scan(&a), law.locate_scan(&b));
                if ra == rb || ra.is_none() && rb.is_none() {
                    continue;
                }
                // Bisect to the first change of answer along a -> b.
                let (mut s, mut t) = (0.0f64, 1.0f64);
                let at =
                    |u: f64| -> Vec<f64> { (0..n).map(|j| a[j] + u * (b[j] - a[j])).collect() };
                for _ in 0..60 {
                    let mid = 0.5 * (s + t);
                    if law.locate_scan(&at(mid)) == ra {
                        s = mid;
                    } else {
                        t = mid;
                    }
                }
                let len: f64 = (0..n).map(|j| (b[j] - a[j]).powi(2)).sum::<f64>().sqrt();
                for off in [
                    0.0, 1e-12, -1e-12, 1e-10, -1e-10, 1e-8, -1e-8, 1e-7, -1e-7, 4e-7, -4e-7, 1e-6,
                    -1e-6,
                ] {
                    let x = at(s + off / len);
                    let tree = law.locate(&x);
                    assert_eq!(
                        tree.is_some(),
                        law.locate_linear(&x).is_some(),
                        "{name} at {x:?}"
                    );
                    if let Some(i) = tree {
                        assert_ne!(law.region_holds(i, &x), Held::No, "{name} at {x:?}");
                    }
                }
                checked += 1;
            }
        }
    }

    #[test]
    fn non_finite_and_far_points_are_outside() {
        for (name, law, _, hi) in tables() {
            let n = law.n_theta();
            for x in [f64::NAN, f64::INFINITY, f64::NEG_INFINITY] {
                let mut p = vec![0.0; n];
                p[0] = x;
                assert_eq!(law.locate(&p), None, "{name}");
            }
            let far: Vec<f64> = hi.iter().map(|h| 10.0 * h.abs() + 10.0).collect();
            assert_eq!(law.locate(&far), None, "{name}");
        }
    }

    /// A damaged law (a child index pointing back up) is refused on load.
    #[test]
    fn a_tree_with_a_loop_is_refused() {
        let (_, law, _, _) = tables()
            .into_iter()
            .find(|t| t.1.file.split_hyper.len() > 1)
            .unwrap();
        let mut f = law.file.clone();
        f.split_child[1][0] = 0;
        assert!(ExplicitLaw::from_file(f).is_err());
        let mut f = law.file.clone();
        f.primary_rows[0] = f.row_b.len() as u32;
        assert!(ExplicitLaw::from_file(f).is_err());
    }
}

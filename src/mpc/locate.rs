//! Online evaluation of an explicit law: point location by a binary search tree over
//! hyperplanes (Tøndel, Johansen, Bemporad, "Evaluation of piecewise affine control via
//! binary search tree", Automatica 39, 2003), with the outer boundary kept.
//!
//! The law is `u(θ) = K_j θ + k_j` on region `R_i = { θ : A_i θ <= b_i }`, `j = law(i)`.
//! Each inner node holds a hyperplane `h'θ = c` (a facet of some region) and sends `θ` left
//! when `h'θ <= c`; each leaf holds the regions that may meet its cell. The tree is split
//! until the regions of a leaf share one law (Tøndel et al., Sec. 3), and the leaf then tests
//! the point against those regions' own inequalities: so a point outside every region gets
//! "outside the domain" exactly (a tree that stops at one law per leaf without that test
//! answers "inside" everywhere).
//!
//! It is an invariant that evaluation allocates nothing and reads only flat arrays; the cost
//! is the depth of the tree plus the rows of the leaf's regions.

use std::collections::HashMap;

use nalgebra::DVector;
use serde::{Deserialize, Serialize};

use super::error::{MpcError, Result, check_dim};
use super::mpqp::Region;
use super::polytope::Polytope;

/// Slack of the point-in-region test (unit rows): the generator's, see
/// [`crate::mpc::polytope::tol::CONTAINS`].
pub const CONTAINS_TOL: f64 = crate::mpc::polytope::tol::CONTAINS;
/// The first, strict pass of the leaf test.
const STRICT_TOL: f64 = 1e-12;
/// A region is sent to both sides of a hyperplane unless it clears it by this much: larger
/// than [`CONTAINS_TOL`], so a point on a hyperplane always reaches every region holding it.
const SPLIT_TOL: f64 = 10.0 * CONTAINS_TOL;

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
enum Node {
    Split { h: u32, left: u32, right: u32 },
    Leaf { start: u32, len: u32 },
}

/// Which side of a hyperplane a region reaches.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
struct Side {
    left: bool,
    right: bool,
}

/// A piecewise-affine law with its search tree.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ExplicitLaw {
    n: usize,
    m: usize,
    /// Region `i` has rows `row_start[i]..row_start[i+1]`.
    row_start: Vec<u32>,
    row_a: Vec<f64>,
    row_b: Vec<f64>,
    region_law: Vec<u32>,
    /// Law `j`: `K` row-major `m x n` at `j*m*n`, `k` at `j*m`.
    law_K: Vec<f64>,
    law_k: Vec<f64>,
    hyper_a: Vec<f64>,
    hyper_b: Vec<f64>,
    nodes: Vec<Node>,
    /// Leaf entries: (region, first row, end row) into `leaf_a`/`leaf_b`: the region's rows
    /// that the leaf's cell does not already imply.
    leaf_items: Vec<(u32, u32, u32)>,
    leaf_a: Vec<f64>,
    leaf_b: Vec<f64>,
    depth: usize,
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
        let mut me = Self {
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
            nodes: Vec::new(),
            leaf_items: Vec::new(),
            leaf_a: Vec::new(),
            leaf_b: Vec::new(),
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
                me.row_a.extend(p.A().row(i).iter());
                me.row_b.push(p.b()[i]);
            }
            me.row_start.push(me.row_b.len() as u32);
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
                    me.law_K.extend(&K);
                    me.law_k.extend(&k);
                    laws.push((K, k));
                    laws.len() - 1
                }
            };
            me.region_law.push(j as u32);
        }
        me.build(regions)?;
        Ok(me)
    }

    pub fn n_regions(&self) -> usize {
        self.region_law.len()
    }
    pub fn n_laws(&self) -> usize {
        self.law_k.len() / self.m.max(1)
    }
    pub fn n_nodes(&self) -> usize {
        self.nodes.len()
    }
    pub fn depth(&self) -> usize {
        self.depth
    }
    pub fn n_theta(&self) -> usize {
        self.n
    }
    pub fn n_out(&self) -> usize {
        self.m
    }

    /// Does region `i` hold `theta`? (Its own rows, slack [`CONTAINS_TOL`].)
    #[inline]
    fn holds(&self, i: usize, theta: &[f64]) -> bool {
        let (s, e) = (self.row_start[i] as usize, self.row_start[i + 1] as usize);
        let n = self.n;
        (s..e).all(|r| {
            let a = &self.row_a[r * n..(r + 1) * n];
            let v: f64 = a.iter().zip(theta).map(|(x, y)| x * y).sum();
            v <= self.row_b[r] + CONTAINS_TOL
        })
    }

    /// The region holding `theta`, or `None` outside the domain. No allocation.
    ///
    /// # Panics
    /// If `theta.len()` is not the parameter dimension (a programming error).
    #[inline]
    pub fn locate(&self, theta: &[f64]) -> Option<usize> {
        assert_eq!(theta.len(), self.n, "parameter dimension");
        let n = self.n;
        let mut node = 0usize;
        loop {
            match self.nodes[node] {
                Node::Split { h, left, right } => {
                    let h = h as usize;
                    let a = &self.hyper_a[h * n..(h + 1) * n];
                    let v: f64 = a.iter().zip(theta).map(|(x, y)| x * y).sum();
                    node = if v <= self.hyper_b[h] { left } else { right } as usize;
                }
                Node::Leaf { start, len } => {
                    let items = &self.leaf_items[start as usize..(start + len) as usize];
                    let inside = |slack: f64| {
                        items
                            .iter()
                            .find(|&&(_, s, e)| {
                                (s as usize..e as usize).all(|r| {
                                    let a = &self.leaf_a[r * n..(r + 1) * n];
                                    let v: f64 = a.iter().zip(theta).map(|(x, y)| x * y).sum();
                                    v <= self.leaf_b[r] + slack
                                })
                            })
                            .map(|&(i, _, _)| i as usize)
                    };
                    // A region that holds the point strictly first; the slack only closes
                    // the slivers left by discarded thin regions (its law then extrapolates
                    // a neighbour's by at most the slack).
                    return inside(STRICT_TOL).or_else(|| inside(CONTAINS_TOL));
                }
            }
        }
    }

    /// `u = K θ + k` of the region holding `theta` written to `u`; the region, or `None`
    /// (and `u` untouched) outside the domain. No allocation.
    ///
    /// # Panics
    /// If the slices do not have the law's dimensions (a programming error).
    #[inline]
    pub fn evaluate(&self, theta: &[f64], u: &mut [f64]) -> Option<usize> {
        assert_eq!(u.len(), self.m, "output dimension");
        let i = self.locate(theta)?;
        let j = self.region_law[i] as usize;
        let (n, m) = (self.n, self.m);
        for (r, ur) in u.iter_mut().enumerate() {
            let K = &self.law_K[(j * m + r) * n..(j * m + r + 1) * n];
            *ur = self.law_k[j * m + r] + K.iter().zip(theta).map(|(x, y)| x * y).sum::<f64>();
        }
        Some(i)
    }

    /// Checks every index and length, so that a law read from a file cannot make
    /// [`Self::locate`] or [`Self::evaluate`] index out of bounds or loop: children always
    /// come after their parent. Returns what is wrong.
    pub fn validate(&self) -> std::result::Result<(), String> {
        let (n, m) = (self.n, self.m);
        let r = self.region_law.len();
        if n == 0 || m == 0 {
            return Err("zero parameter or output dimension".into());
        }
        if self.row_start.len() != r + 1 || self.row_start.first() != Some(&0) {
            return Err("region row offsets do not match the region count".into());
        }
        if self.row_start.windows(2).any(|w| w[0] > w[1]) {
            return Err("region row offsets decrease".into());
        }
        let rows = self.row_b.len();
        if self.row_start[r] as usize != rows || self.row_a.len() != rows * n {
            return Err("region rows do not match their offsets".into());
        }
        let laws = self.law_k.len() / m;
        if self.law_k.len() != laws * m || self.law_K.len() != laws * m * n {
            return Err("law arrays have inconsistent lengths".into());
        }
        if self.region_law.iter().any(|&j| j as usize >= laws) {
            return Err("a region refers to a missing law".into());
        }
        let hyp = self.hyper_b.len();
        if self.hyper_a.len() != hyp * n {
            return Err("hyperplane arrays have inconsistent lengths".into());
        }
        if self.leaf_a.len() != self.leaf_b.len() * n {
            return Err("leaf row arrays have inconsistent lengths".into());
        }
        if self.nodes.is_empty() {
            return Err("no tree nodes".into());
        }
        for (k, node) in self.nodes.iter().enumerate() {
            match *node {
                Node::Split { h, left, right } => {
                    let ok = (h as usize) < hyp
                        && (left as usize) > k
                        && (right as usize) > k
                        && (left as usize) < self.nodes.len()
                        && (right as usize) < self.nodes.len();
                    if !ok {
                        return Err(format!("tree node {k} has an invalid index"));
                    }
                }
                Node::Leaf { start, len } => {
                    if (start as usize).saturating_add(len as usize) > self.leaf_items.len() {
                        return Err(format!("leaf {k} runs past the leaf entries"));
                    }
                }
            }
        }
        for &(i, s, e) in &self.leaf_items {
            if i as usize >= r || s > e || e as usize > self.leaf_b.len() {
                return Err("a leaf entry has an invalid index".into());
            }
        }
        let finite = |v: &[f64]| v.iter().all(|x| x.is_finite());
        if !(finite(&self.row_a)
            && finite(&self.row_b)
            && finite(&self.law_K)
            && finite(&self.law_k)
            && finite(&self.hyper_a)
            && finite(&self.hyper_b)
            && finite(&self.leaf_a)
            && finite(&self.leaf_b))
        {
            return Err("non-finite number".into());
        }
        Ok(())
    }

    /// Region `i` as `A θ <= b` (rows in row-major order).
    pub fn region_rows(&self, i: usize) -> (Vec<f64>, Vec<f64>) {
        let (s, e) = (self.row_start[i] as usize, self.row_start[i + 1] as usize);
        (
            self.row_a[s * self.n..e * self.n].to_vec(),
            self.row_b[s..e].to_vec(),
        )
    }

    /// The law index of region `i`.
    pub fn region_law(&self, i: usize) -> usize {
        self.region_law[i] as usize
    }

    /// The region holding `theta` by testing every region (the reference for tests).
    pub fn locate_linear(&self, theta: &[f64]) -> Option<usize> {
        (0..self.n_regions()).find(|&i| self.holds(i, theta))
    }

    /// Adds region `i` to the current leaf with only the rows its cell does not imply: a
    /// point reaches the leaf only inside the cell, so a row with `max_cell a'θ <= b` holds
    /// there anyway. Exact, and it leaves mostly the outer-boundary rows to test online.
    fn push_leaf_entry(&mut self, i: usize, cell: &[(Vec<f64>, f64)]) -> Result<()> {
        let n = self.n;
        let cellp = if cell.is_empty() {
            None
        } else {
            let A = nalgebra::DMatrix::from_fn(cell.len(), n, |r, j| cell[r].0[j]);
            let b = DVector::from_iterator(cell.len(), cell.iter().map(|x| x.1));
            Some(Polytope::new(A, b)?)
        };
        let s = self.leaf_b.len() as u32;
        let (rs, re) = (self.row_start[i] as usize, self.row_start[i + 1] as usize);
        for r in rs..re {
            let a = &self.row_a[r * n..(r + 1) * n];
            let b = self.row_b[r];
            let implied = match &cellp {
                Some(cp) => match cp.support(&DVector::from_column_slice(a)) {
                    Ok(Some(h)) => h <= b,
                    _ => false,
                },
                None => false,
            };
            if !implied {
                self.leaf_a.extend_from_slice(a);
                self.leaf_b.push(b);
            }
        }
        self.leaf_items
            .push((i as u32, s, self.leaf_b.len() as u32));
        Ok(())
    }

    /// Builds the tree (Tøndel et al. 2003, Algorithm 1, with sides decided per region
    /// rather than per cell: a region meets the left child when `min_R h'θ <= c + tol`).
    fn build(&mut self, regions: &[Region]) -> Result<()> {
        let n = self.n;
        // Unique hyperplanes, sign-normalised (first non-zero entry positive).
        let mut hyper: Vec<(Vec<f64>, f64)> = Vec::new();
        let mut index: HashMap<Vec<i64>, usize> = HashMap::new();
        let mut region_hyper: Vec<Vec<usize>> = Vec::with_capacity(regions.len());
        for i in 0..regions.len() {
            let mut hs = Vec::new();
            let (s, e) = (self.row_start[i] as usize, self.row_start[i + 1] as usize);
            for r in s..e {
                let mut a = self.row_a[r * n..(r + 1) * n].to_vec();
                let mut c = self.row_b[r];
                if a.iter().find(|x| x.abs() > 1e-12).is_some_and(|x| *x < 0.0) {
                    a.iter_mut().for_each(|x| *x = -*x);
                    c = -c;
                }
                // Quantised key: equal hyperplanes from neighbouring regions coincide to
                // far better than 1e-8.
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
            };
            sides.insert((r, h), s);
            Ok(s)
        };
        // Iterative construction with an explicit stack of (node index, regions, depth).
        self.nodes.push(Node::Leaf { start: 0, len: 0 });
        // (node, regions, depth, the cell as half-spaces (h, c) meaning h'θ <= c)
        type Cell = Vec<(Vec<f64>, f64)>;
        let mut stack: Vec<(usize, Vec<usize>, usize, Cell)> =
            vec![(0, (0..regions.len()).collect(), 0, Vec::new())];
        let mut used_hyper: HashMap<usize, u32> = HashMap::new();
        while let Some((node, set, depth, cell)) = stack.pop() {
            self.depth = self.depth.max(depth);
            let one_law = set
                .iter()
                .all(|&i| self.region_law[i] == self.region_law[set[0]]);
            let mut best: Option<(usize, Vec<usize>, Vec<usize>)> = None;
            if !one_law && depth < 64 {
                let mut cands: Vec<usize> = set
                    .iter()
                    .flat_map(|&i| region_hyper[i].iter().copied())
                    .collect();
                cands.sort_unstable();
                cands.dedup();
                for h in cands {
                    let (mut l, mut r) = (Vec::new(), Vec::new());
                    for &i in &set {
                        let s = side(i, h)?;
                        if s.left {
                            l.push(i);
                        }
                        if s.right {
                            r.push(i);
                        }
                    }
                    let score = (l.len().max(r.len()), l.len() + r.len());
                    let better = match &best {
                        None => true,
                        Some((_, bl, br)) => score < (bl.len().max(br.len()), bl.len() + br.len()),
                    };
                    if better && l.len().max(r.len()) < set.len() {
                        best = Some((h, l, r));
                    }
                }
            }
            match best {
                Some((h, l, r)) => {
                    let hid = *used_hyper.entry(h).or_insert_with(|| {
                        self.hyper_a.extend(&hyper[h].0);
                        self.hyper_b.push(hyper[h].1);
                        (self.hyper_b.len() - 1) as u32
                    });
                    let left = self.nodes.len();
                    self.nodes.push(Node::Leaf { start: 0, len: 0 });
                    let right = self.nodes.len();
                    self.nodes.push(Node::Leaf { start: 0, len: 0 });
                    self.nodes[node] = Node::Split {
                        h: hid,
                        left: left as u32,
                        right: right as u32,
                    };
                    let (a, c) = hyper[h].clone();
                    let mut lcell = cell.clone();
                    lcell.push((a.clone(), c));
                    let mut rcell = cell;
                    rcell.push((a.iter().map(|x| -x).collect(), -c));
                    stack.push((left, l, depth + 1, lcell));
                    stack.push((right, r, depth + 1, rcell));
                }
                None => {
                    let start = self.leaf_items.len() as u32;
                    for &i in &set {
                        self.push_leaf_entry(i, &cell)?;
                    }
                    self.nodes[node] = Node::Leaf {
                        start,
                        len: set.len() as u32,
                    };
                }
            }
        }
        Ok(())
    }
}

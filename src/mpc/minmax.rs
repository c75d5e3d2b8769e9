//! The closed-loop min-max MPC of the seed's smooth pursuit (6.2) as one mpLP over the
//! vertex scenario tree (Scokaert and Mayne 1998; Bemporad, Borrelli, Morari 2003).
//!
//! Problem (6.2), for `x+ = A x + B u + E d` with the unknown `d` in a box `D`:
//!
//! ```text
//! min_{u_0} ‖R u_0‖ + max_{d_0} [ ‖Q x_1‖ + min_{u_1} ‖R u_1‖ + max_{d_1} [ ... ‖P x_N‖ ] ]
//! s.t. x_k ∈ X (k = 1..N), x_N ∈ X_f, u_k ∈ U, for every disturbance sequence in D
//! ```
//!
//! The norms are 1 or ∞, so every cost-to-go is convex and piecewise affine, and the maximum
//! of a convex function over the box `D` is attained at one of its vertices; for the
//! constraints the same holds because they are linear. So the disturbance can be restricted
//! to the vertices `v_1..v_V` of `D` without changing the value or the first input
//! (Scokaert and Mayne 1998, Theorem 1): the inputs then form a tree, one `u` per node,
//! where the node of a disturbance history `(v_{i_0}, ..., v_{i_{k-1}})` has `V` children.
//! An input may depend on the disturbances already seen (closed loop), never on later ones
//! (non-anticipative: one input per node, not per leaf).
//!
//! With one epigraph variable per node term (`t ≥ ±W y`, per row for p = 1) and `γ` bounding
//! the sum of the terms along every root-to-leaf path, the nested min-max equals
//! `min γ`: the inputs of different nodes are independent variables, so the minimum over all
//! of them of the maximum over paths is the nested expression. The first `m` variables are
//! `u_0`, the law of the table.
//!
//! The tree has `V^N` leaves: this is for a box of one or two dimensions and short horizons.

use nalgebra::{DMatrix, DVector};

use super::error::Result;
use super::mpqp::Mplp;
use super::polytope::Polytope;
use super::problem::{Disturbance, MpcProblem, Norm};

/// One node of the tree: its state `x = Φ θ + Γ U + c` (`c` from the disturbance vertices).
struct Node {
    Phi: DMatrix<f64>,
    Gamma: DMatrix<f64>,
    c: DVector<f64>,
    /// Index of the node's parent in the previous level.
    parent: usize,
}

/// Rows `G z <= w + S θ`, collected.
struct Rows {
    G: Vec<Vec<f64>>,
    w: Vec<f64>,
    S: Vec<Vec<f64>>,
}

impl Rows {
    fn push(&mut self, g: Vec<f64>, w: f64, s: Vec<f64>) {
        self.G.push(g);
        self.w.push(w);
        self.S.push(s);
    }
}

/// Index of the first node of level `k` among the nodes of levels `0..k` (`V^0 + ... + V^{k-1}`).
fn level_offset(V: usize, k: usize) -> usize {
    (0..k).map(|i| V.pow(i as u32)).sum()
}

/// The mpLP of the min-max problem (module doc). `p.disturbance` is ignored in favour of `d`.
pub(crate) fn condense(p: &MpcProblem, d: &Disturbance) -> Result<Mplp> {
    let (n, m, N) = (p.n_x(), p.n_u(), p.N);
    let nt = p.n_theta();
    let verts = d.vertices();
    let V = verts.len();
    let n_inputs = level_offset(V, N);
    let nU = n_inputs * m;
    // The states of every level, by prediction down the tree.
    let mut levels: Vec<Vec<Node>> = vec![vec![Node {
        Phi: DMatrix::identity(n, nt),
        Gamma: DMatrix::zeros(n, nU),
        c: DVector::zeros(n),
        parent: 0,
    }]];
    for k in 0..N {
        let mut next = Vec::with_capacity(V.pow(k as u32 + 1));
        for (j, node) in levels[k].iter().enumerate() {
            let input = level_offset(V, k) + j;
            let mut Phi = &p.A * &node.Phi;
            if nt > n {
                // + E w̄ (the known constant disturbance, a parameter) every step.
                let mut ew = Phi.columns_mut(n, nt - n);
                ew += &p.E;
            }
            let mut Gamma = &p.A * &node.Gamma;
            Gamma.view_mut((0, input * m), (n, m)).copy_from(&p.B);
            for v in &verts {
                next.push(Node {
                    Phi: Phi.clone(),
                    Gamma: Gamma.clone(),
                    c: &p.A * &node.c + &d.E * v,
                    parent: j,
                });
            }
        }
        levels.push(next);
    }
    // Epigraph variables: one per term (p = ∞) or per weighted row (p = 1), node by node.
    let width = |W: &DMatrix<f64>| if p.norm == Norm::One { W.nrows() } else { 1 };
    let mut n_t = 0usize;
    // t_input[k][j], t_state[k][j]: first epigraph variable of each node's terms.
    let mut t_input: Vec<Vec<usize>> = Vec::new();
    let mut t_state: Vec<Vec<usize>> = vec![Vec::new()];
    for k in 0..N {
        let mut v = Vec::new();
        for _ in 0..levels[k].len() {
            v.push(nU + n_t);
            n_t += width(&p.R);
        }
        t_input.push(v);
    }
    for k in 1..=N {
        let W = if k == N { &p.P } else { &p.Q };
        let mut v = Vec::new();
        for _ in 0..levels[k].len() {
            v.push(nU + n_t);
            n_t += width(W);
        }
        t_state.push(v);
    }
    let gamma = nU + n_t;
    let nz = gamma + 1;
    let mut rows = Rows {
        G: Vec::new(),
        w: Vec::new(),
        S: Vec::new(),
    };
    // State constraints H (Φ θ + Γ U + c) <= h  ->  H Γ U <= h - H c - H Φ θ.
    let state_rows = |rows: &mut Rows, set: &Polytope, node: &Node| {
        let HG = set.A() * &node.Gamma;
        let HP = set.A() * &node.Phi;
        let Hc = set.A() * &node.c;
        for i in 0..set.n_rows() {
            let mut g = vec![0.0; nz];
            g[..nU].copy_from_slice(&HG.row(i).iter().copied().collect::<Vec<_>>());
            rows.push(
                g,
                set.b()[i] - Hc[i],
                HP.row(i).iter().map(|x| -x).collect(),
            );
        }
    };
    for k in 1..=N {
        for node in &levels[k] {
            state_rows(&mut rows, &p.X, node);
            if k == N {
                if let Some(T) = &p.X_f {
                    state_rows(&mut rows, T, node);
                }
            }
        }
    }
    // Input constraints, one copy per input node.
    for j in 0..n_inputs {
        for i in 0..p.U.n_rows() {
            let mut g = vec![0.0; nz];
            for c in 0..m {
                g[j * m + c] = p.U.A()[(i, c)];
            }
            rows.push(g, p.U.b()[i], vec![0.0; nt]);
        }
    }
    // Epigraph rows: ±W y - t <= 0 with y = Φ θ + Γ U + c (states) or y = u (inputs).
    let epigraph = |rows: &mut Rows,
                    W: &DMatrix<f64>,
                    yG: &DMatrix<f64>,
                    yP: &DMatrix<f64>,
                    yc: &DVector<f64>,
                    t0: usize| {
        let (WG, WP, Wc) = (W * yG, W * yP, W * yc);
        for sign in [1.0, -1.0] {
            for i in 0..W.nrows() {
                let mut g = vec![0.0; nz];
                for c in 0..nU {
                    g[c] = sign * WG[(i, c)];
                }
                g[if p.norm == Norm::One { t0 + i } else { t0 }] = -1.0;
                rows.push(
                    g,
                    -sign * Wc[i],
                    WP.row(i).iter().map(|x| -sign * x).collect(),
                );
            }
        }
    };
    for k in 0..N {
        for j in 0..levels[k].len() {
            let input = level_offset(V, k) + j;
            let mut sel = DMatrix::zeros(m, nU);
            sel.view_mut((0, input * m), (m, m))
                .copy_from(&DMatrix::identity(m, m));
            epigraph(
                &mut rows,
                &p.R,
                &sel,
                &DMatrix::zeros(m, nt),
                &DVector::zeros(m),
                t_input[k][j],
            );
        }
    }
    for k in 1..=N {
        let W = if k == N { &p.P } else { &p.Q };
        for (j, node) in levels[k].iter().enumerate() {
            epigraph(&mut rows, W, &node.Gamma, &node.Phi, &node.c, t_state[k][j]);
        }
    }
    // Every root-to-leaf path: the sum of its terms <= γ.
    for leaf in 0..levels[N].len() {
        let mut g = vec![0.0; nz];
        let mut j = leaf;
        for k in (1..=N).rev() {
            let W = if k == N { &p.P } else { &p.Q };
            for i in 0..width(W) {
                g[t_state[k][j] + i] = 1.0;
            }
            j = levels[k][j].parent;
            for i in 0..width(&p.R) {
                g[t_input[k - 1][j] + i] = 1.0;
            }
        }
        g[gamma] = -1.0;
        rows.push(g, 0.0, vec![0.0; nt]);
    }
    let r = rows.w.len();
    let G = DMatrix::from_fn(r, nz, |i, j| rows.G[i][j]);
    let S = DMatrix::from_fn(r, nt, |i, j| rows.S[i][j]);
    let w = DVector::from_column_slice(&rows.w);
    let mut c = DVector::zeros(nz);
    c[gamma] = 1.0;
    Ok(Mplp {
        c,
        C: DMatrix::zeros(nt, nz),
        G,
        w,
        S,
        Theta: p.parameter_set()?,
    })
}

/// An affine function `a'θ + b`: one piece of a convex piecewise-affine cost-to-go.
#[derive(Debug, Clone)]
struct Piece {
    a: DVector<f64>,
    b: f64,
}

/// The explicit solution by dynamic programming, one mpLP per stage (the exact route of
/// Bemporad, Borrelli, Morari 2003 for (6.2)):
///
/// ```text
/// J_N(x) = ‖P x‖,  X_N = X ∩ X_f
/// J_k(x) = min_u  ‖R u‖ + max_{v ∈ vert D} [ ‖Q x⁺‖ (k+1 < N) + J_{k+1}(x⁺) ],  x⁺ = A x + B u + E v
///          s.t. u ∈ U, x⁺ ∈ X_{k+1} for every vertex v
/// X_k = X ∩ Pre(X_{k+1})   (the robust one-step set, exact for a box D)
/// ```
///
/// Every `J_k` is convex and piecewise affine, so it is the maximum of the affine pieces of
/// its regions, which is how the next stage's mpLP takes it (an epigraph row per piece and
/// vertex). The maximum over `D` is attained at a vertex because `x⁺` is affine in `v` and
/// the cost convex. Returns the regions of stage 0 (`z = (u_0, ...)`) and that stage's mpLP
/// (its online solution is the same problem; the vertex tree of [`condense`] is the
/// independent oracle). The known constant disturbance `w̄` (if any) rides along in `θ`.
///
/// Without an unknown disturbance (`d = None`) this is the nominal CFTOC (the saccades of
/// (6.3)): one "vertex" `v = 0`, and `X_k = X ∩ Pre(X_{k+1})` the nominal controllable
/// sets, so the domain of stage 0 is the N-step controllable set `K_N`.
pub(crate) fn solve_dp(
    p: &MpcProblem,
    d: Option<&Disturbance>,
) -> Result<(Vec<super::mpqp::Region>, Mplp)> {
    let (n, m, N) = (p.n_x(), p.n_u(), p.N);
    let nt = p.n_theta();
    let nw = nt - n;
    // Dynamics in θ = (x, w̄): θ⁺ = Aθ θ + Bθ u + Eθ v.
    let mut At = DMatrix::zeros(nt, nt);
    At.view_mut((0, 0), (n, n)).copy_from(&p.A);
    if nw > 0 {
        At.view_mut((0, n), (n, nw)).copy_from(&p.E);
        At.view_mut((n, n), (nw, nw))
            .copy_from(&DMatrix::identity(nw, nw));
    }
    let mut Bt = DMatrix::zeros(nt, m);
    Bt.view_mut((0, 0), (n, m)).copy_from(&p.B);
    let nd = d.map_or(0, |d| d.E.ncols());
    let mut Et = DMatrix::zeros(nt, nd);
    let verts = match d {
        Some(d) => {
            Et.view_mut((0, 0), (n, nd)).copy_from(&d.E);
            d.vertices()
        }
        None => vec![DVector::zeros(0)],
    };
    let theta_set = p.parameter_set()?;
    // X_N and J_N.
    let mut next_set = match &p.X_f {
        Some(T) => p.X.intersect(T)?,
        None => p.X.clone(),
    };
    next_set = next_set.product(&p.W)?.minimal()?;
    let mut pieces = norm_pieces(&p.P, p.norm, nt);
    for k in (0..N).rev() {
        let stage_Q = (k + 1 < N).then_some(&p.Q);
        let lp = stage_lp(
            p, &At, &Bt, &Et, &verts, &next_set, &pieces, stage_Q, &theta_set,
        )?;
        let sol = lp.regularized(p.rho)?.solve()?;
        if sol.regions.is_empty() {
            return Err(super::error::MpcError::Empty {
                what: "feasible set of a min-max stage",
            });
        }
        if k == 0 {
            return Ok((sol.regions, lp));
        }
        // J_k's pieces: γ = last entry of z on each region.
        let g = lp.c.len() - 1;
        let mut next: Vec<Piece> = Vec::new();
        for r in &sol.regions {
            let a = r.Z.row(g).transpose();
            let b = r.zeta[g];
            let dup = next.iter().any(|q| {
                (&q.a - &a).amax() <= 1e-9 * (1.0 + a.amax())
                    && (q.b - b).abs() <= 1e-9 * (1.0 + b.abs())
            });
            if !dup {
                next.push(Piece { a, b });
            }
        }
        pieces = next;
        // X_k = X ∩ Pre(X_{k+1}) in θ (w̄ constant, so Pre acts on the x part).
        let pre = next_set.pre(&At, &Bt, &p.U, d.map(|d| (&Et, &d.lo[..], &d.hi[..])))?;
        next_set = theta_set.intersect(&pre)?.minimal()?;
    }
    unreachable!("the loop returns at k = 0")
}

/// `‖W x‖_p` (of the `x` part of `θ`) as a maximum of affine pieces: `±` each row for p = ∞,
/// every sign combination of the rows for p = 1.
fn norm_pieces(W: &DMatrix<f64>, norm: Norm, nt: usize) -> Vec<Piece> {
    let n = W.ncols();
    let row =
        |i: usize, s: f64| DVector::from_fn(nt, |j, _| if j < n { s * W[(i, j)] } else { 0.0 });
    match norm {
        Norm::One => (0..1usize << W.nrows())
            .map(|mask| {
                let mut a = DVector::zeros(nt);
                for i in 0..W.nrows() {
                    a += row(i, if mask >> i & 1 == 1 { -1.0 } else { 1.0 });
                }
                Piece { a, b: 0.0 }
            })
            .collect(),
        _ => (0..W.nrows())
            .flat_map(|i| {
                [1.0, -1.0].map(|s| Piece {
                    a: row(i, s),
                    b: 0.0,
                })
            })
            .collect(),
    }
}

/// The mpLP of one stage (see [`solve_dp`]): `z = (u, t_R, s_v for each vertex, γ)`.
#[allow(clippy::too_many_arguments)]
fn stage_lp(
    p: &MpcProblem,
    At: &DMatrix<f64>,
    Bt: &DMatrix<f64>,
    Et: &DMatrix<f64>,
    verts: &[DVector<f64>],
    next_set: &Polytope,
    pieces: &[Piece],
    stage_Q: Option<&DMatrix<f64>>,
    theta_set: &Polytope,
) -> Result<Mplp> {
    let (n, m) = (p.n_x(), p.n_u());
    let nt = At.nrows();
    let width = |W: &DMatrix<f64>| if p.norm == Norm::One { W.nrows() } else { 1 };
    let nr = width(&p.R);
    let nq = stage_Q.map_or(0, width);
    let V = verts.len();
    let (u0, t0, s0) = (0, m, m + nr);
    let gamma = s0 + V * nq;
    let nz = gamma + 1;
    let mut rows = Rows {
        G: Vec::new(),
        w: Vec::new(),
        S: Vec::new(),
    };
    for i in 0..p.U.n_rows() {
        let mut g = vec![0.0; nz];
        for c in 0..m {
            g[u0 + c] = p.U.A()[(i, c)];
        }
        rows.push(g, p.U.b()[i], vec![0.0; nt]);
    }
    // ±R u - t <= 0
    for sign in [1.0, -1.0] {
        for i in 0..p.R.nrows() {
            let mut g = vec![0.0; nz];
            for c in 0..m {
                g[u0 + c] = sign * p.R[(i, c)];
            }
            g[t0 + if p.norm == Norm::One { i } else { 0 }] = -1.0;
            rows.push(g, 0.0, vec![0.0; nt]);
        }
    }
    let HB = next_set.A() * Bt;
    let HA = next_set.A() * At;
    for (vi, v) in verts.iter().enumerate() {
        let ev = Et * v;
        // θ⁺ ∈ X_{k+1}
        let Hev = next_set.A() * &ev;
        for i in 0..next_set.n_rows() {
            let mut g = vec![0.0; nz];
            for c in 0..m {
                g[u0 + c] = HB[(i, c)];
            }
            rows.push(
                g,
                next_set.b()[i] - Hev[i],
                HA.row(i).iter().map(|x| -x).collect(),
            );
        }
        // s_v >= ±Q x⁺
        if let Some(Q) = stage_Q {
            let Qx = |M: &DMatrix<f64>| Q * M.rows(0, n);
            let (QB, QA, Qe) = (Qx(Bt), Qx(At), Q * ev.rows(0, n));
            for sign in [1.0, -1.0] {
                for i in 0..Q.nrows() {
                    let mut g = vec![0.0; nz];
                    for c in 0..m {
                        g[u0 + c] = sign * QB[(i, c)];
                    }
                    g[s0 + vi * nq + if p.norm == Norm::One { i } else { 0 }] = -1.0;
                    rows.push(
                        g,
                        -sign * Qe[i],
                        QA.row(i).iter().map(|x| -sign * x).collect(),
                    );
                }
            }
        }
        // γ >= t_R + s_v + a'θ⁺ + b for every piece of J_{k+1}
        for pc in pieces {
            let aB = Bt.transpose() * &pc.a;
            let aA = At.transpose() * &pc.a;
            let mut g = vec![0.0; nz];
            for c in 0..m {
                g[u0 + c] = aB[c];
            }
            for i in 0..nr {
                g[t0 + i] = 1.0;
            }
            for i in 0..nq {
                g[s0 + vi * nq + i] = 1.0;
            }
            g[gamma] = -1.0;
            rows.push(g, -pc.b - pc.a.dot(&ev), aA.iter().map(|x| -x).collect());
        }
    }
    let r = rows.w.len();
    let mut c = DVector::zeros(nz);
    c[gamma] = 1.0;
    Ok(Mplp {
        c,
        C: DMatrix::zeros(nt, nz),
        G: DMatrix::from_fn(r, nz, |i, j| rows.G[i][j]),
        w: DVector::from_column_slice(&rows.w),
        S: DMatrix::from_fn(r, nt, |i, j| rows.S[i][j]),
        Theta: theta_set.clone(),
    })
}

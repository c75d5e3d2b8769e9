#![allow(non_snake_case)]
//! Oracle tests: the explicit solution against clarabel solving the same problem online.
//!
//! For every sampled parameter (uniform in a box around the domain, 10,000 for each MPC
//! problem file, plus points within 1e-6
//! of region boundaries found by bisection between samples located in different regions):
//! - feasibility agrees (the explicit solution has no holes and claims nothing outside);
//! - the cost of the explicit optimiser equals the online optimum to 1e-6 relative;
//! - the explicit optimiser is feasible (simulated, for the MPC problems).
//!
//! For the MPC problems the online oracle is the *uncondensed* problem (states as variables,
//! dynamics as equalities), independent of the condensing code under test.

use std::path::Path;

use chameleon::mpc::mpqp::{Mplp, Mpqp, MpqpSolution};
use chameleon::mpc::polytope::Polytope;
use chameleon::mpc::problem::{Condensed, MpcProblem, Norm};
use chameleon::mpc::solve::{Outcome, Problem, feasibility_margin, solve};
use nalgebra::{DMatrix, DVector};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;

const REL: f64 = 1e-6;

fn close(a: f64, b: f64) -> bool {
    (a - b).abs() <= REL * a.abs().max(b.abs()).max(1.0)
}

/// Uniform samples in `[lo, hi]^n` and, for consecutive pairs that land in different regions
/// (or one outside), the two points 1e-6 either side of the crossing on their segment.
fn samples(
    sol: &MpqpSolution,
    lo: &[f64],
    hi: &[f64],
    count: usize,
    seed: u64,
) -> Vec<DVector<f64>> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let n = lo.len();
    let uniform: Vec<DVector<f64>> = (0..count)
        .map(|_| DVector::from_fn(n, |i, _| rng.random_range(lo[i]..hi[i])))
        .collect();
    let label = |t: &DVector<f64>| sol.evaluate(t).map(|(i, _)| i);
    let mut out = uniform.clone();
    for pair in uniform.windows(2) {
        let (a, b) = (&pair[0], &pair[1]);
        let (la, lb) = (label(a), label(b));
        if la == lb {
            continue;
        }
        let (mut s, mut t) = (0.0, 1.0);
        for _ in 0..50 {
            let mid = 0.5 * (s + t);
            if label(&(a + (b - a) * mid)) == la {
                s = mid;
            } else {
                t = mid;
            }
        }
        let d = (b - a).norm();
        for off in [-1e-6, 1e-6] {
            out.push(a + (b - a) * (s + off / d));
        }
    }
    out
}

/// The MPC problem solved online without condensing: variables (u_0..u_{N-1}, x_1..x_N),
/// x_{k+1} = A x_k + B u_k as equalities. Quadratic cost only (the LP problems are checked
/// against the condensed LP and the simulated cost).
fn uncondensed_cost(p: &MpcProblem, x0: &DVector<f64>) -> Option<f64> {
    assert_eq!(p.norm, Norm::Two);
    let (n, m, N) = (p.n_x(), p.n_u(), p.N);
    let nv = N * m + N * n;
    let xi = |k: usize| N * m + (k - 1) * n; // column of x_k, k >= 1
    let mut P = DMatrix::zeros(nv, nv);
    for k in 0..N {
        P.view_mut((k * m, k * m), (m, m)).copy_from(&(&p.R * 2.0));
    }
    for k in 1..=N {
        let W = if k == N { &p.P } else { &p.Q };
        P.view_mut((xi(k), xi(k)), (n, n)).copy_from(&(W * 2.0));
    }
    let q = DVector::zeros(nv);
    let mut Aeq = DMatrix::zeros(N * n, nv);
    let mut beq = DVector::zeros(N * n);
    for k in 0..N {
        // x_{k+1} - A x_k - B u_k = 0 (x_0 is data)
        Aeq.view_mut((k * n, xi(k + 1)), (n, n))
            .copy_from(&DMatrix::identity(n, n));
        Aeq.view_mut((k * n, k * m), (n, m)).copy_from(&(-&p.B));
        if k == 0 {
            beq.rows_mut(0, n).copy_from(&(&p.A * x0));
        } else {
            Aeq.view_mut((k * n, xi(k)), (n, n)).copy_from(&(-&p.A));
        }
    }
    let mut rows: Vec<(DMatrix<f64>, DVector<f64>)> = Vec::new();
    for k in 0..N {
        let mut g = DMatrix::zeros(p.U.n_rows(), nv);
        g.view_mut((0, k * m), (p.U.n_rows(), m)).copy_from(p.U.A());
        rows.push((g, p.U.b().clone()));
    }
    for k in 1..=N {
        let mut sets = vec![&p.X];
        if k == N {
            sets.extend(p.X_f.iter());
        }
        for s in sets {
            let mut g = DMatrix::zeros(s.n_rows(), nv);
            g.view_mut((0, xi(k)), (s.n_rows(), n)).copy_from(s.A());
            rows.push((g, s.b().clone()));
        }
    }
    let r: usize = rows.iter().map(|x| x.0.nrows()).sum();
    let mut A = DMatrix::zeros(r, nv);
    let mut b = DVector::zeros(r);
    let mut off = 0;
    for (g, h) in rows {
        A.view_mut((off, 0), (g.nrows(), nv)).copy_from(&g);
        b.rows_mut(off, g.nrows()).copy_from(&h);
        off += g.nrows();
    }
    if !p.X.contains(x0) {
        return None;
    }
    match solve(Problem {
        P: Some(&P),
        q: &q,
        A_in: &A,
        b_in: &b,
        eq: Some((&Aeq, &beq)),
    })
    .unwrap()
    {
        Outcome::Optimal { objective, .. } => Some(objective + x0.dot(&(&p.Q * x0))),
        Outcome::Infeasible => None,
        other => panic!("online solve failed at {x0}: {other:?}"),
    }
}

fn load(file: &str) -> MpcProblem {
    let path = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("config/problems")
        .join(file);
    MpcProblem::from_file(&path).unwrap()
}

fn check_quadratic_mpc(file: &str, seed: u64) {
    let p = load(file);
    let mpqp = p.condense().unwrap().mpqp(p.rho).unwrap();
    let sol = mpqp.solve().unwrap();
    let pts = samples(&sol, &[-6.0, -6.0], &[6.0, 6.0], 10_000, seed);
    let (mut feasible, mut boundary) = (0, 0);
    for x0 in &pts {
        let online = uncondensed_cost(&p, x0);
        let explicit = sol.evaluate(x0);
        match (online, explicit) {
            (Some(j), Some((_, z))) => {
                feasible += 1;
                let (cost, viol) = p.simulate(x0, z.as_slice());
                assert!(
                    viol <= 1e-6,
                    "{file}: explicit input infeasible at {x0}: {viol}"
                );
                assert!(close(cost, j), "{file}: cost {cost} != online {j} at {x0}");
            }
            (None, None) => {}
            (Some(_), None) => panic!("{file}: hole at {x0} (online feasible, no region)"),
            (None, Some((_, z))) => {
                // Only acceptable on the boundary itself: the law must still be feasible there.
                let (_, viol) = p.simulate(x0, z.as_slice());
                assert!(
                    viol <= 1e-6,
                    "{file}: region outside the feasible set at {x0}"
                );
                boundary += 1;
            }
        }
    }
    eprintln!(
        "{file}: {} samples, {feasible} feasible, {boundary} boundary",
        pts.len()
    );
    assert!(feasible > 1000);
}

#[test]
fn double_integrator_lqr_agrees_with_online_qp() {
    check_quadratic_mpc("double_integrator_lqr.toml", 1);
}

#[test]
fn double_integrator_free_agrees_with_online_qp() {
    check_quadratic_mpc("double_integrator_free.toml", 2);
}

/// Random strictly convex mpQP with a box parameter set, checked against clarabel at each θ.
fn random_mpqp(rng: &mut ChaCha8Rng, nz: usize, nt: usize, m: usize) -> Mpqp {
    let M = DMatrix::from_fn(nz, nz, |_, _| rng.random_range(-1.0..1.0));
    let H = &M * M.transpose() + DMatrix::identity(nz, nz) * 0.1;
    let f = DVector::from_fn(nz, |_, _| rng.random_range(-1.0..1.0));
    let F = DMatrix::from_fn(nt, nz, |_, _| rng.random_range(-1.0..1.0));
    let G = DMatrix::from_fn(m, nz, |_, _| rng.random_range(-1.0..1.0));
    let w = DVector::from_fn(m, |_, _| rng.random_range(0.2..1.0));
    let S = DMatrix::from_fn(m, nt, |_, _| rng.random_range(-1.0..1.0));
    let Theta = Polytope::from_box(&vec![-1.0; nt], &vec![1.0; nt]).unwrap();
    Mpqp::new(H, f, F, G, w, S, Theta).unwrap()
}

fn check_against_online(
    name: &str,
    sol: &MpqpSolution,
    online: impl Fn(&DVector<f64>) -> Outcome,
    margin: impl Fn(&DVector<f64>) -> f64,
    cost: impl Fn(&DVector<f64>, &DVector<f64>) -> f64,
    nt: usize,
    seed: u64,
) -> usize {
    let lo = vec![-1.2; nt];
    let hi = vec![1.2; nt];
    let (mut feasible, mut boundary) = (0, 0);
    for theta in samples(sol, &lo, &hi, 1500, seed) {
        let inside = theta.iter().all(|t| t.abs() <= 1.0);
        match (online(&theta), sol.evaluate(&theta)) {
            (Outcome::Optimal { objective, .. }, Some((_, z))) => {
                feasible += 1;
                let j = cost(&z, &theta);
                assert!(
                    close(j, objective),
                    "{name}: cost {j} != online {objective} at {theta}"
                );
            }
            (Outcome::Optimal { .. }, None) if inside => {
                panic!("{name}: hole at {theta}")
            }
            (Outcome::Infeasible, Some(_)) if inside => {
                // Only within the membership slack of the feasible set's boundary.
                let m = margin(&theta);
                assert!(
                    m >= -1e-6,
                    "{name}: region where the problem is infeasible, at {theta} (margin {m})"
                );
                boundary += 1;
            }
            (Outcome::Failed(s), _) => {
                // Acceptable only where the feasible set is (numerically) a point.
                let m = margin(&theta);
                assert!(
                    m.abs() < 1e-6,
                    "{name}: online solve failed ({s:?}) at {theta}, margin {m}"
                );
                boundary += 1;
            }
            _ => {}
        }
    }
    assert!(boundary <= 200, "{name}: {boundary} ambiguous points");
    feasible
}

fn margin_of(G: &DMatrix<f64>, w: &DVector<f64>, S: &DMatrix<f64>, theta: &DVector<f64>) -> f64 {
    feasibility_margin(G, &(w + S * theta), None)
        .unwrap()
        .unwrap_or(-1.0)
}

#[test]
fn random_mpqps_agree_with_online_qp() {
    let mut rng = ChaCha8Rng::seed_from_u64(7);
    for case in 0..6 {
        let q = random_mpqp(&mut rng, 3, 2, 10);
        let sol = q.solve().unwrap();
        let feasible = check_against_online(
            &format!("mpQP {case}"),
            &sol,
            |t| q.solve_at(t).unwrap(),
            |t| margin_of(&q.G, &q.w, &q.S, t),
            |z, t| q.cost(z, t),
            2,
            100 + case,
        );
        eprintln!(
            "mpQP {case}: {} regions, {feasible} feasible samples",
            sol.regions.len()
        );
    }
}

fn random_mplp(rng: &mut ChaCha8Rng) -> Mplp {
    let (nz, nt, m) = (3, 2, 12);
    let c = DVector::from_fn(nz, |_, _| rng.random_range(-1.0..1.0));
    // Parameters in the right-hand side only, as in MPC (see `Mplp`'s doc for C != 0).
    let C = DMatrix::zeros(nt, nz);
    // Bounded feasible sets: a box on z plus random rows.
    let mut G = DMatrix::from_fn(m, nz, |_, _| rng.random_range(-1.0..1.0));
    let mut w = DVector::from_fn(m, |_, _| rng.random_range(0.2..1.0));
    let mut S = DMatrix::from_fn(m, nt, |_, _| rng.random_range(-1.0..1.0));
    for i in 0..nz {
        for s in [1.0, -1.0] {
            let r = G.nrows();
            G = G.insert_row(r, 0.0);
            G[(r, i)] = s;
            w = w.insert_row(r, 2.0);
            S = S.insert_row(r, 0.0);
        }
    }
    let Theta = Polytope::from_box(&vec![-1.0; nt], &vec![1.0; nt]).unwrap();
    Mplp {
        c,
        C,
        G,
        w,
        S,
        Theta,
    }
}

#[test]
fn random_mplps_agree_with_online_lp() {
    let mut rng = ChaCha8Rng::seed_from_u64(11);
    for case in 0..6 {
        let lp = random_mplp(&mut rng);
        let nt = 2;
        let sol = lp.regularized(1e-7).unwrap().solve().unwrap();
        let feasible = check_against_online(
            &format!("mpLP {case}"),
            &sol,
            |t| lp.solve_at(t).unwrap(),
            |t| margin_of(&lp.G, &lp.w, &lp.S, t),
            |z, t| lp.cost(z, t),
            nt,
            200 + case,
        );
        eprintln!(
            "mpLP {case}: {} regions, {feasible} feasible samples",
            sol.regions.len()
        );
    }
}

fn check_lp_mpc(file: &str, seed: u64) {
    let p = load(file);
    let Condensed::Lp(lp) = p.condense().unwrap() else {
        panic!("{file} is not an LP problem")
    };
    let t0 = std::time::Instant::now();
    let sol = lp.regularized(p.rho).unwrap().solve().unwrap();
    eprintln!(
        "{file}: {} regions in {:?}, {:?}",
        sol.regions.len(),
        t0.elapsed(),
        sol.stats
    );
    let nU = p.N * p.n_u();
    let (mut feasible, mut boundary) = (0, 0);
    for x0 in samples(&sol, &[-6.0, -6.0], &[6.0, 6.0], 10_000, seed) {
        let inside = p.X.contains(&x0);
        match (lp.solve_at(&x0).unwrap(), sol.evaluate(&x0)) {
            (Outcome::Optimal { x, .. }, Some((_, z))) if inside => {
                feasible += 1;
                let (cost, viol) = p.simulate(&x0, &z.as_slice()[..nU]);
                let (online, _) = p.simulate(&x0, &x.as_slice()[..nU]);
                assert!(
                    viol <= 1e-6,
                    "{file}: explicit input infeasible at {x0}: {viol}"
                );
                assert!(
                    close(cost, online),
                    "{file}: cost {cost} != online {online} at {x0}"
                );
            }
            (Outcome::Optimal { .. }, None) if inside => panic!("{file}: hole at {x0}"),
            (Outcome::Infeasible, Some((_, z))) if inside => {
                let (_, viol) = p.simulate(&x0, &z.as_slice()[..nU]);
                assert!(
                    viol <= 1e-6,
                    "{file}: region outside the feasible set at {x0}"
                );
                boundary += 1;
            }
            (Outcome::Failed(s), _) => panic!("{file}: online LP failed ({s:?}) at {x0}"),
            _ => {}
        }
    }
    eprintln!("{file}: {feasible} feasible samples, {boundary} boundary");
    assert!(feasible > 1000);
}

#[test]
fn double_integrator_inf_norm_agrees_with_online_lp() {
    check_lp_mpc("double_integrator_infnorm.toml", 3);
}

#[test]
fn double_integrator_1_norm_agrees_with_online_lp() {
    check_lp_mpc("double_integrator_1norm.toml", 4);
}

/// The min-time problem file (known constant disturbance as a third parameter): explicit
/// cost against clarabel on the condensed QP, feasibility by simulation with the disturbance.
#[test]
fn disturbance_parameter_problem_agrees_with_online_qp() {
    let p = load("double_integrator_mintime.toml");
    let Condensed::Qp(q) = p.condense().unwrap() else {
        panic!("not a QP problem")
    };
    let sol = q.solve().unwrap();
    let pts = samples(&sol, &[-6.0, -6.0, -0.12], &[6.0, 6.0, 0.12], 10_000, 9);
    let (mut feasible, mut boundary) = (0, 0);
    for th in &pts {
        let inside = p.parameter_set().unwrap().contains(th);
        match (q.solve_at(th).unwrap(), sol.evaluate(th)) {
            (Outcome::Optimal { objective, .. }, Some((_, z))) => {
                feasible += 1;
                let (_, viol) = p.simulate(th, z.as_slice());
                assert!(viol <= 1e-6, "explicit input infeasible at {th}");
                let j = q.cost(&z, th);
                assert!(
                    close(j, objective),
                    "cost {j} != online {objective} at {th}"
                );
            }
            (Outcome::Optimal { .. }, None) if inside => panic!("hole at {th}"),
            (Outcome::Infeasible, Some((_, z))) if inside => {
                let (_, viol) = p.simulate(th, z.as_slice());
                assert!(
                    viol <= 1e-5,
                    "region outside the feasible set at {th}: {viol}"
                );
                boundary += 1;
            }
            (Outcome::Failed(s), _) => {
                // Acceptable only where the feasible set is (numerically) a point.
                let m = margin_of(&q.G, &q.w, &q.S, th);
                assert!(
                    m.abs() < 1e-6,
                    "online solve failed ({s:?}) at {th}, margin {m}"
                );
                boundary += 1;
            }
            _ => {}
        }
    }
    eprintln!(
        "mintime: {} regions, {} samples, {feasible} feasible, {boundary} boundary",
        sol.regions.len(),
        pts.len()
    );
    assert!(feasible > 500);
}

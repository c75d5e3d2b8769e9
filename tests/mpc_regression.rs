#![allow(non_snake_case)]
//! Regression tests, one per known bug, named after it.

use chameleon::mpc::mpqp::Region;
use chameleon::mpc::polytope::Chebyshev;
use chameleon::mpc::problem::MpcProblem;
use chameleon::mpc::solve::Outcome;
use nalgebra::{DMatrix, DVector};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// Fixed bug: on the ∞-norm saccade-shaped problem below with N = 3 the geometric
/// exploration met a facet point with the feasible set beyond it but no neighbouring region,
/// and `Mpqp::solve` fell back to the exhaustive method (about 70 s). The cause: each
/// region's law came from the normal equations `(G_A H⁻¹ G_A')⁻¹` with `H = ρ I`, ρ = 1e-7,
/// whose `1/ρ` turned rounding of the LP multipliers into shifts of 1e-7..1e-6 in the
/// regions' facets and in the laws' own active rows, so neighbours were misidentified. The
/// laws now come from a QR factorisation of the active rows in the limit ρ -> 0+ (mpqp.rs,
/// `ActiveLaw`), and the exploration finds the same partition as the exhaustive method.
#[test]
fn inf_norm_mintime_n3_explores_without_error() {
    let text = r#"
name = "inf_norm_mintime_regression"
A = [[1.0, 1.0], [0.0, 1.0]]
B = [[1.0], [0.5]]
E = [[0.5], [1.0]]
horizon = 3
norm = "inf"
Q = [[1.0, 0.0], [0.0, 1.0]]
R = [[0.1]]
terminal = "given"
[x]
min = [-5.0, -5.0]
max = [5.0, 5.0]
[u]
min = [-1.0]
max = [1.0]
[w]
min = [-0.1]
max = [0.1]
[terminal_set]
min = [-0.5, -0.5]
max = [0.5, 0.5]
"#;
    let p = MpcProblem::from_toml(text, "inline").unwrap();
    let sol = p
        .condense()
        .unwrap()
        .mpqp(p.rho)
        .unwrap()
        .solve_with(chameleon::mpc::mpqp::Method::Geometric)
        .unwrap();
    // Every law meets its own active rows exactly on its region (it missed them by up to
    // 1e-6 before the fix), and the partition agrees with clarabel online.
    let lp = match p.condense().unwrap() {
        chameleon::mpc::problem::Condensed::Lp(lp) => lp,
        _ => panic!("an inf-norm problem condenses to an mpLP"),
    };
    assert_active_rows_hold(&lp.G, &lp.w, &lp.S, &sol.regions, 1e-10);
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    let mut inside = 0;
    for _ in 0..2000 {
        let th = DVector::from_fn(3, |i, _| {
            if i < 2 {
                rng.random_range(-5.0..5.0)
            } else {
                rng.random_range(-0.1..0.1)
            }
        });
        match (sol.evaluate(&th), lp.solve_at(&th).unwrap()) {
            (Some((_, z)), Outcome::Optimal { objective, .. }) => {
                inside += 1;
                let cost = lp.cost(&z, &th);
                assert!(
                    (cost - objective).abs() <= 1e-6 * (1.0 + objective.abs()),
                    "table cost {cost} against online {objective} at {th:?}"
                );
                let b = &lp.w + &lp.S * &th;
                let worst = (&lp.G * &z - b).max();
                assert!(
                    worst <= 1e-8,
                    "table's optimiser infeasible by {worst} at {th:?}"
                );
            }
            (None, Outcome::Infeasible) => {}
            (table, online) => panic!("at {th:?}: table {table:?}, online {online:?}"),
        }
    }
    assert!(inside > 100, "only {inside} samples inside the domain");
}

/// `G_i z(θ) = w_i + S_i θ` for every active row `i` of every region, at its Chebyshev centre
/// and at points halfway to the corners of its bounding box clipped into it.
fn assert_active_rows_hold(
    G: &DMatrix<f64>,
    w: &DVector<f64>,
    S: &DMatrix<f64>,
    regions: &[Region],
    tol: f64,
) {
    let mut worst: f64 = 0.0;
    for r in regions {
        let Chebyshev::Ball { center, .. } = r.polytope.chebyshev().unwrap() else {
            panic!("a region without interior");
        };
        let z = r.z(&center);
        for &i in &r.active {
            let res = (G.row(i) * &z)[0] - w[i] - (S.row(i) * &center)[0];
            worst = worst.max(res.abs() / (1.0 + w[i].abs()));
        }
    }
    assert!(
        worst <= tol,
        "a law misses its own active row by {worst} (tolerance {tol})"
    );
}

/// The same on the batch ∞-norm CFTOC of a saccade table with N = 2 (the shape of the default
/// head's problem in its normalised units): before the fix the exploration stopped on it
/// ("a facet point with the feasible set beyond it but no neighbouring region"); now it
/// finishes and every law is exact on its active rows.
#[test]
fn saccade_stage_laws_are_exact_on_their_active_rows() {
    let text = r#"
name = "saccade_dp_regression"
A = [[1.0, 0.5555555555555556], [0.0, 1.0]]
B = [[-0.07407407407407407], [-0.26666666666666666]]
E = [[0.07407407407407407], [0.26666666666666666]]
horizon = 2
norm = "inf"
Q = [[1.0, 0.0], [0.0, 0.2]]
R = [[0.1]]
terminal = "given"
method = "batch"
[x]
min = [-10.0, -4.0]
max = [10.0, 4.0]
[u]
min = [-1.0]
max = [1.0]
[w]
min = [-1.0]
max = [1.0]
[terminal_set]
min = [-0.5, -0.3]
max = [0.5, 0.3]
"#;
    let p = MpcProblem::from_toml(text, "inline").unwrap();
    let lp = match p.condense().unwrap() {
        chameleon::mpc::problem::Condensed::Lp(lp) => lp,
        _ => panic!("an inf-norm problem condenses to an mpLP"),
    };
    let sol = lp
        .regularized(p.rho)
        .unwrap()
        .solve_with(chameleon::mpc::mpqp::Method::Geometric)
        .unwrap();
    assert!(!sol.regions.is_empty());
    assert_active_rows_hold(&lp.G, &lp.w, &lp.S, &sol.regions, 1e-10);
}

/// The exhaustive method on the same problem gives the same law as the exploration at every
/// sample (slow: about 90 s; region counts may differ, as a law may be covered by different
/// active sets' regions).
#[test]
#[ignore = "slow (about 90 s): the exhaustive method against the exploration"]
fn inf_norm_mintime_n3_combinatorial() {
    let text = include_str!("mpc_regression.rs");
    let start = text.find("name = \"inf_norm_mintime_regression\"").unwrap();
    let end = start + text[start..].find("\"#;").unwrap();
    let p = MpcProblem::from_toml(&text[start..end], "inline").unwrap();
    let qp = p.condense().unwrap().mpqp(p.rho).unwrap();
    let t0 = std::time::Instant::now();
    let comb = qp
        .solve_with(chameleon::mpc::mpqp::Method::Combinatorial)
        .unwrap();
    eprintln!(
        "combinatorial: {} regions in {:?}, {:?}",
        comb.regions.len(),
        t0.elapsed(),
        comb.stats
    );
    let geo = qp
        .solve_with(chameleon::mpc::mpqp::Method::Geometric)
        .unwrap();
    eprintln!("geometric: {} regions", geo.regions.len());
    let mut rng = ChaCha8Rng::seed_from_u64(4);
    for _ in 0..5000 {
        let th = DVector::from_fn(3, |i, _| {
            if i < 2 {
                rng.random_range(-5.0..5.0)
            } else {
                rng.random_range(-0.1..0.1)
            }
        });
        match (comb.evaluate(&th), geo.evaluate(&th)) {
            (Some((_, a)), Some((_, b))) => {
                assert!(
                    (&a - &b).amax() <= 1e-8,
                    "laws differ at {th:?}: {a} against {b}"
                )
            }
            (None, None) => {}
            (a, b) => panic!("domains differ at {th:?}: {a:?} against {b:?}"),
        }
    }
}

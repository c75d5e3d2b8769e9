#![allow(non_snake_case)]
//! Oracle for every committed head table: at 10,000 random parameters (half uniform in a box
//! around the domain, half within 1e-7..1e-3 of a region's boundary, on either side: the
//! outer boundary and the facets between regions) the table and clarabel solving the same
//! problem online agree on
//! feasibility (no holes, nothing claimed outside), and fixing u_0 to the table's value gives
//! the online optimal cost to 1e-6 relative. For the pursuit the online problem is the
//! vertex scenario tree of (6.2) (`minmax::condense`), independent of the dynamic
//! programming that made the table.

use chameleon::config::Config;
use chameleon::mpc::head::{distinct_problems, file_name};
use chameleon::mpc::mpqp::Mplp;
use chameleon::mpc::polytope::Chebyshev;
use chameleon::mpc::problem::{Condensed, MpcProblem};
use chameleon::mpc::solve::{Outcome, lp};
use chameleon::mpc::table::Table;
use nalgebra::{DMatrix, DVector};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// The LP at `theta` with `u_0 = u` (two extra rows), its optimal cost.
/// `slack`: how far `u_0` may move from the table's (1e-9, more at a parameter the
/// membership slack admits just outside the parameter set, where the feasible `u_0` can
/// be that much narrower than the law extrapolated).
fn cost_with_u0(lp_: &Mplp, theta: &DVector<f64>, u: f64, slack: f64) -> Option<f64> {
    let nz = lp_.c.len();
    let b = &lp_.w + &lp_.S * theta;
    let r = lp_.G.nrows();
    let mut G = lp_.G.clone().insert_rows(r, 2, 0.0);
    let mut b = b.insert_rows(r, 2, 0.0);
    G[(r, 0)] = 1.0;
    b[r] = u + slack;
    G[(r + 1, 0)] = -1.0;
    b[r + 1] = -u + slack;
    let _ = nz;
    match lp(&lp_.c, &G, &b).ok()? {
        Outcome::Optimal { objective, .. } => Some(objective),
        _ => None,
    }
}

/// `min ‖θ' - θ‖_∞` over the parameters where the LP is feasible (an LP in `(z, θ', s)`).
fn distance_to_feasible(lp_: &Mplp, theta: &DVector<f64>) -> f64 {
    let (m, nz) = lp_.G.shape();
    let nt = theta.len();
    let n = nz + nt + 1;
    let mut A = DMatrix::zeros(m + 2 * nt, n);
    let mut b = DVector::zeros(m + 2 * nt);
    A.view_mut((0, 0), (m, nz)).copy_from(&lp_.G);
    A.view_mut((0, nz), (m, nt)).copy_from(&(-&lp_.S));
    b.rows_mut(0, m).copy_from(&lp_.w);
    for j in 0..nt {
        // θ'_j - s <= θ_j and -θ'_j - s <= -θ_j
        A[(m + 2 * j, nz + j)] = 1.0;
        A[(m + 2 * j, n - 1)] = -1.0;
        b[m + 2 * j] = theta[j];
        A[(m + 2 * j + 1, nz + j)] = -1.0;
        A[(m + 2 * j + 1, n - 1)] = -1.0;
        b[m + 2 * j + 1] = -theta[j];
    }
    let mut c = DVector::zeros(n);
    c[n - 1] = 1.0;
    match lp(&c, &A, &b) {
        Ok(Outcome::Optimal { objective, .. }) => objective,
        other => panic!("distance LP: {other:?}"),
    }
}

#[test]
fn every_head_table_agrees_with_clarabel_online() {
    let config = Config::embedded_default().expect("default configuration");
    for raw in distinct_problems(&config).expect("problems") {
        // The committed file (tests/mpc_tables_fresh.rs checks it is what the generator makes).
        let file = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("mpc_tables")
            .join(file_name(&raw));
        let table = Table::load(&file, Some(&raw)).expect("committed table");
        agrees_with_clarabel(&raw, &table);
    }
}

/// The pursuit below the base speed (`mpc.pursuit.base_speed_target_accel_max_pos_s2`, not
/// in the default configuration, so generated here).
#[test]
fn the_base_speed_pursuit_agrees_with_clarabel_online() {
    let text = crate::support::default_with_base_speed_pursuit(8000.0);
    let config = Config::from_toml(&text, "base-speed test").expect("configuration");
    let problems = distinct_problems(&config).expect("problems");
    let raw = problems
        .iter()
        .find(|r| r.name == "pursuit_base")
        .expect("a base-speed pursuit");
    let table = Table::generate(raw).expect("generated").table;
    agrees_with_clarabel(raw, &table);
}

fn agrees_with_clarabel(raw: &chameleon::mpc::problem::RawProblem, table: &Table) {
    {
        let p = MpcProblem::from_raw(raw).expect("problem");
        let Condensed::Lp(online) = p.condense().expect("condense") else {
            panic!("{}: the head tables are LPs", raw.name)
        };
        let law = table.law();
        let (lo, hi) = p.parameter_set().unwrap().bounding_box().unwrap();
        // The domains are far smaller than the saccade boxes: sample around the domain.
        let (mut dlo, mut dhi) = (vec![f64::MAX; lo.len()], vec![f64::MIN; lo.len()]);
        let n = law.n_theta();
        let mut polytopes = Vec::new();
        for i in 0..law.n_regions() {
            let (a, b) = law.region_rows(i);
            let P = chameleon::mpc::Polytope::new(
                DMatrix::from_row_slice(b.len(), n, &a),
                DVector::from_column_slice(&b),
            )
            .unwrap();
            let (l, h) = P.bounding_box().unwrap();
            for j in 0..n {
                dlo[j] = dlo[j].min(l[j]);
                dhi[j] = dhi[j].max(h[j]);
            }
            let Chebyshev::Ball { center, .. } = P.chebyshev().unwrap() else {
                panic!("{}: region {i} has no interior", raw.name);
            };
            polytopes.push((P, center));
        }
        let (slo, shi): (Vec<f64>, Vec<f64>) = (0..lo.len())
            .map(|j| {
                let pad = 0.1 * (dhi[j] - dlo[j]);
                (
                    (dlo[j] - pad).max(lo[j] - pad),
                    (dhi[j] + pad).min(hi[j] + pad),
                )
            })
            .unzip();
        let mut rng = ChaCha8Rng::seed_from_u64(17);
        let (mut feasible, mut infeasible) = (0, 0);
        for sample in 0..10_000 {
            let theta: Vec<f64> = if sample % 2 == 0 {
                slo.iter()
                    .zip(&shi)
                    .map(|(a, b)| rng.random_range(*a..*b))
                    .collect()
            } else {
                // From a random region's centre along a random direction to its boundary,
                // then 10^U(-7, -3) further out or back in.
                let (P, c) = &polytopes[rng.random_range(0..polytopes.len())];
                let d = DVector::from_fn(n, |_, _| rng.random_range(-1.0..1.0)).normalize();
                let Ad = P.A() * &d;
                let slack = P.b() - P.A() * c;
                let t = (0..P.n_rows())
                    .filter(|&k| Ad[k] > 1e-12)
                    .map(|k| slack[k] / Ad[k])
                    .fold(f64::INFINITY, f64::min);
                let off = 10f64.powf(rng.random_range(-7.0..-3.0))
                    * if rng.random_bool(0.5) { 1.0 } else { -1.0 };
                (c + d * (t + off)).iter().copied().collect()
            };
            let th = DVector::from_column_slice(&theta);
            let mut u = [0.0];
            let explicit = law.evaluate(&theta, &mut u);
            match online.solve_at(&th).expect("online LP") {
                Outcome::Optimal { objective, .. } => {
                    let inside = p.parameter_set().unwrap().contains(&th);
                    if !inside {
                        continue;
                    }
                    feasible += 1;
                    assert!(explicit.is_some(), "{}: hole at {theta:?}", raw.name);
                    let outside = p.parameter_set().unwrap().max_violation(&th).max(0.0);
                    let slack = 1e-9 + 10.0 * outside;
                    let fixed = cost_with_u0(&online, &th, u[0], slack).unwrap_or_else(|| {
                        panic!("{}: table's u_0 infeasible at {theta:?}", raw.name)
                    });
                    assert!(
                        (fixed - objective).abs() <= 1e-6 * objective.abs().max(1.0),
                        "{}: cost {fixed} with the table's u_0 != online {objective} at {theta:?}",
                        raw.name
                    );
                }
                Outcome::Infeasible => {
                    infeasible += 1;
                    if explicit.is_some() {
                        // Only within the membership slack of the boundary (tol::CONTAINS =
                        // 2e-7 in θ): the distance to the feasible parameter set is tiny.
                        let d = distance_to_feasible(&online, &th);
                        assert!(
                            d <= 1e-6,
                            "{}: table claims {theta:?}, {d} from the feasible set",
                            raw.name
                        );
                    }
                }
                other => panic!("{}: online LP {other:?} at {theta:?}", raw.name),
            }
        }
        eprintln!(
            "{}: {feasible} feasible, {infeasible} infeasible samples",
            raw.name
        );
        assert!(feasible > 1000, "{}: {feasible}", raw.name);
    }
}

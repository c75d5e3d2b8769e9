#![allow(non_snake_case)]
//! Minimum-time control (6.3) from the family f_1..f_Nmax: from random parameters in some
//! K_N the nominal model (with the known constant disturbance) reaches T_set in exactly the
//! smallest such N steps, using f_N, f_{N-1}, ..., f_1 in turn; and that N is minimal
//! according to clarabel (the (N-1)-step problem is infeasible online).

use std::path::Path;

use chameleon::mpc::mintime::MinTime;
use chameleon::mpc::problem::{MpcProblem, RawProblem};
use chameleon::mpc::solve::Outcome;
use nalgebra::DVector;
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;

#[test]
fn min_time_reaches_the_terminal_set_in_exactly_n_steps() {
    let path = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("config/problems/double_integrator_mintime.toml");
    let raw: RawProblem = toml::from_str(&std::fs::read_to_string(path).unwrap()).unwrap();
    const N_MAX: usize = 4;
    let t0 = std::time::Instant::now();
    let mt = MinTime::generate(&raw, N_MAX).unwrap();
    for N in 1..=N_MAX {
        eprintln!("f_{N}: {} regions", mt.law(N).unwrap().n_regions());
    }
    eprintln!("generated in {:?}", t0.elapsed());
    let problems: Vec<MpcProblem> = (1..=N_MAX)
        .map(|N| {
            let mut r = raw.clone();
            r.horizon = N;
            MpcProblem::from_raw(&r).unwrap()
        })
        .collect();
    let lps: Vec<_> = problems.iter().map(|p| p.condense().unwrap()).collect();
    let p = &problems[0];
    let T = p.X_f.clone().unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(5);
    let mut counts = [0usize; N_MAX + 1];
    let mut u = [0.0];
    for _ in 0..3000 {
        let theta = [
            rng.random_range(-5.0..5.0),
            rng.random_range(-5.0..5.0),
            rng.random_range(-0.1..0.1),
        ];
        let Some(n_star) = mt.evaluate(&theta, &mut u) else {
            continue;
        };
        counts[n_star] += 1;
        // Minimal: the (N*-1)-step problem has no solution at this parameter.
        if n_star > 1 {
            let th = DVector::from_column_slice(&theta);
            let online = match &lps[n_star - 2] {
                chameleon::mpc::problem::Condensed::Lp(lp) => lp.solve_at(&th).unwrap(),
                chameleon::mpc::problem::Condensed::Qp(qp) => qp.solve_at(&th).unwrap(),
            };
            assert!(
                matches!(online, Outcome::Infeasible),
                "K_{} holds {theta:?} online but f_{} was chosen",
                n_star - 1,
                n_star
            );
        }
        let wbar = DVector::from_element(1, theta[2]);
        let mut x = DVector::from_column_slice(&theta[..2]);
        for k in 0..n_star {
            let th = [x[0], x[1], theta[2]];
            let n_k = mt
                .evaluate(&th, &mut u)
                .unwrap_or_else(|| panic!("left every K_N at step {k} from {theta:?}"));
            assert_eq!(n_k, n_star - k, "not minimum time from {theta:?}");
            x = &p.A * &x + &p.B * DVector::from_element(1, u[0]) + &p.E * &wbar;
            assert!(p.X.max_violation(&x) <= 1e-6, "state constraint violated");
        }
        assert!(
            T.max_violation(&x) <= 1e-6,
            "not in T_set after {n_star} steps from {theta:?}"
        );
    }
    eprintln!("samples by minimal horizon: {counts:?}");
    assert!(counts[1..].iter().all(|&c| c > 20), "{counts:?}");
}

//! The search tree against a linear scan of the regions: same answer inside, "outside"
//! exactly where no region holds the point, the same first input, no law lost.

use std::path::Path;

use chameleon::mpc::ExplicitLaw;
use chameleon::mpc::mpqp::MpqpSolution;
use chameleon::mpc::problem::MpcProblem;
use nalgebra::DVector;
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;

fn solve(file: &str) -> (MpcProblem, MpqpSolution) {
    let path = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("config/problems")
        .join(file);
    let p = MpcProblem::from_file(&path).unwrap();
    let sol = p.condense().unwrap().mpqp(p.rho).unwrap().solve().unwrap();
    (p, sol)
}

fn check(file: &str, seed: u64) {
    let (p, sol) = solve(file);
    let m = p.n_u();
    let law = ExplicitLaw::new(&sol.regions, m).unwrap();
    eprintln!(
        "{file}: {} regions, {} laws, {} nodes, depth {}",
        law.n_regions(),
        law.n_laws(),
        law.n_nodes(),
        law.depth()
    );
    assert_eq!(law.n_regions(), sol.regions.len());
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let (mut inside, mut outside) = (0, 0);
    let mut u = vec![0.0; m];
    for _ in 0..20_000 {
        // A box well beyond the domain |x_i| <= 5, so "outside" is exercised too.
        let theta = [rng.random_range(-8.0..8.0), rng.random_range(-8.0..8.0)];
        let tree = law.evaluate(&theta, &mut u);
        let scan = sol.evaluate(&DVector::from_column_slice(&theta));
        match (tree, scan) {
            (Some(i), Some((_, z))) => {
                inside += 1;
                assert!(
                    sol.regions[i]
                        .polytope
                        .contains(&DVector::from_column_slice(&theta))
                );
                for k in 0..m {
                    assert!(
                        (u[k] - z[k]).abs() <= 1e-8,
                        "{file}: u differs at {theta:?}"
                    );
                }
            }
            (None, None) => outside += 1,
            (t, s) => panic!(
                "{file}: tree {t:?} but scan {:?} at {theta:?}",
                s.map(|x| x.0)
            ),
        }
        assert_eq!(
            law.locate(&theta).is_some(),
            law.locate_linear(&theta).is_some()
        );
    }
    eprintln!("{file}: {inside} inside, {outside} outside");
    assert!(inside > 1000 && outside > 1000);
    assert_eq!(law.locate(&[100.0, 100.0]), None);
    assert_eq!(law.locate(&[-100.0, 0.0]), None);
}

#[test]
fn tree_agrees_with_scan_double_integrator_lqr() {
    check("double_integrator_lqr.toml", 1);
}

#[test]
fn tree_agrees_with_scan_double_integrator_free() {
    check("double_integrator_free.toml", 2);
}

#[test]
fn tree_agrees_with_scan_double_integrator_inf_norm() {
    check("double_integrator_infnorm.toml", 3);
}

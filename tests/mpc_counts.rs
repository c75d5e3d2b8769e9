//! The generic generator against MPT3's published double-integrator region counts
//! (`control.md`): quadratic cost, N = 5, 25 regions with the LQR terminal set and penalty,
//! 21 without terminal set and P = I. Both exploration methods must find them.

use std::path::Path;

use chameleon::mpc::mpqp::Method;
use chameleon::mpc::problem::MpcProblem;

fn regions(file: &str, method: Method) -> usize {
    let path = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("config/problems")
        .join(file);
    let problem = MpcProblem::from_file(&path).unwrap();
    let mpqp = problem.condense().unwrap().mpqp(problem.rho).unwrap();
    let sol = mpqp.solve_with(method).unwrap();
    eprintln!(
        "{file} ({method:?}): {} regions, {:?}",
        sol.regions.len(),
        sol.stats
    );
    sol.regions.len()
}

#[test]
fn double_integrator_with_lqr_terminal_set_has_25_regions() {
    assert_eq!(regions("double_integrator_lqr.toml", Method::Geometric), 25);
    assert_eq!(
        regions("double_integrator_lqr.toml", Method::Combinatorial),
        25
    );
}

#[test]
fn double_integrator_without_terminal_set_has_21_regions() {
    assert_eq!(
        regions("double_integrator_free.toml", Method::Geometric),
        21
    );
    assert_eq!(
        regions("double_integrator_free.toml", Method::Combinatorial),
        21
    );
}

/// The ∞-norm problem of `config/problems`: the region count the exhaustive method finds
/// (it visits every independent feasible active set) must be what the exploration finds.
/// About a minute even for this, the cheaper of the two LP problems, so it is ignored by
/// default (`cargo test --test tests mpc_counts:: -- --ignored`); the 1-norm problem is not compared.
#[test]
#[ignore = "about a minute: the exhaustive method visits ~230k active sets; run with --ignored"]
fn lp_problems_geometric_matches_combinatorial() {
    let geo = regions("double_integrator_infnorm.toml", Method::Geometric);
    let comb = regions("double_integrator_infnorm.toml", Method::Combinatorial);
    assert_eq!(geo, comb);
}

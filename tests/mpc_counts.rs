//! The generic generator against MPT3's published double-integrator region counts
//! (`control.md`): quadratic cost, N = 5, 25 regions with the LQR terminal set and penalty,
//! 21 without terminal set and P = I.

use std::path::Path;

use chameleon::mpc::problem::MpcProblem;

fn regions(file: &str) -> usize {
    let path = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("config/problems")
        .join(file);
    let problem = MpcProblem::from_file(&path).unwrap();
    let mpqp = problem.condense().unwrap().mpqp(problem.rho).unwrap();
    let sol = mpqp.solve().unwrap();
    eprintln!("{file}: {} regions, {:?}", sol.regions.len(), sol.stats);
    sol.regions.len()
}

#[test]
fn double_integrator_with_lqr_terminal_set_has_25_regions() {
    assert_eq!(regions("double_integrator_lqr.toml"), 25);
}

#[test]
fn double_integrator_without_terminal_set_has_21_regions() {
    assert_eq!(regions("double_integrator_free.toml"), 21);
}

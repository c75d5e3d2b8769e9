//! Regression tests, one per known bug, named after it.

use chameleon::mpc::problem::MpcProblem;

/// Known bug (open): on the ∞-norm saccade-shaped problem below with N = 3 the geometric
/// exploration meets a facet point where the far-side active set found by clarabel a step
/// beyond gives no full-dimensional critical region at ρ = 1e-7, and stops with "a facet
/// point with the feasible set beyond it but no neighbouring region" (an honest error, not
/// a hole). `Mpqp::solve` then falls back to the exhaustive method (97 regions, about 70 s).
/// The quadratic version of the same problem explores fine (tests/mpc_mintime.rs).
#[test]
#[ignore = "open bug: degenerate inf-norm exploration (see doc comment)"]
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
    // The exhaustive method finds 97 regions (inf_norm_mintime_n3_combinatorial).
    assert_eq!(sol.regions.len(), 97);
}

/// The exhaustive method on the same problem (slow; shows whether the exploration's error
/// is a missed region or a real gap).
#[test]
#[ignore = "slow, diagnostic for the open bug above"]
fn inf_norm_mintime_n3_combinatorial() {
    let text = include_str!("mpc_regression.rs");
    let start = text.find("name = \"inf_norm_mintime_regression\"").unwrap();
    let end = start + text[start..].find("\"#;").unwrap();
    let p = MpcProblem::from_toml(&text[start..end], "inline").unwrap();
    let t0 = std::time::Instant::now();
    let sol = p
        .condense()
        .unwrap()
        .mpqp(p.rho)
        .unwrap()
        .solve_with(chameleon::mpc::mpqp::Method::Combinatorial)
        .unwrap();
    eprintln!(
        "combinatorial: {} regions in {:?}, {:?}",
        sol.regions.len(),
        t0.elapsed(),
        sol.stats
    );
    assert_eq!(sol.regions.len(), 97);
}

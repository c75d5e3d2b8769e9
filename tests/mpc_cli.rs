//! The `tables` commands run end to end through clap, as the binary will call them.

use std::path::Path;
use std::process::ExitCode;

use chameleon::mpc::cli::{TablesCommand, run};
use chameleon::mpc::table::Table;
use clap::Parser;

#[derive(Parser)]
struct Cli {
    #[command(subcommand)]
    cmd: TablesCommand,
}

fn call(args: &[&str]) -> anyhow::Result<ExitCode> {
    let cli = Cli::try_parse_from(std::iter::once("tables").chain(args.iter().copied()))?;
    run(&cli.cmd)
}

#[test]
fn generate_eval_describe_bench_plot() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().to_str().unwrap();
    let problem =
        Path::new(env!("CARGO_MANIFEST_DIR")).join("config/problems/double_integrator_lqr.toml");
    call(&[
        "generate",
        "--problem",
        problem.to_str().unwrap(),
        "--out",
        out,
        "--json",
    ])
    .unwrap();
    let table = dir.path().join("double_integrator_lqr.json");
    let t = Table::load(&table, None).unwrap();
    assert_eq!(t.header.regions, 25);
    let tf = table.to_str().unwrap();
    call(&["eval", "--table", tf, "--state", "-1.5,0.25", "--json"]).unwrap();
    call(&["eval", "--table", tf, "--state", "9,9"]).unwrap();
    assert!(call(&["eval", "--table", tf, "--state", "1,2,3"]).is_err());
    call(&["describe", "--table", tf, "--json"]).unwrap();
    call(&["bench", "--table", tf, "--samples", "50", "--json"]).unwrap();
    let svg = dir.path().join("p.svg");
    call(&["plot", "--table", tf, "--out", svg.to_str().unwrap()]).unwrap();
    let text = std::fs::read_to_string(&svg).unwrap();
    assert_eq!(text.matches("<polygon").count(), 25);
    assert!(call(&["plot", "--table", tf, "--out", "x.svg", "--fix", "0=1"]).is_err());
    // A missing table is an error with the path, not a panic.
    let err = call(&["eval", "--table", "/nonexistent/t.json", "--state", "0,0"]).unwrap_err();
    assert!(err.to_string().contains("/nonexistent/t.json"));
}

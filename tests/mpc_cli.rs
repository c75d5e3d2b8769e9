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

#[test]
fn the_pursuit_table_is_drawn_in_positions_with_a_legend_of_laws() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let pursuit = std::fs::read_dir(root.join("mpc_tables"))
        .unwrap()
        .filter_map(|e| e.ok().map(|e| e.path()))
        .find(|p| {
            p.file_name()
                .and_then(|n| n.to_str())
                .is_some_and(|n| n.starts_with("pursuit-"))
        })
        .expect("the default's pursuit table is committed");
    let dir = tempfile::tempdir().unwrap();
    let svg = dir.path().join("pursuit.svg");
    let t = Table::load(&pursuit, None).unwrap();
    // The pursuit's parameter is (e, e', u_{k-1}): Fig. 6.3's plane at u_{k-1} = 0.
    let mut args = vec![
        "plot",
        "--table",
        pursuit.to_str().unwrap(),
        "--out",
        svg.to_str().unwrap(),
    ];
    if t.body.parameters.len() > 2 {
        args.extend(["--fix", "2=0"]);
    }
    call(&args).unwrap();
    let text = std::fs::read_to_string(&svg).unwrap();
    // Every region the plane cuts is one polygon; not every region reaches it.
    let drawn = text.matches("<polygon").count();
    assert!(
        drawn > 0 && drawn <= t.header.regions,
        "{drawn} polygons for {} regions",
        t.header.regions
    );
    // Fig. 6.3: error (positions) against error speed (positions/s), +-30 positions.
    for needle in [
        "tracking error (positions)",
        "tracking error speed (positions/s)",
        "infeasible",
        "\n30\n",
        "\n-30\n",
    ] {
        assert!(text.contains(needle), "{needle} missing");
    }
    // A legend of laws where they can be told apart by colour, else feasible/infeasible.
    let legend = if chameleon::mpc::plot::legend_by_law(t.header.laws) {
        "law 0".to_string()
    } else {
        format!("feasible ({} laws)", t.header.laws)
    };
    assert!(text.contains(&legend), "{legend} missing");
    assert!(!text.contains("hsl("));
}

/// Runs the binary with its stdout a pipe nobody reads (the read end closed
/// before it starts): every write fails with EPIPE.
fn with_closed_stdout(args: &[&str]) -> std::process::Output {
    use std::os::fd::OwnedFd;
    let (read_end, write_end): (OwnedFd, OwnedFd) = nix::unistd::pipe().unwrap();
    drop(read_end);
    std::process::Command::new(env!("CARGO_BIN_EXE_chameleon"))
        .args(args)
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .stdout(std::process::Stdio::from(write_end))
        .stderr(std::process::Stdio::piped())
        .output()
        .unwrap()
}

#[test]
fn a_reader_that_has_gone_ends_the_tools_quietly() {
    use std::os::unix::process::ExitStatusExt;
    for args in [
        &[
            "tables",
            "describe",
            "--table",
            "mpc_tables/double_integrator_lqr.json",
        ][..],
        &[
            "plan",
            "--scenario",
            "config/scan_1d_two_cameras.toml",
            "--steps",
            "5",
        ],
        &["check-config", "config/default.toml"],
    ] {
        let output = with_closed_stdout(args);
        let stderr = String::from_utf8_lossy(&output.stderr);
        assert!(!stderr.contains("panicked"), "{args:?}: {stderr}");
        assert!(
            output.status.success() || output.status.signal() == Some(13),
            "{args:?}: {:?} {stderr}",
            output.status
        );
    }
}

//! The seed's observations (section 7.2) as numbers, from `--no-target` runs of the four
//! scenario files.

use chameleon::planner::cli::{PlanArgs, render, simulate};
use chameleon::planner::summary::{Summary, summarise};
use std::path::PathBuf;

fn args(file: &str, steps: usize) -> PlanArgs {
    PlanArgs {
        scenario: PathBuf::from(env!("CARGO_MANIFEST_DIR"))
            .join("config")
            .join(file),
        steps,
        seed: 0,
        no_target: true,
        json: true,
        plot: None,
    }
}

fn summary(file: &str, steps: usize) -> Summary {
    let a = args(file, steps);
    let (scenario, trace) = simulate(&a).unwrap();
    let s = summarise(&scenario, &trace);
    eprintln!("{file}: {}", serde_json::to_string(&s).unwrap());
    for st in trace.steps.iter().take(40) {
        eprint!("{:?} ", st.action);
    }
    eprintln!();
    s
}

#[test]
fn explore() {
    summary("scan_1d_two_cameras.toml", 100);
    summary("scan_1d_front_weighted.toml", 100);
    summary("scan_1d_four_cameras.toml", 100);
    summary("scan_2d_hemisphere.toml", 100);
    let _ = render;
}

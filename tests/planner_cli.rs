//! `chameleon plan` as a library call: JSON and text output, the SVG plot, errors.

use chameleon::planner::cli::{PlanArgs, render, run, simulate};
use chameleon::planner::{Observation, Planner, Scenario};
use std::path::PathBuf;

fn config(file: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("config")
        .join(file)
}

#[test]
fn json_lists_every_step_and_the_summary_figures() {
    let a = PlanArgs {
        scenario: config("scan_1d_two_cameras.toml"),
        steps: 12,
        seed: 0,
        no_target: true,
        json: true,
        plot: None,
    };
    let (scenario, trace) = simulate(&a).unwrap();
    let out = render(&a, &scenario, &trace).unwrap();
    let v: serde_json::Value = serde_json::from_str(&out).unwrap();
    let steps = v["steps"].as_array().unwrap();
    assert_eq!(steps.len(), 12);
    assert_eq!(steps[0]["action"].as_array().unwrap().len(), 2);
    assert!(steps[0]["value"].as_f64().unwrap() > 0.0);
    assert_eq!(steps[0]["belief"].as_array().unwrap().len(), 11);
    let pair = &v["summary"]["pairs"][0];
    assert!(pair["forward_correlation"].is_number());
    assert!(pair["angle_above_90_fraction"].is_number());
    assert!(v["summary"]["front_fraction"].is_number());
}

#[test]
fn text_output_and_plot_file() {
    let dir = tempfile::tempdir().unwrap();
    let svg = dir.path().join("scan.svg");
    let a = PlanArgs {
        scenario: config("scan_2d_hemisphere.toml"),
        steps: 5,
        seed: 0,
        no_target: true,
        json: false,
        plot: Some(svg.clone()),
    };
    let (scenario, trace) = simulate(&a).unwrap();
    let text = render(&a, &scenario, &trace).unwrap();
    assert!(text.contains("step    1  action"), "{text}");
    assert!(text.contains("no target (--no-target)"), "{text}");
    run(&a).unwrap();
    let drawn = std::fs::read_to_string(&svg).unwrap();
    assert!(
        drawn.starts_with("<svg"),
        "{}",
        &drawn[..drawn.len().min(80)]
    );
    assert!(drawn.contains("polyline") || drawn.contains("path"));
}

#[test]
fn a_missing_scenario_is_an_error_naming_the_file() {
    let a = PlanArgs {
        scenario: config("no_such_scenario.toml"),
        steps: 1,
        seed: 0,
        no_target: true,
        json: false,
        plot: None,
    };
    let err = run(&a).unwrap_err().to_string();
    assert!(err.contains("no_such_scenario.toml"), "{err}");
}

#[test]
fn every_shipped_scenario_loads() {
    let dir = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("config");
    let mut n = 0;
    for entry in std::fs::read_dir(dir).unwrap() {
        let path = entry.unwrap().path();
        let name = path.file_name().unwrap().to_string_lossy().to_string();
        if name.starts_with("scan_") && name.ends_with(".toml") {
            Scenario::from_file(&path).unwrap_or_else(|e| panic!("{name}: {e}"));
            n += 1;
        }
    }
    assert!(n >= 4);
}

#[test]
fn daemon_api_step_matches_the_simulation() {
    // One step through the daemon-facing API gives the same belief as the scanning loop.
    let scenario = Scenario::from_file(&config("scan_1d_four_cameras.toml")).unwrap();
    let planner = Planner::new(scenario.model.clone());
    let mut belief = planner.initial_belief(&scenario.initial_belief).unwrap();
    let positions = planner.model().start_positions();
    let plan = planner.plan(&belief, &positions).unwrap();
    let mut sorted = plan.action.0.clone();
    sorted.sort_unstable();
    for &r in &sorted {
        planner
            .observe(&mut belief, r, Observation::NotDetected)
            .unwrap();
    }
    planner.predict(&mut belief);
    let a = PlanArgs {
        scenario: config("scan_1d_four_cameras.toml"),
        steps: 2,
        seed: 0,
        no_target: true,
        json: true,
        plot: None,
    };
    let (_, trace) = simulate(&a).unwrap();
    assert_eq!(trace.steps[0].action, plan.action.0);
    assert_eq!(trace.steps[1].belief, belief.as_slice());
}

#[test]
fn the_arguments_parse_as_the_issue_writes_them() {
    use clap::Parser;
    #[derive(Parser)]
    struct Cli {
        #[command(flatten)]
        plan: PlanArgs,
    }
    let cli = Cli::try_parse_from([
        "plan",
        "--scenario",
        "config/scan_2d_hemisphere.toml",
        "--steps",
        "7",
        "--seed",
        "3",
        "--no-target",
        "--json",
        "--plot",
        "out.svg",
    ])
    .unwrap();
    assert_eq!(cli.plan.steps, 7);
    assert_eq!(cli.plan.seed, 3);
    assert!(cli.plan.no_target && cli.plan.json);
    assert_eq!(cli.plan.plot, Some(PathBuf::from("out.svg")));
    assert!(
        Cli::try_parse_from(["plan", "--steps", "7"]).is_err(),
        "--scenario is required"
    );
}

#[test]
fn planning_for_the_cameras_still_scanning() {
    let scenario = Scenario::from_file(&config("scan_1d_four_cameras.toml")).unwrap();
    let planner = Planner::from_scenario(&scenario);
    let belief = planner.initial_belief(&scenario.initial_belief).unwrap();
    let positions = planner.model().start_positions();
    // Cameras 0 and 2 keep scanning while 1 and 3 track: the same as a model of only 0 and 2.
    let plan = planner.plan_for(&belief, &positions, &[0, 2]).unwrap();
    let alone = Planner::new(planner.model().with_cameras(&[0, 2]).unwrap());
    let expected = alone.plan(&belief, &[positions[0], positions[2]]).unwrap();
    assert_eq!(plan, expected);
    assert_eq!(plan.action.0.len(), 2);
    assert!(planner.plan_for(&belief, &positions, &[7]).is_err());
    assert!(planner.plan_for(&belief, &positions, &[]).is_err());
    assert!(planner.plan_for(&belief, &positions, &[1, 1]).is_err());
}

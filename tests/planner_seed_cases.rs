//! The seed's observations (section 7.2) as numbers, from `--no-target` runs of the four
//! scenario files in `config/`. The thresholds sit well inside what the runs give (in the
//! comments) and well on the seed's side of "no effect".

use chameleon::planner::cli::{PlanArgs, render, simulate};
use chameleon::planner::summary::{Summary, summarise};
use std::path::PathBuf;

fn args(file: &str, steps: usize, no_target: bool, seed: u64) -> PlanArgs {
    PlanArgs {
        scenario: PathBuf::from(env!("CARGO_MANIFEST_DIR"))
            .join("config")
            .join(file),
        steps,
        seed,
        no_target,
        json: true,
        plot: None,
    }
}

fn summary(file: &str, steps: usize) -> Summary {
    let (scenario, trace) = simulate(&args(file, steps, true, 0)).unwrap();
    summarise(&scenario, &trace)
}

#[test]
fn one_d_two_cameras_start_forward_and_become_negatively_correlated() {
    let a = args("scan_1d_two_cameras.toml", 100, true, 0);
    let (scenario, trace) = simulate(&a).unwrap();
    // Both start on region 1, forward.
    assert_eq!(scenario.model.start_positions(), vec![1, 1]);
    let s = summarise(&scenario, &trace);
    let pair = &s.pairs[0];
    // Observed: -0.796 over 100 steps; the lines of sight more than 90 degrees apart 97%.
    let corr = pair.forward_correlation.unwrap();
    assert!(corr < -0.5, "forward correlation {corr}");
    assert!(pair.angle_above_90_fraction > 0.8, "{pair:?}");
    // "Quickly": already over the first 40 steps (the first ten are a mirror-image sweep).
    let early = summary("scan_1d_two_cameras.toml", 40);
    let early_corr = early.pairs[0].forward_correlation.unwrap(); // observed -0.515
    assert!(early_corr < -0.3, "first 40 steps: {early_corr}");
}

#[test]
fn front_weighted_keeps_a_camera_on_the_front_and_the_cameras_take_turns() {
    let s = summary("scan_1d_front_weighted.toml", 100);
    // Observed: front covered 100% of steps, shares 0.76 and 0.75, 48 hand-overs.
    assert!(s.front_fraction.unwrap() >= 0.9, "{s:?}");
    for c in &s.cameras {
        assert!(
            c.front_share >= 0.3,
            "{} on the front {}",
            c.name,
            c.front_share
        );
    }
    assert!(s.front_handovers.unwrap() >= 10, "{s:?}");
}

#[test]
fn four_cameras_front_ones_guard_the_entries_rear_ones_cover_three_to_nine() {
    let s = summary("scan_1d_four_cameras.toml", 100);
    let by_name = |n: &str| s.cameras.iter().find(|c| c.name == n).unwrap();
    let (fl, fr) = (by_name("front-left"), by_name("front-right"));
    let (rl, rr) = (by_name("rear-left"), by_name("rear-right"));
    // Observed: front-left on 10 for 86% of steps, front-right on 2 for 83%.
    assert!(
        fl.visit_fraction[10] > 0.6,
        "front-left on 10: {}",
        fl.visit_fraction[10]
    );
    assert!(
        fr.visit_fraction[2] > 0.6,
        "front-right on 2: {}",
        fr.visit_fraction[2]
    );
    // Now and then the front cameras visit the rest of the path (1, 11, 12): observed 26%.
    let rest_of_path: f64 = [1, 11, 12]
        .iter()
        .map(|&r| fl.visit_fraction[r] + fr.visit_fraction[r])
        .sum();
    assert!(rest_of_path > 0.05, "rest of the path {rest_of_path}");
    // The rear cameras look at every region from 3 to 9, and only there.
    for r in 3..=9 {
        assert!(
            rl.visit_fraction[r] + rr.visit_fraction[r] > 0.0,
            "region {r} never seen"
        );
    }
    let rear_elsewhere: f64 = (0..=12)
        .filter(|r| !(3..=9).contains(r))
        .map(|r| rl.visit_fraction[r] + rr.visit_fraction[r])
        .sum();
    assert_eq!(rear_elsewhere, 0.0);
}

#[test]
fn two_d_lines_of_sight_more_than_90_degrees_apart_most_of_the_time() {
    // Observed: 68.5% of 200 steps above 90 degrees, mean angle 86 degrees, forward
    // correlation -0.51 (R = 60; see the scenario file for how this depends on R).
    let s = summary("scan_2d_hemisphere.toml", 200);
    let pair = &s.pairs[0];
    assert!(pair.angle_above_90_fraction > 0.6, "{pair:?}");
    assert!(pair.forward_correlation.unwrap() < -0.3, "{pair:?}");
    for c in &s.cameras {
        let seen = c.visit_fraction.iter().filter(|&&f| f > 0.0).count();
        assert!(seen >= 20, "{} saw only {seen} regions", c.name);
    }
}

#[test]
fn same_scenario_and_seed_give_the_same_output_byte_for_byte() {
    for no_target in [true, false] {
        let a = args("scan_1d_two_cameras.toml", 40, no_target, 7);
        let (s1, t1) = simulate(&a).unwrap();
        let (s2, t2) = simulate(&a).unwrap();
        assert_eq!(render(&a, &s1, &t1).unwrap(), render(&a, &s2, &t2).unwrap());
    }
}

#[test]
fn with_a_target_the_run_reports_when_it_was_found() {
    let a = args("scan_1d_two_cameras.toml", 200, false, 3);
    let (scenario, trace) = simulate(&a).unwrap();
    let (step, camera) = trace.found.expect("found within 200 steps");
    assert_eq!(trace.steps.len(), step);
    let last = trace.steps.last().unwrap();
    // Found where the camera looked, and the target was there.
    assert_eq!(last.target, Some(last.action[camera]));
    let out = render(&a, &scenario, &trace).unwrap();
    assert!(out.contains(&format!("\"found_at_step\": {step}")), "{out}");
}

/// The sweep of R and N behind `docs/planner.md`: writes `docs/planner_sweep_*.svg` and prints
/// the figures. `cargo test --release --test tests planner_seed_cases:: -- --ignored --nocapture`
#[test]
#[ignore = "minutes in a debug build; run in release to redraw the docs' plots"]
fn sweep_r_and_the_horizon_and_draw_the_docs_plots() {
    use chameleon::planner::Scenario;
    use chameleon::planner::pattern_sweep::{Pattern, draw, holding_range, sweep};
    let root = PathBuf::from(env!("CARGO_MANIFEST_DIR"));
    let rewards: Vec<f64> = (0..=24).map(|k| 10.0 * 2f64.powf(k as f64 / 4.0)).collect();
    let cases = [
        (
            "scan_1d_two_cameras.toml",
            Pattern::NegativeCorrelation,
            "case1",
            vec![1, 2, 3, 4],
            100,
        ),
        (
            "scan_1d_front_weighted.toml",
            Pattern::FrontAndSide,
            "case2",
            vec![1, 2, 3, 4],
            100,
        ),
        (
            "scan_2d_hemisphere.toml",
            Pattern::NegativeCorrelation,
            "case4",
            vec![1, 2, 3],
            200,
        ),
    ];
    for (file, pattern, label, horizons, steps) in cases {
        let scenario = Scenario::from_file(&root.join("config").join(file)).unwrap();
        let points = sweep(&scenario, pattern, &rewards, &horizons, steps).unwrap();
        println!("{label} ({file}):");
        for p in &points {
            println!(
                "  N={} R={:8.2} corr={:>6} above90={:.2} one_front={:.2} side={:.2} handovers={} holds={}",
                p.horizon,
                p.reward,
                p.forward_correlation
                    .map_or("-".to_string(), |c| format!("{c:.2}")),
                p.angle_above_90_fraction,
                p.one_on_front_fraction,
                p.side_coverage,
                p.front_handovers,
                p.holds
            );
        }
        for &n in &horizons {
            println!("  N={n}: holds for R in {:?}", holding_range(&points, n));
        }
        let title = format!("{} against R", scenario.name);
        draw(
            &title,
            pattern,
            &points,
            &root.join("docs").join(format!("planner_sweep_{label}.svg")),
        )
        .unwrap();
    }
}

/// Case 1's pattern at two values of R inside the range the sweep finds for the shipped model
/// at N = 3 (R = 80 ... 113, docs/planner.md), and the mirror-image sweep just outside it.
#[test]
fn case_1_is_negatively_correlated_inside_its_r_range_and_mirrored_outside() {
    use chameleon::planner::Scenario;
    use chameleon::planner::pattern_sweep::{Pattern, run_case};
    let path = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("config/scan_1d_two_cameras.toml");
    let scenario = Scenario::from_file(&path).unwrap();
    let at = |reward: f64| {
        let mut case = scenario.clone();
        case.model.reward = reward;
        run_case(&case, Pattern::NegativeCorrelation, 3, 100).unwrap()
    };
    for reward in [80.0, 95.0] {
        let p = at(reward);
        assert!(p.holds, "R = {reward}: {p:?}");
    }
    // Outside: the cameras sweep as mirror images, in step.
    let p = at(160.0);
    assert!(!p.holds, "{p:?}");
    assert!(p.forward_correlation.is_some_and(|c| c > 0.9), "{p:?}");
}

/// A sweep of any scenario file, for trying parameters: `SWEEP_SCENARIO=path
/// SWEEP_PATTERN=negative|front SWEEP_HORIZONS=2,3 SWEEP_STEPS=100 cargo test --release --test
/// planner_seed_cases -- --ignored --nocapture sweep_a_scenario_file` prints the figures at
/// every R of the docs' sweep and the range of R over which the pattern holds.
#[test]
#[ignore = "a tool: needs SWEEP_SCENARIO"]
fn sweep_a_scenario_file() {
    use chameleon::planner::Scenario;
    use chameleon::planner::pattern_sweep::{Pattern, holding_range, sweep};
    let Ok(file) = std::env::var("SWEEP_SCENARIO") else {
        return;
    };
    let pattern = match std::env::var("SWEEP_PATTERN").as_deref() {
        Ok("front") => Pattern::FrontAndSide,
        _ => Pattern::NegativeCorrelation,
    };
    let horizons: Vec<usize> = std::env::var("SWEEP_HORIZONS")
        .unwrap_or_else(|_| "3".into())
        .split(',')
        .filter_map(|h| h.trim().parse().ok())
        .collect();
    let steps: usize = std::env::var("SWEEP_STEPS")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(100);
    let rewards: Vec<f64> = (0..=24).map(|k| 10.0 * 2f64.powf(k as f64 / 4.0)).collect();
    let scenario = Scenario::from_file(std::path::Path::new(&file)).unwrap();
    let points = sweep(&scenario, pattern, &rewards, &horizons, steps).unwrap();
    for p in &points {
        println!(
            "  N={} R={:8.2} corr={:>6} above90={:.2} one_front={:.2} side={:.2} handovers={} holds={}",
            p.horizon,
            p.reward,
            p.forward_correlation
                .map_or("-".to_string(), |c| format!("{c:.2}")),
            p.angle_above_90_fraction,
            p.one_on_front_fraction,
            p.side_coverage,
            p.front_handovers,
            p.holds
        );
    }
    for &n in &horizons {
        println!(
            "{file} N={n}: holds for R in {:?}",
            holding_range(&points, n)
        );
    }
}

/// The shipped scenario `file` with its cameras started on `starts` (the shipped files start
/// both on region 1, on the mirror axis).
fn started_apart(file: &str, starts: &[usize]) -> chameleon::planner::Scenario {
    let path = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join(file);
    let mut scenario = chameleon::planner::Scenario::from_file(&path).unwrap();
    assert_eq!(scenario.model.start_positions(), vec![1, 1]);
    for (camera, &start) in scenario.model.cameras.iter_mut().zip(starts) {
        assert!(camera.reachable.contains(&start));
        camera.start = start;
    }
    scenario
}

/// The cause of case 1's narrow R range is the mirror symmetry of its start: with the cameras
/// started on the two shared regions (1 and 6) instead of both on 1, the pattern holds at N = 3
/// for every R of the docs' sweep (10 ... 640); here at two values far apart.
#[test]
fn case_1_started_apart_is_negatively_correlated_for_r_from_10_to_640() {
    use chameleon::planner::pattern_sweep::{Pattern, run_case};
    let scenario = started_apart("config/scan_1d_two_cameras.toml", &[1, 6]);
    for reward in [20.0, 320.0] {
        let mut case = scenario.clone();
        case.model.reward = reward;
        let p = run_case(&case, Pattern::NegativeCorrelation, 3, 100).unwrap();
        assert!(p.holds, "R = {reward}: {p:?}");
        assert!(p.forward_correlation.is_some_and(|c| c < -0.9), "{p:?}");
    }
}

/// Case 4 likewise: started on pan 0 and pan 180 (regions 1 and 7), the pattern holds at N = 3
/// from R = 80 to 640 of the sweep (below, the cameras do not move).
#[test]
fn case_4_started_apart_is_negatively_correlated_for_r_from_80_to_640() {
    use chameleon::planner::pattern_sweep::{Pattern, run_case};
    let scenario = started_apart("config/scan_2d_hemisphere.toml", &[1, 7]);
    for reward in [134.5, 380.5] {
        let mut case = scenario.clone();
        case.model.reward = reward;
        let p = run_case(&case, Pattern::NegativeCorrelation, 3, 200).unwrap();
        assert!(p.holds, "R = {reward}: {p:?}");
        assert!(p.forward_correlation.is_some_and(|c| c < -0.9), "{p:?}");
    }
}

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

/// Case 1 as shipped: the right camera starts forward (region 1), the left backward (region
/// 6), and they sweep their sides in anti-phase from the first step.
#[test]
fn case_1_shipped_starts_apart_and_sweeps_in_anti_phase() {
    let a = args("scan_1d_two_cameras.toml", 100, true, 0);
    let (scenario, trace) = simulate(&a).unwrap();
    assert_eq!(scenario.model.start_positions(), vec![1, 6]);
    let s = summarise(&scenario, &trace);
    let pair = &s.pairs[0];
    // Observed: forward correlation -1.00 over 100 steps, the lines of sight 180 degrees apart
    // on every step.
    let corr = pair.forward_correlation.unwrap();
    assert!(corr < -0.9, "forward correlation {corr}");
    assert!(pair.angle_above_90_fraction > 0.9, "{pair:?}");
    // Each camera scans its whole side, not one region of it (observed: the right camera on
    // 2 to 6, the left on 7 to 10 and 1).
    for c in &s.cameras {
        let seen = c.visit_fraction.iter().filter(|&&f| f > 0.0).count();
        assert!(seen >= 5, "{} saw only {seen} regions", c.name);
    }
}

/// Case 2 as shipped (R = 100, N = 3): the front is always held, by one camera at a time, and
/// the hand-overs are frequent.
#[test]
fn front_weighted_keeps_a_camera_on_the_front_and_the_cameras_take_turns() {
    let s = summary("scan_1d_front_weighted.toml", 100);
    // Observed: front covered 100% of steps, shares 0.54 and 0.55, 36 hand-overs.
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
    // The camera off the front goes deep into its side: observed the right camera on 1 to 5,
    // the left on 10 to 7.
    let by_name = |n: &str| s.cameras.iter().find(|c| c.name == n).unwrap();
    assert!(by_name("right").visit_fraction[5] > 0.0, "{s:?}");
    assert!(by_name("left").visit_fraction[7] > 0.0, "{s:?}");
}

/// Case 3's pattern (Fig. 7.3) in a 100-step `--no-target` run of the shipped file at `reward`.
fn four_cameras_at(reward: f64) {
    let mut a = args("scan_1d_four_cameras.toml", 100, true, 0);
    let mut text = std::fs::read_to_string(&a.scenario).unwrap();
    assert!(text.contains("\nreward = 100.0\n"));
    text = text.replace("\nreward = 100.0\n", &format!("\nreward = {reward:?}\n"));
    let dir = tempfile::tempdir().unwrap();
    a.scenario = dir.path().join("four.toml");
    std::fs::write(&a.scenario, text).unwrap();
    let (scenario, trace) = simulate(&a).unwrap();
    assert_eq!(scenario.model.reward, reward);
    let s = summarise(&scenario, &trace);
    let by_name = |n: &str| s.cameras.iter().find(|c| c.name == n).unwrap();
    let (fl, fr) = (by_name("front-left"), by_name("front-right"));
    let (rl, rr) = (by_name("rear-left"), by_name("rear-right"));
    // Observed (R = 20 ... 640): front-left on 10 for 77 to 90% of the steps, front-right on
    // 2 for 80 to 91%.
    assert!(
        fl.visit_fraction[10] > 0.6,
        "R = {reward}: front-left on 10: {}",
        fl.visit_fraction[10]
    );
    assert!(
        fr.visit_fraction[2] > 0.6,
        "R = {reward}: front-right on 2: {}",
        fr.visit_fraction[2]
    );
    // Now and then the front cameras visit the rest of the path (1, 11, 12): observed 25 to
    // 31%.
    let rest_of_path: f64 = [1, 11, 12]
        .iter()
        .map(|&r| fl.visit_fraction[r] + fr.visit_fraction[r])
        .sum();
    assert!(
        rest_of_path > 0.05,
        "R = {reward}: rest of the path {rest_of_path}"
    );
    // The rear cameras look at every region from 3 to 9, and only there.
    for r in 3..=9 {
        assert!(
            rl.visit_fraction[r] + rr.visit_fraction[r] > 0.0,
            "R = {reward}: region {r} never seen"
        );
    }
    let rear_elsewhere: f64 = (0..=12)
        .filter(|r| !(3..=9).contains(r))
        .map(|r| rl.visit_fraction[r] + rr.visit_fraction[r])
        .sum();
    assert_eq!(rear_elsewhere, 0.0, "R = {reward}");
}

/// Case 3 as shipped (R = 100) and at two R inside the range in the file's comments
/// (20 ... 640 at N = 3).
#[test]
fn four_cameras_front_ones_guard_the_entries_rear_ones_cover_three_to_nine() {
    for reward in [100.0, 40.0, 320.0] {
        four_cameras_at(reward);
    }
}

#[test]
fn two_d_lines_of_sight_more_than_90_degrees_apart_most_of_the_time() {
    // Observed (R = 200, started on pan 0 and pan 180): 63.5% of 200 steps above 90 degrees,
    // mean angle 106 degrees, forward correlation -1.00, 26 regions seen by each camera.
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
/// the figures, for each case as shipped and, for cases 1 and 4, from the start on the
/// scenario's mirror axis (both cameras on region 1, `..._forward.svg`).
/// `cargo test --test tests planner_seed_cases::sweep_r_and_the_horizon -- --ignored --nocapture`
#[test]
#[ignore = "about a minute; redraws the docs' plots"]
fn sweep_r_and_the_horizon_and_draw_the_docs_plots() {
    use chameleon::planner::pattern_sweep::{Pattern, draw, holding_range, sweep};
    let root = PathBuf::from(env!("CARGO_MANIFEST_DIR"));
    let rewards: Vec<f64> = (0..=24).map(|k| 10.0 * 2f64.powf(k as f64 / 4.0)).collect();
    let forward = |file: &str, shipped: &[usize]| started_on(file, shipped, &[1, 1]);
    let cases = [
        (
            shipped("scan_1d_two_cameras.toml"),
            Pattern::NegativeCorrelation,
            "case1",
            vec![1, 2, 3, 4],
            100,
        ),
        (
            forward("scan_1d_two_cameras.toml", &[1, 6]),
            Pattern::NegativeCorrelation,
            "case1_forward",
            vec![1, 2, 3, 4],
            100,
        ),
        (
            shipped("scan_1d_front_weighted.toml"),
            Pattern::FrontAndSide,
            "case2",
            vec![1, 2, 3, 4, 5],
            100,
        ),
        (
            shipped("scan_2d_hemisphere.toml"),
            Pattern::NegativeCorrelation,
            "case4",
            vec![1, 2, 3],
            200,
        ),
        (
            forward("scan_2d_hemisphere.toml", &[1, 7]),
            Pattern::NegativeCorrelation,
            "case4_forward",
            vec![1, 2, 3],
            200,
        ),
    ];
    for (scenario, pattern, label, horizons, steps) in cases {
        let points = sweep(&scenario, pattern, &rewards, &horizons, steps).unwrap();
        println!("{label} ({}):", scenario.name);
        print_points(&points);
        for &n in &horizons {
            println!("  N={n}: holds for R in {:?}", holding_range(&points, n));
        }
        let start = if label.ends_with("_forward") {
            ", both cameras started on region 1"
        } else {
            ""
        };
        let title = format!("{}{start} against R", scenario.name);
        draw(
            &title,
            pattern,
            &points,
            &root.join("docs").join(format!("planner_sweep_{label}.svg")),
        )
        .unwrap();
    }
}

/// A sweep of any scenario file, for trying parameters: `SWEEP_SCENARIO=path
/// SWEEP_PATTERN=negative|front SWEEP_HORIZONS=2,3 SWEEP_STEPS=100 cargo test --test tests
/// planner_seed_cases::sweep_a_scenario_file -- --ignored --nocapture` prints the figures at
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
    print_points(&points);
    for &n in &horizons {
        println!(
            "{file} N={n}: holds for R in {:?}",
            holding_range(&points, n)
        );
    }
}

/// The shipped scenario `file` with its cameras started on `starts` instead of `shipped`.
/// One line per point of a sweep: the pattern figures and whether it holds.
fn print_points(points: &[chameleon::planner::pattern_sweep::SweepPoint]) {
    for p in points {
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
}

fn started_on(file: &str, shipped: &[usize], starts: &[usize]) -> chameleon::planner::Scenario {
    let path = PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("config")
        .join(file);
    let mut scenario = chameleon::planner::Scenario::from_file(&path).unwrap();
    assert_eq!(scenario.model.start_positions(), shipped);
    for (camera, &start) in scenario.model.cameras.iter_mut().zip(starts) {
        assert!(camera.reachable.contains(&start));
        camera.start = start;
    }
    scenario
}

/// `scenario` at reward `reward` and horizon `horizon`, the pattern's figures over `steps`.
fn at(
    scenario: &chameleon::planner::Scenario,
    pattern: chameleon::planner::pattern_sweep::Pattern,
    reward: f64,
    horizon: usize,
    steps: usize,
) -> chameleon::planner::pattern_sweep::SweepPoint {
    let mut case = scenario.clone();
    case.model.reward = reward;
    chameleon::planner::pattern_sweep::run_case(&case, pattern, horizon, steps).unwrap()
}

fn shipped(file: &str) -> chameleon::planner::Scenario {
    let path = PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("config")
        .join(file);
    chameleon::planner::Scenario::from_file(&path).unwrap()
}

/// Case 1 as shipped (started on regions 1 and 6) holds its pattern at N = 3 for every R of the
/// docs' sweep (10 ... 640, the range in the scenario's comments); here at two values far
/// apart inside it.
#[test]
fn case_1_is_negatively_correlated_for_r_from_10_to_640() {
    use chameleon::planner::pattern_sweep::Pattern;
    let scenario = shipped("scan_1d_two_cameras.toml");
    for reward in [20.0, 320.0] {
        let p = at(&scenario, Pattern::NegativeCorrelation, reward, 3, 100);
        assert!(p.holds, "R = {reward}: {p:?}");
        assert!(p.forward_correlation.is_some_and(|c| c < -0.9), "{p:?}");
    }
}

/// Case 1 from the seed's start (Fig. 7.2: both cameras forward, on region 1, on the scenario's
/// mirror axis): the negative correlation develops, and quickly, only inside R = 80 ... 113 at
/// N = 3; just outside, the cameras sweep as mirror images, in step.
#[test]
fn case_1_from_the_seeds_forward_start_holds_only_for_r_from_80_to_113() {
    use chameleon::planner::pattern_sweep::Pattern;
    let scenario = started_on("scan_1d_two_cameras.toml", &[1, 6], &[1, 1]);
    for reward in [80.0, 95.0] {
        let p = at(&scenario, Pattern::NegativeCorrelation, reward, 3, 100);
        assert!(p.holds, "R = {reward}: {p:?}");
    }
    // "Quickly": at R = 100, already over the first 40 steps (the first ten are a mirror-image
    // sweep). Observed -0.515.
    let early = at(&scenario, Pattern::NegativeCorrelation, 100.0, 3, 40);
    let early_corr = early.forward_correlation.unwrap();
    assert!(early_corr < -0.3, "first 40 steps: {early_corr}");
    // Outside: the mirror-image sweep (observed +0.96).
    let p = at(&scenario, Pattern::NegativeCorrelation, 160.0, 3, 100);
    assert!(!p.holds, "{p:?}");
    assert!(p.forward_correlation.is_some_and(|c| c > 0.9), "{p:?}");
}

/// Case 2 as shipped (front weight 2) holds its pattern at N = 3 for R = 20 ... 452 of the
/// docs' sweep; here at two values inside it.
#[test]
fn case_2_keeps_the_front_while_the_other_camera_scans_for_r_from_20_to_452() {
    use chameleon::planner::pattern_sweep::Pattern;
    let scenario = shipped("scan_1d_front_weighted.toml");
    assert_eq!(scenario.model.start_positions(), vec![1, 1]);
    for reward in [40.0, 226.0] {
        let p = at(&scenario, Pattern::FrontAndSide, reward, 3, 100);
        assert!(p.holds, "R = {reward}: {p:?}");
        // Observed 0.88 and 0.92 of the steps with exactly one camera on the front.
        assert!(p.one_on_front_fraction > 0.75, "{p:?}");
    }
}

/// Case 4 as shipped (started on pan 0 and pan 180, regions 1 and 7) holds its pattern at N = 3
/// for R = 80 ... 640 of the docs' sweep (below, the cameras do not move); here at two values
/// inside it.
#[test]
fn case_4_is_negatively_correlated_for_r_from_80_to_640() {
    use chameleon::planner::pattern_sweep::Pattern;
    let scenario = shipped("scan_2d_hemisphere.toml");
    assert_eq!(scenario.model.start_positions(), vec![1, 7]);
    for reward in [134.5, 380.5] {
        let p = at(&scenario, Pattern::NegativeCorrelation, reward, 3, 200);
        assert!(p.holds, "R = {reward}: {p:?}");
        assert!(p.forward_correlation.is_some_and(|c| c < -0.9), "{p:?}");
    }
}

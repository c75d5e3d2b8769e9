//! Search quality: the planner finds the target sooner than the sweep and the random scanner
//! over the same 1,000 seeded target paths (the full table is `benches/planner_quality.rs`).

use chameleon::planner::Scenario;
use chameleon::planner::quality::{ScannerKind, compare};
use std::path::PathBuf;

#[test]
fn planner_beats_sweep_and_random_on_the_two_camera_circle_with_r_1000() {
    let path =
        PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("config/scan_1d_two_cameras_search.toml");
    let scenario = Scenario::from_file(&path).unwrap();
    let rows = compare(
        &scenario,
        &[
            ScannerKind::Planner { horizon: 3 },
            ScannerKind::Sweep,
            ScannerKind::Random,
        ],
        1000,
        1,
        100,
    )
    .unwrap();
    let (planner, sweep, random) = (&rows[0], &rows[1], &rows[2]);
    assert!(planner.mean_steps < sweep.mean_steps, "{rows:?}");
    assert!(planner.mean_steps < random.mean_steps, "{rows:?}");
    assert!(planner.found_fraction >= sweep.found_fraction, "{rows:?}");
}

#[test]
fn quality_runs_are_reproducible() {
    let path =
        PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("config/scan_1d_two_cameras_search.toml");
    let scenario = Scenario::from_file(&path).unwrap();
    let kinds = [ScannerKind::Planner { horizon: 1 }, ScannerKind::Random];
    let a = compare(&scenario, &kinds, 20, 5, 50).unwrap();
    let b = compare(&scenario, &kinds, 20, 5, 50).unwrap();
    assert_eq!(a, b);
}

//! Search quality (issue 4): over 1,000 seeded runs with a target drawn from A, the mean number
//! of steps to detection for the planner at horizon 1, 2 and 3, a sweep and a random scanner.
//! Runs not found within 100 steps count as 100. Prints a Markdown table.
//!
//! `cargo bench --bench planner_quality` (RUNS=200 for a quicker table, FILES=... for other
//! scenarios)

use chameleon::planner::Scenario;
use chameleon::planner::quality::{ScannerKind, compare};
use std::path::PathBuf;

fn main() -> anyhow::Result<()> {
    let runs: usize = std::env::var("RUNS")
        .ok()
        .and_then(|r| r.parse().ok())
        .unwrap_or(1000);
    let scanners = [
        ScannerKind::Planner { horizon: 1 },
        ScannerKind::Planner { horizon: 2 },
        ScannerKind::Planner { horizon: 3 },
        ScannerKind::Sweep,
        ScannerKind::Random,
    ];
    // FILES=a.toml,b.toml to compare other scenarios (relative to config/, or absolute).
    let files = std::env::var("FILES").unwrap_or_else(|_| {
        "scan_1d_two_cameras.toml,scan_1d_two_cameras_search.toml,scan_1d_four_cameras.toml"
            .to_owned()
    });
    for file in files.split(',') {
        let path = PathBuf::from(env!("CARGO_MANIFEST_DIR"))
            .join("config")
            .join(file);
        let scenario = Scenario::from_file(&path)?;
        let rows = compare(&scenario, &scanners, runs, 1, 100)?;
        println!("\n{} ({runs} runs, cap 100 steps)\n", scenario.name);
        println!("| scanner | mean steps to detection | standard error | found within 100 |");
        println!("| --- | --- | --- | --- |");
        for r in rows {
            let name = match r.scanner {
                ScannerKind::Planner { horizon } => format!("planner, horizon {horizon}"),
                ScannerKind::Sweep => "sweep".to_owned(),
                ScannerKind::Random => "random".to_owned(),
            };
            println!(
                "| {name} | {:.2} | {:.2} | {:.1}% |",
                r.mean_steps,
                r.std_error,
                100.0 * r.found_fraction
            );
        }
    }
    Ok(())
}

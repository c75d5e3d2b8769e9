//! Search quality: mean number of steps to detection over seeded runs with a target drawn from
//! A, for the planner at several horizons and for the sweep and random baselines. Run r uses
//! seed `seed + r` for the target (the same target paths for every scanner).

use super::SearchSettings;
use super::baselines::{RandomScanner, SweepScanner};
use super::scenario::Scenario;
use super::simulate::{RunOptions, Scanner, SimError, planner_scanner, run};
use serde::Serialize;

/// Which scanner a row is about.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
pub enum ScannerKind {
    Planner { horizon: usize },
    Sweep,
    Random,
}

#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct QualityRow {
    pub scanner: ScannerKind,
    /// Mean steps to detection, runs not found by `max_steps` counted as `max_steps`.
    pub mean_steps: f64,
    /// Standard error of that mean (over runs).
    pub std_error: f64,
    /// Fraction of runs found within `max_steps`.
    pub found_fraction: f64,
}

/// One row per scanner.
pub fn compare(
    scenario: &Scenario,
    scanners: &[ScannerKind],
    runs: usize,
    seed: u64,
    max_steps: usize,
) -> Result<Vec<QualityRow>, SimError> {
    let mut rows = Vec::new();
    for &kind in scanners {
        let mut per_run = Vec::with_capacity(runs);
        let mut found = 0usize;
        for r in 0..runs {
            let run_seed = seed.wrapping_add(r as u64);
            let mut scanner: Box<dyn Scanner> = match kind {
                ScannerKind::Planner { horizon } => Box::new(
                    planner_scanner(scenario, Some(horizon), SearchSettings::serial())
                        .map_err(SimError::Model)?,
                ),
                ScannerKind::Sweep => Box::new(SweepScanner::new(&scenario.model)),
                ScannerKind::Random => Box::new(RandomScanner::new(
                    &scenario.model,
                    run_seed ^ 0xD1B5_4A32_D192_ED03,
                )),
            };
            let trace = run(
                scenario,
                scanner.as_mut(),
                &RunOptions {
                    steps: max_steps,
                    seed: run_seed,
                    with_target: true,
                },
            )?;
            match trace.found {
                Some((step, _)) => {
                    per_run.push(step as f64);
                    found += 1;
                }
                None => per_run.push(max_steps as f64),
            }
        }
        let n = per_run.len().max(1) as f64;
        let mean = per_run.iter().sum::<f64>() / n;
        let var = per_run.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / (n - 1.0).max(1.0);
        rows.push(QualityRow {
            scanner: kind,
            mean_steps: mean,
            std_error: (var / n).sqrt(),
            found_fraction: found as f64 / runs.max(1) as f64,
        });
    }
    Ok(rows)
}

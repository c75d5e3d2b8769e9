//! The seed's patterns (section 7.2) against R and the horizon N: runs a scenario with
//! `--no-target` (the run is a pure function of the scenario) for each (R, N), reads the
//! pattern figures of [`super::summary`], and says whether the case's pattern holds.
//! `docs/planner.md` shows the plots ([`draw`]) and what they mean.
//!
//! The patterns, as the seed describes them and as numbers:
//! - [`Pattern::NegativeCorrelation`] (case 1, Fig. 7.2a; case 4, Fig. 7.4): when one camera
//!   looks forward the other looks back: forward correlation below -0.3 and the lines of
//!   sight more than 90 degrees apart on more than 60% of the steps.
//! - [`Pattern::FrontAndSide`] (case 2, Fig. 7.2b): one camera keeps the front while the other
//!   scans its side, then they swap: on at least 60% of the steps exactly one camera is on the
//!   front and the other off it; the one off the front visits at least half of the side
//!   regions it reaches (not only the one next to the front); and the front changes hands at
//!   least twice.

use super::scenario::Scenario;
use super::simulate::{RunOptions, planner_scanner, run};
use super::summary::{Summary, summarise};
use super::{SearchSettings, model::ScanModel};
use plotters::prelude::*;
use serde::Serialize;
use std::path::Path;

/// The pattern a seed case shows.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
pub enum Pattern {
    NegativeCorrelation,
    FrontAndSide,
}

/// The figures of one run of a sweep.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct SweepPoint {
    pub reward: f64,
    pub horizon: usize,
    /// Forward correlation of the first two cameras (None: one never moved).
    pub forward_correlation: Option<f64>,
    pub angle_above_90_fraction: f64,
    /// Steps with exactly one camera on the front (scenarios with `front`).
    pub one_on_front_fraction: f64,
    /// The smallest share, over the cameras, of their off-front regions they visit.
    pub side_coverage: f64,
    pub front_handovers: usize,
    pub holds: bool,
}

/// Whether `pattern` holds in a run (see the module's text for the thresholds).
pub(crate) fn holds(pattern: Pattern, figures: &SweepPoint) -> bool {
    match pattern {
        Pattern::NegativeCorrelation => {
            figures.forward_correlation.is_some_and(|c| c < -0.3)
                && figures.angle_above_90_fraction > 0.6
        }
        Pattern::FrontAndSide => {
            figures.one_on_front_fraction >= 0.6
                && figures.side_coverage >= 0.5
                && figures.front_handovers >= 2
        }
    }
}

/// The figures of `summary` for `pattern`.
pub(crate) fn figures(
    pattern: Pattern,
    scenario: &Scenario,
    summary: &Summary,
    actions: &[Vec<usize>],
) -> SweepPoint {
    let model = &scenario.model;
    let pair = summary.pairs.first();
    let front = &scenario.front;
    let steps = actions.len().max(1) as f64;
    let one_on_front = actions
        .iter()
        .filter(|a| a.iter().filter(|r| front.contains(r)).count() == 1)
        .count() as f64
        / steps;
    let side_coverage = if front.is_empty() {
        0.0
    } else {
        side_coverage(model, front, summary)
    };
    let mut point = SweepPoint {
        reward: model.reward,
        horizon: model.horizon,
        forward_correlation: pair.and_then(|p| p.forward_correlation),
        angle_above_90_fraction: pair.map_or(0.0, |p| p.angle_above_90_fraction),
        one_on_front_fraction: one_on_front,
        side_coverage,
        front_handovers: summary.front_handovers.unwrap_or(0),
        holds: false,
    };
    point.holds = holds(pattern, &point);
    point
}

fn side_coverage(model: &ScanModel, front: &[usize], summary: &Summary) -> f64 {
    model
        .cameras
        .iter()
        .zip(&summary.cameras)
        .map(|(cam, figures)| {
            let side: Vec<usize> = cam
                .reachable
                .iter()
                .copied()
                .filter(|r| !front.contains(r))
                .collect();
            let seen = side
                .iter()
                .filter(|&&r| figures.visit_fraction[r] > 0.0)
                .count();
            seen as f64 / side.len().max(1) as f64
        })
        .fold(1.0, f64::min)
}

/// Runs `scenario` for `steps` steps without a target at every (R, N) and returns the figures.
pub fn sweep(
    scenario: &Scenario,
    pattern: Pattern,
    rewards: &[f64],
    horizons: &[usize],
    steps: usize,
) -> anyhow::Result<Vec<SweepPoint>> {
    let mut points = Vec::new();
    for &horizon in horizons {
        for &reward in rewards {
            let mut case = scenario.clone();
            case.model.reward = reward;
            let point = run_case(&case, pattern, horizon, steps)?;
            points.push(point);
        }
    }
    Ok(points)
}

/// One run of `scenario` at horizon `horizon`.
pub fn run_case(
    scenario: &Scenario,
    pattern: Pattern,
    horizon: usize,
    steps: usize,
) -> anyhow::Result<SweepPoint> {
    let mut case = scenario.clone();
    case.model = case.model.with_horizon(horizon)?;
    let mut scanner = planner_scanner(&case, Some(horizon), SearchSettings::default())?;
    let trace = run(
        &case,
        &mut scanner,
        &RunOptions {
            steps,
            seed: 0,
            with_target: false,
        },
    )?;
    let summary = summarise(&case, &trace);
    let actions: Vec<Vec<usize>> = trace.steps.iter().map(|s| s.action.clone()).collect();
    Ok(figures(pattern, &case, &summary, &actions))
}

/// The range of R (lowest, highest) of the sweep's values at `horizon` over which the pattern
/// holds without a gap, around the longest such run.
pub fn holding_range(points: &[SweepPoint], horizon: usize) -> Option<(f64, f64)> {
    let at: Vec<&SweepPoint> = points.iter().filter(|p| p.horizon == horizon).collect();
    let mut best: Option<(usize, usize)> = None;
    let mut start = None;
    for (k, p) in at.iter().enumerate() {
        match (p.holds, start) {
            (true, None) => start = Some(k),
            (false, Some(s)) => {
                if best.is_none_or(|(a, b)| k - s > b - a + 1) {
                    best = Some((s, k - 1));
                }
                start = None;
            }
            _ => {}
        }
    }
    if let Some(s) = start {
        if best.is_none_or(|(a, b)| at.len() - s > b - a + 1) {
            best = Some((s, at.len() - 1));
        }
    }
    best.map(|(a, b)| (at[a].reward, at[b].reward))
}

/// Plots the sweep: the pattern's figures against R (log scale), one line per horizon, and
/// the band where the pattern holds marked along the bottom of the figure.
pub fn draw(
    title: &str,
    pattern: Pattern,
    points: &[SweepPoint],
    path: &Path,
) -> anyhow::Result<()> {
    let root = SVGBackend::new(path, (900, 420)).into_drawing_area();
    root.fill(&WHITE)?;
    let (lo, hi) = points.iter().fold((f64::INFINITY, 0.0f64), |(a, b), p| {
        (a.min(p.reward), b.max(p.reward))
    });
    let mut chart = ChartBuilder::on(&root)
        .caption(title, ("sans-serif", 16))
        .margin(10)
        .x_label_area_size(35)
        .y_label_area_size(45)
        .build_cartesian_2d((lo..hi).log_scale(), -1.0..1.05)?;
    chart
        .configure_mesh()
        .x_desc("R (log scale)")
        .y_desc("figure")
        .draw()?;
    let mut horizons: Vec<usize> = points.iter().map(|p| p.horizon).collect();
    horizons.sort_unstable();
    horizons.dedup();
    let colours = [RED, BLUE, GREEN, MAGENTA, BLACK];
    for (k, &n) in horizons.iter().enumerate() {
        let colour = colours[k % colours.len()];
        let at: Vec<&SweepPoint> = points.iter().filter(|p| p.horizon == n).collect();
        let series: Vec<(&str, Vec<(f64, f64)>)> = match pattern {
            Pattern::NegativeCorrelation => vec![
                (
                    "forward correlation",
                    at.iter()
                        .map(|p| (p.reward, p.forward_correlation.unwrap_or(0.0)))
                        .collect(),
                ),
                (
                    "share > 90 deg apart",
                    at.iter()
                        .map(|p| (p.reward, p.angle_above_90_fraction))
                        .collect(),
                ),
            ],
            Pattern::FrontAndSide => vec![
                (
                    "share one on front",
                    at.iter()
                        .map(|p| (p.reward, p.one_on_front_fraction))
                        .collect(),
                ),
                (
                    "side coverage",
                    at.iter().map(|p| (p.reward, p.side_coverage)).collect(),
                ),
            ],
        };
        for (s, (name, pts)) in series.into_iter().enumerate() {
            let style = if s == 0 {
                ShapeStyle::from(&colour).stroke_width(2)
            } else {
                ShapeStyle::from(&colour).stroke_width(1)
            };
            chart
                .draw_series(LineSeries::new(pts, style))?
                .label(format!("N = {n}: {name}"))
                .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], style));
        }
        // The pattern holds: a bar at the bottom, one row per horizon.
        let row = -0.97 + 0.04 * k as f64;
        chart.draw_series(
            at.iter()
                .filter(|p| p.holds)
                .map(|p| Circle::new((p.reward, row), 3, ShapeStyle::from(&colour).filled())),
        )?;
    }
    chart
        .configure_series_labels()
        .position(SeriesLabelPosition::UpperRight)
        .border_style(BLACK)
        .background_style(WHITE.mix(0.8))
        .draw()?;
    root.present()?;
    Ok(())
}

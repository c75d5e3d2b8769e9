//! SVG plot of camera angle against time, as Fig. 7.2 to 7.4: pan of every camera (degrees,
//! positive to the right), and on a grid also the tilt and the angle between the first two
//! cameras' lines of sight. Where the seed stacks one panel per camera (Fig. 7.3's four
//! cameras, Fig. 7.4(b)'s tilt) so does this; a pan that wraps at +-180 degrees is drawn
//! as a break, not as a line across the panel. Legends stand right of the panels.

use super::regions::Regions;
use super::scenario::Scenario;
use super::simulate::Trace;
use super::summary::directions;
use crate::recorder::plot::{LEGEND_WIDTH, LegendEntry, broken_at_jumps, draw_legend};
use plotters::prelude::*;
use std::path::Path;
use thiserror::Error;

#[derive(Debug, Error)]
#[error("cannot draw plot {path}: {message}")]
pub(crate) struct PlotError {
    pub(crate) path: String,
    pub(crate) message: String,
}

const COLOURS: [RGBColor; 4] = [RED, BLUE, GREEN, MAGENTA];

/// Draws the trace to `path`.
pub(crate) fn draw(scenario: &Scenario, trace: &Trace, path: &Path) -> Result<(), PlotError> {
    let err = |e: &dyn std::fmt::Display| PlotError {
        path: path.display().to_string(),
        message: e.to_string(),
    };
    let grid = matches!(scenario.model.regions, Regions::Grid { .. });
    let steps = trace.steps.len().max(1) as f64;
    let cams = scenario.model.cameras.len();
    let dirs: Vec<_> = (0..cams).map(|l| directions(scenario, trace, l)).collect();
    // As in Fig. 7.2: a camera on the left side draws the backward direction as -180, not 180.
    let left_side: Vec<bool> = scenario
        .model
        .cameras
        .iter()
        .map(|c| {
            c.reachable
                .iter()
                .filter_map(|&r| scenario.model.regions.centre(r))
                .map(|d| d.pan_deg.to_radians().sin())
                .sum::<f64>()
                < 0.0
        })
        .collect();
    let shown_pan = |l: usize, pan: f64| {
        if left_side[l] && pan >= 180.0 - 1e-9 {
            pan - 360.0
        } else {
            pan
        }
    };
    type Series = Vec<(usize, Vec<(f64, f64)>)>;
    let pan_of = |l: usize| -> Vec<(f64, f64)> {
        dirs[l]
            .iter()
            .enumerate()
            .map(|(k, d)| (k as f64 + 1.0, shown_pan(l, d.pan_deg)))
            .collect()
    };
    let tilt_of = |l: usize| -> Vec<(f64, f64)> {
        dirs[l]
            .iter()
            .enumerate()
            .map(|(k, d)| (k as f64 + 1.0, d.tilt_deg))
            .collect()
    };
    let name = |l: usize| scenario.model.cameras[l].name.clone();
    let mut charts: Vec<(String, (f64, f64), Series)> = Vec::new();
    // Fig. 7.2 draws two cameras on one axis; Fig. 7.3 stacks four, one per camera.
    if cams <= 2 {
        charts.push((
            "pan (degrees)".into(),
            (-200.0, 200.0),
            (0..cams).map(|l| (l, pan_of(l))).collect(),
        ));
    } else {
        for l in 0..cams {
            charts.push((
                format!("{}: pan (degrees)", name(l)),
                (-200.0, 200.0),
                vec![(l, pan_of(l))],
            ));
        }
    }
    if grid {
        // Fig. 7.4(b): one tilt panel per camera.
        for l in 0..cams {
            charts.push((
                format!("{}: tilt (degrees)", name(l)),
                (0.0, 90.0),
                vec![(l, tilt_of(l))],
            ));
        }
        let between = if cams >= 2 {
            dirs[0]
                .iter()
                .zip(&dirs[1])
                .enumerate()
                .map(|(k, (a, b))| (k as f64 + 1.0, a.angle_to(b)))
                .collect()
        } else {
            Vec::new()
        };
        charts.push((
            format!(
                "angle between {} and {} (degrees)",
                name(0),
                name(1.min(cams - 1))
            ),
            (0.0, 180.0),
            vec![(usize::MAX, between)],
        ));
    }
    let panels = charts.len();
    let root = SVGBackend::new(path, (900 + LEGEND_WIDTH, 260 * panels as u32)).into_drawing_area();
    root.fill(&WHITE).map_err(|e| err(&e))?;
    let (plots, legend) = root.split_horizontally(900);
    let areas = plots.split_evenly((panels, 1));
    for (area, (label, (lo, hi), series)) in areas.iter().zip(charts) {
        let mut chart = ChartBuilder::on(area)
            .caption(label, ("sans-serif", 16))
            .margin(10)
            .x_label_area_size(30)
            .y_label_area_size(40)
            .build_cartesian_2d(0.0..steps + 1.0, lo..hi)
            .map_err(|e| err(&e))?;
        chart
            .configure_mesh()
            .x_desc("step")
            .draw()
            .map_err(|e| err(&e))?;
        for (l, pts) in series {
            let colour = if l == usize::MAX {
                BLACK
            } else {
                COLOURS[l % COLOURS.len()]
            };
            for run in broken_at_jumps(&pts, WRAP_JUMP_DEG) {
                chart
                    .draw_series(LineSeries::new(run, colour))
                    .map_err(|e| err(&e))?;
            }
        }
    }
    let mut entries: Vec<LegendEntry> = (0..cams)
        .map(|l| LegendEntry::Line(name(l), COLOURS[l % COLOURS.len()], 2))
        .collect();
    if grid && cams >= 2 {
        entries.push(LegendEntry::Line("angle between".into(), BLACK, 2));
    }
    draw_legend(&legend, "cameras", &entries).map_err(|e| err(&e))?;
    root.present().map_err(|e| err(&e))?;
    Ok(())
}

/// A pan step larger than this is a wrap through +-180 degrees: steps of the planner move
/// a camera by at most the width of its range, under 360 degrees.
const WRAP_JUMP_DEG: f64 = 180.0;

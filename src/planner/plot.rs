//! SVG plot of camera angle against time, as Fig. 7.2 to 7.4: pan of every camera (degrees,
//! positive to the right), and on a grid also the tilt and the angle between the first two
//! cameras' lines of sight.

use super::regions::Regions;
use super::scenario::Scenario;
use super::simulate::Trace;
use super::summary::directions;
use plotters::prelude::*;
use std::path::Path;
use thiserror::Error;

#[derive(Debug, Error)]
#[error("cannot draw plot {path}: {message}")]
pub struct PlotError {
    pub path: String,
    pub message: String,
}

const COLOURS: [RGBColor; 4] = [RED, BLUE, GREEN, MAGENTA];

/// Draws the trace to `path`.
pub fn draw(scenario: &Scenario, trace: &Trace, path: &Path) -> Result<(), PlotError> {
    let err = |e: &dyn std::fmt::Display| PlotError {
        path: path.display().to_string(),
        message: e.to_string(),
    };
    let grid = matches!(scenario.model.regions, Regions::Grid { .. });
    let panels = if grid { 3 } else { 1 };
    let root = SVGBackend::new(path, (900, 300 * panels as u32)).into_drawing_area();
    root.fill(&WHITE).map_err(|e| err(&e))?;
    let areas = root.split_evenly((panels, 1));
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
    type Series = Vec<(String, Vec<(f64, f64)>)>;
    let mut charts: Vec<(&str, (f64, f64), Series)> = Vec::new();
    charts.push((
        "pan (degrees)",
        (-200.0, 200.0),
        (0..cams)
            .map(|l| {
                let pts = dirs[l]
                    .iter()
                    .enumerate()
                    .map(|(k, d)| (k as f64 + 1.0, shown_pan(l, d.pan_deg)))
                    .collect();
                (scenario.model.cameras[l].name.clone(), pts)
            })
            .collect(),
    ));
    if grid {
        charts.push((
            "tilt (degrees)",
            (0.0, 90.0),
            (0..cams)
                .map(|l| {
                    let pts = dirs[l]
                        .iter()
                        .enumerate()
                        .map(|(k, d)| (k as f64 + 1.0, d.tilt_deg))
                        .collect();
                    (scenario.model.cameras[l].name.clone(), pts)
                })
                .collect(),
        ));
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
            "angle between cameras (degrees)",
            (0.0, 180.0),
            vec![("angle".to_owned(), between)],
        ));
    }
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
        for (k, (name, pts)) in series.into_iter().enumerate() {
            let colour = COLOURS[k % COLOURS.len()];
            chart
                .draw_series(LineSeries::new(pts, colour))
                .map_err(|e| err(&e))?
                .label(name)
                .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], colour));
        }
        chart
            .configure_series_labels()
            .border_style(BLACK)
            .draw()
            .map_err(|e| err(&e))?;
    }
    root.present().map_err(|e| err(&e))?;
    Ok(())
}

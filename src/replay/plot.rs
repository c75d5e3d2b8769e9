//! Target and camera angle against time with the saccades marked, as Fig. 7.5
//! (sinusoids) and 7.6 (constant accelerations) of the thesis: the pan on top,
//! the error below with the tracking window.

use std::path::Path;

use plotters::prelude::*;

use super::metrics::CycleSample;

#[derive(Debug, thiserror::Error)]
#[error("cannot draw plot {path}: {message}")]
pub struct PlotError {
    pub path: String,
    pub message: String,
}

/// Draws one side's samples to an SVG file.
pub fn draw_tracking(
    samples: &[CycleSample],
    title: &str,
    window_deg: f64,
    path: &Path,
) -> Result<(), PlotError> {
    let err = |e: &dyn std::fmt::Display| PlotError {
        path: path.display().to_string(),
        message: e.to_string(),
    };
    let (t0, t1) = match (samples.first(), samples.last()) {
        (Some(a), Some(b)) if b.t_s > a.t_s => (a.t_s, b.t_s),
        _ => return Err(err(&"fewer than two cycles to draw")),
    };
    let target: Vec<(f64, f64)> = samples
        .iter()
        .filter_map(|s| s.target_deg.map(|t| (s.t_s, t[0])))
        .collect();
    let camera: Vec<(f64, f64)> = samples.iter().map(|s| (s.t_s, s.camera_deg[0])).collect();
    let error: Vec<(f64, f64)> = samples
        .iter()
        .filter_map(|s| s.error_deg().map(|e| (s.t_s, e[0])))
        .collect();
    let (lo, hi) = target
        .iter()
        .chain(&camera)
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), &(_, y)| {
            (lo.min(y), hi.max(y))
        });
    let margin = ((hi - lo) * 0.1).max(1.0);
    let err_max = error
        .iter()
        .fold(window_deg * 2.0, |m, &(_, e)| m.max(e.abs()))
        .min(45.0);

    let root = SVGBackend::new(path, (1000, 640)).into_drawing_area();
    root.fill(&WHITE).map_err(|e| err(&e))?;
    let (top, bottom) = root.split_vertically(400);
    let saccades = intervals(samples, "saccade");

    let mut chart = ChartBuilder::on(&top)
        .caption(title, ("sans-serif", 20))
        .margin(10)
        .x_label_area_size(30)
        .y_label_area_size(60)
        .build_cartesian_2d(t0..t1, (lo - margin)..(hi + margin))
        .map_err(|e| err(&e))?;
    chart
        .configure_mesh()
        .x_desc("time (s)")
        .y_desc("pan (deg)")
        .draw()
        .map_err(|e| err(&e))?;
    for &(a, b) in &saccades {
        chart
            .draw_series(std::iter::once(Rectangle::new(
                [(a, lo - margin), (b, hi + margin)],
                RGBColor(255, 200, 120).mix(0.5).filled(),
            )))
            .map_err(|e| err(&e))?;
    }
    chart
        .draw_series(LineSeries::new(target, &BLUE))
        .map_err(|e| err(&e))?
        .label("target")
        .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], BLUE));
    chart
        .draw_series(LineSeries::new(camera, &RED))
        .map_err(|e| err(&e))?
        .label("camera")
        .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], RED));
    chart
        .configure_series_labels()
        .border_style(BLACK)
        .background_style(WHITE.mix(0.8))
        .draw()
        .map_err(|e| err(&e))?;

    let mut lower = ChartBuilder::on(&bottom)
        .margin(10)
        .x_label_area_size(30)
        .y_label_area_size(60)
        .build_cartesian_2d(t0..t1, -err_max..err_max)
        .map_err(|e| err(&e))?;
    lower
        .configure_mesh()
        .x_desc("time (s); saccades shaded")
        .y_desc("pan error (deg)")
        .draw()
        .map_err(|e| err(&e))?;
    for &(a, b) in &saccades {
        lower
            .draw_series(std::iter::once(Rectangle::new(
                [(a, -err_max), (b, err_max)],
                RGBColor(255, 200, 120).mix(0.5).filled(),
            )))
            .map_err(|e| err(&e))?;
    }
    for edge in [-window_deg, window_deg] {
        lower
            .draw_series(LineSeries::new(
                vec![(t0, edge), (t1, edge)],
                BLACK.mix(0.4),
            ))
            .map_err(|e| err(&e))?;
    }
    lower
        .draw_series(LineSeries::new(error, &BLUE))
        .map_err(|e| err(&e))?;
    root.present().map_err(|e| err(&e))?;
    Ok(())
}

/// The time intervals spent in `mode`.
fn intervals(samples: &[CycleSample], mode: &str) -> Vec<(f64, f64)> {
    let mut out = Vec::new();
    let mut start = None;
    for s in samples {
        match (s.mode == mode, start) {
            (true, None) => start = Some(s.t_s),
            (false, Some(a)) => {
                out.push((a, s.t_s));
                start = None;
            }
            _ => {}
        }
    }
    if let (Some(a), Some(last)) = (start, samples.last()) {
        out.push((a, last.t_s));
    }
    out
}

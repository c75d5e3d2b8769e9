//! Target and camera angle against time, as Fig. 7.5 (sinusoids) and 7.6
//! (constant accelerations) of the thesis: on top the target's acceleration
//! (Fig. 7.6 (a)-(d)), then the pan with the target dashed and the camera
//! solid, saccades drawn thicker and their starts marked with a triangle
//! (Fig. 7.5), and below the error with the tracking window. Every mode is
//! shaded behind the data, with a legend right of the panels.

use std::path::Path;

use plotters::prelude::*;

use super::metrics::CycleSample;
use crate::config::wrap_deg;
use crate::recorder::plot::{LEGEND_WIDTH, LegendEntry, broken_at_jumps, draw_legend, mode_colour};

#[derive(Debug, thiserror::Error)]
#[error("cannot draw plot {path}: {message}")]
pub(crate) struct PlotError {
    pub(crate) path: String,
    pub(crate) message: String,
}

const TARGET: RGBColor = RGBColor(31, 119, 180);
const CAMERA: RGBColor = RGBColor(214, 39, 40);
const WRAP_JUMP_DEG: f64 = 180.0;

/// The target's pan acceleration, degrees/s², by central differences of its
/// true direction (simulation truth: exact but for the step): at the middle
/// sample of every three with a target, none across a wrap.
pub(crate) fn target_accel(samples: &[CycleSample]) -> Vec<(f64, f64)> {
    let points: Vec<(f64, f64)> = samples
        .iter()
        .filter_map(|s| s.target_deg.map(|t| (s.t_s, t[0])))
        .collect();
    points
        .windows(3)
        .filter_map(|w| {
            let (h1, h2) = (w[1].0 - w[0].0, w[2].0 - w[1].0);
            if h1 <= 0.0 || h2 <= 0.0 {
                return None;
            }
            let d1 = wrap_deg(w[1].1 - w[0].1) / h1;
            let d2 = wrap_deg(w[2].1 - w[1].1) / h2;
            Some((w[1].0, (d2 - d1) / (0.5 * (h1 + h2))))
        })
        .collect()
}

/// The runs of each mode, in order: (from, to, mode).
pub(crate) fn mode_runs(samples: &[CycleSample]) -> Vec<(f64, f64, String)> {
    let mut runs: Vec<(f64, f64, String)> = Vec::new();
    for s in samples {
        match runs.last_mut() {
            Some((_, to, mode)) if *mode == s.mode => *to = s.t_s,
            Some((_, to, _)) => {
                *to = s.t_s;
                runs.push((s.t_s, s.t_s, s.mode.clone()));
            }
            None => runs.push((s.t_s, s.t_s, s.mode.clone())),
        }
    }
    runs
}

/// Draws one side's samples to an SVG file.
pub(crate) fn draw_tracking(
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
    let accel = target_accel(samples);
    let runs = mode_runs(samples);
    let mut modes: Vec<String> = Vec::new();
    for (_, _, mode) in &runs {
        if !modes.contains(mode) {
            modes.push(mode.clone());
        }
    }
    let saccades: Vec<(f64, f64)> = runs
        .iter()
        .filter(|(_, _, m)| m == "saccade")
        .map(|(a, b, _)| (*a, *b))
        .collect();
    let (lo, hi) = target
        .iter()
        .chain(&camera)
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), &(_, y)| {
            (lo.min(y), hi.max(y))
        });
    let margin = ((hi - lo) * 0.1).max(1.0);
    let (lo, hi) = (lo - margin, hi + margin);
    let err_max = error
        .iter()
        .fold(window_deg * 2.0, |m, &(_, e)| m.max(e.abs()))
        .min(45.0);
    // Robust to the few samples where the target enters or leaves the world.
    let accel_max = {
        let mut a: Vec<f64> = accel.iter().map(|p| p.1.abs()).collect();
        a.sort_by(f64::total_cmp);
        a.get((a.len() as f64 * 0.98) as usize)
            .copied()
            .unwrap_or(1.0)
            .max(1.0)
            * 1.2
    };

    let root = SVGBackend::new(path, (1000 + LEGEND_WIDTH, 820)).into_drawing_area();
    root.fill(&WHITE).map_err(|e| err(&e))?;
    let (panels, legend) = root.split_horizontally(1000);
    let (top, rest) = panels.split_vertically(230);
    let (middle, bottom) = rest.split_vertically(360);
    let shaded: Vec<(f64, f64, RGBAColor)> = runs
        .iter()
        .map(|(a, b, mode)| {
            let m = modes.iter().position(|x| x == mode).unwrap_or(0);
            (*a, *b, mode_colour(m))
        })
        .collect();
    let shade = |lo: f64, hi: f64| {
        shaded
            .iter()
            .map(move |&(a, b, colour)| Rectangle::new([(a, lo), (b, hi)], colour.filled()))
            .collect::<Vec<_>>()
    };

    let mut upper = ChartBuilder::on(&top)
        .caption(title, ("sans-serif", 20))
        .margin(10)
        .x_label_area_size(26)
        .y_label_area_size(60)
        .build_cartesian_2d(t0..t1, -accel_max..accel_max)
        .map_err(|e| err(&e))?;
    upper
        .configure_mesh()
        .y_desc("target accel. (deg/s^2)")
        .draw()
        .map_err(|e| err(&e))?;
    upper
        .draw_series(shade(-accel_max, accel_max))
        .map_err(|e| err(&e))?;
    upper
        .draw_series(LineSeries::new(
            accel
                .iter()
                .map(|&(t, a)| (t, a.clamp(-accel_max, accel_max))),
            TARGET.stroke_width(2),
        ))
        .map_err(|e| err(&e))?;

    let mut chart = ChartBuilder::on(&middle)
        .margin(10)
        .x_label_area_size(26)
        .y_label_area_size(60)
        .build_cartesian_2d(t0..t1, lo..hi)
        .map_err(|e| err(&e))?;
    chart
        .configure_mesh()
        .y_desc("pan (deg)")
        .draw()
        .map_err(|e| err(&e))?;
    chart.draw_series(shade(lo, hi)).map_err(|e| err(&e))?;
    for run in broken_at_jumps(&target, WRAP_JUMP_DEG) {
        // Dashed, as the seed draws the target: short segments with gaps.
        for (k, pair) in run.windows(2).enumerate() {
            if k % 3 != 2 {
                chart
                    .draw_series(LineSeries::new(pair.to_vec(), TARGET.stroke_width(2)))
                    .map_err(|e| err(&e))?;
            }
        }
    }
    chart
        .draw_series(LineSeries::new(camera.clone(), CAMERA.stroke_width(1)))
        .map_err(|e| err(&e))?;
    for &(a, b) in &saccades {
        let during: Vec<(f64, f64)> = camera
            .iter()
            .copied()
            .filter(|&(t, _)| t >= a && t <= b)
            .collect();
        chart
            .draw_series(LineSeries::new(during, CAMERA.stroke_width(4)))
            .map_err(|e| err(&e))?;
    }
    // The start of every saccade: a triangle just below the camera's line.
    let below = (hi - lo) * 0.04;
    chart
        .draw_series(saccades.iter().filter_map(|&(a, _)| {
            camera
                .iter()
                .find(|&&(t, _)| t >= a)
                .map(|&(t, y)| TriangleMarker::new((t, y - below), 6, BLACK.filled()))
        }))
        .map_err(|e| err(&e))?;

    let mut lower = ChartBuilder::on(&bottom)
        .margin(10)
        .x_label_area_size(30)
        .y_label_area_size(60)
        .build_cartesian_2d(t0..t1, -err_max..err_max)
        .map_err(|e| err(&e))?;
    lower
        .configure_mesh()
        .x_desc("time (s)")
        .y_desc("pan error (deg)")
        .draw()
        .map_err(|e| err(&e))?;
    lower
        .draw_series(shade(-err_max, err_max))
        .map_err(|e| err(&e))?;
    for edge in [-window_deg, window_deg] {
        lower
            .draw_series(LineSeries::new(
                vec![(t0, edge), (t1, edge)],
                BLACK.mix(0.5),
            ))
            .map_err(|e| err(&e))?;
    }
    for run in broken_at_jumps(&error, WRAP_JUMP_DEG) {
        lower
            .draw_series(LineSeries::new(run, TARGET))
            .map_err(|e| err(&e))?;
    }

    let mut entries: Vec<LegendEntry> = modes
        .iter()
        .enumerate()
        .map(|(m, mode)| LegendEntry::Swatch(mode.clone(), mode_colour(m).mix(2.0)))
        .collect();
    entries.push(LegendEntry::Dashed("target".into(), TARGET));
    entries.push(LegendEntry::Line("camera".into(), CAMERA, 1));
    entries.push(LegendEntry::Line("camera in a saccade".into(), CAMERA, 4));
    entries.push(LegendEntry::Marker("saccade start".into(), BLACK));
    entries.push(LegendEntry::Line("tracking window".into(), BLACK, 1));
    draw_legend(&legend, "modes (shaded)", &entries).map_err(|e| err(&e))?;
    root.present().map_err(|e| err(&e))?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sample(t: f64, pan: f64, mode: &str) -> CycleSample {
        CycleSample {
            t_s: t,
            mode: mode.into(),
            camera_deg: [0.0, 0.0],
            target_deg: Some([pan, 0.0]),
            in_fov: true,
            pan_input_pos_s2: None,
            pan_command_pos_s: None,
            steps_to_go: [None; 2],
            saccade_reached_t_set: false,
            at_top_speed: [false; 2],
        }
    }

    #[test]
    fn a_constant_acceleration_is_found_by_the_differences() {
        // pan = 0.5 a t^2 with a = 60 deg/s^2 (Fig. 7.6 (a)), at 30 Hz.
        let samples: Vec<CycleSample> = (0..30)
            .map(|k| {
                let t = k as f64 / 30.0;
                sample(t, 0.5 * 60.0 * t * t, "pursuit")
            })
            .collect();
        let accel = target_accel(&samples);
        assert_eq!(accel.len(), 28);
        for (_, a) in accel {
            assert!((a - 60.0).abs() < 1e-6, "{a}");
        }
    }

    #[test]
    fn every_mode_is_a_run_and_is_drawn() {
        let samples = vec![
            sample(0.0, 0.0, "inspect"),
            sample(0.1, 0.1, "pursuit"),
            sample(0.2, 0.2, "saccade"),
            sample(0.3, 0.3, "saccade"),
            sample(0.4, 0.4, "pursuit"),
        ];
        assert_eq!(
            mode_runs(&samples),
            vec![
                (0.0, 0.1, "inspect".to_string()),
                (0.1, 0.2, "pursuit".to_string()),
                (0.2, 0.4, "saccade".to_string()),
                (0.4, 0.4, "pursuit".to_string()),
            ]
        );
        let dir = tempfile::tempdir().unwrap();
        let out = dir.path().join("t.svg");
        draw_tracking(&samples, "test", 1.5, &out).unwrap();
        let svg = std::fs::read_to_string(&out).unwrap();
        for label in [
            "inspect",
            "pursuit",
            "saccade start",
            "target accel. (deg/s^2)",
        ] {
            assert!(svg.contains(label), "{label} missing");
        }
    }
}

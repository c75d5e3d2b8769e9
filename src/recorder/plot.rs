//! `chameleon plot`: a recording drawn as the figures of chapter 7: for each
//! side, pan and tilt against time, with the controller's modes shaded.
//!
//! The mode is whatever word the recording's `mode` field holds (the scan
//! controller's modes today, the tracking controller's once it records its
//! own), so new modes need no change here: each distinct word gets a colour,
//! in order of first appearance. Angles are the head position the driver
//! read (`head.pan_pos`, `head.tilt_pos`) converted with the unit's
//! resolution, and in simulation also the true angle at exposure
//! (`truth.pan_deg`, `truth.tilt_deg`).

use std::path::{Path, PathBuf};
use std::process::ExitCode;

use plotters::prelude::*;

/// The seed's unit: 185.1428 arc-seconds per position (`ptu-d46.md`).
pub const D46_ARCSEC_PER_POS: f64 = 185.1428;

#[derive(Debug, clap::Args)]
pub struct PlotArgs {
    /// A recording (`chameleon run --record`), or one of its rotated files.
    #[arg(long, value_name = "FILE")]
    pub record: PathBuf,
    /// The SVG to write.
    #[arg(long, value_name = "FILE.svg")]
    pub out: PathBuf,
    /// Arc-seconds per PTU position, to turn positions into degrees.
    #[arg(long, value_name = "ARCSEC", default_value_t = D46_ARCSEC_PER_POS)]
    pub arcsec_per_pos: f64,
}

/// The recording is not one (exit 2).
#[derive(Debug, thiserror::Error)]
pub enum PlotInputError {
    #[error("cannot read the recording {path}: {source}")]
    Read {
        path: String,
        source: std::io::Error,
    },
    #[error("{path}:{line}: not a recording line: {why}")]
    BadLine {
        path: String,
        line: usize,
        why: String,
    },
    #[error("{path}: not a chameleon-record (the first line is not its header)")]
    NoHeader { path: String },
    #[error("{path}: the recording has no control cycle to draw")]
    Empty { path: String },
    #[error("--arcsec-per-pos must be a positive number, found {0}")]
    Resolution(f64),
}

#[derive(Debug, thiserror::Error)]
#[error("cannot draw the plot {path}: {message}")]
pub struct PlotDrawError {
    pub path: String,
    pub message: String,
}

/// One side's series.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct SideTrace {
    pub name: String,
    /// (t, pan deg, tilt deg) as read by the driver.
    pub head: Vec<(f64, f64, f64)>,
    /// (t, pan deg, tilt deg) true at exposure (simulation only).
    pub truth: Vec<(f64, f64, f64)>,
    /// Runs of one mode: (from, to, mode).
    pub modes: Vec<(f64, f64, String)>,
}

/// Reads a recording into per-side traces (pure but for the text it is given).
pub fn traces(
    text: &str,
    origin: &str,
    deg_per_pos: f64,
) -> Result<Vec<SideTrace>, PlotInputError> {
    let mut sides: Vec<SideTrace> = Vec::new();
    let bad = |line: usize, why: String| PlotInputError::BadLine {
        path: origin.to_string(),
        line,
        why,
    };
    for (index, line) in text.lines().enumerate() {
        let number = index + 1;
        if line.trim().is_empty() {
            continue;
        }
        let value: serde_json::Value =
            serde_json::from_str(line).map_err(|e| bad(number, e.to_string()))?;
        let kind = value["kind"].as_str().unwrap_or("");
        if index == 0 {
            if kind != "header" || value["format"] != "chameleon-record" {
                return Err(PlotInputError::NoHeader {
                    path: origin.to_string(),
                });
            }
            if let Some(names) = value["sides"].as_array() {
                sides = names
                    .iter()
                    .filter_map(|n| n.as_str())
                    .map(|name| SideTrace {
                        name: name.to_string(),
                        ..SideTrace::default()
                    })
                    .collect();
            }
            continue;
        }
        if kind != "cycle" {
            continue;
        }
        let field = |what: &str| bad(number, format!("a cycle without `{what}`"));
        let t = value["t_s"].as_f64().ok_or_else(|| field("t_s"))?;
        let name = value["side"].as_str().ok_or_else(|| field("side"))?;
        let mode = match &value["mode"] {
            serde_json::Value::String(mode) => mode.clone(),
            serde_json::Value::Null => return Err(field("mode")),
            other => other.to_string(),
        };
        let pan = value["head"]["pan_pos"]
            .as_f64()
            .ok_or_else(|| field("head.pan_pos"))?;
        let tilt = value["head"]["tilt_pos"]
            .as_f64()
            .ok_or_else(|| field("head.tilt_pos"))?;
        let side = match sides.iter_mut().position(|s| s.name == name) {
            Some(i) => &mut sides[i],
            None => {
                sides.push(SideTrace {
                    name: name.to_string(),
                    ..SideTrace::default()
                });
                let last = sides.len() - 1;
                &mut sides[last]
            }
        };
        side.head.push((t, pan * deg_per_pos, tilt * deg_per_pos));
        if let (Some(p), Some(q)) = (
            value["truth"]["pan_deg"].as_f64(),
            value["truth"]["tilt_deg"].as_f64(),
        ) {
            side.truth.push((t, p, q));
        }
        match side.modes.last_mut() {
            Some((_, to, last)) if *last == mode => *to = t,
            Some((_, to, _)) => {
                *to = t;
                side.modes.push((t, t, mode));
            }
            None => side.modes.push((t, t, mode)),
        }
    }
    sides.retain(|s| !s.head.is_empty());
    if sides.is_empty() {
        return Err(PlotInputError::Empty {
            path: origin.to_string(),
        });
    }
    Ok(sides)
}

/// Every mode in order of first appearance (the legend's order).
pub fn mode_names(sides: &[SideTrace]) -> Vec<String> {
    let mut names: Vec<String> = Vec::new();
    for side in sides {
        for (_, _, mode) in &side.modes {
            if !names.contains(mode) {
                names.push(mode.clone());
            }
        }
    }
    names
}

const MODE_COLOURS: [RGBColor; 6] = [
    RGBColor(31, 119, 180),
    RGBColor(255, 127, 14),
    RGBColor(44, 160, 44),
    RGBColor(214, 39, 40),
    RGBColor(148, 103, 189),
    RGBColor(140, 86, 75),
];

/// Draws the traces to `path`.
pub fn draw(sides: &[SideTrace], path: &Path) -> Result<(), PlotDrawError> {
    let err = |e: &dyn std::fmt::Display| PlotDrawError {
        path: path.display().to_string(),
        message: e.to_string(),
    };
    let modes = mode_names(sides);
    let rows = sides.len() * 2;
    let root = SVGBackend::new(path, (1000, 240 * rows as u32)).into_drawing_area();
    root.fill(&WHITE).map_err(|e| err(&e))?;
    let areas = root.split_evenly((rows, 1));
    let t_end = sides
        .iter()
        .filter_map(|s| s.head.last().map(|h| h.0))
        .fold(0.0_f64, f64::max)
        .max(1e-3);
    for (k, side) in sides.iter().enumerate() {
        for (axis, area) in [(0usize, &areas[2 * k]), (1, &areas[2 * k + 1])] {
            let pick = |p: &(f64, f64, f64)| (p.0, if axis == 0 { p.1 } else { p.2 });
            let head: Vec<(f64, f64)> = side.head.iter().map(pick).collect();
            let truth: Vec<(f64, f64)> = side.truth.iter().map(pick).collect();
            let (lo, hi) = head
                .iter()
                .chain(&truth)
                .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), p| {
                    (lo.min(p.1), hi.max(p.1))
                });
            let margin = ((hi - lo) * 0.08).max(1.0);
            let (lo, hi) = (lo - margin, hi + margin);
            let caption = format!(
                "{}: {} (degrees)",
                side.name,
                if axis == 0 { "pan" } else { "tilt" }
            );
            let mut chart = ChartBuilder::on(area)
                .caption(caption, ("sans-serif", 16))
                .margin(8)
                .x_label_area_size(28)
                .y_label_area_size(48)
                .build_cartesian_2d(0.0..t_end, lo..hi)
                .map_err(|e| err(&e))?;
            chart
                .configure_mesh()
                .x_desc("time (s)")
                .draw()
                .map_err(|e| err(&e))?;
            for (m, mode) in modes.iter().enumerate() {
                let colour = MODE_COLOURS[m % MODE_COLOURS.len()];
                let runs: Vec<(f64, f64)> = side
                    .modes
                    .iter()
                    .filter(|(_, _, name)| name == mode)
                    .map(|(a, b, _)| (*a, *b))
                    .collect();
                chart
                    .draw_series(runs.into_iter().map(|(a, b)| {
                        Rectangle::new([(a, lo), (b, hi)], colour.mix(0.18).filled())
                    }))
                    .map_err(|e| err(&e))?
                    .label(mode.as_str())
                    .legend(move |(x, y)| {
                        Rectangle::new([(x, y - 5), (x + 14, y + 5)], colour.mix(0.4).filled())
                    });
            }
            chart
                .draw_series(LineSeries::new(head, BLACK.stroke_width(2)))
                .map_err(|e| err(&e))?
                .label("head (read by the driver)")
                .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], BLACK));
            if !truth.is_empty() {
                chart
                    .draw_series(LineSeries::new(truth, RED))
                    .map_err(|e| err(&e))?
                    .label("true (simulation)")
                    .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], RED));
            }
            chart
                .configure_series_labels()
                .position(SeriesLabelPosition::UpperRight)
                .background_style(WHITE.mix(0.8))
                .border_style(BLACK)
                .draw()
                .map_err(|e| err(&e))?;
        }
    }
    root.present().map_err(|e| err(&e))?;
    Ok(())
}

pub fn run(args: &PlotArgs) -> anyhow::Result<ExitCode> {
    if !(args.arcsec_per_pos.is_finite() && args.arcsec_per_pos > 0.0) {
        return Err(PlotInputError::Resolution(args.arcsec_per_pos).into());
    }
    let origin = args.record.display().to_string();
    let text = std::fs::read_to_string(&args.record).map_err(|source| PlotInputError::Read {
        path: origin.clone(),
        source,
    })?;
    let sides = traces(&text, &origin, args.arcsec_per_pos / 3600.0)?;
    draw(&sides, &args.out)?;
    let cycles: usize = sides.iter().map(|s| s.head.len()).sum();
    println!(
        "{}: {} sides, {cycles} cycles, modes {}",
        args.out.display(),
        sides.len(),
        mode_names(&sides).join(", ")
    );
    Ok(ExitCode::SUCCESS)
}

#[cfg(test)]
mod tests {
    use super::*;

    const HEADER: &str = "{\"kind\":\"header\",\"format\":\"chameleon-record\",\"version\":1,\"sides\":[\"right\",\"left\"]}";

    fn cycle(t: f64, side: &str, mode: &str, pan: i32) -> String {
        format!(
            "{{\"kind\":\"cycle\",\"t_s\":{t},\"side\":\"{side}\",\"mode\":\"{mode}\",\
             \"head\":{{\"pan_pos\":{pan},\"tilt_pos\":0}},\"truth\":null}}"
        )
    }

    #[test]
    fn modes_become_runs_and_positions_degrees() {
        let text = [
            HEADER.to_string(),
            cycle(0.0, "right", "idle", 0),
            cycle(0.1, "right", "scan_saccade", 100),
            cycle(0.2, "right", "scan_saccade", 200),
            cycle(0.3, "right", "pursuit", 300),
            "{\"kind\":\"end\",\"t_s\":0.3}".to_string(),
        ]
        .join("\n");
        let sides = traces(&text, "r.jsonl", 0.05).unwrap();
        assert_eq!(sides.len(), 1, "a side without cycles is left out");
        let right = &sides[0];
        assert_eq!(
            right.modes,
            vec![
                (0.0, 0.1, "idle".to_string()),
                (0.1, 0.3, "scan_saccade".to_string()),
                (0.3, 0.3, "pursuit".to_string()),
            ]
        );
        assert!((right.head[2].1 - 10.0).abs() < 1e-12);
        assert_eq!(mode_names(&sides), ["idle", "scan_saccade", "pursuit"]);
    }

    #[test]
    fn a_file_that_is_not_a_recording_says_so() {
        assert!(matches!(
            traces("{\"kind\":\"cycle\"}", "x", 0.05),
            Err(PlotInputError::NoHeader { .. })
        ));
        let broken = format!("{HEADER}\nnot json");
        match traces(&broken, "x.jsonl", 0.05) {
            Err(e @ PlotInputError::BadLine { line: 2, .. }) => {
                assert!(e.to_string().starts_with("x.jsonl:2: "))
            }
            other => panic!("{other:?}"),
        }
        assert!(matches!(
            traces(HEADER, "x", 0.05),
            Err(PlotInputError::Empty { .. })
        ));
    }

    #[test]
    fn draws_an_svg_with_a_legend_entry_per_mode() {
        let text = [
            HEADER.to_string(),
            cycle(0.0, "right", "scan_saccade", 0),
            cycle(1.0, "right", "inspect", 500),
            cycle(2.0, "left", "target_in_view", -500),
        ]
        .join("\n");
        let sides = traces(&text, "r", 0.05).unwrap();
        let dir = tempfile::tempdir().unwrap();
        let out = dir.path().join("p.svg");
        draw(&sides, &out).unwrap();
        let svg = std::fs::read_to_string(&out).unwrap();
        assert!(svg.starts_with("<svg"));
        for label in [
            "scan_saccade",
            "inspect",
            "target_in_view",
            "right: pan",
            "left: tilt",
        ] {
            assert!(svg.contains(label), "{label} missing");
        }
    }
}

//! `chameleon plot`: a recording drawn as the figures of chapter 7: for each
//! side, pan and tilt against time, with the controller's modes shaded.
//!
//! The mode is whatever word the recording's `mode` field holds (the scan
//! controller's modes today, the tracking controller's once it records its
//! own), so new modes need no change here: each distinct word gets a colour,
//! in order of first appearance. Angles are the head position the driver
//! read (`head.pan_pos`, `head.tilt_pos`) converted with the unit's
//! resolution, in simulation also the true angle at exposure
//! (`truth.pan_deg`, `truth.tilt_deg`) and the target's direction as the
//! pan and tilt that would look at it (`truth.target`, less the side's
//! mount yaw), broken where it wraps at +-180 degrees.
//!
//! A recording is either format (docs/recording.md): JSON lines, or MCAP,
//! whose `/chameleon/record` topic holds the same lines.

use std::path::{Path, PathBuf};
use std::process::ExitCode;

use plotters::prelude::*;

/// The seed's unit: 185.1428 arc-seconds per position (`ptu-d46.md`).
pub(crate) const D46_ARCSEC_PER_POS: f64 = 185.1428;

#[derive(Debug, clap::Args)]
pub struct PlotArgs {
    /// A recording (`chameleon run --record`: JSON lines or MCAP), or one of
    /// its rotated files.
    #[arg(long, value_name = "FILE")]
    pub(crate) record: PathBuf,
    /// The SVG to write.
    #[arg(long, value_name = "FILE.svg")]
    pub(crate) out: PathBuf,
    /// Arc-seconds per PTU position, to turn positions into degrees.
    #[arg(long, value_name = "ARCSEC", default_value_t = D46_ARCSEC_PER_POS)]
    pub(crate) arcsec_per_pos: f64,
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
    #[error("{path}: not a readable MCAP recording: {why}")]
    Mcap { path: String, why: String },
}

/// The first bytes of every MCAP file.
const MCAP_MAGIC: &[u8] = b"\x89MCAP0\r\n";
use super::format::RECORD_TOPIC;

/// A recording's JSON lines, from either format.
pub(crate) fn recording_text(bytes: &[u8], origin: &str) -> Result<String, PlotInputError> {
    if !bytes.starts_with(MCAP_MAGIC) {
        return String::from_utf8(bytes.to_vec()).map_err(|e| PlotInputError::BadLine {
            path: origin.to_string(),
            line: 0,
            why: format!("not text: {e}"),
        });
    }
    let bad = |why: String| PlotInputError::Mcap {
        path: origin.to_string(),
        why,
    };
    let mut lines: Vec<(u64, String)> = Vec::new();
    let stream = mcap::MessageStream::new(bytes).map_err(|e| bad(e.to_string()))?;
    for message in stream {
        let message = message.map_err(|e| bad(e.to_string()))?;
        if message.channel.topic != RECORD_TOPIC {
            continue;
        }
        let line = String::from_utf8(message.data.into_owned())
            .map_err(|e| bad(format!("a {RECORD_TOPIC} message is not text: {e}")))?;
        lines.push((message.log_time, line));
    }
    // Chunks are in log order already; a stable sort keeps equal times as written.
    lines.sort_by_key(|(t, _)| *t);
    Ok(lines
        .into_iter()
        .map(|(_, line)| line)
        .collect::<Vec<_>>()
        .join("\n"))
}

#[derive(Debug, thiserror::Error)]
#[error("cannot draw the plot {path}: {message}")]
pub(crate) struct PlotDrawError {
    pub(crate) path: String,
    pub(crate) message: String,
}

/// One side's series.
#[derive(Debug, Clone, Default, PartialEq)]
pub(crate) struct SideTrace {
    pub(crate) name: String,
    /// (t, pan deg, tilt deg) as read by the driver.
    pub(crate) head: Vec<(f64, f64, f64)>,
    /// (t, pan deg, tilt deg) true at exposure (simulation only).
    pub(crate) truth: Vec<(f64, f64, f64)>,
    /// (t, pan deg, tilt deg) that would look at the target (simulation only,
    /// and only if the header gives the mount yaw).
    pub(crate) target: Vec<(f64, f64, f64)>,
    pub(crate) mount_yaw_deg: Option<f64>,
    /// Runs of one mode: (from, to, mode).
    pub(crate) modes: Vec<(f64, f64, String)>,
}

/// Reads a recording into per-side traces (pure but for the text it is given).
pub(crate) fn traces(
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
                let yaws = value["mount_yaw_deg"].as_array();
                sides = names
                    .iter()
                    .filter_map(|n| n.as_str())
                    .enumerate()
                    .map(|(i, name)| SideTrace {
                        name: name.to_string(),
                        mount_yaw_deg: yaws.and_then(|y| y.get(i)).and_then(|y| y.as_f64()),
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
        if let (Some(yaw), Some(az), Some(el)) = (
            side.mount_yaw_deg,
            value["truth"]["target"]["azimuth_deg"].as_f64(),
            value["truth"]["target"]["elevation_deg"].as_f64(),
        ) {
            side.target.push((t, crate::config::wrap_deg(az - yaw), el));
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
pub(crate) fn mode_names(sides: &[SideTrace]) -> Vec<String> {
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

/// A series cut where it jumps by more than `max_jump` between neighbours
/// (an angle wrapping at +-180 degrees), so the jump is drawn as a break
/// rather than a line across the plot.
pub(crate) fn broken_at_jumps(points: &[(f64, f64)], max_jump: f64) -> Vec<Vec<(f64, f64)>> {
    let mut runs: Vec<Vec<(f64, f64)>> = Vec::new();
    for &point in points {
        match runs.last_mut() {
            Some(run)
                if run
                    .last()
                    .is_some_and(|last| (point.1 - last.1).abs() <= max_jump) =>
            {
                run.push(point)
            }
            _ => runs.push(vec![point]),
        }
    }
    runs
}

/// A jump larger than this between two cycles is a wrap, not a motion.
const WRAP_JUMP_DEG: f64 = 180.0;
const TARGET_COLOUR: RGBColor = RGBColor(31, 119, 180);
const TRUTH_COLOUR: RGBColor = RGBColor(214, 39, 40);

/// Where the legend goes: a column right of the panels, never on the data.
pub(crate) const LEGEND_WIDTH: u32 = 220;

/// One entry of a legend drawn beside the panels.
pub(crate) enum LegendEntry {
    Swatch(String, RGBAColor),
    Line(String, RGBColor, u32),
    Dashed(String, RGBColor),
    Marker(String, RGBColor),
}

/// Draws `entries` top-down in `area` (a column beside the panels).
pub(crate) fn draw_legend<DB: DrawingBackend>(
    area: &DrawingArea<DB, plotters::coord::Shift>,
    title: &str,
    entries: &[LegendEntry],
) -> Result<(), DrawingAreaErrorKind<DB::ErrorType>> {
    area.draw(&Text::new(title.to_string(), (10, 16), ("sans-serif", 15)))?;
    for (k, entry) in entries.iter().enumerate() {
        let y = 44 + 22 * k as i32;
        let (label, x) = match entry {
            LegendEntry::Swatch(label, colour) => {
                area.draw(&Rectangle::new([(10, y - 7), (34, y + 7)], colour.filled()))?;
                (label, 42)
            }
            LegendEntry::Line(label, colour, width) => {
                area.draw(&PathElement::new(
                    vec![(10, y), (34, y)],
                    colour.stroke_width(*width),
                ))?;
                (label, 42)
            }
            LegendEntry::Dashed(label, colour) => {
                for x0 in [10, 20, 30] {
                    area.draw(&PathElement::new(
                        vec![(x0, y), (x0 + 5, y)],
                        colour.stroke_width(2),
                    ))?;
                }
                (label, 42)
            }
            LegendEntry::Marker(label, colour) => {
                area.draw(&TriangleMarker::new((22, y), 6, colour.filled()))?;
                (label, 42)
            }
        };
        area.draw(&Text::new(label.clone(), (x, y - 7), ("sans-serif", 13)))?;
    }
    Ok(())
}

/// The colour of the `index`-th mode, as shaded behind the data.
pub(crate) fn mode_colour(index: usize) -> RGBAColor {
    MODE_COLOURS[index % MODE_COLOURS.len()].mix(0.18)
}

/// Draws the traces to `path`.
pub(crate) fn draw(sides: &[SideTrace], path: &Path) -> Result<(), PlotDrawError> {
    let err = |e: &dyn std::fmt::Display| PlotDrawError {
        path: path.display().to_string(),
        message: e.to_string(),
    };
    let modes = mode_names(sides);
    let rows = sides.len() * 2;
    let root = SVGBackend::new(path, (1000 + LEGEND_WIDTH, 240 * rows as u32)).into_drawing_area();
    root.fill(&WHITE).map_err(|e| err(&e))?;
    let (panels, legend) = root.split_horizontally(1000);
    let areas = panels.split_evenly((rows, 1));
    let t_end = sides
        .iter()
        .filter_map(|s| s.head.last().map(|h| h.0))
        .fold(0.0_f64, f64::max)
        .max(1e-3);
    let any_truth = sides.iter().any(|s| !s.truth.is_empty());
    let any_target = sides.iter().any(|s| !s.target.is_empty());
    for (k, side) in sides.iter().enumerate() {
        for (axis, area) in [(0usize, &areas[2 * k]), (1, &areas[2 * k + 1])] {
            let pick = |p: &(f64, f64, f64)| (p.0, if axis == 0 { p.1 } else { p.2 });
            let head: Vec<(f64, f64)> = side.head.iter().map(pick).collect();
            let truth: Vec<(f64, f64)> = side.truth.iter().map(pick).collect();
            let target: Vec<(f64, f64)> = side.target.iter().map(pick).collect();
            let (lo, hi) = head
                .iter()
                .chain(&truth)
                .chain(&target)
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
                let colour = mode_colour(m);
                chart
                    .draw_series(
                        side.modes
                            .iter()
                            .filter(|(_, _, name)| name == mode)
                            .map(|(a, b, _)| Rectangle::new([(*a, lo), (*b, hi)], colour.filled())),
                    )
                    .map_err(|e| err(&e))?;
            }
            for run in broken_at_jumps(&target, WRAP_JUMP_DEG) {
                chart
                    .draw_series(LineSeries::new(run, TARGET_COLOUR.stroke_width(1)))
                    .map_err(|e| err(&e))?;
            }
            chart
                .draw_series(LineSeries::new(head, BLACK.stroke_width(2)))
                .map_err(|e| err(&e))?;
            for run in broken_at_jumps(&truth, WRAP_JUMP_DEG) {
                chart
                    .draw_series(LineSeries::new(run, TRUTH_COLOUR))
                    .map_err(|e| err(&e))?;
            }
        }
    }
    let mut entries: Vec<LegendEntry> = modes
        .iter()
        .enumerate()
        .map(|(m, mode)| {
            LegendEntry::Swatch(mode.clone(), MODE_COLOURS[m % MODE_COLOURS.len()].mix(0.4))
        })
        .collect();
    entries.push(LegendEntry::Line(
        "head (read by the driver)".into(),
        BLACK,
        2,
    ));
    if any_truth {
        entries.push(LegendEntry::Line(
            "head, true (simulation)".into(),
            TRUTH_COLOUR,
            1,
        ));
    }
    if any_target {
        entries.push(LegendEntry::Line(
            "target direction (simulation)".into(),
            TARGET_COLOUR,
            1,
        ));
    }
    draw_legend(&legend, "modes (shaded)", &entries).map_err(|e| err(&e))?;
    root.present().map_err(|e| err(&e))?;
    Ok(())
}

pub fn run(args: &PlotArgs) -> anyhow::Result<ExitCode> {
    if !(args.arcsec_per_pos.is_finite() && args.arcsec_per_pos > 0.0) {
        return Err(PlotInputError::Resolution(args.arcsec_per_pos).into());
    }
    let origin = args.record.display().to_string();
    let bytes = std::fs::read(&args.record).map_err(|source| PlotInputError::Read {
        path: origin.clone(),
        source,
    })?;
    let text = recording_text(&bytes, &origin)?;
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

    #[test]
    fn a_wrap_is_a_break_not_a_line_across() {
        let runs = broken_at_jumps(
            &[(0.0, 170.0), (0.1, 179.0), (0.2, -179.0), (0.3, -170.0)],
            180.0,
        );
        assert_eq!(
            runs,
            vec![
                vec![(0.0, 170.0), (0.1, 179.0)],
                vec![(0.2, -179.0), (0.3, -170.0)]
            ]
        );
        assert_eq!(broken_at_jumps(&[], 180.0), Vec::<Vec<(f64, f64)>>::new());
    }

    #[test]
    fn the_target_is_drawn_as_the_pan_that_would_look_at_it() {
        let header = "{\"kind\":\"header\",\"format\":\"chameleon-record\",\"version\":1,\
                      \"sides\":[\"right\"],\"mount_yaw_deg\":[-90.0]}";
        let line = "{\"kind\":\"cycle\",\"t_s\":0.5,\"side\":\"right\",\"mode\":\"pursuit\",\
                    \"head\":{\"pan_pos\":0,\"tilt_pos\":0},\"truth\":{\"pan_deg\":0.0,\"tilt_deg\":0.0,\
                    \"target\":{\"azimuth_deg\":-80.0,\"elevation_deg\":5.0,\"pixel\":null}}}";
        let sides = traces(&format!("{header}\n{line}"), "r", 0.05).unwrap();
        assert_eq!(sides[0].target, vec![(0.5, 10.0, 5.0)]);
    }

    #[test]
    fn an_mcap_recording_gives_its_record_lines() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("r.mcap");
        let lines = [HEADER.to_string(), cycle(0.0, "right", "idle", 0)];
        {
            let file = std::io::BufWriter::new(std::fs::File::create(&path).unwrap());
            let mut writer = mcap::Writer::new(file).unwrap();
            let channel = writer
                .add_channel(0, RECORD_TOPIC, "json", &std::collections::BTreeMap::new())
                .unwrap();
            for (k, line) in lines.iter().enumerate() {
                writer
                    .write_to_known_channel(
                        &mcap::records::MessageHeader {
                            channel_id: channel,
                            sequence: k as u32,
                            log_time: k as u64,
                            publish_time: k as u64,
                        },
                        line.as_bytes(),
                    )
                    .unwrap();
            }
            writer.finish().unwrap();
        }
        let bytes = std::fs::read(&path).unwrap();
        assert_eq!(recording_text(&bytes, "r.mcap").unwrap(), lines.join("\n"));
        let mut broken = bytes.clone();
        broken.truncate(40);
        assert!(matches!(
            recording_text(&broken, "r.mcap"),
            Err(PlotInputError::Mcap { .. })
        ));
    }
}

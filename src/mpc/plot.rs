//! `chameleon tables plot`: a 2-D cut of a table's partition, as Fig. 6.3 of the
//! thesis (the smooth-pursuit partition: tracking error against error speed).
//!
//! The head tables work in normalised units (`mpc::head`); a plot is in the
//! problem's physical units when the table is one of the configuration's
//! head tables (found by its fingerprint): positions and positions/s. Other
//! tables (the problem files' examples) keep their own units.

use std::path::Path;

use plotters::prelude::*;

use crate::config::Config;
use crate::mpc::head::axis_problems;
use crate::mpc::table::{Header, fingerprint};

#[derive(Debug, thiserror::Error)]
#[error("cannot draw the plot {path}: {message}")]
pub(crate) struct PlotError {
    pub(crate) path: String,
    pub(crate) message: String,
}

/// One parameter as drawn: its name with unit, and how many of those units
/// one of the table's is.
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct ParameterAxis {
    pub(crate) label: String,
    pub(crate) scale: f64,
}

/// The table's parameters in physical units, if it is a head table of
/// `config` (any side and axis); else `None`.
pub(crate) fn physical_parameters(config: &Config, header: &Header) -> Option<Vec<ParameterAxis>> {
    let axis = |label: &str, scale: f64| ParameterAxis {
        label: label.to_string(),
        scale,
    };
    for side in &config.sides {
        let Ok(problems) = axis_problems(config, side) else {
            continue;
        };
        let s = problems.scales;
        let error = "tracking error (positions)";
        let rate = "tracking error speed (positions/s)";
        let accel = "target acceleration (positions/s^2)";
        if fingerprint(&problems.pursuit) == header.fingerprint {
            return Some(vec![axis(error, s.window_pos), axis(rate, s.rate_pos_s)]);
        }
        if problems
            .saccades
            .iter()
            .any(|p| fingerprint(p) == header.fingerprint)
        {
            return Some(vec![
                axis(error, s.window_pos),
                axis(rate, s.rate_pos_s),
                axis(accel, s.accel_pos_s2),
            ]);
        }
    }
    None
}

/// What is drawn: polygons in the table's units, with their law.
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct PartitionCut {
    pub(crate) title: String,
    pub(crate) regions: Vec<(usize, Vec<[f64; 2]>)>,
    pub(crate) laws: usize,
    /// The two free parameters.
    pub(crate) axes: [ParameterAxis; 2],
    /// The parameter box of the problem on the two free axes (table units):
    /// what is not covered by a region in it is infeasible.
    pub(crate) domain: [[f64; 2]; 2],
}

/// Tableau 20, the ten strong colours first: twenty laws a reader can tell
/// apart, written as RGB (renderers that do not know `hsl()` draw them black).
const LAW_COLOURS: [RGBColor; 20] = [
    RGBColor(31, 119, 180),
    RGBColor(255, 127, 14),
    RGBColor(44, 160, 44),
    RGBColor(214, 39, 40),
    RGBColor(148, 103, 189),
    RGBColor(140, 86, 75),
    RGBColor(227, 119, 194),
    RGBColor(127, 127, 127),
    RGBColor(188, 189, 34),
    RGBColor(23, 190, 207),
    RGBColor(174, 199, 232),
    RGBColor(255, 187, 120),
    RGBColor(152, 223, 138),
    RGBColor(255, 152, 150),
    RGBColor(197, 176, 213),
    RGBColor(196, 156, 148),
    RGBColor(247, 182, 210),
    RGBColor(199, 199, 199),
    RGBColor(219, 219, 141),
    RGBColor(158, 218, 229),
];
const INFEASIBLE: RGBColor = RGBColor(235, 235, 235);

/// The legend lists each law when there are few enough to tell apart, else
/// says only feasible against infeasible.
pub fn legend_by_law(laws: usize) -> bool {
    laws <= LAW_COLOURS.len()
}

pub(crate) fn draw(cut: &PartitionCut, path: &Path) -> Result<(), PlotError> {
    let err = |e: &dyn std::fmt::Display| PlotError {
        path: path.display().to_string(),
        message: e.to_string(),
    };
    let [ax, ay] = &cut.axes;
    let scaled = |p: &[f64; 2]| (p[0] * ax.scale, p[1] * ay.scale);
    let [[x0, x1], [y0, y1]] = cut.domain;
    let (x0, x1, y0, y1) = (x0 * ax.scale, x1 * ax.scale, y0 * ay.scale, y1 * ay.scale);
    let pad = |lo: f64, hi: f64| {
        let m = (hi - lo).abs().max(1e-9) * 0.04;
        (lo - m)..(hi + m)
    };
    let by_law = legend_by_law(cut.laws);
    // The legend stands right of the data, never on it.
    let root = SVGBackend::new(path, (980, 640)).into_drawing_area();
    root.fill(&WHITE).map_err(|e| err(&e))?;
    let (plot_area, legend_area) = root.split_horizontally(760);
    let mut chart = ChartBuilder::on(&plot_area)
        .caption(&cut.title, ("sans-serif", 18))
        .margin(12)
        .x_label_area_size(44)
        .y_label_area_size(70)
        .build_cartesian_2d(pad(x0, x1), pad(y0, y1))
        .map_err(|e| err(&e))?;
    chart
        .configure_mesh()
        .disable_mesh()
        // Shortest form: 30, not 30.0.
        .x_label_formatter(&|v| format!("{v}"))
        .y_label_formatter(&|v| format!("{v}"))
        .x_desc(ax.label.as_str())
        .y_desc(ay.label.as_str())
        .axis_desc_style(("sans-serif", 15))
        .draw()
        .map_err(|e| err(&e))?;
    chart
        .draw_series(std::iter::once(Rectangle::new(
            [(x0, y0), (x1, y1)],
            INFEASIBLE.filled(),
        )))
        .map_err(|e| err(&e))?;
    for (law, polygon) in &cut.regions {
        let colour = if by_law {
            LAW_COLOURS[law % LAW_COLOURS.len()]
        } else {
            LAW_COLOURS[0]
        };
        let points: Vec<(f64, f64)> = polygon.iter().map(scaled).collect();
        chart
            .draw_series(std::iter::once(Polygon::new(
                points.clone(),
                colour.mix(0.85).filled(),
            )))
            .map_err(|e| err(&e))?;
        let mut outline = points;
        if let Some(first) = outline.first().copied() {
            outline.push(first);
        }
        chart
            .draw_series(std::iter::once(PathElement::new(
                outline,
                BLACK.stroke_width(1),
            )))
            .map_err(|e| err(&e))?;
    }
    // The legend: one swatch per entry, in its own area.
    let mut entries: Vec<(String, RGBColor)> = if by_law {
        let mut used: Vec<usize> = cut.regions.iter().map(|(l, _)| *l).collect();
        used.sort_unstable();
        used.dedup();
        used.into_iter()
            .map(|l| (format!("law {l}"), LAW_COLOURS[l % LAW_COLOURS.len()]))
            .collect()
    } else {
        vec![(format!("feasible ({} laws)", cut.laws), LAW_COLOURS[0])]
    };
    entries.push(("infeasible".to_string(), INFEASIBLE));
    legend_area
        .draw(&Text::new(
            format!("{} regions", cut.regions.len()),
            (10, 30),
            ("sans-serif", 15),
        ))
        .map_err(|e| err(&e))?;
    for (k, (label, colour)) in entries.iter().enumerate() {
        let y = 60 + 24 * k as i32;
        legend_area
            .draw(&Rectangle::new([(10, y - 8), (28, y + 8)], colour.filled()))
            .map_err(|e| err(&e))?;
        legend_area
            .draw(&Rectangle::new([(10, y - 8), (28, y + 8)], BLACK))
            .map_err(|e| err(&e))?;
        legend_area
            .draw(&Text::new(label.clone(), (36, y - 7), ("sans-serif", 14)))
            .map_err(|e| err(&e))?;
    }
    root.present().map_err(|e| err(&e))?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_default_pursuit_table_is_in_positions_and_positions_per_second() {
        let config = Config::embedded_default().unwrap();
        let side = &config.sides[0];
        let problems = axis_problems(&config, side).unwrap();
        let header = Header {
            fingerprint: fingerprint(&problems.pursuit),
            ..header_stub(&problems.pursuit)
        };
        let axes = physical_parameters(&config, &header).expect("a head table");
        assert_eq!(axes.len(), 2);
        assert_eq!(axes[0].scale, config.mpc.pursuit.window_pos);
        assert_eq!(axes[1].scale, config.mpc.pursuit.error_rate_range_pos_s);
        assert!(axes[0].label.contains("(positions)"));
        assert!(axes[1].label.contains("(positions/s)"));
        let other = Header {
            fingerprint: "0000000000000000".into(),
            ..header
        };
        assert_eq!(physical_parameters(&config, &other), None);
    }

    fn header_stub(problem: &crate::mpc::problem::RawProblem) -> Header {
        Header {
            format: String::new(),
            version: 0,
            generator: String::new(),
            problem: problem.clone(),
            fingerprint: String::new(),
            regions: 0,
            laws: 0,
            body_bytes: 0,
            checksum: String::new(),
        }
    }

    #[test]
    fn draws_axes_legend_and_rgb_colours_only() {
        let cut = PartitionCut {
            title: "pursuit".into(),
            regions: vec![
                (0, vec![[-1.0, -1.0], [0.0, -1.0], [0.0, 1.0], [-1.0, 1.0]]),
                (1, vec![[0.0, -1.0], [0.5, -1.0], [0.5, 1.0], [0.0, 1.0]]),
            ],
            laws: 2,
            axes: [
                ParameterAxis {
                    label: "tracking error (positions)".into(),
                    scale: 30.0,
                },
                ParameterAxis {
                    label: "tracking error speed (positions/s)".into(),
                    scale: 300.0,
                },
            ],
            domain: [[-1.0, 1.0], [-1.0, 1.0]],
        };
        let dir = tempfile::tempdir().unwrap();
        let out = dir.path().join("cut.svg");
        draw(&cut, &out).unwrap();
        let svg = std::fs::read_to_string(&out).unwrap();
        for needle in [
            "tracking error (positions)",
            "tracking error speed (positions/s)",
            "law 0",
            "law 1",
            "infeasible",
            "\n-30\n",
            "\n300\n",
        ] {
            assert!(svg.contains(needle), "{needle} missing");
        }
        assert!(
            !svg.contains("hsl("),
            "hsl colours are drawn black by some renderers"
        );
    }
}

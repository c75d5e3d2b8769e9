//! `chameleon vision ...`: the vision cores on any picture.
//!
//! `vision match --template FILE --image FILE [--window X,Y,W,H] [--json]
//! [--repeat N] [--max-image-px P] [--max-work W]` prints where the template
//! matches best (zero-mean NCC, sub-pixel), with `{"matched", "x", "y",
//! "score", "micros", "search_micros", "cold_micros", "repeat", "cross_term"}`
//! in JSON: x and y are the image
//! position of the template's centre ((w - 1) / 2, (h - 1) / 2 in template
//! pixels; pixel centres at integers). `cold_micros` is the first search
//! (buffers not yet grown, caches cold), `micros` the median of `repeat`
//! further warm searches of the same window (the first one's time with no
//! `--repeat`): the figure to compare with other tools. `search_micros` is
//! the median of the same searches' score map and peak alone (without the
//! sub-pixel refinement), `cross_term` how the map's cross term was computed
//! (`"kernel"` or `"fft"`, the faster for the sizes). The window is the
//! image rectangle the template must lie inside (default: the whole image).
//!
//! Exit codes: 0 matched; 1 no match (every patch of the window is flat:
//! NCC has no evidence anywhere; JSON `matched` false, x, y, score null);
//! 2 bad input: files, window, a template that is flat, smaller than 3x3 or
//! over `MAX_TEMPLATE_PX`, an image over `--max-image-px` (checked before it
//! is decoded) or a search over `--max-work` (positions times template
//! pixels).

use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Instant;

use serde::Serialize;

use crate::vision::image::Rect;
use crate::vision::image_file::read_grey_bounded;
use crate::vision::ncc::{CrossTerm, NccScratch, Template};
use crate::vision::tracker::best_of_refined;

#[derive(Debug, Clone, PartialEq, Eq, clap::Subcommand)]
pub enum VisionCommand {
    /// Find a template in an image: best zero-mean NCC position, sub-pixel.
    Match {
        /// Template image (PNG or PGM/PNM; colour is converted to grey).
        #[arg(long, value_name = "FILE")]
        template: PathBuf,
        /// Image to search (PNG or PGM/PNM).
        #[arg(long, value_name = "FILE")]
        image: PathBuf,
        /// Search only inside this rectangle of the image, pixels.
        #[arg(long, value_name = "X,Y,W,H")]
        window: Option<String>,
        /// Print {"matched", "x", "y", "score", "micros", "search_micros", "cold_micros", "repeat", "cross_term"} as JSON.
        #[arg(long)]
        json: bool,
        /// Time this many warm searches after the first and report their median.
        #[arg(long, value_name = "N", default_value_t = 0)]
        repeat: u32,
        /// Refuse images with more pixels than this (before decoding them).
        #[arg(long, value_name = "PIXELS", default_value_t = MatchBounds::default().max_image_px)]
        max_image_px: u64,
        /// Refuse searches of more than this many products (positions x template pixels).
        #[arg(long, value_name = "PRODUCTS", default_value_t = MatchBounds::default().max_work)]
        max_work: u64,
    },
}

/// The answer of `vision match`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct MatchReport {
    /// False if every patch of the window is flat.
    pub(crate) matched: bool,
    pub x: Option<f64>,
    pub y: Option<f64>,
    pub score: Option<f64>,
    /// Median of the warm searches (the cold one's time if there were none).
    pub(crate) micros: u64,
    /// Median of the same searches' score map and peak, without the sub-pixel
    /// refinement.
    pub(crate) search_micros: u64,
    pub(crate) cold_micros: u64,
    /// Warm searches behind `micros`.
    pub(crate) repeat: u32,
    /// How the score map's cross term was computed: "kernel" or "fft".
    pub(crate) cross_term: &'static str,
}

/// What `vision match` refuses to start on.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct MatchBounds {
    /// Pixels an image may have (default 16 Mpx: 4096 x 4096; a 16000 x
    /// 16000 picture is 256 MB decoded before any search).
    pub max_image_px: u64,
    /// Products of a search: positions times template pixels (default 4e9,
    /// about 0.1 s with the AVX-512 kernel: a 1920 x 1080 frame with a 32 x
    /// 32 template is 2.0e9).
    pub max_work: u64,
}

impl Default for MatchBounds {
    fn default() -> Self {
        MatchBounds {
            max_image_px: 1 << 24,
            max_work: 4_000_000_000,
        }
    }
}

/// A `--window` that is not four non-negative integers, or does not fit.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[non_exhaustive]
pub enum WindowError {
    #[error("--window {text:?}: expected X,Y,W,H as four non-negative integers")]
    Syntax { text: String },
    #[error("--window {text:?}: must overlap the {width}x{height} image")]
    Outside {
        text: String,
        width: usize,
        height: usize,
    },
    #[error(
        "--window {text:?}: a {template_w}x{template_h} template does not fit in it (inside the image)"
    )]
    TooSmall {
        text: String,
        template_w: usize,
        template_h: usize,
    },
    #[error(
        "--window {text:?}: {positions} positions of a {template_w}x{template_h} template are {work} products, over the bound --max-work {max_work}"
    )]
    OverWorkBound {
        text: String,
        positions: u64,
        template_w: usize,
        template_h: usize,
        work: u64,
        max_work: u64,
    },
}

/// Parses `X,Y,W,H`.
pub(crate) fn parse_window(text: &str) -> Result<Rect, WindowError> {
    let syntax = || WindowError::Syntax {
        text: text.to_string(),
    };
    let values: Vec<usize> = text
        .split(',')
        .map(|v| v.trim().parse::<usize>().map_err(|_| syntax()))
        .collect::<Result<_, _>>()?;
    match values[..] {
        [x, y, width, height] if width > 0 && height > 0 => Ok(Rect {
            x,
            y,
            width,
            height,
        }),
        _ => Err(syntax()),
    }
}

pub fn run(cmd: &VisionCommand) -> anyhow::Result<ExitCode> {
    match cmd {
        VisionCommand::Match {
            template,
            image,
            window,
            json,
            repeat,
            max_image_px,
            max_work,
        } => {
            let bounds = MatchBounds {
                max_image_px: *max_image_px,
                max_work: *max_work,
            };
            let report = match_files(template, image, window.as_deref(), *repeat, &bounds)?;
            if *json {
                println!("{}", serde_json::to_string(&report)?);
            } else if let (Some(x), Some(y), Some(score)) = (report.x, report.y, report.score) {
                println!(
                    "x {x:.3} y {y:.3} score {score:.4} ({} us warm median of {}, {} us of it the \
                     score map by {}, {} us cold)",
                    report.micros,
                    report.repeat,
                    report.search_micros,
                    report.cross_term,
                    report.cold_micros
                );
            } else {
                println!("no match: every patch of the searched area is flat");
            }
            Ok(if report.matched {
                ExitCode::SUCCESS
            } else {
                ExitCode::FAILURE
            })
        }
    }
}

/// `vision match` without the printing: one cold search, then `repeat` warm
/// ones of the same window.
pub fn match_files(
    template_path: &std::path::Path,
    image_path: &std::path::Path,
    window: Option<&str>,
    repeat: u32,
    bounds: &MatchBounds,
) -> anyhow::Result<MatchReport> {
    let template_image = read_grey_bounded(template_path, bounds.max_image_px)?;
    let image = read_grey_bounded(image_path, bounds.max_image_px)?;
    let t = template_image.view();
    let template = Template::centred(t.width(), t.height(), t.pixels().to_vec())
        .map_err(|e| anyhow::Error::new(e).context(template_path.display().to_string()))?;
    let view = image.view();
    let window_text = window.unwrap_or("(whole image)").to_string();
    let area = match window {
        None => view.bounds(),
        Some(text) => parse_window(text)?
            .intersect(&view.bounds())
            .ok_or_else(|| WindowError::Outside {
                text: text.to_string(),
                width: view.width(),
                height: view.height(),
            })?,
    };
    let positions = template
        .valid_positions(&area)
        .ok_or_else(|| WindowError::TooSmall {
            text: window_text.clone(),
            template_w: template.width(),
            template_h: template.height(),
        })?;
    let count = (positions.width as u64) * (positions.height as u64);
    let work = count.saturating_mul((template.width() * template.height()) as u64);
    if work > bounds.max_work {
        return Err(WindowError::OverWorkBound {
            text: window_text,
            positions: count,
            template_w: template.width(),
            template_h: template.height(),
            work,
            max_work: bounds.max_work,
        }
        .into());
    }
    let mut scratch = NccScratch::default();
    let cross_term = match scratch.cross_term_for(
        template.width(),
        template.height(),
        positions.width,
        positions.height,
    ) {
        CrossTerm::Kernel => "kernel",
        CrossTerm::Fft => "fft",
    };
    let as_micros = |d: std::time::Duration| u64::try_from(d.as_micros()).unwrap_or(u64::MAX);
    // (the match, the whole search's time, the score map and peak's time)
    let mut search = || {
        let started = Instant::now();
        let found = scratch
            .score_map_and_subpixel(view, &template, positions)
            .map(|(map, subpixel)| {
                let peak = map.peak();
                let searched = started.elapsed();
                let found = (map.flat_positions < map.scores.len() && peak.is_some())
                    .then(|| best_of_refined(view, map, &template, subpixel))
                    .flatten();
                (found, searched)
            });
        let micros = as_micros(started.elapsed());
        let searched = found.map_or(micros, |(_, d)| as_micros(d));
        (found.and_then(|(m, _)| m), micros, searched)
    };
    let (found, cold_micros, cold_search_micros) = search();
    let (mut warm, mut warm_search): (Vec<u64>, Vec<u64>) = (0..repeat)
        .map(|_| {
            let (_, micros, searched) = search();
            (micros, searched)
        })
        .unzip();
    warm.sort_unstable();
    warm_search.sort_unstable();
    let micros = warm.get(warm.len() / 2).copied().unwrap_or(cold_micros);
    let search_micros = warm_search
        .get(warm_search.len() / 2)
        .copied()
        .unwrap_or(cold_search_micros);
    Ok(MatchReport {
        matched: found.is_some(),
        x: found.map(|m| m.x_px),
        y: found.map(|m| m.y_px),
        score: found.map(|m| m.score),
        micros,
        search_micros,
        cold_micros,
        repeat,
        cross_term,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn windows_parse_or_say_why_not() {
        assert_eq!(
            parse_window("3, 4,50,60"),
            Ok(Rect {
                x: 3,
                y: 4,
                width: 50,
                height: 60
            })
        );
        for bad in ["1,2,3", "1,2,3,x", "-1,2,3,4", "1,2,0,4", ""] {
            assert!(
                matches!(parse_window(bad), Err(WindowError::Syntax { .. })),
                "{bad}"
            );
        }
    }
}

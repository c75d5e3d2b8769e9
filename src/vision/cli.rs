//! `chameleon vision ...`: the vision cores on any picture.
//!
//! `vision match --template FILE --image FILE [--window X,Y,W,H] [--json]`
//! prints where the template matches best (zero-mean NCC, sub-pixel), with
//! `{"x", "y", "score", "micros"}` in JSON: x and y are the image position of
//! the template's centre ((w - 1) / 2, (h - 1) / 2 in template pixels; pixel
//! centres at integers), `micros` the time the match took. The window is the
//! image rectangle the template must lie inside (default: the whole image).
//! Exit codes: 0 matched, 2 bad input (files, window).

use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Instant;

use serde::Serialize;

use crate::vision::image::Rect;
use crate::vision::image_file::read_grey;
use crate::vision::ncc::{NccScratch, Template};
use crate::vision::tracker::match_in_area;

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
        /// Print {"x", "y", "score", "micros"} as JSON.
        #[arg(long)]
        json: bool,
    },
}

/// The answer of `vision match`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct MatchReport {
    pub x: f64,
    pub y: f64,
    pub score: f64,
    pub micros: u64,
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
}

/// Parses `X,Y,W,H`.
pub fn parse_window(text: &str) -> Result<Rect, WindowError> {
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
        } => {
            let report = match_files(template, image, window.as_deref())?;
            if *json {
                println!("{}", serde_json::to_string(&report)?);
            } else {
                println!(
                    "x {:.3} y {:.3} score {:.4} ({} us)",
                    report.x, report.y, report.score, report.micros
                );
            }
            Ok(ExitCode::SUCCESS)
        }
    }
}

/// `vision match` without the printing.
pub fn match_files(
    template_path: &std::path::Path,
    image_path: &std::path::Path,
    window: Option<&str>,
) -> anyhow::Result<MatchReport> {
    let template_image = read_grey(template_path)?;
    let image = read_grey(image_path)?;
    let t = template_image.view();
    let template = Template::centred(t.width(), t.height(), t.pixels().to_vec())
        .map_err(|e| anyhow::anyhow!("{}: {e}", template_path.display()))?;
    let view = image.view();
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
    let started = Instant::now();
    let found = match_in_area(view, &template, &area, &mut NccScratch::default());
    let micros = u64::try_from(started.elapsed().as_micros()).unwrap_or(u64::MAX);
    let found = found.ok_or_else(|| WindowError::TooSmall {
        text: window.unwrap_or("(whole image)").to_string(),
        template_w: template.width(),
        template_h: template.height(),
    })?;
    Ok(MatchReport {
        x: found.x_px,
        y: found.y_px,
        score: found.score,
        micros,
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

//! The scanning detector: is the target anywhere in the frame, where, and
//! with what score (the planner's "detection" of thesis 4 and the search for
//! the target "at the image centre" after a saccade, thesis 6.4).
//!
//! Coarse to fine: the frame and the template are reduced `pyramid_levels`
//! times by 2x2 averaging; on the coarsest level the zero-mean NCC is computed
//! at every position and its best `coarse_candidates` local maxima kept; each
//! is then searched again one level finer within 2 pixels of where the
//! coarser level put it, the best `fine_candidates` are kept, and so on down
//! to the full resolution, where the best match wins. A match is a detection when its NCC is at
//! least `detect_above` *and* the grey-level contrast it implies (the slope
//! of the least-squares fit `image = a + b template`, times the template's
//! own range) is at least `min_contrast_grey`: NCC alone cannot tell the
//! target from a faint pattern of the same shape in sensor noise.
//!
//! [`ScanDetector::detect_direct`] is the straightforward version: the direct
//! NCC at every full-resolution position. It is the oracle of the tests and
//! the baseline of the benches.
//!
//! Pure: no I/O, no clock.

use crate::vision::image::{GreyImage, OwnedGreyImage, Rect, half_size};
use crate::vision::ncc::{NccScratch, Template, TemplateError, score_map, score_map_direct};
use crate::vision::tracker::{Match, best_of, match_in_area_positions};

/// Detector settings, with their defaults.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DetectorSettings {
    /// A match scoring at least this is a detection (default 0.85: a lone
    /// dark square as wide as the disc, on a uniform surround, scores 0.785
    /// against the disc template, and the background texture is made of such
    /// squares; the rendered target scores 0.9 or more unless occluded).
    pub detect_above: f64,
    /// ... and only if its fitted contrast is at least this, grey levels
    /// (default 30; the simulated target is 45 or more below any background).
    pub min_contrast_grey: f64,
    /// Times the frame is halved before the exhaustive search (default 2:
    /// 640x480 is searched at 160x120 with an 8x8 template).
    pub pyramid_levels: u32,
    /// Coarse local maxima refined at full resolution (default 24: at a
    /// quarter of the resolution the background's dark squares look like the
    /// disc, and with 8 a target among many of them was missed).
    pub coarse_candidates: usize,
    /// Coarse maxima scoring below this are not refined (default 0.4).
    pub coarse_min_score: f64,
    /// Candidates kept from the second-coarsest level down (default 4).
    pub fine_candidates: usize,
}

/// Half-size of the window a candidate is searched in one level finer, pixels.
const DESCENT_HALF_PX: f64 = 2.0;

impl Default for DetectorSettings {
    fn default() -> Self {
        DetectorSettings {
            detect_above: 0.85,
            min_contrast_grey: 30.0,
            pyramid_levels: 2,
            coarse_candidates: 24,
            coarse_min_score: 0.4,
            fine_candidates: 4,
        }
    }
}

/// What a scan of one frame found.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ScanOutcome {
    /// The detection, if the best match passed both tests.
    pub found: Option<Match>,
    /// The best full-resolution match, detection or not (its score is what
    /// the planner may weigh); `None` only if the frame is smaller than the
    /// template or nothing passed the coarse level.
    pub best: Option<Match>,
    /// The grey-level contrast of `best` (see the module doc).
    pub best_contrast_grey: f64,
}

#[derive(Debug, Clone)]
pub struct ScanDetector {
    settings: DetectorSettings,
    /// The template on pyramid levels 0..=pyramid_levels.
    levels: Vec<Template>,
    scratch: NccScratch,
}

impl ScanDetector {
    /// A detector for `template`; fails if the template does not survive
    /// `pyramid_levels` halvings (too small, or flat once averaged).
    pub fn new(template: Template, settings: DetectorSettings) -> Result<Self, TemplateError> {
        let mut levels = vec![template];
        for _ in 0..settings.pyramid_levels {
            let next = levels[levels.len() - 1].half_size()?;
            levels.push(next);
        }
        Ok(ScanDetector {
            settings,
            levels,
            scratch: NccScratch::default(),
        })
    }

    /// The detector of the simulated target of thesis 7.3: a dark disc of
    /// `radius_px`, in a square template with a surround of about a third of
    /// the radius (at least 3 px) on every side.
    pub fn dark_disc(radius_px: f64, settings: DetectorSettings) -> Result<Self, TemplateError> {
        let margin = (radius_px / 3.0).max(3.0);
        let size = (2.0 * (radius_px + margin)).ceil() as usize;
        ScanDetector::new(Template::dark_disc(radius_px, size)?, settings)
    }

    pub fn template(&self) -> &Template {
        &self.levels[0]
    }

    pub fn settings(&self) -> &DetectorSettings {
        &self.settings
    }

    /// Scans a whole frame, coarse to fine.
    pub fn detect(&mut self, image: GreyImage<'_>) -> ScanOutcome {
        let levels = self.settings.pyramid_levels;
        let mut pyramid: Vec<OwnedGreyImage> = Vec::new();
        for _ in 0..levels {
            let next = half_size(pyramid.last().map_or(image, |p| p.view()));
            pyramid.push(next);
        }
        let coarse_image = pyramid.last().map_or(image, |p| p.view());
        let coarse_template = &self.levels[levels as usize];
        let candidates = coarse_template
            .valid_positions(&coarse_image.bounds())
            .and_then(|positions| {
                score_map(coarse_image, coarse_template, positions, &mut self.scratch)
            })
            .map(|map| {
                let suppress = coarse_template.width().min(coarse_template.height()) / 2;
                map.local_maxima(
                    self.settings.coarse_min_score,
                    suppress,
                    self.settings.coarse_candidates,
                )
            })
            .unwrap_or_default();
        // Down the pyramid: each candidate is searched again one level finer
        // within DESCENT_HALF_PX of where the coarser level put it (top-left
        // p on level l + 1 is top-left 2p on level l: the first template
        // pixel stays on the first of the two pixels it averaged).
        let mut peaks: Vec<(usize, usize)> = candidates.iter().map(|c| (c.x, c.y)).collect();
        let mut best: Option<Match> = None;
        for level in (0..levels as usize).rev() {
            let level_image = if level == 0 {
                image
            } else {
                pyramid[level - 1].view()
            };
            let template = &self.levels[level];
            let Some(valid) = template.valid_positions(&level_image.bounds()) else {
                break;
            };
            let mut refined: Vec<(f64, usize, usize)> = Vec::new();
            for &(x, y) in &peaks {
                let around = [2.0 * x as f64, 2.0 * y as f64];
                let Some(positions) =
                    Rect::around(around, DESCENT_HALF_PX, DESCENT_HALF_PX, &valid)
                else {
                    continue;
                };
                if level == 0 {
                    if let Some(m) =
                        match_in_area_positions(level_image, template, positions, &mut self.scratch)
                        && best.is_none_or(|b| m.score > b.score)
                    {
                        best = Some(m);
                    }
                } else if let Some(peak) =
                    score_map(level_image, template, positions, &mut self.scratch)
                        .and_then(|map| map.peak())
                {
                    refined.push((peak.score, peak.x, peak.y));
                }
            }
            refined.sort_by(|a, b| b.0.total_cmp(&a.0));
            refined.dedup_by(|a, b| (a.1, a.2) == (b.1, b.2));
            refined.truncate(self.settings.fine_candidates.max(1));
            peaks = refined.iter().map(|r| (r.1, r.2)).collect();
        }
        if levels == 0 {
            best = candidates.first().and_then(|c| {
                let template = &self.levels[0];
                let valid = template.valid_positions(&image.bounds())?;
                let positions = Rect::around([c.x as f64, c.y as f64], 1.0, 1.0, &valid)?;
                match_in_area_positions(image, template, positions, &mut self.scratch)
            });
        }
        self.judge(image, best)
    }

    /// The straightforward scan: direct NCC at every full-resolution position.
    pub fn detect_direct(&self, image: GreyImage<'_>) -> ScanOutcome {
        let template = &self.levels[0];
        let best = template
            .valid_positions(&image.bounds())
            .and_then(|positions| score_map_direct(image, template, positions))
            .and_then(|map| best_of(&map, template));
        self.judge(image, best)
    }

    fn judge(&self, image: GreyImage<'_>, best: Option<Match>) -> ScanOutcome {
        let template = &self.levels[0];
        let best_contrast_grey = best.map_or(0.0, |m| fitted_contrast(image, template, &m));
        let found = best.filter(|m| {
            m.score >= self.settings.detect_above
                && best_contrast_grey >= self.settings.min_contrast_grey
        });
        ScanOutcome {
            found,
            best,
            best_contrast_grey,
        }
    }
}

/// The grey-level contrast a match implies: the slope b of the least-squares
/// fit `patch = a + b template` at the match's integer position, times the
/// template's range (max - min). For a dark disc template that is the
/// surround's grey minus the disc's.
pub fn fitted_contrast(image: GreyImage<'_>, template: &Template, m: &Match) -> f64 {
    let x0 = (m.x_px - template.centre()[0]).round();
    let y0 = (m.y_px - template.centre()[1]).round();
    let (tw, th) = (template.width(), template.height());
    let inside = Rect {
        x: 0,
        y: 0,
        width: image.width(),
        height: image.height(),
    };
    if x0 < 0.0 || y0 < 0.0 {
        return 0.0;
    }
    let (x0, y0) = (x0 as usize, y0 as usize);
    if x0 + tw > inside.width || y0 + th > inside.height {
        return 0.0;
    }
    let n = (tw * th) as f64;
    let t = template.pixels();
    let t_mean = t.iter().map(|&p| f64::from(p)).sum::<f64>() / n;
    let patch = |k: usize| f64::from(image.at(x0 + k % tw, y0 + k / tw));
    let i_mean = (0..tw * th).map(patch).sum::<f64>() / n;
    let (mut cov, mut var) = (0.0, 0.0);
    for (k, &tp) in t.iter().enumerate() {
        let dt = f64::from(tp) - t_mean;
        cov += dt * (patch(k) - i_mean);
        var += dt * dt;
    }
    let range = f64::from(t.iter().max().copied().unwrap_or(0))
        - f64::from(t.iter().min().copied().unwrap_or(0));
    cov / var * range
}

#[cfg(test)]
mod tests {
    use super::*;

    fn disc_frame(w: usize, h: usize, cx: f64, cy: f64, r: f64) -> Vec<u8> {
        (0..w * h)
            .map(|k| {
                let (u, v) = ((k % w) as f64, (k / w) as f64);
                let base = 120 + ((k * 7919) % 41) as u8; // deterministic texture
                if (u - cx).powi(2) + (v - cy).powi(2) <= r * r {
                    20
                } else {
                    base
                }
            })
            .collect()
    }

    #[test]
    fn finds_a_disc_and_agrees_with_the_direct_scan() {
        let (w, h) = (160, 120);
        let pixels = disc_frame(w, h, 101.3, 47.6, 8.0);
        let image = GreyImage::new(w, h, &pixels).unwrap();
        let mut detector = ScanDetector::dark_disc(8.0, DetectorSettings::default()).unwrap();
        let fast = detector.detect(image);
        let direct = detector.detect_direct(image);
        let found = fast.found.expect("the disc is found");
        assert!((found.x_px - 101.3).abs() < 0.3 && (found.y_px - 47.6).abs() < 0.3);
        let oracle = direct.found.unwrap();
        assert!((found.x_px - oracle.x_px).abs() < 1e-9 && (found.y_px - oracle.y_px).abs() < 1e-9);
        assert!(
            fast.best_contrast_grey > 80.0,
            "{}",
            fast.best_contrast_grey
        );
    }

    #[test]
    fn a_frame_without_the_disc_is_no_detection() {
        let (w, h) = (160, 120);
        let pixels: Vec<u8> = (0..w * h).map(|k| 120 + ((k * 7919) % 41) as u8).collect();
        let image = GreyImage::new(w, h, &pixels).unwrap();
        let mut detector = ScanDetector::dark_disc(8.0, DetectorSettings::default()).unwrap();
        assert_eq!(detector.detect(image).found, None);
        assert_eq!(detector.detect_direct(image).found, None);
    }
}

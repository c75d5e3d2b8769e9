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
//! Partial occlusion: an occluder over one side of the target replaces part
//! of the template's window with something else, and zero-mean NCC over the
//! whole window both drops (the target was missed) and pulls its peak toward
//! the occluder (the peak moves to where the hidden side's edge best matches
//! the occluder's). So the target is also matched
//! by four *parts* of the template, each leaving out a strip of
//! `occlusion_strip_fraction` of its width or height on one side (left,
//! right, top, bottom), on every level; the whole template's match wins
//! if it scores `parts_below_whole` or more (the target is in plain view:
//! the whole template, seeing both edges on every axis, locates it best), or
//! else unless a part scores `part_margin` more (then the part's must reach
//! `part_detect_above` to be a detection). A
//! part reports where the whole template's centre is, so an occluder inside
//! the left-out strip changes neither its score nor its position.
//!
//! [`ScanDetector::detect_direct`] is the straightforward version: the direct
//! NCC of the whole template and of every part at every full-resolution
//! position. It is the oracle of the tests and the baseline of the benches.
//!
//! Pure: no I/O, no clock.

use crate::vision::image::{GreyImage, OwnedGreyImage, Rect, half_size};
use crate::vision::ncc::{
    NccScratch, ScoreMap, Template, TemplateError, score_map, score_map_direct,
};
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
    /// Width of the strip each of the four partial templates leaves out, as a
    /// fraction of the template's side; 0: no parts, the whole template only.
    /// Default 0.25: a disc template with a third of the radius as surround
    /// then leaves out everything beyond 0.65 radii from the centre on that
    /// side.
    pub occlusion_strip_fraction: f64,
    /// The parts are weighed only when the whole template's best match scores
    /// below this (default 0.93): a higher score says the target is in plain
    /// view, where the whole template locates it best. In the ground-truth
    /// tests every target a part located better scored below 0.93 whole
    /// (occluded 0.76 to 0.92, clutter or brightness change next to it 0.915
    /// to 0.928), and targets in plain view 0.93 to 0.98 but for one at
    /// 0.926. Without this gate, on the default 320x240 configuration, where
    /// the background's texture cells are as small as the disc's radius, a
    /// part that left out a textured side beat the whole on targets in
    /// plain view and put them 0.5 to 1 px off (tests/head).
    pub parts_below_whole: f64,
    /// A part wins over the whole template only if it scores this much more
    /// (default 0.03): on a target in plain view the parts score about as
    /// the whole does, and the whole, seeing both edges on every axis,
    /// locates it better (median 0.13 px against 0.2 px with the best part).
    pub part_margin: f64,
    /// A part's match is a detection only at this score or more (default
    /// 0.9: a part, with less of the disc's outline, matches a corner of the
    /// background's dark squares better than the whole does, up to 0.86 in
    /// the ground-truth tests; a 9 percent occluded target scored 0.92 or more).
    pub part_detect_above: f64,
    /// [`ScanDetector::scan`] does not search a frame again whose coarsest
    /// level differs from the last empty one's by at most this, grey levels
    /// (default 12: averaging 4x4 pixels takes sensor noise of 3 grey levels
    /// to 0.75, and the difference of two frames stays below 6 over a whole
    /// 160x120 level; the target, at least `min_contrast_grey` darker and
    /// wider than 4 px, changes the blocks it covers by 30 or more).
    pub unchanged_below_grey: u8,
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
            occlusion_strip_fraction: 0.25,
            parts_below_whole: 0.93,
            part_margin: 0.03,
            part_detect_above: 0.9,
            unchanged_below_grey: 12,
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
    pub(crate) best_contrast_grey: f64,
}

/// The whole template or a part of it, on every pyramid level it survives.
#[derive(Debug, Clone)]
struct Part {
    /// Level 0 first; shorter than the whole template's pyramid if the part
    /// became flat or too small on the way.
    levels: Vec<Template>,
    /// Top-left of the part in the whole template, level 0 (a multiple of
    /// 2^pyramid_levels, so that it halves exactly onto every level).
    offset: [usize; 2],
}

impl Part {
    fn new(level0: Template, offset: [usize; 2], pyramid_levels: u32) -> Part {
        let mut levels = vec![level0];
        for _ in 0..pyramid_levels {
            match levels[levels.len() - 1].half_size() {
                Ok(next) => levels.push(next),
                Err(_) => break,
            }
        }
        Part { levels, offset }
    }

    fn at_level(&self, level: usize) -> Option<(&Template, [usize; 2])> {
        let template = self.levels.get(level)?;
        Some((template, [self.offset[0] >> level, self.offset[1] >> level]))
    }
}

/// One of a template's four occlusion parts (the module doc): the template
/// with a strip on one side left out, and that strip.
#[derive(Debug, Clone)]
pub(crate) struct OcclusionPart {
    /// The part, its reference point the whole template's.
    pub(crate) part: Template,
    /// Top-left of the part in the whole template.
    pub(crate) offset: [usize; 2],
    /// The strip left out, its reference point the whole template's too
    /// (`None` if it is flat: it cannot be scored).
    pub(crate) strip: Option<Template>,
}

/// The four occlusion parts of `template` (left, right, top and bottom strip
/// left out), each strip `strip_fraction` of the side rounded to a multiple
/// of `unit_px` (so that the parts halve exactly `log2 unit_px` times); parts
/// that would be empty or flat are skipped.
pub(crate) fn occlusion_parts(
    template: &Template,
    strip_fraction: f64,
    unit_px: usize,
) -> Vec<OcclusionPart> {
    let (w, h) = (template.width(), template.height());
    let unit = unit_px.max(1);
    let strip = |side: usize| unit * (side as f64 * strip_fraction / unit as f64).round() as usize;
    let (sx, sy) = (strip(w), strip(h));
    // [part x, y, width, height], [strip x, y, width, height].
    let mut rects = Vec::new();
    if sx > 0 && sx < w {
        rects.push(([0, 0, w - sx, h], [w - sx, 0, sx, h])); // the right strip left out
        rects.push(([sx, 0, w - sx, h], [0, 0, sx, h])); // the left strip left out
    }
    if sy > 0 && sy < h {
        rects.push(([0, 0, w, h - sy], [0, h - sy, w, sy])); // the bottom strip left out
        rects.push(([0, sy, w, h - sy], [0, 0, w, sy])); // the top strip left out
    }
    rects
        .into_iter()
        .filter_map(|([x, y, pw, ph], [qx, qy, qw, qh])| {
            Some(OcclusionPart {
                part: template.crop(x, y, pw, ph).ok()?,
                offset: [x, y],
                strip: template.crop(qx, qy, qw, qh).ok(),
            })
        })
        .collect()
}

/// The whole template and its four parts with one side left out (the module
/// doc); parts that would be empty or flat are skipped.
fn parts_of(template: &Template, strip_fraction: f64, pyramid_levels: u32) -> Vec<Part> {
    let mut parts = vec![Part::new(template.clone(), [0, 0], pyramid_levels)];
    // Rounded to whole coarse pixels, so that the parts halve exactly.
    for p in occlusion_parts(template, strip_fraction, 1usize << pyramid_levels) {
        parts.push(Part::new(p.part, p.offset, pyramid_levels));
    }
    parts
}

/// The best match of the whole template and the best of the parts.
#[derive(Debug, Clone, Copy, Default)]
struct BestOfParts {
    whole: Option<Match>,
    part: Option<(Match, usize)>,
}

impl BestOfParts {
    fn offer(&mut self, m: Match, part_index: usize) {
        if part_index == 0 {
            if self.whole.is_none_or(|b| m.score > b.score) {
                self.whole = Some(m);
            }
        } else if self.part.is_none_or(|(b, _)| m.score > b.score) {
            self.part = Some((m, part_index));
        }
    }

    /// The whole template's match if it scores `plain_above` or more, else
    /// unless a part beats it by `margin`.
    fn choose(&self, margin: f64, plain_above: f64) -> Option<(Match, usize)> {
        match (self.whole, self.part) {
            (Some(w), Some((p, k))) => {
                Some(if w.score < plain_above && p.score > w.score + margin {
                    (p, k)
                } else {
                    (w, 0)
                })
            }
            (Some(w), None) => Some((w, 0)),
            (None, part) => part,
        }
    }
}

/// The templates searched on `level` with their offsets in the whole
/// template (that level's pixels), numbered as in `parts`.
fn level_parts(parts: &[Part], level: usize) -> Vec<(usize, (&Template, [usize; 2]))> {
    parts
        .iter()
        .enumerate()
        .filter_map(|(k, part)| Some((k, part.at_level(level)?)))
        .collect()
}

#[derive(Debug, Clone)]
pub struct ScanDetector {
    settings: DetectorSettings,
    /// The template on pyramid levels 0..=pyramid_levels.
    levels: Vec<Template>,
    /// The whole template (first) and its parts.
    parts: Vec<Part>,
    scratch: NccScratch,
    /// The coarsest level of the last frame [`ScanDetector::scan`] searched
    /// and found nothing in, with that outcome.
    last_empty: Option<(OwnedGreyImage, ScanOutcome)>,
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
        let parts = parts_of(
            &levels[0],
            settings.occlusion_strip_fraction,
            settings.pyramid_levels,
        );
        Ok(ScanDetector {
            settings,
            levels,
            parts,
            scratch: NccScratch::default(),
            last_empty: None,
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

    /// Scans a frame of a sequence: as [`ScanDetector::detect`], except that
    /// a frame whose coarsest pyramid level differs nowhere by more than
    /// `unchanged_below_grey` from that of the last frame searched without
    /// a detection is not searched again: the last outcome is returned, and
    /// the `bool` is false. On a head holding still over an empty region
    /// (most of a scanning step) that is every frame after the first; the
    /// comparison is with the last frame *searched*, so slow changes add up
    /// until they trigger a search.
    pub(crate) fn scan(&mut self, image: GreyImage<'_>) -> (ScanOutcome, bool) {
        let pyramid = self.pyramid(image);
        let coarse = pyramid.last().map_or(image, |p| p.view());
        if let Some((last, outcome)) = &self.last_empty
            && unchanged(last.view(), coarse, self.settings.unchanged_below_grey)
        {
            return (*outcome, false);
        }
        let outcome = self.detect_on(image, &pyramid);
        self.last_empty = match (outcome.found, pyramid.last()) {
            (None, Some(coarse)) => Some((coarse.clone(), outcome)),
            _ => None,
        };
        (outcome, true)
    }

    /// Forgets the last empty frame: the next [`ScanDetector::scan`] searches.
    pub(crate) fn forget(&mut self) {
        self.last_empty = None;
    }

    fn pyramid(&self, image: GreyImage<'_>) -> Vec<OwnedGreyImage> {
        let mut pyramid: Vec<OwnedGreyImage> = Vec::new();
        for _ in 0..self.settings.pyramid_levels {
            let next = half_size(pyramid.last().map_or(image, |p| p.view()));
            pyramid.push(next);
        }
        pyramid
    }

    /// Scans a whole frame, coarse to fine.
    pub fn detect(&mut self, image: GreyImage<'_>) -> ScanOutcome {
        let pyramid = self.pyramid(image);
        self.detect_on(image, &pyramid)
    }

    fn detect_on(&mut self, image: GreyImage<'_>, pyramid: &[OwnedGreyImage]) -> ScanOutcome {
        let levels = self.settings.pyramid_levels;
        let coarse_image = pyramid.last().map_or(image, |p| p.view());
        let coarse_template = &self.levels[levels as usize];
        // Candidates from two coarse maps: the whole template's, and at each
        // top-left the best of the parts placed at their offsets. Each gives
        // its own best `coarse_candidates`: ranked together, the parts (which
        // at a quarter of the resolution match the corners of the background's
        // dark squares about as well as the target) crowded targets in plain
        // view out, and the whole template alone ranks an occluded one low.
        let mut candidates: Vec<(usize, usize)> = Vec::new();
        if let Some(positions) = coarse_template.valid_positions(&coarse_image.bounds()) {
            let suppress = coarse_template.width().min(coarse_template.height()) / 2;
            let mut parts_map: Option<ScoreMap> = None;
            for (k, (template, offset)) in level_parts(&self.parts, levels as usize) {
                let shifted = Rect {
                    x: positions.x + offset[0],
                    y: positions.y + offset[1],
                    ..positions
                };
                let Some(map) = score_map(coarse_image, template, shifted, &mut self.scratch)
                else {
                    continue;
                };
                let map = ScoreMap { positions, ..map };
                if k == 0 {
                    let peaks = map.local_maxima(
                        self.settings.coarse_min_score,
                        suppress,
                        self.settings.coarse_candidates,
                    );
                    candidates.extend(peaks.iter().map(|c| (c.x, c.y)));
                } else if let Some(best) = &mut parts_map {
                    best.scores
                        .iter_mut()
                        .zip(&map.scores)
                        .for_each(|(b, &s)| *b = b.max(s));
                } else {
                    parts_map = Some(map);
                }
            }
            if let Some(map) = parts_map {
                for c in map.local_maxima(
                    self.settings.coarse_min_score,
                    suppress,
                    self.settings.coarse_candidates,
                ) {
                    if !candidates.contains(&(c.x, c.y)) {
                        candidates.push((c.x, c.y));
                    }
                }
            }
        }
        // Down the pyramid: each candidate is searched again one level finer
        // within DESCENT_HALF_PX of where the coarser level put it (top-left
        // p on level l + 1 is top-left 2p on level l: the first template
        // pixel stays on the first of the two pixels it averaged), with the
        // whole template and with every part at its offset.
        let mut peaks = candidates.clone();
        let mut best = BestOfParts::default();
        for level in (0..levels as usize).rev() {
            let level_image = if level == 0 {
                image
            } else {
                pyramid[level - 1].view()
            };
            let mut refined: Vec<(f64, usize, usize)> = Vec::new();
            for &(x, y) in &peaks {
                for (part_index, (template, offset)) in level_parts(&self.parts, level) {
                    let Some(valid) = template.valid_positions(&level_image.bounds()) else {
                        continue;
                    };
                    let around = [(2 * x + offset[0]) as f64, (2 * y + offset[1]) as f64];
                    let Some(positions) =
                        Rect::around(around, DESCENT_HALF_PX, DESCENT_HALF_PX, &valid)
                    else {
                        continue;
                    };
                    if level == 0 {
                        if let Some(m) = match_in_area_positions(
                            level_image,
                            template,
                            positions,
                            &mut self.scratch,
                        ) {
                            best.offer(m, part_index);
                        }
                    } else if let Some(peak) =
                        score_map(level_image, template, positions, &mut self.scratch)
                            .and_then(|map| map.peak())
                        && peak.x >= offset[0]
                        && peak.y >= offset[1]
                    {
                        // Ranked by the best of the whole and the parts, kept
                        // as the whole template's top-left.
                        refined.push((peak.score, peak.x - offset[0], peak.y - offset[1]));
                    }
                }
            }
            refined.sort_by(|a, b| b.0.total_cmp(&a.0));
            // The same top-left from several parts: keep its best score only.
            let mut seen = Vec::new();
            refined.retain(|r| {
                let fresh = !seen.contains(&(r.1, r.2));
                seen.push((r.1, r.2));
                fresh
            });
            refined.truncate(self.settings.fine_candidates.max(1));
            peaks = refined.iter().map(|r| (r.1, r.2)).collect();
        }
        if levels == 0
            && let Some(m) = candidates.first().and_then(|&(x, y)| {
                let template = &self.levels[0];
                let valid = template.valid_positions(&image.bounds())?;
                let positions = Rect::around([x as f64, y as f64], 1.0, 1.0, &valid)?;
                match_in_area_positions(image, template, positions, &mut self.scratch)
            })
        {
            best.offer(m, 0);
        }
        self.judge(image, best)
    }

    /// The straightforward scan: direct NCC of the whole template and of
    /// every part at every full-resolution position, the best of them.
    pub fn detect_direct(&self, image: GreyImage<'_>) -> ScanOutcome {
        let mut best = BestOfParts::default();
        for (k, part) in self.parts.iter().enumerate() {
            let template = &part.levels[0];
            if let Some(m) = template
                .valid_positions(&image.bounds())
                .and_then(|positions| score_map_direct(image, template, positions))
                .and_then(|map| best_of(&map, template))
            {
                best.offer(m, k);
            }
        }
        self.judge(image, best)
    }

    /// Detection or not, the contrast measured with the part that matched.
    fn judge(&self, image: GreyImage<'_>, best: BestOfParts) -> ScanOutcome {
        let chosen = best.choose(self.settings.part_margin, self.settings.parts_below_whole);
        let best_contrast_grey = chosen.map_or(0.0, |(m, k)| {
            let template = self.parts.get(k).map_or(&self.levels[0], |p| &p.levels[0]);
            fitted_contrast(image, template, &m)
        });
        let threshold = match chosen {
            Some((_, 0)) | None => self.settings.detect_above,
            Some(_) => self.settings.part_detect_above,
        };
        let best = chosen.map(|(m, _)| m);
        let found = best.filter(|m| {
            m.score >= threshold && best_contrast_grey >= self.settings.min_contrast_grey
        });
        ScanOutcome {
            found,
            best,
            best_contrast_grey,
        }
    }
}

/// Whether two images of the same size differ nowhere by more than `below`
/// grey levels.
fn unchanged(a: GreyImage<'_>, b: GreyImage<'_>, below: u8) -> bool {
    a.width() == b.width()
        && a.height() == b.height()
        && a.pixels()
            .iter()
            .zip(b.pixels())
            .all(|(&p, &q)| p.abs_diff(q) <= below)
}

/// The grey-level contrast a match implies: the slope b of the least-squares
/// fit `patch = a + b template` at the match's integer position, times the
/// template's range (max - min). For a dark disc template that is the
/// surround's grey minus the disc's.
pub(crate) fn fitted_contrast(image: GreyImage<'_>, template: &Template, m: &Match) -> f64 {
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
    fn a_disc_half_hidden_on_one_side_is_found_where_it_is() {
        // The ground-truth tests' disc: 11.5 px, 31 px template, 8 px strips.
        let (w, h) = (200, 150);
        let (cx, cy, r) = (91.4, 62.7, 11.5);
        let mut pixels = disc_frame(w, h, cx, cy, r);
        // A flat occluder from 0.7 r right of the centre, over the rim too.
        for (k, p) in pixels.iter_mut().enumerate() {
            let (u, v) = ((k % w) as f64, (k / w) as f64);
            if u >= cx + 0.7 * r && u <= cx + 4.0 * r && (v - cy).abs() <= 2.0 * r {
                *p = 200;
            }
        }
        let image = GreyImage::new(w, h, &pixels).unwrap();
        let whole_only = DetectorSettings {
            occlusion_strip_fraction: 0.0,
            ..DetectorSettings::default()
        };
        let biased = ScanDetector::dark_disc(r, whole_only)
            .unwrap()
            .detect_direct(image)
            .best
            .unwrap();
        let with_parts = DetectorSettings {
            occlusion_strip_fraction: 0.25,
            ..DetectorSettings::default()
        };
        let mut detector = ScanDetector::dark_disc(r, with_parts).unwrap();
        let found = detector.detect(image).found.expect("found by a part");
        let error = (found.x_px - cx).hypot(found.y_px - cy);
        let whole_error = (biased.x_px - cx).hypot(biased.y_px - cy);
        assert!(error < 0.3, "{found:?}");
        assert!(whole_error > 2.0 * error, "{biased:?} against {found:?}");
        let direct = detector.detect_direct(image).found.unwrap();
        assert!((found.x_px - direct.x_px).abs() < 1e-9 && (found.y_px - direct.y_px).abs() < 1e-9);
    }

    #[test]
    fn a_disc_in_plain_view_is_located_by_the_whole_template() {
        let (w, h) = (200, 150);
        let (cx, cy, r) = (91.4, 62.7, 11.5);
        let image_pixels = disc_frame(w, h, cx, cy, r);
        let image = GreyImage::new(w, h, &image_pixels).unwrap();
        let whole_only = DetectorSettings {
            occlusion_strip_fraction: 0.0,
            ..DetectorSettings::default()
        };
        let whole = ScanDetector::dark_disc(r, whole_only)
            .unwrap()
            .detect(image);
        let found = whole.found.expect("found");
        assert!(found.score >= DetectorSettings::default().parts_below_whole);
        // With the parts (the default), and with the gate taken away.
        let gated = ScanDetector::dark_disc(r, DetectorSettings::default())
            .unwrap()
            .detect(image);
        assert_eq!(gated.found, whole.found);
        let ungated = DetectorSettings {
            parts_below_whole: 1.1,
            part_margin: -1.0,
            ..DetectorSettings::default()
        };
        let by_a_part = ScanDetector::dark_disc(r, ungated).unwrap().detect(image);
        assert_ne!(
            by_a_part.found, whole.found,
            "a part chosen without the gate"
        );
    }

    #[test]
    fn an_unchanged_empty_frame_is_not_searched_again_but_a_new_target_is() {
        let (w, h) = (160, 120);
        let empty = |seed: usize| -> Vec<u8> {
            (0..w * h)
                .map(|k| 120 + ((k * 7919) % 41) as u8 + ((k * 31 + seed * 17) % 3) as u8)
                .collect()
        };
        let mut detector = ScanDetector::dark_disc(8.0, DetectorSettings::default()).unwrap();
        let first = empty(0);
        let (outcome, searched) = detector.scan(GreyImage::new(w, h, &first).unwrap());
        assert!(searched && outcome.found.is_none());
        // The same scene, other noise: not searched, the same outcome.
        let second = empty(1);
        let again = detector.scan(GreyImage::new(w, h, &second).unwrap());
        assert_eq!(again, (outcome, false));
        // The target appears: searched and found.
        let with_target = disc_frame(w, h, 60.2, 70.9, 8.0);
        let (found, searched) = detector.scan(GreyImage::new(w, h, &with_target).unwrap());
        assert!(searched && found.found.is_some(), "{found:?}");
        // A found target is never a reason to skip: the next frame is searched.
        let (_, searched) = detector.scan(GreyImage::new(w, h, &with_target).unwrap());
        assert!(searched);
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

//! The windowed NCC tracker of thesis 7.3: "the target is located using the
//! normalized cross correlation on the predefined window".
//!
//! Each frame the current template is matched (zero-mean NCC,
//! [`ncc`](crate::vision::ncc)) at every position whose reference point lies
//! within `search_half_window_px` of the predicted position; the best score is
//! the confidence, and its quadratic-fit vertex the sub-pixel position.
//!
//! Two templates, after Matthews, Ishikawa and Baker (2004, "The template
//! update problem"): the *anchor*, cut from the frame at acquisition and
//! never changed during a track, and the *current* one. The anchor's
//! reference point is where the track's positions come from, so its error
//! lasts the whole track. Where the target's appearance is known (the
//! detector's synthetic disc, exact-centred: [`Tracker::acquire_with_model`])
//! the model is aligned on the acquiring frame first, with the occlusion
//! parts and their strip test below, and the anchor is cut centred there:
//! an acquiring detection misplaced by a part (0.68 px in the head run)
//! does not carry over. Where it is known only from the frame
//! ([`Tracker::acquire`], a real camera's arbitrary target), the anchor is
//! cut around the acquired position and keeps that detection's error:
//! nothing in the frames says where the centre of an arbitrary patch is.
//! The current template finds the target in the window; the anchor is then
//! aligned within `anchor_half_window_px` of that match. If the two agree
//! within `drift_max_px`, the anchor's position is reported (it has no
//! accumulated error), and the current template may be re-cut there. A
//! template re-cut at its own match on every good frame would random-walk away
//! from the target by the sub-pixel error of each match (the classic drift).
//!
//! Where the target's appearance is known, the model is kept beside the
//! anchor and the anchor is re-cut from it: an anchor cut far off the image
//! centre holds the disc stretched radially by perspective (1/cos^2 of its
//! angle off the axis, 10 percent at 18 deg), and once the target is near
//! the centre it no longer looks like the target there. Its whole then
//! scores below `parts_below_whole` on a target in plain view, its occlusion
//! parts each align one edge of the narrower disc, and the reported position
//! flipped between them from frame to frame. So when the whole anchor scores
//! below `parts_below_whole`, the model is aligned too, and if it scores at
//! least that (the target is in plain view, as the model sees it) and above
//! the anchor, the anchor is cut again centred where the model puts the
//! target: the model is exact-centred, so re-anchoring on it adds no drift.
//!
//! Partial occlusion: as the scanning detector does
//! ([`scan_detector`](crate::vision::scan_detector), module doc), the anchor
//! is aligned by the whole template and by four parts of it that each leave a
//! strip on one side out; a part is used only when the whole scores below
//! `parts_below_whole` (the target is not in plain view), the part beats it by
//! `part_margin`, and the strip it leaves out does not look like the target's
//! (scores below `strip_occluded_below` where the part put it): in plain view
//! the strip holds the target's rim and the whole template, seeing both edges
//! on every axis, locates it best.
//!
//! The current template is re-cut only when the match is confident (current
//! and anchor both score at least `ncc_update_above`) *and* no longer
//! excellent (the current one below `ncc_refresh_below`): between the two the
//! target has changed its appearance while plainly being it; below, an
//! occluder or the background would be learnt. The target is lost when the
//! current template scores below `ncc_lost_below` in the window, or the
//! anchor below `anchor_lost_below` where the current template matched (a current template that
//! learnt a static background keeps matching it after the target left); the
//! tracker keeps its templates, so the caller can re-acquire or hand over to
//! the detector.
//!
//! Pure: no I/O, no clock; the caller supplies the frame and the prediction.

use crate::vision::image::{GreyImage, Rect, crop, half_size};
use crate::vision::ncc::{NccScratch, Template, TemplateError, score_map};
use crate::vision::scan_detector::{OcclusionPart, occlusion_parts};
use crate::vision::subpixel::{SubpixelScratch, refine_by_correlation};

/// Tracker settings, with their defaults.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TrackerSettings {
    /// Half-size of the search window around the predicted position, pixels
    /// (default 48: the +-48 px window of the issue, 1.5 deg of target motion
    /// per frame at 640 px over 40 deg).
    pub search_half_window_px: u32,
    /// Side of the square template cut at acquisition, pixels (default 32).
    pub template_size_px: u32,
    /// Below this score of the current template the target is lost (default 0.6).
    pub ncc_lost_below: f64,
    /// Below this score of the anchor, where the current template matched,
    /// the target is lost (default 0.68: in the ground-truth tests a target
    /// 9 percent occluded kept 0.71 or more, and the clutter a tracker
    /// followed after the target had left scored 0.61).
    pub anchor_lost_below: f64,
    /// At or above this score a match is confident enough to learn from
    /// (default 0.85).
    pub ncc_update_above: f64,
    /// A confident match below this score replaces the template (default 0.95).
    pub ncc_refresh_below: f64,
    /// Half-size of the window the anchor is aligned in around the current
    /// template's match, pixels (default 2).
    pub anchor_half_window_px: u32,
    /// The anchor and the current template agree if their matches are at
    /// most this far apart, pixels (default 2: an occluder pulls the current
    /// template's match, which learnt no occlusion parts, up to 1.4 px away
    /// in the ground-truth tests, and within 1 px the anchor was overruled
    /// there: occluded median 0.43 px against 0.19 px, measured with the
    /// detector's disc itself as the anchor).
    pub drift_max_px: f64,
    /// Search the window coarse to fine (default true): exhaustively at half
    /// resolution, then at full resolution within 3 px of the best
    /// `coarse_candidates` coarse maxima. About 13 times less work than the
    /// exhaustive full-resolution search, which `false` selects; the two give
    /// the same match unless the window holds a second peak almost as good
    /// as the target's that the coarse level ranks above it.
    pub coarse_to_fine: bool,
    /// Coarse maxima refined at full resolution (default 3).
    pub coarse_candidates: usize,
    /// Width of the strip each of the anchor's four occlusion parts leaves
    /// out, as a fraction of its side; 0: the whole anchor only (default
    /// 0.25, the scanning detector's).
    pub occlusion_strip_fraction: f64,
    /// The parts are weighed only when the whole anchor scores below this
    /// (default 0.93, the scanning detector's `parts_below_whole`).
    pub parts_below_whole: f64,
    /// A part wins only if it scores this much more than the whole (default
    /// 0.03, the scanning detector's `part_margin`).
    pub part_margin: f64,
    /// ... and only if the strip it leaves out scores below this where the
    /// part put the target (default 0.6: the strip of a target in plain
    /// view holds its rim and scores higher; an occluder over it does not
    /// look like the rim). In the ground-truth tests (tests/vision_truth.rs,
    /// the detector's disc itself as the anchor) without the test a part put
    /// a target in plain view 0.92 px off; at
    /// 0.5 it refused parts on occluded targets (occluded median 0.43 px
    /// against 0.19 px at 0.6); at 0.7 it let the 0.92 px case through
    /// again. 1: no such test.
    pub strip_occluded_below: f64,
}

impl Default for TrackerSettings {
    fn default() -> Self {
        TrackerSettings {
            search_half_window_px: 48,
            template_size_px: 32,
            ncc_lost_below: 0.6,
            anchor_lost_below: 0.68,
            ncc_update_above: 0.85,
            ncc_refresh_below: 0.95,
            anchor_half_window_px: 2,
            drift_max_px: 2.0,
            coarse_to_fine: true,
            coarse_candidates: 3,
            occlusion_strip_fraction: 0.25,
            parts_below_whole: 0.93,
            part_margin: 0.03,
            strip_occluded_below: 0.6,
        }
    }
}

/// Settings that contradict each other.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum TrackerSettingsError {
    #[error(
        "need -1 <= ncc_lost_below <= ncc_update_above <= ncc_refresh_below <= 1, found {lost}, {update}, {refresh}"
    )]
    Thresholds {
        lost: f64,
        update: f64,
        refresh: f64,
    },
    #[error("template_size_px must be at least 3, found {0}")]
    TemplateSize(u32),
    #[error(
        "need 0 <= occlusion_strip_fraction <= 0.45 and -1 <= parts_below_whole, strip_occluded_below <= 1, found {fraction}, {below}, {strip}"
    )]
    Occlusion {
        fraction: f64,
        below: f64,
        strip: f64,
    },
}

impl TrackerSettings {
    pub(crate) fn validate(&self) -> Result<(), TrackerSettingsError> {
        let (lost, update, refresh) = (
            self.ncc_lost_below,
            self.ncc_update_above,
            self.ncc_refresh_below,
        );
        if !(-1.0 <= lost
            && lost <= update
            && update <= refresh
            && refresh <= 1.0
            && (-1.0..=1.0).contains(&self.anchor_lost_below))
        {
            return Err(TrackerSettingsError::Thresholds {
                lost,
                update,
                refresh,
            });
        }
        if self.template_size_px < 3 {
            return Err(TrackerSettingsError::TemplateSize(self.template_size_px));
        }
        let (fraction, below, strip) = (
            self.occlusion_strip_fraction,
            self.parts_below_whole,
            self.strip_occluded_below,
        );
        if !((0.0..=0.45).contains(&fraction)
            && (-1.0..=1.0).contains(&below)
            && (-1.0..=1.0).contains(&strip)
            && self.part_margin.is_finite())
        {
            return Err(TrackerSettingsError::Occlusion {
                fraction,
                below,
                strip,
            });
        }
        Ok(())
    }
}

/// Where the template matched best.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Match {
    /// Sub-pixel image position of the template's reference point.
    pub x_px: f64,
    pub y_px: f64,
    /// Zero-mean NCC at the best position, in [-1, 1]: the confidence.
    pub score: f64,
}

/// What one tracking step found.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum TrackOutcome {
    /// Found with at least `ncc_lost_below`; `template_updated` when this
    /// frame replaced the template.
    Tracked {
        found: Match,
        template_updated: bool,
    },
    /// The best score in the window was below `ncc_lost_below` (`best` is
    /// `None` if the window lay outside the frame).
    Lost { best: Option<Match> },
    /// No template yet: call [`Tracker::acquire`] first.
    NotAcquired,
}

/// The drift-free model of the target: the whole template and its occlusion
/// parts.
#[derive(Debug, Clone)]
struct Anchor {
    whole: Template,
    parts: Vec<OcclusionPart>,
}

/// Where the anchor matched.
#[derive(Debug, Clone, Copy, PartialEq)]
struct AnchorMatch {
    /// The whole template's match (its score says whether the target is there).
    whole: Match,
    /// The position chosen: the whole's, or an occlusion part's (module doc).
    located: Match,
}

impl Anchor {
    fn new(whole: Template, strip_fraction: f64) -> Anchor {
        let parts = if strip_fraction > 0.0 {
            occlusion_parts(&whole, strip_fraction, 1)
        } else {
            Vec::new()
        };
        Anchor { whole, parts }
    }

    /// Aligns the anchor within `half_window_px` of `around`.
    fn align(
        &self,
        image: GreyImage<'_>,
        around: [f64; 2],
        half_window_px: f64,
        s: &TrackerSettings,
        scratch: &mut NccScratch,
    ) -> Option<AnchorMatch> {
        let whole = match_in_window(image, &self.whole, around, half_window_px, scratch)?;
        let mut located = whole;
        if whole.score < s.parts_below_whole {
            for p in &self.parts {
                let Some(m) = match_in_window(image, &p.part, around, half_window_px, scratch)
                else {
                    continue;
                };
                if m.score <= located.score.max(whole.score + s.part_margin) {
                    continue;
                }
                // The strip the part leaves out must not show the target's rim.
                let rim_seen = p.strip.as_ref().is_some_and(|strip| {
                    strip_score(image, strip, [m.x_px, m.y_px], scratch)
                        .is_none_or(|score| score >= s.strip_occluded_below)
                });
                if !rim_seen {
                    located = m;
                }
            }
        }
        Some(AnchorMatch { whole, located })
    }
}

/// The best score of `strip` with its reference point at the integer
/// positions nearest `at` (the strip's own sub-pixel fit would be meaningless).
fn strip_score(
    image: GreyImage<'_>,
    strip: &Template,
    at: [f64; 2],
    scratch: &mut NccScratch,
) -> Option<f64> {
    let positions = strip.positions_around(&image.bounds(), at, 0.5)?;
    score_map(image, strip, positions, scratch)?
        .peak()
        .map(|p| p.score)
}

#[derive(Debug, Clone)]
pub struct Tracker {
    settings: TrackerSettings,
    /// The drift-free template the positions come from; changed only at an
    /// acquisition and when the model re-anchors it (module doc).
    anchor: Option<Anchor>,
    /// The target's known appearance (`acquire_with_model`), exact-centred.
    model: Option<Anchor>,
    template: Option<Template>,
    /// The current template at half resolution, for the coarse search
    /// (`None` if it is flat at that level: the search is exhaustive then).
    coarse: Option<Template>,
    scratch: NccScratch,
}

impl Tracker {
    pub fn new(settings: TrackerSettings) -> Result<Tracker, TrackerSettingsError> {
        settings.validate()?;
        Ok(Tracker {
            settings,
            anchor: None,
            model: None,
            template: None,
            coarse: None,
            scratch: NccScratch::default(),
        })
    }

    #[cfg(test)]
    pub(crate) fn template(&self) -> Option<&Template> {
        self.template.as_ref()
    }

    /// Takes the template around the acquired sub-pixel position `at` (from
    /// the detector), as anchor and current: for a target known only from
    /// the frame (the anchor keeps the acquisition's error, module doc). An
    /// error (too close to the border, flat patch) leaves the tracker as it
    /// was.
    pub fn acquire(&mut self, image: GreyImage<'_>, at: [f64; 2]) -> Result<(), TemplateError> {
        let size = self.settings.template_size_px as usize;
        let template = Template::cut(image, at, size, size)?;
        self.set_template(template);
        Ok(())
    }

    /// Acquires a target whose appearance is known: `model` (for instance
    /// the detector's synthetic disc, its reference point the exact centre)
    /// is aligned on this frame within `anchor_half_window_px` of `at`, with
    /// its occlusion parts and their strip test, and the anchor and the
    /// current template are cut from the frame centred on where it put the
    /// target: the track keeps that refinement's error instead of the
    /// acquiring detection's. (The model itself as the anchor lost targets
    /// far off the image centre, where the disc is no longer round:
    /// tests/tracking_scenarios.rs.) An error (too close to the border, flat
    /// patch) leaves the tracker as it was.
    pub fn acquire_with_model(
        &mut self,
        image: GreyImage<'_>,
        at: [f64; 2],
        model: &Template,
    ) -> Result<(), TemplateError> {
        let s = self.settings;
        let model = Anchor::new(model.clone(), s.occlusion_strip_fraction);
        let refined = model
            .align(
                image,
                at,
                f64::from(s.anchor_half_window_px),
                &s,
                &mut self.scratch,
            )
            .map_or(at, |a| [a.located.x_px, a.located.y_px]);
        self.acquire(image, refined)?;
        self.model = Some(model);
        Ok(())
    }

    /// Uses a given template, as anchor and current (for instance the
    /// detector's synthetic disc).
    pub(crate) fn set_template(&mut self, template: Template) {
        self.model = None;
        self.anchor = Some(Anchor::new(
            template.clone(),
            self.settings.occlusion_strip_fraction,
        ));
        self.set_current(template);
    }

    fn set_current(&mut self, template: Template) {
        self.coarse = template.half_size().ok();
        self.template = Some(template);
    }

    /// Forgets the templates.
    pub(crate) fn release(&mut self) {
        self.anchor = None;
        self.model = None;
        self.template = None;
        self.coarse = None;
    }

    /// Aligns the model (if there is one) around `at` and, where it sees the
    /// target in plain view (whole score at least `parts_below_whole`) better
    /// than the anchor, cuts the anchor again centred on the model's match
    /// (module doc); the model's match is then the anchor's. `None`: the
    /// anchor stays.
    fn reanchored(&mut self, image: GreyImage<'_>, at: [f64; 2]) -> Option<AnchorMatch> {
        let s = self.settings;
        let model = self.model.as_ref()?;
        let half = f64::from(s.anchor_half_window_px);
        let m = model.align(image, at, half, &s, &mut self.scratch)?;
        if m.whole.score < s.parts_below_whole {
            return None;
        }
        let size = s.template_size_px as usize;
        let centre = [m.whole.x_px, m.whole.y_px];
        // Near the border the cut fails: the old anchor stays then.
        let whole = Template::cut(image, centre, size, size).ok()?;
        self.anchor = Some(Anchor::new(whole, s.occlusion_strip_fraction));
        Some(AnchorMatch {
            whole: m.whole,
            located: m.whole,
        })
    }

    /// Matches the templates around `predicted` (image coordinates).
    pub fn step(&mut self, image: GreyImage<'_>, predicted: [f64; 2]) -> TrackOutcome {
        let (Some(template), Some(anchor)) = (&self.template, &self.anchor) else {
            return TrackOutcome::NotAcquired;
        };
        let s = self.settings;
        let half_window_px = f64::from(s.search_half_window_px);
        let best = match (&self.coarse, s.coarse_to_fine) {
            (Some(coarse), true) => match_in_window_coarse_to_fine(
                image,
                template,
                coarse,
                predicted,
                half_window_px,
                s.coarse_candidates,
                &mut self.scratch,
            ),
            _ => match_in_window(
                image,
                template,
                predicted,
                half_window_px,
                &mut self.scratch,
            ),
        };
        let Some(current) = best.filter(|m| m.score >= s.ncc_lost_below) else {
            return TrackOutcome::Lost { best };
        };
        let anchor_match = anchor.align(
            image,
            [current.x_px, current.y_px],
            f64::from(s.anchor_half_window_px),
            &s,
            &mut self.scratch,
        );
        // The anchor is the drift-free model of the target: if it does not
        // match where the current template does, the current template has
        // locked onto what it learnt around the target (a static background
        // keeps matching after the target left), and the target is lost.
        if anchor_match.is_none_or(|a| a.whole.score < s.anchor_lost_below) {
            return TrackOutcome::Lost {
                best: Some(current),
            };
        }
        let anchor_match = match anchor_match {
            Some(a) if a.whole.score < s.parts_below_whole => Some(
                self.reanchored(image, [current.x_px, current.y_px])
                    .unwrap_or(a),
            ),
            other => other,
        };
        let anchored = anchor_match.filter(|a| {
            (a.located.x_px - current.x_px).hypot(a.located.y_px - current.y_px) <= s.drift_max_px
        });
        let found = match anchored {
            Some(a) => Match {
                score: current.score,
                ..a.located
            },
            None => current,
        };
        let mut template_updated = false;
        let confident = current.score >= s.ncc_update_above
            && anchored.is_some_and(|a| a.whole.score >= s.ncc_update_above);
        if confident && current.score < s.ncc_refresh_below {
            let size = s.template_size_px as usize;
            // Near the border the cut fails: keep the old template then.
            if let Ok(t) = Template::cut(image, [found.x_px, found.y_px], size, size) {
                self.set_current(t);
                template_updated = true;
            }
        }
        TrackOutcome::Tracked {
            found,
            template_updated,
        }
    }
}

/// The best sub-pixel match of `template` with its reference point within
/// `half_window_px` of `predicted`; `None` if no such position fits the image.
pub fn match_in_window(
    image: GreyImage<'_>,
    template: &Template,
    predicted: [f64; 2],
    half_window_px: f64,
    scratch: &mut NccScratch,
) -> Option<Match> {
    let positions = template.positions_around(&image.bounds(), predicted, half_window_px)?;
    best_match_in(image, template, positions, scratch)
}

/// The best sub-pixel match over a rectangle of top-left positions
/// (exhaustive, fast path); `None` if a position puts the template outside.
pub(crate) fn match_in_area_positions(
    image: GreyImage<'_>,
    template: &Template,
    positions: Rect,
    scratch: &mut NccScratch,
) -> Option<Match> {
    best_match_in(image, template, positions, scratch)
}

/// The best sub-pixel match over a rectangle of top-left positions.
fn best_match_in(
    image: GreyImage<'_>,
    template: &Template,
    positions: Rect,
    scratch: &mut NccScratch,
) -> Option<Match> {
    best_of(scratch.score_map(image, template, positions)?, template)
}

/// [`match_in_window`] coarse to fine: the window's pixels are halved and
/// searched exhaustively with `coarse` (the template's
/// [`half_size`](Template::half_size)); the best `candidates` coarse local
/// maxima are searched again at full resolution within 3 px (clipped to the
/// window), and the best of those is the match.
pub fn match_in_window_coarse_to_fine(
    image: GreyImage<'_>,
    template: &Template,
    coarse: &Template,
    predicted: [f64; 2],
    half_window_px: f64,
    candidates: usize,
    scratch: &mut NccScratch,
) -> Option<Match> {
    let window = template.positions_around(&image.bounds(), predicted, half_window_px)?;
    // Every pixel a position in the window reads.
    let area = Rect {
        x: window.x,
        y: window.y,
        width: window.width + template.width() - 1,
        height: window.height + template.height() - 1,
    };
    let half = half_size(crop(image, &area)?.view());
    let coarse_positions = coarse.valid_positions(&half.view().bounds())?;
    let suppress = (coarse.width().min(coarse.height()) / 4).max(1);
    let peaks = scratch
        .score_map(half.view(), coarse, coarse_positions)?
        .local_maxima(-1.0, suppress, candidates);
    let mut best: Option<Match> = None;
    for peak in peaks {
        // The coarse top-left, back on the full-resolution frame: coarse
        // pixel p averages crop pixels 2p and 2p + 1, so the template's
        // first pixel sits on crop pixel 2p.
        let top_left = [(area.x + 2 * peak.x) as f64, (area.y + 2 * peak.y) as f64];
        let Some(positions) = Rect::around(top_left, 3.0, 3.0, &window) else {
            continue;
        };
        if let Some(m) = best_match_in(image, template, positions, scratch)
            && best.is_none_or(|b| m.score > b.score)
        {
            best = Some(m);
        }
    }
    best
}

/// The straightforward tracker step: the same search with the direct NCC
/// (the oracle and the benchmarks' baseline).
pub fn match_in_window_direct(
    image: GreyImage<'_>,
    template: &Template,
    predicted: [f64; 2],
    half_window_px: f64,
) -> Option<Match> {
    let positions = template.positions_around(&image.bounds(), predicted, half_window_px)?;
    best_of(
        &crate::vision::ncc::score_map_direct(image, template, positions)?,
        template,
    )
}

/// The sub-pixel peak of a score map as a match of the template's centre
/// (the 3x3 quadratic fit, [`ScoreMap::refine`](crate::vision::ncc::ScoreMap::refine)):
/// what the tracker and the detector use.
pub(crate) fn best_of(map: &crate::vision::ncc::ScoreMap, template: &Template) -> Option<Match> {
    let peak = map.peak()?;
    let [x, y] = map.refine(&peak);
    Some(Match {
        x_px: x + template.centre()[0],
        y_px: y + template.centre()[1],
        score: peak.score,
    })
}

/// [`best_of`], the quadratic fit's vertex then refined by maximising the
/// correlation itself ([`refine_by_correlation`]: no pixel locking) where
/// the template's support allows it: what `vision match` reports.
///
/// Not the tracker's: on the simulator's frames, whose disc is sampled at
/// pixel centres only (aliased), tests/vision_truth.rs measured with it an
/// unoccluded tracking median of 0.163 px (the fit: 0.106 px) though an
/// occluded one of 0.179 px (the fit: 0.232), and a detection median of
/// 0.173 px (the fit: 0.124; docs/vision.md); the tracker and the detector
/// keep the fit.
pub fn best_of_refined(
    image: GreyImage<'_>,
    map: &crate::vision::ncc::ScoreMap,
    template: &Template,
    subpixel: &mut SubpixelScratch,
) -> Option<Match> {
    let peak = map.peak()?;
    let start = map.refine(&peak);
    let [x, y] = refine_by_correlation(image, template, start, subpixel).unwrap_or(start);
    Some(Match {
        x_px: x + template.centre()[0],
        y_px: y + template.centre()[1],
        score: peak.score,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A smooth blob image: a dark Gaussian on a ramp.
    fn blob(w: usize, h: usize, cx: f64, cy: f64) -> Vec<u8> {
        (0..w * h)
            .map(|k| {
                let (u, v) = ((k % w) as f64, (k / w) as f64);
                let r2 = (u - cx).powi(2) + (v - cy).powi(2);
                (200.0 - 150.0 * (-r2 / 30.0).exp() + 0.1 * u).round() as u8
            })
            .collect()
    }

    #[test]
    fn tracks_a_moving_blob_to_sub_pixel() {
        let mut tracker = Tracker::new(TrackerSettings {
            template_size_px: 21,
            search_half_window_px: 10,
            ..TrackerSettings::default()
        })
        .unwrap();
        let first = blob(80, 60, 30.0, 30.0);
        tracker
            .acquire(GreyImage::new(80, 60, &first).unwrap(), [30.0, 30.0])
            .unwrap();
        let moved = blob(80, 60, 34.4, 27.7);
        let outcome = tracker.step(GreyImage::new(80, 60, &moved).unwrap(), [30.0, 30.0]);
        let TrackOutcome::Tracked { found, .. } = outcome else {
            panic!("{outcome:?}")
        };
        assert!((found.x_px - 34.4).abs() < 0.1 && (found.y_px - 27.7).abs() < 0.1);
    }

    #[test]
    fn a_featureless_window_is_lost() {
        let mut tracker = Tracker::new(TrackerSettings {
            template_size_px: 21,
            search_half_window_px: 10,
            ..TrackerSettings::default()
        })
        .unwrap();
        let first = blob(80, 60, 30.0, 30.0);
        tracker
            .acquire(GreyImage::new(80, 60, &first).unwrap(), [30.0, 30.0])
            .unwrap();
        let empty: Vec<u8> = (0..80 * 60).map(|k| (100 + k % 3) as u8).collect();
        let outcome = tracker.step(GreyImage::new(80, 60, &empty).unwrap(), [30.0, 30.0]);
        assert!(matches!(outcome, TrackOutcome::Lost { .. }), "{outcome:?}");
        // The template is kept for re-acquisition.
        assert!(tracker.template().is_some());
    }

    /// A dark disc of radius 8 on a mid-grey ramp, centred at (cx, cy), each
    /// pixel its area coverage (as [`Template::dark_disc`] draws it).
    fn disc(w: usize, h: usize, cx: f64, cy: f64) -> Vec<u8> {
        const SUB: usize = 8;
        (0..w * h)
            .map(|k| {
                let (u, v) = ((k % w) as f64, (k / w) as f64);
                let mut inside = 0;
                for sy in 0..SUB {
                    for sx in 0..SUB {
                        let dx = u - 0.5 + (sx as f64 + 0.5) / SUB as f64 - cx;
                        let dy = v - 0.5 + (sy as f64 + 0.5) / SUB as f64 - cy;
                        inside += usize::from(dx * dx + dy * dy <= 64.0);
                    }
                }
                let surround = 150.0 + 0.2 * u;
                let c = inside as f64 / (SUB * SUB) as f64;
                (surround * (1.0 - c) + 20.0 * c).round() as u8
            })
            .collect()
    }

    #[test]
    fn an_acquisition_error_lasts_the_whole_track_with_a_frame_anchor_and_one_frame_with_the_model()
    {
        let (w, h) = (80, 60);
        let truth = [40.3, 29.6];
        let first = disc(w, h, truth[0], truth[1]);
        let image = GreyImage::new(w, h, &first).unwrap();
        // The acquiring detection 0.7 px off in x.
        let acquired = [truth[0] - 0.7, truth[1]];
        let settings = TrackerSettings {
            search_half_window_px: 6,
            ..TrackerSettings::default()
        };
        let model = Template::dark_disc(8.0, 23).unwrap();
        let mut from_frame = Tracker::new(settings).unwrap();
        from_frame.acquire(image, acquired).unwrap();
        let mut from_model = Tracker::new(settings).unwrap();
        from_model
            .acquire_with_model(image, acquired, &model)
            .unwrap();
        let moved = [truth[0] + 2.2, truth[1] - 1.4];
        let next = disc(w, h, moved[0], moved[1]);
        let next = GreyImage::new(w, h, &next).unwrap();
        let error = |t: &mut Tracker| match t.step(next, acquired) {
            TrackOutcome::Tracked { found, .. } => {
                (found.x_px - moved[0]).hypot(found.y_px - moved[1])
            }
            other => panic!("{other:?}"),
        };
        let (frame_error, model_error) = (error(&mut from_frame), error(&mut from_model));
        assert!((frame_error - 0.7).abs() < 0.1, "{frame_error}");
        assert!(model_error < 0.1, "{model_error}");
    }

    #[test]
    fn an_occluded_side_is_left_out_by_a_part_of_the_anchor() {
        let (w, h) = (80, 60);
        let truth = [40.3, 29.6];
        let mut pixels = disc(w, h, truth[0], truth[1]);
        // A flat grey occluder from 0.85 radii right of the centre: clear of the
        // part that leaves the right strip out (5.5 px) and of its
        // neighbours in the sub-pixel fit.
        for (k, p) in pixels.iter_mut().enumerate() {
            let (u, v) = ((k % w) as f64, (k / w) as f64);
            if u >= truth[0] + 6.8 && u <= truth[0] + 25.0 && (v - truth[1]).abs() <= 16.0 {
                *p = 90;
            }
        }
        let image = GreyImage::new(w, h, &pixels).unwrap();
        let model = Template::dark_disc(8.0, 23).unwrap();
        let error = |fraction: f64| {
            let settings = TrackerSettings {
                search_half_window_px: 6,
                occlusion_strip_fraction: fraction,
                // The whole scores above the gate on this clean frame:
                // weigh the parts whatever the whole and the strip score
                // (the gate and the strip test are measured on rendered
                // frames with noise and texture, tests/vision_truth.rs).
                parts_below_whole: 1.0,
                strip_occluded_below: 1.0,
                ..TrackerSettings::default()
            };
            let mut tracker = Tracker::new(settings).unwrap();
            tracker.set_template(model.clone());
            match tracker.step(image, truth) {
                TrackOutcome::Tracked { found, .. } => {
                    (found.x_px - truth[0]).hypot(found.y_px - truth[1])
                }
                other => panic!("{other:?}"),
            }
        };
        let (whole_only, with_parts) = (error(0.0), error(0.25));
        assert!(with_parts < 0.2, "{with_parts}");
        assert!(
            whole_only > 2.0 * with_parts,
            "{whole_only} against {with_parts}"
        );
    }

    #[test]
    fn contradictory_thresholds_are_refused() {
        let s = TrackerSettings {
            ncc_lost_below: 0.9,
            ncc_update_above: 0.8,
            ..TrackerSettings::default()
        };
        assert!(matches!(
            Tracker::new(s),
            Err(TrackerSettingsError::Thresholds { .. })
        ));
    }
}

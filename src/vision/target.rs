//! Finding and following the target frame after frame: the scanning
//! detector until the target is found, the windowed tracker from then on,
//! back to the detector when the tracker loses it (thesis 6.4: "look for the
//! target ... found -> pursuit, not found -> back to scanning").
//!
//! This is what a side's vision task runs on each frame in place of the
//! dark-disc detector: [`TargetVision::step`] takes a frame and returns the
//! [`Detection`] message (pixel, measured errors delta-psi and delta-theta
//! through the camera model with its distortion) or none.
//!
//! The tracker's window is centred on a constant-velocity prediction from the
//! last two positions. [`TargetVision::reset`]
//! forgets the target (after a saccade, when the image has jumped).
//!
//! Frames exposed while the head turns fast are not searched whole
//! ([`TargetVision::step_moving`]): the thesis does no image processing
//! during saccades (6.4: the search "at the image centre" comes after the
//! saccade), such frames are smeared on a real camera, and the whole-frame
//! search is what vision's time goes on. The windowed tracker still runs on
//! them: pursuit moves the head, and tracking is cheap. [`HeadMotion`]
//! measures the speed from the unit's pose at consecutive frames.
//!
//! Pure: no I/O, no clock.

use std::time::Duration;

use crate::messages::Detection;
use crate::vision::geometry::CameraModel;
use crate::vision::image::GreyImage;
use crate::vision::ncc::TemplateError;
use crate::vision::scan_detector::{DetectorSettings, ScanDetector};
use crate::vision::tracker::{Match, TrackOutcome, Tracker, TrackerSettings, TrackerSettingsError};

/// What the target looks like and how to look for it, with defaults.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TargetVisionSettings {
    /// Angular radius of the dark disc (thesis 7.3's black circle), degrees
    /// (default 1.5, the simulated target's).
    pub target_radius_deg: f64,
    pub detector: DetectorSettings,
    pub tracker: TrackerSettings,
    /// A frame exposed while the head turned faster than this is not
    /// searched whole, deg/s (default 20: a frame exposed over its whole
    /// 1/30 s is then smeared by 0.67 deg, under half the default target's
    /// 1.5 deg radius; scanning dwells with the head still, so faster means
    /// a saccade).
    pub scan_max_head_speed_deg_s: f64,
}

impl Default for TargetVisionSettings {
    fn default() -> Self {
        TargetVisionSettings {
            target_radius_deg: 1.5,
            detector: DetectorSettings::default(),
            tracker: TrackerSettings::default(),
            scan_max_head_speed_deg_s: 20.0,
        }
    }
}

/// The head's angular speed at a frame's exposure, from the unit's pose at
/// the last three frames.
///
/// The pose difference over a frame interval is the mean speed over it,
/// which is the speed at the interval's midpoint when the acceleration is
/// constant (the PTU-D46 moves on constant-acceleration ramps): the rates
/// at the last two midpoints, extrapolated linearly to this exposure, give
/// the speed at it, exact on a ramp. The mean alone lags half an interval:
/// the frame exposed just as the head stops would count as moving.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct HeadMotion {
    /// The last two frames' exposure times and (pan, tilt), newest last.
    last: [Option<(Duration, [f64; 2])>; 2],
}

impl HeadMotion {
    /// The speed at this frame's exposure, deg/s (the norm of the pan and
    /// tilt rates); from two frames only, the mean over their interval.
    /// `None` for the first frame, a frame without a pose (which forgets
    /// the others), or one exposed no later than the previous.
    pub fn observe(&mut self, captured: Duration, pose_deg: Option<[f64; 2]>) -> Option<f64> {
        let Some(pose) = pose_deg else {
            self.last = [None, None];
            return None;
        };
        let [older, newer] = self.last;
        let Some((t1, p1)) = newer else {
            self.last = [None, Some((captured, pose))];
            return None;
        };
        let dt1 = captured.checked_sub(t1)?.as_secs_f64();
        if dt1 <= 0.0 {
            return None;
        }
        self.last = [newer, Some((captured, pose))];
        let rate1 = [(pose[0] - p1[0]) / dt1, (pose[1] - p1[1]) / dt1];
        let Some((t0, p0)) = older else {
            return Some(rate1[0].hypot(rate1[1]));
        };
        let dt0 = t1.saturating_sub(t0).as_secs_f64();
        if dt0 <= 0.0 {
            return Some(rate1[0].hypot(rate1[1]));
        }
        let rate0 = [(p1[0] - p0[0]) / dt0, (p1[1] - p0[1]) / dt0];
        // Midpoints dt0/2 + dt1/2 apart; this exposure is dt1/2 after the last.
        let ahead = (dt1 / 2.0) / ((dt0 + dt1) / 2.0);
        let at = |axis: usize| rate1[axis] + (rate1[axis] - rate0[axis]) * ahead;
        Some(at(0).hypot(at(1)))
    }
}

#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum TargetVisionError {
    #[error("target_radius_deg must be in (0, 45), found {0}")]
    Radius(f64),
    #[error("the detector's template: {0}")]
    Template(#[from] TemplateError),
    #[error(transparent)]
    Tracker(#[from] TrackerSettingsError),
}

/// Whether the last frame was searched whole or in the tracking window.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum VisionMode {
    Scanning,
    Tracking,
    /// Not searched: exposed while the head turned too fast to scan.
    NotSearched,
}

/// What one frame gave.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct VisionStep {
    pub detection: Option<Detection>,
    /// How the frame was searched.
    pub mode: VisionMode,
    /// The best match found, target or not (for the planner's weighing).
    pub best: Option<Match>,
}

#[derive(Debug, Clone)]
pub struct TargetVision {
    model: CameraModel,
    detector: ScanDetector,
    tracker: Tracker,
    target_area_px: u32,
    /// Last position and the one before, while tracking.
    track: Option<([f64; 2], Option<[f64; 2]>)>,
    prediction: Option<[f64; 2]>,
    scan_max_head_speed_deg_s: f64,
}

impl TargetVision {
    pub fn new(
        model: CameraModel,
        settings: TargetVisionSettings,
    ) -> Result<TargetVision, TargetVisionError> {
        let r = settings.target_radius_deg;
        if !(r > 0.0 && r < 45.0) {
            return Err(TargetVisionError::Radius(r));
        }
        // The disc's radius on the image at the principal point.
        let radius_px = model.intrinsics.fx_px * r.to_radians().tan();
        let detector = ScanDetector::dark_disc(radius_px, settings.detector)?;
        let mut tracker_settings = settings.tracker;
        // The acquisition template must hold the whole disc and a rim.
        tracker_settings.template_size_px = tracker_settings
            .template_size_px
            .max(detector.template().width() as u32);
        // One model of the target, one occlusion gate: the tracker's anchor
        // is the detector's disc, weighed as the detector weighs it.
        tracker_settings.occlusion_strip_fraction = settings.detector.occlusion_strip_fraction;
        tracker_settings.parts_below_whole = settings.detector.parts_below_whole;
        tracker_settings.part_margin = settings.detector.part_margin;
        Ok(TargetVision {
            model,
            detector,
            tracker: Tracker::new(tracker_settings)?,
            target_area_px: (std::f64::consts::PI * radius_px * radius_px).round() as u32,
            track: None,
            prediction: None,
            scan_max_head_speed_deg_s: settings.scan_max_head_speed_deg_s,
        })
    }

    /// Forgets the target: the next frame is scanned whole.
    pub(crate) fn reset(&mut self) {
        self.detector.forget();
        self.track = None;
        self.prediction = None;
        self.tracker.release();
    }

    /// One frame, the head's speed unknown: searched whole if need be.
    pub fn step(&mut self, image: GreyImage<'_>) -> VisionStep {
        self.step_moving(image, None)
    }

    /// One frame exposed while the head turned at `head_speed_deg_s`: above
    /// `scan_max_head_speed_deg_s` the frame is tracked in its window if the
    /// target is held, never searched whole.
    pub fn step_moving(
        &mut self,
        image: GreyImage<'_>,
        head_speed_deg_s: Option<f64>,
    ) -> VisionStep {
        let prediction = self.prediction.take();
        if let Some((last, before)) = self.track {
            let predicted = prediction.unwrap_or(match before {
                Some(b) => [2.0 * last[0] - b[0], 2.0 * last[1] - b[1]],
                None => last,
            });
            match self.tracker.step(image, predicted) {
                TrackOutcome::Tracked { found, .. } => {
                    self.track = Some(([found.x_px, found.y_px], Some(last)));
                    return VisionStep {
                        detection: self.detection(&found),
                        mode: VisionMode::Tracking,
                        best: Some(found),
                    };
                }
                TrackOutcome::Lost { .. } | TrackOutcome::NotAcquired => {
                    // Lost: this very frame is scanned whole.
                    self.reset();
                }
            }
        }
        if head_speed_deg_s.is_some_and(|speed| speed > self.scan_max_head_speed_deg_s) {
            return VisionStep {
                detection: None,
                mode: VisionMode::NotSearched,
                best: None,
            };
        }
        let (outcome, _searched) = self.detector.scan(image);
        let detection = outcome.found.and_then(|found| {
            let at = [found.x_px, found.y_px];
            // Too near the border to cut a template: report it, scan again next frame.
            // The anchor is cut where the detector's exact-centre disc puts
            // the target on this frame (Tracker::acquire_with_model).
            let model = self.detector.template();
            if self.tracker.acquire_with_model(image, at, model).is_ok() {
                self.track = Some((at, None));
            }
            self.detection(&found)
        });
        VisionStep {
            detection,
            mode: VisionMode::Scanning,
            best: outcome.best,
        }
    }

    fn detection(&self, found: &Match) -> Option<Detection> {
        let measured = self.model.measured_errors(found.x_px, found.y_px).ok()?;
        Some(Detection {
            x_px: found.x_px,
            y_px: found.y_px,
            area_px: self.target_area_px,
            delta_psi_deg: measured.delta_psi_deg,
            delta_theta_deg: measured.delta_theta_deg,
            score: Some(found.score),
        })
    }
}

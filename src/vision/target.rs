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
//! last two positions, unless the caller gives one ([`TargetVision::predict`]:
//! the controller knows where the head moved). [`TargetVision::reset`]
//! forgets the target (after a saccade, when the image has jumped).
//!
//! Pure: no I/O, no clock.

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
}

impl Default for TargetVisionSettings {
    fn default() -> Self {
        TargetVisionSettings {
            target_radius_deg: 1.5,
            detector: DetectorSettings::default(),
            tracker: TrackerSettings::default(),
        }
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
        Ok(TargetVision {
            model,
            detector,
            tracker: Tracker::new(tracker_settings)?,
            target_area_px: (std::f64::consts::PI * radius_px * radius_px).round() as u32,
            track: None,
            prediction: None,
        })
    }

    /// Where the target should be in the next frame (image coordinates),
    /// instead of the constant-velocity guess.
    pub fn predict(&mut self, at: [f64; 2]) {
        self.prediction = Some(at);
    }

    /// Forgets the target: the next frame is scanned whole.
    pub fn reset(&mut self) {
        self.detector.forget();
        self.track = None;
        self.prediction = None;
        self.tracker.release();
    }

    pub fn step(&mut self, image: GreyImage<'_>) -> VisionStep {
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
        let (outcome, _searched) = self.detector.scan(image);
        let detection = outcome.found.and_then(|found| {
            let at = [found.x_px, found.y_px];
            // Too near the border to cut a template: report it, scan again next frame.
            if self.tracker.acquire(image, at).is_ok() {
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

//! The vision task of one side: detector over every frame it gets.
//!
//! Channel policy: frames come from a `watch` (newest only; skipped frames are
//! counted from the frame indices); measurements go to the controller on a
//! bounded `mpsc` and are never dropped: if the controller is slow, vision
//! waits, and the camera's watch absorbs the delay by skipping frames.

use tokio::sync::{mpsc, watch};
use tokio_util::sync::CancellationToken;

use crate::messages::{Detection, Frame, Measurement, SideIndex, Sighting};
use crate::vision::detector::DarkDiscDetector;
use crate::vision::image::GreyImage;
use crate::vision::target::{HeadMotion, TargetVision, VisionMode};

/// What a side's vision runs on every frame.
#[derive(Debug, Clone)]
pub(crate) enum FrameVision {
    DarkDisc(DarkDiscDetector),
    Ncc(Box<TargetVision>),
}

impl FrameVision {
    /// What vision saw in one frame; `head_speed_deg_s` is the head's speed
    /// at its exposure, if known.
    fn look(&mut self, frame: &Frame, head_speed_deg_s: Option<f64>) -> Look {
        match self {
            FrameVision::DarkDisc(d) => Look {
                detection: d.detect(frame.width, frame.height, &frame.pixels),
                searched: true,
                best_score: None,
            },
            FrameVision::Ncc(v) => {
                match GreyImage::new(frame.width as usize, frame.height as usize, &frame.pixels) {
                    Ok(image) => {
                        let step = v.step_moving(image, head_speed_deg_s);
                        Look {
                            detection: step.detection,
                            searched: step.mode != VisionMode::NotSearched,
                            best_score: step.best.map(|m| m.score),
                        }
                    }
                    Err(e) => {
                        tracing::warn!(side = frame.side, "frame refused: {e}");
                        Look {
                            detection: None,
                            searched: false,
                            best_score: None,
                        }
                    }
                }
            }
        }
    }
}

/// The detection, whether the frame was searched, the best score.
struct Look {
    detection: Option<Detection>,
    searched: bool,
    best_score: Option<f64>,
}

pub(crate) struct VisionTask {
    pub(crate) side: SideIndex,
    pub(crate) detector: FrameVision,
    pub(crate) frames: watch::Receiver<Option<Frame>>,
    pub(crate) measurements: mpsc::Sender<Measurement>,
    /// Every frame's line of sight, for the range (`vision::range_task`);
    /// never dropped, like the measurements (the range task keeps up: it
    /// does a few dozen flops per frame).
    pub(crate) sightings: Option<mpsc::Sender<Sighting>>,
    pub(crate) cancel: CancellationToken,
}

#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct VisionStats {
    pub(crate) frames_processed: u64,
    pub frames_dropped: u64,
    pub(crate) detections: u64,
}

impl VisionTask {
    pub(crate) async fn run(mut self) -> VisionStats {
        let mut stats = VisionStats::default();
        let mut next_index = 0u64;
        let mut motion = HeadMotion::default();
        loop {
            tokio::select! {
                biased;
                _ = self.cancel.cancelled() => break,
                changed = self.frames.changed() => if changed.is_err() { break },
            }
            let Some(frame) = self.frames.borrow_and_update().clone() else {
                continue;
            };
            stats.frames_dropped += frame.index.saturating_sub(next_index);
            next_index = frame.index + 1;
            let head_speed = motion.observe(frame.captured, frame.head_pose_deg);
            let Look {
                detection,
                searched,
                best_score,
            } = self.detector.look(&frame, head_speed);
            stats.frames_processed += 1;
            stats.detections += u64::from(detection.is_some());
            let measurement = Measurement {
                side: self.side,
                frame_index: frame.index,
                captured: frame.captured,
                detection,
                searched,
                best_score,
                frames_dropped: stats.frames_dropped,
            };
            if let Some(sightings) = &self.sightings {
                let sighting = Sighting {
                    side: self.side,
                    frame_index: frame.index,
                    captured: frame.captured,
                    head_pose_deg: frame.head_pose_deg,
                    measured_deg: detection.map(|d| [d.delta_psi_deg, d.delta_theta_deg]),
                };
                // The range task gone (at shutdown) is no reason to stop.
                let _ = sightings.send(sighting).await;
            }
            if self.measurements.send(measurement).await.is_err() {
                break;
            }
        }
        stats
    }
}

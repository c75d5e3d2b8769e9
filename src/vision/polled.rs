//! The camera task of a side whose frames come from a polled [`Camera`]
//! (a recording or a V4L2 device): polls it, never blocking, and publishes
//! each frame on the side's frame `watch` as the simulated camera does.
//!
//! Pacing: a backend that knows when its next frame is due (a recording)
//! is slept on until then, so a replay in virtual time delivers every frame
//! at its capture time; otherwise the camera is polled every `poll_every`.
//! A camera that fails is reported once per kind of failure (a log line,
//! not one per poll) and polled again at the backend's `retry_at`; the
//! backend does the reconnecting (`vision::v4l2`). A recording that ends is
//! reported once; the task then waits for the run to stop, so a replay
//! ends at the run's `--duration` like any other run.
//!
//! Frames carry the unit's pose at exposure: the recording's, or else the
//! newest PTU feedback (read when the frame is taken, a frame period after
//! exposure at most).

use std::sync::Arc;
use std::time::Duration;

use tokio::sync::watch;
use tokio_util::sync::CancellationToken;

use crate::clock::Clock;
use crate::messages::{Frame, PtuFeedback, SideIndex};
use crate::sim::camera_task::{CameraStats, FrameRecording};
use crate::vision::camera::{Camera, CameraPoll, CapturedFrame};

/// The unit's feedback and its degrees per position, for the frames' pose.
pub struct PoseSource {
    pub feedback: watch::Receiver<PtuFeedback>,
    pub deg_per_pos: f64,
}

impl PoseSource {
    fn pose_deg(&self) -> Option<[f64; 2]> {
        let f = self.feedback.borrow();
        f.available.then(|| {
            [
                f64::from(f.pan_pos) * self.deg_per_pos,
                f64::from(f.tilt_pos) * self.deg_per_pos,
            ]
        })
    }
}

pub struct PolledCameraTask {
    pub side: SideIndex,
    pub side_name: String,
    pub clock: Clock,
    pub camera: Box<dyn Camera + Send>,
    /// Polling interval of a backend that cannot say when its next frame is due.
    pub poll_every: Duration,
    pub pose: PoseSource,
    pub frames: watch::Sender<Option<Frame>>,
    pub recording: Option<FrameRecording>,
    /// The configured image size (`side.NAME.camera.width_px`, `height_px`):
    /// the intrinsics hold for it only, so frames of another size are refused.
    pub expected_size: (usize, usize),
    pub cancel: CancellationToken,
}

impl PolledCameraTask {
    pub async fn run(mut self) -> CameraStats {
        let mut stats = CameraStats::default();
        let mut wake_at = Duration::ZERO;
        let mut last_failure: Option<String> = None;
        let mut ended = false;
        loop {
            tokio::select! {
                biased;
                _ = self.cancel.cancelled() => break,
                _ = self.clock.sleep_until(wake_at), if !ended => {}
                // After the end of a recording: only the cancellation.
                _ = std::future::pending::<()>(), if ended => {}
            }
            let now = self.clock.now();
            match self.camera.poll(now) {
                CameraPoll::Frame(captured) => {
                    wake_at = self.camera.next_due().unwrap_or(now + self.poll_every);
                    let size = (
                        captured.image.view().width(),
                        captured.image.view().height(),
                    );
                    if size != self.expected_size {
                        let message = format!(
                            "a {}x{} frame, but side.{}.camera.width_px x height_px is {}x{} \
                             (the intrinsics are for that size): frame refused",
                            size.0,
                            size.1,
                            self.side_name,
                            self.expected_size.0,
                            self.expected_size.1
                        );
                        if last_failure.as_deref() != Some(message.as_str()) {
                            tracing::warn!(side = %self.side_name, "{message}");
                            last_failure = Some(message);
                        }
                        stats.frames_refused += 1;
                        continue;
                    }
                    last_failure = None;
                    let frame = self.frame(captured);
                    if let Some(recording) = self.recording.as_mut() {
                        recording.write(&frame);
                    }
                    self.frames.send_replace(Some(frame));
                    let camera = self.camera.stats();
                    stats.frames_captured = camera.frames + camera.dropped;
                    stats.frames_delivered += 1;
                }
                CameraPoll::Pending => {
                    wake_at = self.camera.next_due().unwrap_or(now + self.poll_every);
                }
                CameraPoll::Ended => {
                    tracing::info!(side = %self.side_name, frames = stats.frames_delivered,
                        "the recorded camera has no more frames");
                    ended = true;
                }
                CameraPoll::Unavailable { error, retry_at } => {
                    let message = error.to_string();
                    if last_failure.as_deref() != Some(message.as_str()) {
                        tracing::warn!(side = %self.side_name, "camera unavailable: {message}");
                        last_failure = Some(message);
                    }
                    wake_at = retry_at.max(now + self.poll_every).min(now + RECHECK_MAX);
                }
            }
        }
        if let Some(recording) = self.recording.as_mut() {
            recording.finish();
        }
        stats
    }

    fn frame(&self, captured: CapturedFrame) -> Frame {
        let (width, height) = (
            captured.image.view().width(),
            captured.image.view().height(),
        );
        Frame {
            side: self.side,
            index: captured.index,
            captured: captured.captured,
            width: u32::try_from(width).unwrap_or(u32::MAX),
            height: u32::try_from(height).unwrap_or(u32::MAX),
            head_pose_deg: captured.head_pose_deg.or_else(|| self.pose.pose_deg()),
            pixels: Arc::from(captured.image.into_pixels()),
            truth: None,
        }
    }
}

/// A failing camera is looked at again at least this often, whatever its
/// backoff says, so a stall that ends is noticed within a second.
const RECHECK_MAX: Duration = Duration::from_secs(1);

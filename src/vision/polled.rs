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
use crate::messages::CameraStats;
use crate::messages::{Frame, PtuFeedback, SideIndex};
use crate::vision::camera::{Camera, CameraError, CameraPoll, CapturedFrame};
use crate::vision::frame_recording::FrameRecording;

/// What a failure is, for reporting it once: a stall's message counts the
/// silent seconds, and would otherwise be logged on every poll.
fn failure_kind(error: &CameraError) -> String {
    match error {
        CameraError::Stalled { stall_after_s, .. } => {
            format!("no frame for more than {stall_after_s:.2} s (stalled)")
        }
        other => other.to_string(),
    }
}

/// The unit's feedback and its degrees per position, for the frames' pose.
pub(crate) struct PoseSource {
    pub(crate) feedback: watch::Receiver<PtuFeedback>,
    pub(crate) deg_per_pos: f64,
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

pub(crate) struct PolledCameraTask {
    pub(crate) side: SideIndex,
    pub(crate) side_name: String,
    pub(crate) clock: Clock,
    pub(crate) camera: Box<dyn Camera + Send>,
    /// Polling interval of a backend that cannot say when its next frame is due.
    pub(crate) poll_every: Duration,
    pub(crate) pose: PoseSource,
    pub(crate) frames: watch::Sender<Option<Frame>>,
    pub(crate) recording: Option<FrameRecording>,
    /// The configured image size (`side.NAME.camera.width_px`, `height_px`):
    /// the intrinsics hold for it only, so frames of another size are refused.
    pub(crate) expected_size: (usize, usize),
    pub(crate) cancel: CancellationToken,
}

impl PolledCameraTask {
    pub(crate) async fn run(mut self) -> CameraStats {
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
                    if last_failure.take().is_some() {
                        tracing::info!(side = %self.side_name, "camera delivering again");
                    }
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
                    let kind = failure_kind(&error);
                    if last_failure.as_deref() != Some(kind.as_str()) {
                        tracing::warn!(side = %self.side_name, "camera unavailable: {error}");
                        last_failure = Some(kind);
                    }
                    stats.failures += 1;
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
        }
    }
}

/// A failing camera is looked at again at least this often, whatever its
/// backoff says, so a stall that ends is noticed within a second.
const RECHECK_MAX: Duration = Duration::from_secs(1);

#[cfg(test)]
mod tests {
    use super::*;
    use crate::vision::camera::FrameStats;
    use crate::vision::image::OwnedGreyImage;

    /// Fails (stalled) until `recovers_at`, then delivers a frame per poll.
    struct Flaky {
        recovers_at: Duration,
        delivered: u64,
    }

    impl Camera for Flaky {
        fn poll(&mut self, now: Duration) -> CameraPoll {
            if now < self.recovers_at {
                return CameraPoll::Unavailable {
                    error: CameraError::Stalled {
                        silent_s: now.as_secs_f64(),
                        stall_after_s: 0.5,
                    },
                    retry_at: now + Duration::from_millis(200),
                };
            }
            self.delivered += 1;
            CameraPoll::Frame(CapturedFrame {
                index: self.delivered - 1,
                captured: now,
                image: OwnedGreyImage::new(4, 3, vec![7; 12]).expect("sized"),
                head_pose_deg: None,
            })
        }

        fn stats(&self) -> FrameStats {
            FrameStats {
                frames: self.delivered,
                ..FrameStats::default()
            }
        }
    }

    #[test]
    fn a_failing_camera_is_retried_at_its_backoff_and_frames_flow_once_it_recovers() {
        let runtime = tokio::runtime::Builder::new_current_thread()
            .enable_time()
            .start_paused(true)
            .build()
            .expect("a runtime");
        runtime.block_on(async {
            let clock = Clock::start();
            let (frames, mut received) = watch::channel(None);
            let (_feedback_tx, feedback) = watch::channel(PtuFeedback::initial(true));
            let cancel = CancellationToken::new();
            let task = PolledCameraTask {
                side: 0,
                side_name: "right".into(),
                clock,
                camera: Box::new(Flaky {
                    recovers_at: Duration::from_secs(1),
                    delivered: 0,
                }),
                poll_every: Duration::from_millis(10),
                pose: PoseSource {
                    feedback,
                    deg_per_pos: 0.05,
                },
                frames,
                recording: None,
                expected_size: (4, 3),
                cancel: cancel.clone(),
            };
            let handle = tokio::spawn(task.run());
            // Nothing while failing; the first frame once it recovers.
            received.changed().await.expect("a frame");
            let first = received.borrow_and_update().clone().expect("a frame");
            assert!(
                first.captured >= Duration::from_secs(1),
                "{:?}",
                first.captured
            );
            assert_eq!(first.head_pose_deg, Some([0.0, 0.0]), "the feedback's pose");
            clock.sleep_until(Duration::from_millis(1500)).await;
            cancel.cancel();
            let stats = handle.await.expect("the task ends");
            // Polled at the backoff's 200 ms while failing: 5 times in 1 s,
            // not every 10 ms.
            assert!((5..=6).contains(&stats.failures), "{stats:?}");
            // Then every 10 ms: about 50 frames in 0.5 s.
            assert!((45..=52).contains(&stats.frames_delivered), "{stats:?}");
        });
    }

    #[test]
    fn a_frame_of_another_size_is_refused() {
        let runtime = tokio::runtime::Builder::new_current_thread()
            .enable_time()
            .start_paused(true)
            .build()
            .expect("a runtime");
        runtime.block_on(async {
            let clock = Clock::start();
            let (frames, received) = watch::channel(None);
            let (_feedback_tx, feedback) = watch::channel(PtuFeedback::initial(true));
            let cancel = CancellationToken::new();
            let task = PolledCameraTask {
                side: 0,
                side_name: "right".into(),
                clock,
                camera: Box::new(Flaky {
                    recovers_at: Duration::ZERO,
                    delivered: 0,
                }),
                poll_every: Duration::from_millis(10),
                pose: PoseSource {
                    feedback,
                    deg_per_pos: 0.05,
                },
                frames,
                recording: None,
                expected_size: (320, 240),
                cancel: cancel.clone(),
            };
            let handle = tokio::spawn(task.run());
            clock.sleep_until(Duration::from_millis(100)).await;
            cancel.cancel();
            let stats = handle.await.expect("the task ends");
            assert_eq!(stats.frames_delivered, 0);
            assert!(stats.frames_refused >= 9, "{stats:?}");
            assert!(received.borrow().is_none());
        });
    }
}

//! The simulated camera task: one frame every `1 / frame_rate_hz`.
//!
//! Channel policy: frames go out on a `watch` channel, which keeps only the
//! newest. A vision task that falls behind skips frames instead of working on
//! stale ones; the frame index tells it how many it missed.
//!
//! The frame exposed at time t is delivered `latency_frames` frames later, as
//! on the seed's head (thesis 7.3: "the image arrives with a delay of almost
//! one time step").
//!
//! With a [`FrameRecording`], every delivered frame is also written in the
//! recorded-camera format (`chameleon run --record-frames`).

use std::collections::VecDeque;
use std::sync::Arc;
use std::time::Duration;

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use tokio::sync::watch;
use tokio_util::sync::CancellationToken;

use crate::clock::Clock;
use crate::messages::{Frame, FrameTruth, SideIndex, TargetTruth};
use crate::sim::camera::Renderer;
use crate::sim::scene::SharedScene;
use crate::vision::camera::{CameraError, RecordingWriter};

/// Writes the frames a camera delivers; the first failure is logged and
/// stops the recording (the run goes on: frames are a by-product).
#[derive(Debug)]
pub struct FrameRecording {
    writer: Option<RecordingWriter>,
    side_name: String,
}

impl FrameRecording {
    pub fn new(writer: RecordingWriter, side_name: &str) -> FrameRecording {
        FrameRecording {
            writer: Some(writer),
            side_name: side_name.to_string(),
        }
    }

    pub fn write(&mut self, frame: &Frame) {
        let Some(writer) = self.writer.as_mut() else {
            return;
        };
        let written = writer.write(
            frame.index,
            frame.captured,
            frame.head_pose_deg,
            frame.width as usize,
            frame.height as usize,
            &frame.pixels,
        );
        if let Err(e) = written {
            self.fail(&e);
        }
    }

    /// Flushes the timestamp file.
    pub fn finish(&mut self) {
        if let Some(writer) = self.writer.take() {
            if let Err(e) = writer.finish() {
                tracing::error!(side = %self.side_name, "frame recording: {e}");
            }
        }
    }

    fn fail(&mut self, e: &CameraError) {
        tracing::error!(side = %self.side_name, "frame recording stopped: {e}");
        self.writer = None;
    }
}

pub struct SimCameraTask {
    pub side: SideIndex,
    pub clock: Clock,
    pub period: Duration,
    pub latency_frames: u32,
    /// Exposure time (`sim.plant.exposure_s`): the frame timestamped at `t`
    /// was exposed over `[t - exposure, t]` (motion blur). Zero: an instant.
    pub exposure: Duration,
    pub renderer: Renderer,
    pub scene: SharedScene,
    pub seed: u64,
    pub frames: watch::Sender<Option<Frame>>,
    /// Writes every delivered frame (`--record-frames`).
    pub recording: Option<FrameRecording>,
    pub cancel: CancellationToken,
}

/// The longest time between two instants of a blurred exposure: the plant's
/// integration step is 1 ms, 2 ms keeps a 10 ms exposure at 6 renders.
const EXPOSURE_STEP: Duration = Duration::from_millis(2);

/// The instants a frame read out at `end` is rendered from: evenly over
/// `[end - exposure, end]` (not before the run's start), `end` last.
fn exposure_instants(end: Duration, exposure: Duration) -> Vec<Duration> {
    let start = end.saturating_sub(exposure);
    let span = end - start;
    if span.is_zero() {
        return vec![end];
    }
    let intervals = span.as_nanos().div_ceil(EXPOSURE_STEP.as_nanos()).max(1) as u32;
    (0..=intervals)
        .map(|i| start + span * i / intervals)
        .collect()
}

#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct CameraStats {
    pub frames_captured: u64,
    pub frames_delivered: u64,
    /// Frames of another size than the configured one (polled cameras).
    pub frames_refused: u64,
    /// Polls that found the camera failing (polled cameras).
    pub failures: u64,
}

impl SimCameraTask {
    pub async fn run(mut self) -> CameraStats {
        let mut stats = CameraStats::default();
        let mut rng = ChaCha8Rng::seed_from_u64(self.seed ^ (0x6361_6d00 + self.side as u64));
        let mut in_flight: VecDeque<Frame> = VecDeque::new();
        for index in 0u64.. {
            let exposure = self.period * u32::try_from(index).unwrap_or(u32::MAX);
            // The scene at each instant of the exposure, taken at that instant
            // (a link's motion is known up to now, never ahead).
            let mut instants = Vec::new();
            let mut cancelled = false;
            for at in exposure_instants(exposure, self.exposure) {
                tokio::select! {
                    biased;
                    _ = self.cancel.cancelled() => { cancelled = true; break; }
                    _ = self.clock.sleep_until(at) => {}
                }
                if at < exposure {
                    let truth = self.scene.lock().truth(self.side, self.clock.now());
                    instants.push((truth.pose, truth.target_direction()));
                }
            }
            if cancelled {
                break;
            }
            in_flight.push_back(self.capture(index, &mut rng, instants));
            stats.frames_captured += 1;
            if in_flight.len() > self.latency_frames as usize {
                if let Some(frame) = in_flight.pop_front() {
                    if let Some(recording) = self.recording.as_mut() {
                        recording.write(&frame);
                    }
                    self.frames.send_replace(Some(frame));
                    stats.frames_delivered += 1;
                }
            }
        }
        if let Some(recording) = self.recording.as_mut() {
            recording.finish();
        }
        stats
    }

    /// The frame read out now; `instants` are the scene's earlier instants
    /// of its exposure (none: an instantaneous exposure).
    fn capture(
        &mut self,
        index: u64,
        rng: &mut ChaCha8Rng,
        mut instants: Vec<(
            crate::vision::geometry::CameraPose,
            crate::sim::camera::TargetDirection,
        )>,
    ) -> Frame {
        let captured = self.clock.now();
        let mut pixels = Vec::new();
        let truth = {
            let mut scene = self.scene.lock();
            let truth = scene.truth(self.side, captured);
            instants.push((truth.pose, truth.target_direction()));
            self.renderer
                .render_exposure(&instants, scene.background(), rng, &mut pixels);
            truth
        };
        let target = truth.target_deg.map(|(azimuth_deg, elevation_deg)| {
            let pixel = truth
                .target_direction()
                .and_then(|d| self.renderer.intrinsics.project(&truth.pose.to_camera(&d)))
                .filter(|p| {
                    p[0] >= 0.0
                        && p[1] >= 0.0
                        && p[0] < f64::from(self.renderer.width)
                        && p[1] < f64::from(self.renderer.height)
                });
            TargetTruth {
                azimuth_deg,
                elevation_deg,
                pixel,
            }
        });
        Frame {
            side: self.side,
            index,
            captured,
            width: self.renderer.width,
            height: self.renderer.height,
            pixels: Arc::from(pixels),
            truth: Some(FrameTruth {
                pan_deg: truth.pose.pan_deg,
                tilt_deg: truth.pose.tilt_deg,
                target,
            }),
            // The simulator's pose stands for the unit's encoders.
            head_pose_deg: Some([truth.pose.pan_deg, truth.pose.tilt_deg]),
        }
    }
}

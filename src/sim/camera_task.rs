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
//!
//! What the simulator knows of each delivered frame (the head's true pose,
//! the target's direction and pixel) goes to the recorder, keyed by side and
//! frame ([`RecordSink::truth`]), never with the frame: vision and control
//! see what they would see on the real head.

use std::collections::VecDeque;
use std::sync::Arc;
use std::time::Duration;

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use tokio::sync::watch;
use tokio_util::sync::CancellationToken;

use crate::clock::Clock;
use crate::config::Config;
use crate::messages::{CameraStats, Frame, FrameTruth, SideIndex, TargetTruth};
use crate::recorder::format::FrameTruthRecord;
use crate::recorder::task::RecordSink;
use crate::sim::camera::Renderer;
use crate::sim::scene::SharedScene;
use crate::vision::frame_recording::FrameRecording;
use crate::vision::geometry::{CameraMount, Distortion, GeometryError};
use crate::vision::setup::camera_model;

pub(crate) struct SimCameraTask {
    pub(crate) side: SideIndex,
    pub(crate) side_name: String,
    pub(crate) clock: Clock,
    pub(crate) period: Duration,
    pub(crate) latency_frames: u32,
    /// Exposure time (`sim.plant.exposure_s`): the frame timestamped at `t`
    /// was exposed over `[t - exposure, t]` (motion blur). Zero: an instant.
    pub(crate) exposure: Duration,
    pub(crate) renderer: Renderer,
    pub(crate) scene: SharedScene,
    pub(crate) seed: u64,
    pub(crate) frames: watch::Sender<Option<Frame>>,
    /// Writes every delivered frame (`--record-frames`).
    pub(crate) recording: Option<FrameRecording>,
    /// Where the truth of every delivered frame goes.
    pub(crate) truth: RecordSink,
    pub(crate) cancel: CancellationToken,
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

/// What a simulated camera is built from, beyond the configuration.
pub(crate) struct SimCameraInputs {
    pub(crate) index: SideIndex,
    pub(crate) clock: Clock,
    pub(crate) scene: SharedScene,
    pub(crate) frames: watch::Sender<Option<Frame>>,
    pub(crate) recording: Option<FrameRecording>,
    pub(crate) truth: RecordSink,
    pub(crate) cancel: CancellationToken,
}

impl SimCameraTask {
    /// The simulated camera of side `inputs.index` (`camera.source = "sim"`):
    /// its renderer from the side's camera model and `[sim]`.
    pub(crate) fn from_config(
        config: &Config,
        inputs: SimCameraInputs,
    ) -> Result<SimCameraTask, GeometryError> {
        let side = &config.sides[inputs.index];
        let mut model = camera_model(&side.camera);
        let (w, h) = (side.camera.lens.width_px, side.camera.lens.height_px);
        let target = &config.sim.target;
        let noise = config.sim.camera.noise_std_grey;
        let seed = config.sim.seed;
        // The renderer draws the camera as it really sits on its unit.
        if let Some([roll_deg, pitch_deg, yaw_deg]) = side.camera.sim_mount_deg {
            model.mount = CameraMount {
                roll_deg,
                pitch_deg,
                yaw_deg,
            };
        }
        let renderer = if model.distortion == Distortion::default() && model.mount.is_identity() {
            // The pinhole path: the frames of configurations without
            // distortion stay byte-identical to what they were.
            Renderer::new(
                w,
                h,
                model.intrinsics,
                target.radius_deg,
                target.grey,
                noise,
                seed,
            )
        } else {
            Renderer::with_model(w, h, model, target.radius_deg, target.grey, noise, seed)?
        };
        Ok(SimCameraTask {
            side: inputs.index,
            side_name: side.name.clone(),
            clock: inputs.clock,
            period: Duration::from_secs_f64(1.0 / config.head.frame_rate_hz),
            latency_frames: config.sim.camera.latency_frames,
            exposure: Duration::from_secs_f64(config.sim.plant.exposure_s),
            renderer,
            scene: inputs.scene,
            seed,
            frames: inputs.frames,
            recording: inputs.recording,
            truth: inputs.truth,
            cancel: inputs.cancel,
        })
    }

    pub(crate) async fn run(mut self) -> CameraStats {
        let mut stats = CameraStats::default();
        let mut rng = ChaCha8Rng::seed_from_u64(self.seed ^ (0x6361_6d00 + self.side as u64));
        let mut in_flight: VecDeque<(Frame, FrameTruth)> = VecDeque::new();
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
                if let Some((frame, truth)) = in_flight.pop_front() {
                    if let Some(recording) = self.recording.as_mut() {
                        recording.write(&frame);
                    }
                    let truly_in_frame = truth.target.is_some_and(|t| t.pixel.is_some());
                    stats.frames_target_truly_in_frame += u64::from(truly_in_frame);
                    // Before the frame: the cycle that uses it comes after
                    // the truth in the recorder's queue.
                    self.truth.truth(FrameTruthRecord {
                        side: self.side_name.clone(),
                        frame: frame.index,
                        truth,
                    });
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
    ) -> (Frame, FrameTruth) {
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
                .and_then(|d| self.renderer.pixel_of(&truth.pose, &d))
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
                position_m: truth.target_position_m,
            }
        });
        let frame = Frame {
            side: self.side,
            index,
            captured,
            width: self.renderer.width,
            height: self.renderer.height,
            pixels: Arc::from(pixels),
            // The simulator's pose stands for the unit's encoders.
            head_pose_deg: Some([truth.pose.pan_deg, truth.pose.tilt_deg]),
        };
        let truth = FrameTruth {
            pan_deg: truth.pose.pan_deg,
            tilt_deg: truth.pose.tilt_deg,
            target,
        };
        (frame, truth)
    }
}

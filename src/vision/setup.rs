//! What the daemon's graph builds for the vision side of one camera, from
//! the configuration: the camera task of a real camera
//! (`side.NAME.camera.source`: a recording or a V4L2 device), the optional
//! frame recording of any camera (`--record-frames DIR` writes `DIR/NAME/`),
//! and the vision a side runs on every frame (`[vision]`).
//!
//! The graph calls [`camera_task`], [`frame_recording`] and [`frame_vision`].
//! The simulated camera is the simulator's (`sim::camera_task`): nothing here
//! knows of a simulated world.

use std::path::{Path, PathBuf};
use std::pin::Pin;
use std::time::Duration;

use tokio::sync::watch;
use tokio_util::sync::CancellationToken;

use crate::clock::Clock;
use crate::config::{CameraConfig, CameraSource, Config, VisionConfig, VisionDetector};
use crate::messages::{CameraStats, Frame, PtuFeedback, SideIndex};
use crate::vision::camera::{Camera, CameraError, RecordedCamera, RecordingWriter};
use crate::vision::detector::DarkDiscDetector;
use crate::vision::frame_recording::FrameRecording;
use crate::vision::geometry::{CameraModel, Distortion, Intrinsics};
use crate::vision::polled::{PolledCameraTask, PoseSource};
use crate::vision::scan_detector::DetectorSettings;
use crate::vision::target::{TargetVision, TargetVisionSettings};
use crate::vision::task::FrameVision;
use crate::vision::tracker::TrackerSettings;

/// Why a side's camera or vision could not be set up.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum SetupError {
    #[error("`side.{side}.camera.recorded_dir`: {source}")]
    Recorded { side: String, source: CameraError },
    #[error("`side.{side}.camera`: {source}")]
    V4l2 { side: String, source: CameraError },
    #[error(
        "`side.{side}.camera.source` is \"v4l2\", but this binary was built without the \
         `camera` feature (build with `cargo build --features camera`)"
    )]
    NoCameraFeature { side: String },
    #[error(
        "`side.{side}.camera.source` is \"sim\": a simulated camera needs `head.backend = \"sim\"`"
    )]
    SimulatedCamera { side: String },
    #[error("`side.{side}.camera`: the lens distortion cannot be rendered: {0}", .source)]
    Distortion {
        side: String,
        source: crate::vision::geometry::GeometryError,
    },
    #[error("--record-frames {}: {source}", .path.display())]
    RecordFrames { path: PathBuf, source: CameraError },
    #[error("`[vision]`: {0}")]
    Vision(String),
}

/// The camera model of a configured camera: its intrinsics and distortion.
pub(crate) fn camera_model(camera: &CameraConfig) -> CameraModel {
    CameraModel {
        intrinsics: Intrinsics {
            fx_px: camera.lens.fx_px,
            fy_px: camera.lens.fy_px,
            cx_px: camera.lens.cx_px,
            cy_px: camera.lens.cy_px,
        },
        distortion: Distortion {
            k1: camera.lens.k1,
            k2: camera.lens.k2,
            k3: camera.lens.k3,
            p1: camera.lens.p1,
            p2: camera.lens.p2,
        },
        mount: crate::vision::geometry::CameraMount {
            roll_deg: camera.roll_deg,
            pitch_deg: camera.pitch_deg,
            yaw_deg: camera.yaw_deg,
        },
    }
}

/// The vision a side runs on every frame.
pub(crate) fn frame_vision(
    vision: &VisionConfig,
    model: CameraModel,
) -> Result<FrameVision, SetupError> {
    Ok(match vision.detector {
        VisionDetector::DarkDisc {
            dark_threshold_grey,
            min_target_px,
        } => FrameVision::DarkDisc(DarkDiscDetector {
            dark_threshold_grey,
            min_target_px,
            intrinsics: model.intrinsics,
        }),
        VisionDetector::Ncc { target_radius_deg } => {
            let t = &vision.tracker;
            let settings = TargetVisionSettings {
                target_radius_deg,
                detector: DetectorSettings {
                    occlusion_strip_fraction: vision.occlusion_strip_fraction,
                    ..DetectorSettings::default()
                },
                tracker: TrackerSettings {
                    search_half_window_px: t.search_half_window_px,
                    template_size_px: t.template_size_px,
                    ncc_lost_below: t.ncc_lost_below,
                    anchor_lost_below: t.anchor_lost_below,
                    ncc_update_above: t.ncc_update_above,
                    ncc_refresh_below: t.ncc_refresh_below,
                    ..TrackerSettings::default()
                },
                scan_max_head_speed_deg_s: vision.scan_max_head_speed_deg_s,
            };
            FrameVision::Ncc(Box::new(
                TargetVision::new(model, settings)
                    .map_err(|e| SetupError::Vision(e.to_string()))?,
            ))
        }
    })
}

/// A camera task, whichever its source.
pub(crate) type CameraFuture = Pin<Box<dyn Future<Output = CameraStats> + Send>>;

/// What a side's camera task is built from.
pub(crate) struct CameraInputs<'a> {
    pub(crate) config: &'a Config,
    pub(crate) index: SideIndex,
    pub(crate) clock: Clock,
    /// The side's PTU feedback (the pose a real camera's frames carry).
    pub(crate) feedback: watch::Receiver<PtuFeedback>,
    pub(crate) frames: watch::Sender<Option<Frame>>,
    /// The side's frame recording ([`frame_recording`]).
    pub(crate) recording: Option<FrameRecording>,
    pub(crate) cancel: CancellationToken,
}

/// `--record-frames DIR`: side `side_name`'s frames go to `DIR/NAME/`.
pub(crate) fn frame_recording(
    side_name: &str,
    record_frames: Option<&Path>,
) -> Result<Option<FrameRecording>, SetupError> {
    match record_frames {
        Some(dir) => {
            let path = dir.join(side_name);
            let writer = RecordingWriter::create(&path)
                .map_err(|source| SetupError::RecordFrames { path, source })?;
            Ok(Some(FrameRecording::new(writer, side_name)))
        }
        None => Ok(None),
    }
}

/// How often a V4L2 camera is polled: an eighth of a frame period keeps the
/// added latency under 5 ms at 30 Hz for about 240 cheap wake-ups a second.
const V4L2_POLLS_PER_FRAME: f64 = 8.0;

/// Builds the camera task of side `inputs.index` from its `camera.source`
/// (a real camera: a recording or a V4L2 device).
pub(crate) fn camera_task(inputs: CameraInputs<'_>) -> Result<CameraFuture, SetupError> {
    let config = inputs.config;
    let side = &config.sides[inputs.index];
    let recording = inputs.recording;
    let period = Duration::from_secs_f64(1.0 / config.head.frame_rate_hz);
    let polled = |camera: Box<dyn Camera + Send>,
                  poll_every: Duration,
                  recording: Option<FrameRecording>| PolledCameraTask {
        side: inputs.index,
        side_name: side.name.clone(),
        clock: inputs.clock,
        camera,
        poll_every,
        pose: PoseSource {
            feedback: inputs.feedback.clone(),
            deg_per_pos: side.ptu.deg_per_pos(),
        },
        frames: inputs.frames.clone(),
        recording,
        expected_size: (
            side.camera.lens.width_px as usize,
            side.camera.lens.height_px as usize,
        ),
        cancel: inputs.cancel.clone(),
    };
    match &side.camera.source {
        CameraSource::Sim => Err(SetupError::SimulatedCamera {
            side: side.name.clone(),
        }),
        CameraSource::Recorded { dir } => {
            let camera =
                RecordedCamera::open(dir, period).map_err(|source| SetupError::Recorded {
                    side: side.name.clone(),
                    source,
                })?;
            tracing::info!(side = %side.name, dir = %dir.display(), frames = camera.len(),
                "recorded camera");
            // The recording says when each frame is due: the period is only
            // the fallback pace.
            Ok(Box::pin(polled(Box::new(camera), period, recording).run()))
        }
        CameraSource::V4l2(source) => v4l2_task(side, source, inputs.clock, |camera| {
            polled(camera, period.div_f64(V4L2_POLLS_PER_FRAME), recording)
        }),
    }
}

fn v4l2_task(
    side: &crate::config::SideConfig,
    source: &crate::config::V4l2Source,
    clock: Clock,
    task: impl FnOnce(Box<dyn Camera + Send>) -> PolledCameraTask,
) -> Result<CameraFuture, SetupError> {
    // The capture thread stamps frames on the std clock: the run's origin
    // on it (the wall clock: a V4L2 side makes the run go at wall speed).
    let origin = std::time::Instant::now()
        .checked_sub(clock.now())
        .unwrap_or_else(std::time::Instant::now);
    let camera = v4l2_camera(side, source, origin)?;
    Ok(Box::pin(task(camera).run()))
}

/// Opens side `side`'s V4L2 camera (`camera.source = "v4l2"`), its frames stamped
/// since `origin`; the daemon's camera task and `chameleon calibrate` take it.
#[cfg(feature = "camera")]
pub(crate) fn v4l2_camera(
    side: &crate::config::SideConfig,
    source: &crate::config::V4l2Source,
    origin: std::time::Instant,
) -> Result<Box<dyn Camera + Send>, SetupError> {
    use crate::config::{V4l2DeviceName, V4l2Format};
    use crate::vision::v4l2::{V4l2Camera, V4l2Device, V4l2PixelFormat, V4l2Settings};
    let settings = V4l2Settings {
        device: match &source.device {
            V4l2DeviceName::Index(i) => V4l2Device::Index(*i),
            V4l2DeviceName::Path(p) => V4l2Device::Path(p.clone()),
        },
        width_px: side.camera.lens.width_px,
        height_px: side.camera.lens.height_px,
        frame_rate_hz: source.frame_rate_hz,
        pixel_format: match source.pixel_format {
            V4l2Format::Yuyv => V4l2PixelFormat::Yuyv,
            V4l2Format::Mjpeg => V4l2PixelFormat::Mjpeg,
            V4l2Format::Grey => V4l2PixelFormat::Grey,
        },
        ..V4l2Settings::default()
    };
    let camera = V4l2Camera::start(settings, origin).map_err(|source| SetupError::V4l2 {
        side: side.name.clone(),
        source,
    })?;
    Ok(Box::new(camera))
}

#[cfg(not(feature = "camera"))]
pub(crate) fn v4l2_camera(
    side: &crate::config::SideConfig,
    _source: &crate::config::V4l2Source,
    _origin: std::time::Instant,
) -> Result<Box<dyn Camera + Send>, SetupError> {
    // The configuration refuses "v4l2" in such a binary already; this is for
    // a `Config` built in code.
    Err(SetupError::NoCameraFeature {
        side: side.name.clone(),
    })
}

/// Whether a side's camera needs the wall clock (a real device does).
pub(crate) fn needs_wall_clock(config: &Config) -> bool {
    config
        .sides
        .iter()
        .any(|s| matches!(s.camera.source, CameraSource::V4l2(_)))
}

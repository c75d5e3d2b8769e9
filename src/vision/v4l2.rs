//! V4L2 cameras through nokhwa (cargo feature `camera`; needs libclang to
//! build).
//!
//! The device runs on the capture thread of
//! [`capture_thread`](crate::vision::capture_thread) (its module doc says how
//! failures, stalls and drops are handled, never blocking the control loop);
//! this module opens it through nokhwa, asks for the configured format and
//! converts every frame to 8-bit grey.

#[cfg(test)]
use std::sync::Arc;
#[cfg(test)]
use std::sync::atomic::AtomicBool;
use std::time::{Duration, Instant};

use nokhwa::pixel_format::LumaFormat;
use nokhwa::utils::{
    CameraFormat, CameraIndex, FrameFormat, RequestedFormat, RequestedFormatType, Resolution,
};

use crate::vision::camera::{Camera, CameraError, CameraPoll, FrameStats};
use crate::vision::capture_thread::{CaptureDevice, CaptureTiming, DeviceOpener, ThreadedCamera};
use crate::vision::image::OwnedGreyImage;

/// Which device.
#[derive(Debug, Clone, PartialEq, Eq)]
pub(crate) enum V4l2Device {
    /// `/dev/videoN`.
    Index(u32),
    /// A device path or name as nokhwa takes it.
    Path(String),
}

/// The pixel format asked of the driver (frames are converted to grey).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum V4l2PixelFormat {
    Mjpeg,
    Yuyv,
    Grey,
}

/// V4L2 settings, with their defaults.
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct V4l2Settings {
    /// Default `/dev/video0`.
    pub(crate) device: V4l2Device,
    /// Default 640 x 480.
    pub(crate) width_px: u32,
    pub(crate) height_px: u32,
    /// Default 30.
    pub(crate) frame_rate_hz: u32,
    /// Default YUYV (uncompressed: no JPEG decoding per frame).
    pub(crate) pixel_format: V4l2PixelFormat,
    /// No frame for this long is a stall (default 0.5 s, 15 frame periods).
    pub(crate) stall_after_s: f64,
    /// First reconnection delay, doubling up to the maximum (defaults 0.2 s, 5 s).
    pub(crate) retry_initial_s: f64,
    pub(crate) retry_max_s: f64,
}

impl Default for V4l2Settings {
    fn default() -> Self {
        V4l2Settings {
            device: V4l2Device::Index(0),
            width_px: 640,
            height_px: 480,
            frame_rate_hz: 30,
            pixel_format: V4l2PixelFormat::Yuyv,
            stall_after_s: 0.5,
            retry_initial_s: 0.2,
            retry_max_s: 5.0,
        }
    }
}

/// A V4L2 camera polled without blocking (see the module doc).
pub(crate) struct V4l2Camera(ThreadedCamera);

impl V4l2Camera {
    /// Starts the capture thread. `origin` is the instant the caller's
    /// timeline starts (frames are stamped and `poll`'s `now` measured from it).
    pub(crate) fn start(
        settings: V4l2Settings,
        origin: Instant,
    ) -> Result<V4l2Camera, CameraError> {
        let timing = CaptureTiming {
            frame_period: Duration::from_secs_f64(1.0 / f64::from(settings.frame_rate_hz.max(1))),
            stall_after: Duration::from_secs_f64(settings.stall_after_s.max(0.0)),
            retry_initial: Duration::from_secs_f64(settings.retry_initial_s.max(0.0)),
            retry_max: Duration::from_secs_f64(settings.retry_max_s.max(0.0)),
        };
        ThreadedCamera::start("v4l2", NokhwaOpener(settings), timing, origin).map(V4l2Camera)
    }

    /// Whether the capture thread has ended (after a drop it has, unless the
    /// driver held it longer than
    /// [`JOIN_WAIT`](crate::vision::capture_thread::JOIN_WAIT)).
    #[cfg(test)]
    pub(crate) fn ended_flag(&self) -> Arc<AtomicBool> {
        self.0.ended_flag()
    }
}

impl Camera for V4l2Camera {
    fn poll(&mut self, now: Duration) -> CameraPoll {
        self.0.poll(now)
    }

    fn stats(&self) -> FrameStats {
        self.0.stats()
    }
}

fn requested(settings: &V4l2Settings) -> RequestedFormat<'static> {
    let format = match settings.pixel_format {
        V4l2PixelFormat::Mjpeg => FrameFormat::MJPEG,
        V4l2PixelFormat::Yuyv => FrameFormat::YUYV,
        V4l2PixelFormat::Grey => FrameFormat::GRAY,
    };
    let wanted = CameraFormat::new(
        Resolution::new(settings.width_px, settings.height_px),
        format,
        settings.frame_rate_hz,
    );
    RequestedFormat::new::<LumaFormat>(RequestedFormatType::Closest(wanted))
}

/// Opens the configured device through nokhwa, on the capture thread.
struct NokhwaOpener(V4l2Settings);

impl DeviceOpener for NokhwaOpener {
    fn open(&mut self) -> Result<Box<dyn CaptureDevice>, String> {
        let settings = &self.0;
        let device = match &settings.device {
            V4l2Device::Index(i) => CameraIndex::Index(*i),
            V4l2Device::Path(p) => CameraIndex::String(p.clone()),
        };
        let mut camera = nokhwa::Camera::new(device, requested(settings))
            .map_err(|e| format!("cannot open {:?}: {e}", settings.device))?;
        camera
            .open_stream()
            .map_err(|e| format!("cannot start streaming {:?}: {e}", settings.device))?;
        Ok(Box::new(NokhwaDevice(camera)))
    }
}

/// A streaming nokhwa camera (not `Send`: it lives on the capture thread).
struct NokhwaDevice(nokhwa::Camera);

impl CaptureDevice for NokhwaDevice {
    fn next_frame(&mut self) -> Result<(Instant, OwnedGreyImage), String> {
        let buffer = self.0.frame().map_err(|e| format!("frame: {e}"))?;
        let returned = Instant::now();
        let grey = buffer
            .decode_image::<LumaFormat>()
            .map_err(|e| format!("cannot convert a frame to grey: {e}"))?;
        let (w, h) = (grey.width() as usize, grey.height() as usize);
        let image = OwnedGreyImage::new(w, h, grey.into_raw()).map_err(|e| e.to_string())?;
        Ok((returned, image))
    }

    fn stop(&mut self) {
        // Best effort: the device is released when the camera drops anyway.
        let _ = self.0.stop_stream();
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::sync::atomic::Ordering;

    #[test]
    fn a_missing_device_is_reported_without_blocking_and_retried_later() {
        let origin = Instant::now();
        let settings = V4l2Settings {
            device: V4l2Device::Path("/dev/chameleon-no-such-video".into()),
            ..V4l2Settings::default()
        };
        let mut camera = V4l2Camera::start(settings, origin).unwrap();
        // Poll as a control loop would, until the thread's report arrives.
        let reported = (0..500).find_map(|_| match camera.poll(origin.elapsed()) {
            CameraPoll::Unavailable { error, retry_at } => Some((error, retry_at)),
            CameraPoll::Frame(_) => panic!("a frame from a device that does not exist"),
            _ => {
                std::thread::sleep(Duration::from_millis(10));
                None
            }
        });
        let (error, retry_at) = reported.expect("the failure is reported");
        assert!(
            error.to_string().contains("chameleon-no-such-video"),
            "{error}"
        );
        assert!(retry_at > Duration::ZERO);
        assert_eq!(camera.stats().frames, 0);
        // The thread now waits out its backoff: a drop wakes and joins it.
        let ended = camera.ended_flag();
        assert!(!ended.load(Ordering::Acquire));
        let dropped = Instant::now();
        drop(camera);
        assert!(
            ended.load(Ordering::Acquire),
            "the capture thread still runs"
        );
        assert!(dropped.elapsed() < Duration::from_millis(500));
    }
}

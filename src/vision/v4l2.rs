//! V4L2 cameras through nokhwa (cargo feature `camera`; needs libclang to
//! build).
//!
//! A capture thread owns the device (nokhwa's camera is not `Send`, and its
//! `frame()` blocks until the driver delivers): it opens the device, converts
//! every frame to 8-bit grey, stamps it with the time it was returned
//! (`Instant` since the `origin` the caller gave, so on the caller's
//! timeline), and offers it on a channel of two. [`V4l2Camera::poll`] only
//! `try_recv`s: it never blocks the control loop. A full channel drops the
//! frame (counted downstream from the index gap).
//!
//! Failures: a device that cannot be opened or errors while streaming is
//! reported (`Unavailable`, with the time of the next attempt) and reopened
//! by the thread after an exponential [`Backoff`]. A device that stops
//! delivering without an error (a stall, or unplugged mid-`frame()`) is
//! reported by the [`StallWatch`] on the polling side; the thread cannot
//! interrupt a blocked `frame()` and reopens when the driver returns an error.
//! On drop the thread is told to stop and joined: a thread waiting out its
//! backoff wakes at once; one streaming ends after its current `frame()`
//! (a frame period). Only a driver blocked in `frame()` for longer than
//! [`JOIN_WAIT`] is left behind, with a warning: a thread cannot be
//! interrupted inside a system call.

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc::{
    Receiver, RecvTimeoutError, SyncSender, TryRecvError, TrySendError, sync_channel,
};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use nokhwa::pixel_format::LumaFormat;
use nokhwa::utils::{
    CameraFormat, CameraIndex, FrameFormat, RequestedFormat, RequestedFormatType, Resolution,
};

use crate::vision::camera::{
    Backoff, Camera, CameraError, CameraPoll, CapturedFrame, FrameCounter, FrameStats, StallWatch,
};
use crate::vision::image::OwnedGreyImage;

/// Which device.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum V4l2Device {
    /// `/dev/videoN`.
    Index(u32),
    /// A device path or name as nokhwa takes it.
    Path(String),
}

/// The pixel format asked of the driver (frames are converted to grey).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum V4l2PixelFormat {
    Mjpeg,
    Yuyv,
    Grey,
}

/// V4L2 settings, with their defaults.
#[derive(Debug, Clone, PartialEq)]
pub struct V4l2Settings {
    /// Default `/dev/video0`.
    pub device: V4l2Device,
    /// Default 640 x 480.
    pub width_px: u32,
    pub height_px: u32,
    /// Default 30.
    pub frame_rate_hz: u32,
    /// Default YUYV (uncompressed: no JPEG decoding per frame).
    pub pixel_format: V4l2PixelFormat,
    /// No frame for this long is a stall (default 0.5 s, 15 frame periods).
    pub stall_after_s: f64,
    /// First reconnection delay, doubling up to the maximum (defaults 0.2 s, 5 s).
    pub retry_initial_s: f64,
    pub retry_max_s: f64,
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

enum Event {
    Frame(CapturedFrame),
    Failed { message: String, retry_at: Duration },
}

/// How long dropping a camera waits for its capture thread to end.
pub const JOIN_WAIT: Duration = Duration::from_secs(2);

/// Tells the capture thread to stop: dropped (disconnected) or sent to.
type StopSignal = Receiver<()>;

/// True while a stop was asked for (a sent message or a dropped sender).
fn stop_asked(stop: &StopSignal) -> bool {
    !matches!(stop.try_recv(), Err(TryRecvError::Empty))
}

/// Sets its flag when the capture thread ends, however it ends.
struct EndedFlag(Arc<AtomicBool>);

impl Drop for EndedFlag {
    fn drop(&mut self) {
        self.0.store(true, Ordering::Release);
    }
}

/// A V4L2 camera polled without blocking (see the module doc).
pub struct V4l2Camera {
    events: Receiver<Event>,
    /// Dropping it tells the thread to stop.
    stop: Option<SyncSender<()>>,
    thread: Option<JoinHandle<()>>,
    /// Set by the thread as it ends.
    ended: Arc<AtomicBool>,
    counter: FrameCounter,
    stall: StallWatch,
    /// Time of the reconnection the thread announced, while it is failing.
    retry_at: Option<Duration>,
}

impl V4l2Camera {
    /// Starts the capture thread. `origin` is the instant the caller's
    /// timeline starts (frames are stamped and `poll`'s `now` measured from it).
    pub fn start(settings: V4l2Settings, origin: Instant) -> Result<V4l2Camera, CameraError> {
        let (tx, events) = sync_channel(2);
        let (stop, stop_rx) = sync_channel(1);
        let ended = Arc::new(AtomicBool::new(false));
        let period = Duration::from_secs_f64(1.0 / f64::from(settings.frame_rate_hz.max(1)));
        let stall_after = Duration::from_secs_f64(settings.stall_after_s.max(0.0));
        let flag = EndedFlag(Arc::clone(&ended));
        let thread = std::thread::Builder::new()
            .name("v4l2-capture".into())
            .spawn(move || {
                let _flag = flag;
                capture_loop(&settings, origin, &tx, &stop_rx);
            })
            .map_err(|source| CameraError::Io {
                path: "v4l2-capture thread".into(),
                source,
            })?;
        Ok(V4l2Camera {
            events,
            stop: Some(stop),
            thread: Some(thread),
            ended,
            counter: FrameCounter::new(period, period / 2),
            stall: StallWatch::new(stall_after, origin.elapsed()),
            retry_at: None,
        })
    }
}

impl Camera for V4l2Camera {
    fn poll(&mut self, now: Duration) -> CameraPoll {
        // The newest frame wins: older ones still queued are dropped here.
        let mut newest = None;
        loop {
            match self.events.try_recv() {
                Ok(Event::Frame(frame)) => newest = Some(frame),
                Ok(Event::Failed { message, retry_at }) => {
                    self.retry_at = Some(retry_at);
                    return CameraPoll::Unavailable {
                        error: CameraError::Io {
                            path: "v4l2".into(),
                            source: std::io::Error::other(message),
                        },
                        retry_at,
                    };
                }
                Err(TryRecvError::Empty) => break,
                Err(TryRecvError::Disconnected) => {
                    return CameraPoll::Unavailable {
                        error: CameraError::Io {
                            path: "v4l2".into(),
                            source: std::io::Error::other("the capture thread ended"),
                        },
                        retry_at: Duration::MAX,
                    };
                }
            }
        }
        if let Some(frame) = newest {
            self.retry_at = None;
            self.stall.frame_at(now);
            self.counter.observe(frame.index, frame.captured);
            return CameraPoll::Frame(frame);
        }
        match self.stall.check(now) {
            Ok(()) => CameraPoll::Pending,
            Err(error) => CameraPoll::Unavailable {
                error,
                retry_at: self.retry_at.unwrap_or(now),
            },
        }
    }

    fn stats(&self) -> FrameStats {
        self.counter.stats()
    }
}

impl V4l2Camera {
    /// Whether the capture thread has ended (after a drop it has, unless the
    /// driver held it longer than [`JOIN_WAIT`]).
    pub fn ended_flag(&self) -> Arc<AtomicBool> {
        Arc::clone(&self.ended)
    }
}

impl Drop for V4l2Camera {
    fn drop(&mut self) {
        // Disconnecting the stop channel wakes a thread waiting out a backoff.
        drop(self.stop.take());
        let Some(thread) = self.thread.take() else {
            return;
        };
        let asked = Instant::now();
        while !thread.is_finished() && asked.elapsed() < JOIN_WAIT {
            // Frames still queued would not stop it; the thread exits at its
            // next check of the stop channel.
            while self.events.try_recv().is_ok() {}
            std::thread::sleep(Duration::from_millis(1));
        }
        if thread.is_finished() {
            if thread.join().is_err() {
                tracing::warn!("the V4L2 capture thread panicked");
            }
        } else {
            tracing::warn!(
                "the V4L2 capture thread is blocked in the driver after {:.1} s; left to end \
                 when the driver returns",
                JOIN_WAIT.as_secs_f64()
            );
        }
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

/// The capture thread: open, stream, reopen after a backoff on failure.
fn capture_loop(
    settings: &V4l2Settings,
    origin: Instant,
    tx: &SyncSender<Event>,
    stop: &StopSignal,
) {
    let mut backoff = Backoff::new(
        Duration::from_secs_f64(settings.retry_initial_s.max(0.0)),
        Duration::from_secs_f64(settings.retry_max_s.max(0.0)),
    );
    let mut index = 0u64;
    while !stop_asked(stop) {
        let error = match stream(settings, origin, tx, stop, &mut index, &mut backoff) {
            Ok(()) => return, // stopped, or the receiver is gone
            Err(message) => message,
        };
        let now = origin.elapsed();
        let retry_at = backoff.failed(now);
        if tx
            .try_send(Event::Failed {
                message: error,
                retry_at,
            })
            .is_err_and(|e| matches!(e, TrySendError::Disconnected(_)))
        {
            return;
        }
        // The backoff, cut short by a stop.
        match stop.recv_timeout(retry_at.saturating_sub(now)) {
            Err(RecvTimeoutError::Timeout) => {}
            Ok(()) | Err(RecvTimeoutError::Disconnected) => return,
        }
    }
}

/// Opens the device and streams until an error (returned as text), a stop,
/// or the receiver going away (both `Ok`).
fn stream(
    settings: &V4l2Settings,
    origin: Instant,
    tx: &SyncSender<Event>,
    stop: &StopSignal,
    index: &mut u64,
    backoff: &mut Backoff,
) -> Result<(), String> {
    let device = match &settings.device {
        V4l2Device::Index(i) => CameraIndex::Index(*i),
        V4l2Device::Path(p) => CameraIndex::String(p.clone()),
    };
    let mut camera = nokhwa::Camera::new(device, requested(settings))
        .map_err(|e| format!("cannot open {:?}: {e}", settings.device))?;
    camera
        .open_stream()
        .map_err(|e| format!("cannot start streaming {:?}: {e}", settings.device))?;
    backoff.succeeded();
    while !stop_asked(stop) {
        let buffer = camera.frame().map_err(|e| format!("frame: {e}"))?;
        let captured = origin.elapsed();
        let grey = buffer
            .decode_image::<LumaFormat>()
            .map_err(|e| format!("cannot convert a frame to grey: {e}"))?;
        let (w, h) = (grey.width() as usize, grey.height() as usize);
        let image = OwnedGreyImage::new(w, h, grey.into_raw()).map_err(|e| e.to_string())?;
        let frame = CapturedFrame {
            index: *index,
            captured,
            image,
            // The polling side knows the unit's pose (its feedback).
            head_pose_deg: None,
        };
        *index += 1;
        match tx.try_send(Event::Frame(frame)) {
            Ok(()) | Err(TrySendError::Full(_)) => {}
            Err(TrySendError::Disconnected(_)) => return Ok(()),
        }
    }
    // Best effort: the device is released when `camera` drops anyway.
    let _ = camera.stop_stream();
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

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

//! A camera behind a blocking driver, polled without blocking: the capture
//! thread of the V4L2 backend (`vision::v4l2`, cargo feature `camera`), over
//! a device trait so that its failure handling runs, and is tested, in the
//! default build with a fake device.
//!
//! A capture thread owns the device (nokhwa's camera is not `Send`, and its
//! `frame()` blocks until the driver delivers): it opens the device through
//! a [`DeviceOpener`], stamps every frame with the instant the driver
//! returned it (on the caller's timeline: since the `origin` it gave), and
//! offers it on a channel of two. [`ThreadedCamera::poll`] only `try_recv`s:
//! it never blocks the control loop. A full channel drops the frame
//! (counted downstream from the index gap).
//!
//! Failures: a device that cannot be opened or errors while streaming is
//! reported (`Unavailable`, with the time of the next attempt) and reopened
//! by the thread after an exponential [`Backoff`]. A device that stops
//! delivering without an error (a stall, or unplugged mid-frame) is reported
//! by the [`StallWatch`] on the polling side; the thread cannot interrupt a
//! blocked driver call and reopens when the driver returns an error. On drop
//! the thread is told to stop and joined: a thread waiting out its backoff
//! wakes at once; one streaming ends after its current frame (a frame
//! period). Only a driver blocked for longer than [`JOIN_WAIT`] is left
//! behind, with a warning: a thread cannot be interrupted inside a system
//! call.

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc::{
    Receiver, RecvTimeoutError, SyncSender, TryRecvError, TrySendError, sync_channel,
};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use crate::vision::camera::{
    Backoff, Camera, CameraError, CameraPoll, CapturedFrame, FrameCounter, FrameStats, StallWatch,
};
use crate::vision::image::OwnedGreyImage;

/// An open device streaming frames; used on the capture thread only.
pub(crate) trait CaptureDevice {
    /// Blocks until the driver delivers the next frame: the instant it
    /// returned it and the frame in grey; an error (as text) ends the stream.
    fn next_frame(&mut self) -> Result<(Instant, OwnedGreyImage), String>;

    /// Stops streaming (best effort: the device is released when dropped).
    fn stop(&mut self) {}
}

/// Opens the device, on the capture thread, as often as it fails.
pub(crate) trait DeviceOpener: Send + 'static {
    fn open(&mut self) -> Result<Box<dyn CaptureDevice>, String>;
}

/// The capture thread's timing.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct CaptureTiming {
    /// The device's frame period (late frames are counted against it).
    pub(crate) frame_period: Duration,
    /// No frame for this long is a stall.
    pub(crate) stall_after: Duration,
    /// First reconnection delay, doubling up to `retry_max`.
    pub(crate) retry_initial: Duration,
    pub(crate) retry_max: Duration,
}

/// How long dropping a camera waits for its capture thread to end.
pub(crate) const JOIN_WAIT: Duration = Duration::from_secs(2);

enum Event {
    Frame(CapturedFrame),
    Failed { message: String, retry_at: Duration },
}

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

/// A camera whose device runs on its own thread, polled without blocking
/// (see the module doc).
pub(crate) struct ThreadedCamera {
    /// Names the camera in its errors (`"v4l2"`).
    name: String,
    events: Receiver<Event>,
    /// Dropping it tells the thread to stop.
    stop: Option<SyncSender<()>>,
    thread: Option<JoinHandle<()>>,
    /// Set by the thread as it ends.
    #[cfg(test)]
    ended: Arc<AtomicBool>,
    counter: FrameCounter,
    stall: StallWatch,
    /// Time of the reconnection the thread announced, while it is failing.
    retry_at: Option<Duration>,
}

impl ThreadedCamera {
    /// Starts the capture thread. `origin` is the instant the caller's
    /// timeline starts (frames are stamped and `poll`'s `now` measured from it).
    pub(crate) fn start(
        name: &str,
        opener: impl DeviceOpener,
        timing: CaptureTiming,
        origin: Instant,
    ) -> Result<ThreadedCamera, CameraError> {
        let (tx, events) = sync_channel(2);
        let (stop, stop_rx) = sync_channel(1);
        let ended = Arc::new(AtomicBool::new(false));
        let flag = EndedFlag(Arc::clone(&ended));
        let mut opener = opener;
        let thread = std::thread::Builder::new()
            .name(format!("{name}-capture"))
            .spawn(move || {
                let _flag = flag;
                capture_loop(&mut opener, &timing, origin, &tx, &stop_rx);
            })
            .map_err(|source| CameraError::Io {
                path: format!("{name}-capture thread").into(),
                source,
            })?;
        Ok(ThreadedCamera {
            name: name.to_string(),
            events,
            stop: Some(stop),
            thread: Some(thread),
            #[cfg(test)]
            ended,
            counter: FrameCounter::new(timing.frame_period, timing.frame_period / 2),
            stall: StallWatch::new(timing.stall_after, origin.elapsed()),
            retry_at: None,
        })
    }

    /// Whether the capture thread has ended (after a drop it has, unless the
    /// driver held it longer than [`JOIN_WAIT`]).
    #[cfg(test)]
    pub(crate) fn ended_flag(&self) -> Arc<AtomicBool> {
        Arc::clone(&self.ended)
    }

    fn error(&self, message: String) -> CameraError {
        CameraError::Io {
            path: self.name.clone().into(),
            source: std::io::Error::other(message),
        }
    }
}

impl Camera for ThreadedCamera {
    fn poll(&mut self, now: Duration) -> CameraPoll {
        // The newest frame wins: older ones still queued are dropped here.
        let mut newest = None;
        loop {
            match self.events.try_recv() {
                Ok(Event::Frame(frame)) => newest = Some(frame),
                Ok(Event::Failed { message, retry_at }) => {
                    self.retry_at = Some(retry_at);
                    return CameraPoll::Unavailable {
                        error: self.error(message),
                        retry_at,
                    };
                }
                Err(TryRecvError::Empty) => break,
                Err(TryRecvError::Disconnected) => {
                    return CameraPoll::Unavailable {
                        error: self.error("the capture thread ended".into()),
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

impl Drop for ThreadedCamera {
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
                tracing::warn!("the {} capture thread panicked", self.name);
            }
        } else {
            tracing::warn!(
                "the {} capture thread is blocked in the driver after {:.1} s; left to end \
                 when the driver returns",
                self.name,
                JOIN_WAIT.as_secs_f64()
            );
        }
    }
}

/// The capture thread: open, stream, reopen after a backoff on failure.
fn capture_loop(
    opener: &mut dyn DeviceOpener,
    timing: &CaptureTiming,
    origin: Instant,
    tx: &SyncSender<Event>,
    stop: &StopSignal,
) {
    let mut backoff = Backoff::new(timing.retry_initial, timing.retry_max);
    let mut index = 0u64;
    while !stop_asked(stop) {
        let error = match stream(opener, origin, tx, stop, &mut index, &mut backoff) {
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
    opener: &mut dyn DeviceOpener,
    origin: Instant,
    tx: &SyncSender<Event>,
    stop: &StopSignal,
    index: &mut u64,
    backoff: &mut Backoff,
) -> Result<(), String> {
    let mut device = opener.open()?;
    backoff.succeeded();
    while !stop_asked(stop) {
        let (returned, image) = device.next_frame()?;
        let frame = CapturedFrame {
            index: *index,
            captured: returned.saturating_duration_since(origin),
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
    device.stop();
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::sync::Mutex;

    /// What one opening of the fake device does.
    #[derive(Debug, Clone, Copy)]
    enum Opening {
        /// The device cannot be opened.
        Fails,
        /// `frames` frames one `period` apart, then `stall` without a frame,
        /// then an error (unplugged).
        Streams {
            frames: u32,
            period: Duration,
            stall: Duration,
        },
    }

    /// A device that follows a script of openings; the last one repeats.
    #[derive(Clone)]
    struct FakeOpener {
        script: Vec<Opening>,
        /// Openings attempted so far.
        attempts: Arc<Mutex<usize>>,
    }

    struct FakeDevice {
        left: u32,
        period: Duration,
        stall: Duration,
    }

    impl CaptureDevice for FakeDevice {
        fn next_frame(&mut self) -> Result<(Instant, OwnedGreyImage), String> {
            if self.left == 0 {
                std::thread::sleep(self.stall);
                return Err("fake device unplugged".into());
            }
            self.left -= 1;
            std::thread::sleep(self.period);
            let image = OwnedGreyImage::new(4, 3, vec![7; 12]).map_err(|e| e.to_string())?;
            Ok((Instant::now(), image))
        }
    }

    impl DeviceOpener for FakeOpener {
        fn open(&mut self) -> Result<Box<dyn CaptureDevice>, String> {
            let mut attempts = self.attempts.lock().map_err(|e| e.to_string())?;
            let k = (*attempts).min(self.script.len() - 1);
            *attempts += 1;
            match self.script[k] {
                Opening::Fails => Err("fake device: no such device".into()),
                Opening::Streams {
                    frames,
                    period,
                    stall,
                } => Ok(Box::new(FakeDevice {
                    left: frames,
                    period,
                    stall,
                })),
            }
        }
    }

    fn ms(v: u64) -> Duration {
        Duration::from_millis(v)
    }

    fn timing(stall_after: Duration) -> CaptureTiming {
        CaptureTiming {
            frame_period: ms(5),
            stall_after,
            retry_initial: ms(20),
            retry_max: ms(80),
        }
    }

    /// What polling every millisecond for `for_how_long` saw, in order:
    /// 'F' a frame, 'S' a stall, 'U' a failure report (with its retry time),
    /// and the longest a poll took.
    /// Polls until `enough` holds of what was seen (or a cap that only a hung thread
    /// reaches): the test waits for the events, not for a time a loaded machine may need more
    /// than.
    fn poll_until(
        camera: &mut ThreadedCamera,
        origin: Instant,
        enough: impl Fn(&[(char, Duration)]) -> bool,
    ) -> (Vec<(char, Duration)>, Duration) {
        let (mut seen, mut slowest) = (Vec::new(), Duration::ZERO);
        let start = Instant::now();
        while !enough(&seen) && start.elapsed() < ms(20_000) {
            let before = Instant::now();
            let poll = camera.poll(origin.elapsed());
            slowest = slowest.max(before.elapsed());
            let event = match poll {
                CameraPoll::Frame(f) => Some(('F', f.captured)),
                CameraPoll::Unavailable {
                    error: CameraError::Stalled { .. },
                    retry_at,
                } => Some(('S', retry_at)),
                CameraPoll::Unavailable { retry_at, .. } => Some(('U', retry_at)),
                CameraPoll::Pending | CameraPoll::Ended => None,
            };
            // A stall is reported on every poll while it lasts: once is enough.
            if let Some(e) = event
                && !(e.0 == 'S' && seen.last().is_some_and(|l: &(char, Duration)| l.0 == 'S'))
            {
                seen.push(e);
            }
            std::thread::sleep(ms(1));
        }
        (seen, slowest)
    }

    fn kinds(seen: &[(char, Duration)]) -> String {
        let mut k: Vec<char> = seen.iter().map(|e| e.0).collect();
        k.dedup();
        k.into_iter().collect()
    }

    #[test]
    fn a_device_that_fails_to_open_is_retried_at_a_doubling_backoff_then_delivers() {
        let attempts = Arc::new(Mutex::new(0));
        let opener = FakeOpener {
            script: vec![
                Opening::Fails,
                Opening::Fails,
                Opening::Fails,
                Opening::Streams {
                    frames: u32::MAX,
                    period: ms(5),
                    stall: ms(0),
                },
            ],
            attempts: Arc::clone(&attempts),
        };
        let origin = Instant::now();
        // A stall watch longer than the backoffs (20 + 40 + 80 ms): only the
        // failures are reported before the first frame.
        let mut camera = ThreadedCamera::start("fake", opener, timing(ms(400)), origin).unwrap();
        let (seen, slowest) = poll_until(&mut camera, origin, |seen| {
            seen.iter().filter(|e| e.0 == 'F').count() > 20
        });
        // Three failures reported, then frames.
        let failures: Vec<Duration> = seen.iter().filter(|e| e.0 == 'U').map(|e| e.1).collect();
        assert_eq!(failures.len(), 3, "{seen:?}");
        assert_eq!(kinds(&seen), "UF", "{seen:?}");
        // Each retry is announced at least the doubled delay after the last.
        assert!(failures[1] - failures[0] >= ms(40), "{failures:?}");
        assert!(failures[2] - failures[1] >= ms(80), "{failures:?}");
        assert!(seen.iter().filter(|e| e.0 == 'F').count() > 20, "{seen:?}");
        assert_eq!(*attempts.lock().unwrap(), 4);
        // Polling never waited on the device.
        // A poll that waited on the device would take the stall (400 ms); 100 ms leaves room
        // for a loaded machine descheduling the test thread.
        assert!(slowest < ms(100), "a poll took {slowest:?}");
        let ended = camera.ended_flag();
        let dropped = Instant::now();
        drop(camera);
        assert!(
            ended.load(Ordering::Acquire),
            "the capture thread still runs"
        );
        assert!(dropped.elapsed() < ms(500));
    }

    #[test]
    fn a_stall_is_reported_then_the_error_and_frames_flow_again_after_reopening() {
        let attempts = Arc::new(Mutex::new(0));
        let opener = FakeOpener {
            script: vec![Opening::Streams {
                frames: 20,
                period: ms(5),
                stall: ms(400),
            }],
            attempts: Arc::clone(&attempts),
        };
        let origin = Instant::now();
        let mut camera = ThreadedCamera::start("fake", opener, timing(ms(150)), origin).unwrap();
        let (seen, slowest) = poll_until(&mut camera, origin, |seen| {
            let k = kinds(seen);
            k.starts_with("FSU") && seen.iter().filter(|e| e.0 == 'F').count() > 25
        });
        // Frames, the stall (the driver blocked 400 ms, reported after
        // 150), the error the driver returns at last, frames again (the
        // stall watch may speak again during the 20 ms backoff).
        let k = kinds(&seen);
        assert!(
            k.starts_with("FSU") && k[3..].contains('F'),
            "{k}: {seen:?}"
        );
        assert_eq!(*attempts.lock().unwrap(), 2, "{seen:?}");
        // A poll that waited on the device would take the stall (400 ms); 100 ms leaves room
        // for a loaded machine descheduling the test thread.
        assert!(slowest < ms(100), "a poll took {slowest:?}");
        // Frames are counted on across the reconnection.
        assert!(camera.stats().frames > 20);
    }

    #[test]
    fn a_camera_dropped_while_its_driver_blocks_returns_at_once_and_the_thread_ends_later() {
        let opener = FakeOpener {
            script: vec![Opening::Streams {
                frames: 0,
                period: ms(5),
                stall: ms(2500),
            }],
            attempts: Arc::new(Mutex::new(0)),
        };
        let origin = Instant::now();
        let camera = ThreadedCamera::start("fake", opener, timing(ms(150)), origin).unwrap();
        std::thread::sleep(ms(50));
        let ended = camera.ended_flag();
        let dropped = Instant::now();
        drop(camera);
        // Waited JOIN_WAIT for the blocked driver, then left it.
        let waited = dropped.elapsed();
        assert!(
            waited >= JOIN_WAIT && waited < JOIN_WAIT + ms(500),
            "{waited:?}"
        );
        assert!(!ended.load(Ordering::Acquire));
        std::thread::sleep(ms(800));
        assert!(
            ended.load(Ordering::Acquire),
            "the thread ends once the driver returns"
        );
    }
}

//! Cameras: one polling interface, frames with their capture timestamps, and
//! the bookkeeping every backend shares (late and dropped frames, stalls,
//! reconnection backoff).
//!
//! Backends:
//! - simulated: the renderer path of `sim::camera_task` (frames carry the
//!   simulator's truth); it is driven by the simulated clock, not polled;
//! - recorded: [`RecordedCamera`] replays a folder written by
//!   [`RecordingWriter`]: `timestamps.txt` and one binary PGM per frame;
//! - V4L2 through nokhwa behind the `camera` feature:
//!   `vision::v4l2::V4l2Camera`, built on `StallWatch` and `Backoff`.
//!
//! Polling never blocks: [`Camera::poll`] returns at once with a frame,
//! `Pending`, or why there is none. Time is injected (`now`, since the start
//! of the run): nothing here reads a clock.
//!
//! Recording layout (`timestamps.txt`, one line per frame, after a `#` header):
//! `index captured_s file [pan_deg tilt_deg]`, e.g.
//! `17 0.566000 frame_000017.pgm 12.5 -3.25`; indices grow, gaps are frames
//! the camera dropped; captured_s is seconds since the start of the
//! recording, at microsecond resolution; the optional pan and tilt are the
//! unit's pose at exposure (written in full precision, so a replay measures
//! the head's speed exactly as the run did).

use std::io::Write;
use std::path::{Path, PathBuf};
use std::time::Duration;

use crate::vision::image::OwnedGreyImage;
use crate::vision::image_file::{ImageFileError, encode_pgm, read_grey};

/// A frame as a camera delivers it.
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct CapturedFrame {
    /// Counts frames from 0 at the camera; a gap is a dropped frame.
    pub(crate) index: u64,
    /// Exposure time, since the start of the run (or recording).
    pub(crate) captured: Duration,
    pub(crate) image: OwnedGreyImage,
    /// The unit's (pan, tilt) at exposure, degrees, if known.
    pub(crate) head_pose_deg: Option<[f64; 2]>,
}

/// What a poll found.
#[derive(Debug)]
pub(crate) enum CameraPoll {
    Frame(CapturedFrame),
    /// No new frame yet.
    Pending,
    /// A recording ran out of frames.
    Ended,
    /// The camera failed; `retry_at` says when the backend tries again.
    Unavailable {
        error: CameraError,
        retry_at: Duration,
    },
}

/// Why a camera cannot deliver.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum CameraError {
    #[error("{path}: cannot read the recording: {source}")]
    Io {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("{path}:{line}: {problem}")]
    Timestamps {
        path: PathBuf,
        line: usize,
        problem: String,
    },
    #[error(transparent)]
    Image(#[from] ImageFileError),
    #[error("no frame for {silent_s:.2} s (stall after {stall_after_s:.2} s)")]
    Stalled { silent_s: f64, stall_after_s: f64 },
}

/// The interface the vision task polls.
pub(crate) trait Camera {
    /// Returns at once: the next frame if one is due at `now`.
    fn poll(&mut self, now: Duration) -> CameraPoll;
    /// Counts so far.
    fn stats(&self) -> FrameStats;
    /// When the next frame is due, if the backend knows (a recording does):
    /// the caller may sleep until then instead of polling.
    fn next_due(&self) -> Option<Duration> {
        None
    }
}

/// Late and dropped frames, counted from indices and capture times.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub(crate) struct FrameStats {
    pub(crate) frames: u64,
    /// Indices skipped between two delivered frames.
    pub(crate) dropped: u64,
    /// Frames captured later than `late_after` past the frame period.
    pub(crate) late: u64,
}

/// Counts late and dropped frames. Pure: fed with what each frame says.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct FrameCounter {
    period: Duration,
    late_after: Duration,
    last: Option<(u64, Duration)>,
    stats: FrameStats,
}

impl FrameCounter {
    /// `period` is the nominal frame period; a frame captured more than
    /// `late_after` after its slot (last capture + period per index step) is late.
    pub(crate) fn new(period: Duration, late_after: Duration) -> FrameCounter {
        FrameCounter {
            period,
            late_after,
            last: None,
            stats: FrameStats::default(),
        }
    }

    pub(crate) fn observe(&mut self, index: u64, captured: Duration) {
        self.stats.frames += 1;
        if let Some((last_index, last_captured)) = self.last {
            let step = index.saturating_sub(last_index);
            self.stats.dropped += step.saturating_sub(1);
            let slot = last_captured + self.period * u32::try_from(step).unwrap_or(u32::MAX);
            if captured > slot + self.late_after {
                self.stats.late += 1;
            }
        }
        self.last = Some((index, captured));
    }

    pub(crate) fn stats(&self) -> FrameStats {
        self.stats
    }
}

#[cfg(any(test, feature = "camera"))]
/// Notices a camera that stopped delivering. Pure.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct StallWatch {
    pub(crate) stall_after: Duration,
    last_frame: Option<Duration>,
    started: Duration,
}

#[cfg(any(test, feature = "camera"))]
impl StallWatch {
    pub(crate) fn new(stall_after: Duration, started: Duration) -> StallWatch {
        StallWatch {
            stall_after,
            last_frame: None,
            started,
        }
    }

    pub(crate) fn frame_at(&mut self, now: Duration) {
        self.last_frame = Some(now);
    }

    /// `Err(Stalled)` if nothing arrived for longer than `stall_after`.
    pub(crate) fn check(&self, now: Duration) -> Result<(), CameraError> {
        let since = self.last_frame.unwrap_or(self.started);
        let silent = now.saturating_sub(since);
        if silent > self.stall_after {
            Err(CameraError::Stalled {
                silent_s: silent.as_secs_f64(),
                stall_after_s: self.stall_after.as_secs_f64(),
            })
        } else {
            Ok(())
        }
    }
}

#[cfg(any(test, feature = "camera"))]
/// Exponential backoff between reconnection attempts: `initial`, doubling
/// up to `max`, back to `initial` after a success. Pure.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct Backoff {
    pub(crate) initial: Duration,
    pub(crate) max: Duration,
    next: Duration,
}

#[cfg(any(test, feature = "camera"))]
impl Backoff {
    pub(crate) fn new(initial: Duration, max: Duration) -> Backoff {
        Backoff {
            initial,
            max,
            next: initial,
        }
    }

    /// The time of the next attempt after a failure at `now`.
    pub(crate) fn failed(&mut self, now: Duration) -> Duration {
        let at = now + self.next;
        self.next = (self.next * 2).min(self.max);
        at
    }

    pub(crate) fn succeeded(&mut self) {
        self.next = self.initial;
    }
}

/// The name of the timestamp file in a recording folder.
pub(crate) const TIMESTAMPS_FILE: &str = "timestamps.txt";

/// Writes a recording: one PGM per frame and a line in `timestamps.txt`.
#[derive(Debug)]
pub(crate) struct RecordingWriter {
    dir: PathBuf,
    timestamps: std::io::BufWriter<std::fs::File>,
}

impl RecordingWriter {
    /// Creates `dir` (and parents) and its timestamp file; an existing
    /// recording there is overwritten frame by frame.
    pub(crate) fn create(dir: &Path) -> Result<RecordingWriter, CameraError> {
        let io = |path: &Path| {
            let path = path.to_path_buf();
            move |source| CameraError::Io { path, source }
        };
        std::fs::create_dir_all(dir).map_err(io(dir))?;
        let path = dir.join(TIMESTAMPS_FILE);
        let file = std::fs::File::create(&path).map_err(io(&path))?;
        let mut timestamps = std::io::BufWriter::new(file);
        writeln!(timestamps, "# index captured_s file").map_err(io(&path))?;
        Ok(RecordingWriter {
            dir: dir.to_path_buf(),
            timestamps,
        })
    }

    /// Writes one frame; `head_pose_deg` is the unit's (pan, tilt) at
    /// exposure, if known.
    pub(crate) fn write(
        &mut self,
        index: u64,
        captured: Duration,
        head_pose_deg: Option<[f64; 2]>,
        width: usize,
        height: usize,
        pixels: &[u8],
    ) -> Result<(), CameraError> {
        let name = format!("frame_{index:06}.pgm");
        let path = self.dir.join(&name);
        std::fs::write(&path, encode_pgm(width, height, pixels)).map_err(|source| {
            CameraError::Io {
                path: path.clone(),
                source,
            }
        })?;
        let micros = captured.as_micros();
        let pose = match head_pose_deg {
            // `{}` writes the shortest text that reads back to the same f64.
            Some([pan, tilt]) => format!(" {pan} {tilt}"),
            None => String::new(),
        };
        writeln!(
            self.timestamps,
            "{index} {}.{:06} {name}{pose}",
            micros / 1_000_000,
            micros % 1_000_000
        )
        .map_err(|source| CameraError::Io {
            path: self.dir.join(TIMESTAMPS_FILE),
            source,
        })
    }

    /// Flushes the timestamp file (also done on drop, without the error).
    pub(crate) fn finish(mut self) -> Result<(), CameraError> {
        self.timestamps.flush().map_err(|source| CameraError::Io {
            path: self.dir.join(TIMESTAMPS_FILE),
            source,
        })
    }
}

/// One line of a timestamp file.
#[derive(Debug, Clone, PartialEq)]
struct RecordedEntry {
    index: u64,
    captured: Duration,
    file: PathBuf,
    head_pose_deg: Option<[f64; 2]>,
}

/// Replays a recording: each frame is delivered once `now` has reached its
/// capture time, so a replay runs at the pace of the caller's clock (a
/// virtual clock replays as fast as the CPU allows).
#[derive(Debug)]
pub(crate) struct RecordedCamera {
    entries: Vec<RecordedEntry>,
    next: usize,
    counter: FrameCounter,
}

impl RecordedCamera {
    /// Reads and checks the timestamp file (frames are read when polled).
    /// `period` is the nominal frame period, for the late-frame count.
    pub(crate) fn open(dir: &Path, period: Duration) -> Result<RecordedCamera, CameraError> {
        let path = dir.join(TIMESTAMPS_FILE);
        let text = std::fs::read_to_string(&path).map_err(|source| CameraError::Io {
            path: path.clone(),
            source,
        })?;
        let entries = parse_timestamps(&text, dir, &path)?;
        Ok(RecordedCamera {
            entries,
            next: 0,
            counter: FrameCounter::new(period, period / 2),
        })
    }

    pub(crate) fn len(&self) -> usize {
        self.entries.len()
    }
}

fn parse_timestamps(
    text: &str,
    dir: &Path,
    path: &Path,
) -> Result<Vec<RecordedEntry>, CameraError> {
    let mut entries: Vec<RecordedEntry> = Vec::new();
    for (n, line) in text.lines().enumerate() {
        let problem = |problem: String| CameraError::Timestamps {
            path: path.to_path_buf(),
            line: n + 1,
            problem,
        };
        let line = line.trim();
        if line.is_empty() || line.starts_with('#') {
            continue;
        }
        let fields: Vec<&str> = line.split_whitespace().collect();
        let (index, captured, file, pose) = match fields[..] {
            [index, captured, file] => (index, captured, file, None),
            [index, captured, file, pan, tilt] => (index, captured, file, Some([pan, tilt])),
            _ => {
                return Err(problem(format!(
                    "expected `index captured_s file [pan_deg tilt_deg]`, found {line:?}"
                )));
            }
        };
        let head_pose_deg = match pose {
            None => None,
            Some(texts) => {
                let mut pose = [0.0; 2];
                for (value, text) in pose.iter_mut().zip(texts) {
                    *value = text
                        .parse::<f64>()
                        .ok()
                        .filter(|x| x.is_finite())
                        .ok_or_else(|| problem(format!("{text:?} is not an angle in degrees")))?;
                }
                Some(pose)
            }
        };
        let index: u64 = index
            .parse()
            .map_err(|_| problem(format!("index {index:?} is not a whole number")))?;
        let captured_s: f64 = captured
            .parse()
            .ok()
            .filter(|s: &f64| s.is_finite() && *s >= 0.0 && *s < 1e9)
            .ok_or_else(|| problem(format!("captured_s {captured:?} is not a time in seconds")))?;
        if file.contains('/') || file.contains('\\') || file == ".." {
            return Err(problem(format!(
                "file {file:?} must be a name inside the recording folder"
            )));
        }
        // Microseconds, rounded: the file's resolution, read back exactly.
        let captured = Duration::from_micros((captured_s * 1e6).round() as u64);
        if let Some(last) = entries.last() {
            if index <= last.index {
                return Err(problem(format!(
                    "index {index} does not follow {}",
                    last.index
                )));
            }
            if captured < last.captured {
                return Err(problem(format!(
                    "captured_s {captured_s} is before the previous frame's"
                )));
            }
        }
        entries.push(RecordedEntry {
            index,
            captured,
            file: dir.join(file),
            head_pose_deg,
        });
    }
    Ok(entries)
}

impl Camera for RecordedCamera {
    fn poll(&mut self, now: Duration) -> CameraPoll {
        let Some(entry) = self.entries.get(self.next) else {
            return CameraPoll::Ended;
        };
        if entry.captured > now {
            return CameraPoll::Pending;
        }
        self.next += 1;
        match read_grey(&entry.file) {
            Ok(image) => {
                self.counter.observe(entry.index, entry.captured);
                CameraPoll::Frame(CapturedFrame {
                    index: entry.index,
                    captured: entry.captured,
                    image,
                    head_pose_deg: entry.head_pose_deg,
                })
            }
            // A missing or broken frame is reported and skipped: the next
            // poll goes on with the next one.
            Err(e) => CameraPoll::Unavailable {
                error: e.into(),
                retry_at: now,
            },
        }
    }

    fn stats(&self) -> FrameStats {
        self.counter.stats()
    }

    fn next_due(&self) -> Option<Duration> {
        self.entries.get(self.next).map(|e| e.captured)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const PERIOD: Duration = Duration::from_micros(33_333);

    #[test]
    fn counts_dropped_and_late_frames() {
        let mut c = FrameCounter::new(PERIOD, PERIOD / 2);
        c.observe(0, Duration::ZERO);
        c.observe(1, PERIOD);
        c.observe(4, PERIOD * 4); // 2 and 3 dropped, on time
        c.observe(5, PERIOD * 5 + PERIOD); // a whole period late
        assert_eq!(
            c.stats(),
            FrameStats {
                frames: 4,
                dropped: 2,
                late: 1
            }
        );
    }

    #[test]
    fn a_silent_camera_stalls_and_backoff_doubles_to_its_cap() {
        let s = Duration::from_secs_f64;
        let mut watch = StallWatch::new(s(0.5), s(0.0));
        assert!(watch.check(s(0.4)).is_ok());
        assert!(matches!(
            watch.check(s(0.6)),
            Err(CameraError::Stalled { .. })
        ));
        watch.frame_at(s(0.6));
        assert!(watch.check(s(1.0)).is_ok());
        let mut b = Backoff::new(s(0.1), s(0.35));
        assert_eq!(b.failed(s(1.0)), s(1.1));
        assert_eq!(b.failed(s(2.0)), s(2.2));
        assert_eq!(b.failed(s(3.0)), s(3.35));
        b.succeeded();
        assert_eq!(b.failed(s(4.0)), s(4.1));
    }

    #[test]
    fn a_recording_replays_what_was_written_at_its_times() {
        let dir = tempfile::tempdir().unwrap();
        let mut w = RecordingWriter::create(dir.path()).unwrap();
        let frames: Vec<Vec<u8>> = (0..3u8).map(|k| vec![k * 50; 12]).collect();
        // Index 2 is missing: a dropped frame.
        for (k, index) in [0u64, 1, 3].into_iter().enumerate() {
            let pose = (index != 1).then_some([0.1 * index as f64, -1.0 / 3.0]);
            w.write(index, PERIOD * index as u32, pose, 4, 3, &frames[k])
                .unwrap();
        }
        w.finish().unwrap();
        let mut camera = RecordedCamera::open(dir.path(), PERIOD).unwrap();
        assert_eq!(camera.len(), 3);
        let mut got = Vec::new();
        let mut now = Duration::ZERO;
        loop {
            match camera.poll(now) {
                CameraPoll::Frame(f) => {
                    got.push((f.index, f.captured, f.head_pose_deg, f.image.into_pixels()))
                }
                CameraPoll::Pending => now += Duration::from_millis(10),
                CameraPoll::Ended => break,
                CameraPoll::Unavailable { error, .. } => panic!("{error}"),
            }
        }
        assert_eq!(got.len(), 3);
        assert_eq!(got[2].0, 3);
        assert_eq!(got[1].3, frames[1]);
        // Microsecond resolution in the file.
        assert!(got[2].1.abs_diff(PERIOD * 3) <= Duration::from_micros(1));
        // Poses read back exactly, and a frame without one has none.
        assert_eq!(got[2].2, Some([0.1 * 3.0, -1.0 / 3.0]));
        assert_eq!(got[1].2, None);
        assert_eq!(camera.stats().dropped, 1);
    }

    #[test]
    fn a_bad_timestamp_line_is_reported_with_its_line() {
        let e = parse_timestamps(
            "# header\n0 0.0 a.pgm\n0 0.1 b.pgm\n",
            Path::new("rec"),
            Path::new("rec/timestamps.txt"),
        )
        .unwrap_err();
        assert_eq!(
            e.to_string(),
            "rec/timestamps.txt:3: index 0 does not follow 0"
        );
        let e = parse_timestamps("1 x f.pgm", Path::new("r"), Path::new("r/t")).unwrap_err();
        assert!(e.to_string().contains("r/t:1: captured_s"), "{e}");
        let e = parse_timestamps("1 0 ../f.pgm", Path::new("r"), Path::new("r/t")).unwrap_err();
        assert!(e.to_string().contains("inside the recording folder"), "{e}");
    }

    #[test]
    fn a_missing_frame_file_is_reported_and_skipped() {
        let dir = tempfile::tempdir().unwrap();
        std::fs::write(
            dir.path().join(TIMESTAMPS_FILE),
            "0 0.0 gone.pgm\n1 0.033 gone_too.pgm\n",
        )
        .unwrap();
        let mut camera = RecordedCamera::open(dir.path(), PERIOD).unwrap();
        let now = Duration::from_secs(1);
        assert!(matches!(camera.poll(now), CameraPoll::Unavailable { .. }));
        assert!(matches!(camera.poll(now), CameraPoll::Unavailable { .. }));
        assert!(matches!(camera.poll(now), CameraPoll::Ended));
    }
}

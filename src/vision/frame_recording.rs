//! Writing the frames a camera delivers in the recorded-camera format
//! (`chameleon run --record-frames DIR`: `DIR/SIDE/`, replayable with
//! `side.SIDE.camera.source = "recorded"`), whichever the camera.

use crate::messages::Frame;
use crate::vision::camera::{CameraError, RecordingWriter};

/// Writes the frames a camera delivers; the first failure is logged and
/// stops the recording (the run goes on: frames are a by-product).
#[derive(Debug)]
pub(crate) struct FrameRecording {
    writer: Option<RecordingWriter>,
    side_name: String,
}

impl FrameRecording {
    pub(crate) fn new(writer: RecordingWriter, side_name: &str) -> FrameRecording {
        FrameRecording {
            writer: Some(writer),
            side_name: side_name.to_string(),
        }
    }

    pub(crate) fn write(&mut self, frame: &Frame) {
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
    pub(crate) fn finish(&mut self) {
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

//! The recorder task: the only owner of the recording file.
//!
//! Channel policy: producers never wait for the disk. They `try_send` into a
//! bounded queue ([`RecordSink::record`]); if it is full the record is
//! counted as lost (and the count is written in the `end` line) rather than
//! stalling a control loop. The task drains the queue until every producer
//! has gone, so at shutdown everything sent is written, then flushed.
//! It flushes every `flush_every_lines` lines, so a crash loses at most that.
//! The file rotates by size ([`RotatingFile`]); the flush interval and the
//! rotation can change while it runs (a configuration reload).
//!
//! Simulation truth reaches the recorder straight from the simulated camera
//! ([`RecordSink::truth`], one record per delivered frame, before any cycle
//! that uses the frame: both go through the one queue, in order). The task
//! keeps it by side and frame and writes it into the `truth` of the cycle
//! that used that frame; truths of frames no cycle used are dropped.
//!
//! A sink may also carry [`RecordTap`]s: things that see every record as it
//! is made (the live status, the Foxglove live view and MCAP recording),
//! whether or not a JSON-lines file is written.

use std::collections::HashMap;
use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};

use tokio::sync::{mpsc, watch};

use crate::control::task::{Cycle, CycleSink};
use crate::messages::FrameTruth;
use crate::recorder::format::{FrameTruthRecord, Record, to_line};
use crate::recorder::rotate::{RotatingFile, Rotation};

/// Sees every record as it is made, on the producer's task: must be cheap
/// and never block.
pub(crate) trait RecordTap: Send + Sync {
    fn observe(&self, record: &Record);
}

/// Room for a few seconds of records of both sides.
pub(crate) const QUEUE_LEN: usize = 4096;

/// The producers' end.
#[derive(Clone)]
pub(crate) struct RecordSink {
    sender: Option<mpsc::Sender<Record>>,
    taps: Vec<Arc<dyn RecordTap>>,
    lost: Arc<AtomicU64>,
}

impl std::fmt::Debug for RecordSink {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("RecordSink")
            .field("file", &self.sender.is_some())
            .field("taps", &self.taps.len())
            .field("lost", &self.lost())
            .finish()
    }
}

impl RecordSink {
    /// A sink that records nothing (no `--record`).
    pub(crate) fn disabled() -> RecordSink {
        RecordSink {
            sender: None,
            taps: Vec::new(),
            lost: Arc::new(AtomicU64::new(0)),
        }
    }

    /// The same sink, every record also shown to `tap` (after the taps
    /// already there).
    pub(crate) fn with_tap(mut self, tap: Arc<dyn RecordTap>) -> RecordSink {
        self.taps.push(tap);
        self
    }

    /// Whether records are wanted at all (a file or a tap): producers skip
    /// building them otherwise.
    pub(crate) fn is_enabled(&self) -> bool {
        self.sender.is_some() || !self.taps.is_empty()
    }

    pub(crate) fn record(&self, record: Record) {
        for tap in &self.taps {
            tap.observe(&record);
        }
        if let Some(sender) = &self.sender {
            if sender.try_send(record).is_err() {
                self.lost.fetch_add(1, Ordering::Relaxed);
            }
        }
    }

    pub(crate) fn lost(&self) -> u64 {
        self.lost.load(Ordering::Relaxed)
    }

    /// The simulator's truth of a frame, for the recordings: the file and
    /// the taps (an MCAP recording folds it into its cycles as the file does;
    /// the live status shows what the head knows, not what the simulator knows).
    pub(crate) fn truth(&self, record: FrameTruthRecord) {
        let record = Record::Truth(record);
        for tap in &self.taps {
            tap.observe(&record);
        }
        let Record::Truth(record) = record else {
            return;
        };
        if let Some(sender) = &self.sender {
            if sender.try_send(Record::Truth(record)).is_err() {
                self.lost.fetch_add(1, Ordering::Relaxed);
            }
        }
    }
}

impl CycleSink for RecordSink {
    fn wants_cycles(&self) -> bool {
        self.is_enabled()
    }

    fn cycle(&self, cycle: Cycle) {
        self.record(Record::Cycle(cycle));
    }
}

#[derive(Debug, Default, Clone, PartialEq, Eq)]
pub(crate) struct RecorderStats {
    pub(crate) lines: u64,
    /// Files started after the first (rotation by size).
    pub(crate) rotations: u64,
    /// The first write error, if any; later lines were not written.
    pub(crate) error: Option<String>,
}

/// What the recorder can be told while it runs.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) struct RecorderSettings {
    pub(crate) flush_every_lines: u32,
    pub(crate) rotation: Rotation,
}

impl RecorderSettings {
    pub(crate) fn from_config(record: &crate::config::RecordConfig) -> RecorderSettings {
        RecorderSettings {
            flush_every_lines: record.flush_every_lines,
            rotation: Rotation {
                max_bytes: record.max_bytes,
                keep_files: record.keep_files,
            },
        }
    }
}

pub(crate) struct RecorderTask {
    pub(crate) out: RotatingFile,
    pub(crate) records: mpsc::Receiver<Record>,
    pub(crate) flush_every_lines: u32,
    /// New settings (a reload), applied from the next record.
    pub(crate) settings: watch::Receiver<RecorderSettings>,
}

/// A sink and the task that drains it into `out`; `settings` is read at once
/// and again whenever it changes.
pub(crate) fn recorder(
    out: RotatingFile,
    mut settings: watch::Receiver<RecorderSettings>,
) -> (RecordSink, RecorderTask) {
    let (sender, records) = mpsc::channel(QUEUE_LEN);
    let sink = RecordSink {
        sender: Some(sender),
        taps: Vec::new(),
        lost: Arc::new(AtomicU64::new(0)),
    };
    let first = *settings.borrow_and_update();
    let mut out = out;
    out.set_rotation(first.rotation);
    let task = RecorderTask {
        out,
        records,
        flush_every_lines: first.flush_every_lines.max(1),
        settings,
    };
    (sink, task)
}

impl RecorderTask {
    pub(crate) async fn run(mut self) -> RecorderStats {
        let mut stats = RecorderStats::default();
        let mut truths = Truths::default();
        while let Some(mut record) = self.records.recv().await {
            match &mut record {
                Record::Truth(truth) => {
                    truths.keep(truth);
                    continue;
                }
                Record::Cycle(cycle) => cycle.truth = truths.take(&cycle.side, cycle.frame),
                Record::Header(_) | Record::Plan(_) | Record::Range(_) | Record::End(_) => {}
            }
            if self.settings.has_changed().unwrap_or(false) {
                let new = *self.settings.borrow_and_update();
                self.flush_every_lines = new.flush_every_lines.max(1);
                self.out.set_rotation(new.rotation);
            }
            if stats.error.is_some() {
                continue; // keep draining so producers never block
            }
            if let Err(e) = self.write(&record, &mut stats) {
                tracing::error!("recording stopped: {e}");
                stats.error = Some(e);
            }
        }
        if stats.error.is_none() {
            if let Err(e) = self.out.flush() {
                stats.error = Some(format!("cannot flush the recording: {e}"));
            }
        }
        stats.rotations = self.out.rotations();
        stats
    }

    fn write(&mut self, record: &Record, stats: &mut RecorderStats) -> Result<(), String> {
        let line = to_line(record).map_err(|e| format!("cannot encode a record: {e}"))?;
        self.out
            .write_line(&line)
            .map_err(|e| format!("cannot write the recording: {e}"))?;
        stats.lines += 1;
        if stats.lines % u64::from(self.flush_every_lines) == 0 {
            self.out
                .flush()
                .map_err(|e| format!("cannot flush the recording: {e}"))?;
        }
        Ok(())
    }
}

/// The simulator's truths of frames no cycle has used yet, per side.
#[derive(Debug, Default)]
pub(crate) struct Truths {
    by_side: HashMap<String, Vec<(u64, FrameTruth)>>,
}

impl Truths {
    pub(crate) fn keep(&mut self, record: &FrameTruthRecord) {
        self.by_side
            .entry(record.side.clone())
            .or_default()
            .push((record.frame, record.truth));
    }

    /// The truth of `frame`, forgetting it and every earlier frame of the
    /// side (frames only go forward; vision may skip some).
    pub(crate) fn take(&mut self, side: &str, frame: u64) -> Option<FrameTruth> {
        let kept = self.by_side.get_mut(side)?;
        let found = kept.iter().find(|(f, _)| *f == frame).map(|(_, t)| *t);
        kept.retain(|(f, _)| *f > frame);
        found
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn truth(pan_deg: f64) -> FrameTruth {
        FrameTruth {
            pan_deg,
            tilt_deg: 0.0,
            target: None,
        }
    }

    fn record(side: &str, frame: u64, pan_deg: f64) -> FrameTruthRecord {
        FrameTruthRecord {
            side: side.to_string(),
            frame,
            truth: truth(pan_deg),
        }
    }

    #[test]
    fn a_cycle_gets_the_truth_of_its_own_side_and_frame() {
        let mut truths = Truths::default();
        for (side, frame, pan) in [("right", 0, 1.0), ("left", 0, 2.0), ("right", 1, 3.0)] {
            truths.keep(&record(side, frame, pan));
        }
        assert_eq!(truths.take("right", 1), Some(truth(3.0)));
        // Frame 0 of the right side was skipped by vision: forgotten with it.
        assert_eq!(truths.take("right", 0), None);
        assert_eq!(truths.take("left", 0), Some(truth(2.0)));
        // Taken once.
        assert_eq!(truths.take("left", 0), None);
        // A side the simulator never reported (a real camera): no truth.
        assert_eq!(truths.take("front", 7), None);
    }
}

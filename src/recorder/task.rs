//! The recorder task: the only owner of the recording file.
//!
//! Channel policy: producers never wait for the disk. They `try_send` into a
//! bounded queue ([`RecordSink::record`]); if it is full the record is
//! counted as lost (and the count is written in the `end` line) rather than
//! stalling a control loop. The task drains the queue until every producer
//! has gone, so at shutdown everything sent is written, then flushed.
//! It flushes every `flush_every_lines` lines, so a crash loses at most that.

use std::io::Write;
use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};

use tokio::sync::mpsc;

use crate::recorder::format::{Record, to_line};

/// Room for a few seconds of records of both sides.
pub const QUEUE_LEN: usize = 4096;

/// The producers' end.
#[derive(Debug, Clone)]
pub struct RecordSink {
    sender: Option<mpsc::Sender<Record>>,
    lost: Arc<AtomicU64>,
}

impl RecordSink {
    /// A sink that records nothing (no `--record`).
    pub fn disabled() -> RecordSink {
        RecordSink {
            sender: None,
            lost: Arc::new(AtomicU64::new(0)),
        }
    }

    pub fn is_enabled(&self) -> bool {
        self.sender.is_some()
    }

    pub fn record(&self, record: Record) {
        if let Some(sender) = &self.sender {
            if sender.try_send(record).is_err() {
                self.lost.fetch_add(1, Ordering::Relaxed);
            }
        }
    }

    pub fn lost(&self) -> u64 {
        self.lost.load(Ordering::Relaxed)
    }
}

#[derive(Debug, Default, Clone, PartialEq, Eq)]
pub struct RecorderStats {
    pub lines: u64,
    /// The first write error, if any; later lines were not written.
    pub error: Option<String>,
}

pub struct RecorderTask<W: Write> {
    pub out: W,
    pub records: mpsc::Receiver<Record>,
    pub flush_every_lines: u32,
}

/// A sink and the task that drains it into `out`.
pub fn recorder<W: Write>(out: W, flush_every_lines: u32) -> (RecordSink, RecorderTask<W>) {
    let (sender, records) = mpsc::channel(QUEUE_LEN);
    let sink = RecordSink {
        sender: Some(sender),
        lost: Arc::new(AtomicU64::new(0)),
    };
    let task = RecorderTask {
        out,
        records,
        flush_every_lines: flush_every_lines.max(1),
    };
    (sink, task)
}

impl<W: Write> RecorderTask<W> {
    pub async fn run(mut self) -> RecorderStats {
        let mut stats = RecorderStats::default();
        while let Some(record) = self.records.recv().await {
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
        stats
    }

    fn write(&mut self, record: &Record, stats: &mut RecorderStats) -> Result<(), String> {
        let line = to_line(record).map_err(|e| format!("cannot encode a record: {e}"))?;
        self.out
            .write_all(line.as_bytes())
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

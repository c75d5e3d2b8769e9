//! The range task: [`StereoRange`] over every side's sightings.
//!
//! Channel policy: sightings come on one bounded `mpsc` from every side's
//! vision task and are never dropped (vision waits; the work per sighting is a
//! few dozen flops). Ranges go out as records (`recorder::format::RangeRecord`),
//! which the recording writes and the live status shows; like every record
//! they never stall anything (`RecordSink::record`). On cancellation it stops
//! at once: a sighting not yet paired is of no use to anyone.

use tokio::sync::mpsc;
use tokio_util::sync::CancellationToken;

use crate::clock::{Clock, seconds};
use crate::messages::Sighting;
use crate::range::pairing::{RangeFix, StereoRange};
use crate::recorder::format::{RangeRecord, Record};
use crate::recorder::task::RecordSink;

pub(crate) struct RangeTask {
    pub(crate) clock: Clock,
    pub(crate) stereo: StereoRange,
    pub(crate) side_names: Vec<String>,
    pub(crate) sightings: mpsc::Receiver<Sighting>,
    pub(crate) records: RecordSink,
    pub(crate) cancel: CancellationToken,
}

#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub(crate) struct RangeStats {
    pub(crate) sightings: u64,
    pub(crate) ranges: u64,
    /// Pairs of sightings of one instant that gave no range (parallel lines,
    /// lines meeting behind a unit, or missing each other: not one target).
    pub(crate) refused: u64,
}

impl RangeTask {
    pub(crate) async fn run(mut self) -> RangeStats {
        let mut stats = RangeStats::default();
        loop {
            let sighting = tokio::select! {
                biased;
                _ = self.cancel.cancelled() => break,
                sighting = self.sightings.recv() => match sighting {
                    Some(s) => s,
                    // No sender: a head of one side, or the vision tasks
                    // have ended. Nothing more to range, but the task ends
                    // with the head: one that ends on its own stops it.
                    None => {
                        self.cancel.cancelled().await;
                        break;
                    }
                },
            };
            stats.sightings += 1;
            let outcome = self.stereo.step(sighting);
            stats.refused += outcome.refused.len() as u64;
            for refusal in &outcome.refused {
                tracing::debug!(?refusal, "no range");
            }
            for fix in outcome.fixes {
                stats.ranges += 1;
                self.records.record(Record::Range(self.record(&fix)));
            }
        }
        stats
    }

    fn record(&self, fix: &RangeFix) -> RangeRecord {
        let name = |i: usize| self.side_names.get(i).cloned().unwrap_or_default();
        let p = fix.range.point_m;
        RangeRecord {
            t_s: seconds(self.clock.now()),
            sides: [name(fix.sides[0]), name(fix.sides[1])],
            frames: fix.frames,
            captured_s: seconds(fix.captured),
            range_m: fix.range.range_m,
            range_std_m: fix.range.range_std_m,
            range_uncertainty_m: 2.0 * fix.range.range_std_m,
            point_m: [p.x, p.y, p.z],
            miss_m: fix.range.miss_m,
            vergence_deg: fix.vergence_deg,
        }
    }
}

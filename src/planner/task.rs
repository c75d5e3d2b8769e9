//! The planner task: one over all sides.
//!
//! Channel policy: requests go to each side on a `watch` (a newer plan
//! supersedes an older one, so keeping only the newest is right); reports
//! from the sides come on one bounded `mpsc` and are never dropped.

use std::time::Duration;

use tokio::sync::{mpsc, watch};
use tokio_util::sync::CancellationToken;

use crate::clock::{Clock, seconds};
use crate::messages::{ScanRequest, SideReport};
use crate::planner::region_sweep::RegionSweep;
use crate::recorder::format::{Plan, Record};
use crate::recorder::task::RecordSink;

/// How often the planner looks at the clock between reports.
pub const TICK: Duration = Duration::from_millis(50);

pub struct PlannerTask {
    pub clock: Clock,
    pub sweep: RegionSweep,
    pub side_names: Vec<String>,
    pub requests: Vec<watch::Sender<Option<ScanRequest>>>,
    pub reports: mpsc::Receiver<SideReport>,
    pub records: RecordSink,
    pub cancel: CancellationToken,
}

#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct PlannerStats {
    pub requests: u64,
    pub reports: u64,
}

impl PlannerTask {
    pub async fn run(mut self) -> PlannerStats {
        let mut stats = PlannerStats::default();
        let first = self.sweep.start();
        self.send(first, &mut stats);
        let mut next_tick = TICK;
        loop {
            tokio::select! {
                biased;
                _ = self.cancel.cancelled() => break,
                report = self.reports.recv() => match report {
                    Some(report) => {
                        stats.reports += 1;
                        self.sweep.report(report.side, report.at, report.kind);
                    }
                    None => break,
                },
                _ = self.clock.sleep_until(next_tick) => {
                    next_tick += TICK;
                }
            }
            let due = self.sweep.tick(self.clock.now());
            self.send(due, &mut stats);
        }
        stats
    }

    fn send(&mut self, due: Vec<(usize, ScanRequest)>, stats: &mut PlannerStats) {
        for (side, request) in due {
            stats.requests += 1;
            self.records.record(Record::Plan(Plan {
                t_s: seconds(self.clock.now()),
                side: self.side_names[side].clone(),
                step: request.step,
                region: request.region,
                azimuth_deg: request.azimuth_deg,
                elevation_deg: request.elevation_deg,
            }));
            if let Some(sender) = self.requests.get(side) {
                sender.send_replace(Some(request));
            }
        }
    }
}

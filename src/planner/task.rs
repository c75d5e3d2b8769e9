//! The planner task: one over all sides.
//!
//! Channel policy: requests go to each side on a `watch` (a newer plan
//! supersedes an older one, so keeping only the newest is right); reports
//! from the sides come on one bounded `mpsc` and are never dropped; the
//! belief goes to the live status on a `watch` (only the newest matters).

use std::time::Duration;

use tokio::sync::{mpsc, watch};
use tokio_util::sync::CancellationToken;

use crate::clock::{Clock, seconds};
use crate::messages::{ScanRequest, SideReport};
use crate::planner::Deadline;
use crate::planner::dp_scan::DpScan;
use crate::planner::region_sweep::RegionSweep;
use crate::recorder::format::{Plan, Record};
use crate::recorder::task::RecordSink;

/// How often the planner looks at the clock between reports.
pub(crate) const TICK: Duration = Duration::from_millis(50);

/// How the sides are told where to look.
#[derive(Debug, Clone)]
pub(crate) enum ScanPolicy {
    Sweep(RegionSweep),
    MarkovDp(Box<DpScan>),
}

impl ScanPolicy {
    fn start(&mut self, deadline: &dyn Deadline) -> Vec<(usize, ScanRequest)> {
        match self {
            ScanPolicy::Sweep(s) => s.start(),
            ScanPolicy::MarkovDp(d) => d.start_within(deadline),
        }
    }

    fn report(&mut self, report: &SideReport) {
        match self {
            ScanPolicy::Sweep(s) => s.report(report.side, report.at, report.kind),
            ScanPolicy::MarkovDp(d) => d.report(report.side, report.at, report.kind),
        }
    }

    fn tick(&mut self, now: Duration, deadline: &dyn Deadline) -> Vec<(usize, ScanRequest)> {
        match self {
            ScanPolicy::Sweep(s) => s.tick(now),
            ScanPolicy::MarkovDp(d) => d.tick_within(now, deadline),
        }
    }

    /// How long one step's search may take (`None`: the sweep does not search).
    fn deadline(&self) -> Option<Duration> {
        match self {
            ScanPolicy::Sweep(_) => None,
            ScanPolicy::MarkovDp(d) => Some(d.deadline()),
        }
    }

    /// The horizon the last plan reached, if the policy plans over one.
    fn last_horizon(&self) -> Option<usize> {
        match self {
            ScanPolicy::Sweep(_) => None,
            ScanPolicy::MarkovDp(d) => d.last_horizon(),
        }
    }

    /// The belief over regions 0 (outside every region) ..= M, if the policy has one.
    fn belief(&self) -> Option<&[f64]> {
        match self {
            ScanPolicy::Sweep(_) => None,
            ScanPolicy::MarkovDp(d) => Some(d.belief()),
        }
    }
}

/// What the planner believes, for the live status (`chameleon status`).
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct BeliefReport {
    pub(crate) t_s: f64,
    /// Probability of each region, 0 (outside every region) ..= M.
    pub(crate) belief: Vec<f64>,
    /// The region each side was last sent to (`None`: not yet), in side order.
    pub(crate) assigned: Vec<Option<usize>>,
}

pub(crate) struct PlannerTask {
    pub(crate) clock: Clock,
    pub(crate) policy: ScanPolicy,
    pub(crate) side_names: Vec<String>,
    pub(crate) requests: Vec<watch::Sender<Option<ScanRequest>>>,
    pub(crate) reports: mpsc::Receiver<SideReport>,
    pub(crate) records: RecordSink,
    /// The belief after every step (never for the sweep, which has none).
    pub(crate) beliefs: watch::Sender<Option<BeliefReport>>,
    pub(crate) cancel: CancellationToken,
}

#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct PlannerStats {
    pub requests: u64,
    pub(crate) reports: u64,
}

impl PlannerTask {
    pub(crate) async fn run(mut self) -> PlannerStats {
        let mut stats = PlannerStats::default();
        let mut assigned = vec![None; self.side_names.len()];
        let first = {
            let deadline = self.step_deadline();
            self.policy.start(&deadline)
        };
        self.send(first, &mut stats, &mut assigned);
        let mut next_tick = TICK;
        loop {
            tokio::select! {
                biased;
                _ = self.cancel.cancelled() => break,
                report = self.reports.recv() => match report {
                    Some(report) => {
                        stats.reports += 1;
                        self.policy.report(&report);
                    }
                    None => break,
                },
                _ = self.clock.sleep_until(next_tick) => {
                    next_tick += TICK;
                }
            }
            let deadline = self.step_deadline();
            let due = self.policy.tick(self.clock.now(), &deadline);
            self.send(due, &mut stats, &mut assigned);
        }
        stats
    }

    /// The deadline of a search starting now, on the run's clock: wall time on the real head;
    /// on the simulated head virtual time, which stands still while the search runs, so every
    /// search finishes its full horizon and recordings stay deterministic.
    fn step_deadline(&self) -> impl Deadline + use<> {
        let clock = self.clock;
        let until = self
            .policy
            .deadline()
            .map(|d| clock.now().saturating_add(d));
        move || until.is_some_and(|until| clock.now() >= until)
    }

    fn send(
        &mut self,
        due: Vec<(usize, ScanRequest)>,
        stats: &mut PlannerStats,
        assigned: &mut [Option<usize>],
    ) {
        if let Some(belief) = self.policy.belief() {
            for (side, request) in &due {
                if let Some(slot) = assigned.get_mut(*side) {
                    *slot = Some(request.region);
                }
            }
            // Only when it changed: the status reads it a few times a second.
            let changed = self
                .beliefs
                .borrow()
                .as_ref()
                .is_none_or(|r| r.belief != belief || r.assigned != assigned);
            if changed {
                self.beliefs.send_replace(Some(BeliefReport {
                    t_s: seconds(self.clock.now()),
                    belief: belief.to_vec(),
                    assigned: assigned.to_vec(),
                }));
            }
        }
        for (side, request) in due {
            stats.requests += 1;
            self.records.record(Record::Plan(Plan {
                t_s: seconds(self.clock.now()),
                side: self.side_names[side].clone(),
                step: request.step,
                region: request.region,
                horizon: self.policy.last_horizon(),
                azimuth_deg: request.azimuth_deg,
                elevation_deg: request.elevation_deg,
            }));
            if let Some(sender) = self.requests.get(side) {
                sender.send_replace(Some(request));
            }
        }
    }
}

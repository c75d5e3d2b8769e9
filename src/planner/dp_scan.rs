//! The chapter-5 planner driving the head's sides (pure core of the planner task).
//!
//! One search step is: every scanning side goes to the region the planner
//! chose (5.10), looks, and dwells `step_s` there. When every scanning side
//! has reported, the belief takes each side's "not detected" (T_i after
//! 5.5, chained as in 5.9), is predicted (5.1), and the next joint action is
//! planned. A side that has the target in view stops scanning (the belief
//! collapses onto its region, 5.7) and the planner keeps the other sides
//! scanning (`plan_for`); when that side loses the target, scanning restarts
//! from the belief centred where the target was and predicted one step.
//!
//! Sides are the model's cameras, in configuration order. The planner's own
//! ring regions carry the same indices as the head's (`config::RingRegions`),
//! which supplies the directions.

use std::time::Duration;

use crate::config::{Config, DpPlannerConfig, RingRegions};
use crate::messages::{ScanRequest, SideIndex, SideReportKind};
#[cfg(test)]
use crate::planner::NoDeadline;
use crate::planner::{
    Belief, Camera, CostKind, Deadline, InitialBelief, ModelError, Observation, Planner, Regions,
    ScanModel, TransitionError, TransitionParams,
};

#[derive(Debug, thiserror::Error)]
pub enum DpScanError {
    #[error("the planner's regions: {0}")]
    Regions(String),
    #[error("the planner's target model: {0}")]
    Transition(#[from] TransitionError),
    #[error("the planner's model: {0}")]
    Model(#[from] ModelError),
    #[error("the planner's initial belief: {0}")]
    Belief(String),
}

#[derive(Debug, Clone)]
pub(crate) struct DpScan {
    planner: Planner,
    belief: Belief,
    /// Each side's current region (the last one requested).
    positions: Vec<usize>,
    /// When each side finished looking at its region, this step.
    looked_at: Vec<Option<Duration>>,
    tracking: Vec<bool>,
    step: Duration,
    ring: RingRegions,
    steps: u64,
    /// Value of the last plan, for the record.
    last_value: Option<f64>,
    /// The horizon the last plan looked ahead (the configured N unless the deadline cut the
    /// deepening short).
    last_horizon: Option<usize>,
    /// How long one step's search may take.
    deadline: Duration,
    others_look: bool,
    reachable: Vec<Vec<usize>>,
    /// Sides sent to look at a target another side has in view.
    looks: Vec<(SideIndex, usize)>,
}

/// The planner's model built from the head's configuration.
pub(crate) fn model_from_config(
    config: &Config,
    dp: &DpPlannerConfig,
) -> Result<ScanModel, DpScanError> {
    let regions =
        Regions::ring(config.regions.count).map_err(|e| DpScanError::Regions(e.to_string()))?;
    let transition = TransitionParams {
        appearance: dp.appear_prob,
        appearance_weights: None,
        staying: dp.stay_prob,
        exit: dp.exit_prob,
        paths: Vec::new(),
    }
    .build(&regions)?;
    let cameras = config
        .sides
        .iter()
        .map(|side| {
            // The seed's (i - j)^2 + 1 read around the ring, where region 1
            // and region M are neighbours.
            Camera::try_new(
                &side.name,
                &regions,
                &side.regions,
                side.start_region,
                &CostKind::QuadraticSteps,
            )
        })
        .collect::<Result<Vec<_>, _>>()?;
    Ok(ScanModel::try_new(
        regions,
        transition,
        &[dp.detection],
        cameras,
        dp.reward,
        dp.horizon,
    )?)
}

impl DpScan {
    pub(crate) fn new(config: &Config, dp: &DpPlannerConfig) -> Result<DpScan, DpScanError> {
        let model = model_from_config(config, dp)?;
        let positions = model.start_positions();
        let planner = Planner::new(model);
        let belief = planner
            .initial_belief(&InitialBelief::Stationary)
            .map_err(|e| DpScanError::Belief(e.to_string()))?;
        let sides = config.sides.len();
        Ok(DpScan {
            planner,
            belief,
            positions,
            looked_at: vec![None; sides],
            tracking: vec![false; sides],
            step: Duration::from_secs_f64(config.planner.step_s),
            ring: config.regions.clone(),
            steps: 0,
            last_value: None,
            last_horizon: None,
            deadline: Duration::from_secs_f64(dp.deadline_s),
            others_look: dp.others_look_at_target,
            reachable: config.sides.iter().map(|s| s.regions.clone()).collect(),
            looks: Vec::new(),
        })
    }

    pub(crate) fn belief(&self) -> &[f64] {
        self.belief.as_slice()
    }

    /// The horizon the last plan reached (`None` before the first plan).
    pub(crate) fn last_horizon(&self) -> Option<usize> {
        self.last_horizon
    }

    /// How long the search of one step may take (`planner.deadline_s`).
    pub(crate) fn deadline(&self) -> Duration {
        self.deadline
    }

    /// Where each side is (the region it was last sent to).
    #[cfg(test)]
    pub(crate) fn positions(&self) -> &[usize] {
        &self.positions
    }

    fn scanning(&self) -> Vec<usize> {
        (0..self.tracking.len())
            .filter(|&s| !self.tracking[s])
            .collect()
    }

    /// Plans for the scanning sides and returns their requests.
    fn plan(&mut self, deadline: &dyn Deadline) -> Vec<(SideIndex, ScanRequest)> {
        let active = self.scanning();
        if active.is_empty() {
            return Vec::new();
        }
        let plan =
            match self
                .planner
                .plan_for_within(&self.belief, &self.positions, &active, deadline)
            {
                Ok(anytime) => {
                    self.last_horizon = Some(anytime.horizon);
                    anytime.plan
                }
                Err(e) => {
                    // Cannot happen with a validated model; holding still is safe.
                    tracing::error!("the planner failed: {e}; the sides hold");
                    return Vec::new();
                }
            };
        self.last_value = Some(plan.value);
        let mut requests = Vec::new();
        for (&side, &region) in active.iter().zip(&plan.action.0) {
            requests.push(self.send(side, region));
        }
        requests
    }

    /// Moves `side` to `region`: the request for it, a new step number.
    fn send(&mut self, side: SideIndex, region: usize) -> (SideIndex, ScanRequest) {
        self.positions[side] = region;
        self.looked_at[side] = None;
        let request = self.ring.scan_request(self.steps, region);
        self.steps += 1;
        (side, request)
    }

    /// Sends the sides asked to look at the target there; they count as
    /// tracking until they report (found: in view; not found: scanning again).
    fn send_looks(&mut self) -> Vec<(SideIndex, ScanRequest)> {
        let mut requests = Vec::new();
        for (side, region) in std::mem::take(&mut self.looks) {
            self.tracking[side] = true;
            requests.push(self.send(side, region));
        }
        requests
    }

    /// The first joint action, searched to the full horizon.
    #[cfg(test)]
    pub(crate) fn start(&mut self) -> Vec<(SideIndex, ScanRequest)> {
        self.plan(&NoDeadline)
    }

    /// The first joint action, the search cut short by `deadline`.
    pub(crate) fn start_within(
        &mut self,
        deadline: &dyn Deadline,
    ) -> Vec<(SideIndex, ScanRequest)> {
        self.plan(deadline)
    }

    pub(crate) fn report(&mut self, side: SideIndex, at: Duration, kind: SideReportKind) {
        if side >= self.tracking.len() {
            return;
        }
        match kind {
            SideReportKind::TargetInView => {
                // (5.7): the target is where this side looks.
                let region = self.positions[side];
                self.belief = Belief::certain(region, self.planner.model().size());
                self.tracking[side] = true;
                self.looked_at[side] = None;
                if self.others_look {
                    for other in 0..self.tracking.len() {
                        if !self.tracking[other] && self.reachable[other].contains(&region) {
                            self.looks.push((other, region));
                        }
                    }
                }
            }
            SideReportKind::Inspected { region, .. } if region == self.positions[side] => {
                if self.tracking[side] {
                    // Lost: it was last seen here; look around from there.
                    self.tracking[side] = false;
                    self.belief = Belief::certain(region, self.planner.model().size());
                    self.planner.predict(&mut self.belief);
                }
                self.looked_at[side].get_or_insert(at);
            }
            SideReportKind::Inspected { .. } => {} // about an old request
            SideReportKind::TargetLost { region } => {
                // Tracking lost it; it is expected in `region`: the belief is
                // centred there and predicted one step (5.1), and the side
                // scans on from there (6.4).
                self.tracking[side] = false;
                let size = self.planner.model().size();
                if region < size {
                    self.belief = Belief::certain(region, size);
                    self.planner.predict(&mut self.belief);
                }
                if self.reachable[side].contains(&region) {
                    self.positions[side] = region;
                }
                self.looked_at[side] = Some(at);
            }
        }
    }

    /// The requests due at `now`: a new step once every scanning side has
    /// looked and dwelt `step_s`, searched to the full horizon.
    #[cfg(test)]
    pub(crate) fn tick(&mut self, now: Duration) -> Vec<(SideIndex, ScanRequest)> {
        self.tick_within(now, &NoDeadline)
    }

    /// `DpScan::tick`, the search cut short by `deadline` (the anytime step: the answer of
    /// the deepest horizon finished).
    pub(crate) fn tick_within(
        &mut self,
        now: Duration,
        deadline: &dyn Deadline,
    ) -> Vec<(SideIndex, ScanRequest)> {
        if !self.looks.is_empty() {
            return self.send_looks();
        }
        let active = self.scanning();
        let all_done = !active.is_empty()
            && active
                .iter()
                .all(|&s| self.looked_at[s].is_some_and(|at| now >= at + self.step));
        if !all_done {
            return Vec::new();
        }
        for &side in &active {
            let region = self.positions[side];
            if let Err(e) = self
                .planner
                .observe(&mut self.belief, region, Observation::NotDetected)
            {
                tracing::warn!("belief update failed ({e}); starting from the stationary belief");
                if let Ok(b) = self.planner.initial_belief(&InitialBelief::Stationary) {
                    self.belief = b;
                }
            }
        }
        self.planner.predict(&mut self.belief);
        self.plan(deadline)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn dp() -> (Config, DpScan) {
        let config = Config::embedded_default().unwrap();
        let crate::config::PlannerKind::MarkovDp(dp) = &config.planner.kind else {
            panic!("the default uses the DP planner");
        };
        let scan = DpScan::new(&config, dp).unwrap();
        (config, scan)
    }

    /// Issue 16: a virtual day of the default daemon's scanning (86,400 steps of `step_s` =
    /// 1 s) with sides that never see the target. At every step the daemon's own policy plans
    /// exactly what a fresh planner started from its belief plans, and the belief sums to 1
    /// within 1e-12 (with the closed-form normaliser it had drifted to 0.10 by step 300).
    #[test]
    fn a_virtual_day_of_the_default_daemon_plans_as_a_fresh_planner_would() {
        let (config, mut scan) = dp();
        let crate::config::PlannerKind::MarkovDp(dp) = &config.planner.kind else {
            panic!("the default uses the DP planner");
        };
        let model = model_from_config(&config, dp).unwrap();
        let step = Duration::from_secs_f64(config.planner.step_s);
        let steps = (86_400.0 / config.planner.step_s).round() as u64;
        assert_eq!(steps, 86_400, "the default step is one second");
        let mut now = Duration::ZERO;
        let mut requests = scan.start();
        let mut regions_seen = std::collections::BTreeSet::new();
        for k in 0..steps {
            // Each side arrives, inspects its region and sees nothing.
            for (side, request) in &requests {
                scan.report(
                    *side,
                    now,
                    SideReportKind::Inspected {
                        region: request.region,
                        score: None,
                    },
                );
            }
            now += step;
            let positions = scan.positions().to_vec();
            requests = scan.tick(now);
            assert_eq!(requests.len(), config.sides.len(), "step {k}");
            let mass: f64 = scan.belief().iter().sum();
            assert!(
                (mass - 1.0).abs() < 1e-12,
                "step {k}: the belief sums to {mass}"
            );
            let belief = Belief::try_new(scan.belief().to_vec(), model.size()).unwrap();
            let fresh = Planner::new(model.clone())
                .plan(&belief, &positions)
                .unwrap();
            let daemon: Vec<usize> = requests.iter().map(|(_, r)| r.region).collect();
            assert_eq!(daemon, fresh.action.0, "step {k}");
            assert_eq!(scan.last_horizon(), Some(dp.horizon), "step {k}");
            regions_seen.extend(daemon);
        }
        // Still scanning, not repeating one joint action.
        assert!(regions_seen.len() >= 6, "{regions_seen:?}");
    }

    #[test]
    fn the_first_action_is_the_planners_and_inside_each_sides_regions() {
        let (config, mut scan) = dp();
        let first = scan.start();
        assert_eq!(first.len(), 2);
        for (side, request) in &first {
            assert!(config.sides[*side].regions.contains(&request.region));
        }
        // Same as asking the planner directly from the stationary belief.
        let model = model_from_config(
            &config,
            match &config.planner.kind {
                crate::config::PlannerKind::MarkovDp(dp) => dp,
                _ => unreachable!(),
            },
        )
        .unwrap();
        let planner = Planner::new(model);
        let belief = planner.initial_belief(&InitialBelief::Stationary).unwrap();
        let plan = planner
            .plan(&belief, &planner.model().start_positions())
            .unwrap();
        assert_eq!(
            first.iter().map(|(_, r)| r.region).collect::<Vec<_>>(),
            plan.action.0
        );
    }

    #[test]
    fn a_step_waits_for_every_scanning_side_and_updates_the_belief() {
        let (_, mut scan) = dp();
        let first = scan.start();
        let before = scan.belief().to_vec();
        let (r0, r1) = (first[0].1.region, first[1].1.region);
        scan.report(
            0,
            Duration::from_secs(1),
            SideReportKind::Inspected {
                region: r0,
                score: None,
            },
        );
        assert!(
            scan.tick(Duration::from_secs(5)).is_empty(),
            "side 1 has not looked yet"
        );
        scan.report(
            1,
            Duration::from_secs(2),
            SideReportKind::Inspected {
                region: r1,
                score: None,
            },
        );
        assert!(
            scan.tick(Duration::from_millis(2500)).is_empty(),
            "side 1 still dwells"
        );
        let next = scan.tick(Duration::from_secs(3));
        assert_eq!(next.len(), 2);
        // The inspected regions lost probability (T_i, then A).
        assert!(scan.belief()[r0] < before[r0]);
    }

    #[test]
    fn with_others_look_a_side_that_can_reach_the_target_goes_there() {
        let mut config = Config::embedded_default().unwrap();
        let crate::config::PlannerKind::MarkovDp(dp) = &mut config.planner.kind else {
            panic!("the default uses the DP planner");
        };
        dp.others_look_at_target = true;
        let dp = dp.clone();
        let mut scan = DpScan::new(&config, &dp).unwrap();
        scan.start();
        // Side 0 (right) sees the target on region 1, which the left side reaches too.
        scan.positions[0] = 1;
        scan.report(0, Duration::from_secs(1), SideReportKind::TargetInView);
        let looks = scan.tick(Duration::from_secs(1));
        assert_eq!(
            looks
                .iter()
                .map(|(s, r)| (*s, r.region))
                .collect::<Vec<_>>(),
            vec![(1, 1)]
        );
        // Not found there: the left side scans again.
        scan.report(
            1,
            Duration::from_secs(2),
            SideReportKind::Inspected {
                region: 1,
                score: None,
            },
        );
        assert!(!scan.tracking[1]);
    }

    #[test]
    fn a_side_with_the_target_stops_scanning_and_the_other_goes_on() {
        let (_, mut scan) = dp();
        let first = scan.start();
        let r0 = first[0].1.region;
        scan.report(0, Duration::from_secs(1), SideReportKind::TargetInView);
        assert_eq!(scan.belief()[r0], 1.0);
        scan.report(
            1,
            Duration::from_secs(1),
            SideReportKind::Inspected {
                region: first[1].1.region,
                score: None,
            },
        );
        let next = scan.tick(Duration::from_secs(3));
        assert_eq!(next.iter().map(|(s, _)| *s).collect::<Vec<_>>(), vec![1]);
        // Side 0 loses the target: it scans again from a belief around r0.
        scan.report(
            0,
            Duration::from_secs(4),
            SideReportKind::Inspected {
                region: r0,
                score: None,
            },
        );
        assert!(scan.belief()[r0] > 0.5);
    }

    #[test]
    fn a_target_lost_elsewhere_centres_the_belief_there_and_scanning_resumes() {
        let (_, mut scan) = dp();
        scan.start();
        scan.positions[0] = 1;
        scan.report(0, Duration::from_secs(1), SideReportKind::TargetInView);
        // Tracking followed it to region 3 (reachable by the right side) and lost it.
        scan.report(
            0,
            Duration::from_secs(4),
            SideReportKind::TargetLost { region: 3 },
        );
        assert!(!scan.tracking[0]);
        assert_eq!(scan.positions[0], 3);
        let belief = scan.belief();
        let most_likely = (0..belief.len())
            .max_by(|&a, &b| belief[a].total_cmp(&belief[b]))
            .unwrap_or(0);
        assert_eq!(most_likely, 3, "{belief:?}");
        // Both sides have looked: the next step is planned for both after the dwell.
        scan.report(
            1,
            Duration::from_secs(4),
            SideReportKind::Inspected {
                region: scan.positions[1],
                score: None,
            },
        );
        assert_eq!(scan.tick(Duration::from_secs(6)).len(), 2);
    }
}

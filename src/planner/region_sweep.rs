//! The region sweep: the scanning the daemon does until the planner of
//! chapter 5 drives it.
//!
//! Each side visits its own regions in the configured order, one search step
//! (`step_s`) on each after arriving, and starts again; a side whose camera
//! has the target in view stays where it is until the target is gone. It is a
//! raster scan, no more: it keeps no belief and does not coordinate the sides.

use std::time::Duration;

use crate::config::Config;
use crate::messages::{ScanRequest, SideIndex, SideReportKind};

#[derive(Debug, Clone, PartialEq)]
struct SweepSide {
    regions: Vec<usize>,
    /// Index into `regions` of the region requested now.
    current: usize,
    /// When the camera reported being on the region with nothing in view.
    inspected_at: Option<Duration>,
    target_in_view: bool,
}

#[derive(Debug, Clone, PartialEq)]
pub(crate) struct RegionSweep {
    sides: Vec<SweepSide>,
    step: Duration,
    ring: crate::config::RingRegions,
    steps: u64,
}

impl RegionSweep {
    pub(crate) fn new(config: &Config) -> RegionSweep {
        let sides = config
            .sides
            .iter()
            .map(|side| SweepSide {
                current: side
                    .regions
                    .iter()
                    .position(|&r| r == side.start_region)
                    .unwrap_or(0),
                regions: side.regions.clone(),
                inspected_at: None,
                target_in_view: false,
            })
            .collect();
        RegionSweep {
            sides,
            step: Duration::from_secs_f64(config.planner.step_s),
            ring: config.regions.clone(),
            steps: 0,
        }
    }

    fn request(&mut self, side: SideIndex) -> ScanRequest {
        let region = self.sides[side].regions[self.sides[side].current];
        let request = self.ring.scan_request(self.steps, region);
        self.steps += 1;
        request
    }

    /// The first request of every side.
    pub(crate) fn start(&mut self) -> Vec<(SideIndex, ScanRequest)> {
        (0..self.sides.len())
            .map(|s| (s, self.request(s)))
            .collect()
    }

    /// A side's report.
    pub(crate) fn report(&mut self, side: SideIndex, at: Duration, kind: SideReportKind) {
        let Some(state) = self.sides.get_mut(side) else {
            return;
        };
        match kind {
            SideReportKind::TargetInView => {
                state.target_in_view = true;
                state.inspected_at = None;
            }
            SideReportKind::Inspected { region, .. } => {
                if state.regions[state.current] == region {
                    state.target_in_view = false;
                    state.inspected_at.get_or_insert(at);
                }
            }
            SideReportKind::TargetLost { region } => {
                // The sweep goes on from the region where the target is expected.
                if let Some(index) = state.regions.iter().position(|&r| r == region) {
                    state.current = index;
                }
                state.target_in_view = false;
                state.inspected_at = Some(at);
            }
        }
    }

    /// The new requests due at `now`.
    pub(crate) fn tick(&mut self, now: Duration) -> Vec<(SideIndex, ScanRequest)> {
        let mut due = Vec::new();
        for side in 0..self.sides.len() {
            let state = &mut self.sides[side];
            let finished = state
                .inspected_at
                .is_some_and(|at| !state.target_in_view && now >= at + self.step);
            if finished {
                state.current = (state.current + 1) % state.regions.len();
                state.inspected_at = None;
                due.push((side, self.request(side)));
            }
        }
        due
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sweep() -> RegionSweep {
        RegionSweep::new(&Config::embedded_default().unwrap())
    }

    #[test]
    fn sides_start_on_their_start_region() {
        let mut s = sweep();
        let first = s.start();
        assert_eq!(first.len(), 2);
        assert_eq!(first[0].1.region, 1);
        assert_eq!(first[1].1.region, 1);
    }

    #[test]
    fn a_side_moves_on_one_step_after_inspecting() {
        let mut s = sweep();
        s.start();
        s.report(
            0,
            Duration::from_secs(1),
            SideReportKind::Inspected {
                region: 1,
                score: None,
            },
        );
        assert!(s.tick(Duration::from_millis(1900)).is_empty());
        let due = s.tick(Duration::from_secs(2));
        assert_eq!(due.len(), 1);
        assert_eq!((due[0].0, due[0].1.region), (0, 2));
    }

    #[test]
    fn a_side_with_the_target_in_view_stays() {
        let mut s = sweep();
        s.start();
        s.report(1, Duration::from_secs(1), SideReportKind::TargetInView);
        assert!(s.tick(Duration::from_secs(10)).is_empty());
        s.report(
            1,
            Duration::from_secs(11),
            SideReportKind::Inspected {
                region: 1,
                score: None,
            },
        );
        let due = s.tick(Duration::from_secs(12));
        assert_eq!((due[0].0, due[0].1.region), (1, 6));
    }
}

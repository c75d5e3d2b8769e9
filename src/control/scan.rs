//! The scanning controller of one side (pure core).
//!
//! What it does, honestly: it turns the planner's region into PTU position
//! targets (a saccade to a virtual target at the region centre, thesis 6.3,
//! here left to the unit's own trapezoidal profile), says when the camera has
//! arrived, and reports whether the target is in view. When the target is in
//! view it holds the head still: smooth pursuit and the MPC saccades are the
//! tracking controller's job, which replaces this hold.
//!
//! During a saccade image processing is ignored (thesis 6.4), so a blurred
//! frame taken on the way is never reported as an inspection.

use serde::Serialize;

use crate::config::{PtuConfig, wrap_deg};
use crate::messages::{
    Axis, Detection, Measurement, PtuCommand, PtuFeedback, ScanRequest, SideReportKind,
};

/// The side's mode, as recorded.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub(crate) enum Mode {
    /// No request from the planner yet.
    Idle,
    /// Moving to the requested region.
    ScanSaccade,
    /// On the region, target not in view.
    Inspect,
    /// Target in view: holding still.
    TargetInView,
}

/// Positions within this many steps of the target count as arrived.
pub(crate) const ARRIVED_TOLERANCE_POS: i32 = 4;

/// Frames without a detection before the target counts as gone.
pub(crate) const LOST_AFTER_FRAMES: u32 = 5;

#[derive(Debug, Clone, PartialEq)]
pub struct ScanController {
    mount_yaw_deg: f64,
    ptu: PtuConfig,
    mode: Mode,
    request: Option<ScanRequest>,
    goal_pos: Option<(i32, i32)>,
    /// When the driver first read the unit on the saccade's goal (clock
    /// seconds): frames exposed before it were taken on the move.
    arrived_at_s: Option<f64>,
    frames_without_target: u32,
}

/// What one cycle produced.
#[derive(Debug, Clone, PartialEq, Default)]
pub(crate) struct CycleOutput {
    pub(crate) commands: Vec<PtuCommand>,
    /// What to tell the planner, if anything changed.
    pub(crate) report: Option<SideReportKind>,
}

impl ScanController {
    pub fn new(mount_yaw_deg: f64, ptu: PtuConfig) -> ScanController {
        ScanController {
            mount_yaw_deg,
            ptu,
            mode: Mode::Idle,
            request: None,
            goal_pos: None,
            arrived_at_s: None,
            frames_without_target: 0,
        }
    }

    pub(crate) fn mode(&self) -> Mode {
        self.mode
    }

    pub(crate) fn region(&self) -> Option<usize> {
        self.request.map(|r| r.region)
    }

    /// The PTU positions that point the camera at a head-frame direction,
    /// clamped to the unit's limits (pan against pan limits, tilt against tilt).
    pub(crate) fn positions_for(&self, azimuth_deg: f64, elevation_deg: f64) -> (i32, i32) {
        let per_pos = self.ptu.deg_per_pos();
        let pan = (wrap_deg(azimuth_deg - self.mount_yaw_deg) / per_pos).round() as i32;
        let tilt = (elevation_deg / per_pos).round() as i32;
        (
            pan.clamp(self.ptu.pan_min_pos, self.ptu.pan_max_pos),
            tilt.clamp(self.ptu.tilt_min_pos, self.ptu.tilt_max_pos),
        )
    }

    /// One control cycle: the planner's latest request, the driver's latest
    /// feedback, and what vision saw in the newest frame.
    pub(crate) fn step(
        &mut self,
        request: Option<ScanRequest>,
        feedback: &PtuFeedback,
        frame: &Measurement,
    ) -> CycleOutput {
        let detection = frame.detection.as_ref();
        let mut out = CycleOutput::default();
        if let Some(request) = request {
            if self.request.map(|r| r.step) != Some(request.step) {
                self.start_saccade(request, &mut out);
            }
        }
        match self.mode {
            Mode::Idle => {}
            Mode::ScanSaccade => {
                if self.arrived_at_s.is_none() && self.arrived(feedback) {
                    self.arrived_at_s = Some(feedback.read_at_s);
                }
                // The region is inspected on a frame exposed once the unit
                // stood on it and searched by vision: the frames of the last
                // part of the swing (one or two with the camera's latency)
                // are blurred, off the region or left unsearched, and a miss
                // there would tell the planner the region is empty (thesis
                // 6.4: no image processing during a saccade).
                let exposed_on_goal = self
                    .arrived_at_s
                    .is_some_and(|at| frame.captured.as_secs_f64() >= at);
                if exposed_on_goal && frame.searched {
                    self.mode = Mode::Inspect;
                    self.look(detection, &mut out, true);
                }
            }
            Mode::Inspect => self.look(detection, &mut out, false),
            Mode::TargetInView => {
                if detection.is_some() {
                    self.frames_without_target = 0;
                } else {
                    self.frames_without_target += 1;
                    if self.frames_without_target >= LOST_AFTER_FRAMES {
                        self.mode = Mode::Inspect;
                        out.report = self.inspected();
                    }
                }
            }
        }
        out
    }

    fn start_saccade(&mut self, request: ScanRequest, out: &mut CycleOutput) {
        let (pan, tilt) = self.positions_for(request.azimuth_deg, request.elevation_deg);
        let previous = self.goal_pos;
        if previous.map(|p| p.0) != Some(pan) {
            out.commands.push(PtuCommand::Position {
                axis: Axis::Pan,
                position_pos: pan,
            });
        }
        if previous.map(|p| p.1) != Some(tilt) {
            out.commands.push(PtuCommand::Position {
                axis: Axis::Tilt,
                position_pos: tilt,
            });
        }
        self.request = Some(request);
        self.goal_pos = Some((pan, tilt));
        self.arrived_at_s = None;
        self.mode = Mode::ScanSaccade;
    }

    /// On the goal by what the driver last read; never while the head is
    /// unavailable (its positions are then only the last ones known).
    /// Tracking has ended without the target: the side inspects again and
    /// waits for the planner's next request.
    pub(crate) fn target_lost(&mut self) {
        self.mode = Mode::Inspect;
        self.frames_without_target = 0;
        // The unit was driven elsewhere in velocity mode: the next request must
        // be sent in full even if it names the same positions.
        self.goal_pos = None;
    }

    fn arrived(&self, feedback: &PtuFeedback) -> bool {
        feedback.available
            && self.goal_pos.is_some_and(|(pan, tilt)| {
                (feedback.pan_pos - pan).abs() <= ARRIVED_TOLERANCE_POS
                    && (feedback.tilt_pos - tilt).abs() <= ARRIVED_TOLERANCE_POS
            })
    }

    fn look(&mut self, detection: Option<&Detection>, out: &mut CycleOutput, just_arrived: bool) {
        if detection.is_some() {
            self.mode = Mode::TargetInView;
            self.frames_without_target = 0;
            out.report = Some(SideReportKind::TargetInView);
        } else if just_arrived {
            out.report = self.inspected();
        }
    }

    fn inspected(&self) -> Option<SideReportKind> {
        self.request.map(|r| SideReportKind::Inspected {
            region: r.region,
            score: None,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::PtuPort;

    fn ptu() -> PtuConfig {
        PtuConfig {
            port: PtuPort::Sim,
            baud: 9600,
            resolution_arcsec: 185.1428,
            pan_min_pos: -3090,
            pan_max_pos: 3090,
            tilt_min_pos: -907,
            tilt_max_pos: 604,
            max_speed_pos_s: 2902,
            min_speed_pos_s: 31,
            base_speed_pos_s: 1000,
            accel_pos_s2: 2000,
            command_budget_per_s: 10.0,
            protocol: crate::config::PtuProtocol::Auto,
            binary_command_budget_per_s: 30.0,
        }
    }

    fn feedback(pan_pos: i32, tilt_pos: i32) -> PtuFeedback {
        PtuFeedback {
            pan_pos,
            tilt_pos,
            ..PtuFeedback::initial(true)
        }
    }

    fn request(step: u64, azimuth_deg: f64) -> ScanRequest {
        ScanRequest {
            step,
            region: step as usize + 1,
            azimuth_deg,
            elevation_deg: 0.0,
        }
    }

    /// A searched frame exposed at `captured_s`.
    fn seen(detection: Option<Detection>, captured_s: f64) -> Measurement {
        Measurement {
            side: 0,
            frame_index: 0,
            captured: std::time::Duration::from_secs_f64(captured_s),
            detection,
            searched: true,
            best_score: None,
            frames_dropped: 0,
        }
    }

    const DETECTION: Detection = Detection {
        x_px: 100.0,
        y_px: 100.0,
        area_px: 50,
        delta_psi_deg: 1.0,
        delta_theta_deg: 0.0,
        score: None,
    };

    #[test]
    fn a_region_becomes_position_commands_once() {
        let mut c = ScanController::new(-90.0, ptu());
        let out = c.step(Some(request(0, -36.0)), &feedback(0, 0), &seen(None, 0.0));
        // -36 deg azimuth from a -90 mount is pan +54 deg = 1050 positions.
        assert_eq!(
            out.commands,
            vec![
                PtuCommand::Position {
                    axis: Axis::Pan,
                    position_pos: 1050
                },
                PtuCommand::Position {
                    axis: Axis::Tilt,
                    position_pos: 0
                }
            ]
        );
        let again = c.step(Some(request(0, -36.0)), &feedback(500, 0), &seen(None, 0.0));
        assert!(again.commands.is_empty());
        assert_eq!(c.mode(), Mode::ScanSaccade);
    }

    #[test]
    fn detections_during_a_saccade_are_ignored_then_reported_on_arrival() {
        let mut c = ScanController::new(-90.0, ptu());
        c.step(Some(request(0, -36.0)), &feedback(0, 0), &seen(None, 0.0));
        let moving = c.step(
            Some(request(0, -36.0)),
            &feedback(600, 0),
            &seen(Some(DETECTION), 0.0),
        );
        assert_eq!(moving.report, None);
        let arrived = c.step(
            Some(request(0, -36.0)),
            &feedback(1048, 2),
            &seen(Some(DETECTION), 0.0),
        );
        assert_eq!(arrived.report, Some(SideReportKind::TargetInView));
        assert_eq!(c.mode(), Mode::TargetInView);
    }

    #[test]
    fn an_empty_region_is_reported_inspected_and_a_lost_target_too() {
        let mut c = ScanController::new(-90.0, ptu());
        c.step(Some(request(0, -36.0)), &feedback(0, 0), &seen(None, 0.0));
        let out = c.step(None, &feedback(1050, 0), &seen(None, 0.0));
        assert_eq!(
            out.report,
            Some(SideReportKind::Inspected {
                region: 1,
                score: None
            })
        );
        c.step(None, &feedback(1050, 0), &seen(Some(DETECTION), 0.0));
        for _ in 1..LOST_AFTER_FRAMES {
            assert_eq!(
                c.step(None, &feedback(1050, 0), &seen(None, 0.0)).report,
                None
            );
        }
        let lost = c.step(None, &feedback(1050, 0), &seen(None, 0.0));
        assert_eq!(
            lost.report,
            Some(SideReportKind::Inspected {
                region: 1,
                score: None
            })
        );
    }

    #[test]
    fn a_region_is_judged_on_a_frame_exposed_after_the_arrival() {
        let mut c = ScanController::new(-90.0, ptu());
        c.step(Some(request(0, -36.0)), &feedback(0, 0), &seen(None, 0.0));
        let on_goal = PtuFeedback {
            read_at_s: 1.0,
            ..feedback(1050, 0)
        };
        // The newest frame was exposed on the move (0.97 s): no verdict yet.
        assert_eq!(c.step(None, &on_goal, &seen(None, 0.97)).report, None);
        assert_eq!(c.mode(), Mode::ScanSaccade);
        // A detection on the move is not taken either.
        assert_eq!(
            c.step(None, &on_goal, &seen(Some(DETECTION), 0.99)).report,
            None
        );
        assert_eq!(c.mode(), Mode::ScanSaccade);
        // The first frame exposed on the goal decides.
        let judged = c.step(None, &on_goal, &seen(None, 1.003));
        assert_eq!(
            judged.report,
            Some(SideReportKind::Inspected {
                region: 1,
                score: None
            })
        );
        assert_eq!(c.mode(), Mode::Inspect);
        // A new request starts the wait again.
        c.step(Some(request(1, 0.0)), &on_goal, &seen(None, 1.1));
        let on_second = PtuFeedback {
            read_at_s: 2.0,
            ..feedback(1750, 0)
        };
        assert_eq!(c.step(None, &on_second, &seen(None, 1.5)).report, None);
        assert_eq!(c.mode(), Mode::ScanSaccade);
    }

    #[test]
    fn an_unsearched_frame_says_nothing_about_the_region() {
        let mut c = ScanController::new(-90.0, ptu());
        c.step(Some(request(0, -36.0)), &feedback(0, 0), &seen(None, 0.0));
        let unsearched = Measurement {
            searched: false,
            ..seen(None, 0.0)
        };
        assert_eq!(c.step(None, &feedback(1050, 0), &unsearched).report, None);
        assert_eq!(c.mode(), Mode::ScanSaccade);
        let judged = c.step(None, &feedback(1050, 0), &seen(None, 0.0));
        assert!(matches!(
            judged.report,
            Some(SideReportKind::Inspected { region: 1, .. })
        ));
    }

    #[test]
    fn an_unavailable_head_never_counts_as_arrived() {
        let mut c = ScanController::new(-90.0, ptu());
        c.step(Some(request(0, -36.0)), &feedback(0, 0), &seen(None, 0.0));
        let gone = PtuFeedback {
            available: false,
            ..feedback(1050, 0)
        };
        assert_eq!(c.step(None, &gone, &seen(None, 0.0)).report, None);
        assert_eq!(c.mode(), Mode::ScanSaccade);
    }

    #[test]
    fn unreachable_directions_are_clamped_to_this_axis_limits() {
        let c = ScanController::new(0.0, ptu());
        assert_eq!(c.positions_for(170.0, 80.0), (3090, 604));
        assert_eq!(c.positions_for(-170.0, -80.0), (-3090, -907));
    }
}

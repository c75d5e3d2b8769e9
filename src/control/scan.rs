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
use crate::messages::{Axis, Detection, PtuCommand, PtuFeedback, ScanRequest, SideReportKind};

/// The side's mode, as recorded.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Mode {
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
pub const ARRIVED_TOLERANCE_POS: i32 = 4;

/// Frames without a detection before the target counts as gone.
pub const LOST_AFTER_FRAMES: u32 = 5;

#[derive(Debug, Clone, PartialEq)]
pub struct ScanController {
    mount_yaw_deg: f64,
    ptu: PtuConfig,
    mode: Mode,
    request: Option<ScanRequest>,
    goal_pos: Option<(i32, i32)>,
    frames_without_target: u32,
}

/// What one cycle produced.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct CycleOutput {
    pub commands: Vec<PtuCommand>,
    /// What to tell the planner, if anything changed.
    pub report: Option<SideReportKind>,
}

impl ScanController {
    pub fn new(mount_yaw_deg: f64, ptu: PtuConfig) -> ScanController {
        ScanController {
            mount_yaw_deg,
            ptu,
            mode: Mode::Idle,
            request: None,
            goal_pos: None,
            frames_without_target: 0,
        }
    }

    pub fn mode(&self) -> Mode {
        self.mode
    }

    pub fn region(&self) -> Option<usize> {
        self.request.map(|r| r.region)
    }

    /// The PTU positions that point the camera at a head-frame direction,
    /// clamped to the unit's limits (pan against pan limits, tilt against tilt).
    pub fn positions_for(&self, azimuth_deg: f64, elevation_deg: f64) -> (i32, i32) {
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
    pub fn step(
        &mut self,
        request: Option<ScanRequest>,
        feedback: &PtuFeedback,
        detection: Option<&Detection>,
    ) -> CycleOutput {
        let mut out = CycleOutput::default();
        if let Some(request) = request {
            if self.request.map(|r| r.step) != Some(request.step) {
                self.start_saccade(request, &mut out);
            }
        }
        match self.mode {
            Mode::Idle => {}
            Mode::ScanSaccade => {
                if self.arrived(feedback) {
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
        self.mode = Mode::ScanSaccade;
    }

    /// On the goal by what the driver last read; never while the head is
    /// unavailable (its positions are then only the last ones known).
    /// Tracking has ended without the target: the side inspects again and
    /// waits for the planner's next request.
    pub fn target_lost(&mut self) {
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
        let out = c.step(Some(request(0, -36.0)), &feedback(0, 0), None);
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
        let again = c.step(Some(request(0, -36.0)), &feedback(500, 0), None);
        assert!(again.commands.is_empty());
        assert_eq!(c.mode(), Mode::ScanSaccade);
    }

    #[test]
    fn detections_during_a_saccade_are_ignored_then_reported_on_arrival() {
        let mut c = ScanController::new(-90.0, ptu());
        c.step(Some(request(0, -36.0)), &feedback(0, 0), None);
        let moving = c.step(Some(request(0, -36.0)), &feedback(600, 0), Some(&DETECTION));
        assert_eq!(moving.report, None);
        let arrived = c.step(
            Some(request(0, -36.0)),
            &feedback(1048, 2),
            Some(&DETECTION),
        );
        assert_eq!(arrived.report, Some(SideReportKind::TargetInView));
        assert_eq!(c.mode(), Mode::TargetInView);
    }

    #[test]
    fn an_empty_region_is_reported_inspected_and_a_lost_target_too() {
        let mut c = ScanController::new(-90.0, ptu());
        c.step(Some(request(0, -36.0)), &feedback(0, 0), None);
        let out = c.step(None, &feedback(1050, 0), None);
        assert_eq!(
            out.report,
            Some(SideReportKind::Inspected {
                region: 1,
                score: None
            })
        );
        c.step(None, &feedback(1050, 0), Some(&DETECTION));
        for _ in 1..LOST_AFTER_FRAMES {
            assert_eq!(c.step(None, &feedback(1050, 0), None).report, None);
        }
        let lost = c.step(None, &feedback(1050, 0), None);
        assert_eq!(
            lost.report,
            Some(SideReportKind::Inspected {
                region: 1,
                score: None
            })
        );
    }

    #[test]
    fn an_unavailable_head_never_counts_as_arrived() {
        let mut c = ScanController::new(-90.0, ptu());
        c.step(Some(request(0, -36.0)), &feedback(0, 0), None);
        let gone = PtuFeedback {
            available: false,
            ..feedback(1050, 0)
        };
        assert_eq!(c.step(None, &gone, None).report, None);
        assert_eq!(c.mode(), Mode::ScanSaccade);
    }

    #[test]
    fn unreachable_directions_are_clamped_to_this_axis_limits() {
        let c = ScanController::new(0.0, ptu());
        assert_eq!(c.positions_for(170.0, 80.0), (3090, 604));
        assert_eq!(c.positions_for(-170.0, -80.0), (-3090, -907));
    }
}

//! The whole controller of one side (pure core): scanning as the planner
//! asks, tracking once the target is in view, and back (thesis 6.4).
//!
//! [`ScanController`] moves the camera to the planner's regions and says when
//! the target is in view; from then on a [`Tracker`] drives the unit in pure
//! velocity mode with pursuit and saccades, until the target is lost for good,
//! when the side hands back to the planner with the region where the target is
//! expected.

use serde::Serialize;

use crate::config::{RingRegions, wrap_deg};
use crate::control::law::AxisLaw;
use crate::control::scan::{self, ScanController};
use crate::control::tracking::{
    AxisFeedback, TrackMode, TrackStep, Tracker, TrackerAxes, TrackingSettings,
};
use crate::messages::{Axis, Measurement, PtuCommand, PtuFeedback, ScanRequest, SideReportKind};
use crate::ptu::motion::axis::AxisLimits;

/// The side's mode, as recorded and reported.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub(crate) enum SideMode {
    /// No request from the planner yet.
    Idle,
    /// Moving to the planner's region (the unit's own trapezoidal move).
    ScanSaccade,
    /// On the region, target not in view.
    Inspect,
    /// Smooth pursuit (6.2).
    Pursuit,
    /// A saccade after the target (6.3).
    Saccade,
    /// Looking for the target at the centre after a saccade or a loss.
    Reacquire,
}

impl SideMode {
    pub(crate) fn is_tracking(self) -> bool {
        matches!(
            self,
            SideMode::Pursuit | SideMode::Saccade | SideMode::Reacquire
        )
    }
}

impl From<TrackMode> for SideMode {
    fn from(mode: TrackMode) -> Self {
        match mode {
            TrackMode::Pursuit => SideMode::Pursuit,
            TrackMode::Saccade => SideMode::Saccade,
            TrackMode::Reacquire => SideMode::Reacquire,
        }
    }
}

/// Makes the per-axis laws a tracker runs (the MPC tables or the PID baseline).
pub trait LawSource: Send + Sync {
    fn law(&self, axis: Axis) -> Box<dyn AxisLaw + Send + Sync>;
    /// What the configuration calls it (`"mpc"`, `"pid"`).
    fn name(&self) -> &'static str;
}

/// What one cycle of the side produced.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct SideCycle {
    pub commands: Vec<PtuCommand>,
    pub(crate) report: Option<SideReportKind>,
    /// The tracker's decision, while tracking.
    pub(crate) track: Option<TrackStep>,
}

/// Speed changes smaller than this are not sent, positions/s.
pub(crate) const SPEED_DEADBAND_POS_S: i32 = 4;

pub struct SideController {
    scan: ScanController,
    laws: std::sync::Arc<dyn LawSource>,
    settings: TrackingSettings,
    dynamics: [AxisLimits; 2],
    deg_per_pos: f64,
    mount_yaw_deg: f64,
    regions: RingRegions,
    tracker: Option<Tracker>,
    /// The speeds last sent per axis, so an unchanged wish is not sent again.
    sent_speed: [Option<i32>; 2],
}

impl SideController {
    pub fn new(
        scan: ScanController,
        laws: std::sync::Arc<dyn LawSource>,
        settings: TrackingSettings,
        ptu: &crate::config::PtuConfig,
        mount_yaw_deg: f64,
        regions: RingRegions,
    ) -> SideController {
        let dynamics = |axis: Axis| {
            let (min_pos, max_pos) = ptu.limits_pos(axis);
            AxisLimits {
                base_speed_pos_s: f64::from(ptu.base_speed_pos_s),
                accel_pos_s2: f64::from(ptu.accel_pos_s2),
                max_speed_pos_s: f64::from(ptu.max_speed_pos_s),
                min_pos,
                max_pos,
            }
        };
        SideController {
            scan,
            laws,
            settings,
            dynamics: [dynamics(Axis::Pan), dynamics(Axis::Tilt)],
            deg_per_pos: ptu.deg_per_pos(),
            mount_yaw_deg,
            regions,
            tracker: None,
            sent_speed: [None; 2],
        }
    }

    pub(crate) fn mode(&self) -> SideMode {
        match &self.tracker {
            Some(t) => t.mode().into(),
            None => match self.scan.mode() {
                scan::Mode::Idle => SideMode::Idle,
                scan::Mode::ScanSaccade => SideMode::ScanSaccade,
                // The scan controller's hold is never left in place: tracking takes over.
                scan::Mode::Inspect | scan::Mode::TargetInView => SideMode::Inspect,
            },
        }
    }

    pub(crate) fn region(&self) -> Option<usize> {
        self.scan.region()
    }

    /// One cycle at `now_s` on the newest measurement.
    pub fn step(
        &mut self,
        now_s: f64,
        request: Option<ScanRequest>,
        feedback: &PtuFeedback,
        measurement: &Measurement,
    ) -> SideCycle {
        if self.tracker.is_some() {
            return self.track(now_s, feedback, measurement);
        }
        if self.scan.mode() == scan::Mode::Idle {
            // In view before the planner has said anything (a camera started
            // on the target): track it rather than look away.
            if self.acquire(now_s, feedback, measurement) {
                return SideCycle {
                    report: Some(SideReportKind::TargetInView),
                    ..SideCycle::default()
                };
            }
        }
        let out = self.scan.step(request, feedback, measurement);
        let cycle = SideCycle {
            commands: out.commands,
            report: out.report,
            track: None,
        };
        if matches!(cycle.report, Some(SideReportKind::TargetInView)) {
            self.acquire(now_s, feedback, measurement);
        }
        cycle
    }

    /// Starts tracking on the measurement's detection; false without one.
    fn acquire(&mut self, now_s: f64, feedback: &PtuFeedback, measurement: &Measurement) -> bool {
        let Some(detection) = &measurement.detection else {
            return false;
        };
        let captured_s = measurement.captured.as_secs_f64();
        let head = [f64::from(feedback.pan_pos), f64::from(feedback.tilt_pos)];
        let axes = TrackerAxes {
            pan: (self.laws.law(Axis::Pan), self.dynamics[0]),
            tilt: (self.laws.law(Axis::Tilt), self.dynamics[1]),
        };
        self.tracker = Some(Tracker::acquire(
            self.settings,
            self.deg_per_pos,
            axes,
            now_s,
            captured_s,
            head,
            detection,
        ));
        self.sent_speed = [None; 2];
        tracing::info!(law = self.laws.name(), "target in view: tracking");
        true
    }

    fn track(&mut self, now_s: f64, feedback: &PtuFeedback, m: &Measurement) -> SideCycle {
        let Some(tracker) = self.tracker.as_mut() else {
            return SideCycle::default();
        };
        let axis_feedback = |axis: Axis, position: i32| {
            let (speed, at) = feedback.speed(axis);
            AxisFeedback {
                applied_speed: at.map(|at_s| (f64::from(speed), at_s)),
                read_position: feedback
                    .available
                    .then_some((f64::from(position), feedback.read_at_s)),
            }
        };
        let fb = [
            axis_feedback(Axis::Pan, feedback.pan_pos),
            axis_feedback(Axis::Tilt, feedback.tilt_pos),
        ];
        tracing::trace!(now_s, pan_applied = ?fb[0].applied_speed, read = ?fb[0].read_position, "feedback");
        let step = tracker.step(now_s, m.captured.as_secs_f64(), m.detection.as_ref(), fb);
        for t in &step.transitions {
            tracing::info!(from = ?t.from, to = ?t.to, reason = %t.reason, "tracking mode");
        }
        let mut cycle = SideCycle::default();
        if let Some(lost) = step.lost {
            // Hand back to scanning where the target is expected (6.4).
            let azimuth = wrap_deg(self.mount_yaw_deg + lost.pan_deg);
            let region = self.regions.nearest(azimuth);
            tracing::info!(azimuth, region, "target lost: back to scanning");
            cycle.commands = self.stop_commands();
            cycle.report = Some(SideReportKind::TargetLost { region });
            self.scan.target_lost();
            self.tracker = None;
        } else {
            cycle.commands = self.speed_commands(&step.speed_pos_s);
            // The tracker's head model runs on what was sent before the link
            // confirms it (control::head_model).
            if let Some(tracker) = self.tracker.as_mut() {
                for c in &cycle.commands {
                    if let PtuCommand::Velocity { axis, speed_pos_s } = *c {
                        tracker.sent(axis, f64::from(speed_pos_s));
                    }
                }
            }
        }
        cycle.track = Some(step);
        cycle
    }

    /// Velocity commands for the axes whose wish moved by at least
    /// [`SPEED_DEADBAND_POS_S`] from what was sent (or to a stop): a command
    /// slot is worth more than a speed change of a few positions per second,
    /// which moves the head by a tenth of a position in one frame.
    fn speed_commands(&mut self, speeds: &[f64; 2]) -> Vec<PtuCommand> {
        let mut commands = Vec::new();
        for (k, axis) in [Axis::Pan, Axis::Tilt].into_iter().enumerate() {
            let speed = speeds[k].round() as i32;
            let worth_sending = match self.sent_speed[k] {
                None => true,
                Some(sent) => {
                    (speed - sent).abs() >= SPEED_DEADBAND_POS_S || (speed == 0 && sent != 0)
                }
            };
            if worth_sending {
                self.sent_speed[k] = Some(speed);
                commands.push(PtuCommand::Velocity {
                    axis,
                    speed_pos_s: speed,
                });
            }
        }
        commands
    }

    fn stop_commands(&mut self) -> Vec<PtuCommand> {
        self.sent_speed = [None; 2];
        vec![
            PtuCommand::Velocity {
                axis: Axis::Pan,
                speed_pos_s: 0,
            },
            PtuCommand::Velocity {
                axis: Axis::Tilt,
                speed_pos_s: 0,
            },
        ]
    }
}

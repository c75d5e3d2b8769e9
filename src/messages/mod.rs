//! The messages that flow between the tasks of the graph.
//!
//! Producers and consumers depend on these types, never on each other. Every
//! message carries the time it refers to (time since the start of the run, on
//! the run's [`Clock`](crate::clock::Clock)).
//!
//! It is an invariant that this module depends on nothing else in the crate
//! but the clock: the types several parts share live here, so the arrows
//! between the parts point one way.

mod liveness;

pub(crate) use liveness::{Liveness, LivenessTick};

use std::sync::Arc;
use std::time::Duration;

use serde::Serialize;

/// Index of a head side in `Config::sides`.
pub(crate) type SideIndex = usize;

/// A grey-scale frame from a camera.
#[derive(Debug, Clone)]
pub(crate) struct Frame {
    pub(crate) side: SideIndex,
    /// Counts frames captured by this camera from 0; gaps seen downstream are
    /// frames that were overwritten before anyone took them.
    pub(crate) index: u64,
    /// Exposure time.
    pub(crate) captured: Duration,
    pub(crate) width: u32,
    pub(crate) height: u32,
    /// Row-major, one byte per pixel.
    pub(crate) pixels: Arc<[u8]>,
    /// The unit's (pan, tilt) at exposure as the camera side knows it, degrees:
    /// the simulator's pose, a real unit's last feedback, a recording's
    /// column; `None` if unknown. Vision measures the head's speed from it.
    pub(crate) head_pose_deg: Option<[f64; 2]>,
}

/// What the simulator knows to be true when a frame was exposed. It never
/// travels with the frame: the simulated camera hands it to the recorder
/// (keyed by side and frame), so vision and control only ever see what a
/// real head would.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub(crate) struct FrameTruth {
    /// The head's true pan and tilt at exposure, degrees.
    pub(crate) pan_deg: f64,
    pub(crate) tilt_deg: f64,
    /// The target's head-frame direction, if it is in the world at all.
    pub(crate) target: Option<TargetTruth>,
}

#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub(crate) struct TargetTruth {
    pub(crate) azimuth_deg: f64,
    pub(crate) elevation_deg: f64,
    /// Where its centre projects in the image, if in front of the camera and inside the frame.
    pub(crate) pixel: Option<[f64; 2]>,
    /// Its position, head frame, metres, when it is at a range
    /// (`sim.target.range_m`); absent when infinitely far.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub(crate) position_m: Option<[f64; 3]>,
}

/// What vision made of one frame.
#[derive(Debug, Clone, PartialEq)]
pub struct Measurement {
    pub side: SideIndex,
    pub frame_index: u64,
    pub captured: Duration,
    pub detection: Option<Detection>,
    /// Whether the frame was searched at all (vision leaves frames exposed
    /// while the head swings unsearched): no detection in an unsearched
    /// frame says nothing about the target.
    pub searched: bool,
    /// The best match in the frame, target or not (the planner can weigh it).
    pub best_score: Option<f64>,
    /// Frames this camera produced that vision never saw, up to this one.
    pub frames_dropped: u64,
}

/// What one frame said of the target's line of sight, for the range
/// (`vision::range_task`): every frame sends one, seen or not.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct Sighting {
    pub(crate) side: SideIndex,
    pub(crate) frame_index: u64,
    pub(crate) captured: Duration,
    /// The unit's (pan, tilt) at exposure, degrees, if known (the frame's).
    pub(crate) head_pose_deg: Option<[f64; 2]>,
    /// The detection's measured errors (delta-psi, delta-theta, thesis Fig.
    /// 6.1b) in the unit frame, degrees; `None`: no target in this frame.
    pub(crate) measured_deg: Option<[f64; 2]>,
}

/// A target seen in a frame.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Detection {
    /// Sub-pixel image position of the target's centre.
    pub x_px: f64,
    pub y_px: f64,
    /// How much of the image the detector attributed to the target.
    pub(crate) area_px: u32,
    /// The measured errors in the camera frame (thesis Fig. 6.1b), degrees.
    pub delta_psi_deg: f64,
    pub delta_theta_deg: f64,
    /// The detector's confidence (zero-mean NCC in [-1, 1]); `None` for a
    /// detector without one (the dark-disc detector).
    pub(crate) score: Option<f64>,
}

/// One axis of a pan-tilt unit.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Axis {
    Pan,
    Tilt,
}

impl Axis {
    /// The axis' place in `[pan, tilt]` arrays.
    pub(crate) fn index(self) -> usize {
        match self {
            Axis::Pan => 0,
            Axis::Tilt => 1,
        }
    }
}

/// A command for a PTU, in the unit's own positions.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum PtuCommand {
    /// Absolute position target (`PP<n>` / `TP<n>`), trapezoidal motion.
    Position { axis: Axis, position_pos: i32 },
    /// Signed speed in pure velocity mode (`CV`, then `PS<n>` / `TS<n>`; in the
    /// binary protocol both axes go in one command, 234). 0 stops the axis.
    /// The driver switches the unit between `CI` and `CV` as the commands
    /// need (a switch costs commands of the budget) and bounds the speed by
    /// the configured `max_speed_pos_s`: the speed applied is in the feedback.
    Velocity { axis: Axis, speed_pos_s: i32 },
    /// Decelerate and stop both axes (`H`). The unit stays stopped: any
    /// speed in force is forgotten, and nothing moves until a new command.
    Halt,
}

/// How a PTU link talks to its unit.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum LinkProtocol {
    /// Not known yet (the unit has not answered).
    Unknown,
    /// The ASCII protocol: one axis per command, about 10 commands/s.
    Ascii,
    /// The binary protocol: both speeds in one command, about 30 commands/s.
    Binary,
}

/// What the PTU driver knows of its unit, published after every exchange.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct PtuFeedback {
    /// False while the unit is unreachable (never on the simulated head).
    pub available: bool,
    /// Last read positions and when they were read.
    pub pan_pos: i32,
    pub tilt_pos: i32,
    pub read_at_s: f64,
    /// The last command the unit accepted, and when.
    pub last_applied: Option<AppliedCommand>,
    pub commands_applied: u64,
    pub commands_refused: u64,
    /// The signed speeds in force per axis, positions/s: what the unit last
    /// accepted in velocity mode (0 in position mode, after a halt, or
    /// before any speed), and when it accepted them (`None`: never).
    pub pan_speed_pos_s: i32,
    pub tilt_speed_pos_s: i32,
    pub pan_speed_at_s: Option<f64>,
    pub tilt_speed_at_s: Option<f64>,
    /// The protocol in use and the commands per second the link may spend
    /// in it (the real rate: the controller plans with it).
    pub protocol: LinkProtocol,
    pub commands_per_s: f64,
    /// Commands per second the link really sustained lately while busy
    /// (wire time included); 0 until measured.
    pub measured_commands_per_s: f64,
    /// Limit events (`!P` / `!T`, binary 220 / 221) the unit reported since
    /// the start, per axis (pan, tilt).
    pub limit_events: [u64; 2],
}

impl PtuFeedback {
    /// What is known before the first exchange: positions 0, nothing applied.
    pub fn initial(available: bool) -> PtuFeedback {
        PtuFeedback {
            available,
            pan_pos: 0,
            tilt_pos: 0,
            read_at_s: 0.0,
            last_applied: None,
            commands_applied: 0,
            commands_refused: 0,
            pan_speed_pos_s: 0,
            tilt_speed_pos_s: 0,
            pan_speed_at_s: None,
            tilt_speed_at_s: None,
            protocol: LinkProtocol::Unknown,
            commands_per_s: 0.0,
            measured_commands_per_s: 0.0,
            limit_events: [0; 2],
        }
    }

    /// The speed in force on `axis` and when the unit accepted it.
    pub fn speed(&self, axis: Axis) -> (i32, Option<f64>) {
        match axis {
            Axis::Pan => (self.pan_speed_pos_s, self.pan_speed_at_s),
            Axis::Tilt => (self.tilt_speed_pos_s, self.tilt_speed_at_s),
        }
    }

    /// Records that the unit accepted `speed_pos_s` on `axis` at `at_s`.
    pub(crate) fn set_speed(&mut self, axis: Axis, speed_pos_s: i32, at_s: f64) {
        match axis {
            Axis::Pan => {
                self.pan_speed_pos_s = speed_pos_s;
                self.pan_speed_at_s = Some(at_s);
            }
            Axis::Tilt => {
                self.tilt_speed_pos_s = speed_pos_s;
                self.tilt_speed_at_s = Some(at_s);
            }
        }
    }
}

/// A command the unit accepted, as it was applied (a speed bounded by the
/// driver is the bounded one), and the time the unit accepted it.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct AppliedCommand {
    pub command: PtuCommand,
    pub(crate) at_s: f64,
}

/// The planner's order to one side: inspect this region.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct ScanRequest {
    /// Counts the planner's steps from 0.
    pub(crate) step: u64,
    pub(crate) region: usize,
    /// Head-frame direction of the region's centre.
    pub(crate) azimuth_deg: f64,
    pub(crate) elevation_deg: f64,
}

/// What a side tells the planner after looking.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct SideReport {
    pub(crate) side: SideIndex,
    pub(crate) at: Duration,
    pub(crate) kind: SideReportKind,
}

#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) enum SideReportKind {
    /// The camera is on `region` and the target is not in view; `score` is
    /// the best match vision found there, if its detector scores.
    Inspected { region: usize, score: Option<f64> },
    /// The target is in view.
    TargetInView,
    /// Tracking lost the target and could not find it again; it is expected
    /// in `region` (thesis 6.4: "back to scanning, starting with the area where
    /// the target is expected").
    TargetLost { region: usize },
}

/// What a camera task did over the run, whichever its source.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct CameraStats {
    pub frames_captured: u64,
    pub(crate) frames_delivered: u64,
    /// Frames of another size than the configured one (polled cameras).
    pub(crate) frames_refused: u64,
    /// Polls that found the camera failing (polled cameras).
    pub(crate) failures: u64,
    /// Delivered frames that truly showed the target (simulated cameras only).
    pub(crate) frames_target_truly_in_frame: u64,
}

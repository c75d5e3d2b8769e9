//! What the live view and the MCAP recording carry: the topics, their
//! message types, and the pure conversion from the recorder's records and the
//! cameras' frames to Foxglove messages. No I/O here (`live::view` logs them).
//!
//! Every message time is `start + t_s` (the run's start time plus the run
//! time of the record), so a recording of the same run is the same bytes.

use foxglove::messages::{
    CameraCalibration, CircleAnnotation, Color, FrameTransform, FrameTransforms, ImageAnnotations,
    Point2, PointsAnnotation, Quaternion, RawImage, TextAnnotation, Timestamp, Vector3,
    points_annotation,
};
use nalgebra::{Rotation3, UnitQuaternion, Vector3 as Vec3};

use crate::config::{Config, SideConfig};
use crate::messages::{Frame, PtuCommand};
use crate::planner::task::BeliefReport;
use crate::recorder::format::{Cycle, End, Header, Plan};
use crate::vision::geometry::{CameraPose, Intrinsics, direction};

/// The frame the units stand on: x forward, y left, z up (as `vision::geometry`).
pub(crate) const HEAD_FRAME: &str = "head";
/// How far from the head's centre the units stand, metres: only where the
/// 3-D panel draws them (the thesis' head has both units on one bar).
pub(crate) const UNIT_OFFSET_M: f64 = 0.15;

/// The topics of one side, in the order they are advertised.
#[derive(Debug, Clone, PartialEq, Eq)]
pub(crate) struct SideTopics {
    /// `RawImage` (`mono8`): every frame the camera delivered.
    pub(crate) image: String,
    /// `CameraCalibration`: the intrinsics, with every frame (the 3-D panel
    /// draws the field of view from it).
    pub(crate) calibration: String,
    /// `ImageAnnotations`: detection, tracking window, predicted and true target.
    pub(crate) annotations: String,
    /// `SideStatus`: the mode, the region and the reasons of mode changes.
    pub(crate) status: String,
    /// `SideNumbers`: errors, speeds and commands, for plot panels.
    pub(crate) numbers: String,
    /// Names of the transforms' frames.
    pub(crate) base_frame: String,
    pub(crate) camera_frame: String,
    pub(crate) optical_frame: String,
}

impl SideTopics {
    pub(crate) fn new(side: &str) -> SideTopics {
        SideTopics {
            image: format!("/{side}/image"),
            calibration: format!("/{side}/calibration"),
            annotations: format!("/{side}/annotations"),
            status: format!("/{side}/status"),
            numbers: format!("/{side}/numbers"),
            base_frame: format!("{side}_base"),
            camera_frame: format!("{side}_camera"),
            optical_frame: format!("{side}_optical"),
        }
    }
}

/// Topics shared by the sides.
pub(crate) const TRANSFORMS_TOPIC: &str = "/tf";
pub(crate) const BELIEF_TOPIC: &str = "/planner/belief";
pub(crate) const PLAN_TOPIC: &str = "/planner/plan";
pub(crate) const HEADER_TOPIC: &str = "/chameleon/header";
pub(crate) const END_TOPIC: &str = "/chameleon/end";
pub(crate) use crate::recorder::format::RECORD_TOPIC;

/// One side's state in one control cycle: what a state-transition or table
/// panel shows.
#[derive(Debug, Clone, PartialEq, foxglove::Encode)]
pub(crate) struct SideStatus {
    pub(crate) t_s: f64,
    pub(crate) side: String,
    /// `idle`, `scan_saccade`, `inspect`, `pursuit`, `saccade`, `reacquire`.
    pub(crate) mode: String,
    /// The planner's region the side is on or going to; -1: none yet.
    pub(crate) region: i64,
    /// The mode changes of this cycle with their reasons, `from -> to: reason`, in order.
    pub(crate) transitions: Vec<String>,
    /// The last reason given for a mode change on this side (kept between cycles).
    pub(crate) last_reason: String,
    pub(crate) frame: u64,
    pub(crate) frames_dropped: u64,
    /// False while the PTU link is down.
    pub(crate) link_available: bool,
    /// Whether vision found the target in this cycle's frame.
    pub(crate) detected: bool,
}

/// One side's numbers in one control cycle, for plot panels. Absent fields
/// had no value this cycle (no measurement, not tracking, no command).
#[derive(Debug, Clone, PartialEq, foxglove::Encode)]
pub(crate) struct SideNumbers {
    pub(crate) t_s: f64,
    /// Where the driver last read the unit, positions.
    pub(crate) pan_pos: f64,
    pub(crate) tilt_pos: f64,
    /// The tracking error e = t - p per axis, positions, and its rate, positions/s (6.1).
    pub(crate) pan_error_pos: Option<f64>,
    pub(crate) tilt_error_pos: Option<f64>,
    pub(crate) pan_error_rate_pos_s: Option<f64>,
    pub(crate) tilt_error_rate_pos_s: Option<f64>,
    /// The head acceleration each law chose, positions/s^2.
    pub(crate) pan_accel_pos_s2: Option<f64>,
    pub(crate) tilt_accel_pos_s2: Option<f64>,
    /// The speed each law wished, positions/s.
    pub(crate) pan_speed_wish_pos_s: Option<f64>,
    pub(crate) tilt_speed_wish_pos_s: Option<f64>,
    /// The commands sent this cycle: a speed (positions/s) or a position target.
    pub(crate) pan_speed_command_pos_s: Option<f64>,
    pub(crate) tilt_speed_command_pos_s: Option<f64>,
    pub(crate) pan_position_command_pos: Option<f64>,
    pub(crate) tilt_position_command_pos: Option<f64>,
    /// The measured errors in the camera frame, degrees (Fig. 6.1b), and the detector's score.
    pub(crate) delta_psi_deg: Option<f64>,
    pub(crate) delta_theta_deg: Option<f64>,
    pub(crate) detection_score: Option<f64>,
    /// Simulation only: the head's true angles and the target's true direction, degrees.
    pub(crate) true_pan_deg: Option<f64>,
    pub(crate) true_tilt_deg: Option<f64>,
    pub(crate) target_azimuth_deg: Option<f64>,
    pub(crate) target_elevation_deg: Option<f64>,
}

/// The planner's belief over the regions (chapter 5).
#[derive(Debug, Clone, PartialEq, foxglove::Encode)]
pub(crate) struct PlannerBelief {
    pub(crate) t_s: f64,
    /// Probability of each region, index 0 being "outside every region".
    pub(crate) belief: Vec<f64>,
    /// The region each side was last sent to, in side order; -1: not yet.
    pub(crate) assigned: Vec<i64>,
    /// The most probable region.
    pub(crate) most_probable: i64,
}

/// The planner sent a side to a region.
#[derive(Debug, Clone, PartialEq, foxglove::Encode)]
pub(crate) struct PlannerStep {
    pub(crate) t_s: f64,
    pub(crate) side: String,
    pub(crate) step: u64,
    pub(crate) region: u64,
    pub(crate) azimuth_deg: f64,
    pub(crate) elevation_deg: f64,
}

/// What the recording is: the first message of every recording.
#[derive(Debug, Clone, PartialEq, foxglove::Encode)]
pub(crate) struct RunHeader {
    /// `chameleon-mcap`, and its version (docs/recording.md).
    pub(crate) format: String,
    pub(crate) format_version: u32,
    /// The binary's version (`CARGO_PKG_VERSION`).
    pub(crate) chameleon_version: String,
    /// When the run started, seconds since the Unix epoch.
    pub(crate) start_unix_s: f64,
    pub(crate) seed: u64,
    pub(crate) sides: Vec<String>,
    pub(crate) frame_rate_hz: f64,
    /// `virtual` or `wall`.
    pub(crate) time: String,
    /// Where the configuration came from.
    pub(crate) config_origin: String,
    /// The configuration as read, when it was read from a file or the embedded default.
    pub(crate) config_text: String,
    /// The whole validated configuration, defaults filled in.
    pub(crate) config_resolved: String,
}

/// The last message: why the run stopped.
#[derive(Debug, Clone, PartialEq, foxglove::Encode)]
pub(crate) struct RunEnd {
    pub(crate) t_s: f64,
    pub(crate) reason: String,
    /// Records the JSON-lines recorder could not queue.
    pub(crate) records_lost: u64,
    /// Records and frames the live view or MCAP writer could not queue.
    pub(crate) live_lost: u64,
}

pub(crate) const MCAP_FORMAT: &str = "chameleon-mcap";
/// Bumped when a topic's meaning changes; topics and fields are only ever
/// added within a version.
pub(crate) const MCAP_VERSION: u32 = 1;

/// Nanoseconds since the Unix epoch of run time `t_s`.
pub(crate) fn unix_nanos(start_unix_s: f64, t_s: f64) -> u64 {
    let nanos = ((start_unix_s + t_s) * 1e9).round();
    if nanos.is_finite() && nanos > 0.0 {
        nanos as u64
    } else {
        0
    }
}

fn timestamp(nanos: u64) -> Timestamp {
    let sec = u32::try_from(nanos / 1_000_000_000).unwrap_or(u32::MAX);
    Timestamp::new(sec, (nanos % 1_000_000_000) as u32)
}

fn color(r: f64, g: f64, b: f64, a: f64) -> Color {
    Color { r, g, b, a }
}

/// What the conversion needs to know of one side.
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct SideGeometry {
    pub(crate) name: String,
    pub(crate) mount_yaw_deg: f64,
    pub(crate) deg_per_pos: f64,
    pub(crate) intrinsics: Intrinsics,
    pub(crate) width_px: u32,
    pub(crate) height_px: u32,
    /// Half the tracking window, positions (`mpc.pursuit.window_pos`).
    pub(crate) window_pos: f64,
}

impl SideGeometry {
    pub(crate) fn new(side: &SideConfig, window_pos: f64) -> SideGeometry {
        SideGeometry {
            name: side.name.clone(),
            mount_yaw_deg: side.mount_yaw_deg,
            deg_per_pos: side.ptu.deg_per_pos(),
            intrinsics: Intrinsics {
                fx_px: side.camera.lens.fx_px,
                fy_px: side.camera.lens.fy_px,
                cx_px: side.camera.lens.cx_px,
                cy_px: side.camera.lens.cy_px,
            },
            width_px: side.camera.lens.width_px,
            height_px: side.camera.lens.height_px,
            window_pos,
        }
    }

    pub(crate) fn all(config: &Config) -> Vec<SideGeometry> {
        let window = config.tracking_window_pos();
        config
            .sides
            .iter()
            .map(|s| SideGeometry::new(s, window))
            .collect()
    }

    fn pose(&self, pan_pos: f64, tilt_pos: f64) -> CameraPose {
        CameraPose {
            mount_yaw_deg: self.mount_yaw_deg,
            pan_deg: pan_pos * self.deg_per_pos,
            tilt_deg: tilt_pos * self.deg_per_pos,
        }
    }
}

/// A frame as Foxglove's `RawImage`, grey one byte per pixel.
pub(crate) fn image(frame: &Frame, topics: &SideTopics, nanos: u64) -> RawImage {
    RawImage {
        timestamp: Some(timestamp(nanos)),
        frame_id: topics.optical_frame.clone(),
        width: frame.width,
        height: frame.height,
        encoding: "mono8".into(),
        step: frame.width,
        data: foxglove::bytes::Bytes::copy_from_slice(&frame.pixels),
    }
}

/// The pinhole intrinsics as Foxglove's `CameraCalibration` (ROS conventions:
/// `K` row-major 3x3, `P` 3x4, no distortion model beyond `plumb_bob`).
pub(crate) fn calibration(
    side: &SideGeometry,
    topics: &SideTopics,
    nanos: u64,
) -> CameraCalibration {
    let i = side.intrinsics;
    CameraCalibration {
        timestamp: Some(timestamp(nanos)),
        frame_id: topics.optical_frame.clone(),
        width: side.width_px,
        height: side.height_px,
        distortion_model: "plumb_bob".into(),
        d: vec![0.0; 5],
        k: vec![i.fx_px, 0.0, i.cx_px, 0.0, i.fy_px, i.cy_px, 0.0, 0.0, 1.0],
        r: vec![1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0],
        p: vec![
            i.fx_px, 0.0, i.cx_px, 0.0, 0.0, i.fy_px, i.cy_px, 0.0, 0.0, 0.0, 1.0, 0.0,
        ],
    }
}

fn quaternion(rotation: &Rotation3<f64>) -> Quaternion {
    let q = UnitQuaternion::from_rotation_matrix(rotation);
    Quaternion {
        x: q.i,
        y: q.j,
        z: q.k,
        w: q.w,
    }
}

/// The unit's pose as three transforms: the head to the unit's base (its
/// place and mount yaw), the base to the camera (pan about z, then tilt, as
/// `CameraPose::head_from_camera`), the camera to its optical frame (z along
/// the line of sight, x right, y down: what `CameraCalibration` assumes).
pub(crate) fn transforms(
    side: &SideGeometry,
    topics: &SideTopics,
    pan_pos: f64,
    tilt_pos: f64,
    nanos: u64,
) -> FrameTransforms {
    let yaw = side.mount_yaw_deg.to_radians();
    let base = Rotation3::from_axis_angle(&Vec3::z_axis(), yaw);
    let pose = side.pose(pan_pos, tilt_pos);
    // head_from_camera = Rz(mount + pan) Ry(-tilt); relative to the base: Rz(pan) Ry(-tilt).
    let camera = base.inverse() * pose.head_from_camera();
    // Columns: the optical frame's x (camera's -y), y (camera's -z), z (camera's x).
    let optical = Rotation3::from_matrix_unchecked(nalgebra::Matrix3::new(
        0.0, 0.0, 1.0, //
        -1.0, 0.0, 0.0, //
        0.0, -1.0, 0.0,
    ));
    let stamp = Some(timestamp(nanos));
    let zero = Vector3 {
        x: 0.0,
        y: 0.0,
        z: 0.0,
    };
    FrameTransforms {
        transforms: vec![
            FrameTransform {
                timestamp: stamp,
                parent_frame_id: HEAD_FRAME.into(),
                child_frame_id: topics.base_frame.clone(),
                translation: Some(Vector3 {
                    x: UNIT_OFFSET_M * yaw.cos(),
                    y: UNIT_OFFSET_M * yaw.sin(),
                    z: 0.0,
                }),
                rotation: Some(quaternion(&base)),
            },
            FrameTransform {
                timestamp: stamp,
                parent_frame_id: topics.base_frame.clone(),
                child_frame_id: topics.camera_frame.clone(),
                translation: Some(zero),
                rotation: Some(quaternion(&camera)),
            },
            FrameTransform {
                timestamp: stamp,
                parent_frame_id: topics.camera_frame.clone(),
                child_frame_id: topics.optical_frame.clone(),
                translation: Some(zero),
                rotation: Some(quaternion(&optical)),
            },
        ],
    }
}

/// Where a head-frame direction (degrees) falls in the image of a camera at
/// (pan, tilt) positions; `None` behind the camera.
fn pixel_of(side: &SideGeometry, pan_pos: f64, tilt_pos: f64, az: f64, el: f64) -> Option<Point2> {
    let ray = side.pose(pan_pos, tilt_pos).to_camera(&direction(az, el));
    side.intrinsics.project(&ray).map(|[x, y]| Point2 { x, y })
}

/// The cycle drawn on its frame: the detection (green circle), the tracking
/// window (yellow rectangle: +-`window_pos` about the line of sight), the
/// target the tracking law predicts (orange circle, at the head's angle plus
/// the law's error e), the true target (blue cross, simulation only) and the
/// mode as text.
pub(crate) fn annotations(side: &SideGeometry, cycle: &Cycle, nanos: u64) -> ImageAnnotations {
    let stamp = Some(timestamp(nanos));
    let i = side.intrinsics;
    let mut circles = Vec::new();
    let mut points = Vec::new();
    if let Some(m) = &cycle.measurement {
        let radius = (f64::from(m.area_px) / std::f64::consts::PI)
            .sqrt()
            .max(3.0);
        circles.push(CircleAnnotation {
            timestamp: stamp,
            position: Some(Point2 {
                x: m.x_px,
                y: m.y_px,
            }),
            diameter: 2.0 * radius,
            thickness: 2.0,
            fill_color: Some(color(0.0, 0.0, 0.0, 0.0)),
            outline_color: Some(color(0.1, 0.9, 0.2, 1.0)),
            metadata: Vec::new(),
        });
    }
    let half_deg = side.window_pos * side.deg_per_pos;
    let half_x = i.fx_px * half_deg.to_radians().tan();
    let half_y = i.fy_px * half_deg.to_radians().tan();
    let corner = |dx: f64, dy: f64| Point2 {
        x: i.cx_px + dx,
        y: i.cy_px + dy,
    };
    points.push(PointsAnnotation {
        timestamp: stamp,
        r#type: points_annotation::Type::LineLoop as i32,
        points: vec![
            corner(-half_x, -half_y),
            corner(half_x, -half_y),
            corner(half_x, half_y),
            corner(-half_x, half_y),
        ],
        outline_color: Some(color(1.0, 0.85, 0.0, 0.9)),
        outline_colors: Vec::new(),
        fill_color: None,
        thickness: 1.0,
        metadata: Vec::new(),
    });
    let (pan, tilt) = (
        f64::from(cycle.head.pan_pos),
        f64::from(cycle.head.tilt_pos),
    );
    if let Some(track) = &cycle.track {
        let [p, t] = &track.state;
        let az = side.mount_yaw_deg + (p.p_pos + p.e_pos) * side.deg_per_pos;
        let el = (t.p_pos + t.e_pos) * side.deg_per_pos;
        if let Some(position) = pixel_of(side, pan, tilt, az, el) {
            circles.push(CircleAnnotation {
                timestamp: stamp,
                position: Some(position),
                diameter: 14.0,
                thickness: 2.0,
                fill_color: Some(color(0.0, 0.0, 0.0, 0.0)),
                outline_color: Some(color(1.0, 0.5, 0.0, 1.0)),
                metadata: Vec::new(),
            });
        }
    }
    if let Some([x, y]) = cycle
        .truth
        .and_then(|truth| truth.target)
        .and_then(|target| target.pixel)
    {
        let arm = 5.0;
        points.push(PointsAnnotation {
            timestamp: stamp,
            r#type: points_annotation::Type::LineList as i32,
            points: vec![
                Point2 { x: x - arm, y },
                Point2 { x: x + arm, y },
                Point2 { x, y: y - arm },
                Point2 { x, y: y + arm },
            ],
            outline_color: Some(color(0.2, 0.5, 1.0, 1.0)),
            outline_colors: Vec::new(),
            fill_color: None,
            thickness: 1.5,
            metadata: Vec::new(),
        });
    }
    let texts = vec![TextAnnotation {
        timestamp: stamp,
        position: Some(Point2 { x: 4.0, y: 14.0 }),
        text: format!("{} {}", side.name, mode_name(cycle)),
        font_size: 12.0,
        text_color: Some(color(1.0, 1.0, 1.0, 1.0)),
        background_color: Some(color(0.0, 0.0, 0.0, 0.6)),
        metadata: Vec::new(),
    }];
    ImageAnnotations {
        timestamp: stamp,
        circles,
        points,
        texts,
        metadata: Vec::new(),
    }
}

fn mode_name(cycle: &Cycle) -> String {
    serde_json::to_value(cycle.mode)
        .ok()
        .and_then(|v| v.as_str().map(str::to_string))
        .unwrap_or_else(|| format!("{:?}", cycle.mode))
}

/// The cycle's mode and reasons; `last_reason` is the side's latest reason
/// before this cycle, returned updated.
pub(crate) fn status(cycle: &Cycle, last_reason: &str) -> SideStatus {
    let transitions: Vec<String> = cycle
        .track
        .iter()
        .flat_map(|t| &t.transitions)
        .map(|t| format!("{:?} -> {:?}: {}", t.from, t.to, t.reason).to_lowercase())
        .collect();
    let last_reason = cycle
        .track
        .as_ref()
        .and_then(|t| t.transitions.last())
        .map_or_else(|| last_reason.to_string(), |t| t.reason.clone());
    SideStatus {
        t_s: cycle.t_s,
        side: cycle.side.clone(),
        mode: mode_name(cycle),
        region: cycle.region.map_or(-1, |r| r as i64),
        transitions,
        last_reason,
        frame: cycle.frame,
        frames_dropped: cycle.frames_dropped,
        link_available: cycle.head.available,
        detected: cycle.measurement.is_some(),
    }
}

/// The cycle's numbers.
pub(crate) fn numbers(cycle: &Cycle) -> SideNumbers {
    let track = cycle.track.as_deref();
    let state = |axis: usize| track.map(|t| t.state[axis]);
    let mut commands = [None::<f64>; 4]; // pan speed, tilt speed, pan position, tilt position
    for command in &cycle.commands {
        match *command {
            PtuCommand::Velocity { axis, speed_pos_s } => {
                commands[axis as usize] = Some(f64::from(speed_pos_s))
            }
            PtuCommand::Position { axis, position_pos } => {
                commands[2 + axis as usize] = Some(f64::from(position_pos))
            }
            PtuCommand::Halt => {
                commands[0] = Some(0.0);
                commands[1] = Some(0.0);
            }
        }
    }
    let truth = cycle.truth;
    let target = truth.and_then(|t| t.target);
    SideNumbers {
        t_s: cycle.t_s,
        pan_pos: f64::from(cycle.head.pan_pos),
        tilt_pos: f64::from(cycle.head.tilt_pos),
        pan_error_pos: state(0).map(|s| s.e_pos),
        tilt_error_pos: state(1).map(|s| s.e_pos),
        pan_error_rate_pos_s: state(0).map(|s| s.e_rate_pos_s),
        tilt_error_rate_pos_s: state(1).map(|s| s.e_rate_pos_s),
        pan_accel_pos_s2: track.map(|t| t.u_pos_s2[0]),
        tilt_accel_pos_s2: track.map(|t| t.u_pos_s2[1]),
        pan_speed_wish_pos_s: track.map(|t| t.speed_pos_s[0]),
        tilt_speed_wish_pos_s: track.map(|t| t.speed_pos_s[1]),
        pan_speed_command_pos_s: commands[0],
        tilt_speed_command_pos_s: commands[1],
        pan_position_command_pos: commands[2],
        tilt_position_command_pos: commands[3],
        delta_psi_deg: cycle.measurement.as_ref().map(|m| m.delta_psi_deg),
        delta_theta_deg: cycle.measurement.as_ref().map(|m| m.delta_theta_deg),
        detection_score: cycle.measurement.as_ref().and_then(|m| m.score),
        true_pan_deg: truth.map(|t| t.pan_deg),
        true_tilt_deg: truth.map(|t| t.tilt_deg),
        target_azimuth_deg: target.map(|t| t.azimuth_deg),
        target_elevation_deg: target.map(|t| t.elevation_deg),
    }
}

pub(crate) fn belief(report: &BeliefReport) -> PlannerBelief {
    let most_probable = report
        .belief
        .iter()
        .enumerate()
        .max_by(|a, b| a.1.total_cmp(b.1))
        .map_or(-1, |(i, _)| i as i64);
    PlannerBelief {
        t_s: report.t_s,
        belief: report.belief.clone(),
        assigned: report
            .assigned
            .iter()
            .map(|a| a.map_or(-1, |r| r as i64))
            .collect(),
        most_probable,
    }
}

pub(crate) fn plan(plan: &Plan) -> PlannerStep {
    PlannerStep {
        t_s: plan.t_s,
        side: plan.side.clone(),
        step: plan.step,
        region: plan.region as u64,
        azimuth_deg: plan.azimuth_deg,
        elevation_deg: plan.elevation_deg,
    }
}

pub(crate) fn header(header: &Header) -> RunHeader {
    RunHeader {
        format: MCAP_FORMAT.into(),
        format_version: MCAP_VERSION,
        chameleon_version: header.chameleon_version.clone(),
        start_unix_s: header.start_unix_s,
        seed: header.seed,
        sides: header.sides.clone(),
        frame_rate_hz: header.frame_rate_hz,
        time: header.time.into(),
        config_origin: header.config.clone(),
        config_text: header.config_text.clone(),
        config_resolved: header.config_resolved.clone(),
    }
}

pub(crate) fn end(end: &End, live_lost: u64) -> RunEnd {
    RunEnd {
        t_s: end.t_s,
        reason: end.reason.clone(),
        records_lost: end.records_lost,
        live_lost,
    }
}

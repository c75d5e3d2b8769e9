//! The configuration: a TOML file read into a validated [`Config`].
//!
//! Reading happens in two steps: [`reader`] walks toml's spanned tree and
//! collects every problem with its line and column; [`schema`] says which keys
//! exist, their units and ranges, and checks the values against each other.
//! Only a [`Config`] with no problem at all reaches the program.
//!
//! Every physical quantity carries its unit in its name, in the file and here
//! (`frame_rate_hz`, `mount_yaw_deg`, `accel_pos_s2`: positions per second
//! squared, a "position" being one step of the PTU).

pub(crate) mod camera_info;
pub use camera_info::CameraInfo;
pub(crate) mod reader;
mod schema;

use std::fmt;
use std::path::Path;

pub(crate) use reader::Problem;

/// The configuration compiled into the binary (also shipped as `config/default.toml`).
pub const DEFAULT_TOML: &str = include_str!("../../config/default.toml");

/// Name used for the embedded default in messages.
pub const DEFAULT_ORIGIN: &str = "<embedded config/default.toml>";

/// A validated configuration.
#[derive(Debug, Clone, PartialEq)]
pub struct Config {
    pub head: HeadConfig,
    pub sim: SimConfig,
    pub regions: RingRegions,
    pub planner: PlannerConfig,
    /// The head's sides (one camera on one PTU each), in file order.
    pub sides: Vec<SideConfig>,
    pub vision: VisionConfig,
    pub(crate) record: RecordConfig,
    pub control: ControlConfig,
    /// Running as a service: the status socket (`[service]`, optional).
    pub service: ServiceConfig,
    /// The explicit MPC tables of the low-level control (thesis ch. 6).
    pub mpc: MpcConfig,
}

/// Which law tracks the target once it is found.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum TrackingLaw {
    /// The explicit MPC tables of chapter 6 (pursuit 6.2, saccades 6.3).
    Mpc,
    /// The classic baseline: PID pursuit, a saccade when the target leaves the window.
    Pid,
}

/// The tracking controller (thesis 6.4) and its target estimator.
#[derive(Debug, Clone, PartialEq)]
pub struct ControlConfig {
    pub law: TrackingLaw,
    pub(crate) lost_after_frames: u32,
    pub(crate) reacquire_frames: u32,
    pub(crate) max_saccade_s: f64,
    pub(crate) settle_frames: u32,
    pub(crate) target_jerk_density_pos2_s5: f64,
    pub(crate) measurement_std_pos: f64,
    pub pid: PidConfig,
}

/// Gains of the PID baseline (velocity command per error).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PidConfig {
    pub(crate) kp_per_s: f64,
    pub(crate) ki_per_s2: f64,
    pub(crate) kd: f64,
    /// Gain on the estimated target speed `p' + e'`, dimensionless.
    pub(crate) feed_forward: f64,
    /// Realise the velocity command with the unit's base speed (any speed
    /// within it at once) instead of its acceleration alone.
    pub(crate) base_speed_jumps: bool,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum Backend {
    /// The simulated world: a target, a background, rendered cameras and
    /// modelled or emulated units (any side may still use a serial unit or a
    /// recorded camera).
    Sim,
    /// The real head: units on serial ports (or emulated on ptys) and
    /// recorded or V4L2 cameras; the graph holds no simulated world.
    Hardware,
}

#[derive(Debug, Clone, PartialEq)]
pub struct HeadConfig {
    pub(crate) backend: Backend,
    pub frame_rate_hz: f64,
}

#[derive(Debug, Clone, PartialEq)]
pub struct SimConfig {
    pub seed: u64,
    pub(crate) realtime: bool,
    pub(crate) camera: SimCameraConfig,
    pub world: WorldConfig,
    pub(crate) target: TargetConfig,
    pub(crate) start_pointing: StartPointing,
    /// `[sim.plant]`: how the simulated head differs from the controller's model.
    pub(crate) plant: PlantConfig,
}

/// `[sim.plant]`: the simulated head as it really is, apart from the figures
/// the controller, its tables and the driver are given (model mismatch). Every
/// key is optional; absent, the plant is the model.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub(crate) struct PlantConfig {
    /// The acceleration the simulated motors really reach, positions/s^2,
    /// whatever the unit was told (`PA`) and reports.
    pub(crate) accel_pos_s2: Option<f64>,
    /// The base (start) speed they really have, positions/s.
    pub(crate) base_speed_pos_s: Option<f64>,
    /// Exposure time of the simulated camera, seconds: frames are the mean of
    /// the scene over it (motion blur). 0: an instantaneous exposure.
    pub(crate) exposure_s: f64,
    /// Each command the host sends to an emulated unit goes out late by up to
    /// this, seconds (uniform, from the run's seed): the host's scheduling jitter.
    pub(crate) command_jitter_s: f64,
}

/// Where the simulated units point at t = 0.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum StartPointing {
    /// Pan and tilt at position 0.
    Zero,
    /// At the target's starting direction (the seed's tracking experiments
    /// start with the target in view), within the unit's limits.
    Target,
}

#[derive(Debug, Clone, PartialEq)]
pub(crate) struct SimCameraConfig {
    pub(crate) latency_frames: u32,
    pub(crate) noise_std_grey: f64,
}

#[derive(Debug, Clone, PartialEq)]
pub struct WorldConfig {
    pub texture_cell_deg: f64,
}

#[derive(Debug, Clone, PartialEq)]
pub(crate) struct TargetConfig {
    pub(crate) radius_deg: f64,
    pub(crate) grey: u8,
    pub(crate) motion: TargetMotion,
    /// `range_m` or `range_points_s_m`: the target's distance from the head
    /// frame's origin, metres; `None`: infinitely far (a direction only, the
    /// same for every camera).
    pub(crate) range: Option<RangeScript>,
}

/// The simulated target's distance from the head frame's origin.
#[derive(Debug, Clone, PartialEq)]
pub(crate) enum RangeScript {
    /// `range_m`: always this far.
    Constant { m: f64 },
    /// `range_points_s_m`: piecewise-linear through `(time_s, m)` points, held after the last.
    Waypoints { points_s_m: Vec<(f64, f64)> },
}

#[derive(Debug, Clone, PartialEq)]
pub(crate) enum TargetMotion {
    /// Hops between the ring regions (and region 0, absent) as a Markov chain.
    Markov(MarkovTargetConfig),
    /// Each axis follows its own script, in head-frame azimuth and elevation.
    Scripted { pan: AxisScript, tilt: AxisScript },
}

#[derive(Debug, Clone, PartialEq)]
pub(crate) struct MarkovTargetConfig {
    pub(crate) step_s: f64,
    pub(crate) appear_prob: f64,
    pub(crate) stay_prob: f64,
    pub(crate) exit_prob: f64,
}

/// The motion of the target along one axis.
#[derive(Debug, Clone, PartialEq)]
pub(crate) enum AxisScript {
    Constant {
        deg: f64,
    },
    Sinusoid {
        centre_deg: f64,
        amplitude_deg: f64,
        frequency_hz: f64,
    },
    /// Base speed for `base_duration_s`, then constant acceleration (thesis 7.3, Fig. 7.6).
    ConstantAccel {
        start_deg: f64,
        base_speed_deg_s: f64,
        base_duration_s: f64,
        accel_deg_s2: f64,
    },
    /// Piecewise-linear through `(time_s, deg)` points, held after the last.
    Waypoints {
        points_s_deg: Vec<(f64, f64)>,
    },
    /// Band-limited random motion: `centre + sum_k a sin(2 pi f_k t + phi_k)`,
    /// `f_k = k f_max / K` for k = 1..K, one amplitude `a` for all (the
    /// motion's RMS is `a sqrt(K / 2)`), phases drawn from a seed.
    BandLimited {
        centre_deg: f64,
        amplitude_deg: f64,
        max_frequency_hz: f64,
        phases_rad: Vec<f64>,
    },
}

/// A ring of scanning regions at one elevation (thesis Fig. 7.1).
#[derive(Debug, Clone, PartialEq)]
pub struct RingRegions {
    pub count: usize,
    pub elevation_deg: f64,
}

impl RingRegions {
    /// Head-frame azimuth of region `i` (1-based): region 1 forward, the
    /// numbering going clockwise seen from above, azimuth positive to the left.
    pub fn azimuth_deg(&self, region: usize) -> f64 {
        let step = 360.0 / self.count as f64;
        wrap_deg(-(region as f64 - 1.0) * step)
    }
}

impl RingRegions {
    /// The region whose centre is nearest to a head-frame azimuth.
    pub(crate) fn nearest(&self, azimuth_deg: f64) -> usize {
        let step = 360.0 / self.count as f64;
        // Region i sits at -(i - 1) step (see `azimuth_deg`).
        let index = (-wrap_deg(azimuth_deg) / step).round() as i64;
        index.rem_euclid(self.count as i64) as usize + 1
    }

    /// The planner's order to inspect `region`, aimed at its centre.
    pub(crate) fn scan_request(&self, step: u64, region: usize) -> crate::messages::ScanRequest {
        crate::messages::ScanRequest {
            step,
            region,
            azimuth_deg: self.azimuth_deg(region),
            elevation_deg: self.elevation_deg,
        }
    }
}

/// An angle in degrees wrapped into (-180, 180].
pub fn wrap_deg(angle: f64) -> f64 {
    let wrapped = angle.rem_euclid(360.0);
    if wrapped > 180.0 {
        wrapped - 360.0
    } else {
        wrapped
    }
}

#[derive(Debug, Clone, PartialEq)]
pub struct PlannerConfig {
    pub step_s: f64,
    pub(crate) kind: PlannerKind,
}

#[derive(Debug, Clone, PartialEq)]
pub(crate) enum PlannerKind {
    /// Each side sweeps its regions in order (a raster scan, the baseline).
    Sweep,
    /// The Markov / dynamic-programming planner of chapter 5 over all sides.
    MarkovDp(DpPlannerConfig),
}

/// The share of `planner.step_s` one planning step may take when
/// `deadline_s` is not given: the cameras move on when the step ends, so the
/// plan must be ready well before.
pub(crate) const DEFAULT_DEADLINE_FRACTION: f64 = 0.25;

/// `vision.direction_std_deg` when absent (docs/bring-up.md says how it was measured).
pub(crate) const DEFAULT_DIRECTION_STD_DEG: f64 = 0.03;

/// The chapter-5 planner's model: a ring target model as in thesis 7.2
/// (case 1), the reward R for a capture and the horizon N of (5.10).
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct DpPlannerConfig {
    /// When one side has the target in view: the others keep scanning, or
    /// those that can reach its region go and look at it too.
    pub(crate) others_look_at_target: bool,
    pub(crate) horizon: usize,
    /// Seconds the search of one step may take (`deadline_s`; default
    /// [`DEFAULT_DEADLINE_FRACTION`] of `step_s`): the planner deepens N = 1,
    /// 2, ... up to `horizon` and sends the answer of the deepest horizon it
    /// finished in that time.
    pub(crate) deadline_s: f64,
    pub(crate) reward: f64,
    pub(crate) detection: f64,
    pub(crate) appear_prob: f64,
    pub(crate) stay_prob: f64,
    pub(crate) exit_prob: f64,
}

#[derive(Debug, Clone, PartialEq)]
pub struct SideConfig {
    pub name: String,
    pub mount_yaw_deg: f64,
    /// `mount_position_m`: where the unit's pan and tilt axes cross, head
    /// frame, metres (the camera's centre, taken to sit on them); `[0, 0, 0]`
    /// by default. Two sides' positions are the baseline of the range.
    pub mount_position_m: [f64; 3],
    pub regions: Vec<usize>,
    pub(crate) start_region: usize,
    pub camera: CameraConfig,
    pub ptu: PtuConfig,
}

#[derive(Debug, Clone, PartialEq)]
pub struct CameraConfig {
    /// `side.NAME.camera.source`: where the frames come from.
    pub source: CameraSource,
    /// The image size, intrinsics and Brown-Conrady distortion: the keys
    /// `width_px`, `height_px`, `fx_px`, `fy_px`, `cx_px`, `cy_px`, `k1`, `k2`,
    /// `k3`, `p1`, `p2` (distortion 0 by default: an ideal lens), or the file
    /// `camera_info` names, which reads into the same type.
    pub lens: CameraInfo,
    /// The camera's rotation on its unit (`roll_deg`, `pitch_deg`, `yaw_deg`;
    /// `vision::geometry::CameraMount`), 0 by default.
    pub(crate) roll_deg: f64,
    pub(crate) pitch_deg: f64,
    pub(crate) yaw_deg: f64,
    /// `sim_roll_deg`, `sim_pitch_deg`, `sim_yaw_deg`: how the simulated
    /// camera really sits on its unit, when it differs from the configured
    /// rotation (an uncalibrated head); `None`: as configured.
    pub(crate) sim_mount_deg: Option<[f64; 3]>,
}

/// `side.NAME.camera.source`.
#[derive(Debug, Clone, PartialEq)]
pub enum CameraSource {
    /// The simulated world's renderer.
    Sim,
    /// A folder written by `chameleon run --record-frames` (`recorded_dir`).
    Recorded { dir: std::path::PathBuf },
    /// A V4L2 device (the `camera` cargo feature).
    V4l2(V4l2Source),
}

/// A V4L2 camera's keys (`device`, `frame_rate_hz`, `pixel_format`; the
/// resolution is the camera's `width_px` x `height_px`).
#[derive(Debug, Clone, PartialEq)]
pub struct V4l2Source {
    pub device: V4l2DeviceName,
    pub frame_rate_hz: u32,
    pub pixel_format: V4l2Format,
}

/// `device`: an index (`/dev/videoN`) or a path.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum V4l2DeviceName {
    Index(u32),
    Path(String),
}

impl V4l2DeviceName {
    /// The device file it names.
    pub fn path(&self) -> std::path::PathBuf {
        match self {
            V4l2DeviceName::Index(i) => format!("/dev/video{i}").into(),
            V4l2DeviceName::Path(p) => p.into(),
        }
    }
}

/// `pixel_format`: what the driver is asked for (frames become grey).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum V4l2Format {
    Yuyv,
    Mjpeg,
    Grey,
}

#[derive(Debug, Clone, PartialEq)]
pub enum PtuPort {
    /// The simulated unit's model, reached without a protocol.
    Sim,
    /// An emulated PTU-D46 on a pseudo-terminal, started by the daemon and
    /// driven by the real serial driver (the driver's end-to-end test).
    Emulator,
    /// A serial device.
    Serial(String),
    /// `port = "sim"` with `link = "emulator"`: the byte-level emulator over
    /// an in-memory byte link, driven by the real driver session (ASCII or
    /// binary, `ptu.protocol`) in the run's virtual time, deterministic
    /// (`sim::ptu_emulated`).
    VirtualEmulator,
}

#[derive(Debug, Clone, PartialEq)]
pub struct PtuConfig {
    pub port: PtuPort,
    pub baud: u32,
    pub resolution_arcsec: f64,
    pub pan_min_pos: i32,
    pub pan_max_pos: i32,
    pub tilt_min_pos: i32,
    pub tilt_max_pos: i32,
    pub max_speed_pos_s: u32,
    pub min_speed_pos_s: u32,
    pub base_speed_pos_s: u32,
    pub accel_pos_s2: u32,
    pub command_budget_per_s: f64,
    /// `ptu.protocol`: which protocol the link speaks.
    pub protocol: PtuProtocol,
    /// `ptu.binary_command_budget_per_s`: commands/s in the binary protocol.
    pub binary_command_budget_per_s: f64,
}

/// `ptu.protocol`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum PtuProtocol {
    /// Binary if the unit supports it (firmware version, then a harmless
    /// probe), else ASCII, with a log line saying which and why.
    Auto,
    /// Binary; a unit without it is an error.
    Binary,
    Ascii,
}

impl PtuConfig {
    /// Position limits (min, max) of one axis.
    pub fn limits_pos(&self, axis: crate::messages::Axis) -> (i32, i32) {
        match axis {
            crate::messages::Axis::Pan => (self.pan_min_pos, self.pan_max_pos),
            crate::messages::Axis::Tilt => (self.tilt_min_pos, self.tilt_max_pos),
        }
    }

    /// The command budget of a protocol (commands/s).
    pub fn budget_per_s(&self, binary: bool) -> f64 {
        if binary {
            self.binary_command_budget_per_s
        } else {
            self.command_budget_per_s
        }
    }

    /// Degrees per PTU position.
    pub fn deg_per_pos(&self) -> f64 {
        self.resolution_arcsec / 3600.0
    }
}

#[derive(Debug, Clone, PartialEq)]
pub struct VisionConfig {
    pub(crate) detector: VisionDetector,
    /// The windowed tracker's keys (`ncc` only).
    pub tracker: VisionTrackerConfig,
    /// `vision.occlusion_strip_fraction`: the scanning detector's occlusion
    /// parts (0: none).
    pub(crate) occlusion_strip_fraction: f64,
    /// `vision.scan_max_head_speed_deg_s`: frames exposed while the head
    /// turned faster than this are not searched whole.
    pub(crate) scan_max_head_speed_deg_s: f64,
    /// `vision.direction_std_deg`: one standard deviation of a line of sight's
    /// direction (the detection's pixel and the unit's angles together),
    /// per axis across it; the range's uncertainty is carried from it.
    pub(crate) direction_std_deg: f64,
}

/// `[vision]` keys of the windowed NCC tracker (thesis 7.3).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct VisionTrackerConfig {
    pub search_half_window_px: u32,
    pub(crate) template_size_px: u32,
    pub ncc_lost_below: f64,
    pub(crate) anchor_lost_below: f64,
    pub(crate) ncc_update_above: f64,
    pub(crate) ncc_refresh_below: f64,
}

#[derive(Debug, Clone, PartialEq)]
pub(crate) enum VisionDetector {
    /// Zero-mean NCC: the scanning detector, then the windowed tracker
    /// (thesis 7.3), for a dark disc of this angular radius.
    Ncc { target_radius_deg: f64 },
    /// Pixels below a grey level, their centroid (the simple baseline).
    DarkDisc {
        dark_threshold_grey: u8,
        min_target_px: u32,
    },
}

#[derive(Debug, Clone, PartialEq)]
pub(crate) struct RecordConfig {
    pub(crate) flush_every_lines: u32,
    /// Start a new file once the current one would pass this size; `None`
    /// (`max_bytes = 0` or absent): one file, never rotated.
    pub(crate) max_bytes: Option<u64>,
    /// Rotated files kept beside the current one (`FILE.1` newest).
    pub(crate) keep_files: u32,
}

/// `[service]`: what the daemon needs when it runs under systemd.
#[derive(Debug, Clone, PartialEq)]
pub struct ServiceConfig {
    pub(crate) status_socket: StatusSocket,
    /// Where the Foxglove live view listens (`live_view = "127.0.0.1:8765"`);
    /// `None` (the default, or `"off"`): no live view.
    pub live_view: Option<std::net::SocketAddr>,
}

/// Where `chameleon status` finds the running head.
#[derive(Debug, Clone, PartialEq, Eq)]
pub(crate) enum StatusSocket {
    /// `$RUNTIME_DIRECTORY/status.sock` when systemd gives a runtime
    /// directory (`RuntimeDirectory=` in the unit), else no socket.
    Auto,
    /// No socket.
    Off,
    /// This path.
    Path(String),
}

/// The cost norm of an explicit MPC table (the thesis' p = 1 or p = ∞).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum MpcNorm {
    One,
    Inf,
}

/// `[mpc]`: what the pursuit (6.2) and saccade (6.3) tables of every axis are made from.
/// The model (6.1), sample time and unit limits come from `head` and each side's `ptu`.
#[derive(Debug, Clone, PartialEq)]
pub struct MpcConfig {
    /// Where the head tables are read from; `None`: the default tables compiled in.
    pub(crate) tables_dir: Option<std::path::PathBuf>,
    pub pursuit: PursuitConfig,
    pub saccade: SaccadeConfig,
}

/// `[mpc.pursuit]`: the closed-loop min-max MPC (6.2) on the error state (e, e').
#[derive(Debug, Clone, PartialEq)]
pub struct PursuitConfig {
    pub(crate) horizon: usize,
    pub(crate) norm: MpcNorm,
    /// Half-width of the tracking window, |e| <= window.
    pub window_pos: f64,
    /// |e'| <= this (the partition's vertical range, Fig. 6.3).
    pub(crate) error_rate_range_pos_s: f64,
    /// w_max: the target acceleration pursuit must withstand, |w| <= w_max.
    pub target_accel_max_pos_s2: f64,
    /// Weights of |e| / window, |e'| / error-rate range and |u| / unit acceleration.
    pub(crate) weight_error: f64,
    pub(crate) weight_error_rate: f64,
    pub(crate) weight_input: f64,
    /// Weight of `|u_k - u_{k-1}|` / accel (0: no rate term, the table's
    /// parameter is `(e, e')`; above 0 it is `(e, e', u_{k-1})`).
    pub(crate) weight_input_rate: f64,
    /// The pursuit below the unit's base speed (`mpc::head`, "pursuit_base"):
    /// the target acceleration it withstands, 0 for no such table.
    pub(crate) base_speed_target_accel_max_pos_s2: f64,
    /// Its `|e'|` range.
    pub(crate) base_speed_error_rate_range_pos_s: f64,
    /// Its weight of `|u_k - u_{k-1}|` / (base speed x frame rate).
    pub(crate) base_speed_weight_input_rate: f64,
}

/// `[mpc.saccade]`: the minimum-time family f_1..f_Nmax of (6.3).
#[derive(Debug, Clone, PartialEq)]
pub struct SaccadeConfig {
    pub(crate) max_horizon: usize,
    pub(crate) norm: MpcNorm,
    /// |w̄| <= this: the known target accelerations the tables cover.
    pub target_accel_range_pos_s2: f64,
    /// T_set: the pursuit's robust invariant set computed inside this fraction of the
    /// pursuit window (1: the largest; smaller ends saccades nearer the centre).
    pub(crate) terminal_window_fraction: f64,
    pub(crate) weight_error: f64,
    pub(crate) weight_error_rate: f64,
    pub(crate) weight_input: f64,
}

/// Why a configuration could not be had.
#[derive(Debug, thiserror::Error)]
pub enum ConfigError {
    #[error("cannot read configuration {path}: {source}")]
    Read {
        path: String,
        source: std::io::Error,
    },
    #[error("{}", ProblemList(.0))]
    Invalid(Vec<Problem>),
}

struct ProblemList<'a>(&'a [Problem]);

impl fmt::Display for ProblemList<'_> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let count = self.0.len();
        write!(
            f,
            "{count} problem{} in the configuration:",
            if count == 1 { "" } else { "s" }
        )?;
        for problem in self.0 {
            write!(f, "\n  {problem}")?;
        }
        Ok(())
    }
}

impl Config {
    /// The tracking window, positions: the pursuit table's (`mpc.pursuit.window_pos`,
    /// Fig. 6.3: +-30), which the PID baseline shares so that both are judged alike.
    pub(crate) fn tracking_window_pos(&self) -> f64 {
        self.mpc.pursuit.window_pos
    }

    /// The embedded default configuration (the simulated head).
    pub fn embedded_default() -> Result<Config, ConfigError> {
        Config::from_toml(DEFAULT_TOML, DEFAULT_ORIGIN)
    }

    /// Reads and validates a file.
    pub fn load(path: &Path) -> Result<Config, ConfigError> {
        let text = std::fs::read_to_string(path).map_err(|source| ConfigError::Read {
            path: path.display().to_string(),
            source,
        })?;
        Config::from_file_text(&text, path)
    }

    /// Validates the text of the file at `path`: as [`Config::from_toml`], and a relative
    /// `mpc.tables_dir` or `camera_info` is taken relative to the file's folder (not to
    /// the working directory, which under systemd is `/`).
    pub fn from_file_text(text: &str, path: &Path) -> Result<Config, ConfigError> {
        let base = path.parent().unwrap_or(Path::new(""));
        let read = |name: &str| {
            let file = base.join(name);
            std::fs::read_to_string(&file)
                .map_err(|e| format!("cannot read {}: {e}", file.display()))
        };
        let mut config = schema::read(text, &path.display().to_string(), Some(&read))
            .map_err(ConfigError::Invalid)?;
        if let Some(dir) = &config.mpc.tables_dir
            && dir.is_relative()
        {
            config.mpc.tables_dir = Some(base.join(dir));
        }
        Ok(config)
    }

    /// Validates a document; `origin` names it in messages.
    pub fn from_toml(text: &str, origin: &str) -> Result<Config, ConfigError> {
        schema::read(text, origin, None).map_err(ConfigError::Invalid)
    }

    /// The side named `name`.
    pub fn side(&self, name: &str) -> Option<&SideConfig> {
        self.sides.iter().find(|s| s.name == name)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_nearest_region_inverts_the_region_azimuth() {
        let ring = RingRegions {
            count: 10,
            elevation_deg: 0.0,
        };
        for region in 1..=10 {
            let az = ring.azimuth_deg(region);
            assert_eq!(ring.nearest(az), region);
            assert_eq!(ring.nearest(az + 17.0), region);
            assert_eq!(ring.nearest(az - 17.0), region);
        }
        assert_eq!(ring.nearest(-46.0), 2);
        assert_eq!(ring.nearest(179.0), 6);
    }

    #[test]
    fn a_relative_tables_dir_is_relative_to_the_configuration_file() {
        let text = DEFAULT_TOML.replacen("[mpc]\n", "[mpc]\ntables_dir = \"tables\"\n", 1);
        let config = Config::from_file_text(&text, Path::new("/etc/chameleon/head.toml")).unwrap();
        assert_eq!(
            config.mpc.tables_dir.as_deref(),
            Some(Path::new("/etc/chameleon/tables"))
        );
        let text = DEFAULT_TOML.replacen("[mpc]\n", "[mpc]\ntables_dir = \"/var/t\"\n", 1);
        let config = Config::from_file_text(&text, Path::new("/etc/chameleon/head.toml")).unwrap();
        assert_eq!(config.mpc.tables_dir.as_deref(), Some(Path::new("/var/t")));
    }

    #[test]
    fn embedded_default_is_valid() {
        let config = Config::embedded_default();
        assert!(
            config.is_ok(),
            "{}",
            config.err().map(|e| e.to_string()).unwrap_or_default()
        );
    }

    #[test]
    fn ring_regions_go_clockwise_from_forward() {
        let ring = RingRegions {
            count: 10,
            elevation_deg: 0.0,
        };
        assert_eq!(ring.azimuth_deg(1), 0.0);
        assert!((ring.azimuth_deg(2) + 36.0).abs() < 1e-12);
        assert_eq!(ring.azimuth_deg(6), 180.0);
        assert!((ring.azimuth_deg(10) - 36.0).abs() < 1e-12);
    }

    #[test]
    fn wrap_stays_in_half_open_interval() {
        assert_eq!(wrap_deg(-180.0), 180.0);
        assert_eq!(wrap_deg(540.0), 180.0);
        assert!((wrap_deg(-190.0) - 170.0).abs() < 1e-12);
    }
}

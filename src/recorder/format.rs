//! The recording format, version 1: JSON lines.
//!
//! A recording is a text file with one JSON object per line; `"kind"` says
//! what the line is:
//! - `header` (first line): `format` = `"chameleon-record"`, `version` = 1,
//!   `chameleon_version`, `start_unix_s`, the seed, the configuration's
//!   origin (`config`), its text (`config_text`) and the whole validated
//!   configuration (`config_resolved`), the sides and their `mount_yaw_deg`,
//!   the frame rate and the
//!   time mode (`"virtual"` or `"wall"`). docs/recording.md has the rest.
//! - `cycle`: one control cycle of one side: `t_s` (when the cycle ran),
//!   `side`, `frame`, `captured_s` (exposure of the frame it used), `mode`,
//!   `region`, `head` (what the PTU driver last read: `available`, `pan_pos`,
//!   `tilt_pos`, `read_at_s`), `commands` (sent this cycle), `measurement` (or
//!   null: `x_px`, `y_px`, `area_px`, `delta_psi_deg`, `delta_theta_deg`, and
//!   the detector's `score`, null for the dark-disc detector),
//!   `frames_dropped` (so far), and in simulation `truth` (`pan_deg`,
//!   `tilt_deg`, `target` with `azimuth_deg`, `elevation_deg`, `pixel`).
//! - `plan`: the planner sent `side` to `region` (`step`, direction).
//! - `range`: two sides held the target in frames of one instant and their
//!   lines of sight were triangulated (`range::pairing`): `sides`, `frames`,
//!   `captured_s`, `range_m` (from the midpoint of the two units),
//!   `range_std_m`, `range_uncertainty_m` (two standard deviations: the
//!   true range lies within it 95 % of the time), `point_m`, `miss_m`,
//!   `vergence_deg`.
//! - `end` (last line): `t_s` and why the run stopped.
//!
//! Times are seconds since the start of the run. Angles in degrees, PTU
//! quantities in the unit's positions. Fields are only ever added within a
//! version; a change of meaning bumps `version`.

use serde::Serialize;

pub(crate) use crate::control::task::Cycle;
#[cfg(test)]
pub(crate) use crate::control::task::HeadState;
use crate::messages::FrameTruth;

pub(crate) const FORMAT: &str = "chameleon-record";
pub(crate) const VERSION: u32 = 1;
/// The MCAP topic that carries every record as its JSON line (encoding `json`, no schema).
pub(crate) const RECORD_TOPIC: &str = "/chameleon/record";

#[derive(Debug, Clone, PartialEq, Serialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub(crate) enum Record {
    Header(Header),
    Cycle(Cycle),
    Plan(Plan),
    Range(RangeRecord),
    End(End),
    /// The simulator's truth of one frame, from the simulated camera. Never
    /// written as a line of its own: the recorder puts it into the `truth` of
    /// the cycle that used that frame (`recorder::task`).
    #[serde(skip)]
    Truth(FrameTruthRecord),
}

/// What the simulated camera knew of one frame it delivered.
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct FrameTruthRecord {
    /// The side's name, as its cycles carry it.
    pub(crate) side: String,
    pub(crate) frame: u64,
    pub(crate) truth: FrameTruth,
}

#[derive(Debug, Clone, PartialEq, Serialize)]
pub(crate) struct Header {
    pub(crate) format: &'static str,
    pub(crate) version: u32,
    /// The binary's version (`CARGO_PKG_VERSION`).
    pub(crate) chameleon_version: String,
    /// When the run started, seconds since the Unix epoch (`RunOptions::start_unix_s`).
    pub(crate) start_unix_s: f64,
    pub(crate) seed: u64,
    /// Where the configuration came from.
    pub(crate) config: String,
    /// The configuration file as read (the embedded default's text without `--config`).
    pub(crate) config_text: String,
    /// The whole validated configuration, defaults filled in (Rust debug notation).
    pub(crate) config_resolved: String,
    pub(crate) sides: Vec<String>,
    /// Each side's mount yaw, degrees, in `sides` order: the target's head-frame
    /// azimuth minus it is the pan that would look at it.
    pub(crate) mount_yaw_deg: Vec<f64>,
    pub(crate) frame_rate_hz: f64,
    pub(crate) time: &'static str,
}

#[derive(Debug, Clone, PartialEq, Serialize)]
pub(crate) struct Plan {
    pub(crate) t_s: f64,
    pub(crate) side: String,
    pub(crate) step: u64,
    pub(crate) region: usize,
    pub(crate) azimuth_deg: f64,
    pub(crate) elevation_deg: f64,
    /// The horizon the chapter-5 planner's search reached for this plan (its
    /// configured N unless the step's deadline cut the deepening short);
    /// absent for the sweep.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub(crate) horizon: Option<usize>,
}

/// A range of the target from two sides' lines of sight of one instant.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub(crate) struct RangeRecord {
    /// When the range was made (the later sighting arrived).
    pub(crate) t_s: f64,
    /// The two sides and the frames, in configuration order.
    pub(crate) sides: [String; 2],
    pub(crate) frames: [u64; 2],
    /// The later of the two frames' exposures.
    pub(crate) captured_s: f64,
    /// Distance of the target from the midpoint of the two units, metres.
    pub(crate) range_m: f64,
    /// One standard deviation of `range_m`, from `vision.direction_std_deg`.
    pub(crate) range_std_m: f64,
    /// Two standard deviations: the range's 95 % bound.
    pub(crate) range_uncertainty_m: f64,
    /// The target, head frame, metres.
    pub(crate) point_m: [f64; 3],
    /// How far apart the two lines pass at their closest, metres.
    pub(crate) miss_m: f64,
    /// The angle between the two lines of sight, degrees.
    pub(crate) vergence_deg: f64,
}

#[derive(Debug, Clone, PartialEq, Serialize)]
pub(crate) struct End {
    pub(crate) t_s: f64,
    pub(crate) reason: String,
    pub(crate) records_lost: u64,
}

/// One line of the file, newline included.
pub(crate) fn to_line(record: &Record) -> Result<String, serde_json::Error> {
    let mut line = serde_json::to_string(record)?;
    line.push('\n');
    Ok(line)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::control::side::SideMode;
    use crate::messages::{Axis, PtuCommand};

    #[test]
    fn a_cycle_line_names_every_field() {
        let record = Record::Cycle(Cycle {
            t_s: 0.5,
            side: "left".into(),
            frame: 15,
            captured_s: 0.467,
            mode: SideMode::ScanSaccade,
            region: Some(7),
            head: HeadState {
                available: true,
                pan_pos: 10,
                tilt_pos: -2,
                read_at_s: 0.4,
                limit_events: [0, 0],
            },
            commands: vec![PtuCommand::Position {
                axis: Axis::Pan,
                position_pos: 1050,
            }],
            measurement: None,
            frames_dropped: 0,
            truth: None,
            track: None,
        });
        let line = to_line(&record).unwrap();
        assert_eq!(
            line,
            "{\"kind\":\"cycle\",\"t_s\":0.5,\"side\":\"left\",\"frame\":15,\"captured_s\":0.467,\
             \"mode\":\"scan_saccade\",\"region\":7,\"head\":{\"available\":true,\"pan_pos\":10,\"tilt_pos\":-2,\
             \"read_at_s\":0.4},\"commands\":[{\"kind\":\"position\",\"axis\":\"pan\",\
             \"position_pos\":1050}],\"measurement\":null,\"frames_dropped\":0,\"truth\":null}\n"
        );
    }
}

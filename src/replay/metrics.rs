//! How well a side tracked, from its recording and the simulator's truth
//! (pure): the figures of the tracking experiments of thesis 7.3.
//!
//! Every cycle record of a simulated run carries the truth at the exposure of
//! the frame it used: the head's pan and tilt and the target's head-frame
//! direction. The true tracking error per axis is the global error of 6.1,
//! `Δψ = ψ_t − ψ`, `Δθ = θ_t − θ`, with the target's azimuth taken in the
//! unit's frame (minus the mount's yaw).

use serde::Serialize;

use crate::config::wrap_deg;
use crate::control::tracking::REACHED_T_SET;

/// One cycle of one side, as the metrics and the plots need it.
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct CycleSample {
    /// Exposure time of the frame the cycle used, seconds.
    pub(crate) t_s: f64,
    pub(crate) mode: String,
    /// The head's true pan and tilt, degrees.
    pub(crate) camera_deg: [f64; 2],
    /// The target's true direction in the unit's pan and tilt, degrees.
    pub(crate) target_deg: Option<[f64; 2]>,
    /// Whether the target's centre was inside the frame.
    pub(crate) in_fov: bool,
    /// The pan law's input this cycle (the head acceleration it chose),
    /// positions/s^2; None when no law ran.
    pub(crate) pan_input_pos_s2: Option<f64>,
    /// The pan speed command sent this cycle, positions/s, if one was.
    pub(crate) pan_command_pos_s: Option<f64>,
    /// Per axis: the saccade's steps to `T_set` (`Some(0)`: the axis is in
    /// it, on pursuit; `None`: outside every `K_N`, the braking curve, or no
    /// saccade) and whether the unit's top speed bound the law's input
    /// (`track` of the recording).
    pub(crate) steps_to_go: [Option<usize>; 2],
    pub(crate) at_top_speed: [bool; 2],
    /// Whether a saccade ended in `T_set` this cycle (its transition says so).
    pub(crate) saccade_reached_t_set: bool,
}

impl CycleSample {
    /// The true global errors `[Δψ, Δθ]`, degrees.
    pub(crate) fn error_deg(&self) -> Option<[f64; 2]> {
        self.target_deg.map(|t| {
            [
                wrap_deg(t[0] - self.camera_deg[0]),
                t[1] - self.camera_deg[1],
            ]
        })
    }

    pub(crate) fn is_tracking(&self) -> bool {
        matches!(self.mode.as_str(), "pursuit" | "saccade" | "reacquire")
    }
}

/// Why the samples could not be read.
#[derive(Debug, thiserror::Error)]
pub(crate) enum RecordingError {
    #[error("line {line}: {message}")]
    Line { line: usize, message: String },
    #[error("the recording has no cycle of side \"{0}\" with the simulator's truth")]
    NoCycles(String),
}

/// The cycles of `side` from a recording (JSON lines), with the mount's yaw
/// to put the target's azimuth in the unit's frame.
pub(crate) fn samples_from_recording(
    text: &str,
    side: &str,
    mount_yaw_deg: f64,
) -> Result<Vec<CycleSample>, RecordingError> {
    let mut samples = Vec::new();
    for (index, line) in text.lines().enumerate() {
        let bad = |message: String| RecordingError::Line {
            line: index + 1,
            message,
        };
        if line.trim().is_empty() {
            continue;
        }
        let value: serde_json::Value =
            serde_json::from_str(line).map_err(|e| bad(format!("not JSON: {e}")))?;
        if value["kind"] != "cycle" || value["side"] != side {
            continue;
        }
        let truth = &value["truth"];
        if truth.is_null() {
            continue;
        }
        let number = |v: &serde_json::Value, what: &str| {
            v.as_f64()
                .ok_or_else(|| bad(format!("`{what}` is not a number")))
        };
        let target = &truth["target"];
        let target_deg = if target.is_null() {
            None
        } else {
            Some([
                wrap_deg(
                    number(&target["azimuth_deg"], "truth.target.azimuth_deg")? - mount_yaw_deg,
                ),
                number(&target["elevation_deg"], "truth.target.elevation_deg")?,
            ])
        };
        let pan_input_pos_s2 = value["track"]["u_pos_s2"][0].as_f64();
        let pan_command_pos_s = value["commands"].as_array().and_then(|commands| {
            commands
                .iter()
                .rev()
                .filter(|c| c["kind"] == "velocity" && c["axis"] == "pan")
                .find_map(|c| c["speed_pos_s"].as_f64())
        });
        let track = &value["track"];
        let steps_to_go = [0, 1].map(|k| {
            track["steps_to_go"][k]
                .as_u64()
                .and_then(|n| usize::try_from(n).ok())
        });
        let at_top_speed = [0, 1].map(|k| track["at_top_speed"][k].as_bool() == Some(true));
        let saccade_reached_t_set = value["track"]["transitions"].as_array().is_some_and(|ts| {
            ts.iter().any(|t| {
                t["from"] == "saccade"
                    && t["reason"]
                        .as_str()
                        .is_some_and(|r| r.starts_with(REACHED_T_SET))
            })
        });
        samples.push(CycleSample {
            pan_input_pos_s2,
            pan_command_pos_s,
            steps_to_go,
            at_top_speed,
            saccade_reached_t_set,
            t_s: number(&value["captured_s"], "captured_s")?,
            mode: value["mode"].as_str().unwrap_or("unknown").to_string(),
            camera_deg: [
                number(&truth["pan_deg"], "truth.pan_deg")?,
                number(&truth["tilt_deg"], "truth.tilt_deg")?,
            ],
            target_deg,
            in_fov: !target.is_null() && !target["pixel"].is_null(),
        });
    }
    if samples.is_empty() {
        return Err(RecordingError::NoCycles(side.to_string()));
    }
    Ok(samples)
}

/// The summary of `chameleon sim --json` for one side.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct TrackingMetrics {
    /// Time from the start to the first tracking cycle, seconds (None: never).
    pub acquired_after_s: Option<f64>,
    /// Seconds of tracking measured (from acquisition to the end).
    pub(crate) tracked_s: f64,
    /// Fraction of that time with the target inside the tracking window
    /// (|Δψ| and |Δθ| within `window_deg`) and inside the field of view.
    pub in_window: f64,
    pub in_view: f64,
    pub(crate) window_deg: f64,
    pub saccades: usize,
    /// When each saccade started (exposure time of its first cycle's frame), seconds.
    pub saccade_starts_s: Vec<f64>,
    /// Each saccade's duration, seconds.
    pub(crate) saccade_durations_s: Vec<f64>,
    /// Saccades whose first step found every axis not yet in `T_set` inside
    /// some `K_N`, `N <= N_max` (6.3: minimum time to `T_set` from there).
    pub saccades_from_k: usize,
    /// Of those, the ones in `T_set` within `N_max + 1` frames of their start.
    pub saccades_from_k_arrived: usize,
    /// Saccades that ended in `T_set` at all (the rest were cut by
    /// `control.max_saccade_s`).
    pub saccades_arrived: usize,
    /// Times the target was lost: an end of pursuit (for want of the target
    /// or into a saccade) not back in pursuit within [`LOSS_GRACE_S`], and
    /// every hand-back to scanning.
    pub losses: usize,
    /// Each reacquisition's duration (reacquire to pursuit), seconds.
    pub(crate) reacquisition_s: Vec<f64>,
    /// Times tracking handed back to scanning.
    pub handed_back: usize,
    /// RMS of the true error's norm over the pursuit cycles, degrees.
    pub rms_pursuit_error_deg: f64,
    /// Largest true error's norm while tracking, degrees.
    pub max_error_deg: f64,
    /// The largest error a camera that stood still where it pointed at
    /// acquisition would have had over the same time, degrees: a loop that
    /// ends further from the target than this has made things worse than
    /// doing nothing (graceful beyond the unit's capacity: `max_error_deg`
    /// at most this).
    pub standing_still_max_error_deg: f64,
    /// Whether the run ended tracking: in pursuit, or in a saccade or
    /// reacquisition with the target inside the window. Ending in
    /// reacquisition with the target outside the window is a failure.
    pub tracking_at_end: bool,
    /// RMS of the pan law's input over the pursuit cycles, positions/s^2
    /// (what the loop spends: chatter shows here).
    pub rms_pursuit_input_pos_s2: f64,
    /// Pan speed commands sent per second of pursuit.
    pub pursuit_commands_per_s: f64,
    /// Seconds after the last change of mode (a transient's end) until the
    /// last pan speed command of the run; None without a command after it.
    pub(crate) commanding_after_last_transient_s: Option<f64>,
    /// How often the unit's top speed bound the law's input, per law, in
    /// axis-cycles (pan and tilt each count) while tracking.
    pub speed_bound: SpeedBound,
}

/// Axis-cycles at the unit's top speed (the input takes the head to it within
/// a frame, `control::tracking::reaches_top_speed`) against all axis-cycles,
/// by the law that chose the input.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize)]
pub struct SpeedBound {
    /// The pursuit table: pursuit, and an axis already in `T_set` during a saccade.
    pub pursuit: BoundCount,
    /// A saccade step of some `f_N` (`N >= 1`).
    pub saccade_table: BoundCount,
    /// A saccade step outside every `K_N`: the braking curve.
    pub braking: BoundCount,
    /// Reacquisition (the pursuit table where it holds the state, else the braking curve).
    pub reacquire: BoundCount,
}

#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize)]
pub struct BoundCount {
    pub at_top_speed: usize,
    pub axis_cycles: usize,
}

impl BoundCount {
    fn add(&mut self, at_top_speed: bool) {
        self.axis_cycles += 1;
        self.at_top_speed += usize::from(at_top_speed);
    }
}

/// An end of pursuit that comes back to pursuit within this is not a loss.
pub(crate) const LOSS_GRACE_S: f64 = 0.5;

/// The figures of one side's samples, in time order.
///
/// `max_horizon` is the saccade tables' `N_max` (`mpc.saccade.max_horizon`).
pub(crate) fn tracking_metrics(
    samples: &[CycleSample],
    window_deg: f64,
    max_horizon: usize,
) -> TrackingMetrics {
    let first = samples.iter().position(CycleSample::is_tracking);
    let tracked = first.map_or(&samples[..0], |i| &samples[i..]);
    let mut m = TrackingMetrics {
        acquired_after_s: first.map(|i| samples[i].t_s - samples[0].t_s),
        tracked_s: match (tracked.first(), tracked.last()) {
            (Some(a), Some(b)) => b.t_s - a.t_s,
            _ => 0.0,
        },
        in_window: 0.0,
        in_view: 0.0,
        window_deg,
        saccades: 0,
        saccade_starts_s: Vec::new(),
        saccade_durations_s: Vec::new(),
        saccades_from_k: 0,
        saccades_from_k_arrived: 0,
        saccades_arrived: 0,
        losses: 0,
        reacquisition_s: Vec::new(),
        handed_back: 0,
        rms_pursuit_error_deg: 0.0,
        max_error_deg: 0.0,
        standing_still_max_error_deg: 0.0,
        tracking_at_end: false,
        rms_pursuit_input_pos_s2: 0.0,
        pursuit_commands_per_s: 0.0,
        commanding_after_last_transient_s: None,
        speed_bound: SpeedBound::default(),
    };
    m.tracking_at_end = samples.last().is_some_and(|s| {
        s.mode == "pursuit"
            || (s.is_tracking()
                && s.error_deg()
                    .is_some_and(|e| e[0].abs() <= window_deg && e[1].abs() <= window_deg))
    });
    if tracked.is_empty() {
        return m;
    }
    let (mut in_window, mut in_view, mut sum_sq, mut pursuit_cycles) =
        (0usize, 0usize, 0.0, 0usize);
    let (mut input_sq, mut pursuit_commands) = (0.0, 0usize);
    let standing = tracked[0].camera_deg;
    for s in tracked {
        if let Some(t) = s.target_deg {
            let still = wrap_deg(t[0] - standing[0]).hypot(t[1] - standing[1]);
            m.standing_still_max_error_deg = m.standing_still_max_error_deg.max(still);
        }
        let error = s.error_deg();
        if error.is_some_and(|e| e[0].abs() <= window_deg && e[1].abs() <= window_deg) {
            in_window += 1;
        }
        in_view += usize::from(s.in_fov);
        let norm = error.map_or(f64::INFINITY, |e| e[0].hypot(e[1]));
        if s.is_tracking() {
            m.max_error_deg = m.max_error_deg.max(norm);
        }
        if s.mode == "pursuit" && norm.is_finite() {
            sum_sq += norm * norm;
            pursuit_cycles += 1;
        }
        if s.mode == "pursuit" {
            input_sq += s.pan_input_pos_s2.map_or(0.0, |u| u * u);
            pursuit_commands += usize::from(s.pan_command_pos_s.is_some());
        }
        for k in 0..2 {
            let b = &mut m.speed_bound;
            let count = match (s.mode.as_str(), s.steps_to_go[k]) {
                ("pursuit", _) | ("saccade", Some(0)) => &mut b.pursuit,
                ("saccade", Some(_)) => &mut b.saccade_table,
                ("saccade", None) => &mut b.braking,
                ("reacquire", _) => &mut b.reacquire,
                _ => continue,
            };
            count.add(s.at_top_speed[k]);
        }
    }
    let pursuit_all = tracked.iter().filter(|s| s.mode == "pursuit").count();
    if pursuit_all > 0 {
        m.rms_pursuit_input_pos_s2 = (input_sq / pursuit_all as f64).sqrt();
        let period = (m.tracked_s / (tracked.len().max(2) - 1) as f64).max(1e-9);
        m.pursuit_commands_per_s = pursuit_commands as f64 / (pursuit_all as f64 * period);
    }
    let last_change = tracked
        .windows(2)
        .rposition(|w| w[0].mode != w[1].mode)
        .map_or(tracked[0].t_s, |i| tracked[i + 1].t_s);
    m.commanding_after_last_transient_s = tracked
        .iter()
        .rev()
        .find(|s| s.pan_command_pos_s.is_some())
        .filter(|s| s.t_s >= last_change)
        .map(|s| s.t_s - last_change);
    m.in_window = in_window as f64 / tracked.len() as f64;
    m.in_view = in_view as f64 / tracked.len() as f64;
    if pursuit_cycles > 0 {
        m.rms_pursuit_error_deg = (sum_sq / pursuit_cycles as f64).sqrt();
    }
    count_episodes(tracked, &mut m);
    count_arrivals(tracked, max_horizon, &mut m);
    m
}

/// Which saccades started inside `K_Nmax` and which reached `T_set` (the
/// saccade figures of issue 15): a saccade's steps are the cycles from its
/// first to the one that finds the state in `T_set`.
fn count_arrivals(tracked: &[CycleSample], max_horizon: usize, m: &mut TrackingMetrics) {
    let mut start: Option<(usize, bool)> = None;
    for (index, s) in tracked.iter().enumerate() {
        let begins = s.mode == "saccade" && (index == 0 || tracked[index - 1].mode != "saccade");
        if begins {
            let from_k = s
                .steps_to_go
                .iter()
                .all(|n| n.is_some_and(|n| n <= max_horizon));
            m.saccades_from_k += usize::from(from_k);
            start = Some((index, from_k));
        }
        if s.saccade_reached_t_set {
            if let Some((first, from_k)) = start.take() {
                m.saccades_arrived += 1;
                let in_time = index - first <= max_horizon + 1;
                m.saccades_from_k_arrived += usize::from(from_k && in_time);
            }
        } else if s.mode != "saccade" {
            start = None;
        }
    }
}

/// Saccades, losses, reacquisitions and hand-backs from the mode sequence.
fn count_episodes(tracked: &[CycleSample], m: &mut TrackingMetrics) {
    let mut saccade_start = None;
    let mut reacquire_start = None;
    for (index, pair) in tracked.windows(2).enumerate() {
        let (a, b) = (&pair[0], &pair[1]);
        if a.mode == b.mode {
            continue;
        }
        if a.mode == "pursuit" && b.is_tracking() {
            // A loss unless back in pursuit within the grace time; an end
            // of tracking in that time is a hand-back (counted below), and a
            // run that ends in it cannot tell.
            let mut outcome = None;
            for s in &tracked[index + 1..] {
                if s.mode == "pursuit" || !s.is_tracking() {
                    outcome = Some(false);
                    break;
                }
                if s.t_s - b.t_s > LOSS_GRACE_S {
                    outcome = Some(true);
                    break;
                }
            }
            m.losses += usize::from(outcome == Some(true));
        }
        match (a.mode.as_str(), b.mode.as_str()) {
            (_, "saccade") => {
                m.saccades += 1;
                m.saccade_starts_s.push(b.t_s);
                saccade_start = Some(b.t_s);
            }
            (_, "reacquire") => reacquire_start = Some(b.t_s),
            _ => {}
        }
        if a.mode == "saccade" {
            if let Some(start) = saccade_start.take() {
                m.saccade_durations_s.push(b.t_s - start);
            }
        }
        if a.is_tracking() && !b.is_tracking() {
            m.handed_back += 1;
            m.losses += 1;
            reacquire_start = None;
        } else if a.mode == "reacquire" && b.mode == "pursuit" {
            if let Some(start) = reacquire_start.take() {
                m.reacquisition_s.push(b.t_s - start);
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sample(t: f64, mode: &str, camera: f64, target: f64) -> CycleSample {
        CycleSample {
            t_s: t,
            mode: mode.into(),
            camera_deg: [camera, 0.0],
            target_deg: Some([target, 0.0]),
            in_fov: (target - camera).abs() < 20.0,
            pan_input_pos_s2: None,
            pan_command_pos_s: None,
            steps_to_go: [None; 2],
            saccade_reached_t_set: false,
            at_top_speed: [false; 2],
        }
    }

    #[test]
    fn the_figures_count_what_happened() {
        let samples = vec![
            sample(0.0, "inspect", 0.0, 10.0),
            sample(0.1, "pursuit", 0.0, 1.0),
            sample(0.2, "pursuit", 0.0, 1.0),
            sample(0.3, "saccade", 0.0, 5.0),
            sample(0.4, "saccade", 3.0, 5.0),
            sample(0.5, "reacquire", 5.0, 5.0),
            sample(0.6, "pursuit", 5.0, 5.5),
            sample(0.7, "reacquire", 5.0, 30.0),
            sample(0.8, "inspect", 5.0, 30.0),
        ];
        let m = tracking_metrics(&samples, 1.5, 4);
        assert_eq!(m.acquired_after_s, Some(0.1));
        assert_eq!(m.saccades, 1);
        assert!((m.saccade_durations_s[0] - 0.2).abs() < 1e-12);
        assert_eq!(m.reacquisition_s.len(), 1);
        assert_eq!(m.losses, 1);
        assert_eq!(m.handed_back, 1);
        // Pursuit errors 1, 1, 0.5: RMS sqrt(2.25 / 3).
        assert!((m.rms_pursuit_error_deg - (2.25_f64 / 3.0).sqrt()).abs() < 1e-12);
        assert_eq!(m.max_error_deg, 25.0);
        // In the window: 0.1, 0.2, 0.5, 0.6 of 8 tracked samples.
        assert!((m.in_window - 4.0 / 8.0).abs() < 1e-12);
        assert!(!m.tracking_at_end);
        // A camera left at 0 deg (its pointing at acquisition, 0.1 s):
        // the target at 30 deg at most.
        assert_eq!(m.standing_still_max_error_deg, 30.0);
    }

    #[test]
    fn a_camera_that_swings_past_the_target_is_worse_than_standing_still() {
        // A target oscillating by 2 deg; the camera, late by half a period,
        // swings by 2 deg too: errors of 4 deg where standing still had 2.
        let samples: Vec<_> = (0..40)
            .map(|k| {
                let t = k as f64 * 0.05;
                let target = 2.0 * (std::f64::consts::TAU * t).sin();
                sample(t, "reacquire", -target, target)
            })
            .collect();
        let m = tracking_metrics(&samples, 1.5, 4);
        assert!((m.standing_still_max_error_deg - 2.0).abs() < 1e-9);
        assert!((m.max_error_deg - 4.0).abs() < 1e-9);
    }

    /// Each axis-cycle at the top speed is counted under the law that chose
    /// its input: pursuit (and an axis done in a saccade), f_N, braking.
    #[test]
    fn top_speed_cycles_are_counted_per_law() {
        let with = |mode: &str, steps: [Option<usize>; 2], top: [bool; 2]| CycleSample {
            steps_to_go: steps,
            at_top_speed: top,
            ..sample(0.0, mode, 0.0, 0.0)
        };
        let samples = vec![
            with("inspect", [None; 2], [true, true]),
            with("pursuit", [None; 2], [true, false]),
            with("pursuit", [None; 2], [false, false]),
            with("saccade", [Some(2), None], [true, true]),
            with("saccade", [Some(0), Some(1)], [false, false]),
            with("reacquire", [None; 2], [false, true]),
        ];
        let b = tracking_metrics(&samples, 1.5, 4).speed_bound;
        let c = |at_top_speed, axis_cycles| BoundCount {
            at_top_speed,
            axis_cycles,
        };
        assert_eq!(b.pursuit, c(1, 5));
        assert_eq!(b.saccade_table, c(1, 2));
        assert_eq!(b.braking, c(1, 1));
        assert_eq!(b.reacquire, c(1, 2));
    }

    #[test]
    fn saccades_from_k_count_as_arrived_only_in_t_set_within_n_max_plus_one_frames() {
        let saccade = |t: f64, steps: [Option<usize>; 2]| CycleSample {
            steps_to_go: steps,
            ..sample(t, "saccade", 0.0, 1.0)
        };
        let arrived = |t: f64| CycleSample {
            saccade_reached_t_set: true,
            ..sample(t, "reacquire", 0.0, 1.0)
        };
        let mut samples = vec![sample(0.0, "pursuit", 0.0, 1.0)];
        // From K_2 (tilt already in T_set), in T_set two steps later.
        samples.push(saccade(0.1, [Some(2), Some(0)]));
        samples.push(saccade(0.2, [Some(1), Some(0)]));
        samples.push(arrived(0.3));
        samples.push(sample(0.4, "pursuit", 0.0, 1.0));
        // Outside every K_N on pan: arrives, but not from K.
        samples.push(saccade(0.5, [None, Some(0)]));
        samples.push(arrived(0.6));
        samples.push(sample(0.7, "pursuit", 0.0, 1.0));
        // From K_4, but six steps: arrived late.
        for k in 0..6 {
            samples.push(saccade(0.8 + 0.1 * f64::from(k), [Some(4), Some(0)]));
        }
        samples.push(arrived(1.4));
        samples.push(sample(1.5, "pursuit", 0.0, 1.0));
        // From K_1, cut before T_set.
        samples.push(saccade(1.6, [Some(1), Some(0)]));
        samples.push(sample(1.7, "reacquire", 0.0, 1.0));
        let m = tracking_metrics(&samples, 1.5, 4);
        assert_eq!(m.saccades, 4);
        assert_eq!(m.saccades_from_k, 3);
        assert_eq!(m.saccades_arrived, 3);
        assert_eq!(m.saccades_from_k_arrived, 1);
    }

    #[test]
    fn a_long_way_back_is_a_loss_and_ending_outside_the_window_a_failure() {
        // Pursuit ends into a saccade at 0.2 s and comes back only at 0.9 s:
        // a loss without a hand-back. The run then ends in reacquisition
        // 11 deg behind the target: not tracking at the end.
        let mut samples = vec![
            sample(0.0, "pursuit", 0.0, 0.5),
            sample(0.1, "pursuit", 0.0, 0.5),
        ];
        for k in 2..9 {
            samples.push(sample(f64::from(k) / 10.0, "reacquire", 0.0, 3.0));
        }
        samples.push(sample(0.9, "pursuit", 3.0, 3.0));
        samples.push(sample(1.0, "reacquire", 3.0, 14.0));
        let m = tracking_metrics(&samples, 1.5, 4);
        assert_eq!((m.losses, m.handed_back), (1, 0), "{m:#?}");
        assert!(!m.tracking_at_end);
        // Back within 0.5 s: no loss; ending in reacquisition inside the
        // window still counts as tracking.
        let samples = vec![
            sample(0.0, "pursuit", 0.0, 0.5),
            sample(0.1, "pursuit", 0.0, 0.5),
            sample(0.2, "saccade", 0.0, 3.0),
            sample(0.3, "reacquire", 2.0, 3.0),
            sample(0.4, "pursuit", 3.0, 3.0),
            sample(0.5, "reacquire", 3.0, 3.5),
        ];
        let m = tracking_metrics(&samples, 1.5, 4);
        assert_eq!((m.losses, m.handed_back), (0, 0), "{m:#?}");
        assert!(m.tracking_at_end, "{m:#?}");
    }

    #[test]
    fn recordings_are_read_and_bad_lines_named() {
        let text = concat!(
            r#"{"kind":"header","version":1}"#,
            "\n",
            r#"{"kind":"cycle","side":"right","captured_s":0.5,"mode":"pursuit","truth":{"pan_deg":44.0,"tilt_deg":0.0,"target":{"azimuth_deg":-45.0,"elevation_deg":0.5,"pixel":[160.0,120.0]}}}"#,
            "\n",
            r#"{"kind":"cycle","side":"left","captured_s":0.5,"mode":"inspect","truth":null}"#,
            "\n"
        );
        let samples = samples_from_recording(text, "right", -90.0).unwrap_or_default();
        assert_eq!(samples.len(), 1);
        let e = samples[0].error_deg().unwrap_or_default();
        assert!(
            (e[0] - 1.0).abs() < 1e-12 && (e[1] - 0.5).abs() < 1e-12,
            "{e:?}"
        );
        let broken = format!("{text}{{\"kind\":\"cycle\",\"side\":\"right\",\"truth\":{{}}}}\n");
        let message = samples_from_recording(&broken, "right", -90.0)
            .err()
            .map(|e| e.to_string())
            .unwrap_or_default();
        assert!(message.starts_with("line 4:"), "{message}");
        assert!(samples_from_recording(text, "middle", 0.0).is_err());
    }
}

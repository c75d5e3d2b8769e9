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

/// One cycle of one side, as the metrics and the plots need it.
#[derive(Debug, Clone, PartialEq)]
pub struct CycleSample {
    /// Exposure time of the frame the cycle used, seconds.
    pub t_s: f64,
    pub mode: String,
    /// The head's true pan and tilt, degrees.
    pub camera_deg: [f64; 2],
    /// The target's true direction in the unit's pan and tilt, degrees.
    pub target_deg: Option<[f64; 2]>,
    /// Whether the target's centre was inside the frame.
    pub in_fov: bool,
}

impl CycleSample {
    /// The true global errors `[Δψ, Δθ]`, degrees.
    pub fn error_deg(&self) -> Option<[f64; 2]> {
        self.target_deg.map(|t| {
            [
                wrap_deg(t[0] - self.camera_deg[0]),
                t[1] - self.camera_deg[1],
            ]
        })
    }

    pub fn is_tracking(&self) -> bool {
        matches!(self.mode.as_str(), "pursuit" | "saccade" | "reacquire")
    }
}

/// Why the samples could not be read.
#[derive(Debug, thiserror::Error)]
pub enum RecordingError {
    #[error("line {line}: {message}")]
    Line { line: usize, message: String },
    #[error("the recording has no cycle of side \"{0}\" with the simulator's truth")]
    NoCycles(String),
}

/// The cycles of `side` from a recording (JSON lines), with the mount's yaw
/// to put the target's azimuth in the unit's frame.
pub fn samples_from_recording(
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
        samples.push(CycleSample {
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
    pub tracked_s: f64,
    /// Fraction of that time with the target inside the tracking window
    /// (|Δψ| and |Δθ| within `window_deg`) and inside the field of view.
    pub in_window: f64,
    pub in_view: f64,
    pub window_deg: f64,
    pub saccades: usize,
    /// When each saccade started (exposure time of its first cycle's frame), seconds.
    pub saccade_starts_s: Vec<f64>,
    /// Each saccade's duration, seconds.
    pub saccade_durations_s: Vec<f64>,
    /// Times the target was lost (pursuit ended for want of the target).
    pub losses: usize,
    /// Each reacquisition's duration (reacquire to pursuit), seconds.
    pub reacquisition_s: Vec<f64>,
    /// Times tracking handed back to scanning.
    pub handed_back: usize,
    /// RMS of the true error's norm over the pursuit cycles, degrees.
    pub rms_pursuit_error_deg: f64,
    /// Largest true error's norm while tracking, degrees.
    pub max_error_deg: f64,
    /// Whether the last cycle was tracking.
    pub tracking_at_end: bool,
}

/// The figures of one side's samples, in time order.
pub fn tracking_metrics(samples: &[CycleSample], window_deg: f64) -> TrackingMetrics {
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
        losses: 0,
        reacquisition_s: Vec::new(),
        handed_back: 0,
        rms_pursuit_error_deg: 0.0,
        max_error_deg: 0.0,
        tracking_at_end: samples.last().is_some_and(CycleSample::is_tracking),
    };
    if tracked.is_empty() {
        return m;
    }
    let (mut in_window, mut in_view, mut sum_sq, mut pursuit_cycles) =
        (0usize, 0usize, 0.0, 0usize);
    for s in tracked {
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
    }
    m.in_window = in_window as f64 / tracked.len() as f64;
    m.in_view = in_view as f64 / tracked.len() as f64;
    if pursuit_cycles > 0 {
        m.rms_pursuit_error_deg = (sum_sq / pursuit_cycles as f64).sqrt();
    }
    count_episodes(tracked, &mut m);
    m
}

/// Saccades, losses, reacquisitions and hand-backs from the mode sequence.
fn count_episodes(tracked: &[CycleSample], m: &mut TrackingMetrics) {
    let mut saccade_start = None;
    let mut reacquire_start = None;
    for pair in tracked.windows(2) {
        let (a, b) = (&pair[0], &pair[1]);
        if a.mode == b.mode {
            continue;
        }
        match (a.mode.as_str(), b.mode.as_str()) {
            (_, "saccade") => {
                m.saccades += 1;
                m.saccade_starts_s.push(b.t_s);
                saccade_start = Some(b.t_s);
            }
            ("pursuit", "reacquire") => {
                m.losses += 1;
                reacquire_start = Some(b.t_s);
            }
            (_, "reacquire") => reacquire_start = Some(b.t_s),
            _ => {}
        }
        if a.mode == "saccade" {
            if let Some(start) = saccade_start.take() {
                m.saccade_durations_s.push(b.t_s - start);
            }
        }
        if a.mode == "reacquire" {
            match b.mode.as_str() {
                "pursuit" => {
                    if let Some(start) = reacquire_start.take() {
                        m.reacquisition_s.push(b.t_s - start);
                    }
                }
                "saccade" => {}
                _ => {
                    m.handed_back += 1;
                    reacquire_start = None;
                }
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
        let m = tracking_metrics(&samples, 1.5);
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

//! What a run reports when it ends.

use std::fmt;
use std::path::PathBuf;

use crate::control::task::ControlStats;
use crate::messages::CameraStats;
use crate::planner::task::PlannerStats;
use crate::ptu::LinkStats;
use crate::range::task::RangeStats;
use crate::recorder::task::RecorderStats;
use crate::vision::task::VisionStats;

#[derive(Debug, Clone, PartialEq, Eq)]
pub enum StopReason {
    /// `--duration` elapsed.
    Duration,
    /// SIGTERM or SIGINT.
    Signal(&'static str),
    /// A task ended on its own, which only happens when something failed.
    TaskEnded(String),
}

impl fmt::Display for StopReason {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            StopReason::Duration => write!(f, "duration reached"),
            StopReason::Signal(name) => write!(f, "{name} received"),
            StopReason::TaskEnded(name) => write!(f, "task {name} ended unexpectedly"),
        }
    }
}

#[derive(Debug, Clone, PartialEq)]
pub struct SideSummary {
    pub(crate) name: String,
    pub camera: CameraStats,
    pub vision: VisionStats,
    pub control: ControlStats,
    pub link: LinkStats,
}

#[derive(Debug, Clone, PartialEq)]
pub(crate) struct RecordingSummary {
    pub(crate) path: PathBuf,
    pub(crate) stats: RecorderStats,
    pub(crate) lost: u64,
}

#[derive(Debug, Clone, PartialEq)]
pub struct Summary {
    pub stop: StopReason,
    /// Time on the run's clock (virtual on the simulated head).
    pub run_s: f64,
    pub wall_s: f64,
    pub sides: Vec<SideSummary>,
    pub planner: PlannerStats,
    /// The range of a target two sides held (`range::task`).
    pub(crate) range: RangeStats,
    pub(crate) recording: Option<RecordingSummary>,
    /// Tasks that panicked, with their message.
    pub(crate) failures: Vec<String>,
    /// Whether the graph held a simulated world (`head.backend = "sim"`).
    pub(crate) simulated_world: bool,
}

impl Summary {
    /// A run is clean when it stopped as asked and nothing failed.
    pub fn is_clean(&self) -> bool {
        !matches!(self.stop, StopReason::TaskEnded(_))
            && self.failures.is_empty()
            && self
                .recording
                .as_ref()
                .is_none_or(|r| r.stats.error.is_none() && r.lost == 0)
    }
}

impl fmt::Display for Summary {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let speed = if self.wall_s > 0.0 {
            self.run_s / self.wall_s
        } else {
            0.0
        };
        writeln!(
            f,
            "ran {:.3} s in {:.3} s of wall time ({speed:.1}x); stopped: {}",
            self.run_s, self.wall_s, self.stop
        )?;
        for side in &self.sides {
            let c = &side.control;
            writeln!(
                f,
                "side {}: {} frames ({} dropped), {} cycles, {} saccades, target in view {} cycles \
                 (target truly in {} frames), {} commands applied ({} refused), {} position polls, {}",
                side.name,
                side.camera.frames_captured,
                side.vision.frames_dropped,
                c.cycles,
                c.saccades,
                c.cycles_target_in_view,
                side.camera.frames_target_truly_in_frame,
                side.link.commands_applied,
                side.link.commands_refused,
                side.link.polls,
                if side.link.configuration_refused {
                    "the unit does not match the configuration (see the log)"
                } else if side.link.halted_on_stop {
                    "halted on stop"
                } else {
                    "halt NOT acknowledged on stop"
                },
            )?;
        }
        writeln!(
            f,
            "world: {}",
            if self.simulated_world {
                "simulated"
            } else {
                "none (hardware backends)"
            }
        )?;
        writeln!(
            f,
            "planner: {} requests, {} reports",
            self.planner.requests, self.planner.reports
        )?;
        if self.range.ranges + self.range.refused > 0 {
            writeln!(
                f,
                "range: {} ranges from two sides' lines of sight ({} pairs refused)",
                self.range.ranges, self.range.refused
            )?;
        }
        if let Some(r) = &self.recording {
            write!(
                f,
                "recording: {} ({} {}",
                r.path.display(),
                r.stats.lines,
                if crate::daemon::supervisor::is_mcap(&r.path) {
                    "messages"
                } else {
                    "lines"
                }
            )?;
            if r.lost > 0 {
                write!(f, ", {} records LOST", r.lost)?;
            }
            if let Some(e) = &r.stats.error {
                write!(f, ", error: {e}")?;
            }
            writeln!(f, ")")?;
        }
        for failure in &self.failures {
            writeln!(f, "failure: {failure}")?;
        }
        Ok(())
    }
}

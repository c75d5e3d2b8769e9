//! The control task of one side: one cycle per measurement.
//!
//! Channel policy: measurements arrive on a bounded `mpsc` (one per frame
//! vision processed); the planner's request and the driver's feedback are
//! `watch`es read at the start of the cycle (the newest is what counts).
//! Commands go to the PTU driver on a bounded `mpsc` with `send().await`:
//! never dropped; if the driver is behind, the cycle waits for room. The send
//! is made after `select!` has returned, never inside it, where cancelling a
//! branch could lose the message.
//!
//! Each cycle is handed to a [`CycleSink`] (the recorder's, in the daemon):
//! the task says what it did, the sink decides whether and where it is kept.
//! Simulation truth is not the control loop's to see: the recorder joins it
//! to the cycle by side and frame.

use serde::Serialize;
use tokio::sync::{mpsc, watch};
use tokio_util::sync::CancellationToken;

use crate::clock::{Clock, seconds};
use crate::control::side::{SideController, SideMode};
use crate::control::tracking::TrackStep;
use crate::messages::{
    Detection, FrameTruth, LivenessTick, Measurement, PtuCommand, PtuFeedback, ScanRequest,
    SideIndex, SideReport, SideReportKind,
};

/// Where the control task's cycles go.
pub(crate) trait CycleSink: Send + Sync {
    /// Whether cycles are wanted at all: the task skips building them otherwise.
    fn wants_cycles(&self) -> bool;
    /// Takes one cycle; must be cheap and never block (it runs in the loop).
    fn cycle(&self, cycle: Cycle);
}

/// One control cycle of one side, as the recording's `cycle` line has it
/// (`recorder::format`).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub(crate) struct Cycle {
    pub(crate) t_s: f64,
    pub(crate) side: String,
    pub(crate) frame: u64,
    pub(crate) captured_s: f64,
    pub(crate) mode: SideMode,
    pub(crate) region: Option<usize>,
    pub(crate) head: HeadState,
    pub(crate) commands: Vec<PtuCommand>,
    pub(crate) measurement: Option<Detection>,
    pub(crate) frames_dropped: u64,
    /// The simulator's truth of this frame: always `None` here; the recorder
    /// fills it in from the simulated camera's own report.
    pub(crate) truth: Option<FrameTruth>,
    /// While tracking: the state each axis' law saw, its input, the speeds
    /// wished, the saccade's steps to go and the mode changes with their reasons.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub(crate) track: Option<Box<TrackStep>>,
}

/// What the PTU link last read of the unit, as a cycle saw it.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub(crate) struct HeadState {
    /// False while the PTU link is down (positions are then the last known).
    pub(crate) available: bool,
    pub(crate) pan_pos: i32,
    pub(crate) tilt_pos: i32,
    pub(crate) read_at_s: f64,
    /// Limit events the unit reported since the start (pan, tilt); left out
    /// of the line while there are none.
    #[serde(skip_serializing_if = "no_limit_events")]
    pub(crate) limit_events: [u64; 2],
}

fn no_limit_events(events: &[u64; 2]) -> bool {
    *events == [0, 0]
}

pub(crate) struct ControlTask {
    pub(crate) side: SideIndex,
    pub(crate) side_name: String,
    pub(crate) clock: Clock,
    pub(crate) controller: SideController,
    pub(crate) measurements: mpsc::Receiver<Measurement>,
    pub(crate) requests: watch::Receiver<Option<ScanRequest>>,
    pub(crate) feedback: watch::Receiver<PtuFeedback>,
    pub(crate) commands: mpsc::Sender<PtuCommand>,
    pub(crate) reports: mpsc::Sender<SideReport>,
    pub(crate) records: std::sync::Arc<dyn CycleSink>,
    /// Ticked once per cycle: the service's watchdog is pinged only while it moves.
    pub(crate) liveness: LivenessTick,
    pub(crate) cancel: CancellationToken,
}

#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct ControlStats {
    pub cycles: u64,
    pub(crate) commands_sent: u64,
    /// Scan saccades to the planner's regions.
    pub saccades: u64,
    /// Tracking saccades after the target (6.3).
    pub(crate) tracking_saccades: u64,
    /// Cycles spent tracking (pursuit, saccade, reacquire).
    pub(crate) cycles_target_in_view: u64,
    pub(crate) cycles_pursuit: u64,
    /// Times tracking handed back to scanning.
    pub(crate) targets_lost: u64,
    pub(crate) frames_dropped: u64,
}

impl ControlTask {
    pub(crate) async fn run(mut self) -> ControlStats {
        let mut stats = ControlStats::default();
        loop {
            let measurement = tokio::select! {
                biased;
                _ = self.cancel.cancelled() => break,
                m = self.measurements.recv() => match m {
                    Some(m) => m,
                    None => break,
                },
            };
            if !self.cycle(measurement, &mut stats).await {
                break;
            }
        }
        stats
    }

    /// One cycle; false when a downstream task has gone.
    async fn cycle(&mut self, measurement: Measurement, stats: &mut ControlStats) -> bool {
        let request = *self.requests.borrow();
        let feedback = *self.feedback.borrow();
        let was = self.controller.mode();
        let now_s = seconds(self.clock.now());
        let out = self
            .controller
            .step(now_s, request, &feedback, &measurement);
        let mode = self.controller.mode();
        stats.cycles += 1;
        self.liveness.tick();
        stats.frames_dropped = measurement.frames_dropped;
        if mode == SideMode::ScanSaccade && was != SideMode::ScanSaccade {
            stats.saccades += 1;
        }
        if mode == SideMode::Saccade && was != SideMode::Saccade {
            stats.tracking_saccades += 1;
        }
        stats.cycles_target_in_view += u64::from(mode.is_tracking());
        stats.cycles_pursuit += u64::from(mode == SideMode::Pursuit);
        if mode != was {
            tracing::debug!(side = %self.side_name, from = ?was, to = ?mode, "mode change");
        }
        self.record(
            &measurement,
            &feedback,
            &out.commands,
            mode,
            out.track.as_ref(),
        );
        for command in out.commands {
            if self.commands.send(command).await.is_err() {
                return false;
            }
            stats.commands_sent += 1;
        }
        if let Some(mut kind) = out.report {
            // The planner may weigh what vision saw there.
            if let SideReportKind::Inspected { score, .. } = &mut kind {
                *score = measurement.best_score;
            }
            match kind {
                SideReportKind::TargetInView => {
                    tracing::info!(side = %self.side_name, "target in view")
                }
                SideReportKind::TargetLost { region } => {
                    stats.targets_lost += 1;
                    tracing::info!(side = %self.side_name, region, "target lost")
                }
                SideReportKind::Inspected { .. } => {}
            }
            let report = SideReport {
                side: self.side,
                at: self.clock.now(),
                kind,
            };
            if self.reports.send(report).await.is_err() {
                return false;
            }
        }
        true
    }

    fn record(
        &self,
        m: &Measurement,
        feedback: &PtuFeedback,
        commands: &[PtuCommand],
        mode: SideMode,
        track: Option<&TrackStep>,
    ) {
        if !self.records.wants_cycles() {
            return;
        }
        self.records.cycle(Cycle {
            t_s: seconds(self.clock.now()),
            side: self.side_name.clone(),
            frame: m.frame_index,
            captured_s: seconds(m.captured),
            mode,
            region: self.controller.region(),
            head: HeadState {
                available: feedback.available,
                pan_pos: feedback.pan_pos,
                tilt_pos: feedback.tilt_pos,
                read_at_s: feedback.read_at_s,
                limit_events: feedback.limit_events,
            },
            commands: commands.to_vec(),
            measurement: m.detection,
            frames_dropped: m.frames_dropped,
            truth: None,
            track: track.cloned().map(Box::new),
        });
    }
}

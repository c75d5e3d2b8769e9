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
pub trait CycleSink: Send + Sync {
    /// Whether cycles are wanted at all: the task skips building them otherwise.
    fn wants_cycles(&self) -> bool;
    /// Takes one cycle; must be cheap and never block (it runs in the loop).
    fn cycle(&self, cycle: Cycle);
}

/// One control cycle of one side, as the recording's `cycle` line has it
/// (`recorder::format`).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Cycle {
    pub t_s: f64,
    pub side: String,
    pub frame: u64,
    pub captured_s: f64,
    pub mode: SideMode,
    pub region: Option<usize>,
    pub head: HeadState,
    pub commands: Vec<PtuCommand>,
    pub measurement: Option<Detection>,
    pub frames_dropped: u64,
    /// The simulator's truth of this frame: always `None` here; the recorder
    /// fills it in from the simulated camera's own report.
    pub truth: Option<FrameTruth>,
    /// While tracking: the state each axis' law saw, its input, the speeds
    /// wished, the saccade's steps to go and the mode changes with their reasons.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub track: Option<Box<TrackStep>>,
}

/// What the PTU link last read of the unit, as a cycle saw it.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct HeadState {
    /// False while the PTU link is down (positions are then the last known).
    pub available: bool,
    pub pan_pos: i32,
    pub tilt_pos: i32,
    pub read_at_s: f64,
    /// Limit events the unit reported since the start (pan, tilt); left out
    /// of the line while there are none.
    #[serde(skip_serializing_if = "no_limit_events")]
    pub limit_events: [u64; 2],
}

fn no_limit_events(events: &[u64; 2]) -> bool {
    *events == [0, 0]
}

pub struct ControlTask {
    pub side: SideIndex,
    pub side_name: String,
    pub clock: Clock,
    pub controller: SideController,
    pub measurements: mpsc::Receiver<Measurement>,
    pub requests: watch::Receiver<Option<ScanRequest>>,
    pub feedback: watch::Receiver<PtuFeedback>,
    pub commands: mpsc::Sender<PtuCommand>,
    pub reports: mpsc::Sender<SideReport>,
    pub records: std::sync::Arc<dyn CycleSink>,
    /// Ticked once per cycle: the service's watchdog is pinged only while it moves.
    pub liveness: LivenessTick,
    pub cancel: CancellationToken,
}

#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct ControlStats {
    pub cycles: u64,
    pub commands_sent: u64,
    /// Scan saccades to the planner's regions.
    pub saccades: u64,
    /// Tracking saccades after the target (6.3).
    pub tracking_saccades: u64,
    /// Cycles spent tracking (pursuit, saccade, reacquire).
    pub cycles_target_in_view: u64,
    pub cycles_pursuit: u64,
    /// Times tracking handed back to scanning.
    pub targets_lost: u64,
    pub frames_dropped: u64,
}

impl ControlTask {
    pub async fn run(mut self) -> ControlStats {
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

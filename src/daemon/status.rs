//! What the running head is doing, for `chameleon status`: the
//! [`StatusSnapshot`] (published on a `tokio::sync::watch`, newest only) and
//! the [`Event`] stream (a `tokio::sync::broadcast`: a slow reader misses
//! events and is told how many, the head never waits for it).
//!
//! The [`StatusBoard`] is fed by the tasks: it is a [`RecordTap`] on the
//! records the control and planner tasks make anyway (mode, region,
//! measurement, plans), and the publisher (`daemon::operations`) adds what the
//! frame and PTU feedback channels say. Building a snapshot and deriving the
//! events are pure ([`SideWatch`], [`RateMeter`], [`status_line`]).

use std::sync::Mutex;

use serde::{Deserialize, Serialize};
use tokio::sync::broadcast;

use crate::messages::PtuFeedback;
use crate::recorder::format::Record;
use crate::recorder::task::RecordTap;

/// Version of the snapshot and event JSON; fields are only added within it.
pub(crate) const STATUS_VERSION: u32 = 1;

/// Cycles without a measurement after which a found target counts as lost
/// (the scan controller's own `LOST_AFTER_FRAMES`).
pub(crate) const LOST_AFTER_CYCLES: u32 = crate::control::scan::LOST_AFTER_FRAMES;

/// The whole head at one time.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub(crate) struct StatusSnapshot {
    pub(crate) version: u32,
    /// Run time of the snapshot, seconds.
    pub(crate) t_s: f64,
    /// "starting" (until READY), "running", "stopping".
    pub(crate) state: String,
    /// Where the running configuration came from, and how many reloads it has had.
    pub(crate) config: String,
    pub(crate) config_reloads: u64,
    pub(crate) sides: Vec<SideStatus>,
    pub(crate) planner: PlannerStatus,
    /// The latest range of a target two sides held (`range::task`); `None`
    /// until there is one. Its `t_s` says how old it is.
    #[serde(default)]
    pub(crate) range: Option<RangeStatus>,
}

/// A target's range from two sides' lines of sight (the recording's `range` line).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub(crate) struct RangeStatus {
    /// When it was made, and the exposure of its frames, run seconds.
    pub(crate) t_s: f64,
    pub(crate) captured_s: f64,
    pub(crate) sides: [String; 2],
    /// From the midpoint of the two units, metres; one standard deviation,
    /// and two (the 95 % bound).
    pub(crate) range_m: f64,
    pub(crate) range_std_m: f64,
    pub(crate) range_uncertainty_m: f64,
    /// The target, head frame, metres.
    pub(crate) point_m: [f64; 3],
    pub(crate) vergence_deg: f64,
}

impl From<&crate::recorder::format::RangeRecord> for RangeStatus {
    fn from(r: &crate::recorder::format::RangeRecord) -> RangeStatus {
        RangeStatus {
            t_s: r.t_s,
            captured_s: r.captured_s,
            sides: r.sides.clone(),
            range_m: r.range_m,
            range_std_m: r.range_std_m,
            range_uncertainty_m: r.range_uncertainty_m,
            point_m: r.point_m,
            vergence_deg: r.vergence_deg,
        }
    }
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub(crate) struct SideStatus {
    pub(crate) name: String,
    /// The controller's mode as it records it: `idle`, `scan_saccade`,
    /// `inspect` while scanning, `pursuit`, `saccade`, `reacquire` while
    /// tracking. `None` before the first control cycle.
    pub(crate) mode: Option<String>,
    /// The region the side is on or going to.
    pub(crate) region: Option<usize>,
    /// The target's estimated state while the side tracks it (the tracking
    /// controller's estimate); `None` while scanning.
    pub(crate) target_estimate: Option<TargetEstimate>,
    /// Whether the last frame's measurement saw the target, and where.
    pub(crate) target_seen: bool,
    pub(crate) target_px: Option<[f64; 2]>,
    pub(crate) head: HeadPosition,
    /// Frames delivered per second, over the last couple of seconds.
    pub(crate) frame_rate_hz: f64,
    pub(crate) frames: u64,
    /// Commands the unit accepted per second, over the same window, and
    /// what the link may spend in the protocol in force.
    pub(crate) command_rate_per_s: f64,
    pub(crate) command_budget_per_s: f64,
    pub(crate) control_cycles: u64,
    pub(crate) ptu: PtuHealth,
}

/// The target's state in head-frame angles (tracking controller): the
/// azimuth includes the unit's mount yaw, the elevation is the tilt's.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub(crate) struct TargetEstimate {
    pub(crate) azimuth_deg: f64,
    pub(crate) elevation_deg: f64,
    pub(crate) azimuth_speed_deg_s: f64,
    pub(crate) elevation_speed_deg_s: f64,
}

#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub(crate) struct HeadPosition {
    /// False while the PTU link is down (the positions are the last known).
    pub(crate) available: bool,
    pub(crate) pan_pos: i32,
    pub(crate) tilt_pos: i32,
    pub(crate) pan_deg: f64,
    pub(crate) tilt_deg: f64,
    pub(crate) read_at_s: f64,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub(crate) struct PtuHealth {
    /// "model" (simulated unit), "emulator" or the serial device.
    pub(crate) link: String,
    pub(crate) available: bool,
    pub(crate) commands_applied: u64,
    /// Commands the unit refused (an error reply or outside the soft limits).
    pub(crate) commands_refused: u64,
    /// Times the link was lost since the start.
    pub(crate) link_losses: u64,
    /// The protocol in force ("binary", "ascii"; "unknown" until the unit
    /// is initialised) and the commands per second the link measured while
    /// busy (wire time included).
    #[serde(default)]
    pub(crate) protocol: String,
    #[serde(default)]
    pub(crate) measured_commands_per_s: f64,
    /// Limit events the unit reported since the start (pan, tilt).
    #[serde(default)]
    pub(crate) limit_events: [u64; 2],
    /// The unit's `O` reply (supply voltage, temperature), when the driver
    /// has read it; `None` on the model and until then.
    pub(crate) supply_v: Option<f64>,
    pub(crate) temperature_f: Option<f64>,
}

#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub(crate) struct PlannerStatus {
    /// The last request to each side: (side, step, region).
    pub(crate) last_requests: Vec<PlanRequest>,
    /// Summary of the planner's belief over the regions; `None` until the
    /// planner publishes it, and always with `planner.kind = "sweep"` (no belief).
    pub(crate) belief: Option<BeliefSummary>,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub(crate) struct PlanRequest {
    pub(crate) side: String,
    pub(crate) step: u64,
    pub(crate) region: usize,
    /// The horizon the planner's search reached for this request (the
    /// configured N unless the step's deadline cut it short); `None` for the
    /// sweep.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub(crate) horizon: Option<usize>,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub(crate) struct BeliefSummary {
    /// Probability that the target is absent (region 0).
    pub(crate) absent: f64,
    /// The region (1..=M) most likely to hold the target, and its probability.
    pub(crate) most_likely_region: usize,
    pub(crate) most_likely_probability: f64,
    /// Shannon entropy of the belief over 0..=M, bits: 0 when the planner is
    /// sure, log2(M + 1) when it knows nothing.
    pub(crate) entropy_bits: f64,
    /// Probability that the target is in a region some camera is assigned
    /// to now (the regions of the planner's last requests, each counted once).
    pub(crate) in_view: f64,
}

/// The summary of a belief over regions 0..=M (pure); `None` for a belief
/// with no region besides 0.
pub(crate) fn summarise_belief(
    belief: &[f64],
    assigned: &[Option<usize>],
) -> Option<BeliefSummary> {
    let absent = *belief.first()?;
    let (most_likely_region, most_likely_probability) = belief
        .iter()
        .enumerate()
        .skip(1)
        // The first of equals: a stable answer for a uniform belief.
        .fold(None, |best: Option<(usize, f64)>, (r, &p)| match best {
            Some((_, q)) if q >= p => best,
            _ => Some((r, p)),
        })?;
    let entropy_bits = -belief
        .iter()
        .filter(|&&p| p > 0.0)
        .map(|&p| p * p.log2())
        .sum::<f64>();
    let mut regions: Vec<usize> = assigned.iter().flatten().copied().collect();
    regions.sort_unstable();
    regions.dedup();
    let in_view = regions.iter().filter_map(|&r| belief.get(r)).sum();
    Some(BeliefSummary {
        absent,
        most_likely_region,
        most_likely_probability,
        entropy_bits: entropy_bits.max(0.0),
        in_view,
    })
}

/// Something that happened.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub(crate) struct Event {
    pub(crate) t_s: f64,
    /// The side it happened to, if any.
    pub(crate) side: Option<String>,
    #[serde(flatten)]
    pub(crate) kind: EventKind,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "event", rename_all = "snake_case")]
pub(crate) enum EventKind {
    /// The controller entered a saccade mode (any mode whose name says so).
    SaccadeStart {
        mode: String,
        region: Option<usize>,
    },
    SaccadeEnd {
        mode: String,
        region: Option<usize>,
    },
    /// Vision measures the target after not doing so.
    TargetFound {
        x_px: f64,
        y_px: f64,
    },
    /// No measurement for `LOST_AFTER_CYCLES` cycles.
    TargetLost,
    PtuConnected,
    PtuLinkLost,
    /// The unit reported limit events (count since the previous event).
    PtuLimitHit {
        axis: String,
        count: u64,
    },
    /// The unit refused commands (count since the previous event).
    PtuCommandRefused {
        count: u64,
    },
    /// READY was reached: every unit initialised, every camera streams.
    Ready,
    ConfigReloaded {
        changed: Vec<String>,
    },
    ConfigReloadRefused {
        errors: Vec<String>,
    },
    Stopping {
        reason: String,
    },
}

/// What one side's records say, and the events they imply (pure).
#[derive(Debug, Clone, Default, PartialEq)]
pub(crate) struct SideWatch {
    pub(crate) mode: Option<String>,
    pub(crate) region: Option<usize>,
    pub(crate) target_px: Option<[f64; 2]>,
    /// While tracking: the target's pan and tilt and their speeds in the
    /// unit's positions (`p + e`, `p' + e'` of the tracker's state, 6.1).
    pub(crate) target_pos: Option<[f64; 4]>,
    target_found: bool,
    cycles_without: u32,
    pub(crate) cycles: u64,
}

impl SideWatch {
    /// One control cycle; returns the events it implies.
    pub(crate) fn cycle(
        &mut self,
        mode: &str,
        region: Option<usize>,
        measured: Option<[f64; 2]>,
    ) -> Vec<EventKind> {
        let mut events = Vec::new();
        let was_saccade = self.mode.as_deref().is_some_and(is_saccade);
        let changed = self.mode.as_deref() != Some(mode);
        if changed && was_saccade {
            events.push(EventKind::SaccadeEnd {
                mode: self.mode.clone().unwrap_or_default(),
                region: self.region,
            });
        }
        if changed && is_saccade(mode) {
            events.push(EventKind::SaccadeStart {
                mode: mode.to_string(),
                region,
            });
        }
        match measured {
            Some([x_px, y_px]) => {
                self.cycles_without = 0;
                if !self.target_found {
                    self.target_found = true;
                    events.push(EventKind::TargetFound { x_px, y_px });
                }
            }
            None => {
                self.cycles_without = self.cycles_without.saturating_add(1);
                if self.target_found && self.cycles_without >= LOST_AFTER_CYCLES {
                    self.target_found = false;
                    events.push(EventKind::TargetLost);
                }
            }
        }
        self.mode = Some(mode.to_string());
        self.region = region;
        self.target_px = measured;
        self.cycles += 1;
        events
    }
}

fn is_saccade(mode: &str) -> bool {
    mode.contains("saccade")
}

/// The events a change of PTU feedback implies (pure).
pub(crate) fn feedback_events(before: &PtuFeedback, after: &PtuFeedback) -> Vec<EventKind> {
    let mut events = Vec::new();
    if !before.available && after.available {
        events.push(EventKind::PtuConnected);
    }
    if before.available && !after.available {
        events.push(EventKind::PtuLinkLost);
    }
    for (axis, i) in [("pan", 0), ("tilt", 1)] {
        if after.limit_events[i] > before.limit_events[i] {
            events.push(EventKind::PtuLimitHit {
                axis: axis.to_string(),
                count: after.limit_events[i] - before.limit_events[i],
            });
        }
    }
    if after.commands_refused > before.commands_refused {
        events.push(EventKind::PtuCommandRefused {
            count: after.commands_refused - before.commands_refused,
        });
    }
    events
}

/// Supply voltage and temperature (degrees Fahrenheit) from the unit's `O`
/// reply, e.g. `Input 12 VDC @ 77 degF` (pure); `None` if it says otherwise.
pub(crate) fn parse_health(reply: &str) -> Option<(f64, f64)> {
    let words: Vec<&str> = reply.split_whitespace().collect();
    let before = |unit: &str| {
        words
            .iter()
            .position(|w| w.eq_ignore_ascii_case(unit))
            .and_then(|i| i.checked_sub(1))
            .and_then(|i| words.get(i))
            .and_then(|w| w.parse::<f64>().ok())
            .filter(|v| v.is_finite())
    };
    Some((before("VDC")?, before("degF")?))
}

/// A rate over a sliding window of (time, count) samples (pure).
#[derive(Debug, Clone)]
pub(crate) struct RateMeter {
    window_s: f64,
    samples: std::collections::VecDeque<(f64, u64)>,
}

impl RateMeter {
    pub(crate) fn new(window_s: f64) -> RateMeter {
        RateMeter {
            window_s,
            samples: std::collections::VecDeque::new(),
        }
    }

    /// Adds a sample of a monotonic count; returns the rate per second over
    /// the window (0 until two samples span some time).
    pub(crate) fn sample(&mut self, t_s: f64, count: u64) -> f64 {
        self.samples.push_back((t_s, count));
        while self
            .samples
            .get(1)
            .is_some_and(|&(t, _)| t_s - t >= self.window_s)
        {
            self.samples.pop_front();
        }
        match (self.samples.front(), self.samples.back()) {
            (Some(&(t0, c0)), Some(&(t1, c1))) if t1 > t0 => {
                c1.saturating_sub(c0) as f64 / (t1 - t0)
            }
            _ => 0.0,
        }
    }
}

/// One line for systemd's STATUS= (what `systemctl status` shows).
pub(crate) fn status_line(snapshot: &StatusSnapshot) -> String {
    let sides: Vec<String> = snapshot
        .sides
        .iter()
        .map(|s| {
            let mode = s.mode.as_deref().unwrap_or("no cycle yet");
            let region = s.region.map_or(String::new(), |r| format!(" region {r}"));
            let ptu = if s.ptu.available { "" } else { ", PTU down" };
            format!("{} {mode}{region}, {:.0} fps{ptu}", s.name, s.frame_rate_hz)
        })
        .collect();
    format!("{}: {}", snapshot.state, sides.join("; "))
}

/// Room for the events a reader may fall behind by.
pub(crate) const EVENT_QUEUE: usize = 256;

/// Fed by the tasks through the record tap.
pub(crate) struct StatusBoard {
    side_names: Vec<String>,
    state: Mutex<BoardState>,
    events: broadcast::Sender<Event>,
}

#[derive(Debug, Default)]
struct BoardState {
    sides: Vec<SideWatch>,
    last_requests: Vec<Option<PlanRequest>>,
    range: Option<RangeStatus>,
}

impl StatusBoard {
    pub(crate) fn new(side_names: Vec<String>) -> StatusBoard {
        let (events, _) = broadcast::channel(EVENT_QUEUE);
        StatusBoard {
            state: Mutex::new(BoardState {
                sides: vec![SideWatch::default(); side_names.len()],
                last_requests: vec![None; side_names.len()],
                range: None,
            }),
            side_names,
            events,
        }
    }

    pub(crate) fn subscribe(&self) -> broadcast::Receiver<Event> {
        self.events.subscribe()
    }

    /// Publishes an event (nobody listening is fine).
    pub(crate) fn emit(&self, t_s: f64, side: Option<&str>, kind: EventKind) {
        let event = Event {
            t_s,
            side: side.map(str::to_string),
            kind,
        };
        tracing::debug!(?event, "event");
        let _ = self.events.send(event);
    }

    /// The side watches and the planner's last requests, as of now.
    pub(crate) fn sides(&self) -> (Vec<SideWatch>, Vec<PlanRequest>) {
        match self.state.lock() {
            Ok(state) => (
                state.sides.clone(),
                state.last_requests.iter().flatten().cloned().collect(),
            ),
            Err(_) => (Vec::new(), Vec::new()),
        }
    }

    /// The latest range, if any.
    pub(crate) fn range(&self) -> Option<RangeStatus> {
        self.state.lock().ok().and_then(|state| state.range.clone())
    }

    fn index(&self, side: &str) -> Option<usize> {
        self.side_names.iter().position(|n| n == side)
    }
}

impl RecordTap for StatusBoard {
    fn observe(&self, record: &Record) {
        match record {
            Record::Cycle(cycle) => {
                let Some(index) = self.index(&cycle.side) else {
                    return;
                };
                // The mode as the recording writes it: whatever enum the
                // controller records, as long as it serialises to a word.
                let mode = match serde_json::to_value(cycle.mode) {
                    Ok(serde_json::Value::String(mode)) => mode,
                    Ok(other) => other.to_string(),
                    Err(_) => "unknown".to_string(),
                };
                let measured = cycle.measurement.map(|m| [m.x_px, m.y_px]);
                let target_pos = cycle.track.as_ref().map(|t| {
                    let [pan, tilt] = t.state;
                    [
                        pan.target_pos(),
                        tilt.target_pos(),
                        pan.target_speed_pos_s(),
                        tilt.target_speed_pos_s(),
                    ]
                });
                let events = match self.state.lock() {
                    Ok(mut state) => match state.sides.get_mut(index) {
                        Some(watch) => {
                            watch.target_pos = target_pos;
                            watch.cycle(&mode, cycle.region, measured)
                        }
                        None => Vec::new(),
                    },
                    Err(_) => Vec::new(),
                };
                for kind in events {
                    self.emit(cycle.t_s, Some(&cycle.side), kind);
                }
            }
            Record::Plan(plan) => {
                if let (Some(index), Ok(mut state)) = (self.index(&plan.side), self.state.lock()) {
                    if let Some(slot) = state.last_requests.get_mut(index) {
                        *slot = Some(PlanRequest {
                            side: plan.side.clone(),
                            step: plan.step,
                            region: plan.region,
                            horizon: plan.horizon,
                        });
                    }
                }
            }
            Record::Range(range) => {
                if let Ok(mut state) = self.state.lock() {
                    state.range = Some(RangeStatus::from(range));
                }
            }
            Record::Header(_) | Record::End(_) | Record::Truth(_) => {}
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_belief_is_summarised_by_hand_computed_figures() {
        // 0: absent 0.5; regions 1..=3: 0.25, 0.125, 0.125; cameras on 2 and
        // 3 (twice: counted once). Entropy by hand: 0.5*1 + 0.25*2 + 2*0.125*3.
        let belief = [0.5, 0.25, 0.125, 0.125];
        let s = summarise_belief(&belief, &[Some(2), Some(3), Some(3), None])
            .expect("a belief with regions");
        assert_eq!((s.most_likely_region, s.most_likely_probability), (1, 0.25));
        assert_eq!(s.absent, 0.5);
        assert!((s.entropy_bits - 1.75).abs() < 1e-12, "{}", s.entropy_bits);
        assert!((s.in_view - 0.25).abs() < 1e-12, "{}", s.in_view);
        // Certainty has no entropy; a uniform belief has log2(M + 1), and
        // its most likely region is the first.
        let sure = summarise_belief(&[0.0, 0.0, 1.0], &[]).expect("summary");
        assert_eq!((sure.most_likely_region, sure.entropy_bits), (2, 0.0));
        assert_eq!(sure.in_view, 0.0);
        let uniform = summarise_belief(&[0.25; 4], &[Some(1)]).expect("summary");
        assert_eq!(uniform.most_likely_region, 1);
        assert!((uniform.entropy_bits - 2.0).abs() < 1e-12);
        assert_eq!(summarise_belief(&[1.0], &[]), None);
        assert_eq!(summarise_belief(&[], &[]), None);
    }

    #[test]
    fn saccades_start_and_end_with_the_mode() {
        let mut watch = SideWatch::default();
        assert!(watch.cycle("idle", None, None).is_empty());
        assert_eq!(
            watch.cycle("scan_saccade", Some(3), None),
            vec![EventKind::SaccadeStart {
                mode: "scan_saccade".into(),
                region: Some(3)
            }]
        );
        assert!(watch.cycle("scan_saccade", Some(3), None).is_empty());
        assert_eq!(
            watch.cycle("inspect", Some(3), None),
            vec![EventKind::SaccadeEnd {
                mode: "scan_saccade".into(),
                region: Some(3)
            }]
        );
        // A tracking controller's own saccade mode counts too.
        assert_eq!(watch.cycle("pursuit", Some(3), None), vec![]);
        assert_eq!(watch.cycle("catch_up_saccade", Some(3), None).len(), 1);
    }

    #[test]
    fn a_target_is_lost_only_after_several_cycles_without_it() {
        let mut watch = SideWatch::default();
        let found = watch.cycle("inspect", Some(1), Some([10.0, 20.0]));
        assert_eq!(
            found,
            vec![EventKind::TargetFound {
                x_px: 10.0,
                y_px: 20.0
            }]
        );
        assert!(
            watch
                .cycle("inspect", Some(1), Some([11.0, 20.0]))
                .is_empty()
        );
        for _ in 1..LOST_AFTER_CYCLES {
            assert!(watch.cycle("inspect", Some(1), None).is_empty());
        }
        assert_eq!(
            watch.cycle("inspect", Some(1), None),
            vec![EventKind::TargetLost]
        );
        assert!(watch.cycle("inspect", Some(1), None).is_empty());
    }

    #[test]
    fn feedback_changes_become_ptu_events() {
        let down = PtuFeedback::initial(false);
        let up = PtuFeedback::initial(true);
        assert_eq!(feedback_events(&down, &up), vec![EventKind::PtuConnected]);
        assert_eq!(feedback_events(&up, &down), vec![EventKind::PtuLinkLost]);
        let refused = PtuFeedback {
            commands_refused: 2,
            ..up
        };
        assert_eq!(
            feedback_events(&up, &refused),
            vec![EventKind::PtuCommandRefused { count: 2 }]
        );
        assert!(feedback_events(&up, &up).is_empty());
        let hit = PtuFeedback {
            limit_events: [0, 3],
            ..up
        };
        assert_eq!(
            feedback_events(&up, &hit),
            vec![EventKind::PtuLimitHit {
                axis: "tilt".into(),
                count: 3
            }]
        );
    }

    #[test]
    fn health_reply_gives_voltage_and_temperature() {
        assert_eq!(parse_health("Input 12 VDC @ 77 degF"), Some((12.0, 77.0)));
        assert_eq!(
            parse_health("* Input 11.8 VDC @ 80.5 DEGF"),
            Some((11.8, 80.5))
        );
        assert_eq!(parse_health("! Illegal command"), None);
        assert_eq!(parse_health("VDC degF"), None);
    }

    #[test]
    fn rate_over_the_window() {
        let mut meter = RateMeter::new(2.0);
        assert_eq!(meter.sample(0.0, 0), 0.0);
        assert!((meter.sample(1.0, 30) - 30.0).abs() < 1e-12);
        assert!((meter.sample(2.0, 60) - 30.0).abs() < 1e-12);
        // The first sample has left the window: 1.0 .. 3.0, 15 frames/s.
        assert!((meter.sample(3.0, 60) - 15.0).abs() < 1e-12);
    }

    #[test]
    fn events_serialise_with_their_kind() {
        let event = Event {
            t_s: 1.5,
            side: Some("left".into()),
            kind: EventKind::TargetFound {
                x_px: 1.0,
                y_px: 2.0,
            },
        };
        let json = serde_json::to_string(&event).unwrap();
        assert_eq!(
            json,
            "{\"t_s\":1.5,\"side\":\"left\",\"event\":\"target_found\",\"x_px\":1.0,\"y_px\":2.0}"
        );
        let back: Event = serde_json::from_str(&json).unwrap();
        assert_eq!(back, event);
    }
}

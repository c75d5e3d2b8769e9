//! Tracking one target with one camera: pursuit, saccades and reacquisition
//! (seed thesis 6.4), per axis on the state of (6.1) (pure core).
//!
//! ```text
//!            pursuit table infeasible (6.4)            T_set reached / timed out
//!  Pursuit ─────────────────────────────────▶ Saccade ──────────────────────────▶ Reacquire
//!     ▲     (w̄ = estimated target accel.)  no images, closed loop on prediction      │
//!     │                                                                               │
//!     └────────────── target found near the image centre ─────────────────────────────┤
//!     │                                                                               │
//!     └── frames without the target ──▶ Reacquire ── not found ──▶ hand back to scanning
//! ```
//!
//! Every cycle (one frame) the controller
//! 1. runs its model of each axis ([`HeadAxis`]) to now, with the speeds the
//!    driver says the unit accepted and the positions it read;
//! 2. turns a detection into the target's angle per axis: the measured errors
//!    through the IK of 6.1 (`vision::geometry::global_from_measured`) with
//!    the head's tilt at exposure, plus the head's position at exposure;
//! 3. updates the per-axis target estimator ([`TargetEstimator`]) at the
//!    exposure time, and predicts it to now (the image delay of 7.3);
//! 4. forms `x = [p, p', e, e']` and asks the law for `u`;
//! 5. wishes the speed `p'_{k+1} = p'_k + T u_k` (see `mpc::axis`), `T` the
//!    time the speed will be in force (`Tracker::speed_wish`).
//!
//! The modes change for a reason that is given with the transition (the
//! recording and the log carry it).

use serde::Serialize;

use crate::control::braking::{BrakingPlan, braking_input};
use crate::control::estimator::{EstimatorSettings, TargetEstimator};
use crate::control::head_model::HeadAxis;
use crate::control::law::AxisLaw;
use crate::messages::{Axis, Detection};
use crate::mpc::AxisState;
use crate::ptu::motion::axis::AxisLimits;
use crate::vision::geometry::{MeasuredErrors, global_from_measured};

/// The saccade's `w̄` (and the acceleration its blind prediction runs on) is
/// kept within this fraction of the unit's acceleration, so that a saccade
/// plans with at least half the unit's acceleration to spare and stays short:
/// its duration grows as `1 / (A − |w̄|)`, and a blind saccade that lasts
/// runs off with a target that turns (on the 1.0 Hz sinusoid of 7.3 the
/// estimate at the first saccade said 3240 pos/s^2 where the target had
/// 1810 and was turning: with 0.9 the saccade ran 8 frames the wrong way and
/// left the target 19 deg behind; with 0.5 it reaches `T_set` in 2 frames).
/// A target that really accelerates harder is caught after the saccade by
/// the approach with images (`Reacquire`).
const MAX_SACCADE_ACCEL_FRACTION: f64 = 0.5;

/// Hold-when-small: in pursuit, an axis whose error is inside this box and
/// whose target stands (its estimated speed `p' + e'` within the noise) is
/// stopped and left standing. Inside it the pursuit's answer is the
/// estimate's noise (the target's estimated speed scatters by about 20
/// positions/s from frame to frame, its angle by about 0.7 positions) and the
/// unit's whole positions: on a still target the law otherwise runs a limit
/// cycle of +-2 positions at up to 100 positions/s for as long as the target
/// stands (docs/tracking.md, chatter). The head need not stand already: a
/// rule that asked for that never caught the cycle, whose speed never falls
/// to zero. 1.5 positions is 0.08 deg, a twentieth of the tracking window; a
/// target moving at more than 40 positions/s (2 deg/s) leaves the box.
const HOLD_ERROR_POS: f64 = 1.5;
const HOLD_TARGET_SPEED_POS_S: f64 = 40.0;

/// Whether an axis in pursuit is stopped and left standing (see [`HOLD_ERROR_POS`]).
fn holds_still(x: &AxisState) -> bool {
    x.e_pos.abs() <= HOLD_ERROR_POS && (x.v_pos_s + x.e_rate_pos_s).abs() <= HOLD_TARGET_SPEED_POS_S
}

/// Outside pursuit (a saccade, reacquisition), an axis whose error is
/// beyond this fraction of the tracking window is never sent a speed that
/// takes the head away from the target: it is stopped instead (below the
/// unit's base speed a stop is immediate). The braking curve and the
/// saccade's blind prediction plan with an estimated target acceleration,
/// and beyond the unit's capacity (a sinusoid that turns faster than the
/// head can, a sudden reversal) the head still ran the old way after the
/// target had turned and passed it, swinging further from it than standing
/// still would have left it (10 deg at 1.0 Hz: 17 deg against 10).
/// Measured on every shipped scenario and plant (docs/tracking.md, "Never
/// away from the target"): 0.2 against 0.5 and 1.
const AWAY_STOP_FRACTION_OF_WINDOW: f64 = 0.2;

/// Whether `speed` would take the head away from the target of state `x`
/// (see [`AWAY_STOP_FRACTION_OF_WINDOW`]).
fn moves_away(x: &AxisState, speed_pos_s: f64, window_pos: f64) -> bool {
    x.e_pos.abs() > AWAY_STOP_FRACTION_OF_WINDOW * window_pos && speed_pos_s * x.e_pos < 0.0
}

/// How the reason of a saccade's end begins when the state reached `T_set`
/// (the recording's readers count arrivals by it).
pub(crate) const REACHED_T_SET: &str = "saccade reached T_set";

/// The running mean of the intervals between accepted speeds: its gain, and
/// the longest interval (in frames) that counts as the link's rate.
const COMMAND_INTERVAL_GAIN: f64 = 0.2;
const MAX_COMMAND_INTERVAL_FRAMES: f64 = 3.0;

/// The tracking modes of 6.4.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub(crate) enum TrackMode {
    /// Smooth pursuit with the pursuit table (6.2).
    Pursuit,
    /// A minimum-time saccade (6.3); no image processing.
    Saccade,
    /// Looking for the target at the image centre.
    Reacquire,
}

/// Tuning of the mode logic.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TrackingSettings {
    pub(crate) estimator: EstimatorSettings,
    /// Frames of pursuit without a detection before reacquiring.
    pub(crate) lost_after_frames: u32,
    /// Frames spent reacquiring before handing back to scanning.
    pub(crate) reacquire_frames: u32,
    /// A saccade that has not reached `T_set` by then ends anyway, seconds.
    pub(crate) max_saccade_s: f64,
    /// Detections needed after acquisition or a saccade before pursuit
    /// (the estimator needs a few to know the target's speed).
    pub(crate) settle_frames: u32,
}

impl Default for TrackingSettings {
    fn default() -> Self {
        TrackingSettings {
            estimator: EstimatorSettings::default(),
            lost_after_frames: 3,
            reacquire_frames: 10,
            max_saccade_s: 1.0,
            settle_frames: 3,
        }
    }
}

impl TrackingSettings {
    /// The settings of the `[control]` section.
    pub fn from_config(c: &crate::config::ControlConfig) -> TrackingSettings {
        TrackingSettings {
            estimator: EstimatorSettings {
                jerk_density: c.target_jerk_density_pos2_s5,
                measurement_std_pos: c.measurement_std_pos,
                ..EstimatorSettings::default()
            },
            lost_after_frames: c.lost_after_frames,
            reacquire_frames: c.reacquire_frames,
            max_saccade_s: c.max_saccade_s,
            settle_frames: c.settle_frames,
        }
    }
}

/// A mode change and why.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub(crate) struct Transition {
    pub(crate) at_s: f64,
    pub(crate) from: TrackMode,
    pub(crate) to: TrackMode,
    pub(crate) reason: String,
}

/// Why tracking ended: the target was not found again. The direction is
/// where it is expected now (the planner starts scanning there).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub(crate) struct LostTarget {
    pub(crate) pan_deg: f64,
    pub(crate) tilt_deg: f64,
}

/// What one cycle decided.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub(crate) struct TrackStep {
    pub(crate) mode: TrackMode,
    /// The state each axis' law saw, `[pan, tilt]`.
    pub(crate) state: [AxisState; 2],
    /// The head acceleration each law chose.
    pub(crate) u_pos_s2: [f64; 2],
    /// The speed to command per axis (rounded by the shell).
    pub(crate) speed_pos_s: [f64; 2],
    /// Steps the saccade tables expect to `T_set` (6.3), per axis.
    pub(crate) steps_to_go: [Option<usize>; 2],
    /// Per axis, whether the unit's top speed bound this cycle's input: the
    /// input takes the head to the top speed within a frame (the tables clamp
    /// their output there, `mpc::head`, and their guarantees do not hold).
    pub(crate) at_top_speed: [bool; 2],
    /// Mode changes of this cycle, in order (a saccade can end and the
    /// target be found again in one cycle).
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub(crate) transitions: Vec<Transition>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub(crate) lost: Option<LostTarget>,
}

/// What the link says the unit did on one axis since the last cycle.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub(crate) struct AxisFeedback {
    /// The speed in force and when the unit accepted it.
    pub(crate) applied_speed: Option<(f64, f64)>,
    /// The position last read and when.
    pub(crate) read_position: Option<(f64, f64)>,
}

struct AxisTrack {
    law: Box<dyn AxisLaw + Send + Sync>,
    head: HeadAxis,
    target: TargetEstimator,
    last_applied_at_s: Option<f64>,
    /// How long a speed the unit accepted stays in force, seconds: a running
    /// mean of the intervals between accepted speeds (see `speed_wish`).
    command_interval_s: f64,
    last_read_at_s: Option<f64>,
    /// The saccade's target acceleration w̄ (6.3), fixed at its start.
    saccade_accel_pos_s2: f64,
    /// The speed last sent, until the link reports the unit took it: the
    /// next speed is stepped from it (`speed_wish`).
    unconfirmed_speed_pos_s: Option<f64>,
}

/// The tracking controller of one side.
pub(crate) struct Tracker {
    settings: TrackingSettings,
    deg_per_pos: f64,
    axes: [AxisTrack; 2],
    mode: TrackMode,
    mode_since_s: f64,
    /// The time a saccade that started inside some `K_N` on every axis is
    /// given to arrive: its `N` steps (6.3), even past `max_saccade_s`.
    saccade_promise_s: f64,
    frames_without_target: u32,
    /// Detections since reacquisition began.
    sightings: u32,
    /// Frames exposed before this time are not used (the last saccade's end).
    images_from_s: f64,
}

/// A side's laws and axis figures.
pub(crate) struct TrackerAxes {
    pub(crate) pan: (Box<dyn AxisLaw + Send + Sync>, AxisLimits),
    pub(crate) tilt: (Box<dyn AxisLaw + Send + Sync>, AxisLimits),
}

/// The measured target angle per axis from a detection and the head at
/// exposure, positions.
pub(crate) fn target_angles_pos(
    detection: &Detection,
    head_at_exposure_pos: [f64; 2],
    deg_per_pos: f64,
) -> [f64; 2] {
    let tilt_deg = head_at_exposure_pos[1] * deg_per_pos;
    let global = global_from_measured(
        MeasuredErrors {
            delta_psi_deg: detection.delta_psi_deg,
            delta_theta_deg: detection.delta_theta_deg,
        },
        tilt_deg,
    );
    [
        head_at_exposure_pos[0] + global.delta_pan_deg / deg_per_pos,
        head_at_exposure_pos[1] + global.delta_tilt_deg / deg_per_pos,
    ]
}

impl Tracker {
    /// Starts tracking on a first detection at exposure `captured_s`, the head
    /// standing at `head_pos` (read by the link at `now_s`).
    pub(crate) fn acquire(
        settings: TrackingSettings,
        deg_per_pos: f64,
        axes: TrackerAxes,
        now_s: f64,
        captured_s: f64,
        head_pos: [f64; 2],
        detection: &Detection,
    ) -> Tracker {
        let angles = target_angles_pos(detection, head_pos, deg_per_pos);
        let make =
            |(law, dynamics): (Box<dyn AxisLaw + Send + Sync>, AxisLimits), k: usize| AxisTrack {
                command_interval_s: law.sample_time_s(),
                law,
                head: HeadAxis::new(dynamics, now_s, head_pos[k]),
                target: TargetEstimator::acquire(settings.estimator, captured_s, angles[k], 0.0),
                last_applied_at_s: None,
                last_read_at_s: None,
                saccade_accel_pos_s2: 0.0,
                unconfirmed_speed_pos_s: None,
            };
        Tracker {
            settings,
            deg_per_pos,
            axes: [make(axes.pan, 0), make(axes.tilt, 1)],
            // The first detection starts the estimate; pursuit begins once it
            // has settled (`settle_frames` detections).
            mode: TrackMode::Reacquire,
            mode_since_s: now_s,
            saccade_promise_s: 0.0,
            frames_without_target: 0,
            sightings: 1,
            images_from_s: captured_s,
        }
    }

    /// The shell sent `speed_pos_s` on `axis` (the head model
    /// takes it before the link confirms it, `control::head_model`).
    pub(crate) fn sent(&mut self, axis: Axis, speed_pos_s: f64) {
        self.axes[axis.index()].unconfirmed_speed_pos_s = Some(speed_pos_s);
    }

    pub(crate) fn mode(&self) -> TrackMode {
        self.mode
    }

    /// The target's direction in the unit's pan and tilt, degrees, predicted at `t_s`.
    pub(crate) fn expected_target_deg(&self, t_s: f64) -> (f64, f64) {
        let at = |k: usize| self.axes[k].target.predict_at(t_s).angle_pos * self.deg_per_pos;
        (at(0), at(1))
    }

    /// One cycle at `now_s`; `detection` from a frame exposed at `captured_s`.
    pub(crate) fn step(
        &mut self,
        now_s: f64,
        captured_s: f64,
        detection: Option<&Detection>,
        feedback: [AxisFeedback; 2],
    ) -> TrackStep {
        for (axis, fb) in self.axes.iter_mut().zip(feedback) {
            axis.follow(now_s, fb);
        }
        let mut transitions = Vec::new();
        let mut lost = None;
        // During a saccade no image processing (6.4), and none of a frame
        // exposed before it ended either (it arrives a frame late).
        let seen = detection
            .filter(|_| self.mode != TrackMode::Saccade && captured_s >= self.images_from_s);
        match seen {
            Some(d) => {
                self.frames_without_target = 0;
                if self.mode == TrackMode::Reacquire {
                    // The estimator was not updated through the saccade, so its
                    // covariance has grown with the process noise over that
                    // time: the first image after it weighs accordingly (a real
                    // jump restarts the filter, see `TargetEstimator::update`).
                    self.measure(captured_s, d);
                    self.sightings += 1;
                    // Pursuit once the estimate has settled and its table holds
                    // the state; until then the approach goes on with images
                    // (a new saccade would run blind on the same estimate).
                    if self.sightings >= self.settings.settle_frames && self.pursuit_holds(now_s) {
                        let reason = format!("target seen in {} frames", self.sightings);
                        transitions.push(self.enter(now_s, TrackMode::Pursuit, reason));
                    }
                } else {
                    self.measure(captured_s, d);
                }
            }
            None if self.mode != TrackMode::Saccade => {
                self.frames_without_target += 1;
                if self.mode == TrackMode::Pursuit
                    && self.frames_without_target >= self.settings.lost_after_frames
                {
                    let reason = format!("no target for {} frames", self.frames_without_target);
                    transitions.push(self.enter(now_s, TrackMode::Reacquire, reason));
                } else if self.mode == TrackMode::Reacquire
                    && self.frames_without_target >= self.settings.reacquire_frames
                {
                    let (pan_deg, tilt_deg) = self.expected_target_deg(now_s);
                    lost = Some(LostTarget { pan_deg, tilt_deg });
                }
            }
            None => {}
        }
        let state = [self.state(0, now_s), self.state(1, now_s)];
        if self.mode == TrackMode::Saccade {
            transitions.extend(self.saccade_done(now_s, &state));
        }
        let mut u = [0.0; 2];
        let mut held = [false; 2];
        let mut steps_to_go = [None; 2];
        if self.mode == TrackMode::Reacquire {
            // Looking for the target where it is expected while the estimate
            // settles: pursuit where its table holds the state, else the
            // braking approach. A new saccade waits for a settled estimate.
            for k in 0..2 {
                u[k] = match self.axes[k].law.pursuit(&state[k]) {
                    Some(uk) => uk,
                    // Outside the pursuit's domain: the braking approach.
                    None => {
                        let w = self.axes[k].target.predict_at(now_s).accel_pos_s2;
                        let axis = &self.axes[k];
                        braking_input(&state[k], w, axis.braking_plan(), axis.law.sample_time_s())
                    }
                };
            }
        } else if self.mode == TrackMode::Pursuit {
            match self.pursuit(&state) {
                Ok(inputs) => {
                    u = inputs;
                    for k in 0..2 {
                        if holds_still(&state[k]) {
                            // To a stop within the speed's interval; the law's
                            // plan from here is no input at all.
                            u[k] = self.axes[k].stopping_input(&state[k]);
                            held[k] = true;
                        }
                    }
                }
                Err(axis) => {
                    // w̄ of (6.3): the estimated target acceleration, fixed for
                    // the saccade, within what the unit can out-accelerate.
                    for a in self.axes.iter_mut() {
                        // The saccade runs on the predicted state (6.4): predicted
                        // with the w̄ of its model (6.3), not another, so the
                        // bound goes into the estimate and w̄ is read from it.
                        // One model of the target: the pursuit's w_max
                        // bounds w̄ too (the saccade tables cover it); a law
                        // without one (the PID) keeps half the unit's.
                        let bound = match a.law.disturbance_bound_pos_s2() {
                            b if b > 0.0 => b,
                            _ => MAX_SACCADE_ACCEL_FRACTION * a.head.dynamics().accel_pos_s2,
                        };
                        a.target.limit_accel(bound);
                        a.saccade_accel_pos_s2 = a.target.estimate().accel_pos_s2;
                    }
                    let x = &state[axis];
                    let reason = format!(
                        "pursuit infeasible on {}: e = {:.1} pos, e' = {:.0} pos/s, w = {:.0} pos/s^2",
                        axis_name(axis),
                        x.e_pos,
                        x.e_rate_pos_s,
                        self.axes[axis].saccade_accel_pos_s2
                    );
                    transitions.push(self.enter(now_s, TrackMode::Saccade, reason));
                }
            }
        }
        if self.mode == TrackMode::Saccade {
            for k in 0..2 {
                let w = self.axes[k].saccade_accel_pos_s2;
                let (uk, steps) = self.saccade_input(k, &state[k], w);
                u[k] = uk;
                steps_to_go[k] = steps;
            }
            if now_s == self.mode_since_s {
                self.saccade_promise_s = self.promised_time_s(&steps_to_go);
            }
        }
        let mut speed_pos_s = [0, 1].map(|k| {
            if held[k] {
                0.0
            } else {
                self.speed_wish(k, u[k])
            }
        });
        if self.mode != TrackMode::Pursuit {
            for k in 0..2 {
                let window = self.axes[k].law.window_pos();
                if moves_away(&state[k], speed_pos_s[k], window) {
                    // Stopped instead, and the input says so.
                    speed_pos_s[k] = 0.0;
                    u[k] = self.axes[k].stopping_input(&state[k]);
                }
            }
        }
        for ((axis, uk), held) in self.axes.iter_mut().zip(u).zip(held) {
            axis.law.input_applied(if held { 0.0 } else { uk });
        }
        let at_top_speed = [0, 1].map(|k| {
            let axis = &self.axes[k];
            reaches_top_speed(
                &state[k],
                u[k],
                axis.law.sample_time_s(),
                axis.head.dynamics().max_speed_pos_s,
            )
        });
        TrackStep {
            mode: self.mode,
            state,
            u_pos_s2: u,
            speed_pos_s,
            steps_to_go,
            at_top_speed,
            transitions,
            lost,
        }
    }

    fn enter(&mut self, now_s: f64, to: TrackMode, reason: String) -> Transition {
        let from = self.mode;
        self.mode = to;
        for k in 0..2 {
            match to {
                TrackMode::Pursuit => self.axes[k].law.pursuit_started(),
                TrackMode::Saccade => {
                    let x = self.state(k, now_s);
                    self.axes[k].law.saccade_started(&x);
                }
                TrackMode::Reacquire => {}
            }
        }
        self.mode_since_s = now_s;
        if to == TrackMode::Reacquire {
            self.frames_without_target = 0;
            self.sightings = 0;
            if from == TrackMode::Saccade {
                self.images_from_s = now_s;
            }
        }
        Transition {
            at_s: now_s,
            from,
            to,
            reason,
        }
    }

    fn measure(&mut self, captured_s: f64, detection: &Detection) {
        let head = [
            self.axes[0].head_at(captured_s),
            self.axes[1].head_at(captured_s),
        ];
        let angles = target_angles_pos(detection, head, self.deg_per_pos);
        for (axis, angle) in self.axes.iter_mut().zip(angles) {
            if !axis.target.update(captured_s, angle) {
                tracing::debug!(angle, "target estimate restarted on a jump");
            }
        }
    }

    /// `x = [p, p', e, e']` of (6.1) at `now_s`.
    fn state(&self, k: usize, now_s: f64) -> AxisState {
        let axis = &self.axes[k];
        let target = axis.target.predict_at(now_s);
        // The speed the next one steps from (`speed_wish`). A law that saw
        // the model's older speed would ask again for the step already sent,
        // and the two together double the acceleration (a limit cycle once
        // the link confirms late).
        let v = axis.stepped_from_pos_s();
        let p = axis.head.position_pos();
        AxisState {
            p_pos: p,
            v_pos_s: v,
            e_pos: target.angle_pos - p,
            e_rate_pos_s: target.speed_pos_s - v,
        }
    }

    /// Whether the pursuit table of every axis holds the state at `now_s`.
    fn pursuit_holds(&mut self, now_s: f64) -> bool {
        let state = [self.state(0, now_s), self.state(1, now_s)];
        self.pursuit(&state).is_ok()
    }

    /// Both axes' pursuit inputs, or the first axis whose table is infeasible.
    fn pursuit(&mut self, state: &[AxisState; 2]) -> Result<[f64; 2], usize> {
        let mut u = [0.0; 2];
        for k in 0..2 {
            u[k] = self.axes[k].law.pursuit(&state[k]).ok_or(k)?;
        }
        Ok(u)
    }

    /// The saccade input (6.3) on axis `k`: the law's, or outside its domain
    /// the braking approach of [`braking_input`].
    fn saccade_input(&mut self, k: usize, x: &AxisState, w: f64) -> (f64, Option<usize>) {
        let plan = self.axes[k].braking_plan();
        let law = &mut self.axes[k].law;
        if law.in_terminal_set(x, w) {
            // This axis is done; it holds the target with pursuit if it can.
            return (law.pursuit(x).unwrap_or(w), Some(0));
        }
        match law.saccade(x, w) {
            Some(step) => (step.u_pos_s2, step.steps_to_go),
            None => (braking_input(x, w, plan, law.sample_time_s()), None),
        }
    }

    /// A saccade whose every axis starts in some `K_N` (or `T_set`) is given
    /// its largest `N` steps to arrive ("long enough to arrive", 6.3: `f_N`
    /// reaches `T_set` in `N` steps); one from outside every `K_N` none
    /// beyond `max_saccade_s`.
    fn promised_time_s(&self, steps_to_go: &[Option<usize>; 2]) -> f64 {
        match steps_to_go {
            [Some(a), Some(b)] => {
                let n = (*a).max(*b) as f64;
                // Half a frame of margin: the cycle that finds the state in
                // `T_set` comes N frames after the first, give or take the
                // frame clock's rounding.
                (n + 0.5) * self.axes[0].law.sample_time_s()
            }
            _ => 0.0,
        }
    }

    fn saccade_done(&mut self, now_s: f64, state: &[AxisState; 2]) -> Option<Transition> {
        let in_set = (0..2).all(|k| {
            let w = self.axes[k].saccade_accel_pos_s2;
            self.axes[k].law.in_terminal_set(&state[k], w)
        });
        let elapsed = now_s - self.mode_since_s;
        if in_set {
            let reason = format!("{REACHED_T_SET} in {:.0} ms", elapsed * 1e3);
            Some(self.enter(now_s, TrackMode::Reacquire, reason))
        } else if elapsed >= self.settings.max_saccade_s.max(self.saccade_promise_s) {
            let reason = format!("saccade not in T_set after {:.0} ms", elapsed * 1e3);
            Some(self.enter(now_s, TrackMode::Reacquire, reason))
        } else {
            None
        }
    }

    /// `p'_{k+1} = p'_k + T u_k`, bounded by the unit's speed and by what
    /// can still stop before a limit.
    ///
    /// `T` is the time the speed will be in force: a frame when the link
    /// takes a command every frame, longer when it cannot (the binary link
    /// through the emulator accepts about 22 speeds a second, 9600 baud and
    /// the unit's own interval): a speed stepped by a frame's `T u` and then
    /// held for 1.4 frames realises only 0.7 of the acceleration the law
    /// asked for, which at 0.9 Hz is less than the target's.
    fn speed_wish(&self, k: usize, u: f64) -> f64 {
        let axis = &self.axes[k];
        let d = axis.head.dynamics();
        // An input beyond the unit's acceleration is a step of the speed below the base
        // speed (`input_range_pos_s2`): the law's step, over its frame, not a ramp that
        // lasts as long as the speed interval.
        let t = if u.abs() > d.accel_pos_s2 {
            axis.law.sample_time_s()
        } else {
            axis.command_interval_s
        };
        let wish = (axis.stepped_from_pos_s() + t * u).clamp(-d.max_speed_pos_s, d.max_speed_pos_s);
        let p = axis.head.position_pos();
        let room_up = (f64::from(d.max_pos) - p).max(0.0);
        let room_down = (p - f64::from(d.min_pos)).max(0.0);
        let stoppable = |room: f64| (2.0 * d.accel_pos_s2 * room).sqrt().max(0.0);
        wish.clamp(-stoppable(room_down), stoppable(room_up))
    }
}

/// Whether input `u` takes the head from the state's speed to the top speed
/// `max_speed` or beyond within one frame `t`. A table's output clamped to the
/// speed bound (`mpc::head`) lands on it exactly; the relative tolerance only
/// absorbs the clamp's rounding.
pub(crate) fn reaches_top_speed(x: &AxisState, u: f64, t: f64, max_speed: f64) -> bool {
    (x.v_pos_s + t * u).abs() >= max_speed * (1.0 - 1e-9)
}

impl AxisTrack {
    /// The speed the next one is stepped from: the last one sent until the
    /// link says the unit took it, else the model's. From the model's, the
    /// wish repeated the last one until then and the shell's deadband held it
    /// back, so the unit kept a speed for a frame more in the middle of a
    /// saccade.
    fn stepped_from_pos_s(&self) -> f64 {
        self.unconfirmed_speed_pos_s
            .unwrap_or(self.head.speed_pos_s())
    }

    /// The input that takes the axis from the state `x` (whose speed is
    /// [`Self::stepped_from_pos_s`]) to a stop within the speed's interval.
    fn stopping_input(&self, x: &AxisState) -> f64 {
        -x.v_pos_s / self.command_interval_s
    }

    /// One more interval between accepted speeds. Intervals beyond
    /// `MAX_COMMAND_INTERVAL_FRAMES` frames are not the link's rate but a
    /// wish that did not change (the shell's deadband) or a mode change.
    fn learn_command_interval(&mut self, interval_s: f64) {
        let t = self.law.sample_time_s();
        if interval_s > 0.0 && interval_s <= MAX_COMMAND_INTERVAL_FRAMES * t {
            self.command_interval_s +=
                COMMAND_INTERVAL_GAIN * (interval_s - self.command_interval_s);
            self.command_interval_s = self
                .command_interval_s
                .clamp(t, MAX_COMMAND_INTERVAL_FRAMES * t);
        }
    }

    fn braking_plan(&self) -> BrakingPlan {
        BrakingPlan {
            accel_pos_s2: self.head.dynamics().accel_pos_s2,
            disturbance_bound_pos_s2: self.law.disturbance_bound_pos_s2(),
        }
    }

    fn follow(&mut self, now_s: f64, fb: AxisFeedback) {
        if let Some((speed, at_s)) = fb.applied_speed {
            if self.last_applied_at_s != Some(at_s) {
                if let Some(before) = self.last_applied_at_s {
                    self.learn_command_interval(at_s - before);
                }
                self.last_applied_at_s = Some(at_s);
                self.head.commanded(at_s.max(self.head.time_s()), speed);
                if self
                    .unconfirmed_speed_pos_s
                    .is_some_and(|sent| (sent - speed).abs() < 0.5)
                {
                    self.unconfirmed_speed_pos_s = None;
                }
            }
        }
        self.head.advance_to(now_s);
        if let Some((position, at_s)) = fb.read_position {
            if self.last_read_at_s != Some(at_s) {
                self.last_read_at_s = Some(at_s);
                self.head.corrected(at_s, position);
            }
        }
    }

    fn head_at(&self, t_s: f64) -> f64 {
        self.head
            .at(t_s)
            .map_or(self.head.position_pos(), |(p, _)| p)
    }
}

fn axis_name(k: usize) -> &'static str {
    match k {
        0 => "pan",
        _ => "tilt",
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::control::law::SaccadeStep;
    use crate::ptu::motion::axis::{AxisLimits, SimAxis};
    use crate::vision::geometry::{GlobalErrors, measured_from_global};

    const T: f64 = 1.0 / 30.0;
    const DEG_PER_POS: f64 = 185.1428 / 3600.0;

    /// A stand-in law for the mode logic: a linear pursuit law on a box domain
    /// and a PD saccade. The real tables are tested against clarabel in
    /// `tests/mpc_*.rs`; here only the switching is under test.
    struct BoxLaw;

    impl AxisLaw for BoxLaw {
        fn sample_time_s(&self) -> f64 {
            T
        }
        fn window_pos(&self) -> f64 {
            30.0
        }
        fn pursuit(&mut self, x: &AxisState) -> Option<f64> {
            (x.e_pos.abs() <= 30.0 && x.e_rate_pos_s.abs() <= 500.0)
                .then(|| (200.0 * x.e_pos + 25.0 * x.e_rate_pos_s).clamp(-4000.0, 4000.0))
        }
        fn saccade(&mut self, x: &AxisState, w: f64) -> Option<SaccadeStep> {
            Some(SaccadeStep {
                u_pos_s2: (w + 120.0 * x.e_pos + 22.0 * x.e_rate_pos_s).clamp(-4000.0, 4000.0),
                steps_to_go: Some(5),
            })
        }
        fn in_terminal_set(&self, x: &AxisState, _w: f64) -> bool {
            x.e_pos.abs() <= 10.0 && x.e_rate_pos_s.abs() <= 150.0
        }
    }

    /// The tables' output clamped to the speed bound is seen at the top
    /// speed; the same state at rest is not.
    #[test]
    fn a_table_output_clamped_to_the_speed_bound_is_at_top_speed() {
        let config = crate::config::Config::embedded_default().unwrap();
        let tables = crate::mpc::head::HeadTables::load(&config).unwrap();
        let t = tables.axis("left", crate::messages::Axis::Pan).unwrap();
        let max_speed = f64::from(config.sides[0].ptu.max_speed_pos_s);
        let (dt, accel) = (
            t.sample_time_s(),
            f64::from(config.sides[0].ptu.accel_pos_s2),
        );
        // Ahead of the target and falling further ahead: the law accelerates.
        let x = |v: f64| AxisState {
            p_pos: 0.0,
            v_pos_s: v,
            e_pos: 10.0,
            e_rate_pos_s: 100.0,
        };
        let free = t.pursuit(&x(0.0), accel).unwrap();
        assert!(free > 0.0, "{free}");
        assert!(!reaches_top_speed(&x(0.0), free, dt, max_speed));
        // Half of that input's frame of speed is left below the bound.
        let near = max_speed - 0.5 * free * dt;
        let cut = t.pursuit(&x(near), accel).unwrap();
        assert!(cut < free, "{cut} not cut from {free}");
        assert!(reaches_top_speed(&x(near), cut, dt, max_speed));
    }

    fn dynamics() -> AxisLimits {
        AxisLimits {
            base_speed_pos_s: 1000.0,
            accel_pos_s2: 4000.0,
            max_speed_pos_s: 2902.0,
            min_pos: -3090,
            max_pos: 3090,
        }
    }

    fn axes() -> TrackerAxes {
        TrackerAxes {
            pan: (Box::new(BoxLaw), dynamics()),
            tilt: (Box::new(BoxLaw), dynamics()),
        }
    }

    fn unit() -> SimAxis {
        let limits = AxisLimits {
            min_pos: -3090,
            max_pos: 3090,
            max_speed_pos_s: 2902.0,
            base_speed_pos_s: 1000.0,
            accel_pos_s2: 4000.0,
        };
        SimAxis::new("pan", limits, 0)
    }

    /// What vision would report for a target at `target_pos` seen by a head at `head_pos`.
    fn detection(target_pos: [f64; 2], head_pos: [f64; 2]) -> Detection {
        let measured = measured_from_global(
            GlobalErrors {
                delta_pan_deg: (target_pos[0] - head_pos[0]) * DEG_PER_POS,
                delta_tilt_deg: (target_pos[1] - head_pos[1]) * DEG_PER_POS,
            },
            head_pos[1] * DEG_PER_POS,
        );
        Detection {
            x_px: 0.0,
            y_px: 0.0,
            area_px: 0,
            delta_psi_deg: measured.delta_psi_deg,
            delta_theta_deg: measured.delta_theta_deg,
            score: Some(0.95),
        }
    }

    /// A tracker that has just seen the target at `target_pan_pos`, the head
    /// at rest at 0, at t = 0.
    fn acquired_at_rest(target_pan_pos: f64) -> Tracker {
        let first = detection([target_pan_pos, 0.0], [0.0, 0.0]);
        Tracker::acquire(
            TrackingSettings::default(),
            DEG_PER_POS,
            axes(),
            0.0,
            0.0,
            [0.0, 0.0],
            &first,
        )
    }

    /// Closed loop: the simulated unit (pan only moves), frames one step late,
    /// the target given per frame; `visible(k)` says whether vision sees it.
    fn run(
        frames: usize,
        target: impl Fn(f64) -> f64,
        visible: impl Fn(usize) -> bool,
    ) -> (Vec<TrackStep>, Vec<f64>) {
        let mut pan = unit();
        let mut tracker = acquired_at_rest(target(0.0));
        let mut steps = Vec::new();
        let mut errors = Vec::new();
        let mut exposed = (0.0, pan.exact_position());
        let mut applied = None;
        for k in 1..=frames {
            pan.advance(33);
            let now = k as f64 * T;
            // The frame exposed one step ago arrives now.
            let (t_exp, head_exp) = exposed;
            let d = detection([target(t_exp), 0.0], [head_exp, 0.0]);
            let seen = visible(k).then_some(&d);
            let feedback = [
                AxisFeedback {
                    applied_speed: applied,
                    read_position: Some((pan.exact_position(), now)),
                },
                AxisFeedback {
                    applied_speed: None,
                    read_position: Some((0.0, now)),
                },
            ];
            let step = tracker.step(now, t_exp, seen, feedback);
            pan.set_velocity(step.speed_pos_s[0]);
            applied = Some((step.speed_pos_s[0], now));
            errors.push(target(now) - pan.exact_position());
            exposed = (now, pan.exact_position());
            steps.push(step);
        }
        (steps, errors)
    }

    #[test]
    fn a_slow_target_is_pursued_without_saccades() {
        let target = |t: f64| 40.0 * (std::f64::consts::TAU * 0.5 * t).sin();
        let (steps, errors) = run(120, target, |_| true);
        // Two more detections settle the estimate, then pursuit throughout.
        assert_eq!(steps[0].mode, TrackMode::Reacquire);
        assert!(steps[1..].iter().all(|s| s.mode == TrackMode::Pursuit));
        let worst = errors[30..].iter().fold(0.0_f64, |m, e| m.max(e.abs()));
        assert!(worst < 5.0, "worst pursuit error {worst} positions");
    }

    #[test]
    fn a_jump_fires_a_saccade_that_ignores_images_and_ends_in_pursuit() {
        // The target jumps by 200 positions at 1 s: far outside the pursuit domain.
        let target = |t: f64| if t < 1.0 { 0.0 } else { 200.0 };
        let (steps, errors) = run(90, target, |_| true);
        let transitions: Vec<_> = steps.iter().flat_map(|s| s.transitions.clone()).collect();
        let kinds: Vec<_> = transitions.iter().map(|t| (t.from, t.to)).collect();
        assert_eq!(
            kinds,
            vec![
                (TrackMode::Reacquire, TrackMode::Pursuit),
                (TrackMode::Pursuit, TrackMode::Saccade),
                (TrackMode::Saccade, TrackMode::Reacquire),
                (TrackMode::Reacquire, TrackMode::Pursuit),
            ],
            "{transitions:#?}"
        );
        assert!(transitions[1].reason.contains("pursuit infeasible on pan"));
        assert!(transitions[2].reason.contains("T_set"));
        assert!(transitions[3].reason.contains("seen in 3 frames"));
        assert!(errors.last().is_some_and(|e| e.abs() < 3.0), "{errors:?}");
    }

    #[test]
    fn a_speed_the_link_has_not_confirmed_is_where_the_next_one_steps_from() {
        // A jump far outside the pursuit's domain: a saccade at the unit's
        // full acceleration. The link confirms nothing for three frames; the
        // wishes must still climb by T u a frame (from the model's speed they
        // repeated the first, which the shell's deadband then held back).
        let mut tracker = acquired_at_rest(0.0);
        let (still, far) = (
            detection([0.0, 0.0], [0.0, 0.0]),
            detection([400.0, 0.0], [0.0, 0.0]),
        );
        let mut wishes = Vec::new();
        for k in 1..=8 {
            let now = k as f64 * T;
            let seen = if k < 4 { &still } else { &far };
            let step = tracker.step(now, now - T, Some(seen), Default::default());
            if step.mode == TrackMode::Saccade {
                wishes.push((step.speed_pos_s[0], step.u_pos_s2[0]));
                tracker.sent(Axis::Pan, step.speed_pos_s[0].round());
            }
        }
        assert!(wishes.len() >= 3, "{wishes:?}");
        for pair in wishes.windows(2) {
            let ((before, _), (after, u)) = (pair[0], pair[1]);
            assert!(
                (after - (before.round() + T * u)).abs() < 1e-6,
                "{wishes:?}"
            );
        }
        // Once the link reports the unit took the last one, the model's speed
        // is the base again.
        let (last, _) = wishes[wishes.len() - 1];
        let fb = AxisFeedback {
            applied_speed: Some((last.round(), 8.0 * T)),
            read_position: None,
        };
        tracker.step(9.0 * T, 8.0 * T, None, [fb, AxisFeedback::default()]);
        assert_eq!(tracker.axes[0].unconfirmed_speed_pos_s, None);
    }

    /// The pursuit of a target that moves at 60 positions/s for half a
    /// second and then stands still, through a link that reports each speed the unit took `lag`
    /// frames late (the unit takes it at once): the speeds sent.
    fn speeds_with_late_confirmation(lag: usize) -> Vec<f64> {
        let target = |t: f64| 60.0 * (t - 0.5).clamp(0.0, 0.5);
        let mut pan = unit();
        let mut tracker = acquired_at_rest(0.0);
        let mut taken: Vec<(f64, f64)> = Vec::new();
        let mut exposed = (0.0, pan.exact_position());
        let mut speeds = Vec::new();
        for k in 1..=120 {
            pan.advance(33);
            let now = k as f64 * T;
            let (t_exp, head_exp) = exposed;
            let d = detection([target(t_exp), 0.0], [head_exp, 0.0]);
            let applied = (taken.len() > lag).then(|| taken[taken.len() - 1 - lag]);
            let feedback = [
                AxisFeedback {
                    applied_speed: applied,
                    read_position: Some((pan.exact_position(), now)),
                },
                AxisFeedback::default(),
            ];
            let step = tracker.step(now, t_exp, Some(&d), feedback);
            let speed = step.speed_pos_s[0].round();
            pan.set_velocity(speed);
            tracker.sent(Axis::Pan, speed);
            taken.push((speed, now));
            exposed = (now, pan.exact_position());
            speeds.push(speed);
        }
        speeds
    }

    #[test]
    fn speeds_confirmed_late_do_not_double_the_step_into_a_limit_cycle() {
        // The state the law sees carries the speed it steps from: with the
        // model's older speed it asked again for the step already sent, so a
        // link two frames late doubled the loop's gain into a cycle that
        // never settled (the 10 ms command jitter plant: saccades 6 to 30
        // times the nominal plant's).
        for lag in [0, 1, 2] {
            let speeds = speeds_with_late_confirmation(lag);
            // The last second: the target has stood still for 2.5 s.
            let last = &speeds[90..];
            let worst = last.iter().fold(0.0_f64, |m, v| m.max(v.abs()));
            assert!(worst <= 5.0, "lag {lag}: {last:?}");
        }
    }

    #[test]
    fn outside_pursuit_the_head_is_stopped_rather_than_sent_away_from_the_target() {
        // Reacquiring (just acquired): the target 40 positions ahead in +,
        // the head running at -300 pos/s. The braking approach turns the head
        // round at the unit's acceleration, which leaves it moving away for a
        // few frames more; it is stopped instead.
        let mut tracker = acquired_at_rest(0.0);
        let seen = detection([40.0, 0.0], [0.0, 0.0]);
        let running = AxisFeedback {
            applied_speed: Some((-300.0, 0.5 * T)),
            read_position: None,
        };
        let step = tracker.step(T, 0.0, Some(&seen), [running, AxisFeedback::default()]);
        assert_eq!(step.mode, TrackMode::Reacquire);
        assert!(step.state[0].e_pos > 6.0, "{:?}", step.state[0]);
        assert!(step.state[0].v_pos_s < -200.0, "{:?}", step.state[0]);
        assert_eq!(step.speed_pos_s[0], 0.0, "{step:?}");
        // The input reported is the one that stops it within the interval.
        let realised = step.state[0].v_pos_s + T * step.u_pos_s2[0];
        assert!(realised.abs() < 1e-6, "{step:?}");
    }

    #[test]
    fn a_link_that_takes_every_other_speed_gets_speeds_stepped_for_two_frames() {
        let mut tracker = acquired_at_rest(0.0);
        let mut applied = (0.0, 0.0);
        let mut last = None;
        // Fourteen intervals: the running mean is within 5 % of two frames.
        for k in 1..=30 {
            let now = k as f64 * T;
            let fb = AxisFeedback {
                applied_speed: Some(applied),
                read_position: None,
            };
            let step = tracker.step(now, now - T, None, [fb, AxisFeedback::default()]);
            if k % 2 == 0 {
                // The link accepts the wish of every other frame.
                applied = (step.speed_pos_s[0], now);
            }
            last = Some(step);
        }
        let interval = tracker.axes[0].command_interval_s;
        assert!((interval - 2.0 * T).abs() < 0.1 * T, "{interval}");
        let step = last.unwrap_or_else(|| panic!("no step"));
        let v = tracker.axes[0].head.speed_pos_s();
        let realised = step.speed_pos_s[0] - v;
        assert!(
            (realised - interval * step.u_pos_s2[0]).abs() < 1e-6,
            "{realised}"
        );
    }

    #[test]
    fn a_vanished_target_is_reacquired_for_a_while_then_handed_back() {
        let target = |t: f64| 100.0 * t;
        let (steps, _) = run(40, target, |k| k < 10);
        // Reacquiring after the pursuit that follows the first, settling frames.
        let first_reacquire = steps
            .iter()
            .skip(2)
            .position(|s| s.mode == TrackMode::Reacquire)
            .map(|i| i + 2);
        // Frames 10, 11, 12 are missing: the third makes it reacquire.
        assert_eq!(first_reacquire, Some(11));
        let lost = steps.iter().position(|s| s.lost.is_some());
        assert_eq!(lost, Some(11 + 10));
        // The target is expected where it went on moving: 100 pos/s x 0.73 s.
        let expected = steps[21]
            .lost
            .map(|l| l.pan_deg / DEG_PER_POS)
            .unwrap_or(0.0);
        assert!((expected - 100.0 * 22.0 * T).abs() < 10.0, "{expected}");
    }
}

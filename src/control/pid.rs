//! The baseline the seed improves on: PID pursuit with a saccade fired when
//! the target leaves the tracking window (the classic scheme), as an
//! [`AxisLaw`] so that it runs through the very same estimator, modes and
//! shell as the MPC tables and the two compare on the control law alone.
//!
//! - Pursuit: a velocity command `v = Kff (p' + e') + Kp e + Ki ∫e + Kd e'`:
//!   the estimated target speed `p' + e'` fed forward (the same estimate the
//!   MPC is given), plus PID on the error; realised as the head acceleration
//!   `u = (v - p') / T` bounded by the unit's acceleration (with
//!   `control.pid.base_speed_jumps`, by what the unit realises in one frame:
//!   within its base speed any speed at once, `input_range_pos_s2`). No model of the
//!   unit and no look ahead: that is what the MPC adds. The gains of
//!   `config/default.toml` come from a search on a training set of scenarios
//!   (`scripts/tracking-suite.py search`, docs/tracking.md). Defined while the
//!   target is inside the window; outside it the law says "infeasible", which
//!   fires the saccade.
//! - Saccade: to where the target was when it fired (the goal is latched; the
//!   classic saccade does not predict), at full speed with a braking profile
//!   `v = sign(d) min(v_max, sqrt(2 a |d|))`; done within a third of the window.

use crate::control::law::{AxisLaw, SaccadeStep};
use crate::mpc::AxisState;
use crate::ptu::motion::axis::input_range_pos_s2;

/// Gains and figures of one axis.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct PidSettings {
    /// Proportional gain, 1/s (speed per position of error).
    pub(crate) kp_per_s: f64,
    /// Integral gain, 1/s^2.
    pub(crate) ki_per_s2: f64,
    /// Derivative gain, dimensionless.
    pub(crate) kd: f64,
    /// Feed-forward gain on the estimated target speed, dimensionless.
    pub(crate) feed_forward: f64,
    pub(crate) window_pos: f64,
    pub(crate) sample_time_s: f64,
    pub(crate) accel_pos_s2: f64,
    pub(crate) max_speed_pos_s: f64,
    /// The unit's base speed when the command may use it (`base_speed_jumps`):
    /// within it any speed at once, [`input_range_pos_s2`].
    pub(crate) base_speed_pos_s: Option<f64>,
}

#[derive(Debug, Clone, PartialEq)]
pub(crate) struct PidLaw {
    settings: PidSettings,
    integral_pos_s: f64,
    /// The saccade's goal as an error to close: the head position it aims at.
    goal_pos: Option<f64>,
}

impl PidLaw {
    pub(crate) fn new(settings: PidSettings) -> PidLaw {
        PidLaw {
            settings,
            integral_pos_s: 0.0,
            goal_pos: None,
        }
    }

    fn input_for_speed(&self, v_wanted: f64, v_now: f64) -> f64 {
        let s = &self.settings;
        let v = v_wanted.clamp(-s.max_speed_pos_s, s.max_speed_pos_s);
        let (lo, hi) = match s.base_speed_pos_s {
            Some(base) => input_range_pos_s2(v_now, base, s.accel_pos_s2, s.sample_time_s),
            None => (-s.accel_pos_s2, s.accel_pos_s2),
        };
        ((v - v_now) / s.sample_time_s).clamp(lo, hi)
    }
}

impl AxisLaw for PidLaw {
    fn sample_time_s(&self) -> f64 {
        self.settings.sample_time_s
    }

    fn window_pos(&self) -> f64 {
        self.settings.window_pos
    }

    fn pursuit(&mut self, x: &AxisState) -> Option<f64> {
        let s = self.settings;
        if x.e_pos.abs() > s.window_pos {
            return None;
        }
        self.integral_pos_s += x.e_pos * s.sample_time_s;
        let target_speed = x.v_pos_s + x.e_rate_pos_s;
        let v = s.feed_forward * target_speed
            + s.kp_per_s * x.e_pos
            + s.ki_per_s2 * self.integral_pos_s
            + s.kd * x.e_rate_pos_s;
        Some(self.input_for_speed(v, x.v_pos_s))
    }

    fn saccade(&mut self, x: &AxisState, _target_accel_pos_s2: f64) -> Option<SaccadeStep> {
        let goal = *self.goal_pos.get_or_insert(x.p_pos + x.e_pos);
        let d = goal - x.p_pos;
        let a = self.settings.accel_pos_s2;
        let v = d.signum()
            * self
                .settings
                .max_speed_pos_s
                .min((2.0 * a * d.abs()).sqrt());
        Some(SaccadeStep {
            u_pos_s2: self.input_for_speed(v, x.v_pos_s),
            steps_to_go: None,
        })
    }

    fn in_terminal_set(&self, x: &AxisState, _target_accel_pos_s2: f64) -> bool {
        let goal = self.goal_pos.unwrap_or(x.p_pos + x.e_pos);
        (goal - x.p_pos).abs() <= self.settings.window_pos / 3.0
    }

    fn pursuit_started(&mut self) {
        self.integral_pos_s = 0.0;
        self.goal_pos = None;
    }

    fn saccade_started(&mut self, x: &AxisState) {
        self.goal_pos = Some(x.p_pos + x.e_pos);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn law() -> PidLaw {
        PidLaw::new(PidSettings {
            kp_per_s: 8.0,
            ki_per_s2: 20.0,
            kd: 0.2,
            feed_forward: 0.0,
            window_pos: 30.0,
            sample_time_s: 1.0 / 30.0,
            accel_pos_s2: 2000.0,
            max_speed_pos_s: 2902.0,
            base_speed_pos_s: None,
        })
    }

    fn state(p: f64, v: f64, e: f64, e_rate: f64) -> AxisState {
        AxisState {
            p_pos: p,
            v_pos_s: v,
            e_pos: e,
            e_rate_pos_s: e_rate,
        }
    }

    #[test]
    fn pursuit_is_the_pid_speed_inside_the_window_and_infeasible_outside() {
        let mut pid = law();
        // e = 10: v = 80 + 20 * 10/30 + 0 = 86.67 pos/s from rest, in one step.
        let u = pid.pursuit(&state(0.0, 0.0, 10.0, 0.0)).unwrap_or(f64::NAN);
        assert!((u - 2000.0_f64.min(86.666_666 * 30.0)).abs() < 1e-3, "{u}");
        assert_eq!(pid.pursuit(&state(0.0, 0.0, 31.0, 0.0)), None);
    }

    #[test]
    fn the_target_speed_is_fed_forward() {
        let mut pid = PidLaw::new(PidSettings {
            feed_forward: 1.0,
            ..law().settings
        });
        // On the target (e = 0) at the target's speed (e' = 0): hold the speed.
        let held = pid.pursuit(&state(0.0, 300.0, 0.0, 0.0));
        assert_eq!(held, Some(0.0));
        // The target 30 pos/s faster: v = 330 + 0.2 * 30 = 336, from 300 in one frame.
        let u = pid
            .pursuit(&state(0.0, 300.0, 0.0, 30.0))
            .unwrap_or(f64::NAN);
        assert!((u - 36.0 * 30.0).abs() < 1e-9, "{u}");
    }

    #[test]
    fn with_the_base_speed_a_reversal_within_it_is_one_command_and_beyond_it_a_ramp() {
        let with_base = |base| {
            PidLaw::new(PidSettings {
                feed_forward: 1.0,
                base_speed_pos_s: base,
                ..law().settings
            })
        };
        let t = 1.0 / 30.0;
        // The head at 500 pos/s, the target at -500 on it: v = -500 - 0.2 * 1000 = -700.
        let reversal = state(0.0, 500.0, 0.0, -1000.0);
        let jumped = with_base(Some(1000.0))
            .pursuit(&reversal)
            .unwrap_or(f64::NAN);
        assert!((500.0 + t * jumped + 700.0).abs() < 1e-6, "{jumped}");
        let ramped = with_base(None).pursuit(&reversal).unwrap_or(f64::NAN);
        assert_eq!(ramped, -2000.0);
        // From above the base speed only the ramp, with or without.
        let fast = state(0.0, 1500.0, 0.0, -1000.0);
        assert_eq!(with_base(Some(1000.0)).pursuit(&fast), Some(-2000.0));
    }

    #[test]
    fn the_saccade_aims_where_the_target_was_and_ends_there() {
        let mut pid = law();
        let start = state(100.0, 0.0, 500.0, 300.0);
        pid.saccade_started(&start);
        // The target moved on, but the goal stays at 600.
        let later = state(590.0, 200.0, 50.0, 300.0);
        assert!(pid.in_terminal_set(&later, 0.0));
        let step = pid.saccade(&state(300.0, 1500.0, 400.0, 0.0), 0.0);
        // 300 positions to go at 1500 pos/s: braking (sqrt(2 a d) = 1095).
        assert!(step.is_some_and(|s| s.u_pos_s2 < 0.0), "{step:?}");
    }
}

//! What one axis of the head is doing, as the controller knows it (pure core).
//!
//! The controller needs the head's position and speed `p, p'` of (6.1) at the
//! control instant and at the exposure time of each frame (to turn the measured
//! error into the target's angle). The PTU link reports positions only now and
//! then (its command budget is spent on commands first), so the controller keeps
//! its own model of the axis in pure velocity mode, driven by the speeds the
//! driver says it applied, and pulls it onto every position the link reads.
//!
//! The model follows the PTU-D46's stepper behaviour (`ptu-d46.md`, and
//! `ptu::motion::axis` which the simulated unit runs): speeds within the base speed
//! are reached at once, above it the unit ramps at its acceleration.

use std::collections::VecDeque;

/// Integration step of the model, seconds (the unit's own resolution is finer
/// than anything a 30 Hz loop sees).
const STEP_S: f64 = 0.001;

/// How many past samples are kept for looking up the head at an exposure time:
/// a few frames' worth at 30 Hz.
const HISTORY: usize = 16;

// The figures of one axis are the unit's own (`AxisLimits`): one type for the
// unit, the emulator and the controller's model of it, and one ramp rule.
use crate::ptu::motion::axis::{AxisLimits, ramp_speed};

/// One axis' position and speed over time.
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct HeadAxis {
    dynamics: AxisLimits,
    t_s: f64,
    p_pos: f64,
    v_pos_s: f64,
    /// The signed speed last commanded (the unit's desired speed).
    wanted_pos_s: f64,
    history: VecDeque<(f64, f64, f64)>,
}

impl HeadAxis {
    pub(crate) fn new(dynamics: AxisLimits, t_s: f64, p_pos: f64) -> HeadAxis {
        let mut axis = HeadAxis {
            dynamics,
            t_s,
            p_pos,
            v_pos_s: 0.0,
            wanted_pos_s: 0.0,
            history: VecDeque::with_capacity(HISTORY),
        };
        axis.remember();
        axis
    }

    pub(crate) fn position_pos(&self) -> f64 {
        self.p_pos
    }

    pub(crate) fn speed_pos_s(&self) -> f64 {
        self.v_pos_s
    }

    pub(crate) fn time_s(&self) -> f64 {
        self.t_s
    }

    pub(crate) fn dynamics(&self) -> &AxisLimits {
        &self.dynamics
    }

    /// Runs the model forward to `t_s` (never backwards).
    pub(crate) fn advance_to(&mut self, t_s: f64) {
        if t_s <= self.t_s {
            return;
        }
        // Whole steps counted, not accumulated, so that rounding never adds or
        // drops a step (a step at the base speed is a position).
        let start = self.t_s;
        let whole = ((t_s - start) / STEP_S + 1e-9).floor();
        for _ in 0..whole as u64 {
            self.step(STEP_S);
        }
        let rest = t_s - (start + whole * STEP_S);
        if rest > 1e-12 {
            self.step(rest);
        }
        self.t_s = t_s;
        self.remember();
    }

    /// The unit took the signed speed `wanted` at `t_s` (pure velocity mode).
    pub(crate) fn commanded(&mut self, t_s: f64, wanted_pos_s: f64) {
        self.advance_to(t_s);
        self.wanted_pos_s = wanted_pos_s.clamp(
            -self.dynamics.max_speed_pos_s,
            self.dynamics.max_speed_pos_s,
        );
    }

    /// The link read `p_read` at `read_at_s` (not after the model's time):
    /// the model is moved by the difference it had from the reading then.
    pub(crate) fn corrected(&mut self, read_at_s: f64, p_read: f64) {
        if let Some((p_then, _)) = self.at(read_at_s) {
            let offset = p_read - p_then;
            self.p_pos += offset;
            for sample in &mut self.history {
                if sample.0 >= read_at_s {
                    sample.1 += offset;
                }
            }
        }
    }

    /// Position and speed at a past time within the history, linearly
    /// interpolated; `None` when older than the history.
    pub(crate) fn at(&self, t_s: f64) -> Option<(f64, f64)> {
        let &(t_last, p_last, v_last) = self.history.back()?;
        if t_s >= t_last {
            let dt = t_s - t_last;
            return Some((p_last + v_last * dt, v_last));
        }
        let mut later = (t_last, p_last, v_last);
        for &(t, p, v) in self.history.iter().rev().skip(1) {
            if t <= t_s {
                let span = later.0 - t;
                let f = if span > 0.0 { (t_s - t) / span } else { 0.0 };
                return Some((p + f * (later.1 - p), v + f * (later.2 - v)));
            }
            later = (t, p, v);
        }
        None
    }

    fn remember(&mut self) {
        if self.history.len() == HISTORY {
            self.history.pop_front();
        }
        self.history.push_back((self.t_s, self.p_pos, self.v_pos_s));
    }

    /// One step of the unit's velocity mode (the rules of `ptu::motion::axis`).
    fn step(&mut self, dt: f64) {
        let AxisLimits {
            base_speed_pos_s: base,
            accel_pos_s2: a,
            ..
        } = self.dynamics;
        let (min_pos, max_pos) = (
            f64::from(self.dynamics.min_pos),
            f64::from(self.dynamics.max_pos),
        );
        let v_new = ramp_speed(self.v_pos_s, self.wanted_pos_s, base, a, dt);
        self.v_pos_s = v_new;
        self.p_pos += v_new * dt;
        if self.p_pos <= min_pos || self.p_pos >= max_pos {
            self.p_pos = self.p_pos.clamp(min_pos, max_pos);
            if (self.p_pos == min_pos && self.v_pos_s < 0.0)
                || (self.p_pos == max_pos && self.v_pos_s > 0.0)
            {
                self.v_pos_s = 0.0;
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::ptu::motion::axis::{AxisLimits, SimAxis};

    fn dynamics() -> AxisLimits {
        AxisLimits {
            base_speed_pos_s: 1000.0,
            accel_pos_s2: 2000.0,
            max_speed_pos_s: 2902.0,
            min_pos: -3090,
            max_pos: 3090,
        }
    }

    #[test]
    fn the_model_follows_the_simulated_unit_in_velocity_mode() {
        // Both run the one ramp rule (`ramp_speed`, checked against its closed
        // form there); this checks the model's own integration and limits.
        let limits = AxisLimits {
            min_pos: -3090,
            max_pos: 3090,
            max_speed_pos_s: 2902.0,
            base_speed_pos_s: 1000.0,
            accel_pos_s2: 2000.0,
        };
        let mut unit = SimAxis::new("pan", limits, 0);
        let mut model = HeadAxis::new(dynamics(), 0.0, 0.0);
        let speeds = [400.0, 2500.0, -1800.0, 0.0, 2902.0, -300.0];
        let mut t_ms = 0u64;
        for wanted in speeds {
            unit.set_velocity(wanted);
            model.commanded(t_ms as f64 / 1000.0, wanted);
            unit.advance(400);
            t_ms += 400;
            model.advance_to(t_ms as f64 / 1000.0);
            assert!(
                (unit.exact_position() - model.position_pos()).abs() < 1.0,
                "{wanted}: {} vs {}",
                unit.exact_position(),
                model.position_pos()
            );
            assert!((unit.speed() - model.speed_pos_s()).abs() < 1e-6);
        }
    }

    #[test]
    fn a_reading_moves_the_model_and_its_recent_past() {
        let mut model = HeadAxis::new(dynamics(), 0.0, 0.0);
        model.commanded(0.0, 600.0);
        model.advance_to(0.1);
        model.advance_to(0.2);
        // The unit really was 10 positions further at 0.1 s.
        let (p_then, _) = model.at(0.1).unwrap_or_default();
        model.corrected(0.1, p_then + 10.0);
        assert!((model.position_pos() - (120.0 + 10.0)).abs() < 1e-6);
        let (p_now_lookup, v) = model.at(0.2).unwrap_or_default();
        assert!((p_now_lookup - 130.0).abs() < 1e-6);
        assert!((v - 600.0).abs() < 1e-9);
    }

    #[test]
    fn the_past_is_interpolated_and_too_old_is_none() {
        let mut model = HeadAxis::new(dynamics(), 0.0, 0.0);
        model.commanded(0.0, 300.0);
        for k in 1..=40 {
            model.advance_to(k as f64 / 30.0);
        }
        let (p, _) = model.at(1.0 - 0.5 / 30.0).unwrap_or_default();
        assert!((p - 300.0 * (1.0 - 0.5 / 30.0)).abs() < 1e-6);
        assert!(model.at(0.1).is_none());
    }
}

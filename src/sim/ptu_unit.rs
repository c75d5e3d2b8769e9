//! A simulated PTU-D46: two [`SimAxis`] on one clock.

use std::time::Duration;

use crate::config::PtuConfig;
use crate::messages::{Axis, PtuCommand};
use crate::sim::ptu_axis::{AxisLimits, AxisRefusal, STEP_S, SimAxis};

#[derive(Debug, Clone, PartialEq)]
pub struct SimPtu {
    pan: SimAxis,
    tilt: SimAxis,
    /// Integration steps done since the start.
    steps: u64,
    deg_per_pos: f64,
}

impl SimPtu {
    /// A unit with the configured limits, both axes at 0.
    pub fn new(config: &PtuConfig) -> SimPtu {
        let speeds = AxisLimits {
            min_pos: 0,
            max_pos: 0,
            max_speed_pos_s: f64::from(config.max_speed_pos_s),
            base_speed_pos_s: f64::from(config.base_speed_pos_s),
            accel_pos_s2: f64::from(config.accel_pos_s2),
        };
        let pan = AxisLimits {
            min_pos: config.pan_min_pos,
            max_pos: config.pan_max_pos,
            ..speeds
        };
        let tilt = AxisLimits {
            min_pos: config.tilt_min_pos,
            max_pos: config.tilt_max_pos,
            ..speeds
        };
        SimPtu {
            pan: SimAxis::new("Pan", pan, 0),
            tilt: SimAxis::new("Tilt", tilt, 0),
            steps: 0,
            deg_per_pos: config.deg_per_pos(),
        }
    }

    /// Advances the motion to time `t`; a time already passed changes nothing.
    pub fn advance_to(&mut self, t: Duration) {
        let target = (t.as_secs_f64() / STEP_S).floor() as u64;
        if target > self.steps {
            let n = target - self.steps;
            self.pan.advance(n);
            self.tilt.advance(n);
            self.steps = target;
        }
    }

    /// Applies a command at time `t`.
    pub fn apply(&mut self, t: Duration, command: &PtuCommand) -> Result<(), AxisRefusal> {
        self.advance_to(t);
        match *command {
            PtuCommand::Position { axis, position_pos } => {
                self.axis_mut(axis).set_target(position_pos)
            }
            PtuCommand::Halt => {
                self.pan.halt();
                self.tilt.halt();
                Ok(())
            }
        }
    }

    pub fn axis(&self, axis: Axis) -> &SimAxis {
        match axis {
            Axis::Pan => &self.pan,
            Axis::Tilt => &self.tilt,
        }
    }

    pub fn axis_mut(&mut self, axis: Axis) -> &mut SimAxis {
        match axis {
            Axis::Pan => &mut self.pan,
            Axis::Tilt => &mut self.tilt,
        }
    }

    /// True pan and tilt, degrees.
    pub fn angles_deg(&self) -> (f64, f64) {
        (
            self.pan.exact_position() * self.deg_per_pos,
            self.tilt.exact_position() * self.deg_per_pos,
        )
    }

    /// Time the motion has been advanced to.
    pub fn time(&self) -> Duration {
        Duration::from_micros(self.steps * (STEP_S * 1e6) as u64)
    }

    /// Whether either axis is moving or about to.
    pub fn is_moving(&self) -> bool {
        !(self.pan.is_settled() && self.tilt.is_settled())
    }
}

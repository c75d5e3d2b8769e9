//! A simulated PTU-D46: two [`SimAxis`] on one clock.
//!
//! The control mode is the unit's, not an axis': a speed command puts the
//! unit in pure velocity mode (`CV`), a position command back in independent
//! mode (`CI`). Going back to `CI` halts an axis still driven by a speed
//! (it decelerates and stops: the emulator's choice, the manual does not
//! say), so no axis keeps running on a speed nobody commands any more.

use std::time::Duration;

use crate::config::PtuConfig;
use crate::messages::{Axis, PtuCommand};
use crate::ptu::motion::axis::{AxisLimits, AxisRefusal, STEP_S, SimAxis, TrueMotion};

#[derive(Debug, Clone, PartialEq)]
pub struct SimPtu {
    pan: SimAxis,
    tilt: SimAxis,
    velocity_mode: bool,
    /// Integration steps done since the start.
    steps: u64,
    deg_per_pos: f64,
}

impl SimPtu {
    /// A unit with the configured limits, both axes at 0.
    pub(crate) fn new(config: &PtuConfig) -> SimPtu {
        SimPtu::starting_at(config, 0, 0)
    }

    /// A unit with the configured limits, standing at the given positions
    /// (clamped to the limits).
    pub fn starting_at(config: &PtuConfig, pan_pos: i32, tilt_pos: i32) -> SimPtu {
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
            pan: SimAxis::new("Pan", pan, pan_pos),
            tilt: SimAxis::new("Tilt", tilt, tilt_pos),
            velocity_mode: false,
            steps: 0,
            deg_per_pos: config.deg_per_pos(),
        }
    }

    /// The unit with motors that really move with `motion` (`[sim.plant]`).
    pub(crate) fn with_true_motion(mut self, motion: TrueMotion) -> SimPtu {
        self.pan.set_true_motion(motion);
        self.tilt.set_true_motion(motion);
        self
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
    pub(crate) fn apply(&mut self, t: Duration, command: &PtuCommand) -> Result<(), AxisRefusal> {
        self.advance_to(t);
        match *command {
            PtuCommand::Position { axis, position_pos } => {
                self.set_velocity_mode(false);
                self.axis_mut(axis).set_target(position_pos)
            }
            PtuCommand::Velocity { axis, speed_pos_s } => {
                self.set_velocity_mode(true);
                self.axis_mut(axis).command_velocity(speed_pos_s)
            }
            PtuCommand::Halt => {
                self.pan.halt();
                self.tilt.halt();
                Ok(())
            }
        }
    }

    /// `CV` (true) or `CI` (false); leaving `CV` halts velocity-driven axes.
    pub(crate) fn set_velocity_mode(&mut self, velocity: bool) {
        if self.velocity_mode && !velocity {
            for axis in [&mut self.pan, &mut self.tilt] {
                if axis.is_velocity_driven() {
                    axis.halt();
                }
            }
        }
        self.velocity_mode = velocity;
    }

    #[cfg(test)]
    pub(crate) fn velocity_mode(&self) -> bool {
        self.velocity_mode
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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::Config;

    fn unit() -> SimPtu {
        let config = Config::embedded_default().expect("valid default");
        SimPtu::new(&config.sides[0].ptu)
    }

    fn s(seconds: f64) -> Duration {
        Duration::from_secs_f64(seconds)
    }

    fn velocity(axis: Axis, speed_pos_s: i32) -> PtuCommand {
        PtuCommand::Velocity { axis, speed_pos_s }
    }

    #[test]
    fn follows_speeds_ramping_at_the_acceleration_and_stops_at_the_limit() {
        let mut ptu = unit();
        ptu.apply(s(0.0), &velocity(Axis::Pan, 2500))
            .expect("in range");
        ptu.apply(s(0.0), &velocity(Axis::Tilt, -400))
            .expect("in range");
        // From rest the stepper starts at the base speed (1000) and ramps at
        // the default 2000 pos/s^2: 1500 after 0.25 s.
        ptu.advance_to(s(0.25));
        let pan = ptu.axis(Axis::Pan).speed();
        assert!((pan - 1500.0).abs() < 5.0, "{pan}");
        // Below the base speed it runs at once: -400 pos/s for 0.25 s.
        let tilt = ptu.axis(Axis::Tilt).exact_position();
        assert!((tilt + 100.0).abs() < 1.0, "{tilt}");
        ptu.advance_to(s(4.0));
        assert_eq!(ptu.axis(Axis::Pan).position(), 3090);
        assert_eq!(ptu.axis(Axis::Pan).speed(), 0.0);
        assert_eq!(ptu.axis(Axis::Tilt).position(), -907);
    }

    #[test]
    fn a_speed_above_the_upper_bound_is_refused_with_the_units_words() {
        let mut ptu = unit();
        let refused = ptu.apply(s(0.0), &velocity(Axis::Tilt, -2903));
        assert_eq!(
            refused.map_err(|e| e.to_string()),
            Err("Tilt speed cannot exceed 2902 positions/sec".to_string())
        );
        ptu.advance_to(s(1.0));
        assert_eq!(ptu.axis(Axis::Tilt).position(), 0);
    }

    #[test]
    fn a_position_command_leaves_velocity_mode_and_halts_the_other_axis() {
        let mut ptu = unit();
        ptu.apply(s(0.0), &velocity(Axis::Pan, 800))
            .expect("in range");
        ptu.advance_to(s(1.0));
        assert!(ptu.velocity_mode());
        ptu.apply(
            s(1.0),
            &PtuCommand::Position {
                axis: Axis::Tilt,
                position_pos: 300,
            },
        )
        .expect("in range");
        assert!(!ptu.velocity_mode());
        ptu.advance_to(s(3.0));
        let pan = ptu.axis(Axis::Pan).position();
        // 800 pos/s is below the base speed: the stepper stops at once.
        assert!((795..=805).contains(&pan), "{pan}");
        assert_eq!(ptu.axis(Axis::Tilt).position(), 300);
    }

    #[test]
    fn halt_leaves_the_unit_stopped() {
        let mut ptu = unit();
        ptu.apply(s(0.0), &velocity(Axis::Pan, -2000))
            .expect("in range");
        ptu.advance_to(s(0.6));
        ptu.apply(s(0.6), &PtuCommand::Halt).expect("halts");
        ptu.advance_to(s(2.0));
        let stopped = ptu.axis(Axis::Pan).position();
        ptu.advance_to(s(3.0));
        assert_eq!(ptu.axis(Axis::Pan).position(), stopped);
        assert_eq!(ptu.axis(Axis::Pan).speed(), 0.0);
        assert!(!ptu.is_moving());
    }
}

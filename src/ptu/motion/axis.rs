//! One axis of a simulated PTU-D46, in the unit's own positions.
//!
//! The unit drives stepper motors: positions are integer steps of
//! `resolution_arcsec` each (185.1428 arc-seconds on the seed's unit, half-step
//! mode; ptu-d46.md). In independent mode (`CI`) an axis moves to its position
//! target with a trapezoidal speed profile: it starts at the base speed at
//! once (a stepper can), accelerates at `accel` up to the desired speed, and
//! decelerates so as to stop on the target. Commands outside the soft limits
//! are refused with the unit's message, as `LE` (limits enforced) does.
//!
//! In pure velocity mode (`CV`) the signed desired speed drives the axis: it
//! accelerates towards that speed and stops at a limit instead of crossing it.
//!
//! Integration is a fixed 1 ms step, so the state at a time depends only on
//! the commands and their times, never on how often somebody looked.

/// Fixed integration step, seconds.
pub(crate) const STEP_S: f64 = 0.001;

/// The speed after one step `dt_s` of pure velocity mode, from speed `v`
/// towards the signed desired speed `wanted` (positions/s): the one ramp rule
/// of the unit, which the emulator, the simulator and the controller's own
/// model of the head (`control::head_model`) all run. Within the base speed a
/// stepper starts, stops and reverses at once; above it the speed ramps at
/// `accel` (ptu-d46.md), and a reversal from below the base speed stops first.
pub(crate) fn ramp_speed(v: f64, wanted: f64, base: f64, accel: f64, dt_s: f64) -> f64 {
    let dv = accel * dt_s;
    if (wanted - v).abs() <= dv || (v.abs() <= base && wanted.abs() <= base) {
        wanted
    } else if v.abs() < base && wanted.signum() != v.signum() && v != 0.0 {
        0.0
    } else if v == 0.0 {
        wanted.signum() * base.min(wanted.abs())
    } else {
        v + dv * (wanted - v).signum()
    }
}

/// The head accelerations one speed command can realise over `dt_s` from
/// speed `v` (positions/s^2, low and high), by the ramp rule of
/// [`ramp_speed`]: from within the base speed any speed within it at once
/// (the step `(±base − v) / dt`), or the ramp at `accel`; from above the base
/// speed only the ramp. The interval holds 0 and `±accel` always. It leaves
/// out the ramp beyond the base speed that follows a jump to it within the
/// same interval (at most `accel` more): what it holds is realised.
pub(crate) fn input_range_pos_s2(v: f64, base: f64, accel: f64, dt_s: f64) -> (f64, f64) {
    if v.abs() > base || dt_s <= 0.0 {
        return (-accel, accel);
    }
    (
        (-accel).min((-base - v) / dt_s),
        accel.max((base - v) / dt_s),
    )
}

/// The limits and speed figures of one axis.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AxisLimits {
    pub min_pos: i32,
    pub max_pos: i32,
    /// Desired (upper) speed, base speed and acceleration.
    pub max_speed_pos_s: f64,
    pub base_speed_pos_s: f64,
    pub accel_pos_s2: f64,
}

/// Why the unit refused a command (its own words, ptu-d46.md).
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum AxisRefusal {
    #[error("Maximum allowable {axis} position is {limit}")]
    AboveMaximum { axis: &'static str, limit: i32 },
    #[error("Minimum allowable {axis} position is {limit}")]
    BelowMinimum { axis: &'static str, limit: i32 },
    #[error("{axis} speed cannot exceed {limit} positions/sec")]
    SpeedAboveMaximum { axis: &'static str, limit: i32 },
}

/// What the motors really do where it differs from what the unit was told
/// and reports (`[sim.plant]`: model mismatch). `None`: the set figure.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct TrueMotion {
    pub(crate) accel_pos_s2: Option<f64>,
    pub(crate) base_speed_pos_s: Option<f64>,
}

impl TrueMotion {
    /// The simulated motors' figures where `[sim.plant]` sets them.
    pub(crate) fn of_plant(plant: &crate::config::PlantConfig) -> Self {
        Self {
            accel_pos_s2: plant.accel_pos_s2,
            base_speed_pos_s: plant.base_speed_pos_s,
        }
    }
}

#[derive(Debug, Clone, PartialEq)]
pub struct SimAxis {
    name: &'static str,
    limits: AxisLimits,
    true_motion: TrueMotion,
    /// Continuous position and signed speed; the unit reports `position()`.
    pos: f64,
    speed: f64,
    mode: Mode,
}

/// What drives the axis.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Mode {
    /// Independent mode: a position target.
    Position { target: f64 },
    /// Pure velocity mode: a signed speed, positions per second.
    Velocity { speed: f64 },
}

impl SimAxis {
    pub fn new(name: &'static str, limits: AxisLimits, start_pos: i32) -> SimAxis {
        let start = f64::from(start_pos.clamp(limits.min_pos, limits.max_pos));
        SimAxis {
            name,
            limits,
            true_motion: TrueMotion::default(),
            pos: start,
            speed: 0.0,
            mode: Mode::Position { target: start },
        }
    }

    pub fn limits(&self) -> &AxisLimits {
        &self.limits
    }

    /// Makes the motors move with `motion` where it gives a figure, whatever
    /// `PA` / `PB` say (the unit still reports the set figures).
    pub(crate) fn set_true_motion(&mut self, motion: TrueMotion) {
        self.true_motion = motion;
    }

    /// The acceleration and base speed the motion really has.
    fn motion_figures(&self) -> (f64, f64) {
        (
            self.true_motion
                .accel_pos_s2
                .unwrap_or(self.limits.accel_pos_s2),
            self.true_motion
                .base_speed_pos_s
                .unwrap_or(self.limits.base_speed_pos_s),
        )
    }

    /// The integer position the unit reports (`PP`).
    pub fn position(&self) -> i32 {
        self.pos.round() as i32
    }

    /// The exact simulated position, for ground truth.
    pub fn exact_position(&self) -> f64 {
        self.pos
    }

    /// Current signed speed (`PD`, signed), positions per second.
    pub(crate) fn speed(&self) -> f64 {
        self.speed
    }

    /// The position target in independent mode (`PO` query), or where the
    /// axis is when it is driven by a speed.
    pub fn target_position(&self) -> i32 {
        match self.mode {
            Mode::Position { target } => target.round() as i32,
            Mode::Velocity { .. } => self.position(),
        }
    }

    /// The signed desired speed in pure velocity mode, if in that mode.
    pub fn commanded_velocity(&self) -> Option<f64> {
        match self.mode {
            Mode::Velocity { speed } => Some(speed),
            Mode::Position { .. } => None,
        }
    }

    /// Whether the axis is at rest and will stay so (what `A` waits for).
    pub fn is_settled(&self) -> bool {
        match self.mode {
            Mode::Position { target } => self.speed == 0.0 && self.pos == target,
            Mode::Velocity { speed } => self.speed == 0.0 && (speed == 0.0 || self.at_limit(speed)),
        }
    }

    fn at_limit(&self, direction: f64) -> bool {
        (direction > 0.0 && self.pos >= f64::from(self.limits.max_pos))
            || (direction < 0.0 && self.pos <= f64::from(self.limits.min_pos))
    }

    /// Whether a signed speed drives the axis (pure velocity mode).
    pub(crate) fn is_velocity_driven(&self) -> bool {
        matches!(self.mode, Mode::Velocity { .. })
    }

    /// `PS<n>` in pure velocity mode, checked: a speed above the upper speed
    /// is refused with the unit's message, as the unit does.
    pub(crate) fn command_velocity(&mut self, speed_pos_s: i32) -> Result<(), AxisRefusal> {
        let limit = self.limits.max_speed_pos_s.round() as i32;
        if speed_pos_s.unsigned_abs() > limit.unsigned_abs() {
            return Err(AxisRefusal::SpeedAboveMaximum {
                axis: self.name,
                limit,
            });
        }
        self.set_velocity(f64::from(speed_pos_s));
        Ok(())
    }

    /// `PS<n>` in independent mode: the speed moves are made at.
    pub(crate) fn set_max_speed(&mut self, speed_pos_s: f64) {
        self.limits.max_speed_pos_s = speed_pos_s;
    }

    /// `PA<n>`.
    pub(crate) fn set_accel(&mut self, accel_pos_s2: f64) {
        self.limits.accel_pos_s2 = accel_pos_s2;
    }

    /// `PB<n>`.
    pub(crate) fn set_base_speed(&mut self, speed_pos_s: f64) {
        self.limits.base_speed_pos_s = speed_pos_s;
    }

    /// `PP<n>`: a new absolute position target, checked against the limits of
    /// *this* axis.
    pub fn set_target(&mut self, position: i32) -> Result<(), AxisRefusal> {
        if position > self.limits.max_pos {
            return Err(AxisRefusal::AboveMaximum {
                axis: self.name,
                limit: self.limits.max_pos,
            });
        }
        if position < self.limits.min_pos {
            return Err(AxisRefusal::BelowMinimum {
                axis: self.name,
                limit: self.limits.min_pos,
            });
        }
        self.mode = Mode::Position {
            target: f64::from(position),
        };
        Ok(())
    }

    /// `PS<n>` in pure velocity mode: a signed speed, bounded by the upper
    /// speed; zero is a valid command (it stops the axis).
    pub fn set_velocity(&mut self, speed_pos_s: f64) {
        let vmax = self.limits.max_speed_pos_s;
        self.mode = Mode::Velocity {
            speed: speed_pos_s.clamp(-vmax, vmax),
        };
    }

    /// `H`: decelerate and stop where the deceleration ends.
    pub(crate) fn halt(&mut self) {
        let (a, base) = self.motion_figures();
        let v = self.speed.abs();
        let stop = if v > base {
            (v * v - base * base) / (2.0 * a)
        } else {
            0.0
        };
        let stop_at = self.pos + self.speed.signum() * stop;
        self.mode = Mode::Position {
            target: stop_at.round().clamp(
                f64::from(self.limits.min_pos),
                f64::from(self.limits.max_pos),
            ),
        };
    }

    /// Advances by `steps` integration steps.
    pub fn advance(&mut self, steps: u64) {
        for _ in 0..steps {
            self.step();
        }
    }

    fn step(&mut self) {
        match self.mode {
            Mode::Position { target } => self.step_to(target),
            Mode::Velocity { speed } => self.step_velocity(speed),
        }
        let (lo, hi) = (
            f64::from(self.limits.min_pos),
            f64::from(self.limits.max_pos),
        );
        if self.pos <= lo || self.pos >= hi {
            self.pos = self.pos.clamp(lo, hi);
            // At a limit only motion back into the range goes on.
            if (self.pos == lo && self.speed < 0.0) || (self.pos == hi && self.speed > 0.0) {
                self.speed = 0.0;
            }
        }
    }

    fn step_velocity(&mut self, wanted: f64) {
        let (a, base) = self.motion_figures();
        self.speed = ramp_speed(self.speed, wanted, base, a, STEP_S);
        self.pos += self.speed * STEP_S;
    }

    fn step_to(&mut self, target: f64) {
        let vmax = self.limits.max_speed_pos_s;
        let (a, base) = self.motion_figures();
        let remaining = target - self.pos;
        if remaining.abs() < 0.5 && self.speed.abs() <= base {
            self.pos = target;
            self.speed = 0.0;
            return;
        }
        let direction = remaining.signum();
        let v = self.speed * direction; // speed towards the target (may be negative)
        let stopping = if v > base {
            (v * v - base * base) / (2.0 * a)
        } else {
            0.0
        };
        let new_v = if v < 0.0 {
            // Moving away (the target changed): brake; below base speed the
            // stepper stops at once.
            if -v <= base {
                base.min(vmax)
            } else {
                v + a * STEP_S
            }
        } else if remaining.abs() <= stopping + v * STEP_S {
            (v - a * STEP_S).max(base.min(vmax))
        } else {
            (v.max(base) + a * STEP_S).min(vmax)
        };
        let travel = new_v * STEP_S;
        if new_v > 0.0 && travel >= remaining.abs() {
            self.pos = target;
            self.speed = 0.0;
        } else {
            self.pos += direction * travel;
            self.speed = direction * new_v;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const PAN: AxisLimits = AxisLimits {
        min_pos: -3090,
        max_pos: 3090,
        max_speed_pos_s: 2902.0,
        base_speed_pos_s: 1000.0,
        accel_pos_s2: 2000.0,
    };

    /// The speed `ramp_speed` reaches from `v` towards `wanted` in `dt`.
    fn ramped(v: f64, wanted: f64, dt: f64) -> f64 {
        let (base, accel) = (PAN.base_speed_pos_s, PAN.accel_pos_s2);
        let mut speed = v;
        for _ in 0..steps(dt) {
            speed = ramp_speed(speed, wanted, base, accel, STEP_S);
        }
        speed
    }

    #[test]
    fn every_input_of_the_range_is_realised_and_beyond_it_none() {
        let (base, accel) = (PAN.base_speed_pos_s, PAN.accel_pos_s2);
        // A whole number of the integration's steps.
        let dt = 0.033;
        for v in [
            -2500.0, -1000.0, -600.0, -40.0, 0.0, 300.0, 999.0, 1000.0, 1400.0,
        ] {
            let (lo, hi) = input_range_pos_s2(v, base, accel, dt);
            assert!(lo <= -accel && hi >= accel, "v {v}: {lo}..{hi}");
            for u in [lo, 0.5 * lo, 0.0, 0.5 * hi, hi] {
                let wanted = v + dt * u;
                let reached = ramped(v, wanted, dt);
                assert!(
                    (reached - wanted).abs() < 1e-6,
                    "v {v} u {u}: {reached} for {wanted}"
                );
            }
            // Beyond either end (and the ramp the range leaves out) the
            // unit falls short of the wish.
            for u in [lo - accel - 300.0, hi + accel + 300.0] {
                let wanted = v + dt * u;
                assert!((ramped(v, wanted, dt) - wanted).abs() > 1.0, "v {v} u {u}");
            }
        }
        // Within the base speed a reversal is one command: 600 to -600.
        let (lo, _) = input_range_pos_s2(600.0, base, accel, dt);
        assert!(600.0 + dt * lo <= -600.0);
    }

    fn steps(seconds: f64) -> u64 {
        (seconds / STEP_S).round() as u64
    }

    /// The ramp rule against the closed form of a stepper's velocity mode
    /// (ptu-d46.md): from rest it jumps to the base speed, then gains
    /// `accel * t` until the desired speed; a desired speed within the base
    /// speed is reached at once; a reversal from above the base speed slows
    /// at `accel` first.
    #[test]
    fn the_ramp_rule_is_the_closed_form_of_velocity_mode() {
        let (base, accel) = (PAN.base_speed_pos_s, PAN.accel_pos_s2);
        let run = |from: f64, wanted: f64, seconds: f64| {
            let mut v = from;
            for _ in 0..steps(seconds) {
                v = ramp_speed(v, wanted, base, accel, STEP_S);
            }
            v
        };
        // From rest to 2500: base at once, then 2000 pos/s^2.
        for t in [0.001, 0.1, 0.5, 0.75] {
            let expected = (base + accel * (t - STEP_S)).min(2500.0);
            let got = run(0.0, 2500.0, t);
            assert!((got - expected).abs() < 1e-6, "t {t}: {got} vs {expected}");
        }
        assert_eq!(run(0.0, 2500.0, 1.0), 2500.0);
        // Within the base speed: at once, either way.
        assert_eq!(run(0.0, 400.0, 0.001), 400.0);
        assert_eq!(run(400.0, -300.0, 0.001), -300.0);
        // From 2500 to -2500: down at accel to the base speed, then through
        // zero at once (both within the base speed), then up at accel.
        let expected_at = |t: f64| 2500.0 - accel * t;
        for t in [0.1, 0.5] {
            let got = run(2500.0, -2500.0, t);
            assert!((got - expected_at(t)).abs() < 1e-6, "t {t}: {got}");
        }
        let settled = run(2500.0, -2500.0, 3.0);
        assert_eq!(settled, -2500.0);
    }

    #[test]
    fn reaches_a_target_and_stops_on_it() {
        let mut axis = SimAxis::new("Pan", PAN, 0);
        axis.set_target(2000).unwrap();
        axis.advance(steps(3.0));
        assert_eq!(axis.position(), 2000);
        assert_eq!(axis.speed(), 0.0);
    }

    #[test]
    fn trapezoid_respects_speed_and_acceleration_bounds() {
        let mut axis = SimAxis::new("Pan", PAN, -3000);
        axis.set_target(3000).unwrap();
        let mut previous = axis.speed();
        for _ in 0..steps(5.0) {
            axis.advance(1);
            assert!(axis.speed().abs() <= PAN.max_speed_pos_s + 1e-9);
            let dv = (axis.speed() - previous).abs();
            // Either at most accel * dt, or a stepper's start or stop at about
            // the base speed (never from a higher speed: it decelerated first).
            let ramp = PAN.accel_pos_s2 * STEP_S + 1e-6;
            assert!(
                dv <= ramp || dv <= PAN.base_speed_pos_s + 2.0 * ramp,
                "dv = {dv}"
            );
            previous = axis.speed();
        }
        assert_eq!(axis.position(), 3000);
    }

    #[test]
    fn travel_time_matches_the_trapezoid() {
        // 6000 positions: base 1000 -> 2902 at 2000/s^2 takes 0.951 s and
        // 1855 positions each way; the remaining 2289 at full speed take
        // 0.789 s: 2.69 s in all.
        let mut axis = SimAxis::new("Pan", PAN, -3000);
        axis.set_target(3000).unwrap();
        let mut t = 0;
        while axis.position() != 3000 || axis.speed() != 0.0 {
            axis.advance(1);
            t += 1;
        }
        let seconds = t as f64 * STEP_S;
        assert!((seconds - 2.69).abs() < 0.02, "{seconds}");
    }

    #[test]
    fn limits_are_those_of_the_axis_itself() {
        let tilt = AxisLimits {
            min_pos: -907,
            max_pos: 604,
            ..PAN
        };
        let mut axis = SimAxis::new("Tilt", tilt, 0);
        assert_eq!(
            axis.set_target(700),
            Err(AxisRefusal::AboveMaximum {
                axis: "Tilt",
                limit: 604
            })
        );
        assert!(axis.set_target(-907).is_ok());
        assert_eq!(
            axis.set_target(-908).map_err(|e| e.to_string()),
            Err("Minimum allowable Tilt position is -907".to_string())
        );
    }

    #[test]
    fn reversing_mid_move_brakes_then_returns() {
        let mut axis = SimAxis::new("Pan", PAN, 0);
        axis.set_target(3000).unwrap();
        axis.advance(steps(0.5));
        let reached = axis.position();
        axis.set_target(0).unwrap();
        axis.advance(steps(0.05));
        assert!(axis.position() >= reached, "it cannot reverse instantly");
        axis.advance(steps(4.0));
        assert_eq!(axis.position(), 0);
    }

    #[test]
    fn velocity_mode_ramps_to_the_speed_and_stops_at_the_limit() {
        let mut axis = SimAxis::new("Pan", PAN, 0);
        axis.set_velocity(2500.0);
        axis.advance(steps(0.5));
        assert!(
            axis.speed() > 1000.0 && axis.speed() < 2500.0,
            "{}",
            axis.speed()
        );
        axis.advance(steps(0.5));
        assert_eq!(axis.speed(), 2500.0);
        axis.advance(steps(3.0));
        assert_eq!(axis.position(), 3090);
        assert_eq!(axis.speed(), 0.0);
        axis.set_velocity(0.0);
        axis.advance(1);
        assert_eq!(axis.position(), 3090);
        axis.set_velocity(-500.0);
        axis.advance(steps(1.0));
        assert!((axis.exact_position() - 2590.0).abs() < 1.0);
    }

    #[test]
    fn the_true_motion_overrides_what_the_unit_was_told() {
        // Told 2000 positions/s^2 and base 1000, the motors do 1500 and 500:
        // from rest to 2500 positions/s takes (2500 - 500) / 1500 s.
        let mut axis = SimAxis::new("Pan", PAN, 0);
        axis.set_true_motion(TrueMotion {
            accel_pos_s2: Some(1500.0),
            base_speed_pos_s: Some(500.0),
        });
        axis.set_velocity(2500.0);
        axis.advance(1);
        assert_eq!(axis.speed(), 500.0);
        // 1.5 positions/s per 1 ms step: 2500 after 1 + 1334 steps.
        axis.advance(1333);
        assert!((axis.speed() - 2499.5).abs() < 1e-6, "{}", axis.speed());
        axis.advance(1);
        assert_eq!(axis.speed(), 2500.0);
        // It still reports what it was told.
        assert_eq!(axis.limits().accel_pos_s2, 2000.0);
    }

    #[test]
    fn halt_stops_within_the_braking_distance() {
        let mut axis = SimAxis::new("Pan", PAN, -3000);
        axis.set_target(3000).unwrap();
        axis.advance(steps(1.0));
        let v = axis.speed();
        let at = axis.exact_position();
        axis.halt();
        axis.advance(steps(2.0));
        let braking = (v * v - 1000.0 * 1000.0) / (2.0 * 2000.0);
        assert!((axis.exact_position() - (at + braking)).abs() < 30.0);
        assert_eq!(axis.speed(), 0.0);
    }
}

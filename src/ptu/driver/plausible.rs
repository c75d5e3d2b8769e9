//! Whether a position reading can be true (pure): the unit cannot have
//! moved further since the last accepted reading than its speed allowed.
//!
//! Neither protocol protects a value: a binary reply has no checksum (an
//! event byte or a noise byte can shift a field) and an ASCII reply neither
//! (`-350` with a digit lost reads `-30`). A reading that the unit's motion
//! cannot explain is asked again, never passed on (issue 19, points 1, 8).
//!
//! The bound on the distance is an envelope of the axis' speed, kept from
//! what the driver commanded: a speed command raises it at once to the new
//! speed (if higher), and it comes down to the commanded speed no faster
//! than the unit's acceleration; a position target (`CI`) may run at the
//! move speed until the move must have ended (its distance at the move
//! speed plus two full ramps: a trapezoid or triangle profile takes no
//! longer); a halt lets it come down to 0. Over the time between two
//! readings the axis moved at most the envelope's highest value times that
//! time, plus a margin for the uncertainty of the readings' times and one
//! position of rounding. A unit that is still is thus held to a couple of
//! positions, which is what catches a digit lost on a still head; a unit
//! at full speed to its speed times the interval.

use std::time::Duration;

use crate::messages::Axis;

/// Positions of rounding and creep a still axis may show.
pub const MARGIN_POS: f64 = 2.0;
/// Uncertainty of a reading's time (when the unit took it, estimated from
/// its reply's arrival: USB adapters deliver in chunks up to 16 ms apart).
pub const TIMING_S: f64 = 0.02;

#[derive(Debug, Clone, Copy, PartialEq)]
struct AxisEnvelope {
    /// The last accepted reading and when the unit took it.
    last: Option<(i32, Duration)>,
    /// The speed bound set at `since`, coming down to `target`.
    bound_pos_s: f64,
    target_pos_s: f64,
    since: Duration,
    /// The highest bound since the last accepted reading.
    peak_pos_s: f64,
    /// A position move runs at `target_pos_s` until then, then the axis is still.
    move_ends: Option<Duration>,
    /// The position target of a move in progress.
    move_target: Option<i32>,
    /// How fast the bound comes down: the unit's acceleration.
    accel_pos_s2: f64,
}

/// Why a reading was not believed.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct Implausible {
    pub(crate) axis: Axis,
    pub(crate) position: i32,
    /// The last accepted reading.
    pub(crate) last: i32,
    /// How far from it the unit could have moved.
    pub(crate) allowed_pos: f64,
}

/// The speed envelopes of both axes.
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct MotionEnvelope {
    axes: [AxisEnvelope; 2],
    move_speed_pos_s: f64,
}

impl AxisEnvelope {
    fn bound_at(&self, at: Duration) -> f64 {
        let since = at.saturating_sub(self.since).as_secs_f64();
        let target = match self.move_ends {
            Some(ends) if at >= ends => return 0.0,
            _ => self.target_pos_s,
        };
        (self.bound_pos_s - self.accel_pos_s2 * since).max(target)
    }
}

impl MotionEnvelope {
    /// Nothing known yet: the axes may be moving at `move_speed_pos_s`
    /// (another program may have left a move running).
    pub(crate) fn new(
        move_speed_pos_s: f64,
        accel_pos_s2: [f64; 2],
        at: Duration,
    ) -> MotionEnvelope {
        let unknown = |accel: f64| AxisEnvelope {
            last: None,
            bound_pos_s: move_speed_pos_s,
            target_pos_s: move_speed_pos_s,
            since: at,
            peak_pos_s: move_speed_pos_s,
            accel_pos_s2: accel.max(1.0),
            move_ends: None,
            move_target: None,
        };
        MotionEnvelope {
            axes: accel_pos_s2.map(unknown),
            move_speed_pos_s,
        }
    }

    fn set(&mut self, axis: Axis, speed_pos_s: f64, target_pos_s: f64, at: Duration) {
        let a = &mut self.axes[axis.index()];
        let now = a.bound_at(at);
        a.bound_pos_s = now.max(speed_pos_s);
        a.target_pos_s = target_pos_s;
        a.since = at;
        a.peak_pos_s = a.peak_pos_s.max(a.bound_pos_s);
        a.move_ends = None;
        a.move_target = None;
    }

    /// When a move from `from` (give or take `slack` positions) to `target`
    /// started at `at` must have ended.
    fn move_end(&self, axis: Axis, from: i32, slack: f64, target: i32, at: Duration) -> Duration {
        let speed = self.move_speed_pos_s.max(1.0);
        let a = self.axes[axis.index()].accel_pos_s2;
        let distance = f64::from(target.abs_diff(from)) + slack;
        at + Duration::from_secs_f64(distance / speed + 2.0 * speed / a)
    }

    /// A signed speed is about to be sent (`CV`). Until it is known to be
    /// taken, the old one may still be in force: both bound the axis.
    pub(crate) fn speed_sent(&mut self, axis: Axis, speed_pos_s: i32, at: Duration) {
        let speed = f64::from(speed_pos_s.unsigned_abs());
        let target = self.axes[axis.index()].target_pos_s.max(speed);
        self.set(axis, speed, target, at);
    }

    /// The unit took the speed: the envelope comes down to it.
    pub(crate) fn speed_taken(&mut self, axis: Axis, speed_pos_s: i32, at: Duration) {
        let speed = f64::from(speed_pos_s.unsigned_abs());
        self.set(axis, speed, speed, at);
    }

    /// A position target (`CI`): the axis may run at the move speed until
    /// the move must have ended (unknown without a reading: until the next
    /// command).
    pub(crate) fn target_sent(&mut self, axis: Axis, target: i32, at: Duration) {
        let speed = self.move_speed_pos_s;
        let ends = self
            .allowed(axis, at)
            .map(|(last, allowed)| self.move_end(axis, last, allowed, target, at));
        self.set(axis, speed, speed, at);
        self.axes[axis.index()].move_ends = ends;
        self.axes[axis.index()].move_target = Some(target);
    }

    /// A halt (or a switch to `CI`, which stops a speed-driven axis) was
    /// taken: the axes come down to 0 at the acceleration.
    pub(crate) fn halted(&mut self, at: Duration) {
        for axis in [Axis::Pan, Axis::Tilt] {
            self.set(axis, 0.0, 0.0, at);
        }
    }

    /// How far from the last accepted reading the axis can be at `at`
    /// (`None`: no reading accepted yet, anything goes).
    pub(crate) fn allowed(&self, axis: Axis, at: Duration) -> Option<(i32, f64)> {
        let a = &self.axes[axis.index()];
        let (last, last_at) = a.last?;
        let dt = at.abs_diff(last_at);
        let speed = a.peak_pos_s.max(a.bound_at(at));
        Some((last, speed * (dt.as_secs_f64() + TIMING_S) + MARGIN_POS))
    }

    /// Whether `position` read at `at` can be true.
    pub(crate) fn check(&self, axis: Axis, position: i32, at: Duration) -> Result<(), Implausible> {
        match self.allowed(axis, at) {
            Some((last, allowed_pos)) if f64::from(position.abs_diff(last)) > allowed_pos => {
                Err(Implausible {
                    axis,
                    position,
                    last,
                    allowed_pos,
                })
            }
            _ => Ok(()),
        }
    }

    /// Whether two readings of the same axis agree with each other (the
    /// unit really is there, whatever the last accepted reading said).
    pub(crate) fn agree(&self, a: (i32, Duration), b: (i32, Duration)) -> bool {
        let dt = a.1.abs_diff(b.1);
        let allowed = self.move_speed_pos_s * (dt.as_secs_f64() + TIMING_S) + MARGIN_POS;
        f64::from(a.0.abs_diff(b.0)) <= allowed
    }

    /// `position` read at `at` is believed.
    pub(crate) fn accept(&mut self, axis: Axis, position: i32, at: Duration) {
        // A move whose start was unknown ends, at the latest, as if it
        // started from here now.
        if let Some(target) = self.axes[axis.index()].move_target {
            // On the target the move has ended (a trapezoid does not overshoot).
            let ends = if position.abs_diff(target) <= 1 {
                at
            } else {
                self.move_end(axis, position, 0.0, target, at)
            };
            let a = &mut self.axes[axis.index()];
            a.move_ends = Some(a.move_ends.map_or(ends, |e| e.min(ends)));
        }
        let a = &mut self.axes[axis.index()];
        a.last = Some((position, at));
        a.peak_pos_s = a.bound_at(at);
    }

    /// The last accepted reading of an axis.
    pub(crate) fn last(&self, axis: Axis) -> Option<(i32, Duration)> {
        self.axes[axis.index()].last
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn ms(n: u64) -> Duration {
        Duration::from_millis(n)
    }

    fn still() -> MotionEnvelope {
        let mut e = MotionEnvelope::new(2902.0, [2000.0, 2000.0], ms(0));
        e.halted(ms(0));
        e.accept(Axis::Pan, -350, ms(5000));
        e
    }

    #[test]
    fn a_lost_digit_on_a_still_unit_is_implausible() {
        let e = still();
        assert!(e.check(Axis::Pan, -350, ms(5200)).is_ok());
        assert!(e.check(Axis::Pan, -352, ms(5200)).is_ok());
        let wrong = e.check(Axis::Pan, -30, ms(5200));
        assert!(
            matches!(wrong, Err(Implausible { last: -350, .. })),
            "{wrong:?}"
        );
        // Nothing accepted yet on tilt: anything goes.
        assert!(e.check(Axis::Tilt, 600, ms(5200)).is_ok());
    }

    #[test]
    fn a_commanded_speed_allows_its_distance_and_no_more() {
        let mut e = still();
        e.speed_sent(Axis::Pan, 1000, ms(5000));
        e.speed_taken(Axis::Pan, 1000, ms(5010));
        // 200 ms at up to 1000 pos/s (plus the timing margin): 220 + 2.
        assert!(e.check(Axis::Pan, -350 + 215, ms(5200)).is_ok());
        assert!(e.check(Axis::Pan, -350 + 260, ms(5200)).is_err());
        assert!(e.check(Axis::Pan, -350 - 215, ms(5200)).is_ok());
    }

    #[test]
    fn after_a_halt_the_envelope_comes_down_at_the_acceleration() {
        let mut e = still();
        e.speed_taken(Axis::Pan, 2000, ms(5000));
        e.halted(ms(5000));
        // Immediately after, still up to 2000 pos/s; one second later 0.
        let (_, soon) = e.allowed(Axis::Pan, ms(5100)).unwrap_or_default();
        assert!(soon > 200.0, "{soon}");
        e.accept(Axis::Pan, 500, ms(6500));
        let (_, later) = e.allowed(Axis::Pan, ms(6700)).unwrap_or_default();
        assert!(later <= MARGIN_POS + 1e-9, "{later}");
    }

    #[test]
    fn a_position_move_ends_and_the_axis_is_held_still_again() {
        let mut e = still();
        e.target_sent(Axis::Pan, 1000, ms(5000));
        // On the way: up to the move speed.
        assert!(e.check(Axis::Pan, 0, ms(5300)).is_ok());
        // 1350 positions at 2902 pos/s plus two ramps of 1.45 s: still by 8.4 s.
        e.accept(Axis::Pan, 1000, ms(9000));
        assert!(e.check(Axis::Pan, 1001, ms(9200)).is_ok());
        assert!(e.check(Axis::Pan, 100, ms(9200)).is_err());
    }

    #[test]
    fn two_readings_that_agree_are_the_unit() {
        let e = still();
        assert!(e.agree((100, ms(0)), (101, ms(100))));
        assert!(!e.agree((100, ms(0)), (1000, ms(100))));
    }
}

//! The saccade outside every `K_N` (6.3 leaves the far field to a controller
//! without terminal set): a minimum-time approach of the error's double
//! integrator `e'' = w̄ − u` with a braking margin (pure).
//!
//! The error rate is steered onto the braking curve
//! `e'_want = −sign(e) sqrt(2 a_b (|e| − c))`, the fastest approach that can
//! still stop at `e = 0` with the deceleration `a_b` left after the target's
//! own acceleration, joined smoothly to a linear
//! approach `e'_want = −e / τ` near zero (value and slope match at
//! `|e| = a_b τ²`, hence `c = a_b τ² / 2`). One step of (6.1) then asks for
//! `u = w̄ − (e'_want − e') / T`, bounded by the unit's acceleration `A`.
//!
//! The braking is planned against the larger of `|w̄|` and the pursuit's
//! disturbance bound `w_max` (`a_b = margin (A − max(|w̄|, w_max))`): the
//! target's acceleration is an estimate that changes (a sinusoid's grows
//! towards its turning points), and a curve planned on the acceleration of
//! the moment overshoots when it grows during the approach. With `w_max` the
//! curve reaches the pursuit's robust domain, where any admissible target
//! acceleration is held. A target that stands (its estimated speed `p' + e'`
//! near zero, its acceleration too) gives no such reason: the bound is
//! scaled by its speed up to [`STILL_TARGET_SPEED_POS_S`]. A sinusoid's
//! acceleration is small only near its peak speed, and where its speed is
//! small its acceleration is large, so `max(|w̄|, ...)` still plans against
//! the larger one there.
//!
//! This is the saccade outside every `K_N` (and reacquisition's approach
//! outside the pursuit's domain). A one-step table of (6.3) without terminal
//! set and a high weight on `e` was measured against it on the training set
//! and the held-out suite, every plant of the grid (docs/tracking.md, "The
//! saccade outside every K_N"): where the two differ the curve is longer in
//! the window on 20 of 23 runs, because the one-step law is greedy and
//! overshoots.

use crate::mpc::AxisState;

/// Fraction of the free deceleration the braking curve plans with: the rest
/// absorbs the estimate's error and the frame of delay.
pub(crate) const BRAKING_MARGIN: f64 = 0.7;

/// Below this estimated target speed the braking curve plans against the
/// share `|p' + e'| / STILL_TARGET_SPEED_POS_S` of the disturbance bound,
/// positions/s (100: 5 deg/s, five times the frame-to-frame scatter of the
/// speed estimate). Measured on every shipped scenario and plant
/// (docs/tracking.md, "The braking curve for a target that stands"): the
/// off-centre starts gain 2 to 4 points in the window, and no run loses.
pub(crate) const STILL_TARGET_SPEED_POS_S: f64 = 100.0;

/// What the braking curve is planned with.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct BrakingPlan {
    /// The unit's acceleration `A`, positions/s^2.
    pub(crate) accel_pos_s2: f64,
    /// The target acceleration the approach must be able to absorb (the
    /// pursuit's `w_max`; 0 for a law without one), positions/s^2.
    pub(crate) disturbance_bound_pos_s2: f64,
}

/// The head acceleration of one step towards `e = 0`.
pub(crate) fn braking_input(
    x: &AxisState,
    target_accel_pos_s2: f64,
    plan: BrakingPlan,
    sample_time_s: f64,
) -> f64 {
    let accel_pos_s2 = plan.accel_pos_s2;
    let target_speed = (x.v_pos_s + x.e_rate_pos_s).abs();
    let share = (target_speed / STILL_TARGET_SPEED_POS_S).min(1.0);
    let against = target_accel_pos_s2
        .abs()
        .max(share * plan.disturbance_bound_pos_s2);
    let a_b = BRAKING_MARGIN * (accel_pos_s2 - against).max(0.1 * accel_pos_s2);
    // The linear zone spans two frames of approach.
    let tau = 2.0 * sample_time_s;
    let knee = a_b * tau * tau;
    let e = x.e_pos;
    let wanted = if e.abs() <= knee {
        -e / tau
    } else {
        -e.signum() * (2.0 * a_b * (e.abs() - 0.5 * knee)).sqrt()
    };
    (target_accel_pos_s2 - (wanted - x.e_rate_pos_s) / sample_time_s)
        .clamp(-accel_pos_s2, accel_pos_s2)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mpc::AxisModel;

    fn plan(disturbance_bound_pos_s2: f64) -> BrakingPlan {
        BrakingPlan {
            accel_pos_s2: 4000.0,
            disturbance_bound_pos_s2,
        }
    }

    fn settle(e0: f64, rate0: f64, w: f64) -> (usize, f64) {
        settle_with(e0, rate0, |_| w, plan(0.0))
    }

    /// The head at rest, the error `e0` changing at `rate0`.
    fn at_rest(e0: f64, rate0: f64) -> AxisState {
        AxisState {
            p_pos: 0.0,
            v_pos_s: 0.0,
            e_pos: e0,
            e_rate_pos_s: rate0,
        }
    }

    fn settle_with(
        e0: f64,
        rate0: f64,
        w: impl Fn(usize) -> f64,
        plan: BrakingPlan,
    ) -> (usize, f64) {
        settle_from(at_rest(e0, rate0), w, plan)
    }

    /// Steps to settle and overshoot on the model of (6.1) from `x`, the
    /// target's acceleration given per step.
    fn settle_from(mut x: AxisState, w: impl Fn(usize) -> f64, plan: BrakingPlan) -> (usize, f64) {
        let t = 1.0 / 30.0;
        let model = AxisModel::new(t);
        let e0 = x.e_pos;
        let mut overshoot: f64 = 0.0;
        for k in 0..120 {
            if x.e_pos.abs() < 2.0 && x.e_rate_pos_s.abs() < 30.0 {
                return (k, overshoot);
            }
            let u = braking_input(&x, w(k), plan, t);
            x = model.step(&x, u, w(k));
            if x.e_pos.signum() != e0.signum() {
                overshoot = overshoot.max(x.e_pos.abs());
            }
        }
        (usize::MAX, overshoot)
    }

    #[test]
    fn large_errors_close_fast_without_overshoot() {
        // 20 deg (389 positions): a bang-bang at 4000 pos/s^2 needs 0.62 s;
        // the margin makes it about a fifth longer.
        let (steps, overshoot) = settle(389.0, 0.0, 0.0);
        assert!(steps <= 30, "{steps} steps");
        assert!(overshoot < 3.0, "overshoot {overshoot}");
        // Moving away at 400 pos/s with the target accelerating at 2900 pos/s^2.
        let (steps, overshoot) = settle(-60.0, -400.0, 2900.0);
        assert!(steps < 60, "{steps} steps");
        assert!(overshoot < 5.0, "overshoot {overshoot}");
    }

    #[test]
    fn planning_against_the_bound_absorbs_a_growing_target_acceleration() {
        // The target's acceleration grows from 0 to 2500 pos/s^2 during the
        // approach (a sinusoid nearing its turning point), against the head.
        let w = |k: usize| -2500.0 * (k as f64 / 8.0).min(1.0);
        let (_, naive) = settle_with(80.0, 300.0, w, plan(0.0));
        let (steps, robust) = settle_with(80.0, 300.0, w, plan(2600.0));
        assert!(steps < 60, "{steps} steps");
        assert!(robust < 5.0, "overshoot {robust} planned against w_max");
        assert!(
            naive > 2.0 * robust.max(1.0),
            "naive {naive}, robust {robust}"
        );
    }

    #[test]
    fn a_target_that_stands_is_approached_faster_than_one_that_moves() {
        // The same error of 300 positions and error rate 0; the target
        // stands, or moves at 200 pos/s (the head with it). The moving one is
        // planned against the whole bound, the standing one against none.
        let steps = |head_speed: f64| {
            let x = AxisState {
                v_pos_s: head_speed,
                ..at_rest(300.0, 0.0)
            };
            settle_from(x, |_| 0.0, plan(2600.0)).0
        };
        let (still, moving) = (steps(0.0), steps(200.0));
        assert!(still + 5 <= moving, "still {still} steps, moving {moving}");
    }

    #[test]
    fn the_curve_is_continuous_at_the_knee() {
        let t = 1.0 / 30.0;
        let a_b = BRAKING_MARGIN * 4000.0;
        let knee = a_b * 4.0 * t * t;
        let at = |e: f64| {
            let x = AxisState {
                e_pos: e,
                ..AxisState::default()
            };
            braking_input(
                &x,
                0.0,
                BrakingPlan {
                    accel_pos_s2: 1e9,
                    disturbance_bound_pos_s2: 0.0,
                },
                t,
            )
        };
        assert!((at(knee - 1e-6) - at(knee + 1e-6)).abs() < 1e-2);
    }
}

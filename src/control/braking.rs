//! The saccade outside every `K_N` (6.3 leaves the far field to a controller
//! without terminal set): a minimum-time approach of the error's double
//! integrator `e'' = w̄ − u` with a braking margin (pure).
//!
//! The error rate is steered onto the braking curve
//! `e'_want = −sign(e) sqrt(2 a_b (|e| − c))`, the fastest approach that can
//! still stop at `e = 0` with the deceleration `a_b` left after the target's
//! own acceleration (`a_b = margin (A − |w̄|)`), joined smoothly to a linear
//! approach `e'_want = −e / τ` near zero (value and slope match at
//! `|e| = a_b τ²`, hence `c = a_b τ² / 2`). One step of (6.1) then asks for
//! `u = w̄ − (e'_want − e') / T`, bounded by the unit's acceleration `A`.
//!
//! Why not the fallback table: generated with a horizon of one step (longer
//! horizons do not generate yet, see `mpc::head`), it is greedy and overshoots
//! by hundreds of positions on large errors; the braking curve is the
//! minimum-time solution's switching curve and does not.

use crate::mpc::AxisState;

/// Fraction of the free deceleration the braking curve plans with: the rest
/// absorbs the estimate's error and the frame of delay.
pub const BRAKING_MARGIN: f64 = 0.7;

/// The head acceleration of one step towards `e = 0`.
pub fn braking_input(
    x: &AxisState,
    target_accel_pos_s2: f64,
    accel_pos_s2: f64,
    sample_time_s: f64,
) -> f64 {
    let a_b = BRAKING_MARGIN * (accel_pos_s2 - target_accel_pos_s2.abs()).max(0.1 * accel_pos_s2);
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

    fn settle(e0: f64, rate0: f64, w: f64) -> (usize, f64) {
        let t = 1.0 / 30.0;
        let model = AxisModel::new(t);
        let mut x = AxisState {
            p_pos: 0.0,
            v_pos_s: 0.0,
            e_pos: e0,
            e_rate_pos_s: rate0,
        };
        let mut overshoot: f64 = 0.0;
        for k in 0..120 {
            if x.e_pos.abs() < 2.0 && x.e_rate_pos_s.abs() < 30.0 {
                return (k, overshoot);
            }
            let u = braking_input(&x, w, 4000.0, t);
            x = model.step(&x, u, w);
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
    fn the_curve_is_continuous_at_the_knee() {
        let t = 1.0 / 30.0;
        let a_b = BRAKING_MARGIN * 4000.0;
        let knee = a_b * 4.0 * t * t;
        let at = |e: f64| {
            let x = AxisState {
                e_pos: e,
                ..AxisState::default()
            };
            braking_input(&x, 0.0, 1e9, t)
        };
        assert!((at(knee - 1e-6) - at(knee + 1e-6)).abs() < 1e-2);
    }
}

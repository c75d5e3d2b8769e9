//! What the tracking controller asks of a per-axis control law (pure).
//!
//! The explicit MPC tables of chapter 6 (`mpc::head::AxisTables`) are the law
//! the head runs; the trait keeps the mode logic of 6.4 apart from how the law
//! is stored, so the mode logic is tested on its own.

use crate::mpc::AxisState;

/// One saccade step (6.3): the head acceleration and, when it comes from
/// `f_N`, the number of steps left to `T_set` (`None`: a law without a
/// minimum-time family, the PID's).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SaccadeStep {
    pub(crate) u_pos_s2: f64,
    pub(crate) steps_to_go: Option<usize>,
}

/// A per-axis law in the state of (6.1), input = head acceleration, positions/s^2.
///
/// The explicit MPC tables are stateless; the PID baseline keeps its integral
/// and its saccade goal, hence `&mut self` and the two hooks.
pub trait AxisLaw {
    /// Sample time the law was made for, seconds.
    fn sample_time_s(&self) -> f64;
    /// Half-width of the tracking window, positions.
    fn window_pos(&self) -> f64;
    /// The target acceleration the pursuit holds for certain (`w_max` of
    /// 6.2), positions/s^2; 0 for a law that guarantees none.
    fn disturbance_bound_pos_s2(&self) -> f64 {
        0.0
    }
    /// Pursuit (6.2); `None` when `x` is outside its feasible set.
    fn pursuit(&mut self, x: &AxisState) -> Option<f64>;
    /// Saccade (6.3) with the target's constant acceleration `w̄`.
    fn saccade(&mut self, x: &AxisState, target_accel_pos_s2: f64) -> Option<SaccadeStep>;
    /// Whether `(x, w̄)` is in the saccade's terminal set.
    fn in_terminal_set(&self, x: &AxisState, target_accel_pos_s2: f64) -> bool;
    /// The input the tracker applied this cycle, whatever its mode: the previous
    /// input of a law that weighs the input's rate of change.
    fn input_applied(&mut self, _u_pos_s2: f64) {}
    /// Called when pursuit (re)starts.
    fn pursuit_started(&mut self) {}
    /// Called when a saccade starts, with the state it starts from.
    fn saccade_started(&mut self, _x: &AxisState) {}
}

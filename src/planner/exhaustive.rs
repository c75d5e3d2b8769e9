//! The plain exhaustive recursion of (5.8) / (5.10), kept as the oracle the fast solver is
//! tested against. It enumerates every joint action at every level of the horizon:
//!
//! `V_n(P, i_1..i_C) = min_{j_1..j_C} [ sum_l c_l(i_l, j_l) + P_f R
//!                                      + P_f V_{n+1}(A T_j1(...T_jC(P)), j_1..j_C) ]`,
//! `V_{n+N} = 0`.

use super::belief::joint_no_detection_in_place;
use super::joint::{JointAction, Plan, PlanError, check_inputs, choose, for_each_joint_action};
use super::model::ScanModel;

/// V with `remaining` steps of the horizon left.
pub(crate) fn value(model: &ScanModel, p: &[f64], positions: &[usize], remaining: usize) -> f64 {
    if remaining == 0 {
        return 0.0;
    }
    let mut best = f64::INFINITY;
    for_each_joint_action(model, positions, |action, cost| {
        let v = action_value(model, p, action, cost, remaining);
        best = best.min(v);
    });
    best
}

/// The bracket of (5.10) for one joint action.
fn action_value(
    model: &ScanModel,
    p: &[f64],
    action: &[usize],
    cost: f64,
    remaining: usize,
) -> f64 {
    let mut t = p.to_vec();
    let pf = joint_no_detection_in_place(&mut t, action, &model.detection);
    if pf == 0.0 {
        // Certain capture: nothing after this step.
        return cost;
    }
    let mut next = vec![0.0; p.len()];
    model.transition.predict_into(&t, &mut next);
    cost + pf * model.reward + pf * value(model, &next, action, remaining - 1)
}

/// The value over the horizon N of every first joint action, in lexicographic order.
pub fn first_action_values(
    model: &ScanModel,
    p: &[f64],
    positions: &[usize],
) -> Result<Vec<(JointAction, f64)>, PlanError> {
    check_inputs(model, p, positions)?;
    let mut candidates = Vec::new();
    for_each_joint_action(model, positions, |action, cost| {
        let v = action_value(model, p, action, cost, model.horizon);
        candidates.push((JointAction(action.to_vec()), v));
    });
    Ok(candidates)
}

/// One receding-horizon step: the best first joint action over the model's horizon N.
pub fn plan(model: &ScanModel, p: &[f64], positions: &[usize]) -> Result<Plan, PlanError> {
    let candidates = first_action_values(model, p, positions)?;
    choose(&candidates).ok_or(PlanError::NoMove {
        camera: 0,
        region: positions.first().copied().unwrap_or(0),
    })
}

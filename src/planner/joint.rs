//! Joint actions (j_1, ..., j_C) of (5.10), the answer of a solver, and the tie rule shared by
//! every solver.

use super::model::ScanModel;
use thiserror::Error;

/// Values closer than this are ties, broken to the lexicographically smallest joint action.
pub const TIE_TOLERANCE: f64 = 1e-12;

/// One region per camera, in camera order. Ordered lexicographically.
#[derive(Debug, Clone, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub struct JointAction(pub Vec<usize>);

/// What a solver returns for one step of the receding horizon.
#[derive(Debug, Clone, PartialEq)]
pub struct Plan {
    /// The first joint action of an optimal policy over the horizon.
    pub action: JointAction,
    /// Its value V_n (5.10): expected cost over the horizon.
    pub value: f64,
}

/// Misuse of a solver, caught before solving.
#[derive(Debug, Error, Clone, PartialEq)]
#[non_exhaustive]
pub enum PlanError {
    #[error("{found} camera positions given for {expected} cameras")]
    PositionCount { expected: usize, found: usize },
    #[error("camera {camera} is on region {region}, from which it has no possible move")]
    NoMove { camera: usize, region: usize },
    #[error("active cameras {active:?}: expected distinct indices below {cameras}, at least one")]
    BadActiveCameras { active: Vec<usize>, cameras: usize },
    #[error("belief has {found} entries, the model has {expected} regions with region 0")]
    BeliefSize { expected: usize, found: usize },
}

/// Checks positions and belief against the model.
pub fn check_inputs(
    model: &ScanModel,
    belief: &[f64],
    positions: &[usize],
) -> Result<(), PlanError> {
    if belief.len() != model.size() {
        return Err(PlanError::BeliefSize {
            expected: model.size(),
            found: belief.len(),
        });
    }
    if positions.len() != model.cameras.len() {
        return Err(PlanError::PositionCount {
            expected: model.cameras.len(),
            found: positions.len(),
        });
    }
    for (camera, (&region, cam)) in positions.iter().zip(&model.cameras).enumerate() {
        if cam.moves_from(region).is_empty() {
            return Err(PlanError::NoMove { camera, region });
        }
    }
    Ok(())
}

/// Calls `f` on every joint action reachable from `positions`, in lexicographic order, with
/// the summed cost `sum_l c_l(i_l, j_l)` (summed in camera order).
pub fn for_each_joint_action(
    model: &ScanModel,
    positions: &[usize],
    mut f: impl FnMut(&[usize], f64),
) {
    let moves: Vec<&[(usize, f64)]> = model
        .cameras
        .iter()
        .zip(positions)
        .map(|(c, &i)| c.moves_from(i))
        .collect();
    if moves.iter().any(|m| m.is_empty()) {
        return;
    }
    let cameras = moves.len();
    let mut idx = vec![0usize; cameras];
    let mut action = vec![0usize; cameras];
    loop {
        let mut cost = 0.0;
        for l in 0..cameras {
            let (j, c) = moves[l][idx[l]];
            action[l] = j;
            cost += c;
        }
        f(&action, cost);
        // Odometer, last camera fastest: lexicographic order.
        let mut l = cameras;
        loop {
            if l == 0 {
                return;
            }
            l -= 1;
            idx[l] += 1;
            if idx[l] < moves[l].len() {
                break;
            }
            idx[l] = 0;
        }
    }
}

/// The tie rule: among `(action, value)`, the lexicographically smallest action whose value is
/// within [`TIE_TOLERANCE`] of the minimum.
pub fn choose(candidates: &[(JointAction, f64)]) -> Option<Plan> {
    let best = candidates
        .iter()
        .map(|(_, v)| *v)
        .fold(f64::INFINITY, f64::min);
    candidates
        .iter()
        .filter(|(_, v)| *v <= best + TIE_TOLERANCE)
        .min_by(|a, b| a.0.cmp(&b.0))
        .map(|(a, v)| Plan {
            action: a.clone(),
            value: *v,
        })
}

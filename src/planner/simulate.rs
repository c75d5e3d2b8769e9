//! The scanning loop of section 7.2: at every step a scanner picks a joint action, the cameras
//! inspect, and, without a detection, the belief moves by (5.9) and (5.1) and the target by A.
//! Pure and seeded: the same scenario, scanner and seed give the same trace.
//!
//! Two random streams, both ChaCha8 from the seed: one moves the target (so every scanner
//! faces the same target path in a comparison), one draws the detections.

use super::belief::{Belief, BeliefError};
use super::joint::{JointAction, PlanError};
use super::scenario::Scenario;
use super::{Planner, SearchSettings};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use thiserror::Error;

#[derive(Debug, Error)]
#[non_exhaustive]
pub enum SimError {
    #[error(transparent)]
    Plan(#[from] PlanError),
    #[error(transparent)]
    Belief(#[from] BeliefError),
    #[error(transparent)]
    Model(#[from] super::ModelError),
}

/// Something that picks the regions to inspect.
pub trait Scanner {
    /// The joint action and, for a planner, its value.
    fn choose(
        &mut self,
        belief: &Belief,
        positions: &[usize],
    ) -> Result<(JointAction, Option<f64>), PlanError>;
}

/// The receding-horizon planner as a scanner.
pub struct PlannerScanner {
    pub planner: Planner,
}

impl Scanner for PlannerScanner {
    fn choose(
        &mut self,
        belief: &Belief,
        positions: &[usize],
    ) -> Result<(JointAction, Option<f64>), PlanError> {
        let plan = self.planner.plan(belief, positions)?;
        Ok((plan.action, Some(plan.value)))
    }
}

/// One step of a run.
#[derive(Debug, Clone, PartialEq)]
pub struct StepRecord {
    /// 1-based step number.
    pub step: usize,
    pub action: Vec<usize>,
    pub value: Option<f64>,
    /// The belief the action was chosen from.
    pub belief: Vec<f64>,
    /// Where the target was during the step (with a target).
    pub target: Option<usize>,
}

/// A whole run.
#[derive(Debug, Clone, PartialEq)]
pub struct Trace {
    pub steps: Vec<StepRecord>,
    /// Step at which the target was detected, and by which camera.
    pub found: Option<(usize, usize)>,
}

/// What to run.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct RunOptions {
    pub steps: usize,
    pub seed: u64,
    /// Draw a target from A; without one no detection ever happens.
    pub with_target: bool,
}

/// Draws an index from a discrete distribution.
fn draw(rng: &mut ChaCha8Rng, weights: impl Iterator<Item = (usize, f64)>) -> usize {
    let u: f64 = rng.random();
    let mut acc = 0.0;
    let mut last = 0;
    for (i, w) in weights {
        acc += w;
        last = i;
        if u < acc {
            return i;
        }
    }
    last
}

/// Runs the scanning loop.
pub fn run(
    scenario: &Scenario,
    scanner: &mut dyn Scanner,
    options: &RunOptions,
) -> Result<Trace, SimError> {
    let model = &scenario.model;
    let mut belief = scenario.initial_belief.belief(model)?;
    let mut positions = model.start_positions();
    // Stream 1 moves the target, stream 2 draws detections.
    let mut target_rng = ChaCha8Rng::seed_from_u64(options.seed);
    let mut detect_rng = ChaCha8Rng::seed_from_u64(options.seed ^ 0x9E37_79B9_7F4A_7C15);
    let mut target = options.with_target.then(|| {
        draw(
            &mut target_rng,
            belief.as_slice().iter().copied().enumerate(),
        )
    });
    let mut steps = Vec::with_capacity(options.steps);
    for step in 1..=options.steps {
        let (action, value) = scanner.choose(&belief, &positions)?;
        steps.push(StepRecord {
            step,
            action: action.0.clone(),
            value,
            belief: belief.as_slice().to_vec(),
            target,
        });
        if let Some(x) = target {
            for (camera, &j) in action.0.iter().enumerate() {
                if j == x && detect_rng.random::<f64>() < model.detection[j] {
                    return Ok(Trace {
                        steps,
                        found: Some((step, camera)),
                    });
                }
            }
            target = Some(draw(
                &mut target_rng,
                model.transition.column(x).iter().copied(),
            ));
        }
        let mut sorted = action.0.clone();
        sorted.sort_unstable();
        for &region in &sorted {
            belief.observe(region, model.detection[region], false)?;
        }
        belief.predict(&model.transition);
        positions = action.0;
    }
    Ok(Trace { steps, found: None })
}

/// The planner scanner for a scenario, with the given horizon (or the scenario's).
pub fn planner_scanner(
    scenario: &Scenario,
    horizon: Option<usize>,
    settings: SearchSettings,
) -> Result<PlannerScanner, super::ModelError> {
    let model = match horizon {
        Some(n) => scenario.model.with_horizon(n)?,
        None => scenario.model.clone(),
    };
    Ok(PlannerScanner {
        planner: Planner::with_settings(model, settings),
    })
}

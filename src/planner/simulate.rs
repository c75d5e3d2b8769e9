//! The scanning loop of section 7.2: at every step a scanner picks a joint action, the cameras
//! inspect, and, without a detection, the belief moves by (5.9) and (5.1) and the target by A.
//! Pure and seeded: the same scenario, scanner and seed give the same trace.
//!
//! Two random streams, both ChaCha8 from the seed: one moves the target (so every scanner
//! faces the same target path in a comparison), one draws the detections.

use super::belief::{Belief, BeliefError};
use super::joint::{JointAction, PlanError};
use super::learning::TransitionLearner;
use super::scenario::Scenario;
use super::transition::{TransitionError, TransitionMatrix};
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
    #[error(transparent)]
    Transition(#[from] TransitionError),
}

/// Something that picks the regions to inspect.
pub trait Scanner {
    /// The joint action and, for a planner, its value.
    fn choose(
        &mut self,
        belief: &Belief,
        positions: &[usize],
    ) -> Result<(JointAction, Option<f64>), PlanError>;

    /// A new A learned online (only planners use it).
    fn set_transition(&mut self, _transition: &TransitionMatrix) {}
}

/// The receding-horizon planner as a scanner.
pub struct PlannerScanner {
    pub(crate) planner: Planner,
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

    fn set_transition(&mut self, transition: &TransitionMatrix) {
        self.planner.set_transition(transition);
    }
}

/// One step of a run.
#[derive(Debug, Clone, PartialEq)]
pub struct StepRecord {
    /// 1-based step number.
    pub step: usize,
    pub action: Vec<usize>,
    pub(crate) value: Option<f64>,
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
    /// The detection was a score above the threshold with no target there (`[score]` only).
    pub false_alarm: bool,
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

/// A normal draw (Box-Muller), from the detection stream.
fn gaussian(rng: &mut ChaCha8Rng, mean: f64, sd: f64) -> f64 {
    let u1: f64 = 1.0 - rng.random::<f64>();
    let u2: f64 = rng.random();
    mean + sd * (-2.0 * u1.ln()).sqrt() * (2.0 * std::f64::consts::PI * u2).cos()
}

/// Runs the scanning loop. With the scenario's `[score]` each inspection draws a score (from the
/// present distribution if the target is there and detected with probability d, else from the
/// absent one): at or above the threshold it is a detection, otherwise the belief takes the
/// score's likelihood. With `[learning]` the belief and the planner use an A learned from the
/// filtered beliefs, refreshed every `refresh_every` steps; the target always moves by the
/// scenario's A.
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
    // The A the belief is predicted with: the scenario's, or the learned one.
    let mut transition = model.transition.clone();
    let mut learner = match scenario.learning {
        Some((strength, _)) => Some(TransitionLearner::new(&model.transition, strength)?),
        None => None,
    };
    let mut previous_filtered: Option<Vec<f64>> = None;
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
        let mut order: Vec<(usize, usize)> = action.0.iter().copied().zip(0..).collect();
        order.sort_unstable();
        match &scenario.score {
            None => {
                if let Some(x) = target {
                    for (camera, &j) in action.0.iter().enumerate() {
                        if j == x && detect_rng.random::<f64>() < model.detection[j] {
                            return Ok(Trace {
                                steps,
                                found: Some((step, camera)),
                                false_alarm: false,
                            });
                        }
                    }
                }
                for &(region, _) in &order {
                    belief.observe(region, model.detection[region], false)?;
                }
            }
            Some((score_model, threshold)) => {
                let mut scores = Vec::with_capacity(order.len());
                for &j in &action.0 {
                    let hit = target == Some(j) && detect_rng.random::<f64>() < model.detection[j];
                    let (mean, sd) = score_model.distribution(hit);
                    scores.push(gaussian(&mut detect_rng, mean, sd));
                }
                for (camera, &s) in scores.iter().enumerate() {
                    if s >= *threshold {
                        return Ok(Trace {
                            steps,
                            found: Some((step, camera)),
                            false_alarm: target != Some(action.0[camera]),
                        });
                    }
                }
                for &(region, camera) in &order {
                    belief.observe_score(
                        region,
                        scores[camera],
                        model.detection[region],
                        score_model,
                    )?;
                }
            }
        }
        if let Some(x) = target {
            target = Some(draw(
                &mut target_rng,
                model.transition.column(x).iter().copied(),
            ));
        }
        if let (Some(l), Some((_, every))) = (learner.as_mut(), scenario.learning) {
            if let Some(before) = &previous_filtered {
                l.observe(before, belief.as_slice());
            }
            previous_filtered = Some(belief.as_slice().to_vec());
            if step % every == 0 {
                l.refresh()?;
                transition = l.learned()?;
                scanner.set_transition(&transition);
            }
        }
        belief.predict(&transition);
        positions = action.0;
    }
    Ok(Trace {
        steps,
        found: None,
        false_alarm: false,
    })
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
